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

__all__ = ["transitions", "excitations", "first_time"]


def _r(x: float) -> float:
    return round(float(x), 6)


def transitions(t: np.ndarray, command: Sequence[str] | np.ndarray, state: Sequence[str] | np.ndarray,
                reason: Sequence[str]) -> list[dict]:
    """``{t, command, state, reason}`` at the first cycle and at every cycle
    where the state or the command changes."""
    n = len(t)
    if n == 0:
        return []
    cmd = np.asarray(command, dtype=object)
    st = np.asarray(state, dtype=object)
    change = np.ones(n, dtype=bool)
    change[1:] = (cmd[1:] != cmd[:-1]) | (st[1:] != st[:-1])
    return [{"t": _r(t[i]), "command": cmd[i], "state": st[i], "reason": reason[i]} for i in np.flatnonzero(change).tolist()]


def first_time(t: np.ndarray, flag: np.ndarray, lo: float, hi: float) -> float | None:
    """First time in [lo, hi] where ``flag`` is true, or None."""
    sel = np.flatnonzero(flag & (t >= lo) & (t <= hi))
    return _r(t[sel[0]]) if sel.size else None


def _runs(active: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    a = np.asarray(active, dtype=bool)
    if not a.any():
        return []
    d = np.diff(np.concatenate(([0], a.view(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def excitations(
    t: np.ndarray,
    active: np.ndarray,
    is_abort: np.ndarray,
    reason: Sequence[str],
    lookup_unstable: np.ndarray,
    rear_slip_trip: np.ndarray,
    min_gap_s: float = 0.05,
) -> list[dict]:
    """One entry per excitation: ``{t_start, t_end, first_abort_t,
    first_abort_reason, lookup_first_unstable_t, rear_slip_first_trip_t}``.

    ``t_end`` is the last cycle the excitation was applied. Runs separated
    by less than ``min_gap_s`` (a dropped frame) count as one excitation.
    The first ABORT, and the monitors' first flags, are searched from
    ``t_start`` to ``t_end``."""
    runs = _runs(active)
    merged: list[list[int]] = []
    for a, b in runs:
        if merged and t[a] - t[merged[-1][1]] < min_gap_s:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    out = []
    for a, b in merged:
        lo, hi = t[a], t[b]
        ab = np.flatnonzero(is_abort[a : b + 1])
        first_abort = a + int(ab[0]) if ab.size else None
        out.append(
            {
                "t_start": _r(lo),
                "t_end": _r(hi),
                "first_abort_t": _r(t[first_abort]) if first_abort is not None else None,
                "first_abort_reason": reason[first_abort] if first_abort is not None else None,
                "lookup_first_unstable_t": first_time(t, lookup_unstable, lo, hi),
                "rear_slip_first_trip_t": first_time(t, rear_slip_trip, lo, hi),
            }
        )
    return out
