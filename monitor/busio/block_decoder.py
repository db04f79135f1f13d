"""The replay's compiled frame path: a :class:`SignalDecoder`'s decoding and
supervision, and the cycle rule, run over a :class:`FrameBlock` in one
compiled call per block.

:class:`BlockDecoder` copies the decoder's plans and state into arrays, and
``cycles`` then, per frame, does what ``SignalDecoder.feed`` does, calling
the same rule functions (monitor.busio.supervision: receive time, length,
timeout gap, alive counter, debouncing; monitor.busio.crc: the E2E CRC;
monitor.busio.bitcodec: a field's value, range and qualifier), which numba
compiles in; it reads each field's bits from the payload's bytes, applies the cycle rule (monitor.busio.scheduler's functions: a
cycle after each key frame, a timer cycle at each deadline the next frame
passes, never back in time), and records at each cycle every field's
value, receive time and status as ``snapshot(t)`` would.
:meth:`BlockDecoder.snapshot` makes the cycle's :class:`SignalSnapshot`
from those rows, and :meth:`BlockDecoder.store` writes the state back into
the decoder (its counters, its next ``feed``).

The daemon feeds frame by frame; the tests require identical snapshots,
counters and replay output from both paths on the replay logs and on logs
with injected faults. Decoders the compiled path does not cover
(multiplexed or IEEE-float messages, authenticated messages, fields over 63
bits) are reported by :func:`unsupported_reason`; the replay then takes the
frame-by-frame path.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from typing import Any

import numba
import numpy as np

from monitor.busio import bitcodec, crc, frame_block, scheduler, signals, supervision
from monitor.busio.bitcodec import field_value, qualifier_ok
from monitor.busio.crc import CRC8_TABLE, e2e_p01_payload
from monitor.busio.decoder import SignalDecoder, derived_value
from monitor.busio.frame_block import KIND_DATA, FrameBlock
from monitor.busio.scheduler import CycleScheduler, cycle_time, deadline_rule, key_frame_rule
from monitor.busio.signals import CANONICAL_NAMES, SignalSnapshot, SignalStatus, SignalValue
from monitor.busio.supervision import FRAME_STATUSES, SIGNAL_STATUSES, F, S
from monitor.numba_cache import drop_stale_cache

# the kernels compile in the supervision, field and cycle rules, the CRC, the status codes and the frame kinds of these
drop_stale_cache(__file__, [bitcodec, crc, scheduler, signals, supervision, frame_block])

__all__ = ["BlockDecoder", "unsupported_reason", "TRIGGER_KEY", "TRIGGER_TIMER"]

TRIGGER_KEY, TRIGGER_TIMER = 0, 1

_SS = {s: i for i, s in enumerate(SIGNAL_STATUSES)}
_CRC_TABLE = np.array(CRC8_TABLE, np.int64)
#: the failure history's bits as numba's int64 (a 64-frame window uses the sign bit)
_U64 = (1 << 64) - 1

# plan integer columns
(P_LENGTH, P_CHECK_LENGTH, P_CRC_BYTE, P_CRC_START, P_HAS_COUNTER, P_CTR_BE, P_CTR_SHIFT, P_CTR_BITS, P_MODULUS,
 P_MAX_DELTA, P_FAIL_TO_INVALID, P_GOOD_TO_RECOVER, P_VALID, P_REASON, P_GOOD_RUN, P_LAST_COUNTER, P_RECEIVED,
 P_TIMEOUTS, P_N_RECEIVED, P_ACCEPTED, P_LOST, P_RANGE, P_QUAL, P_FIELD_START, P_FIELD_STOP, P_HISTORY,
 P_WINDOW_MASK) = range(27)
_P_INT_COLS = 27
# plan float columns
PF_TIMEOUT, PF_LAST_GOOD_T = 0, 1
# field integer columns
(F_PLAN, F_BE, F_SHIFT, F_BITS, F_SIGN_BIT, F_HAS_QUAL, F_Q_BE, F_Q_SHIFT, F_Q_BITS, F_Q_SIGN_BIT, F_N_QOK,
 F_STATUS) = range(12)
_F_INT_COLS = 12
# field float columns
FF_SCALE, FF_OFFSET, FF_LO, FF_HI, FF_A, FF_B, FF_VALUE, FF_TIME = range(8)
_F_FLOAT_COLS = 8
# scheduler state
(S_NEXT_DEADLINE, S_LAST_CYCLE_T, S_PERIOD, S_FALLBACK, S_REPLAY_LAST_T, S_PENDING_KEY, S_DEFERRED, S_BURSTS,
 S_LAST_KEY_T) = range(9)
# global counters
G_UNKNOWN, G_IGNORED = 0, 1


def _int64_bits(x: int) -> int:
    """The 64-bit pattern of ``x`` (0 <= x < 2**64) as an int64 value."""
    return x - (1 << 64) if x >> 63 else x


def unsupported_reason(decoder: object) -> str | None:
    """Why ``decoder`` cannot run compiled (None when it can)."""
    if type(decoder) is not SignalDecoder:
        return f"the decoder is a {type(decoder).__name__}, not a SignalDecoder"
    for plan in decoder.plans.values():
        if plan.slow:
            return f"message {plan.name} is multiplexed or has IEEE-float signals"
        if plan.auth is not None:
            return f"message {plan.name} is authenticated (its MAC is checked frame by frame)"
        for f in plan.fields:
            for lay in (f.layout, f.qual):
                if lay is not None and lay.mask.bit_length() > 63:
                    return f"signal {f.name} of message {plan.name} is wider than 63 bits"
            if any(v.bit_length() > 63 for v in f.qual_ok):
                return f"a valid qualifier value of signal {f.name} of message {plan.name} is wider than 63 bits"
        if plan.counter is not None and plan.counter.mask.bit_length() > 63:
            return f"the counter of message {plan.name} is wider than 63 bits"
    return None


#: the kernels' arrays (numba compiles them; annotated for the reader and the type checker)
_Ints = np.ndarray[Any, np.dtype[np.int64]]
_Floats = np.ndarray[Any, np.dtype[np.float64]]
_Bytes = np.ndarray[Any, np.dtype[np.uint8]]


@numba.njit(cache=True, nogil=True)
def _bits(data: _Bytes, row: int, n: int, big: int, shift: int, nbits: int) -> int:  # pragma: no cover - compiled
    """FieldLayout.bits from the payload's bytes: bits [shift, shift + nbits)
    of its little-endian integer (or big-endian one when ``big``) over its
    first ``n`` bytes, unsigned (nbits <= 63)."""
    v = np.int64(0)
    for k in range(nbits):
        pos = shift + k
        byte = (n - 1 - pos // 8) if big else pos // 8
        if (data[row, byte] >> (pos % 8)) & 1:
            v |= np.int64(1) << np.int64(k)
    return int(v)


@numba.njit(cache=True, nogil=True)
def _failed(p: int, status: int, pi: _Ints, counts: _Ints) -> None:  # pragma: no cover - compiled
    """SignalDecoder._failed: MessageSupervisor.failed of plan p."""
    counts[p, status] += 1
    pi[p, P_HISTORY], valid, pi[p, P_REASON] = supervision.after_failure(
        pi[p, P_HISTORY], pi[p, P_VALID] != 0, pi[p, P_REASON], pi[p, P_WINDOW_MASK], pi[p, P_FAIL_TO_INVALID], status)
    pi[p, P_VALID] = valid
    pi[p, P_GOOD_RUN] = 0


@numba.njit(cache=True, nogil=True)
def _feed(i: int, t: _Floats, pidx: _Ints, kind: _Bytes, length: _Ints, data: _Bytes, pi: _Ints, pf: _Floats,
          fi: _Ints, ff: _Floats, qok: _Ints, counts: _Ints, g: _Ints, crc_table: _Ints) -> None:  # pragma: no cover
    """SignalDecoder.feed of frame i, with the same rules (monitor.busio.supervision) in the same order."""
    p = pidx[i]
    if p < 0:
        g[G_UNKNOWN] += 1
        return
    if kind[i] != KIND_DATA:
        g[G_IGNORED] += 1
        return
    pi[p, P_N_RECEIVED] += 1
    ti = t[i]
    if supervision.bad_time(ti):
        _failed(p, F.BAD_TIME, pi, counts)
        return
    L = pi[p, P_LENGTH]
    if supervision.length_error(length[i], L, pi[p, P_CHECK_LENGTH] != 0):
        _failed(p, F.LENGTH_ERROR, pi, counts)
        return
    if supervision.stale(pi[p, P_RECEIVED] != 0, ti, pf[p, PF_LAST_GOOD_T], pf[p, PF_TIMEOUT]):  # check_gap
        valid, pi[p, P_REASON], pi[p, P_GOOD_RUN], pi[p, P_LAST_COUNTER], pi[p, P_TIMEOUTS] = \
            supervision.timed_out(pi[p, P_TIMEOUTS])
        pi[p, P_VALID] = valid
    cb = pi[p, P_CRC_BYTE]
    if cb >= 0 and e2e_p01_payload(pi[p, P_CRC_START], data[i], L, cb, crc_table) != data[i, cb]:
        _failed(p, F.CRC_ERROR, pi, counts)
        return
    status = F.OK
    if pi[p, P_HAS_COUNTER]:
        c = _bits(data, i, L, pi[p, P_CTR_BE], pi[p, P_CTR_SHIFT], pi[p, P_CTR_BITS])
        status, pi[p, P_LAST_COUNTER], lost = supervision.counter_check(pi[p, P_LAST_COUNTER], c, pi[p, P_MODULUS],
                                                                        pi[p, P_MAX_DELTA])
        pi[p, P_LOST] += lost
        if status != F.OK and status != F.OK_SOME_LOST:
            _failed(p, status, pi, counts)
            return
    for f in range(pi[p, P_FIELD_START], pi[p, P_FIELD_STOP]):  # FieldPlan.decoded
        qualified = True
        if fi[f, F_HAS_QUAL]:
            qualified = qualifier_ok(_bits(data, i, L, fi[f, F_Q_BE], fi[f, F_Q_SHIFT], fi[f, F_Q_BITS]),
                                     fi[f, F_Q_SIGN_BIT], qok[f, :fi[f, F_N_QOK]])
        value, st, out = field_value(_bits(data, i, L, fi[f, F_BE], fi[f, F_SHIFT], fi[f, F_BITS]), fi[f, F_SIGN_BIT],
                                     ff[f, FF_SCALE], ff[f, FF_OFFSET], ff[f, FF_LO], ff[f, FF_HI], ff[f, FF_A],
                                     ff[f, FF_B], qualified)
        if out:
            pi[p, P_RANGE] += 1
        if not qualified:
            pi[p, P_QUAL] += 1
        ff[f, FF_VALUE] = value
        fi[f, F_STATUS] = st
        ff[f, FF_TIME] = ti
    # SignalDecoder._accepted: MessageSupervisor.accepted
    pi[p, P_HISTORY], valid, pi[p, P_REASON], pi[p, P_GOOD_RUN] = supervision.after_good(
        pi[p, P_HISTORY], pi[p, P_VALID] != 0, pi[p, P_REASON], pi[p, P_GOOD_RUN], pi[p, P_WINDOW_MASK],
        pi[p, P_GOOD_TO_RECOVER])
    pi[p, P_VALID] = valid
    pf[p, PF_LAST_GOOD_T] = ti
    pi[p, P_RECEIVED] = 1
    pi[p, P_ACCEPTED] += 1
    counts[p, status] += 1


@numba.njit(cache=True, nogil=True)
def _emit(n: int, tc: float, trigger: int, sc: _Floats, pi: _Ints, pf: _Floats, fi: _Ints, ff: _Floats,
          out: tuple[Any, ...]) -> None:  # pragma: no cover - compiled
    """Record cycle n at tc: every field's value, time and status as
    SignalDecoder.snapshot sees them (the message's status overrides the
    field's unless OK: MessageSupervisor.status)."""
    cyc_t, cyc_trigger, out_value, out_time, out_status = out
    tc = cycle_time(tc, sc[S_REPLAY_LAST_T])
    sc[S_REPLAY_LAST_T] = tc
    cyc_t[n] = tc
    cyc_trigger[n] = trigger
    for p in range(pi.shape[0]):
        ms = supervision.message_status(pi[p, P_RECEIVED] != 0, pi[p, P_VALID] != 0, pi[p, P_REASON], tc,
                                        pf[p, PF_LAST_GOOD_T], pf[p, PF_TIMEOUT])
        for f in range(pi[p, P_FIELD_START], pi[p, P_FIELD_STOP]):
            out_value[n, f] = ff[f, FF_VALUE]
            out_time[n, f] = ff[f, FF_TIME]
            out_status[n, f] = fi[f, F_STATUS] if ms == S.OK else ms


@numba.njit(cache=True, nogil=True)
def _cycles_kernel(start: int, t: _Floats, pidx: _Ints, kind: _Bytes, length: _Ints, data: _Bytes, is_key: _Bytes,
                   pi: _Ints, pf: _Floats, fi: _Ints, ff: _Floats, qok: _Ints, counts: _Ints, g: _Ints, sc: _Floats,
                   crc_table: _Ints, out: tuple[Any, ...]) -> tuple[int, int]:  # pragma: no cover - compiled
    """Frames from ``start`` on, with the cycles they make, until the block
    ends or the cycle arrays are full: (cycles recorded, next frame)."""
    cap = out[0].shape[0]
    n = 0
    for i in range(start, t.shape[0]):
        ti = t[i]
        while ti >= sc[S_NEXT_DEADLINE]:  # CycleScheduler.pop_deadline
            if n == cap:
                return n, i
            d, key, sc[S_NEXT_DEADLINE], sc[S_LAST_KEY_T] = deadline_rule(
                sc[S_NEXT_DEADLINE], sc[S_PERIOD], sc[S_FALLBACK], sc[S_LAST_KEY_T], sc[S_PENDING_KEY] != 0.0)
            sc[S_LAST_CYCLE_T] = d
            sc[S_PENDING_KEY] = 0.0
            _emit(n, d, TRIGGER_KEY if key else TRIGGER_TIMER, sc, pi, pf, fi, ff, out)
            n += 1
        if is_key[i] and n == cap:
            return n, i
        _feed(i, t, pidx, kind, length, data, pi, pf, fi, ff, qok, counts, g, crc_table)
        if is_key[i]:  # CycleScheduler.key_frame
            now, sc[S_NEXT_DEADLINE], sc[S_LAST_CYCLE_T], sc[S_LAST_KEY_T], pending, deferred, burst = \
                key_frame_rule(ti, sc[S_PERIOD], sc[S_FALLBACK], sc[S_NEXT_DEADLINE], sc[S_LAST_CYCLE_T],
                               sc[S_LAST_KEY_T], sc[S_PENDING_KEY] != 0.0)
            sc[S_PENDING_KEY] = 1.0 if pending else 0.0
            sc[S_DEFERRED] += deferred
            sc[S_BURSTS] += burst
            if now:
                _emit(n, ti, TRIGGER_KEY, sc, pi, pf, fi, ff, out)
                n += 1
    return n, t.shape[0]


class BlockDecoder:
    """A SignalDecoder's state in arrays, run over FrameBlocks (module doc).

    ``decoder``: a SignalDecoder (:func:`unsupported_reason` must be None);
    ``key_ids``: arbitration IDs of the key messages; ``capacity``: cycles
    recorded per :meth:`cycles` call."""

    def __init__(self, decoder: SignalDecoder, key_ids: Iterable[int], capacity: int = 4096):
        why = unsupported_reason(decoder)
        if why is not None:
            raise ValueError(f"the compiled frame path cannot run this decoder: {why}")
        self.decoder = decoder
        self.key_ids = np.array(sorted(int(k) for k in key_ids), np.int64)
        plans = list(decoder.plans.values())
        self.plans = plans
        fields = [f for p in plans for f in p.fields]
        self._fields = fields
        self._field_index = {id(f): k for k, f in enumerate(fields)}
        nq = max([len(f.qual_ok) for f in fields if f.qual is not None] + [1])
        self.pi = np.zeros((len(plans), _P_INT_COLS), np.int64)
        self.pf = np.zeros((len(plans), 2))
        self.counts = np.zeros((len(plans), len(FRAME_STATUSES)), np.int64)
        self.fi = np.zeros((len(fields), _F_INT_COLS), np.int64)
        self.ff = np.zeros((len(fields), _F_FLOAT_COLS))
        self.qok = np.zeros((len(fields), nq), np.int64)
        self.g = np.zeros(2, np.int64)
        ids = np.array([p.spec.frame_id for p in plans], np.int64)
        order = np.argsort(ids, kind="stable")
        self._sorted_ids = ids[order]
        self._sorted_plans = order
        self._plan_extended = np.array([p.extended for p in plans], np.bool_)
        self.load()
        # the snapshot's public fields and derived signals
        self._public = [(name, self._field_index[id(f)], ci) for name, f, _, ci in decoder.outputs]
        self._pub_cols = np.array([k for _, k, _ in self._public], np.int64)
        self._pub_names = [n for n, _, _ in self._public]
        self._pub_ci = [ci for _, _, ci in self._public]
        self._derived = [(name, fn, [self._field_index[id(f)] for f in inputs], ci)
                         for (name, fn, inputs), ci in zip(decoder.derived, decoder.derived_index)]
        self._canonical = decoder.canonical
        self.capacity = int(capacity)
        nf = len(fields)
        cap = self.capacity
        self.cycle_t = np.zeros(cap)
        self.cycle_trigger = np.zeros(cap, np.uint8)
        self._value = np.zeros((cap, nf))
        self._time = np.zeros((cap, nf))
        self._status = np.zeros((cap, nf), np.int64)
        self._out = (self.cycle_t, self.cycle_trigger, self._value, self._time, self._status)
        self._n = 0
        # the snapshot's columns in canonical order (SignalSnapshot._columns), per recorded cycle
        self._carried = {**dict(zip(self._pub_names, self._pub_ci)), **{name: ci for name, _, _, ci in self._derived}}
        self._rows: tuple[np.ndarray, ...] = ()

    # -- state in and out -------------------------------------------------------
    def load(self) -> None:
        """Copy the decoder's plans and current state into the arrays."""
        k = 0
        for p, plan in enumerate(self.plans):
            sup = plan.sup
            row = self.pi[p]
            row[P_LENGTH] = plan.length
            row[P_CHECK_LENGTH] = int(bool(plan.check_length))
            row[P_CRC_BYTE] = plan.crc_byte if plan.crc_byte is not None else -1
            row[P_CRC_START] = plan.crc_start
            ctr = plan.counter
            row[P_HAS_COUNTER] = int(ctr is not None)
            if ctr is not None:
                row[P_CTR_BE], row[P_CTR_SHIFT], row[P_CTR_BITS] = int(ctr.big_endian), ctr.shift, ctr.mask.bit_length()
            row[P_MODULUS] = plan.modulus if plan.modulus is not None else 1
            row[P_MAX_DELTA] = plan.max_delta if plan.max_delta is not None else 0
            row[P_FAIL_TO_INVALID] = sup.failures_to_invalid
            row[P_GOOD_TO_RECOVER] = sup.good_frames_to_recover
            row[P_VALID] = int(sup.valid)
            row[P_REASON] = sup.reason
            row[P_GOOD_RUN] = sup.good_run
            row[P_LAST_COUNTER] = sup.last_counter
            row[P_RECEIVED] = int(sup.received)
            row[P_TIMEOUTS] = sup.timeouts
            row[P_N_RECEIVED] = plan.received
            row[P_ACCEPTED] = plan.accepted
            row[P_LOST] = plan.lost
            row[P_RANGE] = plan.range_violations
            row[P_QUAL] = plan.qualifier_invalid
            row[P_FIELD_START] = k
            k += len(plan.fields)
            row[P_FIELD_STOP] = k
            row[P_HISTORY] = _int64_bits(sup.history)
            row[P_WINDOW_MASK] = _int64_bits(sup.window_mask)
            self.pf[p, PF_TIMEOUT] = sup.timeout_s
            self.pf[p, PF_LAST_GOOD_T] = sup.last_good_t
            self.counts[p] = plan.counts
        for j, f in enumerate(self._fields):
            row = self.fi[j]
            row[F_PLAN] = self.plans.index(f.plan)
            lay = f.layout
            assert lay is not None  # unsupported_reason: no message cantools decodes
            row[F_BE], row[F_SHIFT], row[F_BITS] = int(lay.big_endian), lay.shift, lay.mask.bit_length()
            row[F_SIGN_BIT] = lay.sign_bit
            if f.qual is not None:
                q = f.qual
                row[F_HAS_QUAL] = 1
                row[F_Q_BE], row[F_Q_SHIFT], row[F_Q_BITS] = int(q.big_endian), q.shift, q.mask.bit_length()
                row[F_Q_SIGN_BIT] = q.sign_bit
                row[F_N_QOK] = len(f.qual_ok)
                self.qok[j, :len(f.qual_ok)] = sorted(f.qual_ok)
            row[F_STATUS] = _SS[f.status]
            self.ff[j] = (lay.scale, lay.offset, f.lo, f.hi, f.a, f.b, f.value, f.time)
        self.g[:] = (self.decoder.unknown, self.decoder.ignored)

    def store(self) -> None:
        """Write the arrays' state back into the decoder (counters, supervision,
        each field's last value), as if it had fed the frames itself."""
        dec = self.decoder
        for p, plan in enumerate(self.plans):
            sup = plan.sup
            row = self.pi[p]
            sup.valid = bool(row[P_VALID])
            sup.reason = int(row[P_REASON])
            sup.good_run = int(row[P_GOOD_RUN])
            sup.last_counter = int(row[P_LAST_COUNTER])
            sup.received = bool(row[P_RECEIVED])
            sup.timeouts = int(row[P_TIMEOUTS])
            sup.history = int(row[P_HISTORY]) & _U64
            sup.last_good_t = float(self.pf[p, PF_LAST_GOOD_T])
            plan.received = int(row[P_N_RECEIVED])
            plan.accepted = int(row[P_ACCEPTED])
            plan.lost = int(row[P_LOST])
            plan.range_violations = int(row[P_RANGE])
            plan.qualifier_invalid = int(row[P_QUAL])
            plan.counts[:] = self.counts[p].tolist()
        for j, f in enumerate(self._fields):
            value, time = float(self.ff[j, FF_VALUE]), float(self.ff[j, FF_TIME])
            status = SIGNAL_STATUSES[self.fi[j, F_STATUS]]
            if (value, time, status) != (f.value, f.time, f.status) or f.sv is None:
                if time == time:  # decoded at least once
                    f.value, f.time, f.status = value, time, status
                    f.sv = SignalValue(value, time, status)
                    f.sv_msg = None
        dec.unknown, dec.ignored = int(self.g[G_UNKNOWN]), int(self.g[G_IGNORED])

    @staticmethod
    def scheduler_state(scheduler: CycleScheduler) -> np.ndarray:
        """The ``scheduler`` argument of :meth:`cycles` from a started
        monitor.busio.scheduler.CycleScheduler (no replay cycle yet)."""
        return np.array([scheduler.next_deadline, scheduler.last_cycle_t, scheduler.period_s,
                         scheduler.fallback_delay_s, -math.inf, float(scheduler.pending_key),
                         float(scheduler.deferred_keys), float(scheduler.key_bursts), scheduler.last_key_t])

    def store_scheduler(self, scheduler: CycleScheduler, state: np.ndarray) -> None:
        """Write :meth:`cycles`' scheduler ``state`` back into ``scheduler``
        (as if it had run frame by frame)."""
        scheduler.next_deadline, scheduler.last_cycle_t, scheduler.last_key_t = (
            float(state[S_NEXT_DEADLINE]), float(state[S_LAST_CYCLE_T]), float(state[S_LAST_KEY_T]))
        scheduler.pending_key = bool(state[S_PENDING_KEY])
        scheduler.deferred_keys, scheduler.key_bursts = int(state[S_DEFERRED]), int(state[S_BURSTS])

    def run(self, blocks: Iterable[FrameBlock], scheduler: CycleScheduler) -> Iterator[tuple[float, bool, int]]:
        """CycleScheduler.run over ``blocks``, compiled: arms ``scheduler`` at
        the first frame (unless started) and yields (cycle time [s], a key
        cycle, j) per cycle, whose snapshot is :meth:`snapshot` (j) until the
        next cycle is yielded. At the end the decoder (:meth:`store`) and
        ``scheduler`` hold the state frame-by-frame feeding would have left."""
        state = None
        for block in blocks:
            if state is None:
                if not scheduler.started:
                    scheduler.start(float(block.t[0]))
                state = self.scheduler_state(scheduler)
            plans = self.frame_plans(block)
            start = 0
            while start < len(block):
                n, start = self.cycles(block, start, plans, state)
                times, triggers = self.cycle_t[:n].tolist(), self.cycle_trigger[:n].tolist()
                for j in range(n):
                    yield times[j], triggers[j] != TRIGGER_TIMER, j
        self.store()
        if state is not None:
            self.store_scheduler(scheduler, state)

    # -- per block ----------------------------------------------------------------
    def frame_plans(self, block: FrameBlock) -> tuple[np.ndarray, np.ndarray]:
        """(plan index per frame, -1 for IDs not mapped or of the other ID
        kind; key frame per frame)."""
        ids = block.can_id.astype(np.int64)
        pos = np.searchsorted(self._sorted_ids, ids)
        pos = np.minimum(pos, len(self._sorted_ids) - 1) if len(self._sorted_ids) else pos
        if len(self._sorted_ids):
            plan = self._sorted_plans[pos]
            ok = (self._sorted_ids[pos] == ids) & (self._plan_extended[plan] == block.extended)
            pidx = np.where(ok, plan, -1).astype(np.int64)
        else:
            pidx = np.full(len(block), -1, np.int64)
        is_key = np.isin(ids, self.key_ids) & (block.kind == KIND_DATA)
        return pidx, is_key

    def cycles(self, block: FrameBlock, start: int, frame_plans: tuple[np.ndarray, np.ndarray],
               scheduler: np.ndarray) -> tuple[int, int]:
        """Feed ``block``'s frames from ``start`` on and record their cycles
        until the block ends or ``capacity`` cycles are recorded. Returns
        (cycles recorded, next frame to feed). ``scheduler``: float64
        [next deadline, last cycle t, period, fallback delay, replay's last
        cycle t (s), a key frame waiting for its deferred cycle (0/1),
        deferred key frames, key frames beyond one per period, last key
        cycle t (s)], updated in place. The cycles are :attr:`cycle_t`,
        :attr:`cycle_trigger` (TRIGGER_KEY / TRIGGER_TIMER) and
        :meth:`snapshot`."""
        pidx, is_key = frame_plans
        if scheduler.shape != (S_LAST_KEY_T + 1,) or scheduler.dtype != np.float64:
            raise ValueError(f"scheduler: expected the float64 array of scheduler_state() ({S_LAST_KEY_T + 1} values), "
                             f"got {scheduler.dtype} {scheduler.shape}")
        n, nxt = _cycles_kernel(start, block.t, pidx, block.kind, block.length, block.data, is_key, self.pi, self.pf,
                                self.fi, self.ff, self.qok, self.counts, self.g, scheduler, _CRC_TABLE, self._out)
        self._n = int(n)
        if self._canonical:
            self._rows = self._column_rows(self._n)
        return int(n), int(nxt)

    def _column_rows(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per recorded cycle (row), in canonical order: the values, receive
        times, status codes and usable values (the value when OK, else NaN) of
        the public fields; the derived and unmapped signals NaN, NaN,
        NOT_MAPPED. Made for the whole block at once; :meth:`snapshot` copies
        a row into lists of its own."""
        cols, ci, nc = self._pub_cols, self._pub_ci, len(CANONICAL_NAMES)
        value = np.full((n, nc), math.nan)
        value[:, ci] = self._value[:n, cols]
        time = np.full((n, nc), math.nan)
        time[:, ci] = self._time[:n, cols]
        status = np.full((n, nc), _SS[SignalStatus.NOT_MAPPED], np.int64)
        status[:, ci] = self._status[:n, cols]
        usable = np.where(status == _SS[SignalStatus.OK], value, math.nan)
        return value, time, status, usable

    def snapshot(self, j: int) -> SignalSnapshot:
        """The SignalSnapshot of cycle ``j`` of the last :meth:`cycles` call
        (0 <= j < cycles it recorded); the snapshot owns its lists."""
        if not 0 <= j < self._n:
            raise IndexError(f"cycle {j} is not among the {self._n} recorded")
        statuses = SIGNAL_STATUSES
        t = float(self.cycle_t[j])
        all_v, all_t, all_s = self._value, self._time, self._status
        if self._canonical:
            raw, times, codes, usable = (rows[j].tolist() for rows in self._rows)
            sts = list(map(statuses.__getitem__, codes))
            for _, fn, dcols, dci in self._derived:
                sv = derived_value(fn, [(float(all_v[j, k]), float(all_t[j, k]), statuses[all_s[j, k]]) for k in dcols])
                raw[dci], times[dci], sts[dci] = sv.value, sv.timestamp, sv.status
                usable[dci] = sv.value if sv.status is SignalStatus.OK else math.nan
            return SignalSnapshot._columns(t, self._carried, raw, times, sts, usable)
        # a decoder publishing names outside the canonical set: a dict of SignalValues
        cols = self._pub_cols
        row = zip(all_v[j, cols].tolist(), all_t[j, cols].tolist(), all_s[j, cols].tolist())
        values = {n: SignalValue(v, tm, statuses[c]) for n, (v, tm, c) in zip(self._pub_names, row)}
        for name, fn, dcols, _ in self._derived:
            values[name] = derived_value(fn, [(float(all_v[j, k]), float(all_t[j, k]), statuses[all_s[j, k]])
                                              for k in dcols])
        return SignalSnapshot._own(t, values)
