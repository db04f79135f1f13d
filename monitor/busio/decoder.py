"""The receive side of the bus edge: CAN frames -> canonical signals in SI
units with receive timestamps and per-signal validity.

:class:`SignalDecoder` keeps one precomputed plan per arbitration ID (only the
mapped signals, plus counter, CRC and qualifiers, compiled to shift/mask
extraction, monitor.busio.bitcodec) and a :class:`MessageSupervisor` per
message. ``feed(msg)`` runs per frame, never raises for any frame content
and makes each decoded signal's :class:`SignalValue`; ``snapshot(t)`` gives
the pipeline the :class:`SignalSnapshot` at cycle time t and only applies
each message's status at t (less work between a key frame and its decision).
Multiplexed messages and IEEE-float signals take cantools' decoder instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import can
from cantools.database.can import Signal

from monitor.busio.bitcodec import FieldLayout, field_check, field_value, qualifier_ok
from monitor.busio.crc import CRC8_TABLE, e2e_p01_payload, e2e_p01_start
from monitor.busio.derived import FUNCTIONS
from monitor.busio.mapping import MessageSpec, ResolvedMapping, SignalSpec, resolve_mapping
from monitor.busio.signals import CANONICAL_INDEX, CANONICAL_NAMES, SignalSnapshot, SignalStatus, SignalValue
from monitor.busio.supervision import (
    FRAME_CODE,
    FRAME_STATUSES,
    SIGNAL_STATUSES,
    F,
    FrameStatus,
    MessageSupervisor,
    bad_time,
    counter_check,
    length_error,
)

if TYPE_CHECKING:
    from monitor.busio.secoc import Authenticator
    from monitor.config.model import StabmonConfig

#: a derived signal's function of its inputs' values (monitor.busio.derived)
DerivedFunction = Callable[[Sequence[float]], float]

__all__ = ["SignalDecoder", "DecoderCounters", "MessageCounters", "derived_value"]

_NAN = float("nan")
_OK = SignalStatus.OK
_RANGE = SignalStatus.RANGE
_INVALID = SignalStatus.INVALID
_ALL_UNMAPPED = (SignalSnapshot._UNMAPPED,) * len(CANONICAL_NAMES)
_STATUSES = SIGNAL_STATUSES


@dataclass
class MessageCounters:
    """Frames of one message by classification."""

    received: int = 0
    accepted: int = 0
    lost: int = 0  #: frames missed according to the counter (OK_SOME_LOST jumps)
    timeouts: int = 0
    range_violations: int = 0
    qualifier_invalid: int = 0
    by_status: dict[str, int] = field(default_factory=dict)


@dataclass
class DecoderCounters:
    """Totals over all messages."""

    received: int = 0  #: frames of mapped messages
    accepted: int = 0  #: frames decoded into signals
    unknown: int = 0  #: frames whose ID is not mapped (ignored)
    ignored: int = 0  #: error and remote frames
    rejected: dict[str, int] = field(default_factory=dict)  #: by FrameStatus value
    lost: int = 0
    timeouts: int = 0
    range_violations: int = 0
    qualifier_invalid: int = 0
    messages: dict[str, MessageCounters] = field(default_factory=dict)


def derived_value(fn: DerivedFunction, inputs: Iterable[tuple[float, float, SignalStatus]]) -> SignalValue:
    """A derived signal from its inputs' (value, receive time [s], status at
    the cycle): the first input status that is not OK (INVALID for a
    non-finite result), the oldest input time (NaN if one is NaN)."""
    st = _OK
    ts = math.inf
    args = []
    for value, time, s in inputs:
        if s is not _OK and st is _OK:
            st = s
        args.append(value)
        ts = min(ts, time) if time == time else _NAN
    try:
        value = float(fn(args))
    except (ArithmeticError, ValueError):
        value = _NAN
    if st is _OK and not math.isfinite(value):
        st = _INVALID
    return SignalValue(value, ts if ts != math.inf else _NAN, st)


class FieldPlan:
    """One mapped signal of a message: where its bits sit (``layout``, and
    its qualifier's), its range and its linear map to SI (value = physical *
    a + b), and its last decoded value, receive time and status."""

    __slots__ = ("name", "signal", "layout", "a", "b", "lo", "hi", "qual", "qual_signal", "qual_ok", "value",
                 "status", "time", "plan", "sv", "sv_msg")

    def __init__(self, name: str, plan: MessagePlan, sspec: SignalSpec):
        self.name = name
        self.plan = plan
        self.signal: str = sspec.signal.name  #: the database's signal (cantools' decoded dict key on the slow path)
        #: the bits' layout (None on a message decoded by cantools: MessagePlan.slow)
        self.layout: FieldLayout | None = plan.layout(sspec.signal)
        q = sspec.qualifier
        self.qual: FieldLayout | None = plan.layout(q) if q is not None else None
        self.qual_signal: str | None = q.name if q is not None else None
        self.qual_ok: frozenset[int] = frozenset(sspec.qualifier_ok)
        self.a, self.b = sspec.a, sspec.b
        # the range, widened by a relative 1e-9 so a value at a bound after float scaling is in range
        lo, hi = sspec.minimum, sspec.maximum
        self.lo = lo - 1e-9 * max(1.0, abs(lo)) if lo is not None else -math.inf
        self.hi = hi + 1e-9 * max(1.0, abs(hi)) if hi is not None else math.inf
        self.value = _NAN
        self.status = _OK
        self.time = _NAN
        #: the SignalValue of the last decoded frame (its value, time and field status), made by feed
        self.sv: SignalValue | None = None
        #: the last snapshot's SignalValue under a message-level status (timeout, invalid), reused while unchanged
        self.sv_msg: SignalValue | None = None

    def decoded(self, value: float, code: int, out: bool, qualified: bool, t: float) -> None:
        """Record the field of a frame at ``t``: bitcodec.field_check's
        (value, code, out of range), and whether its qualifier says valid."""
        plan = self.plan
        plan.range_violations += out
        plan.qualifier_invalid += not qualified
        self.value = value
        st = self.status = _STATUSES[code] if value - value == 0.0 else _INVALID  # a non-finite (IEEE float) is no value
        self.time = t
        self.sv = SignalValue(value, t, st)  # made here, not in the cycle's snapshot (off the decision's path)


class MessagePlan:
    """One mapped message: its length, protection (counter, CRC, MAC), its
    supervisor, its fields, and the frames counted by classification."""

    __slots__ = ("spec", "name", "message", "length", "check_length", "extended", "fields", "need_be", "slow",
                 "counter", "counter_signal", "modulus", "max_delta", "crc_byte", "crc_start", "sup", "counts",
                 "received", "accepted", "lost", "range_violations", "qualifier_invalid", "auth")

    def __init__(self, spec: MessageSpec):
        msg = spec.message
        self.spec = spec
        self.name = spec.name
        self.message = msg
        self.length: int = msg.length
        self.check_length = spec.check_length
        self.extended = bool(msg.is_extended_frame)
        self.fields: list[FieldPlan] = []
        self.need_be = False
        #: decoded by cantools (multiplexed, or IEEE-float signals), not by shift and mask
        self.slow = bool(msg.is_multiplexed()) or any(getattr(s.conversion, "is_float", False) for s in msg.signals)
        prot = spec.protection
        self.counter = self.layout(prot.counter) if prot.counter is not None else None
        self.counter_signal = prot.counter.name if prot.counter is not None else None
        self.modulus = prot.modulus
        self.max_delta = prot.max_delta
        self.crc_byte = prot.crc_byte if prot.crc is not None else None
        self.crc_start = e2e_p01_start(prot.data_id) if self.crc_byte is not None and prot.data_id is not None else 0
        self.sup = MessageSupervisor(spec.timeout_s, spec.failure_window, spec.failures_to_invalid,
                                     spec.good_frames_to_recover)
        self.counts = [0] * len(FRAME_STATUSES)  #: frames by supervision.F code
        self.auth: Authenticator | None = None  #: the frames' authenticator (monitor.busio.secoc), None when not secured
        if spec.auth is not None:
            from monitor.busio.secoc import Authenticator

            self.auth = Authenticator(*spec.auth)
        self.received = self.accepted = self.lost = self.range_violations = self.qualifier_invalid = 0

    def layout(self, signal: Signal) -> FieldLayout | None:
        """The signal's bits (None on the slow path: cantools decodes)."""
        if self.slow:
            return None
        layout = FieldLayout.from_signal(signal, self.length)
        self.need_be = self.need_be or layout.big_endian
        return layout


class SignalDecoder:
    """Decode and supervise the mapped messages (see module docstring)."""

    def __init__(self, mapping: ResolvedMapping):
        self.mapping = mapping
        #: per arbitration ID, the message's plan (the compiled replay path copies them: block_decoder)
        self.plans: dict[int, MessagePlan] = {}
        self._by_name: dict[str, MessagePlan] = {}
        for name, spec in mapping.messages.items():
            plan = MessagePlan(spec)
            self.plans[spec.frame_id] = plan
            self._by_name[name] = plan
        self._fields: dict[str, FieldPlan] = {}
        for name, sspec in mapping.signals.items():
            plan = self._by_name[sspec.message]
            f = self._fields[name] = FieldPlan(name, plan, sspec)
            plan.fields.append(f)
        # canonical outputs (aux_* are inputs of derived signals only)
        self._public = [(n, f) for n, f in self._fields.items() if not n.startswith("aux_")]
        # the supervisors the snapshot asks for a status (once each per snapshot), and per
        # public signal its supervisor's index among them
        sups: dict[MessageSupervisor, int] = {}
        for _, f in self._public:
            sups.setdefault(f.plan.sup, len(sups))
        self._snapshot_sups = tuple(sups)
        #: derived signals: (name, function, input fields)
        self.derived = [(d.name, FUNCTIONS[d.function], tuple(self._fields[i] for i in d.inputs))
                        for d in mapping.derived.values()]
        #: the snapshot also lists its SignalValues in canonical order (when every output is canonical)
        names = [n for n, _ in self._public] + [n for n, _, _ in self.derived]
        self.canonical = all(n in CANONICAL_INDEX for n in names) and len(set(names)) == len(names)
        #: per output signal: (name, field, its supervisor's index among the snapshot's, canonical index)
        self.outputs = [(n, f, sups[f.plan.sup], CANONICAL_INDEX.get(n, -1)) for n, f in self._public]
        self.derived_index = [CANONICAL_INDEX.get(n, -1) for n, _, _ in self.derived]
        self.unknown = 0
        self.ignored = 0

    @classmethod
    def from_config(cls, cfg: StabmonConfig, mapping: ResolvedMapping | None = None) -> SignalDecoder:
        """Decoder for ``cfg`` (loads its databases and checks the mapping)."""
        return cls(mapping if mapping is not None else resolve_mapping(cfg))

    # ------------------------------------------------------------------ per frame
    def feed(self, msg: can.Message) -> FrameStatus | None:
        """Decode and supervise one received frame (the rules of
        monitor.busio.supervision, in this order: receive time, length,
        timeout gap, E2E CRC, MAC, alive counter; then the fields:
        monitor.busio.bitcodec). Returns its classification, or None for
        frames not mapped (unknown IDs, error/remote frames). Never raises
        for any frame content."""
        plan = self.plans.get(msg.arbitration_id)
        if plan is None or plan.extended != msg.is_extended_id:
            self.unknown += 1
            return None
        if msg.is_error_frame or msg.is_remote_frame:
            self.ignored += 1
            return None
        plan.received += 1
        t = msg.timestamp
        if bad_time(t):
            return self._failed(plan, F.BAD_TIME)
        data = msg.data
        n = len(data)
        if n != plan.length:
            if length_error(n, plan.length, plan.check_length):
                return self._failed(plan, F.LENGTH_ERROR)
            data = data[: plan.length]
        sup = plan.sup
        sup.check_gap(t)
        cb = plan.crc_byte
        if cb is not None and e2e_p01_payload(plan.crc_start, data, plan.length, cb, CRC8_TABLE) != data[cb]:
            return self._failed(plan, F.CRC_ERROR)
        if plan.auth is not None:  # MAC and freshness (monitor.busio.secoc): a forged or replayed frame is no input
            ast = plan.auth.verify(data)
            if ast is not FrameStatus.OK:
                return self._failed(plan, FRAME_CODE[ast])
        if plan.slow:
            return self._feed_slow(plan, data, t)
        le = int.from_bytes(data, "little")
        be = int.from_bytes(data, "big") if plan.need_be else 0
        status = F.OK
        counter = plan.counter
        if counter is not None:
            status = self._counter(plan, counter.bits(le, be))
            if status != F.OK and status != F.OK_SOME_LOST:
                return self._failed(plan, status)
        for f in plan.fields:
            lay = f.layout
            q = f.qual
            assert lay is not None  # every field of a message decoded by shift and mask has its layout
            ok = q is None or qualifier_ok(q.bits(le, be), q.sign_bit, f.qual_ok)
            v, code, out = field_value(((be if lay.big_endian else le) >> lay.shift) & lay.mask,  # FieldLayout.bits
                                       lay.sign_bit, lay.scale, lay.offset, f.lo, f.hi, f.a, f.b, ok)
            # FieldPlan.decoded, inline (the per-frame loop)
            if out:
                plan.range_violations += 1
            if not ok:
                plan.qualifier_invalid += 1
            f.value = v
            st = f.status = _STATUSES[code]
            f.time = t
            f.sv = SignalValue(v, t, st)
        return self._accepted(plan, status, t)

    def _feed_slow(self, plan: MessagePlan, data: bytes | bytearray, t: float) -> FrameStatus:
        """The fields of a message cantools decodes (multiplexed, IEEE-float signals)."""
        try:
            decoded = plan.message.decode(bytes(data), decode_choices=False, scaling=True)
        except Exception:
            return self._failed(plan, F.DECODE_ERROR)
        assert isinstance(decoded, dict)  # a plain message (not a container) decodes to a dict
        status = F.OK
        if plan.counter_signal is not None:
            c = self._raw(plan, plan.counter_signal, decoded)
            if c is None:
                return self._failed(plan, F.DECODE_ERROR)
            status = self._counter(plan, c)
            if status != F.OK and status != F.OK_SOME_LOST:
                return self._failed(plan, status)
        for f in plan.fields:
            phys = decoded.get(f.signal)
            if not isinstance(phys, (int, float)):
                continue  # not in this multiplexed variant
            qv = self._raw(plan, f.qual_signal, decoded) if f.qual_signal is not None else None
            ok = f.qual_signal is None or (qv is not None and qv in f.qual_ok)
            f.decoded(*field_check(float(phys), f.lo, f.hi, f.a, f.b, ok), ok, t)
        return self._accepted(plan, status, t)

    @staticmethod
    def _raw(plan: MessagePlan, name: str, decoded: Mapping[str, object]) -> int | None:
        """The raw integer of signal ``name`` from cantools' scaled ``decoded`` (None when absent)."""
        v = decoded.get(name)
        if not isinstance(v, (int, float)):
            return None
        sig = plan.message.get_signal_by_name(name)
        return int(round((v - sig.offset) / sig.scale))

    @staticmethod
    def _counter(plan: MessagePlan, c: int) -> int:
        """supervision.counter_check of counter value ``c``: its code; keeps
        the counter and counts the frames lost."""
        sup = plan.sup
        status, sup.last_counter, lost = counter_check(sup.last_counter, c, plan.modulus, plan.max_delta)
        plan.lost += lost
        return status

    @staticmethod
    def _accepted(plan: MessagePlan, status: int, t: float) -> FrameStatus:
        plan.sup.accepted(t)
        plan.accepted += 1
        plan.counts[status] += 1
        return FRAME_STATUSES[status]

    @staticmethod
    def _failed(plan: MessagePlan, status: int) -> FrameStatus:
        plan.counts[status] += 1
        fs = FRAME_STATUSES[status]
        plan.sup.failed(fs)
        return fs

    # ----------------------------------------------------------------- per cycle
    def snapshot(self, t: float) -> SignalSnapshot:
        """Every mapped (and derived) canonical signal at cycle time ``t`` [s]."""
        values: dict[str, SignalValue] = {}
        canonical = list(_ALL_UNMAPPED) if self.canonical else None
        # each supervisor's status at t (pure in t; once per message, not per signal)
        sts = [sup.status(t) for sup in self._snapshot_sups]
        for name, f, k, ci in self.outputs:
            st = sts[k]
            if st is _OK:  # the message is valid and fresh: the last frame's value with its field status
                sv = f.sv
                if sv is None:  # a field this message's frames never carried (multiplexed)
                    sv = f.sv = SignalValue(f.value, f.time, f.status)
            else:  # the message's status (timeout, missing, counter, ...) overrides
                sv = f.sv_msg
                if sv is None or sv.status is not st or sv.timestamp is not f.time or sv.value is not f.value:
                    sv = f.sv_msg = SignalValue(f.value, f.time, st)
            values[name] = sv
            if canonical is not None:
                canonical[ci] = sv
        if not self.derived:
            return SignalSnapshot._own(t, values, canonical)
        msg_status = dict(zip(self._snapshot_sups, sts))
        for (name, fn, inputs), ci in zip(self.derived, self.derived_index):
            triples = []
            for f in inputs:
                sup = f.plan.sup
                s = msg_status.get(sup)
                if s is None:
                    s = msg_status[sup] = sup.status(t)
                triples.append((f.value, f.time, f.status if s is _OK else s))
            sv = values[name] = derived_value(fn, triples)
            if canonical is not None:
                canonical[ci] = sv
        return SignalSnapshot._own(t, values, canonical)

    def message_status(self, name: str, t: float) -> SignalStatus:
        """Message-level validity of mapped message ``name`` at ``t``."""
        return self._by_name[name].sup.status(t)

    @property
    def message_names(self) -> list[str]:
        return list(self._by_name)

    def counters(self) -> DecoderCounters:
        """Frames received, accepted and rejected by reason (a fresh copy)."""
        out = DecoderCounters(unknown=self.unknown, ignored=self.ignored)
        for name, p in self._by_name.items():
            mc = MessageCounters(received=p.received, accepted=p.accepted, lost=p.lost, timeouts=p.sup.timeouts,
                                 range_violations=p.range_violations, qualifier_invalid=p.qualifier_invalid,
                                 by_status={s.value: c for s, c in zip(FRAME_STATUSES, p.counts) if c})
            out.messages[name] = mc
            out.received += p.received
            out.accepted += p.accepted
            out.lost += p.lost
            out.timeouts += p.sup.timeouts
            out.range_violations += p.range_violations
            out.qualifier_invalid += p.qualifier_invalid
            for s, c in zip(FRAME_STATUSES, p.counts):
                if not s.good and c:
                    out.rejected[s.value] = out.rejected.get(s.value, 0) + c
        return out
