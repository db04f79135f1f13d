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

``--bend`` prints instead what the two-axle slip fit can learn at all at
a given share, on the monitor's own tire model without any error in the
model: the rear axle (static load, pure braking slip) ramps from free
rolling to ``share`` of its peak force in 0.5 s and holds it for 1.5 s
(100 Hz, the fit's window), and the slips of the same forces on mu +- 0.1
are fitted to it with the fit's own free parameters (the offset, prior
sigma fit_offset_sigma, and the stiffness scale, prior 1 +- the model's
stiffness error sigma_stiffness_rel). Printed per road mu and share: the
largest slip difference left after that fit (the bend of the curve that
tells mu), and the chi-square it adds at the slip difference's smallest
error sigma_slip_difference with uncorrelated cycles (the most the data
could tell); below 4 the data do not tell mu +- 0.1 at two sigma even
then.

Run: .venv/bin/python tests/bench/bench_friction_observability.py [--only SUBSTRING] [--shares 0.5,0.7] [--bend]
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


def _rear_axle_tire():
    from monitor.tires.factory import axle_tire_models
    return axle_tire_models(CONFIG.tires, CONFIG.vehicle)[1]


def bend(mu: float, share: float, d_mu: float, tire=None) -> tuple[float, float]:
    """(largest slip residual [-], chi-square) that replacing mu by mu + d_mu
    leaves in the rear axle's braking ramp to ``share`` of its peak after the
    fit's offset and stiffness scale have taken up what they can (module
    doc); the slips are the model's inverse on the force curve's rising
    branch."""
    fr = CONFIG.estimators.friction
    tire = tire if tire is not None else _rear_axle_tire()
    fz = CONFIG.vehicle.static_axle_loads_n()[1]
    s = -np.linspace(0.0, 0.4, 40001)
    out = []
    for m in (mu, mu + d_mu):
        f = -np.asarray(tire.forces(s, 0.0, fz, m)[0], dtype=float)
        k = int(np.argmax(f))
        out.append((s[:k + 1], f[:k + 1]))
    (s0, f0), (s1, f1) = out
    f_target = share * f0[-1]
    if f_target > f1[-1]:
        return math.inf, math.inf  # mu + d_mu cannot carry the force: the bound says so
    ramp = np.linspace(0.0, f_target, 51)
    force = np.concatenate([ramp, np.full(150, f_target)])
    y = np.interp(force, f0, s0)  # the data: the slips on mu
    x = np.interp(force, f1, s1)  # the model on mu + d_mu
    # min over c0, lambda of sum (y - c0 - lambda x)^2 / sd^2 + c0^2 / sc^2 + (lambda - 1)^2 / sl^2
    sd, sc, sl = fr.sigma_slip_difference, fr.fit_offset_sigma, fr.sigma_stiffness_rel
    a = np.array([[force.size / sd**2 + 1 / sc**2, x.sum() / sd**2],
                  [x.sum() / sd**2, (x * x).sum() / sd**2 + 1 / sl**2]])
    b = np.array([y.sum() / sd**2, (x * y).sum() / sd**2 + 1 / sl**2])
    c0, lam = np.linalg.solve(a, b)
    r = y - c0 - lam * x
    chi2 = float((r * r).sum() / sd**2 + c0**2 / sc**2 + (lam - 1) ** 2 / sl**2)
    return float(np.max(np.abs(r))), chi2


def main_bend(shares: list[float]) -> int:
    tire = _rear_axle_tire()
    print("rear axle, braking ramp to the share of its peak and hold: largest slip residual (x 1e-3) / chi-square "
          "after the fit's offset and stiffness scale, for mu - 0.1 | mu + 0.1")
    print(f"{'mu':>4s} " + " ".join(f"{'share ' + str(sh):>27s}" for sh in shares))
    for mu in (0.2, 0.3, 0.5, 0.7, 1.0):
        cells = []
        for sh in shares:
            parts = []
            for d in (-0.1, 0.1):
                if mu + d < CONFIG.estimators.friction.mu_min:
                    parts.append(f"{'-':>12s}")
                    continue
                r, c = bend(mu, sh, d, tire)
                parts.append(f"{'bound':>12s}" if r == math.inf else f"{r * 1e3:5.2f} / {c:5.1f}")
            cells.append(" | ".join(parts))
        print(f"{mu:4.1f} " + " ".join(f"{c:>27s}" for c in cells), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="only runs whose name contains this")
    ap.add_argument("--shares", default=",".join(str(s) for s in SHARES), help="rear capacity shares to aim at")
    ap.add_argument("--bend", action="store_true", help="what the fit can learn at each share (module doc)")
    args = ap.parse_args(argv)
    shares = [float(x) for x in args.shares.split(",")]
    if args.bend:
        return main_bend(shares)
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
