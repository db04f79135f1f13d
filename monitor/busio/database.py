"""Loading CAN databases (any format cantools reads: DBC, KCD, SYM, ARXML)
and looking messages up across several files.

Errors are :class:`~monitor.errors.DatabaseError` naming the file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

from monitor.errors import DatabaseError

__all__ = ["load_database", "CanDatabase", "message_attribute", "e2e_attributes"]


@lru_cache(maxsize=32)
def _load_cached(path: str, mtime_ns: int, strict: bool) -> Database:
    try:
        db = cantools.database.load_file(path, strict=strict)
    except Exception as exc:  # cantools raises many types for bad files
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DatabaseError(
            f"{path}: cannot load CAN database ({text}); expected a database cantools reads (.dbc, .kcd, .sym, .arxml)"
        ) from None
    if not isinstance(db, Database):
        raise DatabaseError(f"{path}: not a CAN database (cantools loaded a {type(db).__name__}); expected CAN messages")
    return db


def load_database(path: str | os.PathLike[str], *, strict: bool = True) -> Database:
    """Load one database file; loads are cached per (path, mtime, strict)."""
    p = Path(path)
    try:
        mtime = p.stat().st_mtime_ns
    except FileNotFoundError:
        raise DatabaseError(f"{path}: no such CAN database file; expected a .dbc/.kcd/.sym/.arxml file") from None
    except OSError as exc:
        raise DatabaseError(f"{path}: cannot read CAN database ({exc})") from None
    return _load_cached(str(p.resolve()), mtime, strict)


def message_attribute(message: Message, name: str) -> int | float | str | None:
    """Value of a DBC message attribute (enum attributes as their choice
    string), or None when the message has none (or is not from a DBC)."""
    dbc = getattr(message, "dbc", None)
    if dbc is None or not dbc.attributes or name not in dbc.attributes:
        return None
    attr = dbc.attributes[name]
    value: int | float | str | None = attr.value
    definition = getattr(attr, "definition", None)
    if definition is not None and getattr(definition, "type_name", None) == "ENUM" and isinstance(value, int):
        choices = definition.choices or []
        return choices[value] if 0 <= value < len(choices) else None
    return value


def e2e_attributes(message: Message) -> tuple[str | None, int | None]:
    """(profile, data ID) from the attributes E2EProfile / E2EDataID of
    dbc/stabmon.dbc, or from an ARXML message's AUTOSAR E2E properties."""
    profile = message_attribute(message, "E2EProfile")
    data_id = message_attribute(message, "E2EDataID")
    autosar = getattr(message, "autosar", None)
    e2e = getattr(autosar, "e2e", None) if autosar is not None else None
    if e2e is not None:
        category = str(getattr(e2e, "category", "") or "")
        if "1" in category and profile is None:
            profile = "P01"
        ids = getattr(e2e, "data_ids", None)
        if ids and data_id is None:
            data_id = int(ids[0])
    if not isinstance(data_id, int) or (data_id == 0 and profile != "P01"):
        data_id = None  # a data ID is an integer; 0 without profile 1 means none
    return (str(profile) if profile is not None else None), data_id


@dataclass(frozen=True)
class LocatedMessage:
    message: Message
    file: str


class CanDatabase:
    """Several databases seen as one: messages by name (first file wins for
    duplicates; :meth:`duplicates` lists them) and by frame ID."""

    def __init__(self, files: list[tuple[str, Database]]):
        self.files = [f for f, _ in files]
        self.databases = [db for _, db in files]
        self._by_name: dict[str, LocatedMessage] = {}
        self._dups: dict[str, list[str]] = {}
        for file, db in files:
            for msg in db.messages:
                if msg.name in self._by_name:
                    self._dups.setdefault(msg.name, [self._by_name[msg.name].file]).append(file)
                    continue
                self._by_name[msg.name] = LocatedMessage(msg, file)

    @classmethod
    def load(cls, paths: list[str] | tuple[str, ...], *, strict: bool = True) -> CanDatabase:
        return cls([(str(p), load_database(p, strict=strict)) for p in paths])

    def message(self, name: str) -> Message | None:
        located = self._by_name.get(name)
        return located.message if located else None

    def file_of(self, name: str) -> str | None:
        located = self._by_name.get(name)
        return located.file if located else None

    def message_names(self) -> list[str]:
        return list(self._by_name)

    def duplicates(self) -> dict[str, list[str]]:
        return dict(self._dups)

    @property
    def messages(self) -> list[Message]:
        return [m.message for m in self._by_name.values()]
