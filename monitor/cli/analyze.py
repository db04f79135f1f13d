"""`stabmon analyze`: steady-state analysis of the vehicle model.

``stabmon analyze steady-state --speed KMH --steer-deg DEG --torque NM --bias B --mu MU [--json]``
prints the frozen-speed equilibrium of the 5-DoF model for the excitation
(front +b_f T, rear -(1 - b_f) T): side-slip, yaw rate, wheel slips, axle
forces, friction utilization, the eigenvalues and the stability verdict,
next to the 2-DoF equilibrium with the same axle forces (Fx = T_axle / Re)
and the effective understeer gradient under them.

``stabmon analyze understeer --mu MU --test-speed-kmh KMH [--json]`` prints
the rear braking forces at which the car turns oversteering and at which the
critical speed falls to the test speed (seed fig. 4.10).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from monitor.config.loader import model_config
from monitor.errors import ConfigError


def _eig_list(ev: np.ndarray) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in ev]


def steady_state_report(cfg, config_dir, speed_kmh: float, steer_deg: float, torque_nm: float, bias: float, mu: float,
                        gear: int | None = None) -> dict:
    """The analysis as a plain dict (SI plus the display units named in the keys)."""
    from monitor.analysis.steady_state import steady_state_2dof, steady_state_5dof
    from monitor.analysis.understeer import characteristic_speed, critical_speed, understeer_under_fx
    from monitor.tires.factory import axle_tire_models
    from monitor.vehicle.axle_lateral import TireAxle
    from monitor.vehicle.driveline import front_axle_inertia_for_speed, front_axle_inertia_kgm2
    from monitor.vehicle.excitation import excitation_axle_torques
    from monitor.vehicle.fivedof import FiveDofInputs, FiveDofModel
    from monitor.vehicle.twodof import TwoDofInputs, TwoDofModel

    vehicle = cfg.vehicle
    tires = axle_tire_models(cfg.tires, vehicle, config_dir=config_dir)
    vx = speed_kmh / 3.6
    if gear is None:
        gear, jf = front_axle_inertia_for_speed(vehicle, cfg.driveline, vx)
    else:
        jf = front_axle_inertia_kgm2(vehicle, cfg.driveline, gear)
    delta = math.radians(steer_deg) / vehicle.steering_ratio
    tf, tr = (float(v) for v in excitation_axle_torques(torque_nm, bias))
    re = vehicle.wheel_radius_m
    model = FiveDofModel(vehicle, *tires, front_inertia_kgm2=jf)
    s5 = steady_state_5dof(model, vx, FiveDofInputs(delta, tf, tr, mu))
    ev = s5.evaluation
    util_f, util_r = s5.utilization()
    axles2 = (TireAxle(tires[0]), TireAxle(tires[1]))
    two = TwoDofModel(vehicle, *axles2)
    s2 = steady_state_2dof(two, TwoDofInputs(vx, delta, tf / re, tr / re, mu))
    k_eff = float(understeer_under_fx(vehicle, tf / re, tr / re, mu, axles2))
    fz_f, fz_r = two.loads(tf / re, tr / re)
    carried = [bool(axles2[0].holds_fx(0.0, tf / re, fz_f, mu)), bool(axles2[1].holds_fx(0.0, tr / re, fz_r, mu))]

    def axle(i):
        s = (ev.s_f, ev.s_r)[i][0]
        a = (ev.alpha_f, ev.alpha_r)[i][0]
        return {
            "slip_ratio": float(s),
            "slip_angle_deg": math.degrees(float(a)),
            "fx_n": float((ev.fx_f, ev.fx_r)[i][0]),
            "fy_n": float((ev.fy_f, ev.fy_r)[i][0]),
            "fz_n": float((ev.fz_f, ev.fz_r)[i][0]),
            "utilization": float((util_f, util_r)[i][0]),
            "torque_nm": (tf, tr)[i],
        }

    L = vehicle.wheelbase_m
    return {
        "inputs": {"speed_kmh": speed_kmh, "steer_deg": steer_deg, "road_wheel_angle_deg": math.degrees(delta),
                   "torque_nm": torque_nm, "bias_front": bias, "mu": mu, "gear": gear,
                   "front_axle_inertia_kgm2": jf, "tire_model": cfg.tires.model},
        "five_dof": {
            "converged": bool(s5.converged[0]),
            "stable": bool(s5.stable[0]),
            "beta_deg": math.degrees(float(s5.beta[0])),
            "yaw_rate_degps": math.degrees(float(s5.r[0])),
            "lateral_accel_g": float(vx * s5.r[0] / 9.81),
            "speed_drift_mps2": float(s5.speed_rate[0]),
            "front": axle(0),
            "rear": axle(1),
            "eigenvalues_frozen_speed": _eig_list(s5.frozen_eigenvalues[0]),
            "eigenvalues_full": _eig_list(s5.eigenvalues[0]),
        },
        "two_dof": {
            "converged": bool(s2.converged[0]),
            "stable": bool(s2.stable[0]),
            "beta_deg": math.degrees(float(s2.beta[0])),
            "yaw_rate_degps": math.degrees(float(s2.r[0])),
            "eigenvalues": _eig_list(s2.eigenvalues[0]),
            "understeer_gradient_deg_per_g": math.degrees(k_eff) * 9.81,
            "characteristic_speed_kmh": float(characteristic_speed(k_eff, L)) * 3.6,
            "critical_speed_kmh": float(critical_speed(k_eff, L)) * 3.6,
            "axle_force_carried": {"front": carried[0], "rear": carried[1]},
        },
    }


def _fmt_eig(eigs: list[list[float]]) -> str:
    return ", ".join(f"{re:.3f}{im:+.3f}j" if abs(im) > 5e-4 else f"{re:.3f}" for re, im in eigs)


def print_steady_state(rep: dict, out=None) -> None:
    out = sys.stdout if out is None else out
    i, f, t = rep["inputs"], rep["five_dof"], rep["two_dof"]
    p = lambda s="": print(s, file=out)  # noqa: E731
    p(f"inputs: {i['speed_kmh']:g} km/h, steering wheel {i['steer_deg']:g} deg (road wheel {i['road_wheel_angle_deg']:.3f} deg), "
      f"T {i['torque_nm']:g} Nm, b_f {i['bias_front']:g}, mu {i['mu']:g}; gear {i['gear']}, "
      f"front inertia {i['front_axle_inertia_kgm2']:.2f} kg m^2, tires {i['tire_model']}")
    p()
    verdict = ("STABLE" if f["stable"] else "UNSTABLE") if f["converged"] else "NO EQUILIBRIUM FOUND"
    p(f"5-DoF equilibrium (frozen speed): {verdict}")
    if f["converged"]:
        p(f"  beta {f['beta_deg']:.3f} deg   r {f['yaw_rate_degps']:.3f} deg/s   ay {f['lateral_accel_g']:.3f} g   "
          f"speed drift {f['speed_drift_mps2']:+.4f} m/s^2")
        p(f"  {'axle':6s}{'torque':>10s}{'slip':>10s}{'alpha':>10s}{'Fx':>10s}{'Fy':>10s}{'Fz':>10s}{'util':>8s}")
        p(f"  {'':6s}{'[Nm]':>10s}{'[-]':>10s}{'[deg]':>10s}{'[N]':>10s}{'[N]':>10s}{'[N]':>10s}{'[-]':>8s}")
        for name in ("front", "rear"):
            a = f[name]
            p(f"  {name:6s}{a['torque_nm']:10.1f}{a['slip_ratio']:10.4f}{a['slip_angle_deg']:10.3f}{a['fx_n']:10.1f}"
              f"{a['fy_n']:10.1f}{a['fz_n']:10.1f}{a['utilization']:8.3f}")
        p(f"  eigenvalues (vy, r, wf, wr at fixed vx) [1/s]: {_fmt_eig(f['eigenvalues_frozen_speed'])}")
        p(f"  eigenvalues (all five states) [1/s]: {_fmt_eig(f['eigenvalues_full'])}")
    p()
    verdict = ("STABLE" if t["stable"] else "UNSTABLE") if t["converged"] else "NO EQUILIBRIUM FOUND"
    p(f"2-DoF equilibrium (axle forces T/Re): {verdict}")
    if t["converged"]:
        p(f"  beta {t['beta_deg']:.3f} deg   r {t['yaw_rate_degps']:.3f} deg/s   eigenvalues [1/s]: {_fmt_eig(t['eigenvalues'])}")
    lost = [name for name, ok in t["axle_force_carried"].items() if not ok]
    if lost:
        p(f"  the {' and '.join(lost)} axle cannot carry its torque / Re even straight ahead: "
          f"the wheels lock or spin, no understeer gradient")
        return
    k = t["understeer_gradient_deg_per_g"]
    speed = (f"characteristic speed {t['characteristic_speed_kmh']:.1f} km/h" if k > 0
             else f"critical speed {t['critical_speed_kmh']:.1f} km/h")
    p(f"  understeer gradient under these axle forces: {k:.3f} deg/g ({speed})")


def run_steady_state(args: argparse.Namespace) -> int:
    if not args.speed > 0:
        raise ConfigError(f"analyze steady-state: --speed must be > 0 km/h, got {args.speed}")
    if args.torque < 0:
        raise ConfigError(f"analyze steady-state: --torque is a magnitude (>= 0 Nm), got {args.torque}")
    if not 0 <= args.bias <= 1:
        raise ConfigError(f"analyze steady-state: --bias must lie in [0, 1], got {args.bias}")
    if not 0 < args.mu <= 1.5:
        raise ConfigError(f"analyze steady-state: --mu must lie in (0, 1.5], got {args.mu}")
    cfg, config_dir = model_config(args.config)
    if args.gear is not None and not 1 <= args.gear <= len(cfg.driveline.gear_ratios):
        raise ConfigError(f"analyze steady-state: --gear must be 1..{len(cfg.driveline.gear_ratios)}, got {args.gear}")
    rep = steady_state_report(cfg, config_dir, args.speed, args.steer_deg, args.torque, args.bias, args.mu, args.gear)
    if args.json:
        json.dump(_json_safe(rep), sys.stdout, indent=2)
        print()
    else:
        print_steady_state(rep)
    return 0


def _json_safe(obj):
    """NaN/inf as null (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def run_understeer(args: argparse.Namespace) -> int:
    from monitor.analysis.understeer import sweep_understeer_rear_fx, tire_axles, understeer_gradient
    from monitor.tires.factory import axle_tire_models

    if not 0 < args.mu <= 1.5 or not args.test_speed_kmh > 0:
        raise ConfigError("analyze understeer: need 0 < --mu <= 1.5 and --test-speed-kmh > 0")
    cfg, config_dir = model_config(args.config)
    method = args.method
    if method == "tire":
        method = tire_axles(*axle_tire_models(cfg.tires, cfg.vehicle, config_dir=config_dir))
    sw = sweep_understeer_rear_fx(cfg.vehicle, args.mu, args.test_speed_kmh / 3.6, front=args.front, method=method)
    rep = {"mu": args.mu, "method": args.method, "front": args.front, "test_speed_kmh": args.test_speed_kmh,
           "understeer_gradient_deg_per_g": math.degrees(float(understeer_gradient(cfg.vehicle))) * 9.81,
           "fx_rear_oversteer_n": sw.fx_oversteer, "fx_rear_critical_n": sw.fx_critical,
           "fx_rear_limit_n": float(sw.fx_rear[-1])}
    if args.json:
        json.dump(_json_safe(rep), sys.stdout, indent=2)
        print()
        return 0
    print(f"K_us without excitation: {rep['understeer_gradient_deg_per_g']:.3f} deg/g")
    front = "front +|Fx| (force neutral)" if args.front == "neutral" else "rear braking alone"
    print(f"{args.method} tires, mu {args.mu:g}, {front}:")
    for label, v in (("turns oversteering at rear Fx", sw.fx_oversteer),
                     (f"critical speed {args.test_speed_kmh:g} km/h at rear Fx", sw.fx_critical)):
        print(f"  {label}: " + ("not reached before the friction limit" if math.isnan(v) else f"{v:.0f} N"))
    return 0


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("analyze", help="steady-state analysis of the vehicle model",
                                   description=__doc__.split("\n\n", 1)[0].replace("`", ""))
    sub = parser.add_subparsers(dest="analysis", metavar="ANALYSIS", required=True)
    ss = sub.add_parser(
        "steady-state",
        help="equilibrium, eigenvalues and utilization for one input set",
        description=(
            "Frozen-speed equilibrium of the 5-DoF model (Newton) for the excitation front +b_f*T, rear -(1-b_f)*T, "
            "with wheel slips, axle forces, friction utilization and eigenvalues; the 2-DoF equilibrium and the "
            "understeer gradient under the same axle forces for comparison."
        ),
    )
    ss.add_argument("--speed", type=float, required=True, metavar="KMH", help="speed [km/h]")
    ss.add_argument("--steer-deg", type=float, default=0.0, metavar="DEG", help="steering-wheel angle [deg] (default 0)")
    ss.add_argument("--torque", type=float, default=0.0, metavar="NM", help="excitation torque T [Nm] (default 0)")
    ss.add_argument("--bias", type=float, default=0.5, metavar="B", help="front bias b_f (default 0.5)")
    ss.add_argument("--mu", type=float, default=1.0, metavar="MU", help="road friction (default 1)")
    ss.add_argument("--gear", type=int, help="gear for the reflected engine inertia (default: chosen for the speed)")
    ss.add_argument("--json", action="store_true", help="machine-readable output")
    ss.add_argument("--config", metavar="FILE", help="config YAML (default: built-in defaults)")
    ss.set_defaults(func=run_steady_state)
    us = sub.add_parser("understeer", help="rear braking force that makes the car oversteer (seed fig. 4.10)")
    us.add_argument("--mu", type=float, default=0.5, metavar="MU", help="road friction (default 0.5)")
    us.add_argument("--test-speed-kmh", type=float, default=100.0, metavar="KMH", help="test speed (default 100)")
    us.add_argument("--method", choices=("brush", "friction_circle", "tire"), default="brush",
                    help="brush / friction-circle closed form or the configured tire model (default brush)")
    us.add_argument("--front", choices=("neutral", "zero"), default="neutral",
                    help="front axle force: -rear (force-neutral excitation) or zero (default neutral)")
    us.add_argument("--json", action="store_true", help="machine-readable output")
    us.add_argument("--config", metavar="FILE", help="config YAML (default: built-in defaults)")
    us.set_defaults(func=run_understeer)
    return parser
