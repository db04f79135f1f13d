"""When a monitor cycle runs: on the key message, else by timer (design
04-monitor.md: one cycle per arrival of the cycle's key message, or a timer).

The rule, the same in the daemon (wall-clock time) and in replay (the log's
timestamps, virtual time):

* a frame whose arbitration ID is a key ID makes a cycle at its timestamp;
* if no key frame came for ``fallback_delay_s`` after the last cycle, a
  timer cycle runs at that deadline, and then every ``period_s`` until a key
  frame arrives again, so a silent bus still yields INHIBIT/ABORT on time;
* with no key IDs at all the timer alone runs the cycles, every period.

The scheduler holds no clock; callers pass times [s]. It is pure state and
cheap: one comparison per frame.
"""

from __future__ import annotations

import math
from typing import Iterable

__all__ = ["CycleScheduler"]


class CycleScheduler:
    """Key-message / timer-fallback cycle rule.

    ``period_s``: nominal cycle period [s] (10 ms default).
    ``key_ids``: arbitration IDs of the key message(s).
    ``fallback_delay_s``: silence after a cycle before the timer takes
    over [s]; default 1.5 periods, so normal jitter of the key message does
    not cause an extra timer cycle while one lost key frame costs only half a
    period of delay.
    """

    __slots__ = ("period_s", "fallback_delay_s", "key_ids", "next_deadline", "last_cycle_t")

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

    def start(self, t: float) -> None:
        """Arm the timer at time ``t`` (the first deadline is one fallback
        delay later)."""
        self.next_deadline = t + self.fallback_delay_s
        self.last_cycle_t = t

    def is_key(self, arbitration_id: int) -> bool:
        return arbitration_id in self.key_ids

    def key_cycle(self, t: float) -> None:
        """Record a cycle made by a key frame at ``t``."""
        self.last_cycle_t = t
        self.next_deadline = t + self.fallback_delay_s

    def timer_due(self, t: float) -> bool:
        """True when the timer deadline is at or before ``t``."""
        return t >= self.next_deadline

    def pop_deadline(self) -> float:
        """Consume the due deadline (the cycle time of a timer cycle) and
        schedule the next one a period later."""
        d = self.next_deadline
        self.last_cycle_t = d
        self.next_deadline = d + self.period_s
        return d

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
