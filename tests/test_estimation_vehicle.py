"""The estimators against known inputs generated with the 5-DoF bicycle
model (monitor.vehicle): constant excitation torques, steady cornering and
a cornering excitation that saturates the rear axle. The signals carry the
default DBC's quantization and sensor noise (tests/pipeline_scenarios.py).

Figures asserted: axle forces within 5 % of the model's, speed
within 0.3 m/s while both axles are excited, beta error below 0.5 deg RMS
in steady cornering, sign and growth of beta when the rear axle saturates.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pipeline_scenarios import BRAKES, DRIVELINE, VEHICLE, const, ramp, signals, simulate, snapshots, tires, with_status

from monitor.busio.signals import SignalStatus
from monitor.estimation.bank import EstimatorBank
from monitor.estimation.config import EstimatorConfig


def run_bank(truth, cfg: EstimatorConfig | None = None, extra_values=None, **sig_kw):
    vals = signals(truth, **sig_kw)
    if extra_values:
        vals.update(extra_values)
    front, rear = tires()
    bank = EstimatorBank(VEHICLE, DRIVELINE, BRAKES, front, rear, cfg or EstimatorConfig(), 0.3)
    est = [bank.update(s) for s in snapshots(vals, truth.t)]
    names = est[0].__slots__ if hasattr(est[0], "__slots__") else ()
    return {n: np.array([getattr(e, n) for e in est], dtype=float) for n in names if not n.startswith("_")}


# -- constant excitation torques, straight ahead ------------------------------------
@pytest.fixture(scope="module")
def straight_excitation():
    # T = 1000 Nm, b_f = 0.5 on mu 0.8 from 2 s to 5 s, 60 Nm cruise torque
    on = lambda t: 2.0 <= t < 5.0  # noqa: E731
    return simulate(18.0, 6.0, propulsion=lambda t: 560.0 if on(t) else 60.0,
                    brake_rear=lambda t: 500.0 if on(t) else 0.0, mu=0.8)


def test_constant_torques_axle_forces_within_5_percent(straight_excitation):
    tr = straight_excitation
    e = run_bank(tr)
    w = tr.window(2.3, 4.95)  # after the torque step's filter transient
    for est, true in ((e["fx_front_n"], tr.fxf), (e["fx_rear_n"], tr.fxr),
                      (e["fz_front_n"], tr.fzf), (e["fz_rear_n"], tr.fzr)):
        assert np.max(np.abs(est[w] / true[w] - 1.0)) < 0.05
    assert np.all(e["fx_rear_n"][w] < 0) and np.all(e["fx_front_n"][w] > 0)
    # torques: the rear brake torque and the propulsion at the hubs
    assert np.allclose(e["brake_torque_rear_nm"][w], 500.0, rtol=1e-9)
    assert np.max(np.abs(e["propulsion_torque_nm"][w] / 560.0 - 1.0)) < 0.05


def test_constant_torques_speed_within_0_3_mps_while_both_axles_excited(straight_excitation):
    tr = straight_excitation
    e = run_bank(tr, ax_bias=0.1, friction=False)
    w = tr.window(2.0, 5.0)
    assert np.max(np.abs(e["vx_mps"][w] - tr.vx[w])) < 0.3
    # the raw rear wheels read slow (braked): the fusion is what makes it work
    assert np.min(tr.x[w, 4] * VEHICLE.wheel_radius_m - tr.vx[w]) < -0.1


def test_gear_inferred_when_no_gear_signal(straight_excitation):
    tr = straight_excitation
    e = run_bank(tr, gear_signal=False)
    w = tr.window(2.3, 4.95)
    assert np.all(e["gear_used"][w] == tr.gear)
    assert np.max(np.abs(e["fx_front_n"][w] / tr.fxf[w] - 1.0)) < 0.05


@pytest.mark.parametrize("mu,torque,bias", [(0.3, 1100.0, 0.4), (0.5, 1200.0, 0.5)])
def test_speed_on_low_friction_with_strong_excitation(mu, torque, bias):
    """Rear axle at ~70-80 % longitudinal utilization, front driven: both
    axles slip; mu unknown to the monitor (default 0.3), ax biased."""
    on = lambda t: 3.0 <= t < 6.0  # noqa: E731
    tr = simulate(20.0, 7.0, propulsion=lambda t: bias * torque + 60.0 if on(t) else 60.0,
                  brake_rear=lambda t: (1 - bias) * torque if on(t) else 0.0, mu=mu)
    e = run_bank(tr, ax_bias=-0.1, friction=False)
    w = tr.window(3.0, 6.0)
    assert np.max(np.abs(e["vx_mps"][w] - tr.vx[w])) < 0.3
    assert np.max(np.abs(e["fx_rear_n"][tr.window(3.3, 5.95)] / tr.fxr[tr.window(3.3, 5.95)] - 1)) < 0.05


# -- steady cornering -----------------------------------------------------------------
CORNERS = [(15.0, 2.0, 0.8), (25.0, 1.5, 1.0), (10.0, 4.0, 0.5)]


@pytest.fixture(scope="module", params=CORNERS, ids=lambda c: f"{c[0]:.0f}mps-{c[1]}deg-mu{c[2]}")
def corner(request):
    vx, deg, mu = request.param
    return simulate(vx, 8.0, delta=const(math.radians(deg)), propulsion=const(150.0), mu=mu)


def test_steady_cornering_lateral_forces_within_5_percent(corner):
    e = run_bank(corner)
    w = corner.window(2.0, 8.0)
    assert np.max(np.abs(e["fy_front_n"][w] / corner.fyf[w] - 1)) < 0.05
    assert np.max(np.abs(e["fy_rear_n"][w] / corner.fyr[w] - 1)) < 0.05
    assert np.all(e["fy_front_n"][w] > 0) and np.all(e["fy_rear_n"][w] > 0)  # left turn


@pytest.mark.parametrize("friction,ay_bias", [(True, 0.0), (True, 0.1), (False, 0.0)],
                         ids=["mu-known", "mu-known-ay-bias", "mu-unknown"])
def test_steady_cornering_beta_error_below_half_a_degree_rms(corner, friction, ay_bias):
    e = run_bank(corner, friction=friction, ay_bias=ay_bias)
    w = corner.window(2.0, 8.0)
    err = np.rad2deg(e["beta_rad"][w] - corner.beta[w])
    assert np.sqrt(np.mean(err**2)) < 0.5


@pytest.mark.parametrize("vx,deg,mu", [(7.4, 3.2, 0.3), (6.0, 4.5, 0.25), (12.0, 1.5, 0.3)],
                         ids=["7mps-mu0.3", "6mps-mu0.25", "12mps-mu0.3"])
@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
def test_beta_when_the_log_starts_in_a_low_friction_corner(vx, deg, mu, side):
    """A log that starts in steady cornering at low speed on low friction: at
    vy = 0 the rear slip angle lr r / vx lies past the peak of the force-slip
    curve (the linear range is a few tenths of a degree of slip wide per 0.1
    of mu), where a Kalman step jumps to the false root on the far side of
    the peak. The observer starts from the linear steady state and stays on
    the rising branch: beta within 0.5 deg from the first second on, and
    mirrored turns give mirrored estimates."""
    settle = simulate(vx, 6.0, delta=const(side * math.radians(deg)), propulsion=const(60.0), mu=mu)
    vx0, vy0, r0 = settle.x[-1, 0], settle.x[-1, 1], settle.x[-1, 2]
    tr = simulate(vx0, 4.0, delta=const(side * math.radians(deg)), propulsion=const(60.0), mu=mu,
                  beta0=math.atan2(vy0, vx0), r0=r0)
    assert abs(tr.ay[-1]) > 0.25 * mu * 9.81  # a real corner, in the linear range of the tires
    e = run_bank(tr)
    w = tr.window(1.0, 4.0)
    err = np.rad2deg(e["beta_rad"][w] - tr.beta[w])
    assert np.max(np.abs(err)) < 0.5
    assert np.all(np.abs(e["ay_bias_mps2"][w]) < 0.1)  # the bias did not absorb a wrong branch


def test_lateral_accelerometer_bias_is_learnt_while_the_tires_are_linear():
    tr = simulate(20.0, 8.0, delta=const(math.radians(0.5)), propulsion=const(100.0), mu=1.0)
    e = run_bank(tr, ay_bias=0.12)
    assert np.all(e["observer_weight"][tr.window(1.0, 8.0)] == 1.0)
    assert e["ay_bias_mps2"][-1] == pytest.approx(0.12, abs=0.02)


# -- the rear axle saturates ------------------------------------------------------------
@pytest.fixture(scope="module")
def rear_saturation():
    """Left turn at 15 m/s on mu 0.4; from 2 s the excitation ramps in over
    0.5 s to 600 Nm front / 1000 Nm rear brake: the rear saturates, locks and
    the car oversteers (beta grows negative)."""
    return simulate(15.0, 3.6, delta=const(math.radians(2.0)), propulsion=ramp(2.0, 2.5, 80.0, 680.0),
                    brake_rear=ramp(2.0, 2.5, 0.0, 1000.0), mu=0.4)


@pytest.mark.parametrize("friction", [True, False], ids=["mu-known", "mu-unknown"])
def test_beta_sign_and_growth_when_the_rear_saturates(rear_saturation, friction):
    tr = rear_saturation
    e = run_bank(tr, friction=friction)
    beta_t, beta_e = np.rad2deg(tr.beta), np.rad2deg(e["beta_rad"])
    # the rear saturates: its utilization reaches 1 (true forces, true mu)
    u_r = np.hypot(tr.fxr, tr.fyr) / (tr.mu * tr.fzr)
    i_sat = int(np.argmax(u_r > 0.97))
    assert 2.0 < tr.t[i_sat] < 2.6
    spin = (tr.t >= tr.t[i_sat]) & (np.abs(beta_t) <= 15.0)
    assert beta_t[spin][-1] < -10.0  # the model does spin
    big = spin & (np.abs(beta_t) > 0.5)
    assert np.all(np.sign(beta_e[big]) == np.sign(beta_t[big]))
    # growth: the estimate follows the true beta within 1 deg + 10 %
    assert np.all(np.abs(beta_e[spin] - beta_t[spin]) < 1.0 + 0.1 * np.abs(beta_t[spin]))
    # and grows: the estimate's change over the spin matches the truth's
    growth_t = beta_t[spin][-1] - beta_t[spin][0]
    growth_e = beta_e[spin][-1] - beta_e[spin][0]
    assert growth_e == pytest.approx(growth_t, rel=0.15)
    # speed stays within 0.3 m/s although both axles slip (the rear locks)
    assert np.max(np.abs(e["vx_mps"][spin] - tr.vx[spin])) < 0.3
    assert e["slip_rl"][spin].min() < -0.9


def test_measured_sideslip_is_used_when_mapped(corner):
    beta_meas = corner.beta + math.radians(0.3)  # a biased sensor: must show up in beta
    e = run_bank(corner, extra_values={"sideslip_angle": beta_meas})
    assert np.all(e["beta_measured"] == 1.0)
    assert np.allclose(e["beta_rad"], beta_meas)
    assert np.all(np.isfinite(e["beta_observer_rad"]))
    obs = run_bank(corner, cfg=EstimatorConfig(sideslip_source="observer"), extra_values={"sideslip_angle": beta_meas})
    assert np.all(obs["beta_measured"] == 0.0)
    assert np.allclose(obs["beta_rad"], obs["beta_observer_rad"])


def test_ground_speed_is_trusted_when_mapped(straight_excitation):
    tr = straight_excitation
    e = run_bank(tr, extra_values={"ground_speed": tr.vx + 0.2}, ax_bias=0.1)
    w = tr.window(1.0, 6.0)
    assert np.max(np.abs(e["vx_mps"][w] - (tr.vx[w] + 0.2))) < 0.08


def test_beta_after_a_spin_and_an_input_gap_starts_again_from_the_next_drive():
    """A daemon hears a spin (the rear locked, beta past -10 deg), then a silent bus (every input timed
    out, cycles by the timer every 10 ms), then a straight drive on another road: the observer must not
    carry the spin's vy into it. That vy puts the rear slip angle past the peak of the force-slip curve,
    where the correction is withheld: the estimate would stay near the spin's beta on a straight road."""
    spin = simulate(15.0, 3.6, delta=const(math.radians(2.0)), propulsion=ramp(2.0, 2.5, 80.0, 680.0),
                    brake_rear=ramp(2.0, 2.5, 0.0, 1000.0), mu=0.4)
    straight = simulate(8.3, 3.0, propulsion=const(60.0), mu=0.3)
    front, rear = tires()
    bank = EstimatorBank(VEHICLE, DRIVELINE, BRAKES, front, rear, EstimatorConfig(), 0.3)
    est = [bank.update(s) for s in snapshots(signals(spin), spin.t)]
    assert math.degrees(est[-1].beta_rad) < -8.0  # the spin left the observer far from zero
    gap = 100  # 1 s of cycles with every input timed out
    t_next = spin.t[-1] + 0.01 * (1 + np.arange(gap + len(straight.t)))
    drive = snapshots(signals(straight), t_next[gap:])
    silent = snapshots(signals(straight), t_next[:gap])
    for name in list(silent[0]):
        silent = with_status(silent, name, SignalStatus.TIMEOUT, 0)
    out = [bank.update(s) for s in [*silent, *drive]]
    assert all(math.isnan(e.beta_rad) for e in out[:gap])
    beta = np.rad2deg([e.beta_rad for e in out[gap:]])
    assert np.max(np.abs(beta - np.rad2deg(straight.beta))) < 0.5


def test_the_observer_tire_model_rolls_again_after_a_rear_wheel_lock():
    """The rear wheels lock for 1 s in a straight line on mu 0.3 (brake torque beyond the axle's
    grip), then roll again. The observer inverts its tire model for the slip of the estimated Fx,
    warm-started from the previous cycle; from a warm start at the force peak the inversion cannot
    move (the curve does not rise there). Once the wheels roll, its rear slip must return to the
    true slip and its model to the linear range (the slope d ay / d vy it had before the lock): a
    model left at the peak halves the correction and stops the accelerometer bias from being learnt."""
    tr = simulate(15.0, 4.0, brake_rear=lambda t: 1500.0 if 1.0 <= t < 2.0 else 0.0, propulsion=const(60.0), mu=0.3)
    slip_true = tr.x[:, 4] * VEHICLE.wheel_radius_m / tr.vx - 1.0
    assert slip_true[tr.window(1.5, 1.95)].max() < -0.9  # locked
    front, rear = tires()
    bank = EstimatorBank(VEHICLE, DRIVELINE, BRAKES, front, rear, EstimatorConfig(), 0.3)
    obs = bank.observer
    slip, slope = [], []
    for s in snapshots(signals(tr), tr.t):
        bank.update(s)
        slip.append(obs.slip_rear)
        slope.append(obs.ay_slope_1ps)
    slip, slope = np.array(slip), np.array(slope)
    before, after = tr.window(0.5, 0.95), tr.window(2.3, 4.0)
    assert np.min(slip[tr.window(1.2, 1.95)]) < -0.03  # the model saw the saturated axle
    assert np.max(np.abs(slip[after] - slip_true[after])) < 0.005
    assert np.all(np.abs(slope[after] / np.median(slope[before]) - 1.0) < 0.1)


def test_speed_after_an_input_gap_starts_again_from_the_wheels():
    """A drive at 30 km/h, a silent bus for 1 s (every input timed out, cycles by the timer), then a
    drive at 55 km/h: the speed filter did not follow the car through the gap, and predicting from the
    30 km/h it knew, every wheel of the next drive lies outside its innovation gate; it must start again
    from the wheels, and keep the accelerometer bias it learnt (0.1 m/s^2 here)."""
    first = simulate(8.3, 4.0, propulsion=const(60.0), mu=0.3)
    second = simulate(15.3, 3.0, propulsion=const(120.0), mu=0.3)
    front, rear = tires()
    bank = EstimatorBank(VEHICLE, DRIVELINE, BRAKES, front, rear, EstimatorConfig(), 0.3)
    [bank.update(s) for s in snapshots(signals(first, ax_bias=0.1), first.t)]
    bias = bank.speed.ax_bias_mps2
    assert bias == pytest.approx(0.1, abs=0.05)
    gap = 100
    t_next = first.t[-1] + 0.01 * (1 + np.arange(gap + len(second.t)))
    silent = snapshots(signals(second, ax_bias=0.1), t_next[:gap])
    for name in list(silent[0]):
        silent = with_status(silent, name, SignalStatus.TIMEOUT, 0)
    out = [bank.update(s) for s in [*silent, *snapshots(signals(second, ax_bias=0.1), t_next[gap:])]]
    assert all(math.isnan(e.vx_mps) for e in out[:gap])
    vx = np.array([e.vx_mps for e in out[gap:]])
    assert np.max(np.abs(vx - second.vx)) < 0.15
    assert bank.speed.ax_bias_mps2 == pytest.approx(bias, abs=0.02)
