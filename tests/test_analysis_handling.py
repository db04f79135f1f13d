"""Handling diagram: axle characteristics with excitation and the handling
curve (seed figs. 5.5, 5.6)."""

from __future__ import annotations

import numpy as np
import pytest
from vehicle_cases import KMH, model, tires, vehicle  # noqa: F401 (fixtures)

from monitor.analysis.handling import axle_characteristics, handling_curve, handling_points_5dof
from monitor.analysis.understeer import understeer_gradient
from monitor.vehicle.axle_lateral import LinearAxle, TireAxle
from monitor.vehicle.excitation import excitation_axle_forces, excitation_axle_torques
from monitor.vehicle.params import G


def test_linear_axles_give_the_understeer_gradient(vehicle):
    front = LinearAxle(vehicle.cornering_stiffness_front_npr)
    rear = LinearAxle(vehicle.cornering_stiffness_rear_npr)
    cf, cr = axle_characteristics(vehicle, front, rear, 0.0, 0.0, 1.0, alpha_max_rad=0.05)
    hc = handling_curve(cf, cr)
    k = understeer_gradient(vehicle)
    np.testing.assert_allclose(hc.delta_minus_kinematic, k * hc.ay_g * G, rtol=1e-9, atol=1e-12)


def test_more_excitation_torque_lowers_the_limit_and_the_rear_takes_it(vehicle, tires):
    axles = TireAxle(tires[0]), TireAxle(tires[1])
    limits, slopes = [], []
    for torque in (0.0, 400.0, 800.0, 1200.0):
        fxf, fxr = excitation_axle_forces(torque, 0.5, vehicle.wheel_radius_m)
        cf, cr = axle_characteristics(vehicle, *axles, float(fxf), float(fxr), 0.5)
        hc = handling_curve(cf, cr)
        limits.append(hc.limit_ay_g)
        if torque > 0:
            assert hc.limiting_axle == "rear"
        # understeer at low ay: positive delta - L/R
        i = np.searchsorted(hc.ay_g, 0.1)
        slopes.append(hc.delta_minus_kinematic[i] / hc.ay_g[i])
    assert limits[0] == pytest.approx(0.5 * 1.10, rel=0.01)  # MF lateral peak at mu 0.5
    assert np.all(np.diff(limits) < 0)
    assert slopes[0] == pytest.approx(understeer_gradient(vehicle) * G, rel=0.05)


def test_excitation_on_one_axle_shifts_the_balance(vehicle, tires):
    axles = TireAxle(tires[0]), TireAxle(tires[1])
    re = vehicle.wheel_radius_m

    def x_at(fxf, fxr, level=0.3):
        cf, cr = axle_characteristics(vehicle, *axles, fxf, fxr, 0.5)
        hc = handling_curve(cf, cr)
        return np.interp(level, hc.ay_g, hc.delta_minus_kinematic)

    none = x_at(0.0, 0.0)
    assert x_at(800.0 / re, 0.0) > none  # front propulsion: more understeer
    assert x_at(0.0, -800.0 / re) < none  # rear braking: less understeer


def test_5dof_steady_states_lie_on_the_handling_curve(vehicle, tires, model):
    axles = TireAxle(tires[0]), TireAxle(tires[1])
    vx = 55 * KMH
    for torque in (0.0, 800.0):
        tf, tr = excitation_axle_torques(torque, 0.5)
        cf, cr = axle_characteristics(vehicle, *axles, float(tf) / vehicle.wheel_radius_m,
                                      float(tr) / vehicle.wheel_radius_m, 0.5)
        hc = handling_curve(cf, cr, speed_mps=vx, wheelbase_m=vehicle.wheelbase_m)
        steer = np.radians([10.0, 20.0, 30.0, 40.0]) / vehicle.steering_ratio
        pts = handling_points_5dof(model, vx, steer, float(tf), float(tr), 0.5)
        assert np.all(pts.converged & pts.stable)
        assert np.all(pts.ay_g < 0.7 * hc.limit_ay_g)
        x = np.interp(pts.ay_g, hc.ay_g, hc.delta_minus_kinematic)
        np.testing.assert_allclose(pts.delta_minus_kinematic, x, rtol=0.03)
