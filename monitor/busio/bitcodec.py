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
"""

from __future__ import annotations

from dataclasses import dataclass

from cantools.database.can import Signal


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

    def raw(self, le: int, be: int) -> int:
        """Raw (signed where the signal is signed) integer value."""
        v = ((be if self.big_endian else le) >> self.shift) & self.mask
        if self.sign_bit and v & self.sign_bit:
            v -= self.sign_bit << 1
        return v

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
