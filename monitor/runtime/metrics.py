"""Health figures of the running daemon: frame and cycle counters, cycle
latency percentiles and missed deadlines, reported once per health interval.

Cycle latency [s] is measured from the moment a cycle became due (the
receive timestamp of the key frame, or the timer deadline) to the moment its
command frame was handed to the bus. A *missed deadline* is a cycle whose
command went out more than one cycle period after it became due, or a timer
deadline that passed without a cycle (the loop was blocked).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ["HealthMetrics", "HealthReport"]

#: decimals of the rounded fields of HealthReport.as_fields
_ROUNDING = {"interval_s": 3, "frames_per_s": 1}


@dataclass(frozen=True)
class HealthReport:
    """Figures over one health interval (rates per second, times in s)."""

    interval_s: float
    frames: int
    frames_per_s: float
    rejected: dict[str, int]  #: rejected frames by reason in this interval
    cycles: int
    key_cycles: int
    timer_cycles: int
    cycle_time_p50_s: float
    cycle_time_p99_s: float
    cycle_time_max_s: float
    missed_deadlines: int
    send_errors: int
    bus_errors: int
    bus_up: bool
    total_cycles: int
    total_frames: int
    state: str = ""

    def as_fields(self) -> dict[str, object]:
        """Flat, JSON-ready view for structured logs (times in ms, ``state`` when known)."""
        out: dict[str, object] = {"event": "health"}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.startswith("cycle_time_"):
                out[f.name[:-1] + "ms"] = round(v * 1e3, 4)
            elif f.name in _ROUNDING:
                out[f.name] = round(v, _ROUNDING[f.name])
            elif f.name == "rejected":
                out[f.name] = dict(v)
            elif f.name != "state" or v:
                out[f.name] = v
        return out

    def text(self) -> str:
        rej = ", ".join(f"{k}={v}" for k, v in sorted(self.rejected.items()) if v) or "none"
        return (
            f"health: {self.frames_per_s:.0f} frames/s, rejects {rej}, "
            f"{self.cycles} cycles ({self.timer_cycles} by timer), "
            f"cycle time p50 {self.cycle_time_p50_s * 1e3:.3f} ms p99 {self.cycle_time_p99_s * 1e3:.3f} ms "
            f"max {self.cycle_time_max_s * 1e3:.3f} ms, missed deadlines {self.missed_deadlines}, "
            f"bus {'up' if self.bus_up else 'DOWN'}"
            + (f", send errors {self.send_errors}" if self.send_errors else "")
            + (f", state {self.state}" if self.state else "")
        )


@dataclass
class HealthMetrics:
    """Counters updated by the daemon loop (one thread); ``report`` closes an
    interval. Latencies go to a preallocated ring so a cycle costs O(1)."""

    period_s: float
    capacity: int = 65536
    frames: int = 0
    cycles: int = 0
    key_cycles: int = 0
    timer_cycles: int = 0
    missed_deadlines: int = 0
    send_errors: int = 0
    bus_errors: int = 0
    total_cycles: int = 0
    total_frames: int = 0
    _lat: np.ndarray = field(init=False, repr=False)
    _n: int = field(default=0, init=False, repr=False)
    _t0: float | None = field(default=None, init=False, repr=False)
    _rejected_base: dict[str, int] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        self._lat = np.empty(self.capacity)

    def start(self, now: float) -> None:
        self._t0 = now

    def frame(self) -> None:
        self.frames += 1

    def cycle(self, latency_s: float, by_timer: bool) -> None:
        self.cycles += 1
        if by_timer:
            self.timer_cycles += 1
        else:
            self.key_cycles += 1
        if latency_s > self.period_s:
            self.missed_deadlines += 1
        self._lat[self._n % self.capacity] = latency_s
        self._n += 1

    def skipped_deadlines(self, n: int) -> None:
        """Timer deadlines that passed while the loop was busy or blocked."""
        self.missed_deadlines += n

    def report(self, now: float, rejected_total: Mapping[str, int], bus_up: bool, state: str = "") -> HealthReport:
        """Figures since the previous report; resets the interval counters.

        ``rejected_total`` are the decoder's cumulative counters; the report
        holds their increase over the interval."""
        t0 = self._t0 if self._t0 is not None else now
        dt = max(now - t0, 1e-9)
        n = min(self._n, self.capacity)
        if n:
            lat = self._lat[:n]
            p50, p99 = np.percentile(lat, [50.0, 99.0])
            mx = float(lat.max())
        else:
            p50 = p99 = mx = float("nan")
        rejected = {k: int(v) - int(self._rejected_base.get(k, 0)) for k, v in rejected_total.items()}
        self._rejected_base = {k: int(v) for k, v in rejected_total.items()}
        self.total_cycles += self.cycles
        self.total_frames += self.frames
        rep = HealthReport(dt, self.frames, self.frames / dt, rejected, self.cycles, self.key_cycles, self.timer_cycles,
                           float(p50), float(p99), mx, self.missed_deadlines, self.send_errors, self.bus_errors, bus_up,
                           self.total_cycles, self.total_frames, state)
        self.frames = self.cycles = self.key_cycles = self.timer_cycles = 0
        self.missed_deadlines = self.send_errors = self.bus_errors = 0
        self._n = 0
        self._t0 = now
        return rep
