"""What a replay found: the state transitions and, per excitation in the log,
when the monitor aborted and when each monitor first flagged instability
(``summary.json``). Pure functions over per-cycle arrays.

All times are seconds since the log's first frame. An excitation is a run
of cycles in which the excitation was applied: the mapped
``excitation_active`` signal, or where it is not mapped or never received,
the ``excitation_request``. In a recording
the excitation happened whatever the monitor said; the commands are what
the monitor would have sent.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["transitions", "excitations", "first_time", "add_runs", "merged_windows", "window_entry"]

#: runs of applied excitation closer than this [s] (a dropped frame) count as one excitation
MIN_GAP_S = 0.05


def _r(x: float) -> float:
    return round(float(x), 6)


def transitions(t: np.ndarray, command: Sequence[str] | np.ndarray, state: Sequence[str] | np.ndarray,
                reason: Sequence[str], previous: tuple[str, str] | None = None) -> list[dict]:
    """``{t, command, state, reason}`` at the first cycle and at every cycle
    where the state or the command changes. ``previous``: (command, state)
    of the cycle before ``t[0]`` when these are a later part of the rows
    (its first cycle then counts only if it changes them)."""
    n = len(t)
    if n == 0:
        return []
    cmd = np.asarray(command, dtype=object)
    st = np.asarray(state, dtype=object)
    change = np.ones(n, dtype=bool)
    change[1:] = (cmd[1:] != cmd[:-1]) | (st[1:] != st[:-1])
    if previous is not None:
        change[0] = cmd[0] != previous[0] or st[0] != previous[1]
    return [{"t": _r(t[i]), "command": cmd[i], "state": st[i], "reason": reason[i]} for i in np.flatnonzero(change).tolist()]


def first_time(t: np.ndarray, flag: np.ndarray, lo: float, hi: float) -> float | None:
    """First time in [lo, hi] where ``flag`` is true, or None."""
    sel = np.flatnonzero(flag & (t >= lo) & (t <= hi))
    return _r(t[sel[0]]) if sel.size else None


Run = tuple[int, int, float, float]  #: (first, last) cycle index of a run of applied excitation, and their times [s]


def add_runs(runs: list[Run], active: np.ndarray, t: np.ndarray, offset: int = 0) -> list[Run]:
    """``runs`` with the runs of True in ``active`` (cycles ``offset`` on,
    times ``t``) appended; a run that continues the last one (its first
    cycle right after that one's last) extends it."""
    a = np.asarray(active, dtype=bool)
    if not a.any():
        return runs
    d = np.diff(np.concatenate(([0], a.view(np.int8), [0])))
    for i, j in zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist()):
        if runs and i == 0 and runs[-1][1] == offset - 1:
            runs[-1] = (runs[-1][0], offset + j, runs[-1][2], float(t[j]))
        else:
            runs.append((offset + i, offset + j, float(t[i]), float(t[j])))
    return runs


def merged_windows(runs: list[Run], min_gap_s: float = MIN_GAP_S) -> list[Run]:
    """The excitations: ``runs`` with those less than ``min_gap_s`` apart joined."""
    out: list[Run] = []
    for run in runs:
        if out and run[2] - out[-1][3] < min_gap_s:
            out[-1] = (out[-1][0], run[1], out[-1][2], run[3])
        else:
            out.append(run)
    return out


def window_entry(t: np.ndarray, is_abort: np.ndarray, reason: Sequence[str], lookup_unstable: np.ndarray,
                 rear_slip_trip: np.ndarray) -> dict:
    """The summary entry of one excitation from its cycles' rows (first to
    last, :func:`merged_windows`): ``{t_start, t_end, first_abort_t,
    first_abort_reason, lookup_first_unstable_t, rear_slip_first_trip_t}``."""
    ab = np.flatnonzero(is_abort)
    first_abort = int(ab[0]) if ab.size else None
    lk = np.flatnonzero(lookup_unstable)
    rs = np.flatnonzero(rear_slip_trip)
    return {
        "t_start": _r(t[0]),
        "t_end": _r(t[-1]),
        "first_abort_t": _r(t[first_abort]) if first_abort is not None else None,
        "first_abort_reason": reason[first_abort] if first_abort is not None else None,
        "lookup_first_unstable_t": _r(t[lk[0]]) if lk.size else None,
        "rear_slip_first_trip_t": _r(t[rs[0]]) if rs.size else None,
    }


def excitations(
    t: np.ndarray,
    active: np.ndarray,
    is_abort: np.ndarray,
    reason: Sequence[str],
    lookup_unstable: np.ndarray,
    rear_slip_trip: np.ndarray,
    min_gap_s: float = MIN_GAP_S,
) -> list[dict]:
    """One entry per excitation (:func:`window_entry`) over whole arrays.

    ``t_end`` is the last cycle the excitation was applied. Runs separated
    by less than ``min_gap_s`` (a dropped frame) count as one excitation.
    The first ABORT, and the monitors' first flags, are searched from
    ``t_start`` to ``t_end`` (the cycle times increase: the cycles between
    the first and the last applied one)."""
    return [window_entry(t[a:b + 1], is_abort[a:b + 1], reason[a:b + 1], lookup_unstable[a:b + 1],
                         rear_slip_trip[a:b + 1])
            for a, b, _, _ in merged_windows(add_runs([], active, t), min_gap_s)]
