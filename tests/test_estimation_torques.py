"""Propulsion and brake torque estimators against the driveline and brake
equations."""

from __future__ import annotations

import math

import pytest

from monitor.estimation.torques import BrakeTorqueEstimator, PropulsionTorqueEstimator
from monitor.vehicle.params import BrakeParams, DrivelineParams

NAN = math.nan
DL = DrivelineParams()


def test_engine_torque_through_the_reported_gear_minus_reflected_inertia():
    est = PropulsionTorqueEstimator(DL)
    te, wdot = 180.0, 12.0
    for gear in range(1, len(DL.gear_ratios) + 1):
        t = est.update(te, NAN, float(gear), NAN, 40.0, wdot)
        i = DL.gear_ratios[gear - 1] * DL.final_drive_ratio
        assert est.valid and est.gear == gear and not est.gear_inferred
        assert t == pytest.approx(te * i * DL.efficiency - i * i * DL.engine_inertia_kgm2 * wdot, rel=1e-12)


@pytest.mark.parametrize("gear", range(1, 9))
def test_gear_inferred_from_engine_and_wheel_speed(gear):
    est = PropulsionTorqueEstimator(DL)
    wf = 30.0
    i = DL.total_ratio(gear)
    # a slipping torque converter: 8 % off the ratio still names the gear
    t = est.update(100.0, wf * i * 1.08, NAN, NAN, wf, 0.0, 0.01)
    assert est.gear == gear and est.gear_inferred
    assert t == pytest.approx(100.0 * i * DL.efficiency)


def test_no_matching_ratio_holds_the_last_gear_then_invalidates():
    est = PropulsionTorqueEstimator(DL, gear_hold_s=0.3)
    wf = 30.0
    est.update(100.0, wf * DL.total_ratio(3), NAN, NAN, wf, 0.0, 0.01)
    assert est.gear == 3
    # between gears 3 and 4 in log ratio: no gear within 15 %
    mid = math.sqrt(DL.total_ratio(3) * DL.total_ratio(4))
    assert est.infer_gear(wf * mid, wf) == -1
    for _ in range(28):  # 0.28 s of shifting: held
        est.update(100.0, wf * mid, NAN, NAN, wf, 0.0, 0.01)
        assert est.valid and est.gear == 3
    for _ in range(4):  # beyond 0.3 s: unknown
        est.update(100.0, wf * mid, NAN, NAN, wf, 0.0, 0.01)
    assert not est.valid and math.isnan(est.torque_nm)


def test_standstill_holds_first_gear_and_neutral_gives_zero():
    est = PropulsionTorqueEstimator(DL)
    t = est.update(50.0, 80.0, NAN, NAN, 0.0, 0.0, 0.01)
    assert est.valid and est.gear == 1 and t == pytest.approx(50.0 * DL.total_ratio(1) * DL.efficiency)
    t = est.update(50.0, 80.0, 0.0, NAN, 30.0, 5.0, 0.01)
    assert est.valid and est.gear == 0 and t == 0.0


def test_missing_engine_torque_or_unknown_gear_is_invalid():
    est = PropulsionTorqueEstimator(DL)
    assert math.isnan(est.update(NAN, NAN, 3.0, NAN, 30.0, 0.0)) and not est.valid
    est2 = PropulsionTorqueEstimator(DL)
    est2.update(100.0, NAN, 11.0, NAN, 30.0, 0.0)  # gear outside 0..8 and no engine speed
    assert not est2.valid


def test_e_axle_torque_is_the_hub_torque_minus_motor_inertia():
    est = PropulsionTorqueEstimator(DL, source="front_axle_torque", motor_inertia_kgm2=0.8)
    assert est.update(NAN, NAN, NAN, 1200.0, 40.0, 10.0) == pytest.approx(1200.0 - 8.0)
    with pytest.raises(ValueError):
        PropulsionTorqueEstimator(DL, source="diesel")


def test_brake_torque_per_wheel_and_axle_from_pascal():
    b = BrakeTorqueEstimator(BrakeParams())
    bar = 1e5
    b.update(20 * bar, 10 * bar, 30 * bar, 40 * bar, NAN, NAN, NAN)
    assert b.wheel_nm == pytest.approx((25 * 20, 25 * 10, 12 * 30, 12 * 40))
    assert b.front_nm == pytest.approx(25 * 30) and b.rear_nm == pytest.approx(12 * 70)
    assert b.source_front == b.source_rear == "wheel" and b.valid


def test_brake_fallbacks_axle_then_master_and_negative_pressure_clamped():
    b = BrakeTorqueEstimator(BrakeParams())
    bar = 1e5
    b.update(NAN, 10 * bar, -0.3 * bar, -0.2 * bar, 8 * bar, NAN, 5 * bar)
    assert b.source_front == "axle" and b.front_nm == pytest.approx(2 * 25 * 8)
    assert b.source_rear == "wheel" and b.rear_nm == 0.0
    b.update(NAN, NAN, NAN, NAN, NAN, NAN, 5 * bar)
    assert b.source_front == b.source_rear == "master"
    assert b.rear_nm == pytest.approx(2 * 12 * 5)
    b.update(NAN, NAN, NAN, NAN, NAN, NAN, NAN)
    assert not b.valid and math.isnan(b.front_nm)
