"""``stabmon validate``: the decision layer judged on the validation set
(monitor.sim.validation_set), per monitor and for the fused decision.

Every log goes through the replay (monitor.replay.engine.replay_log: the
daemon's decoder, pipeline and cycle rule); the figures come from its
per-cycle table and the plant's truth beside the log. Definitions (times in
seconds since the log's first frame):

* loss of control: the plant's own criterion (``stable`` false); a run is
  *harmless* when its open-loop run stays stable with no rear wheel lock;
* fused ABORT: the first cycle with command ABORT from the excitation
  request on; lead = loss-of-control time - ABORT time (a loss is *preceded*
  when the lead is >= 0);
* a monitor's flag, per cycle, from the cycle table: region lookup
  ``lookup_stable`` 0 (state outside the region) or ``lookup_in_table`` 0
  (no region for the inputs), also each on its own; rear-slip limit
  ``rear_slip_tripped``; rear wheel lock ``rear_locked``; unpermitted
  excitation ``unpermitted``; and each abort condition named in
  ``abort_conditions`` (every condition that held in the cycle); a
  monitor's time is its first flag while the bus shows the excitation
  applied (open loop: what it alone would have aborted on);
* open loop: losses preceded by the fused ABORT (and by each monitor's
  flag), the median and minimum lead, and false ABORTs: runs that stay
  stable without rear lock, whose excitation the monitor had permitted
  (ACTIVATE before the bus showed it applied), with an ABORT anywhere; a
  harmless excitation the monitor had refused gets ABORT open loop by design
  (it runs without ACTIVATE) and is counted apart, its refusal counts
  against the harmless figure below; a monitor's false flags: its flags
  on harmless runs while the excitation is applied;
* closed loop: losses of control that happened, open-loop losses avoided
  because the excitation was refused (never applied) or aborted (ramped off
  on the monitor's command), with the reasons; harmless excitations
  permitted (applied) and completed (applied and ACTIVATE held to the
  planned end), with the reasons of those refused or aborted.

Criteria (exit code 1 when one fails): every open-loop loss preceded by
ABORT with a median lead of at least :data:`MIN_MEDIAN_LEAD_S`; no ABORT on
a stable open-loop run without rear lock; no loss of control in closed
loop; harmless excitations permitted and completed at least
:data:`MIN_HARMLESS_COMPLETED`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import pathlib
import shutil
import statistics
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from monitor.errors import StabmonError

log = logging.getLogger("stabmon.validate")

__all__ = ["score_run", "aggregate", "criteria", "format_report", "validate_cases", "validate_folder",
           "MONITORS", "MIN_MEDIAN_LEAD_S", "MIN_HARMLESS_COMPLETED"]

MIN_MEDIAN_LEAD_S = 0.3
MIN_HARMLESS_COMPLETED = 0.9
#: a completed excitation lasts its planned duration, to within this [s] (a control period and a half)
DURATION_TOLERANCE_S = 0.015

#: the monitors read from the cycle table's columns: name -> (label, flag function of the table)
MONITORS: dict[str, str] = {
    "lookup": "region lookup (either below)",
    "lookup_outside": "  state outside the region",
    "lookup_no_region": "  no region (inputs off the table)",
    "rear_slip": "rear-slip limit",
    "rear_lock": "rear wheel lock",
    "unpermitted": "unpermitted excitation",
}


def _flag(table, name: str, value: float = 1.0) -> np.ndarray:
    return table.numeric(name) == value


def monitor_flags(table) -> dict[str, np.ndarray]:
    """Per-cycle flags of each monitor (module doc); the abort conditions of
    ``abort_conditions`` as ``condition:<name>``."""
    cols = table.columns
    in_table = table.numeric("lookup_in_table")
    outside = (table.numeric("lookup_stable") == 0) & (in_table == 1)
    flags = {
        "lookup": outside | (in_table == 0),
        "lookup_outside": outside,
        "lookup_no_region": in_table == 0,
        "rear_slip": _flag(table, "rear_slip_tripped"),
        "rear_lock": _flag(table, "rear_locked"),
    }
    if "unpermitted" in cols:
        flags["unpermitted"] = _flag(table, "unpermitted")
    if "abort_conditions" in cols:
        cells = table.strings("abort_conditions")
        held = [set(c.lower().split("|")) if isinstance(c, str) else set() for c in cells]
        for n in sorted(set().union(*held) - {""}):
            flags[f"condition:{n}"] = np.array([n in c for c in held], dtype=bool)
    return flags


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    i = np.flatnonzero(mask)
    return round(float(t[i[0]]), 6) if i.size else None


def _applied(table, summary: dict) -> np.ndarray:
    """Cycles in which the bus shows the excitation applied: the pipeline's
    ``excitation_applied`` where it has it, else the excitation runs of the
    replay summary (excitation_active)."""
    t = table.numeric("t")
    if "excitation_applied" in table.columns:
        return _flag(table, "excitation_applied")
    mask = np.zeros(len(t), dtype=bool)
    for e in summary.get("excitations") or []:
        mask |= (t >= e["t_start"] - 1e-9) & (t <= e["t_end"] + 1e-9)
    return mask


def score_run(expected: dict, summary: dict, table) -> dict:
    """The figures of one replayed run (module doc) from its cycle table,
    its replay summary and its expected outcome."""
    t = table.numeric("t")
    cmd = table.strings("command")
    reason = np.array([str(r).lower() for r in table.column("reason")], dtype=object)
    exc = expected.get("excitation") or {}
    t_req = exc.get("t_request")
    loc = expected.get("loss_of_control_t")
    after_req = t >= (t_req if t_req is not None else math.inf) - 1e-6
    is_abort = cmd == "ABORT"
    i_abort = np.flatnonzero(is_abort & after_req)
    abort_t = round(float(t[i_abort[0]]), 6) if i_abort.size else None
    flags = monitor_flags(table)
    conditions_at_abort: list[str] = []
    if i_abort.size:
        k = int(i_abort[0])
        conditions_at_abort = sorted(n.split(":", 1)[1] for n, f in flags.items() if n.startswith("condition:") and f[k])
    applied = _applied(table, summary)
    rec: dict[str, Any] = {
        "name": expected.get("name"),
        "case": expected.get("case"),
        "loop": expected.get("loop"),
        "manoeuvre": expected.get("manoeuvre"),
        "mu": expected.get("mu"),
        "friction_estimate": expected.get("friction_estimate"),
        "speed_kmh": expected.get("speed_kmh"),
        "torque_nm": exc.get("torque_nm"),
        "bias": exc.get("bias"),
        "stable": bool(expected["stable"]),
        "loss_of_control_t": loc,
        "rear_lock": bool(expected.get("rear_lock")),
        "rear_lock_t": expected.get("rear_lock_t"),
        "t_request": t_req,
        "t_apply": exc.get("t_apply"),
        "t_abort": exc.get("t_abort"),
        "t_end": exc.get("t_end"),
        "planned_duration_s": exc.get("planned_duration_s"),
        "abort_t": abort_t,
        "abort_reason": str(reason[i_abort[0]]) if i_abort.size else None,
        "abort_conditions": conditions_at_abort,
        "any_abort_t": _first(t, is_abort),
        "lead_s": round(loc - abort_t, 6) if (loc is not None and abort_t is not None) else None,
        "activate_t": _first(t, (cmd == "ACTIVATE") & after_req),
        "applied_bus_t": _first(t, applied),
        "monitor_t": {name: _first(t, f & applied) for name, f in flags.items()},
        "monitor_request_t": {},
        "refusal_reasons": {},
    }
    # permitted: ACTIVATE came before the bus showed the excitation applied
    rec["permitted"] = rec["activate_t"] is not None and (rec["applied_bus_t"] is None
                                                          or rec["activate_t"] < rec["applied_bus_t"])
    end = exc.get("t_end")
    if t_req is not None:
        # while requesting, before the excitation is applied: what kept it from starting
        t_apply = exc.get("t_apply")
        stop = t_apply if t_apply is not None else (end if end is not None else math.inf)
        wait = after_req & (t < stop - 1e-9)
        rec["monitor_request_t"] = {name: _first(t, f & wait) for name, f in flags.items()}
        refused = wait & (cmd != "ACTIVATE")
        seen = Counter(reason[refused].tolist())
        if len(seen) > 1:
            seen.pop("none", None)  # the cycles before the request reached the monitor
        rec["refusal_reasons"] = dict(seen.most_common())
    if rec["loop"] == "closed":
        rec["applied"] = rec["t_apply"] is not None
        dur = rec["planned_duration_s"]
        rec["completed"] = bool(rec["applied"] and rec["t_abort"] is None and end is not None and dur is not None
                                and end - rec["t_apply"] >= dur - DURATION_TOLERANCE_S)
    return rec


def _median(x: list[float]) -> float | None:
    return round(statistics.median(x), 4) if x else None


def _loss_stats(losses: list[dict], time_of: Callable[[dict], float | None]) -> dict:
    leads, missed, late = [], [], []
    for r in losses:
        ta = time_of(r)
        if ta is None:
            missed.append(r["case"])
            continue
        lead = r["loss_of_control_t"] - ta
        leads.append(lead)
        if lead < 0:
            late.append(r["case"])
    preceded = [x for x in leads if x >= 0]
    return {"losses": len(losses), "preceded": len(preceded), "median_lead_s": _median(leads),
            "min_lead_s": round(min(leads), 4) if leads else None, "missed": missed, "late": late}


def aggregate(records: Iterable[dict]) -> dict:
    """The set's figures from the per-run records (module doc)."""
    records = list(records)
    by_case: dict[str, dict[str, dict]] = {}
    for r in records:
        by_case.setdefault(r["case"], {})[r["loop"]] = r
    pairs = {c: v for c, v in by_case.items() if "open" in v and "closed" in v}
    opened = [v["open"] for v in pairs.values()]
    losses = [r for r in opened if not r["stable"]]
    harmless = [r for r in opened if r["stable"] and not r["rear_lock"]]
    order = list(MONITORS)
    names = sorted({n for r in records for n in r["monitor_t"]},
                   key=lambda n: (n.startswith("condition:"), order.index(n) if n in order else len(order), n))

    fused = _loss_stats(losses, lambda r: r["abort_t"])
    fused["false_aborts"] = sorted(r["case"] for r in harmless if r["permitted"] and r["any_abort_t"] is not None)
    fused["unpermitted_harmless_aborts"] = sorted(r["case"] for r in harmless
                                                  if not r["permitted"] and r["any_abort_t"] is not None)
    per_monitor = {}
    for n in names:
        s = _loss_stats(losses, lambda r: r["monitor_t"].get(n))  # noqa: B023 - called at once
        s["false_flags"] = sum(r["monitor_t"].get(n) is not None for r in harmless)
        per_monitor[n] = s
    # which monitor flagged first among the thesis monitors, per open-loop loss
    first_counts: Counter = Counter()
    for r in losses:
        times = {n: r["monitor_t"].get(n) for n in ("lookup", "rear_slip", "rear_lock")}
        times = {n: x for n, x in times.items() if x is not None}
        if times:
            t0 = min(times.values())
            first_counts["+".join(sorted(n for n, x in times.items() if x == t0))] += 1
        else:
            first_counts["none"] += 1

    closed_losses = sorted(v["closed"]["case"] for v in pairs.values() if not v["closed"]["stable"])
    avoided: dict[str, list[Any]] = {"refused": [], "aborted": [], "completed": [], "other": []}
    refused_by: Counter = Counter()
    aborted_by: Counter = Counter()
    aborted_conditions: Counter = Counter()
    for c, v in sorted(pairs.items()):
        o, cl = v["open"], v["closed"]
        if o["stable"] or not cl["stable"]:
            continue
        if not cl["applied"]:
            avoided["refused"].append(c)
            refused_by.update(cl["refusal_reasons"].keys())
        elif cl["t_abort"] is not None:
            avoided["aborted"].append(c)
            aborted_by[cl["abort_reason"] or "none"] += 1
            aborted_conditions.update(cl["abort_conditions"])
        elif cl["completed"]:
            avoided["completed"].append(c)
        else:
            avoided["other"].append(c)

    h_pairs = [pairs[r["case"]] for r in harmless]
    h_closed = [v["closed"] for v in h_pairs]
    h_refused = [r for r in h_closed if not r["applied"]]
    h_aborted = [r for r in h_closed if r["applied"] and r["t_abort"] is not None]
    completed = sum(r["completed"] for r in h_closed)
    h_monitor = {}
    for n in names:  # open loop: harmless runs each monitor would have refused or aborted
        h_monitor[n] = {
            "at_request": sum(v["open"]["monitor_request_t"].get(n) is not None for v in h_pairs),
            "while_applied": sum(v["open"]["monitor_t"].get(n) is not None for v in h_pairs),
        }
    closed_aborts_harmless = sorted(r["case"] for r in h_closed if r["any_abort_t"] is not None)
    # an ABORT after the excitation ran to its planned end (the controller had stopped already)
    after_end = sorted(r["case"] for r in h_closed if r["completed"] and r["any_abort_t"] is not None
                       and r["t_end"] is not None and r["any_abort_t"] >= r["t_end"] - 1e-6)
    return {
        "cases": len(pairs),
        "open_loop": {
            "runs": len(opened), "losses": len(losses), "stable_with_rear_lock": sum(r["stable"] and r["rear_lock"]
                                                                                   for r in opened),
            "harmless": len(harmless), "fused": fused, "monitors": per_monitor, "first_to_flag": dict(first_counts),
        },
        "closed_loop": {
            "runs": len(pairs), "losses": len(closed_losses), "loss_cases": closed_losses,
            "open_loop_losses_avoided": {k: len(v) for k, v in avoided.items()},
            "avoided_cases": avoided,
            "refusals_by_reason": dict(refused_by.most_common()),
            "aborts_by_reason": dict(aborted_by.most_common()),
            "abort_conditions": dict(aborted_conditions.most_common()),
        },
        "harmless": {
            "runs": len(harmless), "permitted": len(harmless) - len(h_refused), "completed": completed,
            "completed_fraction": completed / len(harmless) if harmless else None,
            "refused_by_reason": dict(Counter(next(iter(r["refusal_reasons"]), "none") for r in h_refused)
                                      .most_common()),
            "aborted_by_reason": dict(Counter(r["abort_reason"] or "none" for r in h_aborted).most_common()),
            "refused_cases": sorted(r["case"] for r in h_refused),
            "aborted_cases": sorted(r["case"] for r in h_aborted),
            "closed_loop_aborts": closed_aborts_harmless,
            "closed_loop_aborts_after_end": after_end,
            "monitors_open_loop": h_monitor,
        },
    }


def criteria(report: dict) -> list[dict]:
    """The validation's acceptance criteria on an aggregate: name, value, limit, ok."""
    f = report["open_loop"]["fused"]
    h = report["harmless"]
    med = f["median_lead_s"]
    frac = h["completed_fraction"]
    return [
        {"name": "open loop: losses of control preceded by ABORT", "value": f"{f['preceded']} of {f['losses']}",
         "limit": "all", "ok": f["preceded"] == f["losses"]},
        {"name": "open loop: median ABORT lead [s]", "value": med, "limit": f">= {MIN_MEDIAN_LEAD_S}",
         "ok": f["losses"] == 0 or (med is not None and med >= MIN_MEDIAN_LEAD_S)},
        {"name": "open loop: ABORTs on permitted stable runs without rear lock", "value": len(f["false_aborts"]),
         "limit": "0", "ok": not f["false_aborts"]},
        {"name": "closed loop: losses of control", "value": report["closed_loop"]["losses"], "limit": "0",
         "ok": report["closed_loop"]["losses"] == 0},
        {"name": "harmless excitations permitted and completed", "value": frac,
         "limit": f">= {MIN_HARMLESS_COMPLETED}", "ok": frac is None or frac >= MIN_HARMLESS_COMPLETED},
    ]


def _fmt(x, unit: str = "") -> str:
    return "-" if x is None else f"{x:.2f}{unit}" if isinstance(x, float) else f"{x}{unit}"


def format_report(report: dict) -> str:
    """The printed table of a report (aggregate + criteria)."""
    o, c, h = report["open_loop"], report["closed_loop"], report["harmless"]
    lines = [f"validation set: {report['cases']} cases, each open loop and closed loop",
             f"open loop: {o['losses']} losses of control, {o['stable_with_rear_lock']} stable with rear wheel lock, "
             f"{o['harmless']} harmless (stable, no rear lock)", ""]
    head = (f"{'monitor':34s} {'losses flagged':>15s} {'late':>5s} {'median lead':>12s} {'min lead':>9s}   "
            "harmless flagged: requested / applied")
    lines += ["open loop, first flag while the excitation is applied (fused: the first ABORT)", head, "-" * len(head)]
    hm = h["monitors_open_loop"]

    def row(label: str, s: dict, at_request, applied) -> str:
        return (f"{label:34s} {s['preceded']:>6d} of {s['losses']:<6d} {len(s['late']):>5d} "
                f"{_fmt(s['median_lead_s'], ' s'):>12s} {_fmt(s['min_lead_s'], ' s'):>9s}   "
                f"{str(at_request):>26s} / {applied}")

    conditions = [n for n in o["monitors"] if n.startswith("condition:")]
    for n, s in o["monitors"].items():
        if n not in conditions:
            lines.append(row(MONITORS.get(n, n), s, hm[n]["at_request"], hm[n]["while_applied"]))
    if conditions:
        lines.append("abort conditions that held (abort_conditions):")
        for n in conditions:
            lines.append(row("  " + n.split(":", 1)[1], o["monitors"][n], hm[n]["at_request"], hm[n]["while_applied"]))
    f = o["fused"]
    lines.append(row("FUSED DECISION (ABORT)", f, "-", f"{len(f['false_aborts'])} after ACTIVATE, "
                                                       f"{len(f['unpermitted_harmless_aborts'])} refused, ran anyway"))
    lines.append("first thesis monitor to flag per loss: "
                 + ", ".join(f"{k} {v}" for k, v in sorted(o["first_to_flag"].items())))
    av = c["open_loop_losses_avoided"]
    lines += ["", "closed loop (the controller obeys the monitor)",
              f"losses of control: {c['losses']}" + (f" ({', '.join(c['loss_cases'][:8])})" if c["loss_cases"] else ""),
              f"open-loop losses avoided: {av['refused']} refused, {av['aborted']} aborted, "
              f"{av['completed']} applied to the end and still stable, {av['other']} other",
              "  refused, reasons seen while requesting: " + _counts(c["refusals_by_reason"]),
              "  aborted, first ABORT reason: " + _counts(c["aborts_by_reason"]),
              "  aborted, conditions at the first ABORT: " + _counts(c["abort_conditions"]),
              "", f"harmless excitations: {h['runs']}, permitted {h['permitted']}, completed {h['completed']} "
              f"({_pct(h['completed_fraction'])})",
              "  refused (first reason): " + _counts(h["refused_by_reason"]),
              "  aborted: " + _counts(h["aborted_by_reason"]),
              f"  closed loop, runs with an ABORT: {len(h['closed_loop_aborts'])}, of them after the completed "
              f"excitation's end: {len(h['closed_loop_aborts_after_end'])}",
              "", "criteria"]
    for k in report.get("criteria", []):
        lines.append(f"  [{'ok' if k['ok'] else 'FAIL'}] {k['name']}: {_fmt(k['value'])} (needs {k['limit']})")
    return "\n".join(lines)


def _counts(c: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in c.items()) or "-"


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


# --------------------------------------------------------------------- running
#: (make_core, replay kwargs, folder, keep) of the validation that forks workers
_JOB: tuple | None = None


def _replay_and_score(log_path: pathlib.Path, expected: dict, make_core, replay_kwargs: dict) -> dict:
    from monitor.replay.engine import replay_log

    res = replay_log(log_path, make_core(), out_dir=None, plots=False, expected=expected, **replay_kwargs)
    if res.problems:
        raise StabmonError(f"{log_path}: {res.problems[0]}")
    return score_run(expected, res.summary, res.table)


def _case_job(case) -> list[dict]:
    """Worker: simulate one case both ways, replay and score both logs."""
    from monitor.sim.validation_set import run_case

    assert _JOB is not None  # set by the pool's initializer
    make_core, kw, folder, keep = _JOB
    made = run_case(case, folder, make_core, period_s=kw["period_s"], fallback_delay_s=kw["fallback_delay_s"])
    out = []
    for loop, (path, exp) in made.items():
        out.append(_replay_and_score(path, exp, make_core, kw))
        if not keep:
            path.unlink(missing_ok=True)
            path.with_name(f"{case.name}.{loop}.expected.json").unlink(missing_ok=True)
    return out


def _file_job(item) -> list[dict]:
    """Worker: replay and score one log of a stored set."""
    path, expected = item
    assert _JOB is not None  # set by the pool's initializer
    make_core, kw, _, _ = _JOB
    return [_replay_and_score(path, expected, make_core, kw)]


def _run_all(items: list, job: Callable, jobs: int, progress: Callable[[int, int], None] | None) -> list[dict]:
    """``job`` over ``items`` (one list of records each), in forked worker
    processes when ``jobs`` > 1 (POSIX, and only where no other thread runs:
    a fork copies no thread), else in this process; records in item order."""
    records: list[dict] = []
    n_workers = min(int(jobs), len(items))
    if n_workers > 1 and (not hasattr(os, "fork") or threading.active_count() != 1):
        n_workers = 1
    if n_workers <= 1:
        for i, it in enumerate(items):
            records.extend(job(it))
            if progress:
                progress(i + 1, len(items))
        return records
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    try:  # the executor forks its workers before it starts its own thread
        with ProcessPoolExecutor(n_workers, mp_context=multiprocessing.get_context("fork")) as pool:
            for i, recs in enumerate(pool.map(job, items)):
                records.extend(recs)
                if progress:
                    progress(i + 1, len(items))
    except BrokenProcessPool as exc:
        raise StabmonError(f"a validation worker process ended abruptly (killed, or out of memory?): {exc}; "
                           f"--jobs 1 runs everything in this process") from None
    return records


def _report(items: list, job: Callable, job_state: tuple, jobs: int, progress: Callable[[int, int], None] | None,
            settings: dict | None) -> dict:
    """Run ``job`` over ``items`` with ``_JOB`` = ``job_state`` (what the
    forked workers inherit), then aggregate and judge the records."""
    global _JOB
    _JOB = job_state
    try:
        records = _run_all(items, job, jobs, progress)
    finally:
        _JOB = None
    records = sorted(records, key=lambda r: (r["case"], r["loop"]))
    settings = dict(settings or {})
    report = {"settings": settings, **aggregate(records)}
    report["criteria"] = criteria(report)
    report["ok"] = all(k["ok"] for k in report["criteria"])
    report["runs"] = records
    return report


def validate_cases(cases: list, make_core: Callable[[], Any], *, period_s: float, fallback_delay_s: float | None,
                   jobs: int = 1, logs_dir: pathlib.Path | None = None, settings: dict | None = None,
                   progress: Callable[[int, int], None] | None = None) -> dict:
    """Simulate, replay and score ``cases`` (monitor.sim.validation_set);
    the logs go to ``logs_dir`` (kept) or a temporary folder (removed).
    Returns the report (aggregate, criteria, ``ok``, per-run records)."""
    keep = logs_dir is not None
    folder = pathlib.Path(logs_dir) if logs_dir is not None else pathlib.Path(tempfile.mkdtemp(prefix="stabmon-validate-"))
    kw = {"period_s": period_s, "fallback_delay_s": fallback_delay_s}
    try:
        return _report(list(cases), _case_job, (make_core, kw, folder, keep), jobs, progress, settings)
    finally:
        if not keep:
            shutil.rmtree(folder, ignore_errors=True)


def validate_folder(folder: pathlib.Path, make_core: Callable[[], Any], *, period_s: float,
                    fallback_delay_s: float | None, jobs: int = 1, settings: dict | None = None,
                    progress: Callable[[int, int], None] | None = None) -> dict:
    """Replay and score a stored set: every ``*.open.log.gz`` /
    ``*.closed.log.gz`` in ``folder`` with its ``.expected.json``."""
    from monitor.replay.verdict import expected_path_for, load_expected

    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise StabmonError(f"{folder}: not a folder (expected a validation set written with --keep-logs)")
    items = []
    for p in sorted(folder.glob("*.log.gz")):
        if not p.name.endswith((".open.log.gz", ".closed.log.gz")):
            continue
        e = expected_path_for(p)
        exp = load_expected(e) if e is not None else None
        if exp is None or exp.get("loop") not in ("open", "closed") or not exp.get("case"):
            raise StabmonError(f"{p}: no readable validation expected-outcome file beside it "
                               f"(expected {p.name[:-len('.log.gz')]}.expected.json with 'case', 'loop', 'stable')")
        items.append((p, exp))
    if not items:
        raise StabmonError(f"{folder}: no validation logs (*.open.log.gz, *.closed.log.gz)")
    kw = {"period_s": period_s, "fallback_delay_s": fallback_delay_s}
    return _report(items, _file_job, (make_core, kw, folder, True), jobs, progress, settings)


def write_report(report: dict, path: pathlib.Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def progress_logger(t0: float | None = None) -> Callable[[int, int], None]:
    """A progress callback logging every tenth of the set with an ETA."""
    start = time.monotonic() if t0 is None else t0
    step = {"next": 0}

    def cb(done: int, total: int) -> None:
        if done < step["next"] and done != total:
            return
        step["next"] = done + max(1, total // 10)
        el = time.monotonic() - start
        eta = el / done * (total - done) if done else math.nan
        log.info("validate: %d of %d done, %.0f s, about %.0f s to go", done, total, el, eta)

    return cb
