"""How fast this machine runs Python, and the time scale the daemon tests run at.

Under QEMU software emulation the guest runs Python many times slower than
the host, and slower still when the host is busy. The daemon tests therefore
run the system under test on a stretched clock (``$STABMON_TIME_SCALE`` = k,
:mod:`monitor.timescale`): k wall seconds per logical second, the replayed
logs stretched by k, so that every process has k times more CPU time per
logical second.

k is chosen from :func:`measure`, the wall time of a fixed piece of pure
Python (loads, stores, integer arithmetic: what the daemon's loop is made
of) taken in the guest at the start of its session::

    k = max(K_FLOOR, measured / REALTIME_BENCH_S), rounded up to a multiple of 0.5

``REALTIME_BENCH_S`` is the time the piece may take on a machine that runs
the daemon tests in real time with margin; ``K_FLOOR`` keeps a margin for the
host getting busier after the measurement. A slow or busy host gives a
larger k: the tests take longer instead of failing on time. A host that gets
busy later can still stall the guest for longer than k times a timeout; the
daemon tests play such a drive again (tests/test_vcan_daemon.py,
``_judged_drive``). A host with vcan0 runs at k = 1 (no measurement), and a
k set in ``$STABMON_TIME_SCALE`` on the host is kept.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from dataclasses import dataclass

from monitor.timescale import ENV, TimeScale

#: wall time [s] of :func:`fixed_work` on a machine that keeps the daemon tests' 10 ms cycles
#: in real time with margin (1.7 times its CPU time on this project's 2-core development host;
#: the emulated guest's vCPUs also stall while the host runs other work, which k has to cover)
REALTIME_BENCH_S = 0.06
#: smallest k in the emulated guest
K_FLOOR = 4.0
#: times :func:`fixed_work` runs in :func:`measure` (the median is taken)
RUNS = 3


def fixed_work(n: int = 100_000) -> int:
    """The fixed piece of Python whose wall time measures the machine's speed."""
    acc = 0
    table = [0] * 1024
    for i in range(n):
        table[i & 1023] = i * 3 + (acc >> 3)
        acc = (acc + table[(i * 7) & 1023]) & 0xFFFFFFF
    return acc


def measure(runs: int = RUNS) -> float:
    """Median wall time [s] of ``runs`` runs of :func:`fixed_work`."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fixed_work()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def choose_scale(bench_s: float) -> float:
    """k for a machine where :func:`fixed_work` took ``bench_s`` [s] (module doc)."""
    k = max(K_FLOOR, bench_s / REALTIME_BENCH_S)
    return math.ceil(k * 2.0 - 1e-9) / 2.0


@dataclass(frozen=True)
class Choice:
    """The time scale of a guest session and where it came from."""

    k: float
    bench_s: float | None  #: the measurement (None: k given in the environment)
    source: str

    def describe(self) -> str:
        bench = f"; fixed Python work {self.bench_s * 1e3:.0f} ms (real time: <= {REALTIME_BENCH_S * 1e3:.0f} ms)" \
            if self.bench_s is not None else ""
        return f"time scale k = {self.k:g} ({self.source}{bench})"


def apply_in_guest(environ=os.environ) -> Choice:
    """In the guest, at the start of its session: keep a k set in ``$STABMON_TIME_SCALE``, else
    measure and set it, so every process the tests start (daemon, simulator) inherits it."""
    given = environ.get(ENV, "").strip()
    if given:
        return Choice(TimeScale.from_env(environ).k, None, f"${ENV}")
    bench = measure()
    k = choose_scale(bench)
    environ[ENV] = f"{k:g}"
    return Choice(k, bench, "measured in the guest")
