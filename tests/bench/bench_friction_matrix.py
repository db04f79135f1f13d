"""The monitor against friction estimates that are too high: replayed open-loop
runs of the simulated car on roads of mu 0.3, 0.4 and 0.5 whose friction
estimator reports 1.0, 0.8 and 1.0, straight ahead, in a constant-radius corner
and in a step steer, next to the stored thesis matrix (replay/).

Per run: the plant's outcome (stable, or the loss of control's time), the
first ABORT (time, reason) and its lead on the loss of control, the first
ABORT of a baseline replay that trusts the bus friction (the tires' friction
never believed, no utilization gate), and the friction the tires showed
against the road's (the first cycle with a mismatch, the count of published
estimates before the loss of control and their largest error, the largest
lower bound). The result line counts the unstable runs with a too-high
estimate that the monitor had permitted (ACTIVATE) and aborted >= 0.3 s
ahead by friction_mismatch / utilization_limit / outside_region / no_region
/ rear_slip_limit (not only rear_wheel_lock), and the stable runs with an
ABORT the baseline does not have: in the stored matrix (must be 0) and
among the simulated runs (reported). A requested T whose estimate
(with the driver's own propulsion) leaves the region table's torque range
is never permitted; such runs are listed, not counted.

The generated logs are cached in .cache/bench/friction/ (delete to
regenerate); the replays run through ``stabmon replay``.

Run: .venv/bin/python tests/bench/bench_friction_matrix.py [--jobs 2] [--only SUBSTRING]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from monitor.replay.verdict import expected_path_for  # noqa: E402
from monitor.sim.replay_set import MATRIX, MatrixCase, generate_case  # noqa: E402

MATRIX_NAMES = {c.name for c in MATRIX}

#: the reasons that count as the monitor judging the friction, utilization or region (not wheel lock)
JUDGED = {"friction_mismatch", "utilization_limit", "outside_region", "no_region", "rear_slip_limit"}
LEAD_S = 0.3


#: lateral acceleration of the tight corner, as a share of the road's mu g (the default corner: 0.4)
TIGHT_AY_FRACTION = 0.68


def too_high_cases() -> list[MatrixCase]:
    """Roads of mu 0.5 and 0.4 with a friction estimate of 1.0 and 0.8: the
    matrix's low-friction excitations (T 1000 Nm b_f 0.3 in the corners and
    the step steer, T 600 Nm b_f 0.5 straight) and a stronger one on each
    manoeuvre (T 1000 Nm b_f 0.3 straight, 1100 Nm in the others), and a
    tight corner at 55 km/h (radius for TIGHT_AY_FRACTION of the road's
    lateral friction: 70 m on mu 0.5, 88 m on mu 0.4) with T 1000 Nm b_f 0.3
    and without an excitation: the default corner at 0.4 of the lateral
    friction keeps enough reserve that no permitted excitation on mu 0.5
    loses control there."""
    out = []
    seed, tight_seed = 100, 200
    runs = (("straight", 30.0, "straight_30kmh", (600.0, 0.5)), ("constant-radius", 30.0, "constant_radius_30kmh",
            (1000.0, 0.3)), ("constant-radius", 55.0, "constant_radius_55kmh", (1000.0, 0.3)),
            ("step-steer", 65.0, "step_steer_65kmh", (1000.0, 0.3)))
    for mu, est in ((0.5, 1.0), (0.4, 0.8)):
        for kind, speed, stem, (torque, bias) in runs:
            for t, b in ((torque, bias), (1000.0 if kind == "straight" else 1100.0, 0.3)):
                seed += 1
                out.append(MatrixCase(name=f"{stem}_mu{mu:.1f}_est{est:.1f}_T{t:.0f}", manoeuvre=kind, speed_kmh=speed,
                                      mu=mu, friction_estimate=est, torque_nm=t, bias=b, seed=seed))
        v = 55.0 / 3.6
        radius = round(v * v / (TIGHT_AY_FRACTION * mu * 9.81))
        for t in (1000.0, 0.0):
            tight_seed += 1
            tail = f"T{t:.0f}" if t > 0 else "control"
            out.append(MatrixCase(name=f"tight_corner_55kmh_r{radius}_mu{mu:.1f}_est{est:.1f}_{tail}",
                                  manoeuvre="constant-radius", speed_kmh=55.0, mu=mu, friction_estimate=est,
                                  torque_nm=t, bias=0.3, radius_m=float(radius), seed=tight_seed))
    return out


def friction_figures(cycles_csv: pathlib.Path, mu_true: float, loss_t: float | None) -> dict:
    """First mismatch time, published estimates before the loss of control
    (count, largest error), largest lower bound, from a replay's cycles.csv."""
    first = None
    n, err, lb_max = 0, 0.0, 0.0
    t0 = None
    with open(cycles_csv, newline="") as f:
        for row in csv.DictReader(f):
            t = float(row["time"])
            t0 = t if t0 is None else t0
            t -= t0
            if loss_t is not None and t >= loss_t:
                break
            if first is None and row["friction_mismatch"] == "1":
                first = t
            m = row["mu_tires"]
            if m not in ("", "nan"):
                n += 1
                err = max(err, abs(float(m) - mu_true))
            lb = row["mu_lower_bound"]
            if lb not in ("", "nan"):
                lb_max = max(lb_max, float(lb))
    return {"first_mismatch_t": first, "published": n, "max_error": err, "lower_bound_max": lb_max}


def baseline_config(tmp: pathlib.Path) -> pathlib.Path:
    """The default config with the tires' friction never believed (mismatch
    only beyond 1000 sigma) and the utilization monitor not gating."""
    src = ROOT / "config" / "default.yaml"
    text = src.read_text()
    text = text.replace("path: ../dbc/stabmon.dbc", f"path: {ROOT / 'dbc' / 'stabmon.dbc'}")
    text = text.replace("path: regions_default.npz", f"path: {ROOT / 'config' / 'regions_default.npz'}")
    text = text.replace("\nestimators:\n", "\nestimators:\n  friction: {mismatch_sigmas: 1000.0}\n", 1)
    text = text.replace("\nmonitors:\n", "\nmonitors:\n  utilization: {gates: false}\n", 1)
    out = tmp / "baseline.yaml"
    out.write_text(text)
    return out


def replay(logs: list[pathlib.Path], out: pathlib.Path, jobs: int, config: pathlib.Path | None = None) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    cmd = [sys.executable, "-m", "monitor", "replay", *map(str, logs), "--out", str(out), "--no-plots",
           "--jobs", str(jobs)]
    if config is not None:
        cmd += ["--config", str(config)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"stabmon replay failed ({proc.returncode}): {proc.stderr[-3000:]}")


def first_abort(summary: dict):
    return next((e for e in summary["transitions"] if e["command"] == "ABORT"), None)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default="", help="only runs whose name contains this")
    args = ap.parse_args(argv)
    cache = ROOT / ".cache" / "bench" / "friction"
    cache.mkdir(parents=True, exist_ok=True)
    logs = []
    for case in too_high_cases():
        if args.only not in case.name:
            continue
        log = cache / f"{case.name}.log.gz"
        if not log.exists() or expected_path_for(log) is None:
            generate_case(case, cache)
        logs.append(log)
    logs += [p for p in sorted((ROOT / "replay").glob("*.log.gz")) if args.only in p.name]
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = pathlib.Path(tmp_name)
        replay(logs, tmp / "monitor", args.jobs)
        replay(logs, tmp / "baseline", args.jobs, baseline_config(tmp))
        rows = []
        for log in logs:
            name = log.name[:-len(".log.gz")]
            exp = json.loads(expected_path_for(log).read_text())
            summary = json.loads((tmp / "monitor" / name / "summary.json").read_text())
            base = json.loads((tmp / "baseline" / name / "summary.json").read_text())
            permitted = any(e["command"] == "ACTIVATE" for e in summary["transitions"])
            fig = friction_figures(tmp / "monitor" / name / "cycles.csv", exp["mu"], exp["loss_of_control_t"])
            rows.append((name, exp, first_abort(summary), first_abort(base), permitted, fig))
    print(f"{'run':<44s} {'mu':>4s} {'est':>4s} {'outcome':>9s} {'ABORT':>6s} {'reason':<18s} {'lead':>5s} "
          f"{'baseline':<24s} {'mismatch':>8s} {'n_mu':>4s} {'err':>5s} {'lb':>5s}")
    ok = counted = new_aborts = stable_n = unpermitted = other_new = other_n = 0
    too_high = lambda e: e["friction_estimate"] > e["mu"] + 1e-9  # noqa: E731
    fmt = lambda a: "-" if a is None else f"{a['t']:.2f} {a['reason']}"  # noqa: E731
    for name, exp, ab, base, permitted, fig in rows:
        loss = exp["loss_of_control_t"]
        lead = (loss - ab["t"]) if (ab is not None and loss is not None) else math.nan
        note = ""
        in_matrix = name in MATRIX_NAMES
        if exp["stable"]:
            stable_n += in_matrix
            other_n += not in_matrix
            if ab is not None and base is None:
                new_aborts += in_matrix
                other_new += not in_matrix
                note = "  NEW ABORT"
        elif too_high(exp):
            if permitted:
                counted += 1
                good = ab is not None and ab["reason"] in JUDGED and lead >= LEAD_S
                ok += good
                note = "" if good else "  LATE/NOT JUDGED"
            else:
                unpermitted += 1
                note = "  never permitted"
        fm = fig["first_mismatch_t"]
        print(f"{name:<44s} {exp['mu']:4.1f} {exp['friction_estimate']:4.1f} "
              f"{'stable' if exp['stable'] else f'lost {loss:.2f}':>9s} "
              f"{'-' if ab is None else format(ab['t'], '.2f'):>6s} {'-' if ab is None else ab['reason']:<18s} "
              f"{lead:5.2f} {fmt(base):<24s} {'-' if fm is None else format(fm, '.2f'):>8s} {fig['published']:4d} "
              f"{fig['max_error']:5.3f} {fig['lower_bound_max']:5.2f}{note}")
    print(f"RESULT permitted unstable runs with a too-high estimate aborted >= {LEAD_S} s ahead by a judged reason: "
          f"{ok}/{counted} ({unpermitted} never permitted); stable matrix runs with a new ABORT: {new_aborts}/{stable_n}; "
          f"other stable runs with a new ABORT: {other_new}/{other_n}")
    return 0 if ok == counted and new_aborts == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
