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
