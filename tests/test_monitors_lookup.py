"""Stability-region lookup monitor with a hand-built
boolean-grid region (tests/hand_region.py) and with the project's region
table lookup on a synthetic table."""

from __future__ import annotations

import math

import pytest
from hand_region import HandRegionLookup, semi_axes

from monitor.monitors.lookup import LookupMonitor, excitation_from_axle_torques, excitation_from_request

MU, VX, STEER, T, BF = 0.5, 60 / 3.6, 0.0, 600.0, 0.5  # exactly a grid node


def monitor() -> LookupMonitor:
    return LookupMonitor(HandRegionLookup())


def test_inside_state_is_stable_with_positive_margin():
    m = monitor()
    assert m.update(MU, VX, STEER, T, BF, 0.0, 0.0)
    assert m.stable and m.in_table and m.margin > 0 and m.cell is not None


def test_state_outside_the_region_is_flagged():
    a_beta, _ = semi_axes(MU, VX, STEER, T, BF)
    m = monitor()
    assert not m.update(MU, VX, STEER, T, BF, a_beta + math.radians(2.0), 0.0)
    assert m.in_table and m.margin < 0 and m.reason == "outside region"
    assert not m.update(MU, VX, STEER, T, BF, -a_beta - math.radians(2.0), 0.0)  # both sides


def test_margin_falls_toward_the_boundary():
    m = monitor()
    margins = []
    for deg in (0.0, 2.0, 4.0, 6.0):
        m.update(MU, VX, STEER, T, BF, math.radians(deg), 0.0)
        margins.append(m.margin)
    assert margins == sorted(margins, reverse=True) and margins[0] > margins[-1]


@pytest.mark.parametrize("override", [
    {"mu": 0.1}, {"vx_mps": 130 / 3.6}, {"vx_mps": 15 / 3.6}, {"steer_wheel_rad": math.radians(100)},
    {"torque_nm": 1300.0}, {"bias_front": 0.8},
], ids=lambda d: next(iter(d)))
def test_outside_the_grid_is_not_stable(override):
    args = {"mu": MU, "vx_mps": VX, "steer_wheel_rad": STEER, "torque_nm": T, "bias_front": BF}
    args.update(override)
    m = monitor()
    assert not m.update(args["mu"], args["vx_mps"], args["steer_wheel_rad"], args["torque_nm"],
                        args["bias_front"], 0.0, 0.0)
    assert not m.in_table and m.cell is None


def test_between_grid_values_uses_the_intersection_of_the_corners():
    """A state inside the region of the lower-torque corner but outside the
    higher-torque one is not stable between them (conservative)."""
    lo = semi_axes(MU, VX, STEER, 0.0, BF)[0]
    hi = semi_axes(MU, VX, STEER, 600.0, BF)[0]
    # between the nodes floor(lo) - 1 and floor(lo) [deg]: both inside the
    # low-torque region, the upper one outside the high-torque region
    top = math.floor(math.degrees(lo))
    assert math.radians(top - 1) < hi < math.radians(top)
    beta = math.radians(top - 0.5)
    m = monitor()
    assert m.update(MU, VX, STEER, 0.0, BF, beta, 0.0)
    assert not m.update(MU, VX, STEER, 300.0, BF, beta, 0.0)


def test_negative_steering_uses_the_point_reflection():
    m = monitor()
    a_beta, _ = semi_axes(0.5, VX, math.radians(45.0), T, BF)
    m.update(0.5, VX, math.radians(45.0), T, BF, math.radians(3.0), math.radians(6.0))
    pos = (m.stable, m.margin)
    m.update(0.5, VX, -math.radians(45.0), T, BF, -math.radians(3.0), -math.radians(6.0))
    assert (m.stable, m.margin) == pos


def test_unknown_inputs_or_no_lookup_are_not_stable():
    m = monitor()
    assert not m.update(math.nan, VX, STEER, T, BF, 0.0, 0.0)
    assert m.reason == "input_unknown" and m.lookup.queries == 0
    none = LookupMonitor(None)
    assert not none.update(MU, VX, STEER, T, BF, 0.0, 0.0) and none.reason == "no_lookup"


def test_excitation_from_axle_torques_and_request():
    assert excitation_from_axle_torques(400.0, 600.0) == (pytest.approx(1000.0), pytest.approx(0.4))
    assert excitation_from_axle_torques(-50.0, 0.0) == (0.0, 0.5)
    t, bf = excitation_from_axle_torques(math.nan, 100.0)
    assert math.isnan(t) and math.isnan(bf)
    assert excitation_from_request(800.0, 0.6) == (800.0, 0.6)
    assert excitation_from_request(math.nan, math.nan, 300.0, -500.0) == (pytest.approx(800.0), pytest.approx(0.375))


def test_with_the_project_region_table_lookup():
    from regions_synthetic import small_table

    from monitor.regions.lookup import RegionLookup

    lk = RegionLookup(small_table())
    m = LookupMonitor(lk)
    # origin of the state plane at a grid node of the synthetic table: disks of radius >= 0.2
    assert m.update(0.6, 15.0, math.radians(10.0), 300.0, 0.5, 0.0, 0.0)
    assert m.in_table and m.margin >= 0
    assert not m.update(0.6, 15.0, math.radians(10.0), 300.0, 0.5, math.radians(19.0), math.radians(55.0))
    assert not m.update(0.2, 15.0, 0.0, 300.0, 0.5, 0.0, 0.0)  # mu below the table
    assert not m.in_table
