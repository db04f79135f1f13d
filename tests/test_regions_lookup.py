"""Run-time lookup: 2^k-corner intersection, clamps, symmetry, outside-grid
answers (monitor.regions.lookup) on a synthetic table."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from regions_synthetic import small_table

from monitor.regions.lookup import (
    REASON_EMPTY,
    REASON_INSIDE,
    REASON_INVALID,
    REASON_OUTSIDE,
    REASON_OUTSIDE_STATE_GRID,
    RegionLookup,
)
from monitor.regions.region import Region
from monitor.regions.table import INPUT_AXES


@pytest.fixture(scope="module")
def table():
    return small_table(seed=3)


@pytest.fixture(scope="module")
def lookup(table):
    return RegionLookup(table)


def _random_inputs(rng, table):
    out = []
    for n in INPUT_AXES:
        ax = table.axes[n]
        out.append(rng.uniform(ax[0], ax[-1]))
    return out


def test_on_grid_equals_stored_region(lookup, table):
    rng = np.random.default_rng(0)
    for _ in range(200):
        idx = tuple(rng.integers(0, s) for s in table.input_shape)
        inputs = [table.axes[n][i] for n, i in zip(INPUT_AXES, idx)]
        reg = table.region(idx)
        b, r = rng.uniform(-0.36, 0.36), rng.uniform(-1.06, 1.06)
        res = lookup.query(*inputs, b, r)
        assert res.inside == reg.contains(b, r)
        assert res.cell == tuple((i, i) for i in idx)
        if table.status[idx] == 0:
            assert res.margin == pytest.approx(reg.margin(b, r), abs=1e-3)


def test_between_grid_points_never_less_conservative_than_corners(lookup, table):
    rng = np.random.default_rng(1)
    n_inside = 0
    for _ in range(400):
        inputs = _random_inputs(rng, table)
        scale = rng.choice([0.05, 0.15, 0.3])  # near the origin most intersections are inside
        b, r = rng.uniform(-scale, scale), rng.uniform(-3 * scale, 3 * scale)
        res = lookup.query(*inputs, b, r)
        corners = list(itertools.product(*(sorted(set(c)) for c in res.cell)))
        assert len(corners) == 2 ** sum(lo != hi for lo, hi in res.cell)
        corner_inside = [table.region(c).contains(b, r) and table.status[c] == 0 for c in corners]
        if res.inside:
            n_inside += 1
            assert all(corner_inside)
            assert res.margin <= min(table.region(c).margin(b, r) for c in corners) + 1e-9
        else:
            assert not all(corner_inside)
    assert n_inside > 20  # the property was exercised


def test_negative_steering_is_the_point_reflection(lookup, table):
    rng = np.random.default_rng(2)
    for _ in range(200):
        mu, vx, steer, torque, bias = _random_inputs(rng, table)
        b, r = rng.uniform(-0.3, 0.3), rng.uniform(-0.9, 0.9)
        pos = lookup.query(mu, vx, steer, torque, bias, -b, -r)
        neg = lookup.query(mu, vx, -steer, torque, bias, b, r)
        assert neg.mirrored and not pos.mirrored
        assert (neg.inside, neg.margin, neg.cell) == (pos.inside, pos.margin, pos.cell)


def test_inputs_outside_the_grid(lookup, table):
    ax = table.axes
    base = dict(mu=0.6, vx_mps=15.0, steer_wheel_rad=0.1, torque_nm=300.0, bias_front=0.5)

    def q(**kw):
        args = {**base, **kw}
        return lookup.query(args["mu"], args["vx_mps"], args["steer_wheel_rad"], args["torque_nm"], args["bias_front"], 0.0, 0.0)

    assert q(mu=ax["mu"][0] - 0.01).reason == "no region: mu below the grid"
    assert q(vx_mps=ax["vx_mps"][0] - 0.1).reason == "no region: vx_mps below the grid"
    assert q(vx_mps=ax["vx_mps"][-1] + 0.1).reason == "no region: vx_mps above the grid"
    assert q(steer_wheel_rad=ax["steer_wheel_rad"][-1] + 0.01).reason == "no region: steer_wheel_rad above the grid"
    assert q(steer_wheel_rad=-ax["steer_wheel_rad"][-1] - 0.01).reason == "no region: steer_wheel_rad above the grid"
    assert q(torque_nm=ax["torque_nm"][-1] + 1).reason == "no region: torque_nm above the grid"
    assert q(bias_front=ax["bias_front"][-1] + 0.011).reason == "no region: bias_front above the grid"
    assert q(torque_nm=-1.0).reason == REASON_INVALID
    assert q(mu=float("nan")).reason == REASON_INVALID
    for res in (q(mu=0.1), q(torque_nm=-1.0)):
        assert not res.inside and res.margin < 0 and res.cell is None
    nan_state = lookup.query(0.6, 15.0, 0.1, 300.0, 0.5, float("nan"), 0.0)
    assert not nan_state.inside and nan_state.reason == REASON_INVALID
    far = lookup.query(0.6, 15.0, 0.1, 300.0, 0.5, np.deg2rad(25), 0.0)
    assert not far.inside and far.reason == REASON_OUTSIDE_STATE_GRID


def test_mu_above_the_grid_clamps_to_the_top_value(lookup, table):
    top = table.axes["mu"][-1]
    rng = np.random.default_rng(3)
    for _ in range(50):
        _, vx, steer, torque, bias = _random_inputs(rng, table)
        b, r = rng.uniform(-0.3, 0.3), rng.uniform(-0.9, 0.9)
        hi = lookup.query(top + 0.3, vx, steer, torque, bias, b, r)
        at = lookup.query(top, vx, steer, torque, bias, b, r)
        assert hi.clamped == ("mu",)
        assert (hi.inside, hi.margin, hi.cell) == (at.inside, at.margin, at.cell)


def test_bias_is_clamped_only_without_excitation(lookup, table):
    lo = table.axes["bias_front"][0]
    at_zero = lookup.query(0.6, 15.0, 0.1, 0.0, lo - 0.2, 0.0, 0.0)
    assert "bias_front" in at_zero.clamped and at_zero.cell is not None
    ref = lookup.query(0.6, 15.0, 0.1, 0.0, lo, 0.0, 0.0)
    assert (at_zero.inside, at_zero.margin) == (ref.inside, ref.margin)
    assert lookup.query(0.6, 15.0, 0.1, 10.0, lo - 0.2, 0.0, 0.0).cell is None


def test_empty_corner_empties_the_intersection(lookup, table):
    empty = np.argwhere(table.status == 1)[0]
    inputs = [table.axes[n][i] for n, i in zip(INPUT_AXES, empty)]
    res = lookup.query(*inputs, 0.0, 0.0)
    assert not res.inside and res.reason == REASON_EMPTY
    # a point between this corner and its neighbour also sees it
    inputs[0] = 0.5 * (table.axes["mu"][empty[0]] + table.axes["mu"][empty[0] + 1])
    assert lookup.query(*inputs, 0.0, 0.0).reason == REASON_EMPTY


@pytest.mark.parametrize("state_scaling", ["none", "mu", "mu_speed"])
def test_intersected_region_matches_queries(state_scaling):
    """The region drawn for a set of inputs answers every state as the query
    does; with a state scaling it lies on the query's own grid (the stored
    one scaled by the query's mu and speed)."""
    table = small_table(seed=3, state_scaling=state_scaling)
    lookup = RegionLookup(table)
    rng = np.random.default_rng(4)
    for _ in range(20):
        inputs = _random_inputs(rng, table)
        if rng.random() < 0.5:
            inputs[2] = -inputs[2]
        reg, res = lookup.intersected_region(*inputs)
        assert reg is not None
        kb, kr = table.state_factors(inputs[0], inputs[1])
        for b, r in zip(rng.uniform(-0.36, 0.36, 50) * kb, rng.uniform(-1.06, 1.06, 50) * kr):
            q = lookup.query(*inputs, b, r)
            assert reg.contains(b, r) == q.inside
            assert reg.margin(b, r) == pytest.approx(q.margin, abs=1e-6)
    assert lookup.intersected_region(0.1, 15.0, 0.1, 300.0, 0.5)[0] is None


def test_reasons(lookup):
    assert lookup.query(1.0, 10.0, 0.0, 0.0, 0.3, 0.0, 0.0).reason in (REASON_INSIDE, REASON_OUTSIDE)


def _reference_query(table, mu, vx, steer, torque, bias, beta, r):
    """(inside, margin, cell) of a query by plain numpy slicing of the table:
    the oracle for the compiled kernel (the module's bracketing rules)."""
    from monitor.regions.region import SD_SCALE

    if steer < 0:
        steer, beta, r = -steer, -beta, -r
    axes = [table.axes[n] for n in INPUT_AXES]
    mu = min(mu, axes[0][-1])
    if torque == 0.0 and axes[3][0] == 0.0:
        bias = min(max(bias, axes[4][0]), axes[4][-1])
    cell = []
    for ax, x in zip(axes, (mu, vx, steer, torque, bias)):
        tol = 1e-9 * (ax[-1] - ax[0])
        on = np.flatnonzero(np.abs(ax - x) <= tol)
        if on.size:
            cell.append((int(on[0]), int(on[0])))
            continue
        if not ax[0] < x < ax[-1]:
            return False, None, None
        hi = int(np.searchsorted(ax, x))
        cell.append((hi - 1, hi))
    sl = tuple(slice(lo, hi + 1) for lo, hi in cell)
    if np.any(table.status[sl] == 1):
        return False, None, tuple(cell)
    beta_ax, r_ax = table.grid.beta_rad, table.grid.r_radps
    state = []
    for ax, x in ((beta_ax, beta), (r_ax, r)):
        u = (x - ax[0]) / (ax[1] - ax[0])
        if abs(u - round(u)) < 1e-7 and 0 <= round(u) < ax.size:
            state.append(slice(int(round(u)), int(round(u)) + 1))
        elif 0 <= u <= ax.size - 1:
            state.append(slice(int(np.floor(u)), int(np.floor(u)) + 2))
        else:
            return False, None, tuple(cell)
    q = int(table.node_distance_fixed()[sl + tuple(state)].min())
    return q >= 0, q / SD_SCALE, tuple(cell)


def test_compiled_query_agrees_with_numpy_slicing(lookup, table):
    """Random inputs, a third of them on (or within 1e-12 of) grid values, some
    outside the grid, negative steering, T = 0 with the bias off the grid:
    the kernel's answer (and its kept answers, asked again) equal the
    oracle's. Fails when a bracket, the reflection or the memo key is wrong."""
    rng = np.random.default_rng(11)
    axes = [table.axes[n] for n in INPUT_AXES]
    kinds = {"inside": 0, "outside": 0, "no_region": 0}
    queries = []
    for _ in range(1500):
        x = []
        for ax in axes:
            u = rng.random()
            if u < 0.3:
                v = float(rng.choice(ax)) * (1 + rng.choice([0.0, 1e-12, -1e-12]))
            elif u < 0.35:
                v = float(ax[0] - 0.05 * (ax[-1] - ax[0] + 1)) if rng.random() < 0.5 else float(ax[-1] * 1.05 + 0.01)
            else:
                v = float(rng.uniform(ax[0], ax[-1]))
            x.append(v)
        if rng.random() < 0.5:
            x[2] = -x[2]
        if rng.random() < 0.05:
            x[3], x[4] = 0.0, float(rng.uniform(-0.5, 1.5))
        b, r = rng.uniform(-0.4, 0.4), rng.uniform(-1.2, 1.2)
        queries.append((*x, b, r))
    for qargs in queries + queries[::7]:  # asked twice: kept answers must still be right
        res = lookup.query(*qargs)
        inside, margin, cell = _reference_query(table, *qargs)
        assert res.cell == cell, qargs
        assert res.inside == inside, qargs
        if margin is not None:
            assert res.margin == margin, qargs
            kinds["inside" if inside else "outside"] += 1
        elif cell is None:
            kinds["no_region"] += 1
    assert min(kinds.values()) > 20, kinds  # every kind of answer was exercised


# -- state scalings: the state compared as (beta / k_beta, r / k_r) ----------------------
@pytest.fixture(scope="module", params=["mu", "mu_speed"])
def scaled(request):
    t = small_table(seed=3, state_scaling=request.param)
    return t, RegionLookup(t)


def test_scaled_on_grid_equals_the_stored_region_on_its_own_grid(scaled):
    """At a grid node the answer is the stored region on that condition's own
    state grid, the stored one scaled by its mu and speed (RegionTable.region)."""
    table, lookup = scaled
    rng = np.random.default_rng(5)
    for _ in range(200):
        idx = tuple(rng.integers(0, s) for s in table.input_shape)
        inputs = [table.axes[n][i] for n, i in zip(INPUT_AXES, idx)]
        kb, kr = table.state_factors(inputs[0], inputs[1])
        reg = table.region(idx)
        assert reg.grid.beta_rad[-1] == pytest.approx(kb * table.grid.beta_rad[-1])
        assert reg.grid.r_radps[-1] == pytest.approx(kr * table.grid.r_radps[-1])
        b, r = rng.uniform(-0.36, 0.36) * kb, rng.uniform(-1.06, 1.06) * kr
        res = lookup.query(*inputs, b, r)
        assert res.inside == reg.contains(b, r)
        if table.status[idx] == 0:
            assert res.margin == pytest.approx(reg.margin(b, r), abs=1e-3)


def test_scaled_between_grid_points_every_corner_in_the_querys_coordinates(scaled):
    """Off the grid, inside means inside every corner's stored region at
    (beta / k_beta, r / k_r) with the query's mu and speed, and the margin is
    no larger than any corner's there."""
    table, lookup = scaled
    rng = np.random.default_rng(6)
    n_inside = 0
    for _ in range(400):
        inputs = _random_inputs(rng, table)
        kb, kr = table.state_factors(inputs[0], inputs[1])
        scale = rng.choice([0.05, 0.15, 0.3])
        b, r = rng.uniform(-scale, scale) * kb, rng.uniform(-3 * scale, 3 * scale) * kr
        res = lookup.query(*inputs, b, r)
        corners = list(itertools.product(*(sorted(set(c)) for c in res.cell)))
        stored = [Region(table.grid, table.masks[c]) for c in corners]
        corner_inside = [reg.contains(b / kb, r / kr) and table.status[c] == 0 for reg, c in zip(stored, corners)]
        assert res.inside == all(corner_inside)
        if res.inside:
            n_inside += 1
            assert res.margin <= min(reg.margin(b / kb, r / kr) for reg in stored) + 1e-9
    assert n_inside > 20
