"""Integer codes by name for compiled code: the slots of a vector
(``out[E.slip_rr]``) and status codes (``F.CRC_ERROR``), which numba
compiles in as constants.

The names come from a definition elsewhere (a dataclass's fields, an Enum's
members, a tuple of signal names), so the codes are made at import from it,
never listed a second time; a type checker cannot list them either, and
:class:`Codes` types them as what they are: ints by name.
"""

from __future__ import annotations

import enum
from collections import namedtuple
from collections.abc import Iterable
from typing import Protocol, cast

__all__ = ["Codes", "SlotEnum", "code_tuple", "slot_enum"]


class Codes(Protocol):
    """Codes 0..n-1 by name, as attributes."""

    def __getattr__(self, name: str) -> int: ...

    def __len__(self) -> int: ...


class SlotEnum(Codes, Protocol):
    """Codes by name as an IntEnum class: also ``E["name"]``."""

    def __getitem__(self, name: str) -> int: ...


def code_tuple(type_name: str, names: Iterable[str]) -> Codes:
    """A namedtuple of the codes 0..n-1 named ``names``: numba reads its
    fields as integer constants, also as indices into constant tuples."""
    names = list(names)
    return cast(Codes, namedtuple(type_name, names)(*range(len(names))))


def slot_enum(type_name: str, names: Iterable[str], module: str) -> SlotEnum:
    """An IntEnum ``type_name`` whose members ``names`` are 0..n-1 (array
    slots; numba compiles the members in as constants)."""
    return cast(SlotEnum, enum.IntEnum(type_name, [(n, i) for i, n in enumerate(names)], module=module))
