"""`stabmon plot understeer`: cornering stiffness under longitudinal force
and the understeer gradient against rear-axle braking (seed figs. 4.6, 4.9, 4.10).

understeer_cornering_stiffness.png: (a) inverse brush, slip ratio for a
given axle force; (b) the brush's effective cornering stiffness against the
slip ratio; (c) effective cornering stiffness against the axle force for the
brush, the friction circle and the configured tire model. Rear axle of the
configured car, mu 0.3, 0.5, 1.

understeer_kus.png: K_us against the rear-axle braking force for mu 0.3,
0.5, 1, with the force-neutral excitation (front +|Fx|, b_f = 0.5) and with
rear braking alone; circles where the car turns oversteering (K_us = 0),
triangles where the critical speed falls to the test speed.

Units convert here only: forces in kN, K_us in deg/g, speeds in km/h.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from monitor.analysis.understeer import (
    KusSweep,
    brush_cornering_stiffness,
    brush_slip_for_fx,
    friction_circle_cornering_stiffness,
    sweep_understeer_rear_fx,
    tire_axles,
)
from monitor.plots import save_figure, write_rows
from monitor.vehicle.axle_lateral import TireAxle
from monitor.vehicle.params import G

MU_VALUES = (0.3, 0.5, 1.0)
COLORS = {0.3: "tab:blue", 0.5: "tab:orange", 1.0: "tab:green"}
#: K_us [rad/(m/s^2)] -> deg/g
KUS_DEG_PER_G = math.degrees(1.0) * G
DEFAULT_TEST_SPEED_KMH = 100.0


@dataclass(frozen=True)
class StiffnessCurves:
    """Rear-axle curves of understeer_cornering_stiffness.png (SI)."""

    fz: float
    c0: float  # cornering stiffness at zero slip [N/rad]
    fx: dict[float, np.ndarray]  # per mu: axle force grid [N] (|Fx| < mu Fz)
    slip: dict[float, np.ndarray]  # inverse brush slip ratio [-]
    slip_grid: np.ndarray  # slip ratios for panel (b) [-]
    c_brush_slip: dict[float, np.ndarray]  # brush C_eff over slip_grid [N/rad]
    c_brush: dict[float, np.ndarray]  # over fx [N/rad]
    c_circle: dict[float, np.ndarray]
    c_tire: dict[float, np.ndarray]
    tire_name: str


def stiffness_curves(vehicle, rear_tire, tire_name: str, n: int = 401) -> StiffnessCurves:
    fz = vehicle.static_axle_loads_n()[1]
    cx, cy = vehicle.slip_stiffness_rear_n, vehicle.cornering_stiffness_rear_npr
    slip_grid = np.linspace(-0.3, 0.3, n)
    fx, slip, cbs, cb, cc, ct = {}, {}, {}, {}, {}, {}
    axle = TireAxle(rear_tire)
    for mu in MU_VALUES:
        f = np.linspace(-0.999, 0.999, n) * mu * fz
        fx[mu] = f
        slip[mu] = brush_slip_for_fx(f, fz, mu, cx)
        cbs[mu] = brush_cornering_stiffness(slip_grid, fz, mu, cx, cy)
        cb[mu] = brush_cornering_stiffness(slip[mu], fz, mu, cx, cy)
        cc[mu] = friction_circle_cornering_stiffness(f, fz, mu, cy)
        ct[mu] = axle.cornering_stiffness(f, fz, mu)
    return StiffnessCurves(fz, cy, fx, slip, slip_grid, cbs, cb, cc, ct, tire_name)


def plot_stiffness(c: StiffnessCurves, path: Path) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 3, figsize=(16.5, 4.8), dpi=100, gridspec_kw={"width_ratios": (1, 1, 1.25)})
    ax = axes[0]
    for mu in MU_VALUES:
        ax.plot(c.fx[mu] / 1e3, c.slip[mu], color=COLORS[mu], label=f"μ = {mu:g}")
    ax.set(xlabel="axle longitudinal force Fx [kN]", ylabel="slip ratio s [-]",
           title="(a) Inverse brush model: slip for a given Fx")
    ax.axhline(0, color="0.6", lw=0.8)
    ax.axvline(0, color="0.6", lw=0.8)
    ax.text(0.97, 0.05, "traction →", transform=ax.transAxes, ha="right", color="0.35")
    ax.text(0.03, 0.90, "← braking", transform=ax.transAxes, ha="left", color="0.35")
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, 0.88))

    ax = axes[1]
    for mu in MU_VALUES:
        ax.plot(c.slip_grid, c.c_brush_slip[mu] / c.c0 * 100, color=COLORS[mu], label=f"μ = {mu:g}")
    ax.set(xlabel="slip ratio s [-]", ylabel="effective cornering stiffness [% of C0]",
           title="(b) Brush model: cornering stiffness vs slip", ylim=(0, 105))
    ax.legend(loc="upper right")

    ax = axes[2]
    for mu in MU_VALUES:
        kn = c.fx[mu] / 1e3
        ax.plot(kn, c.c_brush[mu] / c.c0 * 100, color=COLORS[mu], ls="-")
        ax.plot(kn, c.c_circle[mu] / c.c0 * 100, color=COLORS[mu], ls="--")
        ax.plot(kn, c.c_tire[mu] / c.c0 * 100, color=COLORS[mu], ls=":", lw=2)
    ax.set(xlabel="axle longitudinal force Fx [kN]", ylabel="effective cornering stiffness [% of C0]",
           title="(c) Cornering stiffness vs Fx", ylim=(0, 105))
    handles = [Line2D([], [], color=COLORS[mu], label=f"μ = {mu:g}") for mu in MU_VALUES]
    handles += [Line2D([], [], color="k", ls="-", label="brush"),
                Line2D([], [], color="k", ls="--", label="friction circle"),
                Line2D([], [], color="k", ls=":", lw=2, label=c.tire_name)]
    ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"Rear axle, Fz = {c.fz / 1e3:.2f} kN, C0 = {c.c0 / 1e3:.0f} kN/rad (dFy/dα at α = 0, Fx held)",
                 fontsize=10, y=0.995)
    save_figure(fig, path)


def kus_sweeps(vehicle, test_speed_mps: float, method) -> dict[tuple[float, str], KusSweep]:
    return {(mu, front): sweep_understeer_rear_fx(vehicle, mu, test_speed_mps, front=front, method=method,
                                                  n=400 if isinstance(method, str) else 120)
            for mu in MU_VALUES for front in ("neutral", "zero")}


def plot_kus(vehicle, sweeps: dict[tuple[float, str], KusSweep], method_name: str, path: Path,
             figsize=(8.0, 5.2), dpi: int = 100, compact: bool = False) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(figsize=figsize, dpi=dpi)
    test_kmh = next(iter(sweeps.values())).test_speed_mps * 3.6
    L = vehicle.wheelbase_m
    k_test = -L / (test_kmh / 3.6) ** 2 * KUS_DEG_PER_G
    for (mu, front), sw in sweeps.items():
        ls = "-" if front == "neutral" else "--"
        ax.plot(-sw.fx_rear / 1e3, sw.k_us * KUS_DEG_PER_G, color=COLORS[mu], ls=ls)
        if not math.isnan(sw.fx_oversteer):
            ax.plot(-sw.fx_oversteer / 1e3, 0.0, "o", color=COLORS[mu], mfc="white", mew=1.5, ms=7)
        if not math.isnan(sw.fx_critical):
            ax.plot(-sw.fx_critical / 1e3, k_test, "v", color=COLORS[mu], ms=7)
    ax.axhline(0.0, color="0.4", lw=0.9)
    ax.axhline(k_test, color="0.5", lw=0.9, ls="-.")
    ax.text(0.01, k_test, f" critical speed {test_kmh:.0f} km/h", va="bottom", ha="left", fontsize=8, color="0.3",
            transform=ax.get_yaxis_transform())
    ax.text(0.01, 0.0, " neutral steer", va="bottom", ha="left", fontsize=8, color="0.3",
            transform=ax.get_yaxis_transform())
    lo = min(float(np.min(sw.k_us)) for sw in sweeps.values()) * KUS_DEG_PER_G
    ax.set_ylim(max(lo, -8.0) - 0.3, 2.6)
    ax.set_xlim(left=0)
    ax.set_xlabel("rear-axle braking force −Fx,r [kN]")
    ax.set_ylabel("understeer gradient K_us [deg/g]")
    title = f"Understeer gradient vs rear braking ({method_name} tires)"
    ax.set_title(title, fontsize=10 if compact else 11)
    handles = [Line2D([], [], color=COLORS[mu], label=f"μ = {mu:g}") for mu in MU_VALUES]
    handles += [Line2D([], [], color="k", ls="-", label="front +|Fx| (b_f = 0.5)"),
                Line2D([], [], color="k", ls="--", label="rear braking alone"),
                Line2D([], [], color="k", marker="o", mfc="white", ls="", label="turns oversteering"),
                Line2D([], [], color="k", marker="v", ls="", label=f"v_crit = {test_kmh:.0f} km/h")]
    ax.legend(handles=handles, loc="lower left", fontsize=8 if compact else 9, ncol=2 if compact else 1)
    ax.grid(alpha=0.3)
    save_figure(fig, path)


def write_kus_csv(sweeps: dict[tuple[float, str], KusSweep], path: Path) -> None:
    write_rows(path, ["mu [-]", "front [-]", "Fx_rear [N]", "Fx_front [N]", "K_us [rad/(m/s^2)]", "K_us [deg/g]"],
               ([mu, front, round(float(fr), 4), round(float(ff), 4), f"{k:.8g}", f"{k * KUS_DEG_PER_G:.6g}"]
                for (mu, front), sw in sweeps.items() for fr, ff, k in zip(sw.fx_rear, sw.fx_front, sw.k_us)))


def write_marks_csv(sweeps: dict[tuple[float, str], KusSweep], path: Path) -> None:
    write_rows(path, ["mu [-]", "front [-]", "Fx_rear at K_us = 0 [N]", "test speed [km/h]", "Fx_rear at v_crit = test speed [N]"],
               ([mu, front, f"{sw.fx_oversteer:.1f}", f"{sw.test_speed_mps * 3.6:.1f}", f"{sw.fx_critical:.1f}"]
                for (mu, front), sw in sweeps.items()))


def write_stiffness_csv(c: StiffnessCurves, path: Path) -> None:
    write_rows(path, ["mu [-]", "Fx [N]", "brush slip ratio [-]", "C_brush [N/rad]", "C_friction_circle [N/rad]",
                      f"C_{c.tire_name} [N/rad]"],
               ([mu] + [f"{v:.8g}" for v in row]
                for mu in MU_VALUES for row in zip(c.fx[mu], c.slip[mu], c.c_brush[mu], c.c_circle[mu], c.c_tire[mu])))


def run(args: argparse.Namespace) -> int:
    from monitor.config.loader import model_config
    from monitor.errors import ConfigError
    from monitor.tires.factory import axle_tire_models

    if not args.test_speed_kmh > 0:
        raise ConfigError("plot understeer: --test-speed-kmh must be > 0")
    cfg, config_dir = model_config(args.config)
    vehicle = cfg.vehicle
    front, rear = axle_tire_models(cfg.tires, vehicle, config_dir=config_dir)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from monitor.plots.handling import TIRE_NAMES

    curves = stiffness_curves(vehicle, rear, TIRE_NAMES.get(cfg.tires.model, cfg.tires.model))
    p = out / "understeer_cornering_stiffness.png"
    plot_stiffness(curves, p)
    print(p)
    method = tire_axles(front, rear) if args.method == "tire" else args.method
    name = TIRE_NAMES.get(cfg.tires.model, cfg.tires.model) if args.method == "tire" else args.method.replace("_", " ")
    sweeps = kus_sweeps(vehicle, args.test_speed_kmh / 3.6, method)
    p = out / "understeer_kus.png"
    plot_kus(vehicle, sweeps, name, p)
    print(p)
    if args.readme_figure:
        plot_kus(vehicle, sweeps, name, Path(args.readme_figure), figsize=(6.4, 4.2), dpi=90, compact=True)
        print(args.readme_figure)
    if args.csv:
        for name_, write in (("understeer_kus.csv", lambda p: write_kus_csv(sweeps, p)),
                             ("understeer_kus_marks.csv", lambda p: write_marks_csv(sweeps, p)),
                             ("understeer_cornering_stiffness.csv", lambda p: write_stiffness_csv(curves, p))):
            write(out / name_)
            print(out / name_)
    return 0


def register(targets: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = targets.add_parser(
        "understeer",
        help="cornering stiffness under Fx and K_us vs rear braking (seed figs. 4.6, 4.9, 4.10)",
        description=(
            "Writes understeer_cornering_stiffness.png (inverse brush, brush cornering stiffness vs slip, "
            "cornering stiffness vs Fx for brush / friction circle / configured tire) and understeer_kus.png "
            "(K_us vs rear braking force at mu 0.3, 0.5, 1, marking where the car turns oversteering and where "
            "the critical speed falls to the test speed). --csv adds the curves and the marked forces."
        ),
    )
    parser.add_argument("--out", default=".", metavar="DIR", help="output directory (default: current)")
    parser.add_argument("--csv", action="store_true", help="also write the curves as CSV")
    parser.add_argument("--method", choices=("brush", "friction_circle", "tire"), default="brush",
                        help="tire law for the K_us figure: brush or friction-circle closed forms, or the configured "
                             "tire model (default brush, as the seed)")
    parser.add_argument("--test-speed-kmh", type=float, default=DEFAULT_TEST_SPEED_KMH, metavar="KMH",
                        help=f"test speed for the critical-speed mark (default {DEFAULT_TEST_SPEED_KMH:g})")
    parser.add_argument("--readme-figure", metavar="PNG", help="also write a small copy of the K_us figure here")
    parser.add_argument("--config", metavar="FILE", help="config YAML (default: built-in defaults)")
    parser.set_defaults(func=run)
    return parser
