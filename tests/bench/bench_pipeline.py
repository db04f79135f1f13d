"""Cost of one pipeline cycle (goal: well under 1 ms per cycle).

Snapshots come from the 5-DoF model (tests/pipeline_scenarios.py): a
straight-line excitation and a cornering excitation that saturates the rear
axle (every estimator, all four monitors and the state machine through
INIT, ARMED, ACTIVE and ABORTED), with the region lookup of monitor.regions
over a synthetic table of the default grid's size (41 x 41 state nodes; disks
growing with mu, shrinking with T). Figures, all measured in this run on this
machine:

* pipeline: median, p99 and max of Pipeline.step per cycle, as wall time
  and as the thread's CPU time (the machine is shared: wall-time tails
  include preemption, CPU time does not);
* baseline: the same pipeline with the tire models behind their numpy
  ``forces`` API (no scalar kernel), i.e. what the per-cycle tire calls
  would cost without the scalar path; ratio baseline / pipeline;
* the same pipeline with the plausibility checks off: their cost per cycle;
* the same pipeline without the two-axle friction fit: its cost per cycle;
* the share of the 1 ms budget the p99 uses.

Run: .venv/bin/python tests/bench/bench_pipeline.py [--repeat N]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import math
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from pipeline_scenarios import (  # noqa: E402
    BRAKES,
    DRIVELINE,
    VEHICLE,
    const,
    ramp,
    request_values,
    signals,
    simulate,
    snapshots,
    tires,
)

from monitor.activation.config import ActivationConfig  # noqa: E402
from monitor.estimation.config import EstimatorConfig  # noqa: E402
from monitor.monitors.config import MonitorsConfig  # noqa: E402
from monitor.monitors.plausibility import PlausibilityConfig  # noqa: E402
from monitor.pipeline import Pipeline  # noqa: E402
from monitor.regions.lookup import RegionLookup  # noqa: E402
from monitor.tires.base import TireModel  # noqa: E402


def default_size_table():
    """A RegionTable on the default input grid with synthetic disk regions."""
    import numpy as np

    from monitor.regions.params import hash_params_document
    from monitor.regions.region import StateGrid
    from monitor.regions.table import INPUT_AXES, RegionTable

    axes = {
        "mu": np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0]),
        "vx_mps": np.array([20, 30, 40, 50, 60, 70, 80, 100, 120]) / 3.6,
        "steer_wheel_rad": np.deg2rad([0, 10, 20, 30, 45, 60, 90]),
        "torque_nm": np.array([0, 200, 400, 600, 800, 1000, 1200.0]),
        "bias_front": np.array([0.3, 0.4, 0.5, 0.6, 0.7]),
    }
    grid = StateGrid(np.deg2rad(np.linspace(-20, 20, 41)), np.deg2rad(np.linspace(-60, 60, 41)))
    shape = tuple(axes[n].size for n in INPUT_AXES)
    mu, v, d, t, b = np.meshgrid(*(axes[n] for n in INPUT_AXES), indexing="ij")
    radius = 0.25 + 0.75 * mu * (1 - 0.45 * t / 1200 * (1.2 - b)) * (1 - 0.2 * v / 33.3) * (1 - 0.2 * d / 1.6)
    B, R = grid.mesh()
    rho = np.hypot(B / grid.beta_scale_rad, R / grid.r_scale_radps)
    masks = rho <= radius[..., None, None]
    doc = {"vehicle": {"synthetic": True}}
    return RegionTable(axes, grid, masks, np.zeros(shape, np.int8), np.zeros((*shape, 2)),
                       np.ones(shape, np.int32), doc, hash_params_document(doc), {}, "bench")


class NumpyOnly(TireModel):
    """The same tire without its scalar kernel (numpy forces only)."""

    def __init__(self, model: TireModel):
        self.model = model

    def forces(self, s, alpha, fz, mu):
        return self.model.forces(s, alpha, fz, mu)

    def slip_for_fx(self, fx, fz, mu, alpha=0.0):
        return self.model.slip_for_fx(fx, fz, mu, alpha)


def scenario_snapshots():
    straight = simulate(15.0, 6.0, propulsion=lambda t: 360.0 if 1.05 <= t < 4.05 else 60.0,
                        brake_rear=lambda t: 300.0 if 1.05 <= t < 4.05 else 0.0, mu=0.6)
    v1 = signals(straight)
    v1.update(request_values(straight.t, 1.0, 600.0, 0.5, t_end=4.0))
    corner = simulate(15.0, 4.0, delta=const(math.radians(2.0)), propulsion=ramp(1.05, 1.55, 80.0, 410.0),
                      brake_rear=ramp(1.05, 1.55, 0.0, 770.0), mu=0.4)
    v2 = signals(corner)
    v2.update(request_values(corner.t, 1.0, 1100.0, 0.3))
    return snapshots(v1, straight.t), snapshots(v2, corner.t)


def time_cycles(make, runs, repeat: int) -> tuple[list[float], list[float]]:
    """(wall, cpu) seconds per cycle."""
    wall, cpu = [], []
    clock, tclock = time.perf_counter_ns, time.thread_time_ns
    for _ in range(repeat):
        for snaps in runs:
            p = make()
            step = p.step
            gc.disable()
            try:
                for s in snaps:
                    c0, t0 = tclock(), clock()
                    step(s)
                    t1, c1 = clock(), tclock()
                    wall.append((t1 - t0) * 1e-9)
                    cpu.append((c1 - c0) * 1e-9)
            finally:
                gc.enable()
    return wall, cpu


def stats(xs: list[float]) -> tuple[float, float, float]:
    xs = sorted(xs)
    return statistics.median(xs), xs[min(len(xs) - 1, int(0.99 * len(xs)))], xs[-1]


def line(label: str, xs: list[float]) -> str:
    med, p99, mx = stats(xs)
    return f"  {label:<28} median {med * 1e6:7.1f} us   p99 {p99 * 1e6:7.1f} us   max {mx * 1e6:8.1f} us"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="passes over the scenarios")
    args = ap.parse_args(argv)
    runs = scenario_snapshots()
    t0 = time.perf_counter()
    lookup = RegionLookup(default_size_table())
    t_lookup = time.perf_counter() - t0
    front, rear = tires()

    def make(f=front, r=rear):
        return Pipeline(VEHICLE, DRIVELINE, BRAKES, f, r, EstimatorConfig(), MonitorsConfig(), ActivationConfig(), lookup)

    t0 = time.perf_counter()
    make()  # builds (and caches) the rear peak-slip table
    t_build = time.perf_counter() - t0
    time_cycles(make, runs, 1)  # warm-up
    n = sum(len(r) for r in runs)
    states = set()
    for snaps in runs:
        p = make()
        states |= {p.step(s).state.name for s in snaps}
    wall, cpu = time_cycles(make, runs, args.repeat)
    nf, nr = NumpyOnly(front), NumpyOnly(rear)
    bwall, bcpu = time_cycles(lambda: make(nf, nr), runs, 1)
    # the plausibility checks (monitor.monitors.plausibility) off: their cost is the difference
    no_checks = MonitorsConfig(plausibility=PlausibilityConfig(enabled=False))
    pwall, pcpu = time_cycles(lambda: Pipeline(VEHICLE, DRIVELINE, BRAKES, front, rear, EstimatorConfig(), no_checks,
                                               ActivationConfig(), lookup), runs, args.repeat)
    # the two-axle friction fit off (estimators.friction.slip_fit: false): its cost is the difference
    base = EstimatorConfig()
    no_fit = dataclasses.replace(base, friction=dataclasses.replace(base.friction, slip_fit=False))
    fwall, fcpu = time_cycles(lambda: Pipeline(VEHICLE, DRIVELINE, BRAKES, front, rear, no_fit, MonitorsConfig(),
                                               ActivationConfig(), lookup), runs, args.repeat)
    print(f"pipeline cycle over {n * args.repeat} cycles (states seen: {', '.join(sorted(states))})")
    print(f"  region lookup built in {t_lookup:.2f} s, first pipeline (peak-slip table) in {t_build:.2f} s")
    print(line("pipeline, wall time", wall))
    print(line("pipeline, CPU time", cpu))
    print(line("baseline (numpy tires), wall", bwall))
    print(line("baseline (numpy tires), CPU", bcpu))
    print(line("without plausibility, CPU", pcpu))
    print(line("without friction fit, CPU", fcpu))
    (med, p99, _), (bmed, bp99, _) = stats(cpu), stats(bcpu)
    pmed, pp99, _ = stats(pcpu)
    print(f"  plausibility checks (CPU): median +{(med - pmed) * 1e6:.1f} us   p99 +{(p99 - pp99) * 1e6:.1f} us per cycle")
    fmed, fp99, _ = stats(fcpu)
    print(f"  friction fit (CPU): median +{(med - fmed) * 1e6:.1f} us   p99 +{(p99 - fp99) * 1e6:.1f} us per cycle")
    print(f"  ratio baseline / pipeline (CPU): median {bmed / med:5.2f}x   p99 {bp99 / p99:5.2f}x")
    print(f"  p99 uses {100 * p99 / 1e-3:5.1f} % (CPU) / {100 * stats(wall)[1] / 1e-3:5.1f} % (wall) of the 1 ms budget")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
