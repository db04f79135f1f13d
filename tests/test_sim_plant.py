"""Physics of the simulator's two-track plant (monitor.sim.plant_*)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from monitor.sim import plant_kernel as K
from monitor.sim.plant_params import G, PlantParams
from monitor.sim.plant_tires import plant_tire_models
from monitor.sim.plant_twotrack import PlantInputs, TwoTrackPlant
from monitor.tires.config import TireConfig
from monitor.tires.factory import wheel_tire_models


def _ideal_params(**vehicle_changes) -> PlantParams:
    """No drag, no rolling resistance: free rolling is exactly slip-free."""
    p = PlantParams()
    return p.with_vehicle(drag_coefficient_area_m2=0.0, rolling_resistance=0.0, **vehicle_changes)


@pytest.fixture(scope="module")
def ideal_plant():
    p = _ideal_params()
    return TwoTrackPlant(p, plant_tire_models(p))


def _axle_stiffness(p: PlantParams) -> tuple[float, float]:
    """Plant axle cornering stiffnesses (two wheels at the static load) [N/rad]."""
    front, rear = plant_tire_models(p)
    fzf, _, fzr, _ = p.static_wheel_loads_n()
    return 2 * float(front.cornering_stiffness(fzf)), 2 * float(rear.cornering_stiffness(fzr))


def test_free_rolling_has_no_slip(ideal_plant):
    plant = ideal_plant
    p = plant.params
    plant.reset(15.0, engine_torque=0.0)
    gear_ratio = p.driveline.total_ratio(5)
    rec = plant.advance(PlantInputs(0.0, 0.0, gear_ratio), 2.0)
    assert np.all(np.abs(rec.slip_ratio) < 1e-9)
    assert np.all(np.abs(rec.slip_angle) < 1e-12)
    assert abs(plant.vx - 15.0) < 1e-9
    np.testing.assert_allclose(plant.wheel_speeds * p.vehicle.wheel_radius_m, 15.0, rtol=1e-9)


def test_rolling_resistance_gives_small_braking_slip():
    p = PlantParams()  # drag and rolling resistance on
    plant = TwoTrackPlant(p, plant_tire_models(p))
    plant.reset(15.0)
    rec = plant.advance(PlantInputs(0.0, 0.0, p.driveline.total_ratio(5)), 1.0)
    s = rec.slip_ratio[-1]
    assert np.all(s < 0) and np.all(s > -2e-3)
    assert plant.vx < 15.0


def test_load_transfer_sums_to_weight_and_balances_moments(ideal_plant):
    p = ideal_plant.params
    v = p.vehicle
    m, h = v.mass_kg, v.cog_height_m
    aux = np.empty(K.N_AUX)
    inp = np.zeros(K.N_INPUT)
    inp[K.I_MU:K.I_MU + 4] = 1.0
    for ax, ay in [(0.0, 0.0), (2.0, 0.0), (-4.0, 3.0), (1.0, -5.0), (-1.5, 4.5)]:
        state = np.zeros(K.N_STATE)
        state[K.S_VX] = 20.0
        state[K.S_AXF], state[K.S_AYF] = ax, ay
        K.evaluate(state, 0.0, inp, ideal_plant._par, ideal_plant._coef, aux)
        fz = aux[K.A_FZ:K.A_FZ + 4]
        xs = np.array([v.lf_m, v.lf_m, -v.lr_m, -v.lr_m])
        ys = np.array([v.track_front_m, -v.track_front_m, v.track_rear_m, -v.track_rear_m]) / 2
        assert fz.sum() == pytest.approx(m * G, rel=1e-12)
        assert (fz * xs).sum() == pytest.approx(-m * h * ax, abs=1e-6)  # pitch: braking loads the front
        assert (fz * ys).sum() == pytest.approx(-m * h * ay, abs=1e-6)  # roll: a left turn loads the right
        d_front = (fz[1] - fz[0]) / 2 * v.track_front_m
        assert d_front == pytest.approx(p.roll_stiffness_front_fraction * m * h * ay, abs=1e-6)


def test_steady_cornering_matches_bicycle_yaw_gain():
    """Linear range (ay ~ 0.1 g): r / delta = vx / (L + K_us vx^2) with K_us
    from the plant's own axle cornering stiffnesses."""
    p = _ideal_params()
    v = p.vehicle
    cf, cr = _axle_stiffness(p)
    k_us = v.mass_kg / v.wheelbase_m * (v.lr_m / cf - v.lf_m / cr)
    speed = 20.0
    delta = (v.wheelbase_m + k_us * speed**2) * 1.0 / speed**2  # ay = 1 m/s^2
    plant = TwoTrackPlant(p, plant_tire_models(p))
    plant.reset(speed)
    sw = delta * v.steering_ratio
    plant.advance(PlantInputs(sw, 0.0, p.driveline.total_ratio(6)), 0.5)  # steer in over 0.5 s
    rec = plant.advance(PlantInputs(sw, 0.0, p.driveline.total_ratio(6)), 4.0)
    vx = rec.vx[-1]
    r_expected = vx * delta / (v.wheelbase_m + k_us * vx**2)
    assert k_us > 0  # the plant understeers
    assert rec.yaw_rate[-1] == pytest.approx(r_expected, rel=0.02)
    assert abs(rec.yaw_acceleration[-1]) < 1e-3  # settled
    # side slip of the linear model: beta = lr/R - m lf vx^2 / (Cr L R)
    curvature = rec.yaw_rate[-1] / vx
    beta_lin = curvature * (v.lr_m - v.mass_kg * v.lf_m * vx**2 / (cr * v.wheelbase_m))
    assert math.atan2(rec.vy[-1], vx) == pytest.approx(beta_lin, abs=math.radians(0.05))


def test_signs_of_a_left_turn():
    p = _ideal_params()
    plant = TwoTrackPlant(p, plant_tire_models(p))
    plant.reset(15.0)
    rec = plant.advance(PlantInputs(math.radians(30), 0.0, p.driveline.total_ratio(5)), 2.0)
    assert rec.yaw_rate[-1] > 0 and rec.ay[-1] > 0  # yaw left, ay to the left
    assert np.all(rec.slip_angle[-1, :2] < 0) and np.all(rec.fy[-1, :2] > 0)  # Fy opposes alpha
    assert np.all(rec.slip_angle[-1, 2:] < 0) and np.all(rec.fy[-1, 2:] > 0)
    assert rec.fz[-1, 1] > rec.fz[-1, 0] and rec.fz[-1, 3] > rec.fz[-1, 2]  # outer (right) wheels loaded


def test_mirror_symmetry_of_the_plant():
    p = PlantParams()
    a = TwoTrackPlant(p, plant_tire_models(p))
    b = TwoTrackPlant(p, plant_tire_models(p))
    for plant in (a, b):
        plant.reset(18.0)
    brake = (0.0, 0.0, 300.0, 300.0)
    ra = a.advance(PlantInputs(math.radians(60), 80.0, p.driveline.total_ratio(5), brake, (0.5,) * 4), 3.0)
    rb = b.advance(PlantInputs(math.radians(-60), 80.0, p.driveline.total_ratio(5), brake, (0.5,) * 4), 3.0)
    np.testing.assert_allclose(ra.yaw_rate, -rb.yaw_rate, atol=1e-9)
    np.testing.assert_allclose(ra.vy, -rb.vy, atol=1e-9)
    np.testing.assert_allclose(ra.vx, rb.vx, atol=1e-9)
    np.testing.assert_allclose(ra.y, -rb.y, atol=1e-8)
    np.testing.assert_allclose(ra.fz[:, [0, 1, 2, 3]], rb.fz[:, [1, 0, 3, 2]], atol=1e-6)
    np.testing.assert_allclose(ra.wheel_speed[:, [0, 1, 2, 3]], rb.wheel_speed[:, [1, 0, 3, 2]], atol=1e-9)


def test_rear_brake_beyond_friction_locks_the_rear_wheels():
    p = PlantParams()
    plant = TwoTrackPlant(p, plant_tire_models(p))
    plant.reset(10.0)
    rec = plant.advance(PlantInputs(0.0, 0.0, p.driveline.total_ratio(3), (0.0, 0.0, 600.0, 600.0), (0.3,) * 4), 1.0)
    assert np.all(rec.slip_ratio[-1, 2:] < -0.99)  # locked
    assert np.all(np.abs(rec.slip_ratio[-1, :2]) < 0.01)  # fronts roll
    assert np.all(np.isfinite(rec.data))
    fz_r = rec.fz[-1, 2:]
    # a locked wheel slides at the locked-wheel friction: below the peak, positive
    assert np.all(-rec.fx[-1, 2:] < 0.3 * 1.1 * fz_r) and np.all(-rec.fx[-1, 2:] > 0.3 * 0.5 * fz_r)


def test_plant_tires_differ_from_the_monitors():
    p = PlantParams()
    monitor_front, _ = wheel_tire_models(TireConfig(), p.vehicle, model="magic_formula")
    plant_front, _ = plant_tire_models(p)
    fz = p.static_wheel_loads_n()[0]
    assert float(plant_front.cornering_stiffness(fz)) == pytest.approx(
        p.tires.cornering_stiffness_scale * float(monitor_front.cornering_stiffness(fz)), rel=1e-6)
    assert float(plant_front.slip_stiffness(fz)) == pytest.approx(
        p.tires.slip_stiffness_scale * float(monitor_front.slip_stiffness(fz)), rel=1e-6)
    alpha = np.radians(np.linspace(0, 30, 301))
    peak_plant = np.max(np.abs(plant_front.fy_pure(alpha, 1.5 * fz, 1.0)))
    peak_monitor = np.max(np.abs(monitor_front.fy_pure(alpha, 1.5 * fz, 1.0)))
    # lower friction scale and load-degressive peak: 0.97 * (1 - 0.08 * 0.5)
    assert peak_plant / peak_monitor == pytest.approx(0.97 * (1 - 0.08 * 0.5), rel=0.01)


def _reference_case(case: str, p: PlantParams):
    if case == "brake_mu1":
        return 20.0, math.radians(40), 0.0, p.driveline.total_ratio(6), (500, 500, 400, 400), 1.0
    if case == "lock_mu03":
        return 12.0, math.radians(20), 40.0, p.driveline.total_ratio(3), (0, 0, 500, 500), 0.3
    return 5.0, math.radians(90), 300.0, p.driveline.total_ratio(1), (0, 0, 0, 0), 0.5


def _kernel_error(case: str, step_s: float, horizon: float = 0.8):
    """(kernel state - Radau state) after ``horizon`` s, and the record."""
    p = replace(PlantParams(), step_s=step_s)
    plant = TwoTrackPlant(p, plant_tire_models(p))
    speed, sw, te, ratio, tb, mu = _reference_case(case, p)
    plant.reset(speed, steering_wheel_angle=sw)
    x0 = plant.state.copy()
    inp = np.zeros(K.N_INPUT)
    inp[K.I_SW0] = inp[K.I_SW1] = sw
    inp[K.I_TE_CMD] = te
    inp[K.I_RATIO] = ratio
    inp[K.I_TB_CMD:K.I_TB_CMD + 4] = tb
    inp[K.I_MU:K.I_MU + 4] = mu
    sol = solve_ivp(lambda t, x: K.derivatives(x, inp, plant._par, plant._coef), (0.0, horizon), x0,
                    method="Radau", rtol=1e-9, atol=1e-10)
    assert sol.success
    rec = plant.advance(PlantInputs(sw, te, ratio, tb, (mu,) * 4), horizon)
    return plant.state - sol.y[:, -1], rec


@pytest.mark.parametrize("case", ["brake_mu1", "lock_mu03", "drive_gear1"])
def test_wheel_dynamics_against_stiff_reference_solver(case):
    """The 1 ms step (linearly implicit wheels, semi-implicit Euler body)
    against scipy's Radau on the continuous right-hand side: braking near the
    limit, rear lock-up at mu 0.3, and wheel spin in first gear at 5 m/s."""
    err, rec = _kernel_error(case, 1e-3)
    assert abs(err[K.S_VX]) < 0.03  # m/s after 0.8 s of hard braking / traction
    assert abs(err[K.S_VY]) < 0.02
    assert abs(err[K.S_R]) < 0.003
    assert np.max(np.abs(err[K.S_W:K.S_W + 4])) < 0.1  # rad/s (wheel speeds 15..60 rad/s)
    if case == "lock_mu03":
        assert np.all(rec.slip_ratio[-1, 2:] < -0.99)
    if case == "drive_gear1":
        assert np.all(rec.slip_ratio[-1, :2] > 0.01)  # driven front wheels slip forward


def test_integration_converges_at_first_order():
    e1, _ = _kernel_error("brake_mu1", 1e-3)
    e2, _ = _kernel_error("brake_mu1", 5e-4)
    for idx in (K.S_VX, K.S_R, K.S_W + 2):
        assert abs(e2[idx]) < 0.6 * abs(e1[idx])


def test_reset_rejects_bad_block_length(ideal_plant):
    ideal_plant.reset(10.0)
    with pytest.raises(ValueError, match="whole number"):
        ideal_plant.advance(PlantInputs(0.0, 0.0, 10.0), 0.0105)
