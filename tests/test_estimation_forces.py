"""Axle load, longitudinal and lateral force estimators and utilization
against their closed forms."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from monitor.estimation.forces import (
    AxleLoadEstimator,
    LateralForceEstimator,
    LongitudinalForceEstimator,
    UtilizationEstimator,
    utilization,
)
from monitor.vehicle.params import G, VehicleParams

V = VehicleParams()


@pytest.mark.parametrize("ax", [-6.0, -1.0, 0.0, 2.5])
def test_axle_loads_sum_to_weight_and_transfer_forward_when_braking(ax):
    e = AxleLoadEstimator(V)
    e.update(ax)
    assert e.fzf_n + e.fzr_n == pytest.approx(V.mass_kg * G)
    # moment balance about the CoG: Fzf lf - Fzr lr = -m ax h... (02-models 2.4)
    assert e.fzf_n == pytest.approx(V.mass_kg * (G * V.lr_m - V.cog_height_m * ax) / V.wheelbase_m)
    f0, r0 = V.static_axle_loads_n()
    assert (e.fzf_n - f0) * ax <= 0.0  # braking (ax < 0) loads the front


def test_axle_load_unknown_ax_is_invalid():
    e = AxleLoadEstimator(V)
    e.update(math.nan)
    assert not e.valid and math.isnan(e.fzf_n)


def test_longitudinal_forces_from_the_wheel_spin_equation():
    e = LongitudinalForceEstimator(V)
    e.update(propulsion_nm=900.0, brake_front_nm=100.0, brake_rear_nm=450.0,
             front_wheel_accel_radps2=3.0, rear_wheel_accel_radps2=-4.0)
    j = 2 * V.wheel_inertia_kgm2
    assert e.fxf_n == pytest.approx((900 - 100 - j * 3.0) / V.wheel_radius_m)
    assert e.fxr_n == pytest.approx((-450 + j * 4.0) / V.wheel_radius_m)
    assert e.fxr_n < 0 < e.fxf_n


def test_rolling_resistance_is_not_slip_force():
    """The plant's wheel: J w' = T - Re Fx - Re f_rr Fz. A free-rolling
    wheel (T = 0, w' = 0) has the slip force -f_rr Fz (it is pushed along by
    a braking slip), not 0; the resistance opposes the rotation (reversing:
    +f_rr Fz), fades out at standstill, and a coefficient of 0 books it as
    slip force as before."""
    frr, fzf, fzr = 0.012, 10500.0, 7600.0
    e = LongitudinalForceEstimator(V, rolling_resistance=frr)
    e.update(0.0, 0.0, 0.0, 0.0, 0.0, fzf, fzr, 40.0, 40.0)
    assert e.fxf_n == pytest.approx(-frr * fzf) and e.fxr_n == pytest.approx(-frr * fzr)
    e.update(900.0, 100.0, 450.0, 3.0, -4.0, fzf, fzr, 40.0, 40.0)
    j = 2 * V.wheel_inertia_kgm2
    assert e.fxr_n == pytest.approx((-450 + j * 4.0) / V.wheel_radius_m - frr * fzr)
    e.update(0.0, 0.0, 0.0, 0.0, 0.0, fzf, fzr, -40.0, -40.0)
    assert e.fxf_n == pytest.approx(frr * fzf) and e.fxr_n == pytest.approx(frr * fzr)
    e.update(0.0, 0.0, 0.0, 0.0, 0.0, fzf, fzr, 0.0, 0.25)
    assert e.fxf_n == 0.0 and e.fxr_n == pytest.approx(-0.25 * frr * fzr)
    # a unit error in the coefficient (percent instead of a ratio) would be 100 times the force
    assert abs(e.fxr_n) < 0.05 * fzr
    plain = LongitudinalForceEstimator(dataclasses.replace(V, rolling_resistance=0.0))
    plain.update(0.0, 0.0, 0.0, 0.0, 0.0, fzf, fzr, 40.0, 40.0)
    assert plain.fxf_n == 0.0 and plain.fxr_n == 0.0
    vehicle_default = LongitudinalForceEstimator(dataclasses.replace(V, rolling_resistance=frr))
    vehicle_default.update(0.0, 0.0, 0.0, 0.0, 0.0, fzf, fzr, 40.0, 40.0)
    assert vehicle_default.fxr_n == pytest.approx(-frr * fzr)


@pytest.mark.parametrize("delta_deg", [0.0, 3.0, -8.0])
def test_lateral_forces_recover_the_forces_that_made_ay_and_yaw_accel(delta_deg):
    d = math.radians(delta_deg)
    fyf, fyr, fxf = 4200.0, 3100.0, 1500.0
    ay = (fyf * math.cos(d) + fxf * math.sin(d) + fyr) / V.mass_kg
    rdot = (V.lf_m * (fyf * math.cos(d) + fxf * math.sin(d)) - V.lr_m * fyr) / V.yaw_inertia_kgm2
    e = LateralForceEstimator(V)
    e.update(ay, rdot, d, fxf)
    assert e.fyf_n == pytest.approx(fyf, rel=1e-12) and e.fyr_n == pytest.approx(fyr, rel=1e-12)


def test_lateral_forces_sign_left_turn_pushes_left():
    e = LateralForceEstimator(V)
    e.update(3.0, 0.0, math.radians(2.0), 0.0)
    assert e.fyf_n > 0 and e.fyr_n > 0
    # steady state: the axles share m ay in the ratio lr : lf
    assert e.fyf_n * math.cos(math.radians(2.0)) / e.fyr_n == pytest.approx(V.lr_m / V.lf_m)


def test_unknown_fx_matters_only_when_steering():
    e = LateralForceEstimator(V)
    e.update(2.0, 0.1, 0.0, math.nan)
    assert e.valid
    e.update(2.0, 0.1, 0.05, math.nan)
    assert not e.valid


def test_utilization_is_force_over_friction_capacity():
    assert utilization(3000.0, 4000.0, 10000.0, 0.5) == pytest.approx(1.0)
    assert math.isnan(utilization(1.0, 1.0, 0.0, 0.5))
    u = UtilizationEstimator()
    u.update(1000.0, 0.0, 10000.0, 0.0, -2000.0, 8000.0, 1.0)
    assert u.front == pytest.approx(0.1) and u.rear == pytest.approx(0.25) and u.valid
    assert np.isfinite(u.front)
