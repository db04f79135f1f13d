"""`stabmon plot sensitivity`: stable-region area against each input (seed fig. 5.8).

One panel per input (mu, speed, steering-wheel angle, excitation torque,
front bias): the area of the conservative region (fraction of the
stored initial-state grid; a condition's own grid scales with its mu and speed) over the input's grid values, with the other inputs at
the base point (solid), and averaged over every combination of the other
inputs' grid values (dashed, the input's overall effect).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from monitor.plots import save_figure, write_rows
from monitor.plots.regions import ORDER, VARY, add_input_arguments, base_inputs, display, load_lookup, regions_varying


def sensitivity_data(lookup, base: dict[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """name -> (grid values [SI], area at the base point, mean area over the other inputs)."""
    table = lookup.table
    area = table.physical_area_fraction()
    names = table.axis_names
    ref = table.grid.beta_scale_rad * table.grid.r_scale_radps  # the stored grid's extent
    out = {}
    for name in ORDER:
        items = regions_varying(lookup, base, name)
        values = np.array([v for v, _, _ in items])
        at_base = np.array([np.nan if r is None else r.area_fraction() * r.grid.beta_scale_rad * r.grid.r_scale_radps / ref
                            for _, r, _ in items])
        if VARY[name][0] in names:  # a table axis: the mean over every other input's grid values
            axis_no = names.index(VARY[name][0])
            mean = area.mean(axis=tuple(i for i in range(area.ndim) if i != axis_no))
        else:  # steering / torque / bias of a table on utilization axes: no grid of their own
            mean = np.full(values.shape, np.nan)
        out[name] = (values, at_base, mean)
    return out


def plot_sensitivity(data, base: dict[str, float], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 5, figsize=(18, 4.2), dpi=100, sharey=True)
    for ax, name in zip(axes, ORDER):
        values, at_base, mean = data[name]
        _, label, unit, f = VARY[name]
        x = values * f
        ax.plot(x, 100 * at_base, "o-", color="tab:blue", label="at the base point")
        ax.plot(x, 100 * mean, "s--", color="tab:orange", label="mean over the other inputs")
        ax.axvline(base[name] * f, color="k", lw=0.6, ls=":")
        ax.set_xlabel(f"{label}" + (f" [{unit}]" if unit else " [-]"))
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("stable region area [% of the stored state grid]")
    axes[0].set_ylim(0, 100)
    axes[0].legend(loc="upper left", fontsize=9)
    fig.suptitle("Sensitivity of the stable region to each input; base point: "
                 + ", ".join(display(k, base[k]) for k in ORDER), fontsize=11)
    save_figure(fig, path)


def run(args: argparse.Namespace) -> int:
    lookup = load_lookup(args)
    base = base_inputs(args)
    data = sensitivity_data(lookup, base)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    png = out / "sensitivity.png"
    plot_sensitivity(data, base, png)
    print(png)
    if args.csv:
        p = out / "sensitivity.csv"
        write_rows(p, ["input", "value [display unit]", "area at base point [-]", "mean area over other inputs [-]"],
                   ([name, round(v * VARY[name][3], 6), round(float(a), 6), round(float(m), 6)]
                    for name in ORDER for v, a, m in zip(*data[name])))
        print(p)
    return 0


def register(targets: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = targets.add_parser(
        "sensitivity",
        help="stable-region area against each input (seed fig. 5.8)",
        description=(
            "Area of the table's conservative stable region against each input's grid values, at the base "
            "point given by the options and averaged over the other inputs. Writes sensitivity.png "
            "(and with --csv sensitivity.csv)."
        ),
    )
    add_input_arguments(parser)
    parser.set_defaults(func=run)
    return parser
