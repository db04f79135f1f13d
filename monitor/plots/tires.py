"""`stabmon plot tires`: tire characteristics of seed figs. 2.7, 2.9, 2.10,
2.11 for each model: pure longitudinal Fx/Fz
against slip ratio and pure lateral Fy/Fz against slip angle at road mu 0.3,
0.5, 1, and combined slip |Fy|/Fz against Fx/Fz at alpha 2, 5, 10 deg as the
slip ratio goes from 0 to lock (braking) and to full spin (traction).

Curves are for one axle of the configured vehicle at its static load (forces
normalized by that load). Angles are shown in deg (converted here only).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from monitor.plots import save_figure, write_rows
from monitor.tires.factory import MODEL_NAMES, axle_tire_models

#: road friction values of the pure-slip panels
MU_VALUES = (0.3, 0.5, 1.0)
#: slip angles of the combined-slip panel [deg]
COMBINED_ALPHA_DEG = (2.0, 5.0, 10.0)
#: slip-angle range of the pure lateral panel [deg]
ALPHA_RANGE_DEG = 30.0
TITLES = {
    "linear": "Linear model",
    "brush": "Brush model",
    "dugoff": "Dugoff model",
    "modified_dugoff": "Modified Dugoff model",
    "magic_formula": "Magic Formula (PAC2002)",
}


@dataclass(frozen=True)
class TireCurves:
    """Normalized characteristic curves of one model (all forces / Fz)."""

    model: str
    axle: str
    fz_n: float
    slip: np.ndarray  #: slip ratio grid [-]
    fx_pure: np.ndarray  #: (len(MU_VALUES), n) Fx/Fz [-]
    alpha_deg: np.ndarray  #: slip-angle grid [deg]
    fy_pure: np.ndarray  #: (len(MU_VALUES), n) Fy/Fz [-]
    combined_slip: np.ndarray  #: slip ratio along each combined curve [-], -1 .. 1
    combined_fx: np.ndarray  #: (len(COMBINED_ALPHA_DEG), n) Fx/Fz at mu = 1 [-]
    combined_fy: np.ndarray  #: (len(COMBINED_ALPHA_DEG), n) |Fy|/Fz at mu = 1 [-]


def tire_curves(model_name: str, tire_cfg, vehicle, axle: str = "front", config_dir=None, n: int = 801) -> TireCurves:
    """Evaluate the figure curves of ``model_name`` for one axle (vectorized)."""
    i = 0 if axle == "front" else 1
    model = axle_tire_models(tire_cfg, vehicle, model=model_name, config_dir=config_dir)[i]
    fz = vehicle.static_axle_loads_n()[i]
    mu = np.asarray(MU_VALUES)[:, None]
    slip = np.linspace(-1.0, 1.0, n)
    alpha_deg = np.linspace(-ALPHA_RANGE_DEG, ALPHA_RANGE_DEG, n)
    fx = model.fx_pure(slip[None, :], fz, mu) / fz
    fy = model.fy_pure(np.radians(alpha_deg)[None, :], fz, mu) / fz
    # combined: dense near zero slip, where the curves move fastest
    half = np.concatenate([[0.0], np.geomspace(1e-4, 1.0, n // 2)])
    cs = np.concatenate([-half[::-1], half[1:]])
    a = np.radians(np.asarray(COMBINED_ALPHA_DEG))[:, None]
    cfx, cfy = model.forces(cs[None, :], a, fz, 1.0)
    return TireCurves(model_name, axle, fz, slip, fx, alpha_deg, fy, cs, cfx / fz, np.abs(cfy) / fz)


def plot_curves(curves: TireCurves, path: Path) -> None:
    """Write the three-panel figure (PNG) of one model."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), dpi=100)
    colors = ("tab:blue", "tab:orange", "tab:green")
    ax = axes[0]
    for k, mu in enumerate(MU_VALUES):
        ax.plot(curves.slip, curves.fx_pure[k], color=colors[k], label=f"μ = {mu:g}")
    ax.set_xlabel("slip ratio s [-]")
    ax.set_ylabel("normalized longitudinal force Fx/Fz [-]")
    ax.set_title("Pure longitudinal slip")
    ax.text(0.98, 0.04, "traction →", transform=ax.transAxes, ha="right", fontsize=9)
    ax.text(0.02, 0.92, "← braking", transform=ax.transAxes, ha="left", fontsize=9)
    ax = axes[1]
    for k, mu in enumerate(MU_VALUES):
        ax.plot(curves.alpha_deg, curves.fy_pure[k], color=colors[k], label=f"μ = {mu:g}")
    ax.set_xlabel("slip angle α [deg]")
    ax.set_ylabel("normalized lateral force Fy/Fz [-]")
    ax.set_title("Pure lateral slip (Fy opposes α)")
    ax = axes[2]
    for k, a in enumerate(COMBINED_ALPHA_DEG):
        ax.plot(curves.combined_fx[k], curves.combined_fy[k], color=colors[k], label=f"α = {a:g} deg")
        ax.plot(curves.combined_fx[k, [0, -1]], curves.combined_fy[k, [0, -1]], "o", color=colors[k], ms=4)
    ax.set_xlabel("normalized longitudinal force Fx/Fz [-]")
    ax.set_ylabel("normalized lateral force |Fy|/Fz [-]")
    ax.set_title("Combined slip, μ = 1 (dots: s = −1 lock, s = +1 spin)")
    ax.text(0.98, 0.96, "traction →", transform=ax.transAxes, ha="right", va="top", fontsize=9)
    ax.text(0.02, 0.96, "← braking", transform=ax.transAxes, ha="left", va="top", fontsize=9)
    ax.set_ylim(bottom=0)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.axhline(0, color="k", lw=0.6)
        ax.axvline(0, color="k", lw=0.6)
        ax.legend(loc="lower right" if ax is axes[1] else ("upper left" if ax is axes[0] else "lower center"),
                  fontsize=9, framealpha=0.9)
    if curves.model == "linear":
        # no saturation: show the range the other models use; mu has no effect
        for ax in axes[:2]:
            ax.set_ylim(-1.5, 1.5)
        axes[2].set_xlim(-1.5, 1.5)
        axes[2].set_ylim(0, 3.0)
        axes[0].set_title("Pure longitudinal slip (no saturation, μ has no effect)", fontsize=11)
    axes[0].legend(loc="upper left", bbox_to_anchor=(0.0, 0.88), fontsize=9, framealpha=0.9)
    axes[1].legend(loc="upper right", fontsize=9, framealpha=0.9)
    fig.suptitle(
        f"{TITLES.get(curves.model, curves.model)}: {curves.axle} axle, Fz = {curves.fz_n / 1000:.2f} kN", fontsize=12
    )
    save_figure(fig, path)


def _write_table(path: Path, header: list[str], rows: np.ndarray) -> Path:
    """One CSV: the header row, then ``rows`` rounded to 8 decimals."""
    write_rows(path, header, np.asarray(rows).round(8).tolist())
    return path


def write_csv(curves: TireCurves, out_dir: Path) -> list[Path]:
    """Three CSV files of the curves, each with a header naming column and unit."""
    stem = f"tires_{curves.model}"
    combined = np.vstack([
        np.column_stack([np.full(curves.combined_slip.size, a), curves.combined_slip,
                         curves.combined_fx[k], curves.combined_fy[k]])
        for k, a in enumerate(COMBINED_ALPHA_DEG)
    ])
    return [
        _write_table(out_dir / f"{stem}_longitudinal.csv",
                     ["slip_ratio [-]"] + [f"Fx/Fz at mu={mu:g} [-]" for mu in MU_VALUES],
                     np.column_stack([curves.slip, curves.fx_pure.T])),
        _write_table(out_dir / f"{stem}_lateral.csv",
                     ["slip_angle [deg]"] + [f"Fy/Fz at mu={mu:g} [-]" for mu in MU_VALUES],
                     np.column_stack([curves.alpha_deg, curves.fy_pure.T])),
        _write_table(out_dir / f"{stem}_combined.csv",
                     ["slip_angle [deg]", "slip_ratio [-]", "Fx/Fz at mu=1 [-]", "|Fy|/Fz at mu=1 [-]"], combined),
    ]


def run(args: argparse.Namespace) -> int:
    from monitor.config.loader import model_config

    cfg, config_dir = model_config(args.config)
    names = MODEL_NAMES if args.model == "all" else (args.model,)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        curves = tire_curves(name, cfg.tires, cfg.vehicle, axle=args.axle, config_dir=config_dir)
        png = out / f"tires_{name}.png"
        plot_curves(curves, png)
        print(png)
        if args.csv:
            for p in write_csv(curves, out):
                print(p)
    return 0


def register(targets: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = targets.add_parser(
        "tires",
        help="tire characteristics: pure and combined slip per model (seed figs. 2.7-2.11)",
        description=(
            "Pure longitudinal and lateral characteristics at mu 0.3, 0.5, 1 and combined slip at "
            "alpha 2, 5, 10 deg for each tire model, for one axle of the configured vehicle at its static load. "
            "Writes tires_<model>.png (and with --csv tires_<model>_{longitudinal,lateral,combined}.csv)."
        ),
    )
    parser.add_argument("--model", choices=(*MODEL_NAMES, "all"), default="all", help="tire model (default all)")
    parser.add_argument("--out", default=".", metavar="DIR", help="output directory (default: current)")
    parser.add_argument("--csv", action="store_true", help="also write the curves as CSV")
    parser.add_argument("--axle", choices=("front", "rear"), default="front", help="axle (default front)")
    parser.add_argument("--config", metavar="FILE", help="config YAML (default: built-in defaults)")
    parser.set_defaults(func=run)
    return parser
