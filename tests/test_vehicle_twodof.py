"""2-DoF bicycle model and the axle lateral
force models under a longitudinal force."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import brentq
from vehicle_cases import KMH, vehicle  # noqa: F401 (fixtures)

from monitor.analysis.linearize import eigenvalues
from monitor.analysis.steady_state import steady_state_2dof
from monitor.analysis.understeer import (
    critical_speed,
    linear_state_matrix,
    understeer_gradient,
    yaw_rate_gain,
)
from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.vehicle.axle_lateral import FrictionCircleAxle, LinearAxle, TireAxle
from monitor.vehicle.params import G, VehicleParams
from monitor.vehicle.twodof import TwoDofInputs, TwoDofModel


@pytest.fixture(scope="module")
def oversteering():
    """Rear much softer than front: K_us < 0."""
    return dataclasses.replace(VehicleParams(), cornering_stiffness_front_npr=190e3, cornering_stiffness_rear_npr=100e3)


def test_default_car_understeers(vehicle):
    k = understeer_gradient(vehicle)
    assert k == pytest.approx(3.0e-3, rel=0.03)  # the default car: 1.7 deg/g
    assert math.degrees(k) * G == pytest.approx(1.7, abs=0.05)  # deg per g
    assert np.isnan(critical_speed(k, vehicle.wheelbase_m))
    model = TwoDofModel.linear(vehicle)
    ss = steady_state_2dof(model, TwoDofInputs(np.array([20, 60, 120, 250]) * KMH, 0.0))
    assert np.all(ss.stable)


def test_linear_yaw_gain_matches_closed_form(vehicle):
    model = TwoDofModel.linear(vehicle)
    vx = np.array([5.0, 15.0, 25.0, 40.0])
    delta = 1e-4  # small: the model keeps atan/cos kinematics, the closed form is their linearization
    ss = steady_state_2dof(model, TwoDofInputs(vx, delta))
    assert np.all(ss.converged)
    np.testing.assert_allclose(ss.r / delta, yaw_rate_gain(vehicle, vx), rtol=1e-6)
    # side-slip: beta = (lr - m lf vx^2 / (L Cr)) r / vx at small angles
    v = vehicle
    beta_lin = (v.lr_m - v.mass_kg * v.lf_m * vx**2 / (v.wheelbase_m * v.cornering_stiffness_rear_npr)) * ss.r / vx
    np.testing.assert_allclose(ss.beta, beta_lin, rtol=1e-5, atol=1e-12)


def test_linear_state_matrix_closed_form(vehicle):
    model = TwoDofModel.linear(vehicle)
    vx = np.array([8.0, 30.0])
    jac = model.state_matrix(np.zeros((2, 2)), TwoDofInputs(vx))
    np.testing.assert_allclose(jac, linear_state_matrix(vehicle, vx), rtol=1e-6)


def test_oversteering_set_loses_stability_at_critical_speed(oversteering):
    k = understeer_gradient(oversteering)
    assert k < 0
    v_crit = float(critical_speed(k, oversteering.wheelbase_m))
    model = TwoDofModel.linear(oversteering)

    def largest_real_eig(v):
        jac = model.state_matrix(np.zeros((1, 2)), TwoDofInputs(v))
        return float(eigenvalues(jac)[0, 0].real)

    assert largest_real_eig(0.8 * v_crit) < 0 < largest_real_eig(1.2 * v_crit)
    v_zero = brentq(largest_real_eig, 0.5 * v_crit, 1.5 * v_crit, xtol=1e-6)
    assert v_zero == pytest.approx(v_crit, rel=0.01)
    assert v_zero == pytest.approx(v_crit, rel=1e-4)  # in fact far better than 1 %
    # the steady-state yaw gain blows up there
    assert abs(yaw_rate_gain(oversteering, 0.999 * v_crit)) > 100 * abs(yaw_rate_gain(oversteering, 0.5 * v_crit))


def test_mirror_symmetry_nonlinear(vehicle):
    front, rear = axle_tire_models(TireConfig(), vehicle)
    model = TwoDofModel(vehicle, TireAxle(front), TireAxle(rear))
    d = math.radians(40.0) / vehicle.steering_ratio
    u = TwoDofInputs(60 * KMH, np.array([d, -d]), 1500.0, -1500.0, 0.5)
    ss = steady_state_2dof(model, u)
    assert np.all(ss.converged) and ss.r[0] > 0
    np.testing.assert_allclose(ss.x[1], -ss.x[0], rtol=1e-7)
    np.testing.assert_allclose(ss.eigenvalues[1], ss.eigenvalues[0], rtol=1e-5)


def test_axle_models_oppose_slip_angle(vehicle):
    fzf, _ = vehicle.static_axle_loads_n()
    front, _ = axle_tire_models(TireConfig(), vehicle)
    alpha = np.radians([-8.0, -2.0, 2.0, 8.0])
    for axle in (LinearAxle(160e3), FrictionCircleAxle(160e3, fzf), TireAxle(front)):
        fy = axle.fy(alpha, 2000.0, fzf, 0.8)
        assert np.all(np.sign(fy) == -np.sign(alpha)), type(axle).__name__


def test_friction_circle_axle_closed_forms(vehicle):
    fzf, _ = vehicle.static_axle_loads_n()
    axle = FrictionCircleAxle(vehicle.cornering_stiffness_front_npr, fzf)
    mu = 0.5
    fx = np.array([0.0, 0.3, 0.6, 0.9]) * mu * fzf
    peak = np.max(np.abs(axle.fy(np.radians(np.linspace(0, 30, 3001))[:, None], fx, fzf, mu)), axis=0)
    np.testing.assert_allclose(peak, np.sqrt((mu * fzf) ** 2 - fx**2), rtol=1e-9)
    eta = np.sqrt(1 - (fx / (mu * fzf)) ** 2)
    numeric = AxleNumeric(axle).cornering_stiffness(fx, fzf, mu)
    np.testing.assert_allclose(axle.cornering_stiffness(fx, fzf, mu), eta * vehicle.cornering_stiffness_front_npr)
    np.testing.assert_allclose(numeric, eta * vehicle.cornering_stiffness_front_npr, rtol=1e-6)


class AxleNumeric:
    """The base-class numeric derivative of an axle model (bypassing any closed form)."""

    def __init__(self, axle):
        self.axle = axle

    def cornering_stiffness(self, fx, fz, mu):
        from monitor.vehicle.axle_lateral import AxleLateral

        return AxleLateral.cornering_stiffness(self.axle, fx, fz, mu)


def test_tire_axle_holds_the_longitudinal_force(vehicle):
    _, rear = axle_tire_models(TireConfig(), vehicle)
    _, fzr = vehicle.static_axle_loads_n()
    axle = TireAxle(rear)
    alpha = np.radians([0.0, 2.0, 4.0])
    fx = -0.6 * 0.5 * fzr
    s = axle.slip(alpha, fx, fzr, 0.5)
    np.testing.assert_allclose(rear.forces(s, alpha, fzr, 0.5)[0], fx, rtol=1e-6)
    # braking lowers the lateral force at the same slip angle
    assert abs(axle.fy(alpha[2], fx, fzr, 0.5)) < abs(axle.fy(alpha[2], 0.0, fzr, 0.5))
