"""Driveline and brake inputs (seed 2.3.2.1, fig. 2.14)."""

from __future__ import annotations

import pytest
from vehicle_cases import KMH

from monitor.config.schema import build
from monitor.errors import ConfigError
from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.vehicle.driveline import (
    engine_speed_rpm,
    front_axle_inertia_for_speed,
    front_axle_inertia_kgm2,
    net_axle_torques,
    propulsion_torque_nm,
)
from monitor.vehicle.fivedof import VX, FiveDofInputs, FiveDofModel
from monitor.vehicle.integrate import StopRule, simulate_batch
from monitor.vehicle.params import BrakeParams, DrivelineParams, VehicleParams


def test_propulsion_torque_and_reflected_inertia():
    d = DrivelineParams()
    v = VehicleParams()
    assert propulsion_torque_nm(200.0, 1, d) == pytest.approx(200 * 5.25 * 3.33 * 0.9)
    assert front_axle_inertia_kgm2(v, d, 1) == pytest.approx(2.0 + (5.25 * 3.33) ** 2 * 0.18)
    assert front_axle_inertia_kgm2(v, d, 8) == pytest.approx(2.0 + (0.67 * 3.33) ** 2 * 0.18)
    assert front_axle_inertia_kgm2(v, d, None) == pytest.approx(2.0)
    with pytest.raises(ValueError):
        front_axle_inertia_kgm2(v, d, 9)


def test_gear_choice_keeps_the_engine_above_its_minimum_speed():
    d = DrivelineParams()
    re = VehicleParams().wheel_radius_m
    for kmh in (10, 20, 35, 50, 70, 90, 130):
        gear, _ = front_axle_inertia_for_speed(VehicleParams(), d, kmh * KMH)
        rpm = engine_speed_rpm(kmh * KMH / re, gear, d)
        if gear > 1:
            assert rpm >= d.min_engine_speed_rpm
        if gear < len(d.gear_ratios):
            assert engine_speed_rpm(kmh * KMH / re, gear + 1, d) < d.min_engine_speed_rpm
    assert d.gear_for_speed(5 * KMH, re) == 1
    assert d.gear_for_speed(200 * KMH, re) == 8


def test_brake_torque_from_pressure_in_pascal():
    b = BrakeParams()
    assert b.wheel_torque_nm(40e5, front=True) == pytest.approx(40 * 25.0)
    assert b.wheel_torque_nm(40e5, front=False) == pytest.approx(40 * 12.0)
    assert b.wheel_torque_nm(-1e5, front=True) == 0.0
    tf, tr = net_axle_torques(100.0, 3, [10e5, 10e5, 20e5, 20e5], DriveLine := DrivelineParams(), b)
    assert tf == pytest.approx(100 * 1.95 * 3.33 * 0.9 - 2 * 10 * 25.0)
    assert tr == pytest.approx(-2 * 20 * 12.0)
    with pytest.raises(ValueError, match="4 wheels"):
        net_axle_torques(100.0, 3, [1e5, 1e5], DriveLine, b)


def test_config_key_for_gear_choice():
    d = build(DrivelineParams, {"min_engine_speed_rpm": 1500}, file="car.yaml", path="driveline")
    assert d.min_engine_speed_rpm == 1500.0
    with pytest.raises(ConfigError, match="driveline.min_engine_speed_rpm"):
        build(DrivelineParams, {"min_engine_speed_rpm": 0}, file="car.yaml", path="driveline")


def test_reflected_inertia_slows_the_response_to_drive_torque():
    """Low gear: the engine inertia behind the front wheels absorbs part of
    the torque, a = Tp / (Re (m + (Jf + Jr) / Re^2))."""
    v = VehicleParams()
    d = DrivelineParams()
    tires = axle_tire_models(TireConfig(), v)
    tp = float(propulsion_torque_nm(60.0, 1, d))
    for gear in (1, 6):
        jf = front_axle_inertia_kgm2(v, d, gear)
        model = FiveDofModel(v, *tires, front_inertia_kgm2=jf)
        res = simulate_batch(model, model.free_rolling_state(15 * KMH), FiveDofInputs(torque_front_nm=tp, mu=1.0),
                             n_steps=500, record_every=250, stop=StopRule.never())
        m_eff = v.mass_kg + (jf + model.rear_inertia) / v.wheel_radius_m**2
        a = (res.records[0, 2, VX] - res.records[0, 1, VX]) / 0.5  # after the wheel's spin-up transient
        assert a == pytest.approx(tp / v.wheel_radius_m / m_eff, rel=0.01)
    assert front_axle_inertia_kgm2(v, d, 1) / front_axle_inertia_kgm2(v, d, 6) == pytest.approx(14.4, rel=0.02)
