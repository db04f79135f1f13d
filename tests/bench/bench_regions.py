"""Benchmark of the region builder and the run-time lookup.

Measured in one run:

1. builder throughput on a slice of the default grid (48 conditions, one
   process): trajectories per second (wall and CPU), conditions per second;
2. the baseline: one scipy.integrate.solve_ivp (Radau, rtol 1e-6, exact load
   transfer, terminal events at the bounds) per trajectory, on initial states
   of the same slice; the ratio builder / baseline, and what a naive build of
   the full grid (every node of every condition) would cost with it;
3. the work units solved with the equilibria of all of them found in one
   batch first (as build_table does) against each finding its own;
4. the full default-grid build time on this machine with 2 workers: with
   --full it is built (minutes); otherwise estimated from the CPU time per
   condition of a random sample of the grid divided by 2 cores;
5. the lookup cost per query (mean, p50, p99; goal p99 <= 20 us).

    python tests/bench/bench_regions.py [--full] [--workers 2] [--table FILE]

A plain script, not collected by pytest. Other processes on the machine
slow the wall-clock figures; CPU-time figures are printed beside them.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from monitor.regions.builder import BuildContext, build_table, make_units
from monitor.regions.config import TableConfig
from monitor.regions.portrait import ConditionSolver
from monitor.tires.config import TireConfig
from monitor.vehicle.params import DrivelineParams, VehicleParams

DEG = math.pi / 180


def slice_rows() -> np.ndarray:
    mesh = np.meshgrid([0.3, 0.6, 1.0], [30 / 3.6, 80 / 3.6], [0.0, 30 * DEG], [400.0, 1000.0], [0.4, 0.6], indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def bench_builder(solver: ConditionSolver, rows: np.ndarray) -> dict:
    solver.solve(rows[:1])  # compile / warm up
    w0, c0 = time.perf_counter(), time.process_time()
    res = solver.solve(rows)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    n = int(res.n_simulated.sum())
    return {"conditions": rows.shape[0], "trajectories": n, "wall_s": wall, "cpu_s": cpu,
            "traj_per_s": n / wall, "traj_per_cpu_s": n / cpu}


def bench_scipy(solver: ConditionSolver, rows: np.ndarray, n_traj: int = 12, seed: int = 0) -> dict:
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(seed)
    model = solver.model
    rule = solver.stop_rule

    def beta_bound(t, y):
        return rule.beta_max_rad - abs(math.atan2(y[1], y[0]))

    def yaw_bound(t, y):
        return rule.r_max_radps - abs(y[2])

    beta_bound.terminal = yaw_bound.terminal = True
    picks = rng.integers(0, rows.shape[0], n_traj)
    b0 = rng.choice(solver.beta_nodes, n_traj)
    r0 = rng.choice(solver.r_nodes, n_traj)
    w0, c0 = time.perf_counter(), time.process_time()
    for k in range(n_traj):
        row = rows[picks[k]]
        inputs = solver.inputs(row[None])
        x0 = model.free_rolling_state(row[1], b0[k], r0[k], row[2] / model.vehicle.steering_ratio)[0]
        solve_ivp(model.ode(inputs), (0.0, solver.cls.horizon_s), x0, method="Radau", rtol=1e-6,
                  atol=[1e-6, 1e-6, 1e-7, 1e-5, 1e-5], events=(beta_bound, yaw_bound))
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return {"trajectories": n_traj, "wall_s": wall, "cpu_s": cpu, "traj_per_s": n_traj / wall,
            "traj_per_cpu_s": n_traj / cpu}


def estimate_full(solver: ConditionSolver, table: TableConfig, n_sample: int = 60, seed: int = 1) -> dict:
    rows = np.concatenate([u.inputs for u in make_units(table, solver.model.vehicle)])
    rng = np.random.default_rng(seed)
    sample = rows[rng.choice(rows.shape[0], n_sample, replace=False)]
    c0 = time.process_time()
    for r in sample:  # one by one: no sharing of T = 0 or batch effects in the estimate
        solver.solve(r[None])
    cpu = time.process_time() - c0
    per = cpu / n_sample
    return {"sample": n_sample, "cpu_per_condition_s": per, "conditions": rows.shape[0],
            "estimate_2_cores_s": per * rows.shape[0] / 2}


def bench_equilibria(solver: ConditionSolver, table: TableConfig, n_units: int = 24, seed: int = 3) -> dict:
    """The builder's work units solved as each finds its own equilibria (the baseline) and with the
    equilibria of all of them found in one batch first (what build_table does): CPU time of both, and
    whether the results are the same."""
    units = make_units(table, solver.model.vehicle)
    rng = np.random.default_rng(seed)
    picked = [units[k] for k in rng.choice(len(units), n_units, replace=False)]
    c0 = time.process_time()
    for u in picked:
        solver.condition_equilibria(u.inputs)
    eq_alone = time.process_time() - c0
    c0 = time.process_time()
    alone = [solver.solve(u.inputs) for u in picked]
    cpu_alone = time.process_time() - c0
    c0 = time.process_time()
    rows = np.concatenate([u.inputs for u in picked])
    eq = solver.condition_equilibria(rows)
    t_eq = time.process_time() - c0
    batched, k0 = [], 0
    for u in picked:
        n = u.inputs.shape[0]
        batched.append(solver.solve(u.inputs, equilibria=eq.take(np.arange(k0, k0 + n))))
        k0 += n
    cpu_batched = time.process_time() - c0
    same = all(np.array_equal(a.masks, b.masks) and np.array_equal(a.status, b.status) for a, b in zip(alone, batched))
    return {"units": n_units, "conditions": rows.shape[0], "cpu_alone_s": cpu_alone, "cpu_batched_s": cpu_batched,
            "cpu_equilibria_alone_s": eq_alone, "cpu_equilibria_batch_s": t_eq, "same": same}


def bench_lookup(path: str | None) -> dict | None:
    from monitor.regions.lookup import RegionLookup
    from monitor.regions.table import load_table

    try:
        table = load_table(path or "config/regions_default.npz")
    except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
        print(f"lookup: skipped ({exc})")
        return None
    from monitor.regions.axes import physical_rows

    lookup = RegionLookup(table)
    rng = np.random.default_rng(2)
    ax = table.axes
    coords = np.column_stack([rng.uniform(ax[n][0], ax[n][-1], 20000) for n in table.axis_names])
    q = np.column_stack([physical_rows(table.kind, table.normalization, coords),
                         rng.uniform(-0.3, 0.3, 20000), rng.uniform(-0.9, 0.9, 20000)])
    for row in q[:200]:
        lookup.query(*row)
    times = np.empty(q.shape[0])
    clock = time.perf_counter
    for k, row in enumerate(q):
        t0 = clock()
        lookup.query(*row)
        times[k] = clock() - t0
    us = times * 1e6
    return {"queries": q.shape[0], "us_per_query": float(us.mean()), "p50_us": float(np.percentile(us, 50)),
            "p99_us": float(np.percentile(us, 99))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--full", action="store_true", help="build the full default grid (2 workers) and time it")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--table", help="table for the lookup benchmark (default config/regions_default.npz)")
    args = ap.parse_args()

    table = TableConfig()
    ctx = BuildContext(VehicleParams(), DrivelineParams(), TireConfig(), table)
    solver = ConditionSolver.from_context(ctx)
    rows = slice_rows()

    b = bench_builder(solver, rows)
    print(f"builder, slice of {b['conditions']} conditions, 1 process: {b['trajectories']} trajectories in "
          f"{b['wall_s']:.2f} s wall / {b['cpu_s']:.2f} s CPU -> {b['traj_per_s']:.0f} traj/s "
          f"({b['traj_per_cpu_s']:.0f} per CPU s), {b['conditions'] / b['wall_s']:.2f} conditions/s")
    s = bench_scipy(solver, rows)
    print(f"baseline, scipy solve_ivp (Radau) per trajectory: {s['trajectories']} trajectories in "
          f"{s['wall_s']:.2f} s wall / {s['cpu_s']:.2f} s CPU -> {s['traj_per_s']:.2f} traj/s "
          f"({s['traj_per_cpu_s']:.2f} per CPU s)")
    print(f"ratio builder / baseline: {b['traj_per_cpu_s'] / s['traj_per_cpu_s']:.0f}x per CPU second "
          f"({b['traj_per_s'] / s['traj_per_s']:.0f}x wall)")
    n_nodes = solver.beta_nodes.size * solver.r_nodes.size
    naive = 15435 * n_nodes / s["traj_per_cpu_s"] / 2
    print(f"naive build (solve_ivp for all {n_nodes} nodes of all 15435 conditions) on 2 cores: ~{naive / 3600:.0f} h")
    q = bench_equilibria(solver, table)
    print(f"builder, {q['units']} random work units ({q['conditions']} conditions), 1 process: equilibria unit by unit "
          f"{q['cpu_equilibria_alone_s']:.1f} s CPU (baseline), in one batch {q['cpu_equilibria_batch_s']:.1f} s; "
          f"the units solved finding their own {q['cpu_alone_s']:.1f} s, with the batch's {q['cpu_batched_s']:.1f} s "
          f"({q['cpu_alone_s'] / q['cpu_batched_s']:.2f}x); regions {'identical' if q['same'] else 'DIFFERENT'}")
    e = estimate_full(solver, table)
    print(f"full default grid, estimate from {e['sample']} random conditions: {e['cpu_per_condition_s'] * 1e3:.0f} ms CPU "
          f"per condition -> {e['estimate_2_cores_s'] / 60:.1f} min on 2 dedicated cores")
    if args.full:
        w0 = time.perf_counter()
        rep = build_table(ctx, workers=args.workers, progress=True)
        wall = time.perf_counter() - w0
        print(f"full default grid built with {args.workers} workers: {wall / 60:.1f} min wall, "
              f"{rep.trajectories} trajectories ({rep.trajectories / wall:.0f} traj/s)")
    lk = bench_lookup(args.table)
    if lk:
        print(f"lookup: {lk['us_per_query']:.1f} us per query over {lk['queries']} random queries, "
              f"p50 {lk['p50_us']:.1f} us, p99 {lk['p99_us']:.1f} us (goal p99 <= 20 us)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
