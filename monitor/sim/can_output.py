"""The simulated car's CAN edge: which frames are due when (each message's
cycle time from the database, a fixed phase per message), encoding them
(DBC scaling with rounding to the raw resolution, sensor saturation at the
signal's range, alive counter and E2E Profile 1 CRC), reading the monitor's
MonitorCommand back (CRC checked) and writing candump logs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

import can

from monitor.busio.bitcodec import FieldLayout, byte_aligned_index
from monitor.busio.crc import e2e_p01_crc
from monitor.busio.database import e2e_attributes, load_database
from monitor.errors import DatabaseError
from monitor.sim.excitation import MonitorVerdict
from monitor.sim.vehicle_messages import DEFAULT_MESSAGES, INS_MESSAGE, BusSample, MessageContent

__all__ = ["MessageEncoder", "CarFrameSource", "MonitorCommandReader", "write_candump"]


class MessageEncoder:
    """Encodes one database message from physical values: raw =
    round((value - offset) / scale), saturated at the signal's [minimum,
    maximum]; the counter signal (``*_Counter``) advances per frame
    (modulo 15 for E2E Profile 1, 16 for a plain counter) and the CRC byte
    (``*_CRC``) is the Profile 1 CRC over the data ID and the other bytes."""

    def __init__(self, message, file: str):
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.is_extended = message.is_extended_frame
        profile, data_id = e2e_attributes(message)
        self.profile = profile
        self.data_id = data_id
        self.counter = None
        self.crc_index = None
        self.fields: dict[str, tuple[FieldLayout, float, float, int, int]] = {}
        for sig in message.signals:
            if sig.name.endswith("_CRC") and profile == "P01":
                self.crc_index = byte_aligned_index(sig)
                if self.crc_index is None:
                    raise DatabaseError(f"{file}: {message.name}.{sig.name}: CRC must be one byte-aligned byte")
                continue
            layout = FieldLayout.from_signal(sig, self.length)
            raw_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
            raw_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
            lo = sig.minimum if sig.minimum is not None else raw_lo * layout.scale + layout.offset
            hi = sig.maximum if sig.maximum is not None else raw_hi * layout.scale + layout.offset
            if sig.name.endswith("_Counter"):
                self.counter = layout
                continue
            self.fields[sig.name] = (layout, float(lo), float(hi), raw_lo, raw_hi)
        self.modulus = 15 if profile == "P01" else 16
        self._count = 0

    def encode(self, values: dict[str, float], timestamp: float, channel: str | None = None) -> can.Message:
        """A frame with ``values`` (physical, DBC units; missing signals 0)."""
        le = be = 0
        for name, (layout, lo, hi, raw_lo, raw_hi) in self.fields.items():
            v = values.get(name, 0.0)
            if v != v:  # NaN: sensor has nothing; send the lowest value (not expected from the simulator)
                v = lo
            v = lo if v < lo else (hi if v > hi else v)
            raw = int(math.floor((v - layout.offset) / layout.scale + 0.5))
            raw = (raw_lo if raw < raw_lo else (raw_hi if raw > raw_hi else raw)) & layout.mask
            if layout.big_endian:
                be |= raw << layout.shift
            else:
                le |= raw << layout.shift
        if self.counter is not None:
            le, be = self.counter.insert(le, be, self._count)
            self._count = (self._count + 1) % self.modulus
        n = self.length
        if be:
            le ^= int.from_bytes(be.to_bytes(n, "big"), "little")
        data = bytearray(le.to_bytes(n, "little"))
        if self.crc_index is not None:
            data[self.crc_index] = e2e_p01_crc(self.data_id, data, self.crc_index)
        return can.Message(timestamp=timestamp, arbitration_id=self.frame_id, is_extended_id=self.is_extended,
                           dlc=n, data=data, channel=channel)


class CarFrameSource:
    """The car's transmit schedule over a database: every message of
    :data:`DEFAULT_MESSAGES` (plus the INS one when asked) at its cycle time,
    at a fixed phase so no two messages share a millisecond (the first at
    1 ms, the next at 2 ms, ...; phases wrap within each period)."""

    def __init__(self, database: str | Path, control_period_s: float, *, include_ins: bool = False,
                 include_friction: bool = True, channel: str | None = "can0",
                 messages: Iterable[MessageContent] = DEFAULT_MESSAGES):
        db = load_database(database)
        contents = [m for m in messages if include_friction or m.name != "FrictionEstimate"]
        if include_ins:
            contents.append(INS_MESSAGE)
        self.channel = channel
        self.schedule: list[tuple[MessageContent, MessageEncoder, float, float]] = []
        for i, content in enumerate(contents):
            try:
                message = db.get_message_by_name(content.name)
            except KeyError:
                raise DatabaseError(f"{database}: the simulator needs message {content.name}; the database has none") from None
            if not message.cycle_time:
                raise DatabaseError(f"{database}: message {content.name} has no cycle time (GenMsgCycleTime)")
            period = message.cycle_time / 1000.0
            phase = ((i + 1) * 1e-3) % period or period
            self.schedule.append((content, MessageEncoder(message, str(database)), period, phase))
        self.period = control_period_s

    def due(self, t_start: float, t_end: float) -> list[tuple[float, MessageContent]]:
        """(frame time [s], message) for every frame due in (t_start, t_end]."""
        out = []
        eps = 1e-9
        for content, _enc, period, phase in self.schedule:
            n = math.floor((t_start - phase + eps) / period) + 1
            t = phase + n * period
            while t <= t_end + eps:
                if t > t_start + eps:
                    out.append((t, content))
                t += period
        out.sort(key=lambda x: x[0])
        return out

    def encode(self, content: MessageContent, sample: BusSample, timestamp: float) -> can.Message:
        for c, enc, _p, _ph in self.schedule:
            if c is content:
                return enc.encode(c.signals(sample), timestamp, self.channel)
        raise KeyError(content.name)

    def encoder(self, name: str) -> MessageEncoder:
        for c, enc, _p, _ph in self.schedule:
            if c.name == name:
                return enc
        raise KeyError(name)


class MonitorCommandReader:
    """Reads MonitorCommand frames the way the excitation controller must:
    the right ID and length, a good E2E Profile 1 CRC, a known Command value."""

    def __init__(self, database: str | Path, message_name: str = "MonitorCommand"):
        db = load_database(database)
        try:
            self.message = db.get_message_by_name(message_name)
        except KeyError:
            raise DatabaseError(f"{database}: no message {message_name}; the simulator needs the monitor's command") from None
        self.frame_id = self.message.frame_id
        profile, self.data_id = e2e_attributes(self.message)
        self.crc_index = None
        for sig in self.message.signals:
            if sig.name.endswith("_CRC") and profile == "P01":
                self.crc_index = byte_aligned_index(sig)
            if sig.name == "Command":
                self.command = FieldLayout.from_signal(sig, self.message.length)

    def read(self, msg: can.Message) -> MonitorVerdict | None:
        """The verdict of a good MonitorCommand frame, else None."""
        if msg.arbitration_id != self.frame_id or msg.is_error_frame or len(msg.data) != self.message.length:
            return None
        data = bytes(msg.data)
        if self.crc_index is not None and data[self.crc_index] != e2e_p01_crc(self.data_id, data, self.crc_index):
            return None
        raw = self.command.raw(int.from_bytes(data, "little"), int.from_bytes(data, "big"))
        try:
            return MonitorVerdict(raw)
        except ValueError:
            return None


def write_candump(frames: Iterable[can.Message], path: str | Path, channel: str = "can0") -> int:
    """Write frames as a candump -L log (``(timestamp) can0 123#DEADBEEF``)
    with python-can's writer; returns the number of frames."""
    n = 0
    writer = can.CanutilsLogWriter(str(path), channel=channel)
    try:
        for msg in frames:
            writer.on_message_received(msg)
            n += 1
    finally:
        writer.stop()
    return n
