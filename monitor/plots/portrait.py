"""`stabmon plot portrait`: a phase portrait in the beta-r plane with its
stable region shaded (seed figs. 2.17, 5.7).

For one input set (mu, speed, steering-wheel angle, excitation torque T,
front bias b_f) trajectories of the 5-DoF model start from a grid of initial
states (beta0, r0) with free-rolling wheels and the torques stepped on at
t = 0; they are drawn until the horizon or until they leave the bounds,
blue when the classification calls them stable, red otherwise. The shaded
area is the stable region classified by the table builder's method on the
full initial-state grid (cells whose four corners are stable: the
conservative region the monitor uses). Angles in deg, yaw rate in deg/s.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from monitor.plots import save_figure, write_rows
from monitor.regions.region import Region, StateGrid

DEG = math.pi / 180


def portrait_data(solver, row: np.ndarray, n_beta: int = 9, n_r: int = 9, record_every: int = 4) -> dict:
    """Trajectories from an n_beta x n_r grid of initial states over the state
    grid, their classification, the fresh region and the equilibrium."""
    grid = StateGrid(*solver.state_nodes(row))
    b0 = np.linspace(grid.beta_rad[0], grid.beta_rad[-1], n_beta)
    r0 = np.linspace(grid.r_radps[0], grid.r_radps[-1], n_r)
    B, R = np.meshgrid(b0, r0, indexing="ij")
    res, stable, eq = solver.portrait(row, B.ravel(), R.ravel(), record_every=record_every)
    region = Region(grid, solver.solve(row[None]).masks[0]) if stable is not None else Region.empty(grid)
    rec = res.records
    beta = np.arctan2(rec[:, :, 1], rec[:, :, 0])
    return {
        "grid": grid,
        "region": region,
        "beta": beta,
        "r": rec[:, :, 2],
        "stable": np.zeros(B.size, bool) if stable is None else stable,
        "status": res.status,
        "equilibrium": None if stable is None else (float(eq.beta_rad[0]), float(eq.r_radps[0])),
        "has_equilibrium": stable is not None,
    }


def draw_region(ax, region: Region, color: str = "tab:green", alpha: float = 0.25, label: str | None = None) -> None:
    """Shade the conservative region (cells with four stable corners) [deg, deg/s]."""
    g = region.grid
    cells = region.cell_inside().astype(float)
    cells[cells == 0] = np.nan
    from matplotlib.colors import ListedColormap

    ax.pcolormesh(np.rad2deg(g.beta_rad), np.rad2deg(g.r_radps), cells.T, cmap=ListedColormap([color]),
                  alpha=alpha, shading="flat", edgecolors="none", zorder=0)
    if label:
        import matplotlib.patches as mpatches

        ax.add_patch(mpatches.Rectangle((np.nan, np.nan), 0, 0, color=color, alpha=alpha, label=label))


def input_title(mu: float, kmh: float, steer_deg: float, torque: float, bias: float) -> str:
    return f"μ = {mu:g}, vx = {kmh:g} km/h, δ_sw = {steer_deg:g} deg, T = {torque:g} Nm, b_f = {bias:g}"


def plot_portrait(data: dict, title: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 7), dpi=110)
    region = data["region"]
    draw_region(ax, region, label=f"stable region ({100 * region.area_fraction():.0f} % of the grid)")
    for k in range(data["beta"].shape[0]):
        b = np.rad2deg(data["beta"][k])
        r = np.rad2deg(data["r"][k])
        ok = np.isfinite(b)
        color = "tab:blue" if data["stable"][k] else "tab:red"
        ax.plot(b[ok], r[ok], color=color, lw=0.9, alpha=0.85)
        ax.plot(b[0], r[0], "o", color=color, ms=3)
        if ok.sum() > 6:  # direction of motion
            j = min(5, ok.sum() - 2)
            ax.annotate("", xy=(b[j + 1], r[j + 1]), xytext=(b[j], r[j]),
                        arrowprops=dict(arrowstyle="->", color=color, lw=0.9))
    if data["equilibrium"] is not None:
        be, re_ = data["equilibrium"]
        ax.plot(np.rad2deg(be), np.rad2deg(re_), "*", color="k", ms=14, label="stable equilibrium", zorder=5)
    ax.plot([], [], color="tab:blue", label="trajectory: converges")
    ax.plot([], [], color="tab:red", label="trajectory: diverges / does not settle")
    g = data["grid"]
    ax.set_xlim(1.3 * np.rad2deg(g.beta_rad[0]), 1.3 * np.rad2deg(g.beta_rad[-1]))
    ax.set_ylim(1.3 * np.rad2deg(g.r_radps[0]), 1.3 * np.rad2deg(g.r_radps[-1]))
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("side-slip angle β [deg]")
    ax.set_ylabel("yaw rate r [deg/s]")
    if not data["has_equilibrium"]:
        ax.text(0.5, 0.5, "no stable equilibrium: empty region", transform=ax.transAxes, ha="center",
                fontsize=13, color="tab:red", bbox=dict(fc="w", ec="tab:red"))
    ax.set_title("Phase portrait, 5-DoF model\n" + title, fontsize=11)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=9, framealpha=0.9)
    save_figure(fig, path)


def write_region_csv(region: Region, path: Path) -> None:
    """Node classification: beta [deg], r [deg/s], stable (0/1)."""
    B, R = region.grid.mesh()
    write_rows(path, ["beta0 [deg]", "r0 [deg/s]", "stable [-]"],
               np.column_stack([np.rad2deg(B.ravel()).round(6), np.rad2deg(R.ravel()).round(6),
                                region.mask.ravel().astype(int)]).tolist())


def solver_from_config(config: str | None):
    """ConditionSolver for the configured vehicle, tires and table settings."""
    from monitor.config.loader import default_config_path, load_config
    from monitor.regions.builder import BuildContext
    from monitor.regions.portrait import ConditionSolver

    cfg = load_config(config or default_config_path(), check_database=False)
    return ConditionSolver.from_context(BuildContext(cfg.vehicle, cfg.driveline, cfg.tires, cfg.table)), cfg


def run(args: argparse.Namespace) -> int:
    from monitor.errors import ConfigError

    if not 0.0 < args.mu <= 1.5 or args.speed <= 0 or args.torque < 0 or not 0 <= args.bias <= 1:
        raise ConfigError("plot portrait: need 0 < --mu <= 1.5, --speed > 0, --torque >= 0, 0 <= --bias <= 1")
    solver, _ = solver_from_config(args.config)
    row = np.array([args.mu, args.speed / 3.6, args.steer_deg * DEG, args.torque, args.bias])
    data = portrait_data(solver, row, n_beta=args.density, n_r=args.density)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    png = out / "portrait.png"
    plot_portrait(data, input_title(args.mu, args.speed, args.steer_deg, args.torque, args.bias), png)
    print(png)
    if args.csv:
        p = out / "portrait_region.csv"
        write_region_csv(data["region"], p)
        print(p)
    return 0


def register(targets: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = targets.add_parser(
        "portrait",
        help="phase portrait in the beta-r plane with the stable region (seed fig. 5.7)",
        description=(
            "Trajectories of the 5-DoF model from a grid of initial (beta, r) for one input set, with the "
            "stable region (classified as by the table builder) shaded. Excitation: front +b_f*T, rear "
            "-(1-b_f)*T. Writes portrait.png (and with --csv portrait_region.csv). Defaults: seed fig. 5.7."
        ),
    )
    parser.add_argument("--mu", type=float, default=0.5, help="road friction (default 0.5)")
    parser.add_argument("--speed", type=float, default=55.0, metavar="KMH", help="speed in km/h (default 55)")
    parser.add_argument("--steer-deg", type=float, default=0.0, metavar="DEG", help="steering-wheel angle in deg (default 0)")
    parser.add_argument("--torque", type=float, default=400.0, metavar="NM", help="excitation torque T in Nm (default 400)")
    parser.add_argument("--bias", type=float, default=0.5, help="front bias b_f (default 0.5)")
    parser.add_argument("--density", type=int, default=9, metavar="N", help="N x N trajectories (default 9)")
    parser.add_argument("--out", default=".", metavar="DIR", help="output directory (default: current)")
    parser.add_argument("--csv", action="store_true", help="also write the region's node classification as CSV")
    parser.add_argument("--config", metavar="FILE", help="config YAML (default config/default.yaml)")
    parser.set_defaults(func=run)
    return parser
