"""`stabmon plot regions`: stable regions of the table overlaid as one input
varies over its grid values, the others held (seed fig. 5.9).

Each region is the conservative one the monitor uses (monitor.regions.lookup
intersected_region at those inputs); its outline is drawn half-way between
the last stable and the first unstable node. Angles in deg, yaw rate in
deg/s, speed in km/h.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from monitor.plots import save_figure, write_rows

DEG = math.pi / 180

#: --vary name -> (table axis, label, unit, SI -> display factor)
VARY = {
    "mu": ("mu", "μ", "", 1.0),
    "speed": ("vx_mps", "vx", "km/h", 3.6),
    "steer": ("steer_wheel_rad", "δ_sw", "deg", 180 / math.pi),
    "torque": ("torque_nm", "T", "Nm", 1.0),
    "bias": ("bias_front", "b_f", "", 1.0),
}
ORDER = ("mu", "speed", "steer", "torque", "bias")


def add_input_arguments(parser: argparse.ArgumentParser) -> None:
    """Base input values (held while another input varies) and table/config options."""
    parser.add_argument("--mu", type=float, default=0.5, help="road friction (default 0.5)")
    parser.add_argument("--speed", type=float, default=50.0, metavar="KMH", help="speed in km/h (default 50)")
    parser.add_argument("--steer-deg", type=float, default=0.0, metavar="DEG", help="steering-wheel angle in deg (default 0)")
    parser.add_argument("--torque", type=float, default=400.0, metavar="NM", help="excitation torque T in Nm (default 400)")
    parser.add_argument("--bias", type=float, default=0.5, help="front bias b_f (default 0.5)")
    parser.add_argument("--table", metavar="FILE", help="region table (default: the config's table.path)")
    parser.add_argument("--config", metavar="FILE", help="config YAML (default config/default.yaml)")
    parser.add_argument("--out", default=".", metavar="DIR", help="output directory (default: current)")
    parser.add_argument("--csv", action="store_true", help="also write the figure's numbers as CSV")


def base_inputs(args: argparse.Namespace) -> dict[str, float]:
    """SI inputs keyed by ORDER names."""
    return {"mu": args.mu, "speed": args.speed / 3.6, "steer": args.steer_deg * DEG, "torque": args.torque,
            "bias": args.bias}


def load_lookup(args: argparse.Namespace):
    """RegionLookup of --table (or the config's table), validated against
    the config's vehicle parameters (TableError on mismatch unless the config
    allows it)."""
    from monitor.config.loader import default_config_path, load_config
    from monitor.regions.lookup import RegionLookup
    from monitor.regions.params import model_params_hash
    from monitor.regions.table import load_table

    cfg = load_config(args.config or default_config_path(), check_database=False)
    path = args.table or cfg.table.path
    expected = model_params_hash(cfg.vehicle, cfg.driveline, cfg.tires)
    return RegionLookup(load_table(path, expected_params_hash=expected, allow_hash_mismatch=cfg.table.allow_hash_mismatch))


def display(name: str, value_si: float) -> str:
    _, label, unit, f = VARY[name]
    return f"{label} = {value_si * f:g}" + (f" {unit}" if unit else "")


#: values of an input that is not a table axis (a table on utilization axes has no
#: steering, torque or bias axis), SI
_VALUES = {"steer": np.deg2rad([0.0, 10.0, 20.0, 30.0, 45.0, 60.0, 90.0]),
           "torque": np.arange(0.0, 1201.0, 200.0),
           "bias": np.array([0.3, 0.4, 0.5, 0.6, 0.7])}


def regions_varying(lookup, base: dict[str, float], vary: str):
    """[(value_si, Region | None, reason)] over the grid values of ``vary``
    (or, for an input that is not one of the table's axes, over a fixed list)."""
    axes = lookup.table.axes
    axis = axes[VARY[vary][0]] if VARY[vary][0] in axes else _VALUES[vary]
    out = []
    for v in axis:
        inputs = dict(base, **{vary: float(v)})
        region, res = lookup.intersected_region(*(inputs[k] for k in ORDER))
        out.append((float(v), region, res.reason))
    return out


def plot_regions(items, base: dict[str, float], vary: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 7), dpi=110)
    cmap = plt.get_cmap("viridis")
    n = len(items)
    grid = next((r.grid for _, r, _ in items if r is not None), None)
    handles = []
    for k, (v, region, reason) in enumerate(items):
        color = cmap(k / max(n - 1, 1))
        label = display(vary, v)
        if region is None or region.is_empty:
            label += " (empty)" if region is not None else f" ({reason})"
            handles.append(ax.plot([], [], color=color, lw=2, ls=":", label=label)[0])
            continue
        g = region.grid
        bd, rd = np.rad2deg(g.beta_rad), np.rad2deg(g.r_radps)
        m = region.mask.astype(float).T
        ax.contourf(bd, rd, m, levels=[0.5, 1.5], colors=[color], alpha=0.12)
        ax.contour(bd, rd, m, levels=[0.5], colors=[color], linewidths=2)
        handles.append(ax.plot([], [], color=color, lw=2, label=f"{label}: {100 * region.area_fraction():.0f} %")[0])
    if grid is not None:
        ax.set_xlim(np.rad2deg(grid.beta_rad[[0, -1]]))
        ax.set_ylim(np.rad2deg(grid.r_radps[[0, -1]]))
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("initial side-slip angle β0 [deg]")
    ax.set_ylabel("initial yaw rate r0 [deg/s]")
    held = ", ".join(display(k, base[k]) for k in ORDER if k != vary)
    ax.set_title(f"Stable regions as {VARY[vary][1]} varies (area: % of the state grid)\n{held}", fontsize=11)
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, loc="upper left", fontsize=9, framealpha=0.9)
    save_figure(fig, path)


def run(args: argparse.Namespace) -> int:
    lookup = load_lookup(args)
    base = base_inputs(args)
    items = regions_varying(lookup, base, args.vary)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    png = out / f"regions_{args.vary}.png"
    plot_regions(items, base, args.vary, png)
    print(png)
    if args.csv:
        p = out / f"regions_{args.vary}.csv"
        _, label, unit, f = VARY[args.vary]
        write_rows(p, [f"{args.vary} [{unit or '-'}]", "area fraction [-]", "reason"],
                   ([round(v * f, 6), "" if region is None else round(region.area_fraction(), 6), reason]
                    for v, region, reason in items))
        print(p)
    return 0


def register(targets: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = targets.add_parser(
        "regions",
        help="stable regions of the table as one input varies (seed fig. 5.9)",
        description=(
            "Overlay the table's conservative stable regions for every grid value of one input "
            "(--vary), the other inputs held at the given values (off-grid values use the 2^k-corner "
            "intersection of the lookup). Writes regions_<input>.png (and with --csv regions_<input>.csv)."
        ),
    )
    parser.add_argument("--vary", choices=ORDER, default="mu", help="input that varies (default mu)")
    add_input_arguments(parser)
    parser.set_defaults(func=run)
    return parser
