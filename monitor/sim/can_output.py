"""The simulated car's CAN edge: which frames are due when (each message's
cycle time from the database, a fixed phase per message), encoding them with
the project's :class:`monitor.busio.encoder.FrameEncoder` (DBC scaling
rounded to the raw resolution, values saturated at the signal's range, as a
sensor saturates; alive counter and E2E Profile 1 CRC), reading the
monitor's MonitorCommand back (CRC checked) and writing candump logs.
"""

from __future__ import annotations

import gzip
import math
from collections.abc import Iterable
from pathlib import Path

import can

from monitor.busio.bitcodec import FieldLayout
from monitor.busio.crc import e2e_p01_crc
from monitor.busio.database import load_database
from monitor.busio.encoder import FrameEncoder
from monitor.busio.outputs import Command
from monitor.errors import DatabaseError
from monitor.sim.vehicle_messages import DEFAULT_MESSAGES, INS_MESSAGE, BusSample, MessageContent

__all__ = ["CarFrameSource", "MonitorCommandReader", "write_candump", "write_candump_gz", "write_log"]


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
        self.encoder = FrameEncoder(db)
        self.schedule: list[tuple[MessageContent, float, float]] = []
        self._ranges: dict[str, dict[str, tuple[float, float]]] = {}
        for i, content in enumerate(contents):
            try:
                message = db.get_message_by_name(content.name)
            except KeyError:
                raise DatabaseError(f"{database}: the simulator needs message {content.name}; the database has none") from None
            if not message.cycle_time:
                raise DatabaseError(f"{database}: message {content.name} has no cycle time (GenMsgCycleTime)")
            period = message.cycle_time / 1000.0
            phase = ((i + 1) * 1e-3) % period or period
            self.schedule.append((content, period, phase))
            self._ranges[content.name] = {
                sig.name: (sig.minimum if sig.minimum is not None else -math.inf,
                           sig.maximum if sig.maximum is not None else math.inf)
                for sig in message.signals
            }
        self.period = control_period_s

    def due(self, t_start: float, t_end: float) -> list[tuple[float, MessageContent]]:
        """(frame time [s], message) for every frame due in (t_start, t_end]."""
        out = []
        eps = 1e-9
        for content, period, phase in self.schedule:
            n = math.floor((t_start - phase + eps) / period) + 1
            t = phase + n * period
            while t <= t_end + eps:
                if t > t_start + eps:
                    out.append((t, content))
                t += period
        out.sort(key=lambda x: x[0])
        return out

    def encode(self, content: MessageContent, sample: BusSample, timestamp: float) -> can.Message:
        """The frame of ``content`` for ``sample`` (values saturated at the
        database ranges; counter and CRC by the FrameEncoder)."""
        ranges = self._ranges[content.name]
        values = {}
        for name, v in content.signals(sample).items():
            lo, hi = ranges[name]
            values[name] = lo if v < lo else (hi if v > hi else v)  # a sensor saturates at its range
        msg = self.encoder.encode(content.name, values, timestamp=timestamp, strict=False)
        msg.channel = self.channel
        return msg


class MonitorCommandReader:
    """Reads MonitorCommand frames the way the excitation controller must:
    the right ID and length, a good E2E Profile 1 CRC, a known Command value;
    with ``key`` (an authenticated command message such as
    MonitorCommandSecured) also a MAC that verifies and a fresh freshness
    value, the reference receiver of monitor.busio.secoc."""

    def __init__(self, database: str | Path, message_name: str = "MonitorCommand", key: bytes | None = None,
                 freshness_window: int = 16):
        encoder = FrameEncoder(load_database(database))
        try:
            self.message = encoder.message(message_name)
        except DatabaseError:
            raise DatabaseError(f"{database}: no message {message_name}; the simulator needs the monitor's command") from None
        self.frame_id = self.message.frame_id
        protection = encoder.protection(message_name)
        self.crc_index = protection.crc_byte
        self.data_id = protection.data_id
        try:
            self.command = FieldLayout.from_signal(self.message.get_signal_by_name("Command"), self.message.length)
        except KeyError:
            raise DatabaseError(f"{database}: {message_name} has no signal Command") from None
        self.authenticator = None
        if key is not None:
            from monitor.busio.database import e2e_attributes
            from monitor.busio.secoc import Authenticator, secured_layout

            layout, why = secured_layout(self.message)
            if layout is None:
                raise DatabaseError(f"{database}: {why}")
            data_id = e2e_attributes(self.message)[1]
            self.authenticator = Authenticator(key, self.message.frame_id if data_id is None else data_id, layout,
                                               freshness_window)

    def read(self, msg: can.Message) -> Command | None:
        """The verdict of a good MonitorCommand frame, else None."""
        if msg.arbitration_id != self.frame_id or msg.is_error_frame or len(msg.data) != self.message.length:
            return None
        data = bytes(msg.data)
        if (
            self.crc_index is not None
            and self.data_id is not None
            and data[self.crc_index] != e2e_p01_crc(self.data_id, data, self.crc_index)
        ):
            return None
        if self.authenticator is not None and not self.authenticator.verify(data).good:
            return None  # forged, replayed or stale
        raw = self.command.raw(int.from_bytes(data, "little"), int.from_bytes(data, "big"))
        try:
            return Command(raw)
        except ValueError:
            return None


def _write_all(writer, frames: Iterable[can.Message]) -> int:
    """Hand every frame to a python-can writer, stop it; returns the count."""
    n = 0
    try:
        for msg in frames:
            writer.on_message_received(msg)
            n += 1
    finally:
        writer.stop()
    return n


def write_candump(frames: Iterable[can.Message], path: str | Path, channel: str = "can0") -> int:
    """Write frames as a candump -L log (``(timestamp) can0 123#DEADBEEF``)
    with python-can's writer; returns the number of frames."""
    return _write_all(can.CanutilsLogWriter(str(path), channel=channel), frames)


def write_candump_gz(frames: Iterable[can.Message], path: Path, compresslevel: int = 9) -> None:
    """Write frames as a gzip-compressed candump -L log with mtime 0, so the
    same run gives the same bytes."""
    plain = path.with_name(f".{path.name}.tmp")
    write_candump(frames, plain)
    with open(plain, "rb") as src, gzip.GzipFile(path, "wb", mtime=0, compresslevel=compresslevel) as dst:
        dst.write(src.read())
    plain.unlink()


def write_log(frames: Iterable[can.Message], path: str | Path, channel: str = "can0") -> int:
    """Write frames in the format the suffix names: candump -L for ``.log``
    and ``.candump``, else python-can's Logger (.asc, .blf, .csv, .trc, ...;
    ValueError for a suffix it does not know). Returns the number of frames."""
    path = str(path)
    if path.endswith((".log", ".candump")):
        return write_candump(frames, path, channel)
    return _write_all(can.Logger(path), frames)
