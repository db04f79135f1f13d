"""Precompiled signal extraction: shift-and-mask on the payload read as one
integer, for the decoder's per-frame hot path.

A little-endian (Intel) signal of ``length`` bits starting at bit ``start``
is ``(int.from_bytes(data, 'little') >> start) & mask``. A big-endian
(Motorola) signal's ``start`` is its most significant bit in DBC numbering
(byte = start // 8, bit = start % 8); in ``int.from_bytes(data, 'big')`` of an
n-byte payload that bit sits at position (n - 1 - byte) * 8 + bit, so the
signal's least significant bit is at that position minus (length - 1).
Signed signals are two's complement. The physical value is raw * scale + offset,
as cantools computes it with ``decode_choices=False``. The tests check this
against cantools on random payloads.

:func:`signed`, :func:`qualifier_ok`, :func:`field_value` and
:func:`field_check` are the rules from a field's raw bits to its value and
status; the decoder calls them per frame and numba compiles the same
definitions into the replay's block path (monitor.busio.block_decoder),
which reads the raw bits from the payload's bytes instead of one integer.
"""

from __future__ import annotations

from collections.abc import Container
from dataclasses import dataclass

from cantools.database.can import Signal
from numba.extending import register_jitable

from monitor.busio.supervision import S

#: the field statuses' codes as module constants (read per field; numba compiles them in)
_OK, _RANGE, _INVALID = S.OK, S.RANGE, S.INVALID


@register_jitable
def signed(v: int, sign_bit: int) -> int:
    """The value of the raw bits ``v`` of a field: two's complement when
    ``sign_bit`` (1 << (length - 1)) is set for a signed field, 0 for an
    unsigned one."""
    if sign_bit and v & sign_bit:
        return v - (sign_bit << 1)
    return v


@register_jitable
def qualifier_ok(v: int, sign_bit: int, ok_values: Container[int]) -> bool:
    """The qualifier field with raw bits ``v`` says the value is valid: its
    value is among ``ok_values``."""
    return signed(v, sign_bit) in ok_values


@register_jitable
def field_check(phys: float, lo: float, hi: float, a: float, b: float, qualified: bool) -> tuple[float, int, bool]:
    """A mapped field of a frame from its physical value: its status code
    (monitor.busio.supervision.S), INVALID when its qualifier says invalid,
    else RANGE when the value lies outside [lo, hi], else OK; and the value
    in SI units, phys * a + b (the mapping's linear map). Returns (SI value,
    status code, out of range)."""
    out = phys < lo or phys > hi
    code = _INVALID if not qualified else (_RANGE if out else _OK)
    return phys * a + b, code, out


@register_jitable
def field_value(v: int, sign_bit: int, scale: float, offset: float, lo: float, hi: float, a: float, b: float,
                qualified: bool) -> tuple[float, int, bool]:
    """:func:`field_check` of the field with raw bits ``v``: its physical
    value is signed(v) * scale + offset (cantools' scaling)."""
    return field_check(signed(v, sign_bit) * scale + offset, lo, hi, a, b, qualified)


@dataclass(frozen=True, slots=True)
class FieldLayout:
    """Where one signal sits in an n-byte payload and how it scales."""

    name: str
    big_endian: bool
    shift: int  #: position of the signal's LSB in the payload integer
    mask: int
    sign_bit: int  #: 1 << (length - 1) for signed signals, 0 for unsigned
    scale: float
    offset: float

    @classmethod
    def from_signal(cls, signal: Signal, payload_length: int) -> FieldLayout:
        if getattr(signal.conversion, "is_float", False):
            raise ValueError(f"signal {signal.name} is an IEEE float; not supported by shift/mask extraction")
        length = signal.length
        if signal.byte_order == "little_endian":
            shift = signal.start
            big = False
        else:
            byte, bit = divmod(signal.start, 8)
            msb = (payload_length - 1 - byte) * 8 + bit
            shift = msb - (length - 1)
            big = True
        if shift < 0 or shift + length > payload_length * 8:
            raise ValueError(f"signal {signal.name} does not fit a {payload_length}-byte payload")
        return cls(
            name=signal.name,
            big_endian=big,
            shift=shift,
            mask=(1 << length) - 1,
            sign_bit=(1 << (length - 1)) if signal.is_signed else 0,
            scale=float(signal.scale),
            offset=float(signal.offset),
        )

    def bits(self, le: int, be: int) -> int:
        """The field's raw bits (unsigned) from the payload's integers."""
        return ((be if self.big_endian else le) >> self.shift) & self.mask

    def raw(self, le: int, be: int) -> int:
        """Raw (signed where the signal is signed) integer value."""
        return signed(self.bits(le, be), self.sign_bit)

    def physical(self, le: int, be: int) -> float:
        return self.raw(le, be) * self.scale + self.offset

    def insert(self, le: int, be: int, raw: int) -> tuple[int, int]:
        """Return (le, be) payload integers with ``raw`` written into this field
        (only the integer of this field's byte order is changed)."""
        raw &= self.mask
        if self.big_endian:
            be = (be & ~(self.mask << self.shift)) | (raw << self.shift)
        else:
            le = (le & ~(self.mask << self.shift)) | (raw << self.shift)
        return le, be


def byte_aligned_index(signal: Signal) -> int | None:
    """Byte index of an 8-bit, byte-aligned signal (a CRC byte), else None."""
    if signal.length != 8:
        return None
    byte, bit = divmod(signal.start, 8)
    if signal.byte_order == "little_endian":
        return byte if bit == 0 else None
    return byte if bit == 7 else None
