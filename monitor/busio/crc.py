"""CRC8 SAE J1850 (polynomial 0x1D) and its use in AUTOSAR E2E Profile 1.

Profile 1 computes the CRC over the 16-bit data ID (low byte, then high byte)
followed by the payload without the CRC byte, with start value 0x00 and no
final XOR (AUTOSAR calls Crc_CalculateCRC8 with start 0x00 ^ 0xFF and XORs
the result with 0xFF, which cancels the function's own 0xFF start and final
XOR). The plain SAE J1850 CRC8 (start 0xFF, final XOR 0xFF; check value of
b"123456789" is 0x4B) is :func:`crc8_sae_j1850`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba.extending import register_jitable

POLY_SAE_J1850 = 0x1D


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


#: CRC8 table for polynomial 0x1D (MSB first, no reflection)
CRC8_TABLE: tuple[int, ...] = _make_table(POLY_SAE_J1850)


def crc8_update(crc: int, data: bytes | bytearray | memoryview) -> int:
    """Feed ``data`` into a running CRC8 (poly 0x1D) register ``crc``."""
    table = CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc


def crc8_sae_j1850(data: bytes) -> int:
    """SAE J1850 CRC8: poly 0x1D, start 0xFF, final XOR 0xFF."""
    return crc8_update(0xFF, data) ^ 0xFF


def e2e_p01_start(data_id: int) -> int:
    """Profile 1 CRC register after the data ID (low byte, then high byte)
    with start 0x00; the decoder precomputes this once per message."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E data ID {data_id} outside 0..65535")
    table = CRC8_TABLE
    crc = table[data_id & 0xFF]
    return table[crc ^ (data_id >> 8)]


@register_jitable
def e2e_p01_payload(crc: int, payload: Sequence[int] | np.ndarray, length: int, crc_index: int,
                    table: Sequence[int] | np.ndarray) -> int:
    """The Profile 1 CRC register ``crc`` (after the data ID) fed with the
    first ``length`` bytes of ``payload`` except the CRC byte at
    ``crc_index``; ``table``: CRC8_TABLE (numba compiles this function into
    the replay's block path, which passes the table as an array)."""
    for i in range(length):
        if i != crc_index:
            crc = table[crc ^ payload[i]]
    return crc


def e2e_p01_crc(data_id: int, payload: bytes | bytearray, crc_index: int) -> int:
    """Profile 1 CRC of ``payload`` whose CRC byte sits at ``crc_index``: over
    the data ID low byte, high byte, then every payload byte except the CRC."""
    return e2e_p01_payload(e2e_p01_start(data_id), payload, len(payload), crc_index, CRC8_TABLE)
