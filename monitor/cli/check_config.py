"""`stabmon check-config [FILE]`: load and validate everything the daemon
would load for a config: the YAML and every section's
keys, types and ranges; the CAN database(s) and the mapping against them;
the tire property (.tir) files; the region table (readable, its format, its
content hash, built for this config's vehicle, driveline and tires); the
pipeline, outputs and key messages built from all of it; the log file's
folder. Exit 0 when everything is valid; otherwise every problem found, one
paragraph each naming the file, and exit 2."""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "check-config",
        help="validate a config and everything it references",
        description="Load FILE as the daemon does and check everything it references: YAML, every "
        "section's keys, types and ranges, the mapping against the database(s), the .tir files, the region "
        "table (readable, format, content hash, built for this vehicle/driveline/tires) and the log file's "
        "folder. Prints a summary and exits 0, or one paragraph per problem (naming the file) and exits 2.",
    )
    parser.add_argument("file", metavar="FILE", nargs="?",
                        help="config YAML (default: the default config shipped with stabmon)")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing when valid")
    parser.set_defaults(func=run)
    return parser


def check(file: str | os.PathLike) -> tuple[list[str], str]:
    """(problems, summary) of the config ``file``: every problem one
    paragraph naming its file; when there is none, the summary: a line of
    what was loaded, then each message's timeouts."""
    from monitor.config.loader import load_config_and_mapping
    from monitor.errors import StabmonError

    try:
        cfg, mapping = load_config_and_mapping(file)
    except StabmonError as exc:  # the config itself: nothing else can be checked
        return [str(exc)], ""
    problems: list[str] = []
    src = cfg.source

    tires_ok = _check_tires(cfg, src, problems)
    table = _check_table(cfg, src, problems, tires_ok)
    if table is not None and not problems:
        from monitor.regions.lookup import RegionLookup
        from monitor.runtime.core import build_core

        try:  # decoder, pipeline (estimators, monitors, rear-slip limit), output sender, key messages
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                build_core(cfg, mapping, lookup=RegionLookup(table))
        except (StabmonError, ValueError, KeyError) as exc:
            problems.append(f"{src}: the monitor cannot be built from this config: {exc}")
    log_file = cfg.logging.file
    if log_file:
        folder = Path(log_file).parent
        if not folder.is_dir():
            problems.append(f"{src}: logging.file: {log_file}: folder {folder} does not exist")
        elif not os.access(folder, os.W_OK):
            problems.append(f"{src}: logging.file: {log_file}: folder {folder} is not writable")
    if problems:
        return problems, ""
    protected = sum(1 for s in mapping.messages.values() if s.protection.kind != "none")
    tir = [p for p in (cfg.tires.tir_file_front, cfg.tires.tir_file_rear) if p]
    summary = (
        f"{file}: ok: {len(mapping.signals)} signals ({len(mapping.derived)} derived) from "
        f"{len(mapping.messages)} messages ({protected} protected) in {', '.join(mapping.database.files)}; "
        f"outputs {', '.join(mapping.outputs)}; "
        + (f"tires from {', '.join(tir)}; " if tir else f"tires: {cfg.tires.model} from the config; ")
        + f"region table {cfg.table.path} ({table.masks[..., 0, 0].size} conditions, built for this vehicle)"
    )
    lines = [summary, "timeouts (while ACTIVE a lost input aborts within 3 cycles of its first missing frame):"]
    for name, spec in mapping.messages.items():
        period = f"{spec.period_s * 1e3:g} ms" if spec.period_s else "no period"
        full = f"{spec.timeout_s * 1e3:g} ms" if spec.timeout_s else "none"
        active = f"{spec.active_timeout_s * 1e3:g} ms" if spec.active_timeout_s else "none"
        why = f"; longer is safe: {spec.long_timeout_reason}" if spec.long_timeout_reason else ""
        lines.append(f"  {name}: period {period}, timeout {full}, while ACTIVE {active}{why}")
    return problems, "\n".join(lines)


def _check_tires(cfg, src: str, problems: list[str]) -> bool:
    """Load each configured .tir file as the tire factory does; False when one fails."""
    from monitor.errors import StabmonError
    from monitor.tires.magic_formula import MagicFormula

    ok = True
    for axle in ("front", "rear"):
        path = getattr(cfg.tires, f"tir_file_{axle}")
        if not path:
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # ignored coefficients are not problems
                MagicFormula.from_tir(path, n_tires=2)
        except (StabmonError, ValueError) as exc:
            problems.append(f"{src}: tires.tir_file_{axle}: {exc}")
            ok = False
    return ok


def _check_table(cfg, src: str, problems: list[str], tires_ok: bool):
    """The region table as the daemon loads it, or None (problem recorded)."""
    from monitor.errors import StabmonError
    from monitor.regions.params import model_params_hash
    from monitor.regions.table import load_table

    expected = None
    if tires_ok:
        try:
            expected = model_params_hash(cfg.vehicle, cfg.driveline, cfg.tires, base_dir=os.path.dirname(src))
        except StabmonError as exc:
            problems.append(f"{src}: {exc}")
    try:
        table = load_table(cfg.table.path, expected_params_hash=expected,
                           allow_hash_mismatch=cfg.table.allow_hash_mismatch)
    except StabmonError as exc:
        problems.append(f"{src}: table.path: {exc}")
        return None
    if expected is None:  # readable, but whether it fits the tires is unknown
        problems.append(f"{src}: table.path: {cfg.table.path}: cannot tell whether the table was built for this "
                        f"config's tires (a tire property file above could not be read)")
        return None
    return table


def run(args: argparse.Namespace) -> int:
    from monitor.config.loader import default_config_path

    file = args.file or str(default_config_path())
    problems, summary = check(file)
    if problems:
        for p in problems:
            print(f"stabmon check-config: error: {p}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(summary)
    return 0
