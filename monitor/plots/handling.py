"""`stabmon plot handling`: handling diagrams with the excitation (seed figs. 5.5, 5.6).

handling_torque.png: normalized axle characteristics (left; front solid,
rear dashed) and handling curves (right) for increasing excitation torque T
at the front bias b_f (default force neutral 0.5).
handling_axles.png: the same for one torque applied on different axles:
none, front propulsion only, rear braking only, both (b_f).

Axle characteristics come from the configured tire model under the
excitation's axle force Fx = T_axle / Re (inverse slip at every slip angle),
normalized by the static axle load; the handling curve is speed-corrected
for the Fxf sin(delta) term at --speed. Markers: frozen-speed equilibria of
the 5-DoF model over a steering sweep at that speed (filled: stable,
open: unstable), which should lie on the curves.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from monitor.analysis.handling import (
    AxleCharacteristic,
    HandlingCurve,
    HandlingPoints,
    axle_characteristics,
    handling_curve,
    handling_points_5dof,
)
from monitor.plots import save_figure, write_rows
from monitor.vehicle.axle_lateral import TireAxle
from monitor.vehicle.excitation import excitation_axle_torques

DEFAULT_TORQUES = (0.0, 400.0, 800.0, 1200.0)
#: steering-wheel angles of the 5-DoF markers [deg]
MARKER_STEER_DEG = (5, 10, 15, 20, 25, 30, 40, 50, 60, 75, 90, 110, 130, 150, 180)
TIRE_NAMES = {"magic_formula": "Magic Formula", "modified_dugoff": "modified Dugoff"}
PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


@dataclass(frozen=True)
class HandlingCase:
    """One excitation case: label, axle torques [Nm] and its curves."""

    label: str
    torque_front_nm: float
    torque_rear_nm: float
    front: AxleCharacteristic
    rear: AxleCharacteristic
    curve: HandlingCurve
    points: HandlingPoints | None


def handling_case(label, tf, tr, vehicle, tires, model5, mu, speed_mps, with_points=True) -> HandlingCase:
    re = vehicle.wheel_radius_m
    front, rear = axle_characteristics(vehicle, TireAxle(tires[0]), TireAxle(tires[1]), tf / re, tr / re, mu,
                                       alpha_max_rad=math.radians(12.0))
    curve = handling_curve(front, rear, speed_mps=speed_mps, wheelbase_m=vehicle.wheelbase_m)
    points = None
    if with_points:
        steer = np.radians(np.asarray(MARKER_STEER_DEG, dtype=float)) / vehicle.steering_ratio
        points = handling_points_5dof(model5, speed_mps, steer, tf, tr, mu)
    return HandlingCase(label, float(tf), float(tr), front, rear, curve, points)


def plot_cases(cases: list[HandlingCase], title: str, path: Path) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 5.2), dpi=100)
    for k, case in enumerate(cases):
        c = PALETTE[k % len(PALETTE)]
        for ch, ls in ((case.front, "-"), (case.rear, "--")):
            a = np.degrees(ch.alpha)
            held = np.where(ch.holds_fx, ch.mu_y, np.nan)
            lost = np.where(~ch.holds_fx | np.roll(~ch.holds_fx, -1), ch.mu_y, np.nan)
            ax1.plot(a, held, color=c, ls=ls)
            if np.any(~ch.holds_fx):
                ax1.plot(a, lost, color=c, ls=":", lw=1.0, alpha=0.7)
        hc = case.curve
        ok = np.isfinite(hc.delta_minus_kinematic)
        ax2.plot(np.degrees(hc.delta_minus_kinematic[ok]), hc.ay_g[ok], color=c, label=case.label)
        last = np.flatnonzero(ok)[-1]
        ax2.plot(np.degrees(hc.delta_minus_kinematic[last]), hc.ay_g[last], "*", color=c, ms=11)
        if case.points is not None:
            p = case.points
            good = p.converged & (p.ay_g > 0)
            st = good & p.stable
            un = good & ~p.stable
            ax2.plot(np.degrees(p.delta_minus_kinematic[st]), p.ay_g[st], "o", color=c, ms=5)
            ax2.plot(np.degrees(p.delta_minus_kinematic[un]), p.ay_g[un], "o", color=c, mfc="white", ms=5)
    ax1.set(xlabel="axle slip angle |α| [deg]", ylabel="normalized axle lateral force |Fy| / Fz,static [-]",
            title="Axle characteristics", xlim=(0, None), ylim=(0, None))
    lost_any = any(np.any(~ch.holds_fx) for c in cases for ch in (c.front, c.rear))
    ax1.legend(handles=[Line2D([], [], color="k", ls="-", label="front axle"),
                        Line2D([], [], color="k", ls="--", label="rear axle")]
               + ([Line2D([], [], color="k", ls=":", lw=1.0, label="Fx no longer carried (wheel locks)")] if lost_any else [])
               + [Line2D([], [], color=PALETTE[k % len(PALETTE)], label=c.label) for k, c in enumerate(cases)],
               loc="upper right", fontsize=9)
    xs = np.concatenate([np.degrees(c.curve.delta_minus_kinematic) for c in cases])
    xs = xs[np.isfinite(xs)]
    pad = 0.1 * (xs.max() - min(xs.min(), 0.0))
    ax2.set(xlabel="α_r − α_f = δ − L/R [deg]   (> 0 understeer)", ylabel="lateral acceleration a_y / g [-]",
            title="Handling curve", ylim=(0, None), xlim=(min(xs.min(), 0.0) - pad, xs.max() + pad))
    ax2.axvline(0, color="0.6", lw=0.8)
    handles = [Line2D([], [], color=PALETTE[k % len(PALETTE)], label=c.label) for k, c in enumerate(cases)]
    handles += [Line2D([], [], color="k", marker="*", ls="", ms=10, label="limit (peak of the weaker axle)"),
                Line2D([], [], color="k", marker="o", ls="", ms=5, label="5-DoF equilibrium, stable"),
                Line2D([], [], color="k", marker="o", mfc="white", ls="", ms=5, label="5-DoF equilibrium, unstable")]
    ax2.legend(handles=handles, loc="lower right", fontsize=9)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=11)
    save_figure(fig, path)


def write_csv(cases: list[HandlingCase], path: Path) -> None:
    def rows():
        for c in cases:
            case = [c.label, c.torque_front_nm, c.torque_rear_nm]
            for axle, ch in (("front", c.front), ("rear", c.rear)):
                for a, m in zip(ch.alpha, ch.mu_y):
                    yield case + [f"{axle} characteristic: alpha [rad], |Fy|/Fz,static [-]", f"{a:.8g}", f"{m:.8g}"]
            for x, y in zip(c.curve.delta_minus_kinematic, c.curve.ay_g):
                yield case + ["handling curve: delta - L/R [rad], ay/g [-]", f"{x:.8g}", f"{y:.8g}"]
            if c.points is not None:
                for x, y, s, ok in zip(c.points.delta_minus_kinematic, c.points.ay_g, c.points.stable, c.points.converged):
                    if ok:
                        yield case + [f"5-DoF equilibrium ({'stable' if s else 'unstable'}): delta - L/R [rad], ay/g [-]",
                                      f"{x:.8g}", f"{y:.8g}"]

    write_rows(path, ["case", "Tf [Nm]", "Tr [Nm]", "quantity", "x", "y"], rows())


def run(args: argparse.Namespace) -> int:
    from monitor.config.loader import model_config
    from monitor.errors import ConfigError
    from monitor.tires.factory import axle_tire_models
    from monitor.vehicle.driveline import front_axle_inertia_for_speed
    from monitor.vehicle.fivedof import FiveDofModel

    if not 0 < args.mu <= 1.5 or args.speed <= 0 or not 0 <= args.bias <= 1 or args.torque < 0 \
            or any(t < 0 for t in args.torques):
        raise ConfigError("plot handling: need 0 < --mu <= 1.5, --speed > 0, 0 <= --bias <= 1, torques >= 0")
    cfg, config_dir = model_config(args.config)
    vehicle = cfg.vehicle
    tires = axle_tire_models(cfg.tires, vehicle, config_dir=config_dir)
    speed = args.speed / 3.6
    _, jf = front_axle_inertia_for_speed(vehicle, cfg.driveline, speed)
    model5 = FiveDofModel(vehicle, *tires, front_inertia_kgm2=jf)
    mu = args.mu
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pts = not args.no_points

    cases = []
    for t in args.torques:
        tf, tr = (float(v) for v in excitation_axle_torques(t, args.bias))
        cases.append(handling_case(f"T = {t:g} Nm", tf, tr, vehicle, tires, model5, mu, speed, pts))
    tire_name = TIRE_NAMES.get(cfg.tires.model, cfg.tires.model)
    p = out / "handling_torque.png"
    plot_cases(cases, f"Handling diagram, {tire_name} tires, μ = {mu:g}, b_f = {args.bias:g}, "
                      f"5-DoF points at {args.speed:g} km/h", p)
    print(p)
    all_cases = {"torque": cases}

    t = args.torque
    tf, tr = (float(v) for v in excitation_axle_torques(t, args.bias))
    axle_cases = [handling_case("no excitation", 0.0, 0.0, vehicle, tires, model5, mu, speed, pts),
                  handling_case(f"front only: +{t:g} Nm", t, 0.0, vehicle, tires, model5, mu, speed, pts),
                  handling_case(f"rear only: −{t:g} Nm", 0.0, -t, vehicle, tires, model5, mu, speed, pts),
                  handling_case(f"both: +{tf:g} / {tr:g} Nm", tf, tr, vehicle, tires, model5, mu, speed, pts)]
    p = out / "handling_axles.png"
    plot_cases(axle_cases, f"Handling diagram, excitation on different axles, {tire_name} tires, μ = {mu:g}, "
                           f"5-DoF points at {args.speed:g} km/h", p)
    print(p)
    all_cases["axles"] = axle_cases
    if args.csv:
        for name, cs in all_cases.items():
            path = out / f"handling_{name}.csv"
            write_csv(cs, path)
            print(path)
    return 0


def register(targets: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = targets.add_parser(
        "handling",
        help="handling diagrams with excitation torque and excitation axle (seed figs. 5.5, 5.6)",
        description=(
            "Normalized axle characteristics and handling curves of the configured tire model under the "
            "excitation (front +b_f*T, rear -(1-b_f)*T), with 5-DoF equilibria as markers. Writes "
            "handling_torque.png (increasing T) and handling_axles.png (T on no / front / rear / both axles); "
            "--csv adds handling_torque.csv and handling_axles.csv."
        ),
    )
    parser.add_argument("--mu", type=float, default=0.5, help="road friction (default 0.5)")
    parser.add_argument("--speed", type=float, default=55.0, metavar="KMH", help="speed of the 5-DoF points, km/h (default 55)")
    parser.add_argument("--bias", type=float, default=0.5, help="front bias b_f (default 0.5)")
    parser.add_argument("--torques", type=float, nargs="+", default=list(DEFAULT_TORQUES), metavar="NM",
                        help="excitation torques of handling_torque.png (default 0 400 800 1200)")
    parser.add_argument("--torque", type=float, default=800.0, metavar="NM", help="torque of handling_axles.png (default 800)")
    parser.add_argument("--no-points", action="store_true", help="skip the 5-DoF equilibrium markers")
    parser.add_argument("--out", default=".", metavar="DIR", help="output directory (default: current)")
    parser.add_argument("--csv", action="store_true", help="also write the curves as CSV")
    parser.add_argument("--config", metavar="FILE", help="config YAML (default: built-in defaults)")
    parser.set_defaults(func=run)
    return parser
