"""Validation-set benchmark: the decision layer on the whole seeded set
(``stabmon validate``, monitor.sim.validation), with its wall time.

Prints the figures per monitor and for the fused decision and the issue's
criteria, and the cost per case against a baseline measured in the same
run: the open-loop simulation alone of the first cases (what any
validation needs at least).

Run: .venv/bin/python tests/bench/bench_validate.py [--count 200] [--seed 0] [--jobs 2] [--out DIR]
Exit code 1 when a criterion fails (as ``stabmon validate``).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

from monitor.config.loader import default_config_path, load_config_and_mapping
from monitor.runtime.core import build_core, load_region_lookup
from monitor.sim.car import CarSetup, SimulatedCar
from monitor.sim.replay_set import TIME_ORIGIN
from monitor.sim.validation import format_report, validate_cases, write_report
from monitor.sim.validation_set import make_cases


def open_loop_seconds(cases) -> float:
    """Wall time [s] per case of the open-loop simulation alone."""
    t0 = time.perf_counter()
    for c in cases:
        setup = CarSetup(plant=c.plant.apply(), time_origin=TIME_ORIGIN, friction_estimate=c.friction_estimate)
        SimulatedCar(c.manoeuvre_obj(), setup, seed=c.seed).run()
    return (time.perf_counter() - t0) / len(cases)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--out", default="out/bench_validate", help="report.json goes here")
    args = ap.parse_args()

    cfg, mapping = load_config_and_mapping(default_config_path())
    lookup = load_region_lookup(cfg)
    cases = make_cases(args.count, args.seed)
    open_loop_seconds(cases[:1])  # compile / load the caches
    base = open_loop_seconds(cases[:5])
    period = cfg.bus.command_period_s
    t0 = time.perf_counter()
    report = validate_cases(cases, lambda: build_core(cfg, mapping, lookup=lookup), period_s=period,
                            fallback_delay_s=cfg.service.fallback_delay_periods * period, jobs=args.jobs,
                            settings={"count": args.count, "seed": args.seed, "table": str(cfg.table.path)})
    wall = time.perf_counter() - t0
    write_report(report, pathlib.Path(args.out) / "report.json")
    print(format_report(report))
    print(f"\n{len(cases)} cases (each simulated open and closed loop, both replayed) in {wall:.1f} s with "
          f"{args.jobs} process(es): {wall * args.jobs / len(cases):.2f} s of a process per case; "
          f"baseline, the open-loop simulation alone: {base:.2f} s per case "
          f"({wall * args.jobs / len(cases) / base:.1f}x)")
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
