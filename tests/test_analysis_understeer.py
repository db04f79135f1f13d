"""Effective cornering stiffness under longitudinal force and the
understeer gradient against rear braking (seed figs. 4.6, 4.9, 4.10)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from vehicle_cases import KMH, tires, vehicle  # noqa: F401 (fixtures)

from monitor.analysis.linearize import eigenvalues
from monitor.analysis.understeer import (
    brush_cornering_stiffness,
    brush_slip_for_fx,
    critical_speed,
    effective_cornering_stiffness,
    friction_circle_axles,
    sweep_understeer_rear_fx,
    tire_axles,
    understeer_gradient,
    understeer_under_fx,
)
from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.vehicle.twodof import TwoDofInputs, TwoDofModel


@pytest.fixture(scope="module")
def brush(vehicle):
    return axle_tire_models(TireConfig(), vehicle, model="brush")


def test_inverse_brush_closed_form_gives_the_force(vehicle, brush):
    _, rear = brush
    _, fzr = vehicle.static_axle_loads_n()
    for mu in (0.3, 0.5, 1.0):
        fx = np.linspace(-0.99, 0.99, 41) * mu * fzr
        s = brush_slip_for_fx(fx, fzr, mu, vehicle.slip_stiffness_rear_n)
        np.testing.assert_allclose(rear.fx_pure(s, fzr, mu), fx, rtol=1e-9, atol=1e-6)
        assert np.all(np.diff(s) > 0)  # monotone (seed fig. 4.9)
        np.testing.assert_allclose(s, rear.slip_for_fx(fx, fzr, mu), atol=1e-9)


def test_brush_closed_form_cornering_stiffness_matches_the_tire_model(vehicle, brush):
    front, rear = brush
    fzf, fzr = vehicle.static_axle_loads_n()
    s = np.concatenate([np.linspace(-0.6, -1e-4, 30), np.linspace(1e-4, 0.4, 20)])
    for tire, fz, cx, cy in ((front, fzf, vehicle.slip_stiffness_front_n, vehicle.cornering_stiffness_front_npr),
                             (rear, fzr, vehicle.slip_stiffness_rear_n, vehicle.cornering_stiffness_rear_npr)):
        for mu in (0.3, 1.0):
            h = 1e-7
            numeric = -(tire.forces(s, h, fz, mu)[1] - tire.forces(s, -h, fz, mu)[1]) / (2 * h)
            closed = brush_cornering_stiffness(s, fz, mu, cx, cy)
            np.testing.assert_allclose(closed, numeric, rtol=1e-5)
            assert closed[np.argmin(np.abs(s))] == pytest.approx(cy, rel=5e-3)
            # longitudinal slip either way lowers the cornering stiffness (seed fig. 4.6)
            assert np.all(closed < cy * (1 + 1e-9))


def test_friction_circle_effective_stiffness(vehicle):
    cf, cr = effective_cornering_stiffness(vehicle, 0.0, -np.array([0.0, 2000.0, 4000.0]), 1.0, "friction_circle")
    fzf, fzr = vehicle.static_axle_loads_n()
    # rear braking alone transfers load to the front axle (ax = Fx / m)
    dfz = vehicle.mass_kg * vehicle.cog_height_m * (np.array([0.0, 2000.0, 4000.0]) / vehicle.mass_kg) / vehicle.wheelbase_m
    fz_r = fzr - dfz
    expect = vehicle.cornering_stiffness_rear_npr * fz_r / fzr * np.sqrt(1 - (np.array([0, 2000.0, 4000.0]) / fz_r) ** 2)
    np.testing.assert_allclose(cr, expect, rtol=1e-12)
    np.testing.assert_allclose(cf, vehicle.cornering_stiffness_front_npr * (fzf + dfz) / fzf, rtol=1e-12)
    # the axle-model route gives the same numbers
    cf2, cr2 = effective_cornering_stiffness(vehicle, 0.0, -np.array([0.0, 2000.0, 4000.0]), 1.0, friction_circle_axles(vehicle))
    np.testing.assert_allclose(cr2, cr, rtol=1e-12)


@pytest.mark.parametrize("method", ["brush", "friction_circle"])
def test_rear_braking_turns_the_car_oversteering(vehicle, method):
    test_speed = 100 * KMH  # force-neutral brush: the critical speed never falls below 77-92 km/h
    assert understeer_gradient(vehicle) > 0
    sweeps = {mu: sweep_understeer_rear_fx(vehicle, mu, test_speed, method=method) for mu in (0.3, 0.5, 1.0)}
    for mu, sw in sweeps.items():
        assert sw.k_us[0] == pytest.approx(understeer_gradient(vehicle))
        # more braking, less understeer (past the first few % of the force
        # range: with the brush the front traction slip first costs a little more
        # than the rear braking slip, K_us rises by < 0.5 %)
        assert np.max(sw.k_us) < 1.005 * sw.k_us[0]
        assert np.all(np.diff(sw.k_us[len(sw.k_us) // 5:]) < 0)
        assert sw.fx_oversteer < 0
        k0 = understeer_under_fx(vehicle, -sw.fx_oversteer, sw.fx_oversteer, mu, method)
        assert abs(k0) < 1e-9
        assert sw.fx_critical < sw.fx_oversteer  # more force still to reach the test speed
        k_c = understeer_under_fx(vehicle, -sw.fx_critical, sw.fx_critical, mu, method)
        assert float(critical_speed(k_c, vehicle.wheelbase_m)) == pytest.approx(test_speed, rel=1e-6)
    # low friction needs less force: mu 0.3 < 0.5 < 1 in |Fx|
    f = [abs(sweeps[mu].fx_oversteer) for mu in (0.3, 0.5, 1.0)]
    assert f[0] < f[1] < f[2]
    # and the force scales roughly with mu (the normalized curves coincide)
    assert f[0] / 0.3 == pytest.approx(f[2] / 1.0, rel=0.1)


def test_kus_critical_speed_matches_the_nonlinear_2dof_eigenvalue(vehicle, brush):
    """With the tire helper's brush axles under the force-neutral excitation
    past the reported oversteer force, the straight-ahead state of the 2-DoF
    model loses stability exactly at the critical speed the analysis
    predicts from K_us."""
    axles = tire_axles(*brush)
    sw = sweep_understeer_rear_fx(vehicle, 0.5, 100 * KMH, method="brush")
    fxr = 0.5 * (sw.fx_oversteer + sw.fx_rear[-1])
    k = understeer_under_fx(vehicle, -fxr, fxr, 0.5, axles)
    assert k == pytest.approx(understeer_under_fx(vehicle, -fxr, fxr, 0.5, "brush"), rel=1e-5)
    v_crit = float(critical_speed(k, vehicle.wheelbase_m))
    model = TwoDofModel(vehicle, *axles)

    def largest(v):
        jac = model.state_matrix(np.zeros((1, 2)), TwoDofInputs(v, 0.0, -fxr, fxr, 0.5))
        return float(eigenvalues(jac)[0, 0].real)

    v0 = brentq(largest, 0.5 * v_crit, 2.0 * v_crit, xtol=1e-5)
    assert v0 == pytest.approx(v_crit, rel=0.01)


def test_magic_formula_keeps_more_cornering_stiffness_than_the_brush(vehicle, tires):
    """Under the force-neutral excitation the default Magic Formula keeps the
    car understeering up to its rear force limit (its combined-slip weighting
    keeps over half the stiffness), unlike the brush."""
    mf = tire_axles(*tires)
    sw = sweep_understeer_rear_fx(vehicle, 0.5, 70 * KMH, method=mf, n=40)
    assert math.isnan(sw.fx_oversteer) and np.all(sw.k_us > 0)
