"""`stabmon validate`: the decision layer on a seeded validation set of
randomized excitations, open and closed loop (monitor.sim.validation).
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import pathlib
import sys
import time

log = logging.getLogger("stabmon.validate")


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "validate",
        help="judge the decisions on a seeded set of simulated excitations (open and closed loop)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Generate a seeded set of randomized excitations on the simulator's two-track plant (road "
            "friction 0.2-1.0, 20-100 km/h, straight / constant radius / step steer to both sides, front "
            "bias 0.3-0.7, torques from harmless to several times the rear axle's lock-up torque, friction "
            "estimate right or off by +-0.05, plant mass, inertia, centre of gravity and tires perturbed "
            "against the monitor's config), run each once open loop (the excitation controller ignores "
            "the monitor) and once closed loop (it obeys ACTIVATE / ABORT / INHIBIT, the monitor in the "
            "loop), replay every log through the same decoder and pipeline as `stabmon replay`, and "
            "print per monitor and for the fused decision:\n\n"
            "  open loop: losses of control preceded by ABORT, median and minimum lead time, ABORTs on "
            "runs that stay stable without rear wheel lock (false ABORTs);\n"
            "  closed loop: losses of control, open-loop losses avoided because the excitation was "
            "refused or aborted;\n"
            "  harmless excitations (open loop stable, no rear lock): permitted and completed in closed "
            "loop (ACTIVATE held to the planned end).\n\n"
            "Labels come from the plant's true state (loss of control: side slip or yaw-rate excess; "
            "rear wheel lock: a rear wheel's true slip ratio at or below -0.3 for 50 ms). Writes "
            "OUT/report.json (figures, criteria, one record per run).\n\n"
            "Exit code 1 when a criterion fails: every open-loop loss preceded by ABORT with a median "
            "lead >= 0.3 s; no ABORT on a stable open-loop run without rear lock; no loss of control "
            "in closed loop; >= 90 % of harmless excitations permitted and completed (--no-fail: "
            "report only)."
        ),
        epilog=(
            "examples:\n"
            "  stabmon validate                        # 200 cases, seed 0\n"
            "  stabmon validate --count 20 --seed 3 --jobs 2\n"
            "  stabmon validate --keep-logs --out out/val   # logs in out/val/logs\n"
            "  stabmon validate --logs out/val/logs --config car.yaml   # replay a kept set again"
        ),
    )
    parser.add_argument("--count", type=int, default=200, metavar="N", help="number of cases (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the set (default 0); case i of a seed is "
                                                            "the same whatever --count")
    parser.add_argument("--case", type=int, action="append", metavar="I", dest="cases",
                        help="only case I of the seed (repeatable), e.g. to rerun one run of a report")
    parser.add_argument("--jobs", "-j", type=int, metavar="N", default=None,
                        help="cases at once, one process each (default: the CPUs this process may use)")
    parser.add_argument("--out", metavar="DIR", default="out/validate", help="output folder (default out/validate)")
    parser.add_argument("--config", metavar="FILE", help="monitor config YAML (default: config/default.yaml)")
    parser.add_argument("--keep-logs", action="store_true",
                        help="keep the generated logs and expected outcomes in OUT/logs (about 0.1 MB per log)")
    parser.add_argument("--logs", metavar="DIR", help="replay a stored set (kept with --keep-logs) instead of "
                             "generating one; --count, --seed and --case are then ignored; the closed-loop runs "
                             "keep the outcome of the monitor that was in the loop when they were made")
    parser.add_argument("--no-fail", action="store_true", help="exit 0 even when a criterion fails")
    parser.set_defaults(func=run)
    return parser


def _sha256(path: str) -> str | None:
    try:
        with open(path, "rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except OSError:
        return None


def run(args: argparse.Namespace) -> int:
    from monitor.cli import worker_count
    from monitor.config.loader import default_config_path, load_config_and_mapping
    from monitor.errors import ConfigError
    from monitor.runtime.core import build_core, load_region_lookup
    from monitor.runtime.logsetup import configure_logging
    from monitor.sim.validation import format_report, progress_logger, validate_cases, validate_folder, write_report
    from monitor.sim.validation_set import make_case, make_cases

    configure_logging("text", logging.DEBUG if getattr(args, "verbose", 0) else logging.INFO)
    if args.count < 1:
        raise ConfigError(f"--count: expected a number of cases >= 1, got {args.count}")
    jobs = worker_count(args.jobs)
    config_path = args.config or default_config_path()
    cfg, mapping = load_config_and_mapping(config_path)
    lookup = load_region_lookup(cfg)
    table_path = str(cfg.table.path)  # resolved against the config's folder by the loader
    period = cfg.bus.command_period_s
    kw = dict(period_s=period, fallback_delay_s=cfg.service.fallback_delay_periods * period, jobs=jobs,
              progress=progress_logger())
    settings: dict[str, object] = {"config": str(config_path), "table": table_path, "table_sha256": _sha256(table_path),
                "jobs": jobs}
    out = pathlib.Path(args.out)
    t0 = time.monotonic()
    make_core = lambda: build_core(cfg, mapping, lookup=lookup)  # noqa: E731 - inherited by the forked workers
    if args.logs:
        settings["logs"] = str(args.logs)
        report = validate_folder(pathlib.Path(args.logs), make_core, settings=settings, **kw)
    else:
        settings.update(count=args.count, seed=args.seed)
        if args.cases:
            bad = [i for i in args.cases if i < 0]
            if bad:
                raise ConfigError(f"--case: expected case indices >= 0, got {bad[0]}")
            cases = [make_case(args.seed, i) for i in dict.fromkeys(args.cases)]
            settings.update(count=len(cases), cases=list(dict.fromkeys(args.cases)))
        else:
            cases = make_cases(args.count, args.seed)
        log.info("validate: %d cases (seed %d), each open and closed loop, %d process(es)", len(cases), args.seed,
                 min(jobs, len(cases)))
        report = validate_cases(cases, make_core, logs_dir=out / "logs" if args.keep_logs else None,
                                settings=settings, **kw)
    report["settings"]["wall_s"] = round(time.monotonic() - t0, 1)
    write_report(report, out / "report.json")
    print(format_report(report))
    print(f"report: {out / 'report.json'}")
    sys.stdout.flush()
    return 0 if (report["ok"] or args.no_fail) else 1
