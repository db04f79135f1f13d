"""Project-wide exception types.

Every error a user can cause (bad config, bad DBC, bad log, bad table) is a
`StabmonError`: the CLI prints its message as one paragraph and exits 2,
without a traceback.
"""


class StabmonError(Exception):
    """A user-facing error whose message names the file, key or frame and
    what was expected."""

    exit_code = 2


class ConfigError(StabmonError):
    """Invalid configuration: the message names file, key path and expectation."""


class DatabaseError(StabmonError):
    """A CAN database that cannot be loaded or does not match the mapping."""


class TireFileError(StabmonError):
    """A malformed tire property (.tir) file; the message names the line."""


class TableError(StabmonError):
    """A stability-region table that is missing, truncated, tampered or built
    for other parameters."""


class LogError(StabmonError):
    """A CAN log that cannot be read; the message names file and record."""
