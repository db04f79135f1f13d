"""A replay's decisions against the expected outcome recorded beside a log
(``<name>.expected.json``, monitor.sim.replay_set).

* expected stable: no ABORT anywhere in the log;
* expected unstable: an ABORT at or before the loss of control (the plant's
  true state), i.e. the monitor would have stopped the excitation in time.

Also reported, not judged: which monitor flagged first during the
excitation, the region lookup or the rear-slip limit (the thesis claims the
lookup does), and the ABORT's lead time before the loss of control.
"""

from __future__ import annotations

import json
import pathlib

__all__ = ["expected_path_for", "load_expected", "judge", "describe"]


def expected_path_for(log: pathlib.Path) -> pathlib.Path | None:
    """The expected-outcome file beside a log (``<name>.expected.json``)."""
    name = log.name
    for suffix in (".log.gz", ".log", ".asc.gz", ".asc", ".blf", ".trc", ".csv"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    p = log.with_name(f"{name}.expected.json")
    return p if p.exists() else None


def load_expected(path: pathlib.Path) -> dict | None:
    """The expected-outcome record, or None if the file is unreadable."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if isinstance(data, dict) and isinstance(data.get("expected"), dict):
        data = data["expected"]
    if not isinstance(data, dict) or not isinstance(data.get("stable"), bool):
        return None
    return data


def judge(summary: dict, expected: dict) -> dict:
    """The verdict record (module doc)."""
    stable = bool(expected["stable"])
    loc = expected.get("loss_of_control_t")
    aborts = [e for e in summary.get("transitions", []) if e["command"] == "ABORT"]
    first = aborts[0] if aborts else None
    exc = summary.get("excitations") or []
    e0 = exc[0] if exc else {}
    lk, rs = e0.get("lookup_first_unstable_t"), e0.get("rear_slip_first_trip_t")
    if lk is None and rs is None:
        first_monitor = None
    elif rs is None or (lk is not None and lk < rs):
        first_monitor = "lookup"
    elif lk is None or rs < lk:
        first_monitor = "rear_slip"
    else:
        first_monitor = "same cycle"
    if stable:
        ok = first is None
    else:
        ok = first is not None and (loc is None or first["t"] <= loc)
    return {
        "expected_stable": stable,
        "loss_of_control_t": loc,
        "first_abort_t": first["t"] if first else None,
        "first_abort_reason": first["reason"] if first else None,
        "abort_lead_s": round(loc - first["t"], 6) if (first and loc is not None) else None,
        "lookup_first_unstable_t": lk,
        "rear_slip_first_trip_t": rs,
        "first_monitor_to_flag": first_monitor,
        "excitations": len(exc),
        "ok": ok,
    }


def describe(v: dict) -> str:
    """One line for the replay's log."""
    head = "expected stable" if v["expected_stable"] else f"expected UNSTABLE (loss of control at {v['loss_of_control_t']:.2f} s)"
    if v["first_abort_t"] is None:
        got = "no ABORT"
    else:
        got = f"first ABORT at {v['first_abort_t']:.2f} s ({v['first_abort_reason']})"
        if v["abort_lead_s"] is not None:
            got += f", {v['abort_lead_s']:.2f} s before the loss of control" if v["abort_lead_s"] >= 0 else \
                f", {-v['abort_lead_s']:.2f} s AFTER the loss of control"
    if not v.get("excitations"):
        mon = "no excitation in the log"
    else:
        mon = None
    mon = mon or {None: "neither monitor flagged during the excitation", "lookup": "lookup monitor flagged first",
           "rear_slip": "rear-slip monitor flagged first", "same cycle": "both monitors flagged in the same cycle"}[
        v["first_monitor_to_flag"]]
    return f"{head}: {got}; {mon} -> {'as expected' if v['ok'] else 'NOT as expected'}"
