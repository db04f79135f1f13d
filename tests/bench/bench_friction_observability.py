"""Which excitation levels make the road's friction observable: the
published friction from the tires against the simulator's truth over road
friction 0.2-1.0 and excitations holding 0.5-1.0 of the rear axle's
capacity.

The simulated car (its own two-track plant and tires: 8 % stiffer in slip,
7 % softer in cornering, 3 % less peak friction, load-sensitive, rolling
resistance 0.011) runs open loop with a straight-line excitation at 40 km/h
and a constant-radius one at 55 km/h (0.4 of the road's lateral friction),
its frames through the monitor's decoder and pipeline (bus friction 1.0).
The torque is set for a rear brake force of ``share`` times the plant
tire's peak; the share reached is measured on the plant (the largest |F| of
its rear axle over its tires' peak at the axle's median wheel load), before
any loss of control. Per run, over the cycles with the excitation applied
and before a loss of control: the share reached, the cycles with a
published estimate, its largest error against the road's mu, the estimate
and sigma at the end of the hold; for the monitor as configured (the
two-axle slip fit and the per-cycle channels) and, measured in the same
run, the baseline with the per-cycle channels alone
(estimators.friction.slip_fit false).

Run: .venv/bin/python tests/bench/bench_friction_observability.py [--only SUBSTRING] [--shares 0.5,0.7]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from monitor.busio.decoder import SignalDecoder  # noqa: E402
from monitor.config.loader import default_config_path, load_config_and_mapping  # noqa: E402
from monitor.pipeline import Pipeline  # noqa: E402
from monitor.sim.car import CarSetup, SimulatedCar  # noqa: E402
from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre  # noqa: E402
from monitor.sim.plant_params import PlantParams  # noqa: E402
from monitor.sim.plant_tires import plant_tire_models  # noqa: E402
from monitor.sim.truth import TRUTH_COLUMNS  # noqa: E402

TRUTH = {n: i for i, (n, _) in enumerate(TRUTH_COLUMNS)}
CONFIG, MAPPING = load_config_and_mapping(default_config_path())
_, PLANT_REAR = plant_tire_models(PlantParams())
MUS = (0.2, 0.3, 0.5, 0.7, 1.0)
SHARES = (0.5, 0.7, 0.9, 1.0)
#: manoeuvre: (kind, km/h, b_f)
KINDS = {"straight": ("straight", 40.0, 0.3), "corner": ("constant-radius", 55.0, 0.3)}
START_S, RAMP_S, HOLD_S = 2.0, 0.5, 1.5


def _rear_peak_ratio(fz_wheel: float, mu: float) -> float:
    s = np.linspace(-1.0, 1.0, 201)[:, None]
    a = np.radians(np.linspace(0.0, 30.0, 61))[None, :]
    fx, fy = PLANT_REAR.forces(s, a, fz_wheel, mu)
    return float(np.max(np.hypot(fx, fy)) / fz_wheel)


def run(kind: str, mu: float, share: float, configs: dict) -> dict:
    """One simulated excitation judged by several monitor configs at once
    (the same frames to each pipeline)."""
    man_kind, speed, bias = KINDS[kind]
    fzr = CONFIG.vehicle.static_axle_loads_n()[1]
    torque = share * _rear_peak_ratio(fzr / 2, mu) * fzr * CONFIG.vehicle.wheel_radius_m / (1.0 - bias)
    if kind == "corner":
        torque *= 0.85  # the lateral force takes part of the capacity
    exc = ExcitationSchedule(torque_nm=torque, bias=bias, start_s=START_S, ramp_s=RAMP_S, hold_s=HOLD_S)
    man = build_manoeuvre(man_kind, speed_kmh=speed, mu=mu, excitation=exc, duration_s=START_S + 2 * RAMP_S + HOLD_S)
    car = SimulatedCar(man, CarSetup(friction_estimate=1.0), seed=3)
    decoders = {k: SignalDecoder(MAPPING) for k in configs}
    pipes = {k: Pipeline.from_config(c, None) for k, c in configs.items()}
    rows: dict[str, list] = {k: [] for k in configs}
    truth = []
    while not car.finished:
        frames = car.step()
        for k in configs:
            for f in frames:
                decoders[k].feed(f)
            r = pipes[k].step(decoders[k].snapshot(car.time)).record
            rows[k].append((r["time"], r["mu_tires"], r["mu_tires_sigma"], r["excitation_applied"]))
        truth.append(car.truth.array()[-1])
    tr = np.array(truth)
    fx = tr[:, TRUTH["fx_rl_n"]] + tr[:, TRUTH["fx_rr_n"]]
    fy = tr[:, TRUTH["fy_rl_n"]] + tr[:, TRUTH["fy_rr_n"]]
    fz = tr[:, TRUTH["fz_rl_n"]] + tr[:, TRUTH["fz_rr_n"]]
    use = np.hypot(fx, fy) / (_rear_peak_ratio(float(np.median(fz)) / 2, mu) * fz)
    loss = car.outcome()["loss_of_control_t"]
    out = {"loss": loss}
    for k in configs:
        rec = np.array(rows[k], dtype=float)
        t = rec[:, 0]
        sel = (rec[:, 3] > 0.5) & (t < (loss if loss is not None else math.inf))
        pub = sel & np.isfinite(rec[:, 1])
        end = np.nonzero(sel & (t <= START_S + RAMP_S + HOLD_S))[0]
        i = end[-1] if end.size else -1
        out[k] = {"share": float(use[sel].max()) if sel.any() else math.nan, "n_pub": int(pub.sum()),
                  "err": float(np.max(np.abs(rec[pub, 1] - mu))) if pub.any() else math.nan,
                  "end": (rec[i, 1], rec[i, 2])}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="only runs whose name contains this")
    ap.add_argument("--shares", default=",".join(str(s) for s in SHARES), help="rear capacity shares to aim at")
    args = ap.parse_args(argv)
    shares = [float(x) for x in args.shares.split(",")]
    fr = CONFIG.estimators.friction
    configs = {
        "fit": CONFIG,
        "channels": dataclasses.replace(CONFIG, estimators=dataclasses.replace(
            CONFIG.estimators, friction=dataclasses.replace(fr, slip_fit=False))),
    }
    print(f"{'run':<26s} {'reached':>7s} | {'monitor: cycles, max err, end':<34s} | {'baseline (channels alone)':<34s}")
    for kind in KINDS:
        for mu in MUS:
            for share in shares:
                name = f"{kind}_mu{mu}_share{share}"
                if args.only not in name:
                    continue
                res = run(kind, mu, share, configs)
                cells = []
                for k in configs:
                    r = res[k]
                    m, s = r["end"]
                    end = f"{m:.3f} +- {s:.3f}" if m == m else ("- (sigma inf)" if s == math.inf else f"- (sigma {s:.2f})")
                    err = f"{r['err']:.3f}" if r["err"] == r["err"] else "-"
                    cells.append(f"{r['n_pub']:4d} {err:>6s} {end:<21s}")
                loss = "" if res["loss"] is None else f" loss {res['loss']:.2f} s"
                print(f"{name:<26s} {res['fit']['share']:7.2f} | {cells[0]:<34s} | {cells[1]:<34s}{loss}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
