"""Reading recorded CAN logs for replay, with errors that name the file and
the line or record.

Every format python-can's :func:`can.LogReader` reads works (candump ``.log``,
``.asc``, ``.blf``, ``.trc``, ``.csv``, ``.db``, ``.mf4`` when asammdf is
installed), also gzip-compressed (``.log.gz``, ...).

* candump ``.log`` files (plain or gzip) go through this module's own line
  parser: about 2.5 times faster than python-can's reader, and a corrupt
  line is skipped and reported while the rest of the file still replays.
* Other text formats are read by python-can's reader class over a line
  counting wrapper, so an error names the line reached; binary formats name
  the record (frame) index. Such a reader cannot resume after an error: the
  part before it is replayed.

:class:`LogSource` yields :class:`can.Message` objects and collects the
problems in :attr:`LogSource.problems`; the replay reports them after the
readable part ran.
"""

from __future__ import annotations

import gzip
import io
import pathlib
import zlib
from dataclasses import dataclass
from typing import Iterator

import can
from can.io.generic import BinaryIOMessageReader, TextIOMessageReader
from can.io.player import MESSAGE_READERS

from monitor.errors import LogError

__all__ = ["LogSource", "LogProblem", "log_format"]

_CAN_ERR_FLAG = 0x20000000
_CAN_ERR_BUSERROR = 0x00000080

#: stop collecting individual problems after this many (they are still counted)
_MAX_PROBLEMS = 20


@dataclass(frozen=True)
class LogProblem:
    """One unreadable part of a log."""

    file: str
    where: str  #: "line 12" or "record 345"
    what: str
    fatal: bool  #: True when reading stopped here

    def __str__(self) -> str:
        tail = "; the frames before it were replayed" if self.fatal else "; line skipped"
        return f"{self.file}: {self.where}: {self.what}{tail}"


def log_format(path: str | pathlib.Path) -> tuple[str, bool]:
    """(suffix of the log format, gzip-compressed?) from the file name,
    e.g. ``('.log', True)`` for ``run.log.gz``."""
    p = pathlib.PurePath(path)
    suffixes = [s.lower() for s in p.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        if len(suffixes) < 2:
            raise LogError(f"{path}: a compressed log must be named like run.log.gz (format suffix before .gz)")
        return suffixes[-2], True
    if not suffixes:
        raise LogError(f"{path}: no file suffix; expected one of {', '.join(sorted(MESSAGE_READERS))} (optionally .gz)")
    return suffixes[-1], False


class _CountingLines:
    """Text file wrapper that counts the lines handed out."""

    def __init__(self, f: io.TextIOBase):
        self._f = f
        self.line = 0

    def __iter__(self):
        for line in self._f:
            self.line += 1
            yield line

    def __next__(self):
        line = next(self._f)
        self.line += 1
        return line

    def readline(self, *args):
        line = self._f.readline(*args)
        if line:
            self.line += 1
        return line

    def __getattr__(self, name):
        return getattr(self._f, name)


class LogSource:
    """Iterate the frames of one log file; problems are collected, not raised
    (except when the file cannot be opened at all: :class:`LogError`)."""

    def __init__(self, path: str | pathlib.Path):
        self.path = pathlib.Path(path)
        self.name = str(path)
        self.suffix, self.compressed = log_format(path)
        if self.suffix not in MESSAGE_READERS:
            raise LogError(f"{self.name}: unknown log format {self.suffix!r}; expected one of {', '.join(sorted(MESSAGE_READERS))}")
        if not self.path.is_file():
            raise LogError(f"{self.name}: no such log file")
        self.problems: list[LogProblem] = []
        self.bad_records = 0
        self.frames = 0

    def _problem(self, where: str, what: str, fatal: bool) -> None:
        self.bad_records += 1
        if len(self.problems) < _MAX_PROBLEMS or fatal:
            self.problems.append(LogProblem(self.name, where, what, fatal))

    def _open_text(self) -> io.TextIOBase:
        if self.compressed:
            return gzip.open(self.path, "rt", encoding="utf-8", errors="replace", newline=None)
        return open(self.path, "r", encoding="utf-8", errors="replace", newline=None)

    def __iter__(self) -> Iterator[can.Message]:
        if self.suffix == ".log":
            yield from self._candump()
        else:
            yield from self._python_can()

    # -- candump -L (.log) ----------------------------------------------------
    def _candump(self) -> Iterator[can.Message]:
        Message = can.Message
        fromhex = bytearray.fromhex
        lineno = 0
        f = self._open_text()
        try:
            lines = iter(f)
            while True:
                try:
                    line = next(lines)
                except StopIteration:
                    return
                except (EOFError, OSError, zlib.error) as exc:  # truncated / corrupt gzip stream
                    self._problem(f"line {lineno + 1}", f"compressed data ends or is corrupt ({exc})", fatal=True)
                    return
                lineno += 1
                parts = line.split()
                if not parts:
                    continue
                try:
                    stamp, channel, frame = parts[0], parts[1], parts[2]
                    if stamp[0] != "(" or stamp[-1] != ")":
                        raise ValueError("timestamp not in parentheses")
                    t = float(stamp[1:-1])
                    ident, data = frame.split("#", 1)
                    can_id = int(ident, 16)
                    extended = len(ident) > 3
                    head = data[:1]
                    if head == "#":  # CAN FD: ##<flags><data>
                        flags = int(data[1], 16)
                        payload = fromhex(data[2:])
                        msg = Message(
                            timestamp=t, arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=extended, data=payload,
                            is_fd=True, bitrate_switch=bool(flags & 1), error_state_indicator=bool(flags & 2),
                            channel=channel, check=False,
                        )
                    elif head == "R" or head == "r":
                        dlc = int(data[1:]) if len(data) > 1 else 0
                        msg = Message(timestamp=t, arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=extended,
                                      is_remote_frame=True, dlc=dlc, channel=channel, check=False)
                    elif can_id & _CAN_ERR_FLAG and can_id & _CAN_ERR_BUSERROR:
                        msg = Message(timestamp=t, is_error_frame=True, channel=channel, check=False)
                    else:
                        payload = fromhex(data)
                        if len(payload) > 8:
                            raise ValueError(f"{len(payload)} data bytes in a classic CAN frame")
                        msg = Message(t, can_id & 0x1FFFFFFF, extended, False, False, channel, None, payload)
                except (ValueError, IndexError) as exc:
                    shown = line.strip()
                    shown = shown if len(shown) <= 60 else shown[:57] + "..."
                    self._problem(f"line {lineno}", f"not a candump -L record ({exc}): {shown!r}", fatal=False)
                    continue
                self.frames += 1
                yield msg
        finally:
            f.close()

    # -- every other format, through python-can ----------------------------------
    def _python_can(self) -> Iterator[can.Message]:
        reader_cls = MESSAGE_READERS[self.suffix]
        counter: _CountingLines | None = None
        if issubclass(reader_cls, TextIOMessageReader):
            counter = _CountingLines(self._open_text())
            handle = counter
        elif issubclass(reader_cls, BinaryIOMessageReader):
            handle = gzip.open(self.path, "rb") if self.compressed else open(self.path, "rb")
        else:  # database-backed formats (.db, .mf4) open the path themselves
            if self.compressed:
                raise LogError(f"{self.name}: {self.suffix} logs cannot be read compressed; decompress it first")
            handle = str(self.path)
        try:
            try:
                reader = reader_cls(handle)
            except Exception as exc:  # noqa: BLE001 - any reader failure on the header is a bad file
                raise LogError(f"{self.name}: cannot read the {self.suffix} header: {exc}") from None
            it = iter(reader)
            while True:
                try:
                    msg = next(it)
                except StopIteration:
                    return
                except Exception as exc:  # noqa: BLE001 - third-party parsers raise anything on corrupt input
                    where = f"line {counter.line}" if counter is not None else f"record {self.frames + 1}"
                    self._problem(where, f"{type(exc).__name__}: {exc}", fatal=True)
                    return
                self.frames += 1
                yield msg
        finally:
            close = getattr(handle, "close", None)
            if close is not None:
                close()
