"""The shipped default table config/regions_default.npz: valid for the default
config, reproducible by the builder, conservative in its lookup, physical in
its trends."""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
from pathlib import Path

import numpy as np
import pytest

from monitor.config.loader import default_config_path, load_config
from monitor.regions import BUILDER_VERSION
from monitor.regions.axes import normalization_for, physical_rows
from monitor.regions.builder import BuildContext, build_table
from monitor.regions.config import RegionGrid
from monitor.regions.lookup import RegionLookup
from monitor.regions.params import model_params_hash
from monitor.regions.region import Region
from monitor.regions.table import STATUS_NO_STABLE_EQUILIBRIUM, STATUS_SIMULATED, load_table

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "config" / "regions_default.npz"
DEG = math.pi / 180


@pytest.fixture(scope="module")
def cfg():
    return load_config(default_config_path(), check_database=False)


@pytest.fixture(scope="module")
def table(cfg):
    return load_table(TABLE, expected_params_hash=model_params_hash(cfg.vehicle, cfg.driveline, cfg.tires))


@pytest.fixture(scope="module")
def lookup(table):
    return RegionLookup(table)


def test_default_config_points_at_the_shipped_table(cfg):
    assert Path(cfg.table.path).resolve() == TABLE.resolve()
    assert os.path.getsize(TABLE) < 10e6


def test_table_has_the_default_grid_and_settings(table, cfg):
    g = RegionGrid()
    assert table.kind == "utilization" and g.axes == "utilization"
    assert table.state_scaling == g.state_scaling == "mu_speed"
    assert table.state_reference_speed_mps == pytest.approx(g.state_reference_speed_kmh / 3.6)
    assert np.allclose(table.axes["mu"], g.mu)
    assert np.allclose(table.axes["vx_mps"] * 3.6, g.speed_kmh)
    assert np.allclose(table.axes["lateral_utilization"], g.lateral_utilization)
    assert np.allclose(table.axes["rear_utilization"], g.rear_utilization)
    assert np.allclose(table.axes["front_utilization"], g.front_utilization)
    assert table.normalization == pytest.approx(normalization_for(cfg.vehicle))
    assert table.grid.shape == (41, 41)
    assert table.settings == BuildContext(cfg.vehicle, cfg.driveline, cfg.tires, cfg.table).settings_document()
    assert table.builder_version == BUILDER_VERSION  # built by today's physics and classification
    assert table.masks.shape == (len(g.mu), len(g.speed_kmh), len(g.lateral_utilization), len(g.rear_utilization),
                                 len(g.front_utilization), 41, 41)


def test_rebuilding_a_slice_gives_identical_regions(table, cfg):
    idx = {"mu": [1, 2], "vx_mps": [2, 5], "lateral_utilization": [0, 3], "rear_utilization": [0, 3],
           "front_utilization": [1]}
    g = cfg.table.grid
    sub = dataclasses.replace(
        g,
        mu=tuple(g.mu[i] for i in idx["mu"]),
        speed_kmh=tuple(g.speed_kmh[i] for i in idx["vx_mps"]),
        lateral_utilization=tuple(g.lateral_utilization[i] for i in idx["lateral_utilization"]),
        rear_utilization=tuple(g.rear_utilization[i] for i in idx["rear_utilization"]),
        front_utilization=tuple(g.front_utilization[i] for i in idx["front_utilization"]),
    )
    ctx = BuildContext(cfg.vehicle, cfg.driveline, cfg.tires, dataclasses.replace(cfg.table, grid=sub))
    rebuilt = build_table(ctx, workers=1, progress=False).table
    sl = np.ix_(*(idx[n] for n in table.axis_names))
    assert np.array_equal(rebuilt.masks, table.masks[sl])
    assert np.array_equal(rebuilt.status, table.status[sl])
    # the equilibria are Newton solutions: another CPU or library build changes their last bits
    # (1e-14 relative seen), never the regions above
    np.testing.assert_allclose(rebuilt.equilibrium, table.equilibrium[sl], rtol=1e-9, atol=1e-12)
    assert rebuilt.params_hash == table.params_hash


def test_states_inside_the_regions_do_not_diverge_when_run_to_the_horizon(table, cfg):
    """The builder stops a trajectory once it has settled; run instead to the
    horizon without that stop, states inside a stored region must not lock
    the rear wheels or leave the bounds later (a rear wheel still sliding
    towards its peak when beta and r look settled would: the settle test
    includes the rear slip for that). Of the states sampled here (6 inside
    each of 1,500 random non-empty nodes, about 9,000) 2 do: conditions at
    the edge of their stable equilibrium's existence, which the car's own
    speed drift over the horizon leaves behind (README, stability regions).
    The bound allows 4, for the last bits another CPU's floating point may
    change at such an edge."""
    from monitor.regions.portrait import ConditionSolver
    from monitor.vehicle.integrate import Status

    solver = ConditionSolver.from_context(BuildContext(cfg.vehicle, cfg.driveline, cfg.tires, cfg.table))
    ax = [np.asarray(table.axes[n]) for n in table.axis_names]
    rng = np.random.default_rng(3)
    nodes = np.argwhere(table.masks.any(axis=(-2, -1)))
    rows, b0, r0 = [], [], []
    for node in nodes[rng.choice(len(nodes), 1500, replace=False)]:
        row = physical_rows(table.kind, table.normalization, np.array([[ax[k][i] for k, i in enumerate(node)]]))[0]
        kb, kr = solver.state_scale(row[None])
        inside = np.argwhere(table.masks[tuple(node)])
        for i, j in inside[rng.choice(len(inside), min(6, len(inside)), replace=False)]:
            rows.append(row)
            b0.append(table.grid.beta_rad[i] * kb[0])
            r0.append(table.grid.r_radps[j] * kr[0])
    nan = np.full(len(rows), np.nan)
    res = solver.simulate(np.array(rows), np.array(b0), np.array(r0), (nan, nan, nan))
    assert len(rows) > 7000
    diverged = np.isin(res.status, [Status.REAR_LOCK, Status.BETA_BOUND, Status.YAW_BOUND, Status.NONFINITE])
    assert diverged.sum() <= 4, np.array(rows)[diverged][:5]


def _physical(table, coords):
    """(mu, vx, steer, T, b_f) of a point given in the table's coordinates."""
    return [float(v) for v in physical_rows(table.kind, table.normalization, np.array([coords]))[0]]


def test_interpolated_lookup_never_less_conservative_than_its_corners(table, lookup):
    rng = np.random.default_rng(0)
    exercised = 0
    for _ in range(3000):
        inputs = _physical(table, [rng.uniform(table.axes[n][0], table.axes[n][-1]) for n in table.axis_names])
        if rng.random() < 0.3:
            inputs[2] = -inputs[2]
        b, r = rng.uniform(-0.3, 0.3), rng.uniform(-0.9, 0.9)
        res = lookup.query(*inputs, b, r)
        if not res.inside:
            continue
        exercised += 1
        # every corner holds the state in the stored grid's coordinates (beta / k_beta, r / k_r)
        kb, kr = table.state_factors(min(inputs[0], float(table.axes["mu"][-1])), inputs[1])
        sb, sr = ((-b, -r) if res.mirrored else (b, r))
        sb, sr = sb / kb, sr / kr
        for corner in itertools.product(*(sorted({lo, hi}) for lo, hi in res.cell)):
            assert table.status[corner] == STATUS_SIMULATED
            reg = Region(table.grid, table.masks[corner])
            assert reg.contains(sb, sr)
            assert res.margin <= reg.margin(sb, sr) + 1e-9
    assert exercised > 200


def test_origin_is_stable_without_excitation_straight_ahead(table, lookup):
    for v in table.axes["vx_mps"]:
        for mu in table.axes["mu"]:
            res = lookup.query(mu, v, 0.0, 0.0, 0.5, 0.0, 0.0)
            assert res.inside, (mu, v * 3.6, res)
            if mu >= 0.4:
                assert res.margin > 0.1, (mu, v * 3.6, res)


def test_regions_grow_with_friction(table, cfg):
    """The mu clamp above the grid (lookup module docstring) relies on this:
    at the same torque, bias and steering, more friction does not turn a
    stable state unstable (simulated at exact inputs, top grid mu against
    1.3); and on the table's axes the physical area (the stored fraction
    times k_beta k_r, each condition's grid being the stored one scaled by
    its mu and speed) grows with mu at the same utilizations wherever the
    higher friction has a stable equilibrium at all and the front axle's
    combined share hypot(u_y, u_f) is below 0.9 (at the front axle's limit
    the equilibria can end at a lower share on more friction: there the
    lookup's intersection over the mu bracket is empty or small).
    The area check is made at the speeds where even the top mu's state grid
    lies inside the classification's yaw-rate bound (below, the fixed bound
    cuts the grid more on more friction, which says nothing of the model)."""
    from monitor.regions.portrait import ConditionSolver

    d = np.diff(table.physical_area_fraction(), axis=0)
    has_eq = table.status[1:] == STATUS_SIMULATED
    top = float(table.axes["mu"][-1])
    _, k_r = table.state_factors(np.full(table.axes["vx_mps"].size, top), table.axes["vx_mps"])
    within = k_r * table.grid.r_radps[-1] <= cfg.table.classification.r_bound_radps
    assert within.sum() >= 4  # 45 km/h and faster on the default grid
    u_y = table.axes["lateral_utilization"].reshape(1, 1, -1, 1, 1)
    u_f = table.axes["front_utilization"].reshape(1, 1, 1, 1, -1)
    front_below_limit = np.broadcast_to(np.hypot(u_y, u_f) < 0.9, has_eq.shape)
    sel = has_eq & within.reshape(1, -1, 1, 1, 1) & front_below_limit
    assert sel.sum() > 2000
    assert (d[sel] >= -0.01).all()
    solver = ConditionSolver.from_context(BuildContext(cfg.vehicle, cfg.driveline, cfg.tires, cfg.table))
    rng = np.random.default_rng(11)
    n = 400
    top = float(table.axes["mu"][-1])
    coords = np.column_stack([np.full(n, top)] + [rng.uniform(table.axes[k][0], table.axes[k][-1], n)
                                                   for k in table.axis_names[1:]])
    rows = physical_rows(table.kind, table.normalization, coords)
    e, ok = solver.equilibria(rows)
    beta = np.where(ok, e.beta_rad, 0.0) + rng.uniform(-3, 3, n) * DEG
    r = np.where(ok, e.r_radps, 0.0) + rng.uniform(-9, 9, n) * DEG
    at_top = solver.classify_states(rows, beta, r)
    more = rows.copy()
    more[:, 0] = 1.3
    at_more = solver.classify_states(more, beta, r)
    assert at_top.sum() > 100
    assert (at_top & ~at_more).sum() <= 0.01 * at_top.sum()


def test_regions_shrink_with_rear_braking_excitation(table):
    """Area against the rear utilization at each front utilization: more
    rear braking does not enlarge the region (by more than a few boundary
    nodes) almost anywhere; with little front drive (u_f <= 0.3) at 98.5 %
    of the steps, the exceptions at 15-30 km/h, with strong steering on high
    friction, and never from no braking to the most. Strong front drive
    can: its understeer stabilizes, and the drive it balances slows the car
    less."""
    area = table.area_fraction()
    for k, uf in enumerate(table.axes["front_utilization"]):
        d = np.diff(area[:, :, :, :, k], axis=3)
        assert (d <= 0.01).mean() >= 0.97, uf
        if uf <= 0.3:
            assert (d <= 0.01).mean() >= 0.985, uf
            assert (d[:, 4:] <= 0.03).all(), uf  # from 37.5 km/h on, by 3 % of the plane at most
            assert (area[:, :, :, -1, k] <= area[:, :, :, 0, k] + 0.02).all(), uf
    # the excitation shrinks the region markedly: mean area at the top rear utilization vs none, u_f = 0
    assert area[:, :, :, -1, 0].mean() < 0.7 * area[:, :, :, 0, 0].mean()


def test_empty_exactly_where_no_stable_equilibrium(table):
    empty = table.status == STATUS_NO_STABLE_EQUILIBRIUM
    assert empty.any() and (~empty).any()
    assert not table.masks[empty].any()
    assert np.isnan(table.equilibrium[empty]).all()
    # rear braking at the axle's capacity on top of cornering near the limit: no equilibrium in the
    # activation window (grid speeds from 20 km/h; at 15 km/h on mu 1 the slow car still has one)
    assert empty[:, 1:, -1, -1, 0].all()
    # and none is empty without an excitation (no axle torque) and with no more than half the lateral
    # capacity used
    assert not empty[:, :, :6, 0, 0].any()


def test_negative_steering_is_the_reflection(lookup):
    rng = np.random.default_rng(3)
    for _ in range(300):
        mu, v, s, t, bias = 0.3 + 0.7 * rng.random(), rng.uniform(6, 33), rng.uniform(0, 0.5), rng.uniform(0, 1200), rng.uniform(0.3, 0.7)
        b, r = rng.uniform(-0.3, 0.3), rng.uniform(-0.9, 0.9)
        pos = lookup.query(mu, v, s, t, bias, b, r)
        neg = lookup.query(mu, v, -s, t, bias, -b, -r)
        assert (pos.inside, pos.margin, pos.cell) == (neg.inside, neg.margin, neg.cell)


@pytest.mark.parametrize("index", [(2, 7, 0, 0, 2), (1, 8, 2, 3, 1), (1, 3, 4, 2, 0), (0, 9, 1, 4, 2)])
def test_shipped_membership_matches_fresh_simulation(table, cfg, index):
    """Random off-grid initial states of a grid condition, simulated afresh
    (dt 1 ms instead of the builder's step): >= 98 % agreement with the table
    away from the boundary, never 'stable' in the table where the fresh run
    is not, outside one cell of the boundary."""
    from scipy import ndimage

    from monitor.regions.config import BuilderSettings
    from monitor.regions.portrait import ConditionSolver

    assert table.status[index] == STATUS_SIMULATED
    row = np.array(_physical(table, [table.axes[n][i] for n, i in zip(table.axis_names, index)]))
    fresh = ConditionSolver.from_context(BuildContext(cfg.vehicle, cfg.driveline, cfg.tires,
                                                      dataclasses.replace(cfg.table, builder=BuilderSettings(dt_s=0.001))))
    reg = table.region(index)
    g = reg.grid  # the condition's own state grid
    rng = np.random.default_rng(sum(index))
    b = rng.uniform(g.beta_rad[0], g.beta_rad[-1], 300)
    r = rng.uniform(g.r_radps[0], g.r_radps[-1], 300)
    _, stable, _ = fresh.portrait(row, b, r, record_every=0)
    inside = reg.contains_many(b, r)
    st = np.ones((3, 3), bool)
    band = ndimage.binary_dilation(reg.mask, st) & ~ndimage.binary_erosion(reg.mask, st, border_value=1)
    i = np.clip(((b - g.beta_rad[0]) / (g.beta_rad[1] - g.beta_rad[0])).astype(int), 0, g.shape[0] - 2)
    j = np.clip(((r - g.r_radps[0]) / (g.r_radps[1] - g.r_radps[0])).astype(int), 0, g.shape[1] - 2)
    away = ~(band[i, j] | band[i + 1, j] | band[i, j + 1] | band[i + 1, j + 1])
    assert away.sum() > 100
    assert (inside == stable)[away].mean() >= 0.98
    assert not (inside & ~stable & away).any()


def test_a_front_utilization_above_the_grid_has_no_region_for_a_reason(table, cfg, lookup):
    """The lookup gives no region above the top front utilization (0.95), although more front drive
    makes the car understeer. Taking the top value's region there instead would not be conservative:
    beyond its capacity the front axle cannot transmit the drive torque, so less load moves to the rear
    axle than the coordinates assume and the same u_r is more brake torque than the rear tires carry.
    States inside the regions at u_f = 0.95, simulated at the same conditions with u_f 1.2, lock the
    rear wheels (the builder's stop rule) from some of them (7 % of the sample); at 0.95 from none."""
    from monitor.regions.portrait import ConditionSolver
    from monitor.vehicle.integrate import Status

    solver = ConditionSolver.from_context(BuildContext(cfg.vehicle, cfg.driveline, cfg.tires, cfg.table))
    empty = table.status == STATUS_NO_STABLE_EQUILIBRIUM
    ax = [np.asarray(table.axes[n]) for n in table.axis_names]
    top = len(ax[4]) - 1
    rng = np.random.default_rng(0)
    cond = np.argwhere(~empty[:, :, :, :, top])
    cond = cond[rng.choice(len(cond), 30, replace=False)]
    rows, b0, r0, tag = [], [], [], []
    for a, b, c, d in cond:
        inside = np.argwhere(table.masks[a, b, c, d, top])
        for uf in (float(ax[4][top]), 1.2):
            row = physical_rows(table.kind, table.normalization, np.array([[ax[0][a], ax[1][b], ax[2][c], ax[3][d], uf]]))[0]
            kb, kr = solver.state_scale(row[None])
            for i, j in inside[rng.choice(len(inside), min(4, len(inside)), replace=False)]:
                rows.append(row)
                b0.append(table.grid.beta_rad[i] * kb[0])
                r0.append(table.grid.r_radps[j] * kr[0])
                tag.append(uf)
    rows, tag = np.array(rows), np.array(tag)
    nan = np.full(len(rows), np.nan)
    res = solver.simulate(rows, np.array(b0), np.array(r0), (nan, nan, nan))
    locked = res.status == Status.REAR_LOCK
    assert locked[tag > 1.0].mean() > 0.05, locked[tag > 1.0].mean()
    assert not locked[tag < 1.0].any(), locked[tag < 1.0].mean()
    # and the lookup answers no region there
    mu, v, s, t, bias = _physical(table, [ax[0][1], ax[1][5], ax[2][2], ax[3][3], 1.2])
    res = lookup.query(mu, v, s, t, bias, 0.0, 0.0)
    assert res.cell is None and res.reason.startswith("no region: front_utilization above")
