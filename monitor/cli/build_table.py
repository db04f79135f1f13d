"""`stabmon build-table`: build the stability-region table offline
(monitor.regions.builder)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from monitor.errors import ConfigError


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "build-table",
        help="build the stability-region table offline",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Classify phase-portrait trajectories of the 5-DoF bicycle model over the input grid "
            "(mu, speed and, on the default utilization axes, the lateral utilization and each axle's "
            "excitation force as a share of its friction capacity; on excitation axes the steering-wheel "
            "angle >= 0, the excitation torque T and the front bias b_f) and write the "
            "stability-region table (one .npz file with the grid, the regions, the vehicle/tire parameters "
            "and their hash, the classification settings and the builder version).\n\n"
            "Excitation: front axle +b_f*T propulsive, rear axle -(1-b_f)*T braking. Negative steering is "
            "the point reflection (beta, r) -> (-beta, -r) of the stored half."
        ),
        epilog=(
            "examples:\n"
            "  stabmon build-table                                  # default grid, all cores\n"
            "  stabmon build-table --grid small.yaml --out small.npz --workers 2\n"
            "  stabmon build-table --resume                         # continue an interrupted build\n"
            "  stabmon build-table --scheduler tcp://10.0.0.5:8786  # work units on a Dask cluster\n"
            "  stabmon build-table --upgrade old.npz                # rewrite an older table file in the current format"
        ),
    )
    arg = parser.add_argument
    arg("--config", metavar="FILE", help="stabmon config with the vehicle, tires and table sections (default config/default.yaml)")
    arg("--grid", metavar="FILE", help="YAML mapping of table.grid keys (axes, mu, speed_kmh, lateral_utilization, "
                                       "rear_utilization, front_utilization, steer_deg, torque_nm, bias_front, "
                                       "beta0_deg, r0_degps, ...) replacing the config's grid")
    arg("--out", metavar="FILE", help="table file to write (default: the config's table.path)")
    arg("--workers", type=int, metavar="N", help="local worker processes (default: all cores; 1 = in this process)")
    arg("--scheduler", metavar="ADDRESS", help="run the work units on this Dask distributed scheduler instead of local processes")
    arg("--resume", action="store_true", help="continue from the partial-results file of an interrupted build of the same table")
    arg("--partial", metavar="FILE", help="partial-results file (default: OUT + .partial.jsonl)")
    arg("--no-progress", action="store_true", help="no progress bar on stderr")
    arg("--upgrade", metavar="FILE", help="build nothing: read the table FILE (any readable format version) and write it in the "
                                          "current format to --out (default: FILE itself)")
    parser.set_defaults(func=run)
    return parser


def _terminate(signum, frame):
    raise KeyboardInterrupt


def _load_grid(path: str):
    from monitor.config.loader import parse_yaml
    from monitor.config.schema import build
    from monitor.regions.config import RegionGrid

    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read grid file ({exc.strerror}); expected a YAML mapping of table.grid keys") from None
    data, _ = parse_yaml(text, path)
    return build(RegionGrid, data, file=path, path="grid")


def upgrade(src: Path, out: Path) -> int:
    """Rewrite a readable table file in the current format."""
    from monitor.regions.table import FORMAT_VERSION, load_table, save_table

    table = load_table(src)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_table(table, out)
    print(f"wrote {out} ({os.path.getsize(out) / 1e6:.2f} MB): table of {src} in format version {FORMAT_VERSION}")
    return 0


def run(args: argparse.Namespace) -> int:
    import dataclasses

    if args.upgrade:
        return upgrade(Path(args.upgrade), Path(args.out or args.upgrade))

    from monitor.config.loader import default_config_path, load_config
    from monitor.regions.builder import BuildContext, build_table
    from monitor.regions.progress import format_duration
    from monitor.regions.table import STATUS_NO_STABLE_EQUILIBRIUM, save_table

    cfg = load_config(args.config or default_config_path(), check_database=False)
    table_cfg = cfg.table
    if args.grid:
        table_cfg = dataclasses.replace(table_cfg, grid=_load_grid(args.grid))
    out = Path(args.out or table_cfg.path)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers: expected a positive number of processes, got {args.workers}")
    if args.workers is not None and args.scheduler:
        raise ConfigError("--workers and --scheduler exclude each other (the scheduler's workers do the work)")
    partial = Path(args.partial) if args.partial else out.with_name(out.name + ".partial.jsonl")
    if args.resume and not partial.exists():
        print(f"stabmon build-table: no partial results at {partial}; building from the start", file=sys.stderr)
    ctx = BuildContext(cfg.vehicle, cfg.driveline, cfg.tires, table_cfg, None)
    signal.signal(signal.SIGTERM, _terminate)  # stop the workers and keep the partial file on `kill`
    report = build_table(ctx, workers=args.workers, scheduler=args.scheduler, partial_path=partial, resume=args.resume,
                         progress=not args.no_progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_table(report.table, out)
    partial.unlink(missing_ok=True)
    t = report.table
    n = t.status.size
    empty = int((t.status == STATUS_NO_STABLE_EQUILIBRIUM).sum())
    print(f"wrote {out} ({os.path.getsize(out) / 1e6:.2f} MB): {n} conditions ({empty} without stable equilibrium), "
          f"{report.trajectories} trajectories, {format_duration(report.seconds)}"
          + (f", {report.units_resumed} of {report.units_total} units resumed" if report.units_resumed else ""))
    return 0
