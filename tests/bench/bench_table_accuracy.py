"""Accuracy of the region lookup against fresh simulation at exact inputs.

Random off-grid inputs (mu, vx, steering-wheel angle of either sign, T, b_f)
and initial states are classified twice:

* by the run-time lookup of the table (``RegionLookup.query``), and
* by simulating the 5-DoF model at exactly those inputs from exactly that
  state, classified as the builder classifies grid nodes
  (``ConditionSolver.classify_states``, with the table's own classification
  and builder settings).

Three state sets per input: uniform over the table's initial-state grid; near
the condition's own stable equilibrium; near the steady state before the
excitation (the same mu, vx, steering with T = 0), where an excitation
starts. "Near" is uniform within +-1 deg of beta and +-3 deg/s of r.

Reported per set: "stable but diverges" (the lookup says inside, the
simulation is unstable: must be 0), the states the lookup calls inside that
lock the rear wheels or leave the bounds when simulated to the horizon
without the classification's early settle stop (must be 0), and "unstable
but converges" (the lookup says outside, the simulation is stable) as a
share of the truly stable states, over all inputs and over the inputs inside
the table's own input ranges (on utilization axes the sampled steering and
torque can lie beyond them); the lookup's cost per query (p50/p99).

    python tests/bench/bench_table_accuracy.py [--n 10000] [--seed 1] [--table FILE] [--config FILE]
        [--json FILE]

A plain script, not collected by pytest. Exit 1 when a "stable but diverges"
case is found, or a state the lookup calls inside diverges when run to the
horizon.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import Counter

import numpy as np

from monitor.config.loader import default_config_path, load_config
from monitor.config.schema import build
from monitor.regions.builder import BuildContext
from monitor.regions.config import TableConfig
from monitor.regions.lookup import RegionLookup
from monitor.regions.params import model_params_hash
from monitor.regions.portrait import ConditionSolver
from monitor.regions.table import load_table
from monitor.vehicle.integrate import Status

DEG = math.pi / 180
NEAR_BETA = 1.0 * DEG
NEAR_R = 3.0 * DEG


def sample_inputs(rng: np.random.Generator, n: int, args) -> np.ndarray:
    """(n, 5) rows (mu, vx [m/s], steer [rad], T [Nm], b_f) uniform over the ranges."""
    return np.column_stack([
        rng.uniform(args.mu[0], args.mu[1], n),
        rng.uniform(args.speed[0], args.speed[1], n) / 3.6,
        rng.uniform(-args.steer, args.steer, n) * DEG,
        rng.uniform(args.torque[0], args.torque[1], n),
        rng.uniform(args.bias[0], args.bias[1], n),
    ])


def lookup_inside(lookup: RegionLookup, rows: np.ndarray, beta: np.ndarray,
                  r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lookup verdicts, per-query times [s] and the lookup's reasons."""
    inside = np.zeros(rows.shape[0], bool)
    times = np.empty(rows.shape[0])
    reasons = np.empty(rows.shape[0], dtype=object)
    q = lookup.query
    clock = time.perf_counter
    for k in range(rows.shape[0]):
        mu, vx, st, T, bf = rows[k]
        t0 = clock()
        res = q(mu, vx, st, T, bf, beta[k], r[k])
        times[k] = clock() - t0
        inside[k] = res.inside
        reasons[k] = res.reason.split(":")[0] if not res.reason.startswith("no region") else res.reason
    return inside, times, reasons


def truth(solver: ConditionSolver, rows: np.ndarray, beta: np.ndarray, r: np.ndarray, batch: int = 4000) -> np.ndarray:
    out = np.zeros(rows.shape[0], bool)
    for s in range(0, rows.shape[0], batch):
        sl = slice(s, s + batch)
        out[sl] = solver.classify_states(rows[sl], beta[sl], r[sl])
    return out


def diverges_open_ended(solver: ConditionSolver, rows: np.ndarray, beta: np.ndarray, r: np.ndarray,
                        batch: int = 4000) -> np.ndarray:
    """Trajectories that leave the bounds or lock the rear wheels when run
    to the horizon without the early settle stop (a stricter judge of
    "stable" than the builder's classification, which stops a trajectory
    once it has settled)."""
    bad = (Status.REAR_LOCK, Status.BETA_BOUND, Status.YAW_BOUND, Status.NONFINITE)
    out = np.zeros(rows.shape[0], bool)
    for s in range(0, rows.shape[0], batch):
        sl = slice(s, s + batch)
        nan = np.full(rows[sl].shape[0], np.nan)
        out[sl] = np.isin(solver.simulate(rows[sl], beta[sl], r[sl], (nan, nan, nan)).status, bad)
    return out


def in_domain(table, rows: np.ndarray) -> np.ndarray:
    """Inputs whose table coordinates lie inside every axis's range (mu above
    the top is clamped by the lookup and counts as inside)."""
    from monitor.regions.axes import table_coordinates

    mu = np.minimum(rows[:, 0], table.axes["mu"][-1])
    phys = np.column_stack([mu, rows[:, 1], np.abs(rows[:, 2]), rows[:, 3], rows[:, 4]])
    x = table_coordinates(table.kind, table.normalization, phys)
    ok = np.ones(rows.shape[0], bool)
    for k, n in enumerate(table.axis_names):
        ax = table.axes[n]
        ok &= (x[:, k] >= ax[0] - 1e-9) & (x[:, k] <= ax[-1] + 1e-9)
    return ok


def report(name: str, inside: np.ndarray, stable: np.ndarray, valid: np.ndarray, reasons: np.ndarray) -> dict:
    inside, stable, reasons = inside[valid], stable[valid], reasons[valid]
    n_stable = int(stable.sum())
    sbd = int((inside & ~stable).sum())
    ubc = int((~inside & stable).sum())
    rec = {"set": name, "queries": int(valid.sum()), "truly_stable": n_stable, "lookup_inside": int(inside.sum()),
           "stable_but_diverges": sbd, "unstable_but_converges": ubc,
           "unstable_but_converges_share": (ubc / n_stable) if n_stable else float("nan")}
    print(f"{name:<44} queries {rec['queries']:6d}  truly stable {n_stable:6d}  lookup inside {rec['lookup_inside']:6d}  "
          f"stable-but-diverges {sbd:4d}  unstable-but-converges {ubc:6d} "
          f"({100 * rec['unstable_but_converges_share']:.1f} % of the stable)")
    # why the lookup refused the states that converge: outside a region, an empty corner, no region ...
    why = Counter(reasons[~inside & stable].tolist())
    rec["unstable_but_converges_reasons"] = dict(why.most_common())
    if why:
        print("    " + ", ".join(f"{k} {v}" for k, v in why.most_common()))
    return rec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="random input sets (each with three states)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--config", default=None)
    ap.add_argument("--table", default=None, help="table file (default: the config's)")
    ap.add_argument("--mu", type=float, nargs=2, default=(0.2, 1.0))
    ap.add_argument("--speed", type=float, nargs=2, default=(20.0, 120.0), help="km/h")
    ap.add_argument("--steer", type=float, default=90.0, help="max |steering-wheel angle| [deg]")
    ap.add_argument("--torque", type=float, nargs=2, default=(0.0, 1200.0), help="Nm")
    ap.add_argument("--bias", type=float, nargs=2, default=(0.3, 0.7))
    ap.add_argument("--json", default=None, help="write the figures here")
    ap.add_argument("--baseline-table", default=None, metavar="FILE",
                    help="also judge this table (built for the same vehicle) on the same queries")
    args = ap.parse_args(argv)

    cfg = load_config(args.config or default_config_path(), check_database=False)
    base = os.path.dirname(os.path.abspath(cfg.source)) if cfg.source else None
    table = load_table(args.table or cfg.table.path,
                       expected_params_hash=model_params_hash(cfg.vehicle, cfg.driveline, cfg.tires, base_dir=base))
    lookups = {"table": RegionLookup(table)}
    if args.baseline_table:  # the same vehicle: the same parameter hash
        lookups["baseline"] = RegionLookup(load_table(
            args.baseline_table,
            expected_params_hash=model_params_hash(cfg.vehicle, cfg.driveline, cfg.tires, base_dir=base)))
    tcfg = build(TableConfig, {"path": "-", **table.settings}, file=args.table or cfg.table.path, path="table")
    solver = ConditionSolver.from_context(BuildContext(cfg.vehicle, cfg.driveline, cfg.tires, tcfg, base))

    rng = np.random.default_rng(args.seed)
    rows = sample_inputs(rng, args.n, args)
    beta_grid, r_grid = table.grid.beta_rad, table.grid.r_radps
    sets = {}
    # uniform over the state grid
    sets["uniform state"] = (rng.uniform(beta_grid[0], beta_grid[-1], args.n), rng.uniform(r_grid[0], r_grid[-1], args.n),
                             np.ones(args.n, bool))
    # near the condition's own stable equilibrium
    e, ok = solver.equilibria(rows)
    sets["near own equilibrium"] = (np.where(ok, e.beta_rad, 0.0) + rng.uniform(-NEAR_BETA, NEAR_BETA, args.n),
                                    np.where(ok, e.r_radps, 0.0) + rng.uniform(-NEAR_R, NEAR_R, args.n), ok)
    # near the steady state before the excitation (T = 0)
    rows0 = rows.copy()
    rows0[:, 3] = 0.0
    e0, ok0 = solver.equilibria(rows0)
    sets["near start (T = 0) state"] = (np.where(ok0, e0.beta_rad, 0.0) + rng.uniform(-NEAR_BETA, NEAR_BETA, args.n),
                                        np.where(ok0, e0.r_radps, 0.0) + rng.uniform(-NEAR_R, NEAR_R, args.n), ok0)

    out = {"table": os.path.abspath(args.table or cfg.table.path), "n": args.n, "seed": args.seed, "lookups": {}}
    t0 = time.perf_counter()
    truths = {name: truth(solver, rows, beta, r) for name, (beta, r, _) in sets.items()}
    t_sim = time.perf_counter() - t0
    for lname, lookup in lookups.items():
        print(f"-- lookup: {lname}")
        all_times = []
        recs = []
        dom = in_domain(lookup.table, rows)
        for name, (beta, r, valid) in sets.items():
            inside, times, reasons = lookup_inside(lookup, rows, beta, r)
            all_times.append(times)
            rec = report(name, inside, truths[name], valid, reasons)
            # the states called inside, simulated to the horizon without the settle stop
            k = np.flatnonzero(inside & valid)
            rec["inside_but_diverges_open_ended"] = int(diverges_open_ended(solver, rows[k], beta[k], r[k]).sum())
            print(f"    inside, but locks or leaves the bounds when run to the horizon: "
                  f"{rec['inside_but_diverges_open_ended']} of {k.size}")
            recs.append(rec)
        for name, (beta, r, valid) in sets.items():
            inside, _, reasons = lookup_inside(lookup, rows, beta, r)
            recs.append(report(name + ", in the table's ranges", inside, truths[name], valid & dom, reasons))
        times = np.concatenate(all_times) * 1e6
        cost = {"p50": float(np.percentile(times, 50)), "p99": float(np.percentile(times, 99)), "max": float(times.max())}
        print(f"   lookup per query: p50 {cost['p50']:.1f} us, p99 {cost['p99']:.1f} us")
        out["lookups"][lname] = {"sets": recs, "lookup_us": cost}
    print(f"simulation of {3 * args.n} trajectories at exact inputs: {t_sim:.0f} s")
    # the goals: no state the lookup permits diverges (by the builder's classification or run to the
    # horizon); "unstable but converges" near the condition's own equilibrium at most 10 % of the stable
    # states for off-grid inputs inside the table's ranges (outside them the table has no region by
    # design: README, the lookup and its guarantee)
    all_sets = [r for r in out["lookups"]["table"]["sets"] if not r["set"].endswith("ranges")]
    by_name = {r["set"]: r for r in out["lookups"]["table"]["sets"]}
    sbd = sum(r["stable_but_diverges"] for r in all_sets)
    open_ended = sum(r["inside_but_diverges_open_ended"] for r in all_sets)
    near_in = by_name["near own equilibrium, in the table's ranges"]
    near_all = by_name["near own equilibrium"]
    above = sum(v for k, v in near_all["unstable_but_converges_reasons"].items() if "above the grid" in k)
    print(f"RESULT stable-but-diverges {sbd} of {sum(r['queries'] for r in all_sets)} states (goal 0), "
          f"inside but diverging when run to the horizon {open_ended} (goal 0); unstable-but-converges near the "
          f"own equilibrium {100 * near_in['unstable_but_converges_share']:.1f} % inside the table's input ranges "
          f"(goal <= 10 %), {100 * near_all['unstable_but_converges_share']:.1f} % over all inputs, {above} of "
          f"whose {near_all['unstable_but_converges']} refusals lie above an axis of the table")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 1 if sbd or open_ended else 0


if __name__ == "__main__":
    sys.exit(main())
