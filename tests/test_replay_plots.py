"""Replay figures: the min/max envelope keeps every extreme of a long
signal, step signals keep every change."""

from __future__ import annotations

import numpy as np

from monitor.replay.plots import _changes, _envelope


def test_envelope_keeps_spikes_and_the_order_of_time():
    t = np.arange(100_000) * 0.01
    y = np.sin(t)
    y[12_345] = 50.0  # a one-sample spike
    y[70_000] = -40.0
    y[80_000:80_010] = np.nan
    tt, yy = _envelope(t, y, max_points=2000)
    assert len(tt) <= 2100
    assert np.all(np.diff(tt) >= 0)
    assert np.nanmax(yy) == 50.0 and np.nanmin(yy) == -40.0
    assert tt[np.nanargmax(yy)] == t[12_345]
    short_t, short_y = _envelope(t[:100], y[:100], max_points=2000)
    assert np.array_equal(short_t, t[:100]) and np.array_equal(short_y, y[:100])


def test_step_changes_only():
    t = np.arange(10.0)
    y = np.array([0, 0, 1, 1, 1, 2, 2, np.nan, np.nan, 0], dtype=float)
    tt, yy = _changes(t, y)
    assert list(tt) == [0, 2, 5, 7, 9]
    assert np.array_equal(yy, [0, 1, 2, np.nan, 0], equal_nan=True)


def _table(n: int):
    from monitor.replay.engine import CycleTable

    rng = np.random.default_rng(3)
    t = np.arange(n) * 0.01
    y = np.sin(t) + 0.1 * rng.standard_normal(n)
    y[rng.integers(0, n, 50)] = np.nan
    flag = (np.sin(t / 7.0) > 0.3).astype(float)
    flag[n // 3 : n // 3 + 40] = np.nan
    cmd = np.where(flag == 1.0, "ACTIVATE", "INHIBIT")
    rows = list(zip(t.tolist(), y.tolist(), flag.tolist(), cmd.tolist()))
    return CycleTable(("t", "y", "flag", "command"), rows), t, y, flag


def test_figures_read_in_parts_draw_what_the_whole_columns_give(monkeypatch):
    """The figures read the table in parts of _CHUNK_ROWS rows (memory flat in
    the log's length): the envelope, the change points, the per-bucket ranges
    and the searches are those of the whole columns."""
    from monitor.replay import plots

    n = 50_007  # not a multiple of the bucket or the part
    table, t, y, flag = _table(n)
    whole = plots._Columns(table)
    monkeypatch.setattr(plots, "_CHUNK_ROWS", 1000)
    parts = plots._Columns(table)
    assert parts.step < n and parts.step % parts.k == 0 and whole.step >= n
    for got in (parts.line("y"), whole.line("y")):
        want = _envelope(t, y)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    for got in (parts.steps("flag"), whole.steps("flag")):
        want = _changes(t, flag)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    levels = parts.steps(lambda c: (c.text("command") == "ACTIVATE").astype(float))
    assert np.array_equal(levels[1], _changes(t, np.nan_to_num(flag) == 1.0)[1].astype(float))
    tb, lo = parts.ranges("y", np.fmin)
    _, hi = parts.ranges("y", np.fmax)
    k = parts.k
    assert np.array_equal(tb[0:2], [t[0], t[k - 1]])
    assert lo[0] == np.nanmin(y[:k]) and hi[0] == np.nanmax(y[:k])
    assert np.nanmin(lo) == np.nanmin(y) and np.nanmax(hi) == np.nanmax(y)
    for x in (-1.0, 0.0, 123.455, 123.45, t[-1], 1e9):
        for side in ("left", "right"):
            assert parts.index(x, side) == int(np.searchsorted(t, x, side=side))
    assert parts.nanargmin("y", 10_000, 30_000) == 10_000 + int(np.nanargmin(y[10_000:30_000]))
    assert parts.at("y", 4321) == y[4321]
    np.testing.assert_array_equal(parts.window("y", 100, 2100), y[100:2100])
    monkeypatch.setattr(plots, "_MAX_TRACK", 7000)
    stride = -(-(n - 5) // plots._MAX_TRACK)
    assert stride > 1
    np.testing.assert_array_equal(parts.window("y", 5, n), y[5:n:stride])
    assert parts.nanmax("y") == np.nanmax(y) and parts.any_finite("y")
