"""The send side of the bus edge: database messages from physical values,
with alive counter and CRC filled in.

:class:`FrameEncoder` encodes any message of a database by name from a dict
of physical values in the database's units (missing signals take 0 clipped
into their range), advances the message's alive counter (modulo its modulus:
15 under E2E Profile 1, 16 for a plain 4-bit counter) and writes the E2E
Profile 1 CRC. The simulator uses it for the car's input frames, the daemon
(through monitor.busio.outputs) for the monitor's own frames.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import can
from cantools.database.can import Database, Message, Signal

from monitor.busio.bitcodec import FieldLayout
from monitor.busio.config import SupervisionDefaults
from monitor.busio.crc import CRC8_TABLE, e2e_p01_payload, e2e_p01_start
from monitor.busio.database import CanDatabase
from monitor.busio.mapping import ProtectionSpec, ResolvedMapping, protection_for, resolve_mapping
from monitor.errors import DatabaseError

if TYPE_CHECKING:
    from monitor.config.model import StabmonConfig

__all__ = ["FrameEncoder"]


class _Entry:
    __slots__ = ("message", "protection", "counter", "defaults", "next_counter", "names", "plan", "length",
                 "frame_id", "extended", "crc_start", "crc_byte", "mixed")

    def __init__(self, message: Message, protection: ProtectionSpec, frame_id: int | None = None):
        self.message = message
        self.protection = protection
        self.counter = FieldLayout.from_signal(protection.counter, message.length) if protection.counter is not None else None
        self.defaults = {s.name: _default_value(s) for s in message.signals}
        self.names = frozenset(self.defaults)
        self.next_counter = 0
        self.length = message.length
        self.frame_id = message.frame_id if frame_id is None else frame_id
        self.extended = bool(message.is_extended_frame)
        if protection.crc_byte is not None and protection.data_id is not None:
            self.crc_start: int | None = e2e_p01_start(protection.data_id)
            self.crc_byte: int | None = protection.crc_byte
        else:
            self.crc_start = None
            self.crc_byte = None
        self.plan = _fast_plan(message)
        self.mixed = self.plan is not None and any(f[2] for f in self.plan)

    def take_counter(self, counter: int | None) -> int:
        """The alive counter of the next frame (``counter``, else the running
        one), the running one advanced past it."""
        c = self.next_counter if counter is None else int(counter)
        self.next_counter = (c + 1) % self.protection.modulus
        return c

    def write_crc(self, data: bytearray, corrupt: bool) -> None:
        """The E2E Profile 1 CRC into its byte of ``data`` (inverted when ``corrupt``), if protected."""
        k = self.crc_byte
        if self.crc_start is not None and k is not None:
            crc = e2e_p01_payload(self.crc_start, data, self.length, k, CRC8_TABLE)
            data[k] = crc ^ 0xFF if corrupt else crc


def _fast_plan(message: Message) -> tuple[tuple[Any, ...], ...] | None:
    """Per signal (name, conversion, big_endian, shift, mask, lo, hi, raw_lo,
    raw_hi, default) for packing without cantools; None where cantools must
    encode (multiplexed messages, IEEE float signals)."""
    if message.is_multiplexed():
        return None
    plan = []
    for sig in message.signals:
        if getattr(sig.conversion, "is_float", False):
            return None
        try:
            lay = FieldLayout.from_signal(sig, message.length)
        except ValueError:
            return None
        lo = sig.minimum - abs(sig.conversion.scale) * 1e-6 if sig.minimum is not None else -math.inf
        hi = sig.maximum + abs(sig.conversion.scale) * 1e-6 if sig.maximum is not None else math.inf
        if sig.is_signed:
            raw_lo, raw_hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
        else:
            raw_lo, raw_hi = 0, (1 << sig.length) - 1
        plan.append((sig.name, sig.conversion.numeric_scaled_to_raw, lay.big_endian, lay.shift, lay.mask, lo, hi,
                     raw_lo, raw_hi, _default_value(sig)))
    return tuple(plan)


def _default_value(signal: Signal) -> float:
    lo = signal.minimum if signal.minimum is not None else float("-inf")
    hi = signal.maximum if signal.maximum is not None else float("inf")
    return min(max(0.0, lo), hi)


class FrameEncoder:
    """Encode messages of ``database`` by name with counter and CRC.

    ``protection`` maps message names to :class:`ProtectionSpec`; messages not
    in it take the protection the database's attributes declare (E2EProfile /
    E2EDataID in dbc/stabmon.dbc), else none.
    """

    def __init__(self, database: Database | CanDatabase, protection: Mapping[str, ProtectionSpec] | None = None,
                 frame_ids: Mapping[str, int] | None = None):
        self.database = database if isinstance(database, CanDatabase) else CanDatabase([("<database>", database)])
        self._protection = dict(protection or {})
        self._frame_ids = dict(frame_ids or {})
        self._entries: dict[str, _Entry] = {}

    @classmethod
    def from_config(cls, cfg: StabmonConfig, mapping: ResolvedMapping | None = None, *, outputs: bool = False) -> FrameEncoder:
        """Encoder for the config's input databases (the simulator's side), or
        with ``outputs=True`` for its output database (the monitor's side), with
        the protection the config's mapping sets."""
        m = mapping if mapping is not None else resolve_mapping(cfg)
        specs = m.outputs if outputs else m.messages
        return cls(m.output_database if outputs else m.database, {n: s.protection for n, s in specs.items()},
                   {n: s.frame_id for n, s in specs.items()})

    def _entry(self, name: str) -> _Entry:
        entry = self._entries.get(name)
        if entry is None:
            message = self.database.message(name)
            if message is None:
                raise DatabaseError(f"{', '.join(self.database.files)}: no message {name!r} to encode")
            prot = self._protection.get(name)
            if prot is None:
                problems: list[tuple[str, str]] = []
                prot = protection_for(message, None, SupervisionDefaults(), name, problems)
            entry = _Entry(message, prot, self._frame_ids.get(name))
            self._entries[name] = entry
        return entry

    def message(self, name: str) -> Message:
        return self._entry(name).message

    def protection(self, name: str) -> ProtectionSpec:
        return self._entry(name).protection

    def encode(self, name: str, values: Mapping[str, Any] | None = None, *, counter: int | None = None,
               timestamp: float = 0.0, strict: bool = True, corrupt_crc: bool = False) -> can.Message:
        """Frame of message ``name`` from physical ``values`` (database units;
        choice names allowed). ``counter`` overrides the alive counter (else it
        advances by one per call); ``strict=False`` lets values outside the
        database range through (saturated to the field); ``corrupt_crc`` writes
        a wrong CRC (fault injection)."""
        entry = self._entries.get(name)
        if entry is None:
            entry = self._entry(name)
        if entry.plan is not None and strict:
            packed = self._pack(entry, values, counter, corrupt_crc)
            if packed is not None:
                return can.Message(arbitration_id=entry.frame_id, is_extended_id=entry.extended, data=packed,
                                   dlc=entry.length, timestamp=timestamp, is_fd=entry.length > 8)
        message = entry.message
        full = dict(entry.defaults)
        if values:
            unknown = [k for k in values if k not in full]
            if unknown:
                raise DatabaseError(f"message {name} has no signal {unknown[0]!r}; expected one of: {', '.join(full)}")
            full.update(values)
        if message.is_multiplexed():
            full = self._multiplexed_selection(message, full)
        if strict:
            data = bytearray(message.encode(full, scaling=True, strict=True))
        else:
            data = bytearray(self._encode_saturated(message, full))
        n = len(data)
        if entry.counter is not None:
            le, be = entry.counter.insert(int.from_bytes(data, "little"), int.from_bytes(data, "big"),
                                          entry.take_counter(counter))
            data = bytearray(be.to_bytes(n, "big") if entry.counter.big_endian else le.to_bytes(n, "little"))
        entry.write_crc(data, corrupt_crc)
        return can.Message(arbitration_id=self._frame_ids.get(name, message.frame_id), is_extended_id=bool(message.is_extended_frame),
                           data=bytes(data), dlc=n, timestamp=timestamp, is_fd=n > 8)

    @staticmethod
    def _pack(entry: _Entry, values: Mapping[str, Any] | None, counter: int | None, corrupt_crc: bool) -> bytes | None:
        """The payload by shift and mask, bit-identical to cantools' strict
        encoding followed by counter and CRC (the tests compare them); None
        when a value needs cantools (a choice name, a value outside its range:
        cantools then names the problem)."""
        if values is None:
            values = {}
        elif not entry.names.issuperset(values):
            return None  # cantools' path names the unknown signal
        assert entry.plan is not None  # the caller's condition
        le = be = 0
        get = values.get
        for name, to_raw, big, shift, mask, lo, hi, raw_lo, raw_hi, default in entry.plan:
            v = get(name, default)
            if v.__class__ is not float and v.__class__ is not int:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    return None
            if not lo <= v <= hi:  # also NaN
                return None
            r = to_raw(v)
            if r < raw_lo or r > raw_hi:
                return None
            if big:
                be |= (r & mask) << shift
            else:
                le |= (r & mask) << shift
        if entry.counter is not None:
            le, be = entry.counter.insert(le, be, entry.take_counter(counter))
        n = entry.length
        if entry.mixed:
            data = bytearray((int.from_bytes(le.to_bytes(n, "little"), "big") | be).to_bytes(n, "big"))
        else:
            data = bytearray(le.to_bytes(n, "little"))
        entry.write_crc(data, corrupt_crc)
        return bytes(data)

    @staticmethod
    def _multiplexed_selection(message: Message, values: dict[str, Any]) -> dict[str, Any]:
        """Only the signals of the multiplexed variant the values select."""
        out = {}
        for sig in message.signals:
            ids = sig.multiplexer_ids
            if ids is None:
                out[sig.name] = values[sig.name]
                continue
            mux = sig.multiplexer_signal
            assert mux is not None  # a multiplexed signal names its multiplexer
            selector = values.get(mux)
            if isinstance(selector, str):
                selector = message.get_signal_by_name(mux).choice_to_number(selector)
            if selector is not None and int(selector) in ids:
                out[sig.name] = values[sig.name]
        return out

    @staticmethod
    def _encode_saturated(message: Message, values: Mapping[str, Any]) -> bytes:
        """Encode without range checks: each value is saturated to its field."""
        raw = {}
        for sig in message.signals:
            if sig.name not in values:
                continue
            v = values[sig.name]
            if isinstance(v, str):
                v = sig.choice_to_number(v) * sig.scale + sig.offset if sig.choices else 0
            r = round((float(v) - sig.offset) / sig.scale)
            lo, hi = (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (0, (1 << sig.length) - 1)
            raw[sig.name] = int(min(max(r, lo), hi))
        return message.encode(raw, scaling=False, strict=False)
