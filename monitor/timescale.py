"""A stretched wall clock for running the real-time processes slower than real time.

Under software emulation (a QEMU guest without KVM) Python runs many times
slower than on the host, so the daemon and the simulated car cannot keep a
10 ms cycle. With a time scale ``k`` every process of the system under test
reads one clock whose seconds last ``k`` wall seconds:

    logical time = wall time / k

Everything the processes decide on (cycle periods, input timeouts, the lag
guard, the timer fallback, reconnect delays, health intervals, the car's
10 ms step) is in logical seconds; only where wall time enters a process (a
clock read, a sleep, a receive timeout, a kernel receive stamp) is it
converted, by this class. The physics, the decoder's checks and the state
machine see the same logical times at every ``k``; the guest simply gets
``k`` wall seconds for each logical second of work.

``k`` comes from ``$STABMON_TIME_SCALE`` (default 1: real time). It is a
test facility: on a car, ``k`` > 1 makes every timeout ``k`` times longer.
Because logical time is wall time divided by ``k`` (no per-process origin),
every process of one run agrees on it.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from monitor.errors import ConfigError

__all__ = ["ENV", "MAX_SCALE", "TimeScale"]

#: environment variable holding k
ENV = "STABMON_TIME_SCALE"
#: largest accepted k (a logical 10 ms cycle then lasts 10 s)
MAX_SCALE = 1000.0


@dataclass(frozen=True)
class TimeScale:
    """The clock of one run: ``k`` wall seconds per logical second (``k`` >= 1).

    ``wall_time``, ``wall_monotonic``, ``wall_sleep``: the wall clock it
    stretches (``time.time``, ``time.monotonic``, ``time.sleep``; tests pass a
    virtual one)."""

    k: float = 1.0
    wall_time: Callable[[], float] = field(default=time.time, repr=False, compare=False)
    wall_monotonic: Callable[[], float] = field(default=time.monotonic, repr=False, compare=False)
    wall_sleep: Callable[[float], None] = field(default=time.sleep, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (isinstance(self.k, (int, float)) and math.isfinite(self.k) and 1.0 <= self.k <= MAX_SCALE):
            raise ConfigError(f"time scale: expected a number within 1..{MAX_SCALE:g}, got {self.k!r}")
        object.__setattr__(self, "k", float(self.k))

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> TimeScale:
        """The scale ``$STABMON_TIME_SCALE`` sets (unset or empty: 1)."""
        text = (os.environ if environ is None else environ).get(ENV, "").strip()
        if not text:
            return cls()
        try:
            k = float(text)
        except ValueError:
            k = math.nan
        if not (math.isfinite(k) and 1.0 <= k <= MAX_SCALE):
            raise ConfigError(f"${ENV}: expected a number within 1..{MAX_SCALE:g} (wall seconds per second), got {text!r}")
        return cls(k)

    @property
    def real_time(self) -> bool:
        """True for k = 1 (every conversion is the identity)."""
        return self.k == 1.0

    # -- clock reads: wall -> logical ---------------------------------------
    def time(self) -> float:
        """Logical ``time.time()`` [s] (the epoch of kernel receive stamps, divided by k)."""
        return self.wall_time() / self.k

    def monotonic(self) -> float:
        """Logical ``time.monotonic()`` [s]."""
        return self.wall_monotonic() / self.k

    def stamp(self, wall_t: float) -> float:
        """A wall-clock stamp in the epoch of ``time.time()`` (a frame's receive time) as logical time [s]."""
        return wall_t / self.k

    def logical_s(self, wall_s: float) -> float:
        """A wall-clock duration as logical seconds."""
        return wall_s / self.k

    # -- waits: logical -> wall ---------------------------------------------
    def wall_s(self, logical_s: float) -> float:
        """How many wall seconds ``logical_s`` logical seconds last."""
        return logical_s * self.k

    def sleep(self, logical_s: float) -> None:
        """Sleep ``logical_s`` logical seconds."""
        self.wall_sleep(logical_s * self.k)

    def describe(self) -> str:
        return "real time" if self.real_time else f"time scale {self.k:g} (1 s lasts {self.k:g} s of wall time)"
