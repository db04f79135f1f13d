"""Equilibria by Newton against long simulations, and the eigenvalue verdict
against the fate of a small perturbation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from vehicle_cases import KMH, model, road_wheel, tires, vehicle  # noqa: F401 (fixtures)

from monitor.analysis.steady_state import steady_state_2dof, steady_state_5dof
from monitor.vehicle.axle_lateral import TireAxle
from monitor.vehicle.excitation import excitation_axle_torques
from monitor.vehicle.fivedof import VX, VY, WF, WR, FiveDofInputs, R
from monitor.vehicle.integrate import StopRule, simulate_batch
from monitor.vehicle.twodof import TwoDofInputs, TwoDofModel


@pytest.fixture(scope="module")
def model2(vehicle, tires):
    return TwoDofModel(vehicle, TireAxle(tires[0]), TireAxle(tires[1]))


def test_2dof_equilibrium_is_where_a_long_simulation_ends(model2, vehicle):
    u = TwoDofInputs(60 * KMH, road_wheel(vehicle, 45.0), 1200.0, -1200.0, 0.6)
    ss = steady_state_2dof(model2, u)
    assert ss.converged[0] and ss.stable[0]
    sol = solve_ivp(lambda t, y: model2.derivatives(y[None], u)[0], (0, 6.0), [0.0, 0.0], method="LSODA",
                    rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sol.y[:, -1], ss.x[0], rtol=1e-6, atol=1e-9)


def test_5dof_equilibria_are_where_long_simulations_end(model, vehicle):
    """Frozen-speed equilibria at the speed a 6 s simulation ends with
    (the speed drifts slowly: cornering drag, net excitation force)."""
    steer = np.array([20.0, 45.0, -30.0, 60.0])
    tf, tr = excitation_axle_torques(np.array([0.0, 400.0, 800.0, 600.0]), np.array([0.5, 0.5, 0.4, 0.6]))
    mu = np.array([1.0, 0.5, 0.8, 0.6])
    u = FiveDofInputs(road_wheel(vehicle, steer), tf, tr, mu)
    x0 = model.free_rolling_state(np.full(4, 55 * KMH))
    sim = simulate_batch(model, x0, u, n_steps=3000, stop=StopRule.never())
    ss = steady_state_5dof(model, sim.x_final[:, VX], u)
    assert np.all(ss.converged) and np.all(ss.stable)
    np.testing.assert_allclose(ss.x[:, [VY, R]], sim.x_final[:, [VY, R]], rtol=3e-3, atol=2e-5)
    np.testing.assert_allclose(ss.x[:, [WF, WR]], sim.x_final[:, [WF, WR]], rtol=1e-4)
    # the reported drift is the simulation's acceleration at its end
    ev = model.evaluate_consistent(sim.x_final, u)
    np.testing.assert_allclose(ss.speed_rate, ev.xdot[:, VX], rtol=0.05, atol=1e-4)
    # equilibrium slips sit on the stable branch and carry the axle torques
    np.testing.assert_allclose(ss.evaluation.fx_f * vehicle.wheel_radius_m, tf, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ss.evaluation.fx_r * vehicle.wheel_radius_m, tr, rtol=1e-6, atol=1e-6)


def test_5dof_mirror_symmetry(model, vehicle):
    d = road_wheel(vehicle, 30.0)
    tf, tr = excitation_axle_torques(600.0, 0.5)
    ss = steady_state_5dof(model, 70 * KMH, FiveDofInputs(np.array([d, -d]), tf, tr, 0.5))
    assert np.all(ss.converged)
    np.testing.assert_allclose(ss.x[1, [VY, R]], -ss.x[0, [VY, R]], rtol=1e-7)
    np.testing.assert_allclose(ss.x[1, [WF, WR]], ss.x[0, [WF, WR]], rtol=1e-9)


def _grows(dist0: float, dist_end: float) -> bool:
    return dist_end > 10 * dist0


@pytest.mark.parametrize("torque, steer_deg", [(800.0, 60.0), (800.0, 120.0), (0.0, 100.0), (0.0, 20.0)])
def test_5dof_eigenvalue_verdict_matches_perturbation(model, vehicle, torque, steer_deg):
    """At mu 0.5, 55 km/h the Newton equilibria include stable ones and
    saddles (large steering, past the rear peak). Perturbed by 0.2 deg of
    side-slip and 1 deg/s of yaw rate, a stable equilibrium's perturbation
    decays and a saddle's grows, as the frozen-speed eigenvalues say."""
    tf, tr = excitation_axle_torques(torque, 0.5)
    u = FiveDofInputs(road_wheel(vehicle, steer_deg), tf, tr, 0.5)
    ss = steady_state_5dof(model, 55 * KMH, u)
    assert ss.converged[0]
    lam = ss.frozen_eigenvalues[0, 0].real
    assert abs(lam) > 0.5  # a clear verdict
    x0 = ss.x.copy()
    beta0 = ss.beta[0] + math.radians(0.2)
    x0[0, VY] = x0[0, VX] * math.tan(beta0)
    x0[0, R] += math.radians(1.0)
    res = simulate_batch(model, x0, u, n_steps=1000, record_every=1000, stop=StopRule.never())
    end = res.records[0, -1]
    # compare with the equilibrium at the speed reached (the speed drifts a little)
    ref = steady_state_5dof(model, end[VX], u, guess=ss.x[:, 1:])
    d0 = math.hypot(math.radians(0.2), math.radians(1.0) / 5.0)
    d_end = math.hypot(math.atan2(end[VY], end[VX]) - ref.beta[0], (end[R] - ref.r[0]) / 5.0)
    if lam < 0:
        assert ss.stable[0] and d_end < 0.1 * d0
    else:
        assert not ss.stable[0] and _grows(d0, d_end)


def test_2dof_eigenvalue_verdict_matches_perturbation(model2, vehicle):
    """Rear braking alone at mu 0.3 with Fx = mu Fzr (just under the Magic
    Formula's peak; K_us about -2.3e-3, critical speed about 128 km/h) makes
    the straight-ahead state a saddle above the critical speed and leaves it
    stable below."""
    fxr = -0.3 * vehicle.static_axle_loads_n()[1]
    for speed, expect_stable in ((60 * KMH, True), (160 * KMH, False)):
        u = TwoDofInputs(speed, 0.0, 0.0, fxr, 0.3)
        ss = steady_state_2dof(model2, u)
        assert ss.converged[0] and abs(ss.x[0, 1]) < 1e-12
        assert bool(ss.stable[0]) is expect_stable
        x0 = np.array([0.0, math.radians(0.5)])
        sol = solve_ivp(lambda t, y: model2.derivatives(y[None], u)[0], (0, 2.0), x0, method="LSODA", rtol=1e-8, atol=1e-11)
        grew = bool(abs(sol.y[1, -1]) > abs(x0[1]))
        assert grew is (not expect_stable)
