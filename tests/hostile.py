"""Helpers of the hostile-input tests: a recorded excitation (the replay
matrix's straight 30 km/h, mu 1.0 log, ACTIVE from about 3.9 s to 6.5 s
after its first frame) to corrupt, candump lines written by hand (so any
timestamp, NaN and inf included, reaches the reader as text), and the
replay of such a log through the full monitor with its region table."""

from __future__ import annotations

import csv
import pathlib

import can

from monitor.replay.engine import replay_log
from monitor.replay.logread import LogSource

REPLAY = pathlib.Path(__file__).resolve().parents[1] / "replay"
ACTIVE_LOG = REPLAY / "straight_30kmh_mu1.0_excitation.log.gz"
#: relative times [s] inside the log's ACTIVE window (it ACTIVATEs at about 3.91 s and ends at 6.5 s)
ACTIVE_FROM, ACTIVE_TO = 4.0, 6.4
PERIOD = 0.01


def active_frames() -> list[can.Message]:
    return list(LogSource(ACTIVE_LOG))


def candump_line(m: can.Message, stamp: str | None = None) -> str:
    """A candump -L line of ``m`` (its timestamp as ``stamp`` when given, any text)."""
    s = stamp if stamp is not None else f"{m.timestamp:.6f}"
    ident = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
    if m.is_fd or len(m.data) > 8:
        return f"({s}) can0 {ident}##0{bytes(m.data).hex().upper()}"
    return f"({s}) can0 {ident}#{bytes(m.data).hex().upper()}"


def write_lines(path: pathlib.Path, lines: list[str]) -> pathlib.Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def replay(path: pathlib.Path, core, *, compiled: bool = True, out_dir: pathlib.Path | None = None):
    return replay_log(path, core, period_s=PERIOD, out_dir=out_dir, plots=False, compiled=compiled)


def commands(res) -> list[tuple[float, str, str]]:
    """(t since the log's first frame, command, reason) per cycle (from the
    table, or from cycles.csv when the replay streamed its rows there)."""
    if res.table is not None:
        return list(zip(res.table.column("t"), res.table.column("command"), res.table.column("reason")))
    with open(res.out_dir / "cycles.csv", newline="") as f:
        return [(float(r["t"]), r["command"], r["reason"]) for r in csv.DictReader(f)]


def first_abort_after(res, t_rel: float) -> float | None:
    """Time of the first cycle at or after ``t_rel`` that is not ACTIVATE."""
    for t, c, _ in commands(res):
        if t >= t_rel - 1e-9 and c != "ACTIVATE":
            return t
    return None
