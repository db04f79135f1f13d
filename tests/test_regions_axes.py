"""Utilization axes of the region table (monitor.regions.axes): closed
forms, the load transfer, the inverse, the symmetry, the file round trip and
the lookup of a table built on them (exact at grid nodes, conservative
clamps)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from monitor.errors import TableError
from monitor.regions.axes import (
    front_utilization,
    lateral_utilization,
    normalization_array,
    normalization_for,
    physical_rows,
    rear_utilization,
    table_coordinates,
)
from monitor.regions.builder import BuildContext, build_table
from monitor.regions.config import ClassificationSettings, RegionGrid, TableConfig
from monitor.regions.lookup import RegionLookup
from monitor.regions.portrait import ConditionSolver
from monitor.regions.table import load_table, save_table
from monitor.tires.config import TireConfig
from monitor.vehicle.params import DrivelineParams, G, VehicleParams

VEH = VehicleParams()
NORM = normalization_for(VEH)
ARR = normalization_array(NORM)


def test_normalization_is_the_vehicles_static_axle_capacities_load_transfer_and_linear_gain():
    fz_r = VEH.mass_kg * G * VEH.lf_m / VEH.wheelbase_m
    fz_f = VEH.mass_kg * G * VEH.lr_m / VEH.wheelbase_m
    assert NORM["rear_capacity_nm_per_mu"] == pytest.approx(fz_r * VEH.wheel_radius_m, rel=1e-12)
    assert NORM["front_capacity_nm_per_mu"] == pytest.approx(fz_f * VEH.wheel_radius_m, rel=1e-12)
    assert NORM["load_transfer"] == pytest.approx(VEH.cog_height_m / VEH.wheelbase_m, rel=1e-12)
    assert NORM["understeer_gradient_radpmps2"] == pytest.approx(VEH.understeer_gradient(), rel=1e-12)
    # an oversteering car: K_us < 0 is taken as 0 (a coordinate, defined at every speed)
    over = dataclasses.replace(VEH, cornering_stiffness_front_npr=300e3, cornering_stiffness_rear_npr=90e3)
    assert over.understeer_gradient() < 0 and normalization_for(over)["understeer_gradient_radpmps2"] == 0.0


def test_axle_utilizations_closed_form():
    # b_f = 0.5: the axle torques cancel, no load moves; T = 2 mu Fz_r Re brakes the rear axle at its capacity
    mu = 0.4
    cap_r, cap_f = NORM["rear_capacity_nm_per_mu"], NORM["front_capacity_nm_per_mu"]
    T = 2 * mu * cap_r
    assert rear_utilization(ARR, mu, T, 0.5) == pytest.approx(1.0, rel=1e-12)
    assert front_utilization(ARR, mu, T, 0.5) == pytest.approx(0.5 * T / (mu * cap_f), rel=1e-12)
    # half the friction, the same torque: twice the utilization; no torque, none
    assert rear_utilization(ARR, mu / 2, T, 0.5) == pytest.approx(2.0, rel=1e-12)
    assert rear_utilization(ARR, mu, 0.0, 0.3) == 0.0 and front_utilization(ARR, mu, 0.0, 0.3) == 0.0
    # more front bias, less rear braking and more front drive
    assert rear_utilization(ARR, mu, T, 0.7) < rear_utilization(ARR, mu, T, 0.3)
    assert front_utilization(ARR, mu, T, 0.7) > front_utilization(ARR, mu, T, 0.3)
    # rear braking alone (b_f = 0) decelerates the car and moves T h / (L Re) of load to the front:
    # the rear capacity is mu (Fz_r0 Re - T h / L)
    k = VEH.cog_height_m / VEH.wheelbase_m
    assert rear_utilization(ARR, mu, 500.0, 0.0) == pytest.approx(500.0 / (mu * (cap_r - k * 500.0)), rel=1e-12)
    assert rear_utilization(ARR, mu, 500.0, 0.0) > 500.0 / (mu * cap_r)  # braking unloads the rear axle
    # front drive alone accelerates: the front axle unloads, the rear is not braked
    assert front_utilization(ARR, mu, 500.0, 1.0) == pytest.approx(500.0 / (mu * (cap_f - k * 500.0)), rel=1e-12)
    assert rear_utilization(ARR, mu, 500.0, 1.0) == 0.0
    # load is moved, not made: the two capacities sum to the static ones at any bias
    for bf in (0.0, 0.3, 0.5, 0.8):
        tf, tr = bf * 800.0, (1 - bf) * 800.0
        c_r = tr / rear_utilization(ARR, 1.0, 800.0, bf) if tr else None
        c_f = tf / front_utilization(ARR, 1.0, 800.0, bf) if tf else None
        if c_r and c_f:
            assert c_r + c_f == pytest.approx(cap_r + cap_f, rel=1e-12)


def test_lateral_utilization_is_the_linear_steady_state_lateral_acceleration_over_mu_g():
    vx, mu, sw = 20.0, 0.6, math.radians(30.0)
    delta = sw / VEH.steering_ratio
    r = vx * delta / (VEH.wheelbase_m + VEH.understeer_gradient() * vx ** 2)  # linear steady state
    assert lateral_utilization(ARR, mu, vx, sw) == pytest.approx(vx * r / (mu * G), rel=1e-12)
    # odd in the steering angle (the lookup reflects negative steering before it converts)
    assert lateral_utilization(ARR, mu, vx, -sw) == pytest.approx(-lateral_utilization(ARR, mu, vx, sw), rel=1e-15)


@settings(max_examples=200, deadline=None)
@given(mu=st.floats(0.1, 1.5), vx=st.floats(1.0, 60.0), uy=st.floats(0.0, 1.2), ur=st.floats(0.0, 1.5),
       uf=st.floats(0.0, 1.2))
def test_physical_rows_invert_table_coordinates(mu, vx, uy, ur, uf):
    node = np.array([[mu, vx, uy, ur, uf]])
    phys = physical_rows("utilization", NORM, node)
    assert phys[0, 2] >= 0 and phys[0, 3] >= 0 and 0.0 <= phys[0, 4] <= 1.0
    np.testing.assert_allclose(table_coordinates("utilization", NORM, phys), node, rtol=1e-10, atol=1e-12)
    # the excitation kind is the identity both ways
    np.testing.assert_array_equal(physical_rows("excitation", None, node), node)


TINY = RegionGrid(
    mu=(0.4, 0.8), speed_kmh=(50.0, 70.0), lateral_utilization=(0.0, 0.4), rear_utilization=(0.0, 0.4),
    front_utilization=(0.0, 0.4), beta0_deg=(-20.0, 20.0), r0_degps=(-60.0, 60.0), beta0_step_deg=4.0, r0_step_degps=12.0,
)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    table_cfg = TableConfig(grid=TINY, classification=ClassificationSettings(horizon_s=2.0))
    ctx = BuildContext(VEH, DrivelineParams(), TireConfig(), table_cfg)
    table = build_table(ctx, workers=1, progress=False).table
    path = tmp_path_factory.mktemp("axes") / "util.npz"
    save_table(table, path)
    return ctx, table, path


def test_table_file_keeps_the_kind_and_its_normalization(built):
    _, table, path = built
    t = load_table(path)
    assert t.kind == "utilization" and t.axis_names[2:4] == ("lateral_utilization", "rear_utilization")
    assert t.normalization == pytest.approx(NORM)
    np.testing.assert_array_equal(t.masks, table.masks)
    # the normalization is covered by the content hash
    with np.load(path) as z:
        entries = {k: z[k] for k in z.files}
    entries["meta_json"] = np.array(str(entries["meta_json"][()]).replace('"wheelbase_m":2.87', '"wheelbase_m":2.5'))
    bad = path.with_name("bad.npz")
    np.savez_compressed(bad, **entries)
    with pytest.raises(TableError, match="content hash"):
        load_table(bad)


def test_version_3_utilization_file_is_refused_with_the_way_out(built, tmp_path):
    """Format 3 had front bias as the utilization kind's fifth axis: such a
    file must not be read as front utilization."""
    from monitor.regions import table as tmod

    _, _, path = built
    with np.load(path) as z:
        entries = {k: z[k] for k in z.files}
    entries["format_version"] = np.array(3, np.int64)
    entries["content_sha256"] = np.array(tmod._content_hash(entries, str(entries["format"][()]), 3,
                                                            str(entries["meta_json"][()])))
    old = tmp_path / "v3.npz"
    np.savez_compressed(old, **entries)
    with pytest.raises(TableError, match="format version 3 utilization axes.*rebuild"):
        load_table(old)


def test_built_regions_are_physical(built):
    _, t, _ = built
    area = t.area_fraction()  # (mu, vx, u_y, u_r, u_f)
    # at the same utilizations the stored (scaled) regions at mu 0.4 and 0.8 nearly coincide: the
    # phase portrait is self-similar in mu; what does not scale (the classification's tolerances and
    # bounds are absolute, so a little looser on low friction) moves a few of the 11 x 11 nodes
    assert (np.abs(area[1] - area[0]) <= 0.08).all()
    # and the physical region (k_beta k_r times the stored fraction) is larger on more friction
    phys = t.physical_area_fraction()
    assert (phys[1] > phys[0]).all()
    # more rear braking (u_r 0 -> 0.4) never enlarges the region
    assert (area[:, :, :, 1, :] <= area[:, :, :, 0, :] + 0.02).all()


def test_lookup_is_exact_at_grid_nodes_and_mirrors(built):
    ctx, t, _ = built
    lk = RegionLookup(t)
    axes = [t.axes[n] for n in t.axis_names]
    for idx in [(0, 0, 1, 1, 0), (1, 1, 1, 0, 1), (1, 0, 0, 1, 1)]:
        node = np.array([[axes[k][i] for k, i in enumerate(idx)]])
        mu, vx, sw, T, bf = physical_rows("utilization", NORM, node)[0]
        mask = t.masks[idx]
        grid = t.region(idx).grid  # the condition's own state grid (mu times the stored one)
        for i in range(0, grid.beta_rad.size, 2):
            for j in range(0, grid.r_radps.size, 2):
                b, r = grid.beta_rad[i], grid.r_radps[j]
                assert lk.query(mu, vx, sw, T, bf, b, r).inside == bool(mask[i, j])
                assert lk.query(mu, vx, -sw, T, bf, -b, -r).inside == bool(mask[i, j])


def test_lookup_clamps_and_refusals(built):
    _, t, _ = built
    lk = RegionLookup(t)
    vx = 60 / 3.6
    # mu above the grid: clamped, and the utilizations use the clamped (smaller) mu: the same cell
    # as the query at the top mu with the same torque and steering
    hi = lk.query(1.2, vx, math.radians(5.0), 300.0, 0.5, 0.0, 0.0)
    top = lk.query(0.8, vx, math.radians(5.0), 300.0, 0.5, 0.0, 0.0)
    assert hi.clamped == ("mu",) and hi.cell == top.cell and hi.inside == top.inside
    # rear braking beyond the grid's rear utilization: no region (named by its axis)
    cap = NORM["rear_capacity_nm_per_mu"]
    res = lk.query(0.4, vx, 0.0, 0.5 * 0.4 * cap / 0.5, 0.5, 0.0, 0.0)
    assert res.cell is None and res.reason == "no region: rear_utilization above the grid"
    # lateral demand beyond the grid: no region
    sw = float(physical_rows("utilization", NORM, np.array([[0.4, vx, 0.6, 0.0, 0.5]]))[0, 2])
    res = lk.query(0.4, vx, sw, 0.0, 0.5, 0.0, 0.0)
    assert res.cell is None and "lateral_utilization above" in res.reason
    # front drive beyond the grid's front utilization: no region
    res = lk.query(0.4, vx, 0.0, 0.6 * 0.4 * NORM["front_capacity_nm_per_mu"], 1.0, 0.0, 0.0)
    assert res.cell is None and res.reason == "no region: front_utilization above the grid"
    # T = 0: any bias is the same condition (no axle torque), nothing is clamped
    assert lk.query(0.4, vx, 0.0, 0.0, 0.95, 0.0, 0.0).cell == lk.query(0.4, vx, 0.0, 0.0, 0.1, 0.0, 0.0).cell
    assert lk.query(0.4, vx, 0.0, 0.0, 0.95, 0.0, 0.0).clamped == ()


def test_lookup_between_nodes_is_inside_only_where_every_corner_is(built):
    ctx, t, _ = built
    lk = RegionLookup(t)
    node = np.array([[0.6, 60 / 3.6, 0.2, 0.2, 0.2]])  # the centre of the whole tiny grid
    mu, vx, sw, T, bf = physical_rows("utilization", NORM, node)[0]
    inter = t.masks.reshape(-1, *t.grid.shape).all(axis=0)
    cells = inter[:-1, :-1] & inter[1:, :-1] & inter[:-1, 1:] & inter[1:, 1:]
    g = t.state_grid_at(mu, vx)  # the query's own state grid: the stored one scaled by its mu and speed
    for i in range(g.beta_rad.size - 1):
        for j in range(g.r_radps.size - 1):
            b = 0.5 * (g.beta_rad[i] + g.beta_rad[i + 1])
            r = 0.5 * (g.r_radps[j] + g.r_radps[j + 1])
            assert lk.query(mu, vx, sw, T, bf, b, r).inside == bool(cells[i, j])
    # and a state it calls inside converges in a fresh simulation at those exact inputs
    solver = ConditionSolver.from_context(ctx)
    ii, jj = np.nonzero(cells)
    if ii.size:
        b = 0.5 * (g.beta_rad[ii] + g.beta_rad[ii + 1])
        r = 0.5 * (g.r_radps[jj] + g.r_radps[jj + 1])
        rows = np.repeat([[mu, vx, sw, T, bf]], ii.size, axis=0)
        assert solver.classify_states(rows, b, r).all()
