"""`stabmon plot TARGET`: the analysis figures of thesis chapters 2, 4, 5.

Each target lives in a module of ``monitor.plots`` that defines
``register(subparsers)`` (adding its own options and ``func``).
"""

from __future__ import annotations

import argparse
import importlib

#: target -> module in monitor.plots
PLOT_TARGETS: dict[str, str] = {
    "tires": "monitor.plots.tires",
    "understeer": "monitor.plots.understeer",
    "handling": "monitor.plots.handling",
    "portrait": "monitor.plots.portrait",
    "regions": "monitor.plots.regions",
    "sensitivity": "monitor.plots.sensitivity",
}


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "plot",
        help="analysis figures",
        description="Analysis figures as PNG (and CSV with --csv where offered).",
    )
    targets = parser.add_subparsers(dest="target", metavar="TARGET", required=True)
    for module_name in PLOT_TARGETS.values():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.register(targets)
    return parser
