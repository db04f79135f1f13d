"""When a monitor cycle runs: on the key message, else by timer (or a timer).

The rule, the same in the daemon (wall-clock time) and in replay (the log's
timestamps, virtual time):

* a frame whose arbitration ID is a key ID makes a cycle at its timestamp,
  unless the last cycle made by a key frame was less than a period ago: then
  its cycle runs one period after that one (a deadline marked as a key
  cycle), so key frames make at most one decision and one command frame per
  period however many arrive; the key frames of a burst beyond one per
  period are counted (:attr:`CycleScheduler.key_bursts`). A key frame with
  jitter is decided at most its jitter later; timer cycles do not move the
  key frames' cycles;
* if no key frame came for ``fallback_delay_s`` after the last cycle, a
  timer cycle runs at that deadline, and then every ``period_s`` until a key
  frame arrives again, so a silent bus still yields INHIBIT/ABORT on time;
* with no key IDs at all the timer alone runs the cycles, every period.

A cycle's time never steps back (:func:`cycle_time`): a cycle whose time is
not after the previous cycle's (out-of-order timestamps in a log, a frame
stamped ahead of the daemon's clock) runs 1 µs after it.

The scheduler holds no clock; callers pass times [s]. It is pure state and
cheap: one comparison per frame. :meth:`CycleScheduler.run` applies the
rule to frames in their order (the replay's frame path, the simulator's
monitor in the loop); the daemon applies it to frames as they arrive, and the
replay's compiled path compiles the same rules. The rules are the plain functions
:func:`key_frame_rule`, :func:`deadline_rule` and :func:`cycle_time`, which
:class:`CycleScheduler` applies to its state and numba compiles into the
replay's block path (monitor.busio.block_decoder) as they are.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator

import can
from numba.extending import register_jitable

__all__ = ["CycleScheduler", "key_frame_rule", "deadline_rule", "cycle_time"]

#: key frames this close to a period after the last cycle count as a period apart [s] (float rounding)
SAME_TIME_S = 1e-9
#: a cycle not after the previous one runs this long after it [s]
STEP_S = 1e-6


@register_jitable
def key_frame_rule(t: float, period_s: float, fallback_delay_s: float, next_deadline: float, last_cycle_t: float,
                   last_key_t: float, pending_key: bool) -> tuple[bool, float, float, float, bool, int, int]:
    """A key frame at ``t`` (module doc). Returns (its cycle runs now, next
    deadline, last cycle t, last key cycle t, a key frame waits for its
    deferred cycle, deferred key frames added, key bursts added)."""
    due = last_key_t + period_s
    if t >= due - SAME_TIME_S and t > last_cycle_t:
        return True, t + fallback_delay_s, t, t, False, 0, 0
    burst = 1 if pending_key else 0
    due = max(due, last_cycle_t + SAME_TIME_S)
    return False, min(due, next_deadline), last_cycle_t, last_key_t, True, 1, burst


@register_jitable
def deadline_rule(next_deadline: float, period_s: float, fallback_delay_s: float, last_key_t: float,
                  pending_key: bool) -> tuple[float, bool, float, float]:
    """The due deadline's cycle: a deferred key cycle when a key frame
    waits, else a timer cycle; the next deadline one fallback delay (after a
    key cycle) or one period later. Returns (cycle t, it is a key cycle,
    next deadline, last key cycle t)."""
    d = next_deadline
    if pending_key:
        return d, True, d + fallback_delay_s, d
    return d, False, d + period_s, last_key_t


@register_jitable
def cycle_time(t: float, last_t: float) -> float:
    """The time of a cycle due at ``t`` after a cycle at ``last_t``: ``t``,
    or STEP_S after ``last_t`` when ``t`` is not after it (never back in time)."""
    return t if t > last_t else last_t + STEP_S


class CycleScheduler:
    """Key-message / timer-fallback cycle rule.

    ``period_s``: nominal cycle period [s] (10 ms default).
    ``key_ids``: arbitration IDs of the key message(s).
    ``fallback_delay_s``: silence after a cycle before the timer takes
    over [s]; default 1.5 periods, so normal jitter of the key message does
    not cause an extra timer cycle while one lost key frame costs only half a
    period of delay.
    """

    __slots__ = ("period_s", "fallback_delay_s", "key_ids", "next_deadline", "last_cycle_t", "pending_key",
                 "popped_key", "deferred_keys", "key_bursts", "last_key_t", "started")

    def __init__(self, period_s: float = 0.01, key_ids: Iterable[int] = (), fallback_delay_s: float | None = None):
        if not period_s > 0:
            raise ValueError("cycle period must be positive")
        self.period_s = float(period_s)
        self.key_ids = frozenset(int(k) for k in key_ids)
        if fallback_delay_s is None:
            fallback_delay_s = 1.5 * self.period_s if self.key_ids else self.period_s
        if fallback_delay_s < self.period_s:
            raise ValueError("the timer fallback delay must be at least one period")
        self.fallback_delay_s = float(fallback_delay_s)
        self.next_deadline = math.inf
        self.last_cycle_t = -math.inf
        self.pending_key = False  #: a key frame waits for its deferred cycle
        self.popped_key = False  #: the last popped deadline was a deferred key cycle
        self.deferred_keys = 0  #: key frames whose cycle ran at the next period (not at their time)
        self.key_bursts = 0  #: key frames beyond one per period (no cycle of their own)
        self.last_key_t = -math.inf  #: time of the last cycle made by a key frame (at once or deferred)
        self.started = False  #: start() armed the timer

    def start(self, t: float) -> None:
        """Arm the timer at time ``t`` (the first deadline is one fallback
        delay later)."""
        self.next_deadline = t + self.fallback_delay_s
        self.last_cycle_t = t
        self.started = True

    def is_key(self, arbitration_id: int) -> bool:
        return arbitration_id in self.key_ids

    def is_key_frame(self, msg: can.Message) -> bool:
        """A data frame of a key message (error and remote frames make no cycle)."""
        return msg.arbitration_id in self.key_ids and not msg.is_error_frame and not msg.is_remote_frame

    def key_frame(self, t: float) -> bool:
        """A key frame at ``t``: True when it makes its cycle now (at ``t``),
        False when the last key cycle was less than a period ago (its cycle
        is the deadline one period after that one; module doc)."""
        now, self.next_deadline, self.last_cycle_t, self.last_key_t, self.pending_key, deferred, burst = \
            key_frame_rule(t, self.period_s, self.fallback_delay_s, self.next_deadline, self.last_cycle_t,
                           self.last_key_t, self.pending_key)
        self.deferred_keys += deferred
        self.key_bursts += burst
        return now

    def timer_due(self, t: float) -> bool:
        """True when the timer deadline is at or before ``t``."""
        return t >= self.next_deadline

    def pop_deadline(self) -> float:
        """Consume the due deadline (the cycle time of a timer cycle, or of a
        deferred key cycle: :attr:`popped_key`) and schedule the next one a
        period (after a key cycle, the fallback delay) later."""
        d, self.popped_key, self.next_deadline, self.last_key_t = deadline_rule(
            self.next_deadline, self.period_s, self.fallback_delay_s, self.last_key_t, self.pending_key)
        self.last_cycle_t = d
        self.pending_key = False
        return d

    def run(self, frames: Iterable[can.Message], feed: Callable[[can.Message], object]) -> Iterator[tuple[float, bool]]:
        """The rule over ``frames`` in their order, on their timestamps:
        arms the timer at the first frame (unless started), and per frame
        yields (cycle time [s], a key cycle) for every deadline up to the
        frame's time, then feeds the frame (``feed``), then yields its own key cycle
        when it makes one at once. The caller runs each cycle as it is
        yielded (before the next frame is fed)."""
        for msg in frames:
            t = msg.timestamp
            if not self.started:
                self.start(t)
            while t >= self.next_deadline:
                d = self.pop_deadline()
                yield d, self.popped_key
            feed(msg)
            if self.is_key_frame(msg) and self.key_frame(t):
                yield t, True

    def skip_to(self, t: float) -> int:
        """Real-time catch-up: when the loop was blocked past several
        deadlines, drop all but the latest one at or before ``t``. Returns the
        number of deadlines dropped (missed cycles)."""
        if t < self.next_deadline + self.period_s:
            return 0
        n = int((t - self.next_deadline) // self.period_s)
        self.next_deadline += n * self.period_s
        return n

    def timeout(self, now: float, cap: float) -> float:
        """How long a blocking receive may wait at ``now`` [s], at most
        ``cap``, never negative."""
        return min(max(self.next_deadline - now, 0.0), cap)
