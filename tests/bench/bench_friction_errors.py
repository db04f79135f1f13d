"""The friction estimator's inputs and output against the simulator's truth.

The simulated car (its own two-track plant and tires, not the monitor's
model) runs open loop with an excitation; its frames go through the
monitor's decoder and pipeline, and every cycle is compared with the
plant's true state. Per run, over the cycles with the excitation applied,
before any loss of control and with the rear wheels rolling (true |s| <=
0.3 on both):

* the rear axle's estimated Fx, Fy, Fz against the sum of the plant's two
  rear wheels, the estimator's rear slip ratio against the mean of the true
  wheel slips, its rear slip angle against the mean true one, the speed
  estimate against the true vx: bias, standard deviation and largest error;
  the share of cycles whose force errors stay inside the lower bound's
  configured error bounds (bound_fx_n, bound_fy_n plus bound_force_rel);
* the published friction against the road's mu at the cycles where the
  rear axle first reaches 0.5, 0.7, 0.8, 0.9 of its capacity (the plant
  tire's peak |F| at the axle's median wheel load), the first published
  estimate's capacity share and the largest published error;
* where the published estimate is off: the per-cycle rear estimate with
  sigma <= 0.1 (its median) from the estimated inputs, with the true slip
  angle put in, with the true slip ratio put in, and with all inputs true:
  which input's error makes the difference.

Run: .venv/bin/python tests/bench/bench_friction_errors.py [--only SUBSTRING]
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from monitor.busio.decoder import SignalDecoder  # noqa: E402
from monitor.config.loader import default_config_path, load_config_and_mapping  # noqa: E402
from monitor.estimation.friction import TireFrictionEstimator  # noqa: E402
from monitor.pipeline import Pipeline  # noqa: E402
from monitor.sim.car import CarSetup, SimulatedCar  # noqa: E402
from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre  # noqa: E402
from monitor.sim.plant_params import PlantParams  # noqa: E402
from monitor.sim.plant_tires import plant_tire_models  # noqa: E402
from monitor.sim.truth import TRUTH_COLUMNS  # noqa: E402
from monitor.tires.factory import axle_tire_models  # noqa: E402

TRUTH = {n: i for i, (n, _) in enumerate(TRUTH_COLUMNS)}

#: name: (manoeuvre, km/h, road mu, bus friction, T Nm, b_f, radius m or None, seed)
RUNS = {
    "corner_30kmh_mu0.3_T1000": ("constant-radius", 30.0, 0.3, 1.0, 1000.0, 0.3, None, 3),
    "corner_55kmh_mu0.5_T1400": ("constant-radius", 55.0, 0.5, 1.0, 1400.0, 0.3, None, 3),
    "corner_55kmh_mu1.0_T800": ("constant-radius", 55.0, 1.0, 1.0, 800.0, 0.3, None, 3),
    "corner_30kmh_mu0.4_T1100": ("constant-radius", 30.0, 0.4, 0.8, 1100.0, 0.3, None, 3),
    "tight_corner_55kmh_r70_mu0.5_T1000": ("constant-radius", 55.0, 0.5, 1.0, 1000.0, 0.3, 70.0, 3),
    "tight_corner_55kmh_r87_mu0.4_T1000": ("constant-radius", 55.0, 0.4, 0.8, 1000.0, 0.3, 87.0, 3),
    "step_steer_65kmh_mu0.4_T1100": ("step-steer", 65.0, 0.4, 0.8, 1100.0, 0.3, None, 3),
    "straight_30kmh_mu0.3_T600": ("straight", 30.0, 0.3, 1.0, 600.0, 0.5, None, 3),
    "straight_40kmh_mu0.5_T1400": ("straight", 40.0, 0.5, 1.0, 1400.0, 0.3, None, 3),
    "straight_60kmh_mu1.0_T2500": ("straight", 60.0, 1.0, 1.0, 2500.0, 0.3, None, 3),
}
LEVELS = (0.5, 0.7, 0.8, 0.9)
START_S = 2.0

CONFIG, MAPPING = load_config_and_mapping(default_config_path())
_, PLANT_REAR = plant_tire_models(PlantParams())


def simulate(kind, speed, mu, bus, torque, bias, radius, seed) -> dict:
    """One run: per cycle the pipeline's record and the friction estimator's
    slips, beside the plant's truth row."""
    exc = ExcitationSchedule(torque_nm=torque, bias=bias, start_s=START_S, ramp_s=0.5, hold_s=1.5)
    man = build_manoeuvre(kind, speed_kmh=speed, mu=mu, radius_m=radius, excitation=exc, duration_s=START_S + 3.0)
    car = SimulatedCar(man, CarSetup(friction_estimate=bus), seed=seed)
    decoder = SignalDecoder(MAPPING)
    pipeline = Pipeline.from_config(CONFIG, None)  # no table: the estimators run, nothing is permitted
    cols = ("fx_rear_n", "fy_rear_n", "fz_rear_n", "vx_mps", "vy_mps", "yaw_rate_radps", "delta_rad",
            "wheel_speed_rear_radps", "mu_tires", "mu_tires_sigma", "excitation_applied")
    est, slips, truth = [], [], []
    while not car.finished:
        for f in car.step():
            decoder.feed(f)
        rec = pipeline.step(decoder.snapshot(car.time)).record
        est.append([float(rec[c]) for c in cols])
        tf = pipeline.friction.result()
        slips.append((tf.slip_rear, tf.alpha_rear_rad))
        truth.append(car.truth.array()[-1])
    return {"est": dict(zip(cols, np.array(est).T)), "slips": np.array(slips), "truth": np.array(truth),
            "loss": car.outcome()["loss_of_control_t"], "t": np.array(truth)[:, TRUTH["t_s"]]}


def rear_truth(run: dict) -> dict:
    tr = run["truth"]

    def col(name):
        return tr[:, TRUTH[name]]

    return {
        "fx": col("fx_rl_n") + col("fx_rr_n"), "fy": col("fy_rl_n") + col("fy_rr_n"),
        "fz": col("fz_rl_n") + col("fz_rr_n"), "fz_rl": col("fz_rl_n"), "fz_rr": col("fz_rr_n"),
        "s": 0.5 * (col("slip_ratio_rl") + col("slip_ratio_rr")),
        "s_max": np.maximum(np.abs(col("slip_ratio_rl")), np.abs(col("slip_ratio_rr"))),
        "alpha": 0.5 * (col("slip_angle_rl_rad") + col("slip_angle_rr_rad")), "vx": col("vx_mps"),
    }


def capacity_share(tr: dict, mu: float) -> np.ndarray:
    """|F| of the plant's rear axle over its tires' peak |F| at the median wheel load."""
    fzw = float(np.median(tr["fz"])) / 2.0
    s = np.linspace(-1.0, 1.0, 201)[:, None]
    a = np.radians(np.linspace(0.0, 30.0, 61))[None, :]
    fx, fy = PLANT_REAR.forces(s, a, fzw, mu)
    k = float(np.max(np.hypot(fx, fy))) / fzw
    return np.hypot(tr["fx"], tr["fy"]) / (k * tr["fz"])


def stats(err: np.ndarray) -> str:
    return f"{np.mean(err):8.4g} {np.std(err):8.4g} {np.max(np.abs(err)):8.4g}"


def per_cycle_medians(run: dict, tr: dict, sel: np.ndarray) -> dict:
    """Median of the per-cycle rear estimates with sigma <= 0.1 from the
    estimated inputs and with true ones put in (module doc)."""
    front, rear = axle_tire_models(CONFIG.tires, CONFIG.vehicle)
    e = run["est"]
    re = CONFIG.vehicle.wheel_radius_m
    lr = CONFIG.vehicle.lr_m
    vx, r, delta = e["vx_mps"], e["yaw_rate_radps"], e["delta_rad"]
    w_true = np.where(tr["s"] <= 0.0, vx * (1.0 + tr["s"]), vx / (1.0 - tr["s"])) / re  # the true slip at vx
    vy_true_alpha = vx * np.tan(tr["alpha"]) + lr * r  # the true rear slip angle at vx, r
    variants = {
        "estimated": (e["fx_rear_n"], e["fy_rear_n"], e["fz_rear_n"], e["wheel_speed_rear_radps"], e["vy_mps"]),
        "true alpha": (e["fx_rear_n"], e["fy_rear_n"], e["fz_rear_n"], e["wheel_speed_rear_radps"], vy_true_alpha),
        "true s": (e["fx_rear_n"], e["fy_rear_n"], e["fz_rear_n"], w_true, e["vy_mps"]),
        "all true": (tr["fx"], tr["fy"], tr["fz"], w_true, vy_true_alpha),
    }
    out = {}
    for name, (fx, fy, fz, w, vy) in variants.items():
        est = TireFrictionEstimator(CONFIG.vehicle, front, rear, CONFIG.estimators.friction)
        mus = []
        for i in np.nonzero(sel)[0]:
            res = est.step(run["t"][i], 0.0, 0.0, 0.0, fx[i], fy[i], fz[i], vx[i] / re, w[i], vx[i], vy[i], r[i],
                           delta[i], True, 0.05)
            if res.mu_rear == res.mu_rear and res.sigma_rear <= 0.1:
                mus.append(res.mu_rear)
        out[name] = (float(np.median(mus)) if mus else math.nan, len(mus))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="only runs whose name contains this")
    args = ap.parse_args(argv)
    c = CONFIG.estimators.friction
    print(f"{'run':<36s} {'quantity':<16s} {'bias':>8s} {'std':>8s} {'max':>8s}")
    for name, spec in RUNS.items():
        if args.only not in name:
            continue
        mu = spec[2]
        run = simulate(*spec)
        tr = rear_truth(run)
        e = run["est"]
        t = run["t"]
        before = t < (run["loss"] if run["loss"] is not None else math.inf)
        applied = e["excitation_applied"] > 0.5
        sel = applied & before & (tr["s_max"] <= 0.3)
        errs = {
            "Fx_rear [N]": e["fx_rear_n"] - tr["fx"], "Fy_rear [N]": e["fy_rear_n"] - tr["fy"],
            "Fz_rear [N]": e["fz_rear_n"] - tr["fz"], "s_rear [-]": run["slips"][:, 0] - tr["s"],
            "alpha_rear [deg]": np.degrees(run["slips"][:, 1] - tr["alpha"]), "vx [m/s]": e["vx_mps"] - tr["vx"],
        }
        outcome = "stable" if run["loss"] is None else f"loss of control at {run['loss']:.2f} s"
        print(f"{name:<36s} mu {mu:.1f}, bus {spec[3]:.1f}, {outcome}, {int(sel.sum())} cycles")
        for q, err in errs.items():
            print(f"{'':<36s} {q:<16s} {stats(err[sel])}")
        inside = ((np.abs(errs['Fx_rear [N]']) <= c.bound_fx_n + c.bound_force_rel * np.abs(tr["fx"]))
                  & (np.abs(errs['Fy_rear [N]']) <= c.bound_fy_n + c.bound_force_rel * np.abs(tr["fy"])))
        print(f"{'':<36s} forces inside the lower bound's error bounds: {inside[sel].mean():.3f} of the cycles")
        share = capacity_share(tr, mu)
        peak = np.maximum.accumulate(np.where(applied, share, 0.0))
        line = []
        for lv in LEVELS:
            idx = np.nonzero(applied & before & (peak >= lv))[0]
            if idx.size == 0:
                line.append(f"{lv:.1f}: not reached")
                continue
            m, s = e["mu_tires"][idx[0]], e["mu_tires_sigma"][idx[0]]
            line.append(f"{lv:.1f}: " + ("-" if not m == m else f"{m:.3f}") + f" (sigma {s:.2f})")
        pub = np.isfinite(e["mu_tires"]) & before & applied
        first = f"first at {peak[np.argmax(pub)]:.2f} of the capacity, largest error " \
                f"{np.max(np.abs(e['mu_tires'][pub] - mu)):.3f}" if pub.any() else "none published"
        print(f"{'':<36s} mu_tires at the capacity share {'; '.join(line)}; {first}")
        if pub.any() and np.max(np.abs(e["mu_tires"][pub] - mu)) > 0.05:
            med = per_cycle_medians(run, tr, sel)
            print(f"{'':<36s} per-cycle rear estimate, median (cycles): "
                  + "; ".join(f"{k} {v[0]:.3f} ({v[1]})" for k, v in med.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
