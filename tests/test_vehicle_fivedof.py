"""5-DoF bicycle model: physics of the right-hand
side and of simulated manoeuvres with the default car and its Magic Formula
tires."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from vehicle_cases import KMH, model, road_wheel, tires, vehicle  # noqa: F401 (fixtures)

from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.tires.linear import LinearTire
from monitor.vehicle.excitation import excitation_axle_forces, excitation_axle_torques
from monitor.vehicle.fivedof import VX, VY, WF, WR, FiveDofInputs, FiveDofModel, R
from monitor.vehicle.integrate import Status, StopRule, simulate_batch
from monitor.vehicle.params import G


def slips(model, x, inputs):
    ev = model.evaluate_consistent(x, inputs)
    return ev.s_f, ev.s_r


def test_excitation_torques_split_and_validate():
    tf, tr = excitation_axle_torques([400.0, 1000.0], [0.5, 0.7])
    np.testing.assert_allclose(tf, [200.0, 700.0])
    np.testing.assert_allclose(tr, [-200.0, -300.0])
    np.testing.assert_allclose(np.abs(tf) + np.abs(tr), [400.0, 1000.0])
    fxf, fxr = excitation_axle_forces(640.0, 0.5, 0.32)
    assert fxf == pytest.approx(1000.0) and fxr == pytest.approx(-1000.0)
    with pytest.raises(ValueError):
        excitation_axle_torques(-1.0, 0.5)
    with pytest.raises(ValueError):
        excitation_axle_torques(100.0, 1.2)


def test_free_rolling_straight_keeps_zero_slip_and_speed(model):
    x0 = model.free_rolling_state(60 * KMH)
    res = simulate_batch(model, x0, FiveDofInputs(), n_steps=1000, stop=StopRule.never())
    s_f, s_r = slips(model, res.x_final, FiveDofInputs())
    assert abs(s_f[0]) < 1e-9 and abs(s_r[0]) < 1e-9
    assert res.x_final[0, VX] == pytest.approx(60 * KMH, abs=1e-9)
    assert abs(res.x_final[0, VY]) < 1e-12 and abs(res.x_final[0, R]) < 1e-12


def test_free_rolling_with_resistance_decelerates_by_closed_form(vehicle):
    car = dataclasses.replace(vehicle, drag_coefficient_area_m2=0.7, rolling_resistance=0.012)
    front, rear = axle_tire_models(TireConfig(), car)
    model = FiveDofModel(car, front, rear)
    v = 90 * KMH
    x0 = model.free_rolling_state(v)
    res = simulate_batch(model, x0, FiveDofInputs(), n_steps=250, stop=StopRule.never())
    s_f, s_r = slips(model, res.x_final, FiveDofInputs())
    # the road must slow the spinning wheels with the car: J w' = -Re Fx < 0
    # needs Fx > 0, a tiny driving slip (the wheels' inertia pushes the car)
    assert 0 < s_f[0] < 1e-3 and 0 < s_r[0] < 1e-3
    f_res = 0.5 * 1.2 * 0.7 * v * v + 0.012 * car.mass_kg * G
    m_eff = car.mass_kg + (model.front_inertia + model.rear_inertia) / car.wheel_radius_m**2
    dv = res.x_final[0, VX] - v
    assert dv == pytest.approx(-f_res / m_eff * 0.5, rel=0.01)


def test_front_drive_torque_accelerates_with_positive_front_slip(model, vehicle):
    tf = 800.0
    x0 = model.free_rolling_state(50 * KMH)
    u = FiveDofInputs(torque_front_nm=tf, mu=1.0)
    res = simulate_batch(model, x0, u, n_steps=500, stop=StopRule.never())  # 1 s
    s_f, s_r = slips(model, res.x_final, u)
    assert s_f[0] > 0.003  # traction slip on the driven axle
    assert -1e-3 < s_r[0] < 0  # the rear is dragged along, slightly braking
    # wheel equilibrium: acceleration of the car plus the two spinning axles
    m_eff = vehicle.mass_kg + (model.front_inertia + model.rear_inertia) / vehicle.wheel_radius_m**2
    a = (res.x_final[0, VX] - 50 * KMH) / 1.0
    assert a == pytest.approx(tf / vehicle.wheel_radius_m / m_eff, rel=0.01)


def test_left_steer_turns_left(model, vehicle):
    x0 = model.free_rolling_state(50 * KMH)
    u = FiveDofInputs(delta_rad=road_wheel(vehicle, 30.0), mu=1.0)
    res = simulate_batch(model, x0, u, n_steps=1000, stop=StopRule.never())
    ev = model.evaluate_consistent(res.x_final, u)
    assert res.x_final[0, R] > 0  # ISO 8855: yaw + left
    assert ev.alpha_f[0] < 0 and ev.alpha_r[0] < 0  # slip angles negative in a left turn
    assert ev.fy_f[0] > 0 and ev.fy_r[0] > 0  # lateral forces point left, opposing alpha
    ay = res.x_final[0, VX] * res.x_final[0, R]
    assert (ev.fy_f[0] * math.cos(u.delta_rad) + ev.fy_r[0]) / vehicle.mass_kg == pytest.approx(ay, rel=2e-3)


def test_rear_brake_lock_spins_at_55_kmh_but_not_at_30_straight(model, vehicle):
    """mu 0.5, T = 2400 Nm, b_f = 0.5: rear brake 1200 Nm, 95 % of the pure-slip
    peak. With 20 deg of steering-wheel angle at 55 km/h the combined slip
    leaves too little longitudinal grip: the rear wheels lock and the car
    spins. Straight ahead at 30 km/h the same split holds and a yaw
    disturbance of 5 deg/s dies out."""
    tf, tr = excitation_axle_torques(2400.0, 0.5)
    rule = StopRule(settle=False, rear_lock_max_s=math.inf)
    corner = simulate_batch(model, model.free_rolling_state(55 * KMH),
                            FiveDofInputs(road_wheel(vehicle, 20.0), tf, tr, 0.5), n_steps=1500, stop=rule)
    assert corner.status[0] in (Status.BETA_BOUND, Status.YAW_BOUND)
    _, s_r = slips(model, corner.x_final, FiveDofInputs(road_wheel(vehicle, 20.0), tf, tr, 0.5))
    assert s_r[0] < -0.9  # rear wheels locked
    assert corner.x_final[0, R] > math.radians(25)  # yaw rate ran away (steady state was ~6 deg/s)

    straight = simulate_batch(model, model.free_rolling_state(30 * KMH, r=math.radians(5.0)),
                              FiveDofInputs(0.0, tf, tr, 0.5), n_steps=1500, stop=rule)
    assert straight.status[0] == Status.HORIZON
    _, s_r = slips(model, straight.x_final, FiveDofInputs(0.0, tf, tr, 0.5))
    assert -0.1 < s_r[0] < -0.02  # braking hard, but on the stable branch
    assert abs(straight.x_final[0, R]) < math.radians(0.05)
    assert straight.max_abs_r_radps[0] == pytest.approx(math.radians(5.0), rel=0.05)


def test_brake_stops_but_never_reverses_a_wheel(model):
    x0 = model.free_rolling_state(20 * KMH)
    u = FiveDofInputs(torque_rear_nm=-3000.0, mu=0.3)
    res = simulate_batch(model, x0, u, n_steps=1000, record_every=5, stop=StopRule.never())
    wr = res.records[0, :, WR]
    assert np.nanmin(wr) >= 0.0
    assert wr[-1] * model.vehicle.wheel_radius_m < 0.05  # locked (creeps below the regularization speed)
    assert res.x_final[0, VX] < 20 * KMH


def test_mirror_symmetry_of_steering(model, vehicle):
    d = road_wheel(vehicle, 45.0)
    tf, tr = excitation_axle_torques(800.0, 0.4)
    x0 = model.free_rolling_state(70 * KMH, beta=math.radians(2.0), r=math.radians(-4.0), delta=d)
    x0m = x0.copy()
    x0m[:, [VY, R]] *= -1
    x0m[:, WF] = x0[:, WF]  # the front wheel-plane speed is even in (vy, r, delta) jointly
    both = np.vstack([x0, x0m])
    u = FiveDofInputs(np.array([d, -d]), tf, tr, 0.5)
    res = simulate_batch(model, both, u, n_steps=1500, record_every=50, stop=StopRule.never())
    a, b = res.records[0], res.records[1]
    np.testing.assert_allclose(b[:, [VY, R]], -a[:, [VY, R]], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b[:, [VX, WF, WR]], a[:, [VX, WF, WR]], rtol=1e-12)


def test_standstill_gives_finite_forces_and_zero_slip(model):
    x = np.zeros((3, 5))
    x[1, VY] = 0.2  # creeping sideways
    x[2, WF] = 0.5  # wheel turning, car at rest
    u = FiveDofInputs(delta_rad=0.3, torque_front_nm=200.0, torque_rear_nm=-200.0, mu=1.0)
    ev = model.evaluate_consistent(x, u)
    assert np.all(np.isfinite(ev.xdot))
    assert ev.s_f[0] == 0 and ev.s_r[0] == 0 and ev.alpha_f[0] == 0 and ev.alpha_r[0] == 0
    assert 0 < ev.s_f[2] <= 0.5 * 0.32 / 0.5 + 1e-12  # fades with the speeds below 0.5 m/s


def test_load_transfer_loop_is_solved(model, vehicle):
    x = model.free_rolling_state(50 * KMH)
    x[:, WF] *= 1.03  # driving slip
    x[:, WR] *= 0.97  # braking slip
    u = FiveDofInputs(mu=1.0)
    ax = model.solve_ax(x, u)
    ev = model.evaluate(x, u, ax)
    assert ev.ax[0] == pytest.approx(ax[0], abs=1e-9)
    fzf0, fzr0 = vehicle.static_axle_loads_n()
    transfer = vehicle.mass_kg * vehicle.cog_height_m * ax[0] / vehicle.wheelbase_m
    assert ev.fz_f[0] == pytest.approx(fzf0 - transfer) and ev.fz_r[0] == pytest.approx(fzr0 + transfer)
    assert ev.fz_f[0] + ev.fz_r[0] == pytest.approx(vehicle.mass_kg * G)


def test_numpy_model_takes_any_tire_model(vehicle):
    """The numpy path works with a non-kernel tire (linear) and gives the
    linear closed form: free rolling, small steer, steady yaw rate
    r = vx delta / (L + K_us vx^2)."""
    fzf, fzr = vehicle.static_axle_loads_n()
    front = LinearTire.from_stiffness(vehicle.slip_stiffness_front_n, vehicle.cornering_stiffness_front_npr, fzf)
    rear = LinearTire.from_stiffness(vehicle.slip_stiffness_rear_n, vehicle.cornering_stiffness_rear_npr, fzr)
    model = FiveDofModel(vehicle, front, rear)
    v = 40 * KMH
    d = 0.005
    res = simulate_batch(model, model.free_rolling_state(v), FiveDofInputs(delta_rad=d), n_steps=2500,
                         stop=StopRule.never(), backend="numpy")
    r_expected = v * d / (vehicle.wheelbase_m + vehicle.understeer_gradient() * v * v)
    assert res.x_final[0, R] == pytest.approx(r_expected, rel=2e-3)
