"""The `stabmon` command line: one sub-command per module in this package.

Each command module defines ``register(subparsers) -> argparse.ArgumentParser``
and sets ``func`` (taking the parsed namespace, returning an exit code) with
``parser.set_defaults(func=...)``. Modules are imported lazily only for the
command that runs, so `stabmon --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from monitor import __version__
from monitor.errors import ConfigError, StabmonError

#: command name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("monitor.cli.run", "run the monitor daemon on a CAN bus"),
    "replay": ("monitor.cli.replay", "replay recorded CAN logs through the monitor, with plots"),
    "build-table": ("monitor.cli.build_table", "build the stability-region table offline"),
    "simulate": ("monitor.cli.simulate", "simulate a test manoeuvre (CAN log or closed loop)"),
    "validate": ("monitor.cli.validate", "judge the decisions on a seeded set of simulated excitations"),
    "plot": ("monitor.cli.plot", "analysis figures: tires, understeer, handling, portrait, regions, sensitivity"),
    "analyze": ("monitor.cli.analyze", "steady-state analysis of the vehicle model"),
    "check-config": ("monitor.cli.check_config", "validate a config and everything it references"),
    "files": ("monitor.cli.files", "paths of the data files shipped with stabmon"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stabmon",
        description=(
            "Stability monitor for tire-excitation friction estimation. "
            "Decodes the car's CAN bus, estimates side-slip and tire forces, "
            "checks the state against precomputed phase-portrait stability "
            "regions and a rear-axle slip limit, and answers excitation "
            "requests with ACTIVATE / ABORT frames."
        ),
    )
    parser.add_argument("--version", action="version", version=f"stabmon {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        if name in _requested_commands():
            module = importlib.import_module(module_name)
            module.register(sub)
        else:
            sub.add_parser(name, help=help_text, add_help=False)
    return parser


def worker_count(jobs: int | None) -> int:
    """The ``--jobs`` option: processes at once (>= 1); None: the CPUs this process may use."""
    if jobs is None:
        try:
            return len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            return os.cpu_count() or 1
    if jobs < 1:
        raise ConfigError(f"--jobs: expected a number of processes >= 1, got {jobs}")
    return jobs


def _requested_commands() -> set[str]:
    """Commands named on the command line (only these are imported)."""
    return {arg for arg in sys.argv[1:] if arg in COMMANDS}


def main(argv: list[str] | None = None) -> int:
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    parser = build_parser()
    args = parser.parse_args()
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        rc = int(args.func(args) or 0)
        sys.stdout.flush()  # a reader that went away shows here, not as an error at interpreter exit
        return rc
    except StabmonError as exc:
        print(f"stabmon {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the output's reader closed its end (`stabmon check-config | head`): stop quietly; stdout
        # goes to /dev/null so that the flush at exit does not raise again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
