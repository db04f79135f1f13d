"""Fixed-step batch integrator of the 5-DoF model: agreement with scipy's
stiff solvers, numba == numpy, the stop rule and the records layout."""

from __future__ import annotations

import math

import numpy as np
import pytest
from vehicle_cases import KMH, model, road_wheel, tires, vehicle  # noqa: F401 (fixtures)

from monitor.vehicle.excitation import excitation_axle_torques
from monitor.vehicle.fivedof import VX, VY, WR, FiveDofInputs, FiveDofModel, R
from monitor.vehicle.integrate import Status, StopRule, simulate_batch, simulate_reference


def inputs(vehicle, steer_deg, torque, bias, mu):
    tf, tr = excitation_axle_torques(torque, bias)
    return FiveDofInputs(road_wheel(vehicle, steer_deg), tf, tr, mu)


# name: (speed km/h, beta0 deg, r0 deg/s, steer deg, T Nm, b_f, mu, t_end s)
MANOEUVRES = {
    "corner_with_excitation": (55, 0, 0, 20, 600, 0.5, 0.5, 3.0),
    "rear_lock_spin": (55, 0, 0, 20, 2400, 0.5, 0.5, 1.8),
    "traction_disturbed": (30, 5, 20, 0, 1500, 1.0, 1.0, 2.0),
    "low_speed_braking_bias": (20, 0, 0, 45, 400, 0.3, 0.3, 3.0),
}


@pytest.mark.parametrize("name", list(MANOEUVRES))
def test_fixed_step_agrees_with_radau(model, vehicle, name):
    """dt = 2 ms against Radau (rtol 1e-9), sampled every 50 ms up to the
    horizon or to |beta| = 25 deg: beta within 0.05 deg, r within 0.2 deg/s,
    vx within 1 cm/s, rear slip ratio within 0.05."""
    v, b0, r0, steer, torque, bias, mu, t_end = MANOEUVRES[name]
    x0 = model.free_rolling_state(v * KMH, math.radians(b0), math.radians(r0))
    u = inputs(vehicle, steer, torque, bias, mu)
    t = np.arange(0.0, t_end + 1e-9, 0.05)
    ref = simulate_reference(model, x0[0], u, t_end, t_eval=t).y.T
    dt = 0.002
    res = simulate_batch(model, x0, u, dt=dt, n_steps=round(t_end / dt), record_every=25, stop=StopRule.never())
    got = res.records[0][: len(t)]
    beta_ref = np.arctan2(ref[:, VY], ref[:, VX])
    keep = np.abs(beta_ref) < math.radians(25)
    beta = np.arctan2(got[:, VY], got[:, VX])
    re = vehicle.wheel_radius_m
    s_ref = (ref[:, WR] * re - ref[:, VX]) / ref[:, VX]
    s_got = (got[:, WR] * re - got[:, VX]) / got[:, VX]
    assert np.max(np.abs(np.degrees(beta - beta_ref))[keep]) < 0.05
    assert np.max(np.abs(np.degrees(got[:, R] - ref[:, R]))[keep]) < 0.2
    assert np.max(np.abs(got[:, VX] - ref[:, VX])[keep]) < 0.01
    assert np.max(np.abs(s_got - s_ref)[keep]) < 0.05
    if name == "rear_lock_spin":
        assert s_ref[keep][-1] < -0.9  # the comparison covers the lock-up


def test_lsoda_reference_agrees_too(model, vehicle):
    v, b0, r0, steer, torque, bias, mu, t_end = MANOEUVRES["corner_with_excitation"]
    x0 = model.free_rolling_state(v * KMH, math.radians(b0), math.radians(r0))
    u = inputs(vehicle, steer, torque, bias, mu)
    radau = simulate_reference(model, x0[0], u, t_end).y[:, -1]
    lsoda = simulate_reference(model, x0[0], u, t_end, method="LSODA").y[:, -1]
    res = simulate_batch(model, x0, u, n_steps=1500, stop=StopRule.never())
    np.testing.assert_allclose(lsoda, radau, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(res.x_final[0], radau, rtol=1e-4, atol=1e-5)


def _mixed_batch(model, vehicle):
    """Trajectories that end in every way: settled, bounds, lock, horizon."""
    beta0 = np.radians([0.0, 10.0, -15.0, 2.0, 0.0, 0.0, 5.0, -5.0])
    r0 = np.radians([0.0, 40.0, -50.0, 10.0, 0.0, 0.0, -20.0, 20.0])
    speed = np.array([55, 55, 80, 30, 55, 30, 100, 40]) * KMH
    steer = np.array([20, 60, -45, 10, 20, 0, 30, -30.0])
    torque = np.array([400, 800, 600, 200, 2400, 3000, 1000, 0.0])
    bias = np.array([0.5, 0.3, 0.7, 0.5, 0.5, 0.2, 0.4, 0.5])
    mu = np.array([0.5, 0.3, 0.8, 1.0, 0.5, 0.2, 0.6, 0.4])
    tf, tr = excitation_axle_torques(torque, bias)
    x0 = model.free_rolling_state(speed, beta0, r0, np.radians(steer) / vehicle.steering_ratio)
    return x0, FiveDofInputs(np.radians(steer) / vehicle.steering_ratio, tf, tr, mu)


def test_numba_and_numpy_backends_agree(model, vehicle):
    x0, u = _mixed_batch(model, vehicle)
    rule = StopRule(rear_lock_max_s=0.3)
    a = simulate_batch(model, x0, u, n_steps=1500, stop=rule, record_every=10, backend="numba")
    b = simulate_batch(model, x0, u, n_steps=1500, stop=rule, record_every=10, backend="numpy")
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_allclose(a.t_stop, b.t_stop)
    np.testing.assert_allclose(a.x_final, b.x_final, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a.records, b.records, rtol=1e-9, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(a.max_abs_beta_rad, b.max_abs_beta_rad, rtol=1e-9)
    np.testing.assert_allclose(a.rear_lock_time_s, b.rear_lock_time_s, atol=1e-12)
    assert len(set(a.status.tolist())) >= 3  # the batch exercises several stop reasons


def test_stop_rule_reasons(model, vehicle):
    x0, u = _mixed_batch(model, vehicle)
    rule = StopRule(rear_lock_max_s=0.3)
    res = simulate_batch(model, x0, u, n_steps=1500, stop=rule)
    st = res.status
    # settled runs stopped early, at an equilibrium the horizon run confirms
    settled = np.flatnonzero(st == Status.SETTLED)
    assert settled.size >= 2 and np.all(res.t_stop[settled] < 3.0)
    full = simulate_batch(model, x0[settled], u_take(u, settled, model), n_steps=2500, stop=StopRule.never())
    np.testing.assert_allclose(res.x_final[settled, R], full.x_final[:, R], atol=math.radians(0.5))
    np.testing.assert_allclose(res.beta_final[settled], full.beta_final, atol=math.radians(0.3))
    # bound violations really violate the bound
    for code, value in ((Status.BETA_BOUND, np.abs(res.beta_final) > rule.beta_max_rad),
                        (Status.YAW_BOUND, np.abs(res.x_final[:, R]) > rule.r_max_radps)):
        assert np.all(value[st == code])
    locked = np.flatnonzero(st == Status.REAR_LOCK)
    assert locked.size >= 1 and np.all(res.rear_lock_time_s[locked] > 0.3)


def u_take(u, index, model):
    return u.take(index, len(u.mu), model.front_inertia)


def test_settle_to_target_and_records_layout(model, vehicle):
    u = inputs(vehicle, 20, 400, 0.5, 0.5)
    x0 = model.free_rolling_state(55 * KMH)
    long = simulate_batch(model, x0, u, n_steps=3000, stop=StopRule.never())
    target = (long.beta_final, long.x_final[:, R])
    near = StopRule(settle_beta_tol_rad=math.radians(0.5), settle_r_tol_radps=math.radians(1.0))
    res = simulate_batch(model, x0, u, n_steps=1500, stop=near, targets=target, record_every=20)
    assert res.status[0] == Status.SETTLED
    k = round(res.t_stop[0] / res.dt)
    last = k // 20 + (1 if k % 20 else 0)
    np.testing.assert_array_equal(res.records[0, last], res.x_final[0])
    assert np.all(np.isnan(res.records[0, last + 1:]))
    assert np.all(np.isfinite(res.records[0, : last + 1]))
    np.testing.assert_allclose(res.record_times[:3], [0.0, 0.04, 0.08])
    # a far-away target never counts as settled
    far = (target[0] + math.radians(5), target[1])
    res = simulate_batch(model, x0, u, n_steps=1500, stop=near, targets=far)
    assert res.status[0] == Status.HORIZON
    with pytest.raises(ValueError, match="targets"):
        simulate_batch(model, x0, u, n_steps=10, stop=near)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_settle_needs_the_rear_slip_at_its_target(model, vehicle, backend):
    """With a rear slip tolerance the settle test also compares the rear slip
    ratio with the target's, the tolerance per unit of the trajectory's mu: at
    the true final slip it settles as without the tolerance (not sooner), a
    target slip 0.01 away (per unit of mu 0.5: 0.02 > 0.005) never settles."""
    u = inputs(vehicle, 20, 400, 0.5, 0.5)
    x0 = model.free_rolling_state(55 * KMH)
    long = simulate_batch(model, x0, u, n_steps=3000, stop=StopRule.never(), backend=backend)
    s_final = long.x_final[:, WR] * vehicle.wheel_radius_m / long.x_final[:, VX] - 1.0
    assert -0.05 < s_final[0] < -0.002  # braked, rolling
    rule = StopRule(settle_beta_tol_rad=math.radians(0.5), settle_r_tol_radps=math.radians(1.0),
                    settle_rear_slip_tol=0.005)
    at = simulate_batch(model, x0, u, n_steps=1500, stop=rule, backend=backend,
                        targets=(long.beta_final, long.x_final[:, R], s_final))
    plain = simulate_batch(model, x0, u, n_steps=1500, backend=backend, targets=(long.beta_final, long.x_final[:, R]),
                           stop=StopRule(settle_beta_tol_rad=math.radians(0.5), settle_r_tol_radps=math.radians(1.0)))
    assert at.status[0] == plain.status[0] == Status.SETTLED
    assert at.t_stop[0] >= plain.t_stop[0]
    off = simulate_batch(model, x0, u, n_steps=1500, stop=rule, backend=backend,
                         targets=(long.beta_final, long.x_final[:, R], s_final + 0.01))
    assert off.status[0] == Status.HORIZON
    with pytest.raises(ValueError, match="rear slip"):
        simulate_batch(model, x0, u, n_steps=10, stop=rule, targets=(0.0, 0.0), backend=backend)


def test_bad_arguments(model, vehicle):
    from monitor.tires.linear import LinearTire

    with pytest.raises(ValueError, match="shape"):
        simulate_batch(model, np.zeros((3, 4)), FiveDofInputs())
    with pytest.raises(ValueError, match="broadcast"):
        simulate_batch(model, np.ones((3, 5)), FiveDofInputs(mu=[0.5, 0.6]))
    lin = FiveDofModel(vehicle, LinearTire.from_stiffness(1e5, 1e5, 1e4), LinearTire.from_stiffness(1e5, 1e5, 1e4))
    with pytest.raises(ValueError, match="Magic Formula"):
        simulate_batch(lin, lin.free_rolling_state(10.0), FiveDofInputs(), n_steps=5, backend="numba")
