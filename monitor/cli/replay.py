"""`stabmon replay LOG...`: the daemon's decoder and pipeline over recorded
CAN logs, with per-cycle CSV, a summary and plots.
"""

from __future__ import annotations

import argparse
import logging
import pathlib
import sys

log = logging.getLogger("stabmon.replay")


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "replay",
        help="replay recorded CAN logs through the monitor, with plots",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Run the monitor exactly as the daemon does (same decoder, pipeline, key-message/timer cycle "
            "rule, on the log's own timestamps) over recorded CAN logs, as fast as possible, or paced in "
            "real time onto a bus with --realtime.\n\n"
            "Logs: any format python-can reads (candump -L .log, .asc, .blf, .trc, .csv, ...), also "
            "gzip-compressed (.log.gz). In a recording the excitation happened whatever the monitor said; "
            "the commands written are those the monitor would have sent.\n\n"
            "Per log, OUT/<log name>/ gets cycles.csv (every cycle's inputs, estimates, monitor values, "
            "command, state, reason; written as the replay goes, so memory does not grow with the log), "
            "with --parquet also cycles.parquet (the same rows, columnar), "
            "summary.json (frames, cycles, rejects, transitions, per excitation "
            "the first ABORT and each monitor's first flag; times in s since the log's first frame) and "
            "the plots monitors.png, beta_r_plane.png, monitor_comparison.png.\n\n"
            "With <name>.expected.json beside a log (the replay/ matrix) the result is judged against it: "
            "an expected-stable run must have no ABORT, an unstable one an ABORT before its loss of "
            "control; exit code 1 if any is not as expected.\n\n"
            "A corrupt or truncated log is reported with its file and line (or record) and the readable "
            "part is still replayed; the exit code is then 2. So is a frame whose time is not finite or "
            "lies more than 60 s from the previous frame's (the frame is rejected, never used as a time). "
            "A log without frames, or with frame times going backwards, is warned about; with --strict the "
            "exit code is then 3. Expected-outcome .json files named among "
            "several logs are skipped, so `stabmon replay replay/*` works."
        ),
        epilog=(
            "examples:\n"
            "  stabmon replay replay/*.log.gz --out out/replay\n"
            "  stabmon replay drive.blf --config car.yaml --no-plots\n"
            "  stabmon replay drive.log --realtime --interface socketcan --channel vcan0\n"
            "  stabmon replay /data/drives --parquet --scheduler tcp://scheduler:8786 --out /data/replayed"
        ),
    )
    parser.add_argument("logs", nargs="+", metavar="LOG",
                        help="CAN log file(s), folders of logs, or glob patterns (quoted: 'drives/*.blf')")
    parser.add_argument("--config", metavar="FILE", help="config YAML (default: config/default.yaml)")
    parser.add_argument("--out", metavar="DIR", default="out/replay", help="output folder (default out/replay)")
    parser.add_argument("--no-plots", action="store_true", help="write cycles.csv and summary.json only")
    parser.add_argument("--parquet", action="store_true",
                        help="also write cycles.parquet: the same rows as an Apache Parquet file (needs pyarrow: "
                             "pip install 'stabmon[parquet]')")
    parser.add_argument("--jobs", "-j", type=int, metavar="N", default=None,
                        help="replay up to N logs at once, one process each (default: the CPUs this process may "
                             "use; 1: one after the other; --realtime always plays one at a time)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="replay the logs on this Dask distributed scheduler, one task per log (e.g. "
                             "tcp://10.0.0.5:8786; needs pip install 'stabmon[dist]'); logs, config and --out must be "
                             "reachable under the same paths on the workers")
    parser.add_argument("--frame-by-frame", action="store_true",
                        help="decode frame by frame in Python (the reference) instead of the compiled frame path; "
                             "the same outputs, slower (to cross-check a result)")
    parser.add_argument("--one-process", action="store_true",
                        help="write the outputs in the replay's own process (default: a writer process formats "
                             "them while the replay goes on, when this process may use two CPUs and replays one "
                             "log at a time)")
    parser.add_argument("--strict", action="store_true",
                        help="exit 3 when a log gives a warning (no frames, frame times going backwards)")
    rt = parser.add_argument_group("real time onto a bus")
    rt.add_argument("--realtime", action="store_true", help="play each log onto a bus at its recorded pace")
    rt.add_argument("--interface", help="python-can interface for --realtime (default: config / python-can config)")
    rt.add_argument("--channel", help="python-can channel for --realtime, e.g. vcan0")
    rt.add_argument("--send-commands", action="store_true",
                    help="with --realtime, also send the replay's own MonitorCommand frames")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from monitor.cli import worker_count
    from monitor.config.loader import default_config_path, load_config_and_mapping
    from monitor.errors import ConfigError
    from monitor.replay.engine import replay_logs
    from monitor.replay.logread import LogSource
    from monitor.runtime.core import build_core, load_region_lookup
    from monitor.runtime.logsetup import configure_logging

    configure_logging("text", logging.DEBUG if getattr(args, "verbose", 0) else logging.INFO)
    cfg, mapping = load_config_and_mapping(args.config or default_config_path())
    named = expand_logs(args.logs)
    logs, skipped = [], []
    for p in named:  # every named log must exist and have a known format before any replay starts
        if p.endswith(".json") and len(named) > 1:
            skipped.append(p)  # the expected outcomes beside the logs (replay/*)
            continue
        LogSource(p)
        logs.append(p)
    if skipped:
        log.info("skipped %d .json file(s) named among the logs (expected outcomes, not CAN logs)", len(skipped))
    if args.parquet:
        from monitor.replay.cycle_output import parquet_available

        if not parquet_available():
            raise ConfigError("--parquet: pyarrow is not installed (pip install 'stabmon[parquet]' or pip install pyarrow)")
    if args.send_commands and not args.realtime:
        raise ConfigError("--send-commands: only with --realtime (a bus to send to)")
    jobs = worker_count(args.jobs)
    if args.scheduler:
        if args.realtime:
            raise ConfigError("--scheduler: not with --realtime (a cluster cannot pace logs onto this bus)")
        from monitor.replay.cluster import replay_logs_on_cluster

        load_region_lookup(cfg)  # a table problem is reported here, before any task is sent
        results = replay_logs_on_cluster(logs, args.scheduler, config=cfg.source, out_root=pathlib.Path(args.out),
                                         plots=not args.no_plots, compiled=not args.frame_by_frame,
                                         parquet=args.parquet)
        return _exit_code(results, getattr(args, "strict", False))
    lookup = load_region_lookup(cfg)
    pace = None
    if args.realtime:
        from monitor.runtime.busio_link import BusLink, resolve_bus_settings

        settings = resolve_bus_settings(args.interface, args.channel, None, cfg.bus)
        pace = BusLink(settings, cfg.service.reconnect)
        if not pace.open():
            from monitor.errors import StabmonError

            raise StabmonError(f"--realtime: cannot open the bus {settings.describe()}")
        log.info("playing onto %s in real time", settings.describe())
    period = cfg.bus.command_period_s
    try:
        results = replay_logs(
            logs,
            lambda: build_core(cfg, mapping, lookup=lookup),
            period_s=period,
            fallback_delay_s=cfg.service.fallback_delay_periods * period,
            out_root=pathlib.Path(args.out),
            plots=not args.no_plots,
            compiled=not args.frame_by_frame,
            pace=pace,
            send_commands=args.send_commands,
            plot_context={"lookup": lookup, "utilization_limit": cfg.monitors.utilization.limit},
            jobs=jobs,
            parquet=args.parquet,
            writer_process=False if args.one_process else None,
        )
    finally:
        if pace is not None:
            pace.close()
    return _exit_code(results, getattr(args, "strict", False))


def _exit_code(results, strict: bool = False) -> int:
    """2 if a log had problems, 3 with ``strict`` if one has warnings, 1 if a
    judged log was not as expected, else 0."""
    bad = [r for r in results if r.problems]
    if bad:
        for r in bad:
            first = r.problems[0]
            more = f" (and {len(r.problems) - 1} more)" if len(r.problems) > 1 else ""
            print(f"stabmon replay: error: {first}{more}", file=sys.stderr)
        return 2
    warned = [r for r in results if r.summary.get("warnings")]
    if warned and strict:
        for r in warned:
            print(f"stabmon replay: warning (--strict): {r.summary['warnings'][0]}", file=sys.stderr)
        return 3
    judged = [r for r in results if "verdict" in r.summary]
    wrong = [r for r in judged if not r.summary["verdict"]["ok"]]
    if judged:
        log.info("%d of %d logs with an expected outcome replayed as expected", len(judged) - len(wrong), len(judged))
    return 1 if wrong else 0


#: the log suffixes a folder is searched for (python-can's formats, also gzip-compressed)
LOG_SUFFIXES = (".log", ".asc", ".blf", ".trc", ".csv", ".db", ".mf4")


def expand_logs(args: list[str]) -> list[str]:
    """The LOG arguments with every folder replaced by the logs in it (sorted,
    by LOG_SUFFIXES, also .gz) and every glob pattern that names no file by
    its matches (sorted); an argument matching nothing is kept as given, so
    it is reported as missing."""
    import glob
    import os

    out: list[str] = []
    for arg in args:
        if os.path.isdir(arg):
            found = sorted(str(p) for p in pathlib.Path(arg).iterdir()
                           if p.is_file() and p.name.lower().removesuffix(".gz").endswith(LOG_SUFFIXES))
            if not found:
                from monitor.errors import LogError

                raise LogError(f"{arg}: a folder without CAN logs ({', '.join(LOG_SUFFIXES)}, optionally .gz)")
            out.extend(found)
        elif not os.path.exists(arg) and glob.has_magic(arg):
            out.extend(sorted(glob.glob(arg)) or [arg])
        else:
            out.append(arg)
    return out
