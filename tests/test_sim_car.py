"""The simulated car end to end (monitor.sim.car): driver, manoeuvres,
excitation torques, loss of control from the true state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.sim.car import CarSetup, SimulatedCar
from monitor.sim.manoeuvres import ExcitationSchedule, constant_radius, step_steer, straight_ahead
from monitor.sim.sensors import SensorNoise

QUIET = CarSetup(noise=SensorNoise.none(), bus_jitter_s=0.0)
STRONG_REAR_BRAKE = ExcitationSchedule(torque_nm=1200.0, bias=0.3, start_s=4.0)


def _run(man, setup=QUIET, **kw) -> SimulatedCar:
    car = SimulatedCar(man, setup, **kw)
    car.run()
    return car


def test_straight_ahead_holds_speed_and_line():
    car = _run(straight_ahead(30.0, 1.0))
    tr = car.truth
    assert tr.column("vx_mps")[-1] == pytest.approx(30 / 3.6, abs=0.05)
    assert np.max(np.abs(tr.column("y_m"))) < 1e-9
    assert car.outcome()["stable"]


@pytest.mark.parametrize("speed,mu", [(30.0, 1.0), (55.0, 0.3)])
def test_constant_radius_driver_follows_the_circle(speed, mu):
    man = constant_radius(speed, mu)
    car = _run(man)
    e_y, e_psi, kappa = man.path.errors(*car.plant.pose)
    assert abs(e_y) < 0.1  # m off the circle after 12 s
    v = car.plant.vx
    assert car.plant.yaw_rate == pytest.approx(v * kappa, rel=0.02)
    ay = car.truth.column("ay_mps2")[-1]
    assert ay == pytest.approx(0.4 * mu * 9.81, rel=0.05)  # default radius: 0.4 mu g
    assert car.outcome()["stable"]


def test_step_steer_settles_at_the_requested_angle():
    man = step_steer(65.0, 1.0, steer_deg=30.0)
    car = _run(man)
    sw = car.truth.column("steering_wheel_angle_rad")
    t = car.truth.column("t_s")
    assert np.all(sw[t <= 2.0] == 0.0)
    assert sw[-1] == pytest.approx(math.radians(30.0))
    assert car.plant.yaw_rate > 0 and car.outcome()["stable"]


def test_excitation_torques_reach_the_axles():
    """+b_f T propulsive on the front axle (engine), -(1 - b_f) T braking on
    the rear (brakes), each split left/right."""
    exc = ExcitationSchedule(torque_nm=800.0, bias=0.5, start_s=3.0, ramp_s=0.3, hold_s=2.0)
    car = _run(straight_ahead(50.0, 1.0, exc, duration_s=7.0))
    tr = car.truth
    t = tr.column("t_s")
    hold = (t > 4.0) & (t < 5.3)
    before = (t > 2.0) & (t < 2.9)
    rear = tr.column("brake_torque_rl_nm")[hold]
    assert np.allclose(rear, 0.5 * 0.5 * 800.0, rtol=1e-3)
    assert np.allclose(tr.column("brake_torque_fl_nm")[hold], 0.0)
    front_gain = tr.column("front_axle_torque_nm")[hold].mean() - tr.column("front_axle_torque_nm")[before].mean()
    assert front_gain == pytest.approx(0.5 * 800.0, rel=0.1)  # the driver's speed loop trims a little
    assert np.all(tr.column("excitation_active")[hold] == 1.0)
    vx = tr.column("vx_mps")
    assert np.max(np.abs(vx[hold] - 50 / 3.6)) < 0.3  # b_f = 0.5 is force neutral
    assert car.outcome()["stable"]


def test_strong_rear_braking_spins_the_car_at_low_mu_while_cornering():
    car = _run(constant_radius(30.0, 0.3, excitation=STRONG_REAR_BRAKE))
    out = car.outcome()
    assert not out["stable"]
    assert 4.0 < out["loss_of_control_t"] < 5.5
    assert out["max_abs_beta_deg"] > 30.0  # it really spins
    assert np.min(car.truth.column("slip_ratio_rl")) < -0.9  # after the rear wheels lock


@pytest.mark.parametrize("man", [constant_radius(30.0, 1.0, excitation=STRONG_REAR_BRAKE),
                                 straight_ahead(30.0, 0.3, STRONG_REAR_BRAKE),
                                 straight_ahead(30.0, 1.0, STRONG_REAR_BRAKE)],
                         ids=["cornering_high_mu", "straight_low_mu", "straight_high_mu"])
def test_same_excitation_is_stable_at_high_mu_or_straight_ahead(man):
    out = _run(man).outcome()
    assert out["stable"]
    assert out["max_abs_beta_deg"] < 6.0


def test_controls_without_excitation_never_lose_control():
    for man in (straight_ahead(30.0, 0.3), constant_radius(30.0, 0.3), constant_radius(55.0, 0.3),
                step_steer(65.0, 0.3), step_steer(65.0, 1.0)):
        out = _run(man).outcome()
        assert out["stable"], man
        assert out["max_yaw_excess_degps"] < 0.5 * math.degrees(QUIET.criteria.yaw_excess_max)


@pytest.mark.parametrize("man", [constant_radius(30.0, 1.0, excitation=ExcitationSchedule(600.0, 0.4)),
                                 step_steer(65.0, 0.3, excitation=STRONG_REAR_BRAKE)],
                         ids=["constant_radius", "step_steer_spin"])
def test_left_and_right_manoeuvres_mirror(man):
    left = _run(man)
    right = _run(man.mirrored())
    tl, tr = left.truth, right.truth
    for col in ("yaw_rate_radps", "vy_mps", "y_m", "beta_rad", "steering_wheel_angle_rad"):
        a, b = tl.column(col), tr.column(col)
        scale = max(np.max(np.abs(a)), 1e-3)
        np.testing.assert_allclose(a, -b, atol=1e-6 * scale)
    np.testing.assert_allclose(tl.column("vx_mps"), tr.column("vx_mps"), atol=1e-6)
    assert left.outcome()["stable"] == right.outcome()["stable"]
    if not left.outcome()["stable"]:
        assert left.outcome()["loss_of_control_t"] == pytest.approx(right.outcome()["loss_of_control_t"], abs=1e-9)


def test_gearbox_shifts_up_while_accelerating():
    man = straight_ahead(100.0, 1.0, duration_s=20.0)
    setup = QUIET
    car = SimulatedCar(man, setup)
    car.plant.reset(30 / 3.6)  # start slower than the target: the driver accelerates
    car.powertrain.gearbox.reset(30 / 3.6 / car.setup.plant.vehicle.wheel_radius_m)
    car.driver.reset(0.0, 0.0)
    car.run()
    gear = car.truth.column("gear")
    assert gear[0] <= 3 and gear[-1] >= 6
    assert np.all(np.diff(gear) >= 0)
    rpm = car.truth.column("engine_speed_radps") * 60 / (2 * math.pi)
    t = car.truth.column("t_s")
    assert np.all(rpm[t > 1.0] < car.setup.plant.powertrain.upshift_rpm * 1.3)
    assert car.plant.vx == pytest.approx(100 / 3.6, abs=1.0)
