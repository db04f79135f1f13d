"""A run of CAN frames as arrays (struct of arrays), the unit the compiled
log replay works on (monitor.busio.block_decoder, monitor.replay.logread).

One row per frame, in log order: receive time [s], arbitration ID, extended
ID flag, kind (data, remote or error frame), payload length [bytes] and the
payload itself, zero-padded to the block's width (8 bytes, or 64 when a CAN
FD frame is in the block).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import can
import numpy as np

__all__ = ["FrameBlock", "KIND_DATA", "KIND_REMOTE", "KIND_ERROR"]

KIND_DATA, KIND_REMOTE, KIND_ERROR = 0, 1, 2


@dataclass(frozen=True)
class FrameBlock:
    """Frames as arrays (module doc). All arrays have one row per frame."""

    t: np.ndarray  #: float64, receive timestamp [s]
    can_id: np.ndarray  #: uint32, arbitration ID (29 or 11 bits)
    extended: np.ndarray  #: bool, extended (29-bit) ID
    kind: np.ndarray  #: uint8, KIND_DATA / KIND_REMOTE / KIND_ERROR
    length: np.ndarray  #: int32, payload length [bytes] (DLC of a remote frame)
    data: np.ndarray  #: uint8 [n, 8 or 64], payload, zero-padded

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls, n: int, width: int = 8) -> FrameBlock:
        """A block of ``n`` zeroed rows to fill in."""
        return cls(np.zeros(n), np.zeros(n, np.uint32), np.zeros(n, np.bool_), np.zeros(n, np.uint8),
                   np.zeros(n, np.int32), np.zeros((n, width), np.uint8))

    @classmethod
    def from_messages(cls, messages: Iterable[can.Message]) -> FrameBlock:
        """The block of python-can messages (any number, in order)."""
        msgs = list(messages)
        n = len(msgs)
        kind = [KIND_ERROR if m.is_error_frame else (KIND_REMOTE if m.is_remote_frame else KIND_DATA) for m in msgs]
        payloads = [b"" if k != KIND_DATA else bytes(m.data) for m, k in zip(msgs, kind)]
        length = [m.dlc if k == KIND_REMOTE else len(p) for m, k, p in zip(msgs, kind, payloads)]
        width = 64 if any(x > 8 for x in length) else 8
        # a payload longer than CAN FD's 64 bytes (a corrupt record) keeps its length; its bytes stop at 64
        data = np.frombuffer(b"".join(p[:width].ljust(width, b"\0") for p in payloads), np.uint8)
        data = data.reshape(n, width).copy()
        return cls(np.array([m.timestamp for m in msgs], np.float64).reshape(n),
                   np.array([m.arbitration_id for m in msgs], np.uint32).reshape(n),
                   np.array([m.is_extended_id for m in msgs], np.bool_).reshape(n),
                   np.array(kind, np.uint8).reshape(n), np.array(length, np.int32).reshape(n), data)
