"""Friction from the tires' force-slip data (monitor.estimation.friction):
closed forms on the monitor's own tire model, mirrored inputs, a wrong sign,
a wrong unit, a sliding axle, the belief with its hold, and the lower bound
never above the plant's true mu (hypothesis, on the simulator's tires)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from monitor.estimation.config import FrictionEstimatorConfig
from monitor.estimation.friction import FrictionBelief, TireFriction, TireFrictionEstimator, lower_bound, observability
from monitor.sim.plant_params import PlantParams
from monitor.sim.plant_tires import plant_tire_models
from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.vehicle.params import G, VehicleParams

V = VehicleParams()
FRONT, REAR = axle_tire_models(TireConfig(), V)
FZF, FZR = V.static_axle_loads_n()
CFG = FrictionEstimatorConfig()
VX = 15.0


@pytest.fixture(scope="module")
def make():
    def new(cfg: FrictionEstimatorConfig = CFG) -> TireFrictionEstimator:
        return TireFrictionEstimator(V, FRONT, REAR, cfg)
    return new


def _rear_data(s, alpha, mu, fz=FZR):
    """Rear-axle forces of the monitor's model at (s, alpha), the front free
    rolling and unloaded of forces (so only the rear informs)."""
    fx, fy = REAR.forces(s, alpha, fz, mu)
    return float(fx), float(fy)


def _run(est, s_r, alpha_r, fx_r, fy_r, fz_r=FZR, cycles=20, dt=0.01, t0=0.0, excited=True):
    """Feed the same rear-axle state for ``cycles`` cycles: wheel speed from
    the slip ratio, vy from the slip angle at r = 0 (alpha_r = atan(vy / vx))."""
    vy = VX * math.tan(alpha_r)
    # s = (w Re - v) / |w Re| (traction) or / |v| (braking)
    w_re = VX / (1.0 - s_r) if s_r > 0 else VX * (1.0 + s_r)
    wr = w_re / V.wheel_radius_m
    wf = VX / V.wheel_radius_m
    res = None
    for k in range(cycles):
        res = est.step(t0 + k * dt, 0.0, 0.0, FZF, fx_r, fy_r, fz_r, wf, wr, VX, vy, 0.0, 0.0, excited)
    return res


@pytest.mark.parametrize("mu", [0.3, 0.5, 1.0])
def test_saturated_braking_gives_the_model_mu(make, mu):
    """Closed form: forces of the monitor's own model well past its peak
    (the peak braking slip is about 0.03 at mu 0.3, 0.1 at mu 1) give back
    its mu."""
    s = -0.25
    alpha = math.radians(-1.0)
    fx, fy = _rear_data(s, alpha, mu)
    res = _run(make(), s, alpha, fx, fy)
    assert res.valid and res.mu == pytest.approx(mu, abs=0.02)
    assert res.sigma < CFG.sigma_max
    assert res.slip_rear == pytest.approx(s, abs=1e-9) and res.alpha_rear_rad == pytest.approx(alpha, abs=1e-9)


def test_mirrored_inputs_give_the_same_mu(make):
    """Left and right turns (alpha, Fy and vy mirrored) and braking against
    traction (s and Fx mirrored) are the same friction."""
    mu, s, alpha = 0.4, -0.15, math.radians(2.0)
    fx, fy = _rear_data(s, alpha, mu)
    left = _run(make(), s, alpha, fx, fy)
    right = _run(make(), s, -alpha, fx, -fy)
    assert left.valid and right.valid
    assert left.mu == pytest.approx(right.mu, abs=1e-6)
    # traction: the model's own force at +s (the Magic Formula is not odd in s; use its value)
    fx_t, fy_t = _rear_data(-s, alpha, mu)
    trac = _run(make(), -s, alpha, fx_t, fy_t)
    assert trac.valid and trac.mu == pytest.approx(mu, abs=0.02)


def test_linear_range_gives_no_estimate_never_a_made_up_one(make):
    """Weak excitation: the force-slip data are the same for any mu above a
    few tenths, so there is no estimate (NaN, infinite sigma)."""
    for mu in (0.3, 1.0):
        s = -0.002
        fx, fy = _rear_data(s, 0.0, mu)
        res = _run(make(), s, 0.0, fx, fy)
        assert not res.valid and math.isnan(res.mu) and math.isnan(res.mu_any)
        assert res.sigma == math.inf
        assert 0.0 <= res.lower_bound < mu


@pytest.mark.parametrize("comp", [0, 1])
@pytest.mark.parametrize("mu", [0.3, 0.5, 1.0])
def test_half_the_capacity_is_too_weak_to_tell(mu, comp):
    """At 0.5 and 0.7 of the peak force the force at the measured slip
    changes with mu by less than its errors (dF/dmu about 0.09 Fz at 0.5):
    no bounded sigma, on braking and on cornering alike. At the peak the
    same equations give the road's mu within a sigma below sigma_max."""
    for u in (0.5, 0.7):
        m, sigma = observability(REAR, FZR, mu, u, comp)
        assert sigma > CFG.sigma_max, (mu, comp, u, sigma)
    m, sigma = observability(REAR, FZR, mu, 1.0, comp)
    assert m == pytest.approx(mu, abs=0.01)
    # at the peak: braking always, cornering from mu 0.5 (on 0.3 the slip angle's 0.6 deg error is a
    # quarter of the peak's slip angle: mu 0.3 +- 0.16)
    assert sigma <= CFG.sigma_max or (comp == 1 and mu < 0.5 and sigma <= 2 * CFG.sigma_max), sigma


@pytest.mark.parametrize("stiffness_error", [-0.08, 0.08])
@pytest.mark.parametrize("comp", [0, 1])
@pytest.mark.parametrize("mu", [0.3, 0.5, 1.0])
def test_a_stiffness_error_is_covered_by_the_sigma(mu, comp, stiffness_error):
    """A road tire 8 % stiffer or softer than the model (the simulator's
    plant: slip stiffness +8 %, cornering stiffness -7 %) moves the point
    estimate far off in the linear range (mu 0.3 read as up to 1.4); wherever
    the sigma is small enough to publish, the estimate is within 0.1 of the
    road's mu, and the error stays inside two sigma everywhere."""
    for u in np.linspace(0.3, 1.0, 15):
        m, sigma = observability(REAR, FZR, mu, float(u), comp, stiffness_error=stiffness_error)
        if sigma <= CFG.sigma_max:
            assert abs(m - mu) <= 0.1, (u, m, sigma)
        if m == m and sigma < math.inf:
            assert abs(m - mu) <= 2.0 * sigma + 0.01, (u, m, sigma)
    far, _ = observability(REAR, FZR, 0.3, 0.6, 0, stiffness_error=0.08)
    assert far > 0.4  # the linear range would give a made-up value without the sigma


def test_speed_uncertainty_widens_the_estimate(make):
    """The slip ratio's error includes the speed estimate's (sigma_vx / vx):
    the same saturated braking data with a speed sigma of 0.5 m/s at 15 m/s
    (a slip error of 0.033) leave a wider sigma than with a precise speed,
    past the peak too (where the force changes little with the slip)."""
    s, alpha, mu = -0.06, 0.0, 0.5
    fx, fy = _rear_data(s, alpha, mu)
    vy = 0.0
    w_rear = VX * (1.0 + s) / V.wheel_radius_m
    sharp, blurred = make(), make()
    for k in range(20):
        a = sharp.step(k * 0.01, 0.0, 0.0, FZF, fx, fy, FZR, VX / V.wheel_radius_m, w_rear, VX, vy, 0.0, 0.0,
                       vx_sigma_mps=0.01)
        b = blurred.step(k * 0.01, 0.0, 0.0, FZF, fx, fy, FZR, VX / V.wheel_radius_m, w_rear, VX, vy, 0.0, 0.0,
                         vx_sigma_mps=0.5)
    assert a.mu_rear == pytest.approx(mu, abs=0.02) and a.sigma_rear < CFG.sigma_max
    # a slip error of half the slip: the slip it leaves cannot carry the force at any mu up to mu_max
    assert b.sigma_rear > a.sigma_rear + 0.01 and not b.valid
    nan = make().step(0.0, 0.0, 0.0, FZF, fx, fy, FZR, VX / V.wheel_radius_m, w_rear, VX, vy, 0.0, 0.0,
                      vx_sigma_mps=math.nan)
    assert math.isnan(nan.mu_rear) or nan.sigma_rear == math.inf  # an unknown speed error: no estimate


def test_wrong_sign_force_gives_no_estimate(make):
    """A braking slip with a propelling force (a sign error in the brake or
    torque chain) is not data of any mu: no estimate."""
    s, alpha, mu = -0.03, 0.0, 0.3
    fx, _ = _rear_data(s, alpha, mu)
    res = _run(make(), s, alpha, -fx, 0.0)
    assert math.isnan(res.mu_rear) and not res.valid
    # the two-axle fit, its slip offset free, is left with the lower bound's information (no mu below what
    # the force needs): never a mismatch with the road's mu
    assert math.isnan(res.mu_any) or res.mu_any + CFG.mismatch_sigmas * res.sigma > 1.0
    # and a lateral force pushing the same way as the slip angle
    alpha = math.radians(3.0)
    _, fy = _rear_data(0.0, alpha, mu)
    res = _run(make(), 0.0, alpha, 0.0, -fy)
    assert math.isnan(res.mu_any)


def test_wrong_unit_would_be_caught(make):
    """The same saturated data with the slip angle in degrees, or the axle
    load per wheel, do not give back the model's mu: the estimator's SI
    inputs matter (the closed-form test above holds only in SI)."""
    mu, s, alpha = 0.5, -0.01, math.radians(8.0)
    fx, fy = _rear_data(s, alpha, mu)
    right = _run(make(), s, alpha, fx, fy)
    assert right.valid and right.mu == pytest.approx(mu, abs=0.03)
    est = make()
    deg = est.step(0.0, 0.0, 0.0, FZF, fx, fy, FZR, VX / V.wheel_radius_m, VX * (1 + s) / V.wheel_radius_m, VX,
                   VX * math.tan(math.degrees(alpha)), 0.0, 0.0)
    assert not deg.mu_rear == pytest.approx(mu, abs=0.1)
    half = _run(make(), s, alpha, fx, fy, fz_r=0.5 * FZR)
    assert not half.mu_any == pytest.approx(mu, abs=0.1)


def test_sliding_axle_fx_is_not_a_transmitted_force(make):
    """Locked rear wheels (s = -1): the brake torque's Fx = -Tb / Re
    overstates the road's force (the wheel stands still); the estimator
    leaves the axle's longitudinal channel and its Fx in the bound out."""
    mu = 0.3
    fx_true, fy_true = _rear_data(-1.0, math.radians(2.0), mu)
    fx_torque = -3.0 * FZR * mu  # 700 Nm of brake on a locked axle: far above what the road gives
    res = _run(make(), -1.0, math.radians(2.0), fx_torque, fy_true)
    assert res.lower_bound_rear <= mu
    assert res.lower_bound_rear == pytest.approx(
        lower_bound(math.nan, fy_true, FZR, CFG.bound_fx_n, CFG.bound_fy_n, CFG.bound_force_rel,
                    make().k_peak_rear * (1 + CFG.peak_margin), CFG.bound_fz_rel), rel=1e-9)
    rolling = _run(make(), -0.2, math.radians(2.0), fx_torque, fy_true)
    assert rolling.lower_bound_rear > mu  # the same force on a rolling axle would claim more than the road has
    assert abs(fx_true) < abs(fx_torque)


def _split_axle(mu, s_light, s_heavy, alpha):
    """Rear-axle forces of two wheels of the monitor's model at their own slip
    ratios, the light one at FZR / 2 - dFz, the heavy one at FZR / 2 + dFz
    with dFz = (1 - phi_f) h |Fy| / t, the rear's share of the load transfer
    of the body's lateral force (the front axle carries none here: Fy is the
    rear's; a wheel at load fz_w: half the axle model at 2 fz_w); the light
    wheel on the side the lateral force points to. A fixed point in dFz (it
    depends on Fy)."""
    dfz = 0.0
    for _ in range(30):
        fx_l, fy_l = REAR.forces(s_light, alpha, FZR - 2 * dfz, mu)
        fx_h, fy_h = REAR.forces(s_heavy, alpha, FZR + 2 * dfz, mu)
        fx, fy = 0.5 * float(fx_l + fx_h), 0.5 * float(fy_l + fy_h)
        dfz = (1.0 - CFG.load_transfer_front_share) * V.cog_height_m * abs(fy) / V.track_rear_m
    return fx, fy


def test_split_rear_wheels_are_read_one_by_one(make):
    """Braked in a corner, the light rear wheel is past its peak (s -0.15)
    while the heavy one rolls below it (s -0.04): with each wheel at its own
    slip and load the rear channels give the road's mu; read at the axle's
    mean slip on one wheel (the wheels' slips unknown) they read it far too
    low, and with the wheels swapped (the light one rolling) not the same."""
    mu, alpha = 0.7, math.radians(-1.5)  # alpha < 0: Fy > 0, to the left, the left (rl) wheel light
    fx, fy = _split_axle(mu, -0.15, -0.04, alpha)
    assert fy > 0
    s_mean = 0.5 * (-0.15 - 0.04)
    vy = VX * math.tan(alpha)
    wr = VX * (1.0 + s_mean) / V.wheel_radius_m
    wf = VX / V.wheel_radius_m

    def feed(slip_rl, slip_rr):
        est, res = make(), None
        for k in range(20):
            res = est.step(k * 0.01, 0.0, 0.0, FZF, fx, fy, FZR, wf, wr, VX, vy, 0.0, 0.0, True,
                           slip_rl=slip_rl, slip_rr=slip_rr)
        return res

    split = feed(-0.15, -0.04)
    assert split.mu_rear == pytest.approx(mu, abs=0.03), split.mu_rear
    assert split.mu_any == pytest.approx(mu, abs=0.03)
    mean = feed(math.nan, math.nan)
    assert mean.mu_rear < mu - 0.1, mean.mu_rear
    swapped = feed(-0.04, -0.15)  # the heavy wheel past its peak instead: another axle force
    assert not swapped.mu_rear == pytest.approx(split.mu_rear, abs=0.02)


def test_no_axle_force_while_a_wheel_slides_and_just_after(make):
    """One rear wheel locked (s -0.6), the other rolling: the axle's Fx is
    not a transmitted force (lower bound from Fy only); once both roll
    again, neither Fx nor Fy counts for slide_hold_s (their estimates trail
    the recovering wheel), then both do."""
    est = make()
    fx, fy = -0.6 * FZR, 0.3 * FZR
    wf = VX / V.wheel_radius_m
    hold_cycles = int(round(CFG.slide_hold_s / 0.01))
    t = 0.0
    res = None
    for _ in range(10):  # the left wheel locked
        res = est.step(t, 0.0, 0.0, FZF, fx, fy, FZR, wf, VX * 0.7 / V.wheel_radius_m, VX, 0.0, 0.0, 0.0, True,
                       slip_rl=-0.6, slip_rr=-0.02)
        t += 0.01
    lb_fy = lower_bound(math.nan, fy, FZR, CFG.bound_fx_n, CFG.bound_fy_n, CFG.bound_force_rel,
                        est.k_peak_rear * (1 + CFG.peak_margin), CFG.bound_fz_rel)
    assert res.lower_bound_rear == pytest.approx(lb_fy, rel=1e-9)
    wr = VX * 0.97 / V.wheel_radius_m
    lbs = []
    for _ in range(hold_cycles + 5):  # rolling again
        lbs.append(est.step(t, 0.0, 0.0, FZF, fx, fy, FZR, wf, wr, VX, 0.0, 0.0, 0.0, True,
                            slip_rl=-0.03, slip_rr=-0.03).lower_bound_rear)
        t += 0.01
    assert all(x == 0.0 for x in lbs[:hold_cycles - 1])
    lb_both = lower_bound(fx, fy, FZR, CFG.bound_fx_n, CFG.bound_fy_n, CFG.bound_force_rel,
                          est.k_peak_rear * (1 + CFG.peak_margin), CFG.bound_fz_rel)
    assert lbs[-1] == pytest.approx(lb_both, rel=1e-9) and lb_both > lb_fy


def test_peak_ratio_of_the_magic_formula():
    est = TireFrictionEstimator(V, FRONT, REAR, CFG)
    assert est.k_peak_rear == pytest.approx(1.10, abs=0.01)  # the default tire: Dy / Fz about 1.10


def test_estimate_fades_without_new_data(make):
    est = make()
    s, alpha, mu = -0.15, 0.0, 0.3
    fx, fy = _rear_data(s, alpha, mu)
    assert _run(est, s, alpha, fx, fy).valid
    later = _run(est, 0.0, 0.0, 0.0, 0.0, cycles=200, t0=1.0, excited=False)
    assert not later.valid and math.isnan(later.mu)  # the excitation is over
    est = make()
    assert _run(est, s, alpha, fx, fy).valid
    # free rolling with the excitation still flagged: the fit forgets within a few of its time constants
    later = _run(est, 0.0, 0.0, 0.0, 0.0, cycles=int(5 * CFG.fit_tau_s / 0.01), t0=1.0)
    assert not later.valid and math.isnan(later.mu)


def _tf(mu_any, sigma, lb=0.0) -> TireFriction:
    nan = math.nan
    return TireFriction(nan, sigma, False, lb, lb, lb, nan, nan, nan, nan, nan, nan, nan, nan, mu_any)


def test_belief_mismatch_needs_the_upper_end_below_the_bus():
    b = FrictionBelief(FrictionEstimatorConfig(mismatch_sigmas=2.0, believe_sigmas=0.0, mismatch_hold_s=0.5))
    assert b.update(0.0, 1.0, _tf(0.5, 0.3)) == (1.0, False)  # 0.5 + 0.6 > 1.0: not shown
    mu, mm = b.update(0.01, 1.0, _tf(0.3, 0.1, lb=0.2))
    assert mm and mu == pytest.approx(0.3)
    mu, mm = b.update(0.02, 1.0, _tf(0.25, 0.1, lb=0.28))  # never below the lower bound
    assert mm and mu == pytest.approx(0.28)
    assert b.update(0.4, 1.0, _tf(math.nan, math.inf)) == (pytest.approx(0.28), True)  # held
    assert b.update(0.6, 1.0, _tf(math.nan, math.inf)) == (1.0, False)  # hold over
    # tires showing more than the bus never raise the friction used
    assert b.update(1.0, 0.3, _tf(0.9, 0.02, lb=0.6)) == (0.3, False)


# ---------------------------------------------------------------- the lower bound on the plant's tires
PLANT_FRONT, PLANT_REAR = plant_tire_models(PlantParams())


@pytest.fixture(scope="module")
def bound_estimator():
    return TireFrictionEstimator(V, FRONT, REAR, CFG)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(
    mu=st.floats(0.1, 1.2),
    s=st.floats(-1.0, 0.9),
    alpha_deg=st.floats(-25.0, 25.0),
    split=st.floats(0.05, 0.95),
    axle_load=st.floats(3000.0, 12000.0),
    err_rel=st.floats(-1.0, 1.0),
    err_abs=st.floats(-1.0, 1.0),
    err_fz=st.floats(-1.0, 1.0),
    rear=st.booleans(),
)
def test_lower_bound_never_exceeds_the_plants_true_mu(bound_estimator, mu, s, alpha_deg, split, axle_load, err_rel,
                                                      err_abs, err_fz, rear):
    """The plant's per-wheel tires (their own peak, stiffness and load
    sensitivity), any load split between the wheels of an axle, any combined
    slip, and force and load estimates wrong by anything inside the
    configured error bounds: the lower bound stays at or below the road's mu."""
    tire = PLANT_REAR if rear else PLANT_FRONT
    alpha = math.radians(alpha_deg)
    loads = np.array([split, 1.0 - split]) * axle_load
    fx_w, fy_w = tire.forces(s, alpha, loads, mu)
    fx, fy = float(np.sum(fx_w)), float(np.sum(fy_w))
    c = CFG
    fx_est = fx * (1.0 + err_rel * c.bound_force_rel) + err_abs * c.bound_fx_n
    fy_est = fy * (1.0 + err_rel * c.bound_force_rel) - err_abs * c.bound_fy_n
    fz_est = axle_load * (1.0 + err_fz * c.bound_fz_rel)
    w = (VX / (1.0 - s) if s > 0 else VX * (1.0 + s)) / V.wheel_radius_m  # slip ratio s
    w0 = VX / V.wheel_radius_m
    vy = VX * math.tan(alpha)  # r = 0, delta = 0: both axles at slip angle alpha
    est = bound_estimator
    est.reset()
    if rear:
        res = est.step(0.0, 0.0, 0.0, FZF, fx_est, fy_est, fz_est, w0, w, VX, vy, 0.0, 0.0)
        lb = res.lower_bound_rear
    else:
        res = est.step(0.0, fx_est, fy_est, fz_est, 0.0, 0.0, FZR, w, w0, VX, vy, 0.0, 0.0)
        lb = res.lower_bound_front
    assert lb <= mu + 1e-9


def test_belief_can_take_the_upper_end_of_the_tires_estimate():
    b = FrictionBelief(FrictionEstimatorConfig(mismatch_sigmas=2.0, believe_sigmas=1.0))
    mu, mm = b.update(0.0, 1.0, _tf(0.3, 0.2, lb=0.1))  # 0.3 + 2 x 0.2 < 1.0: shown; believed 0.3 + 0.2
    assert mm and mu == pytest.approx(0.5)
    mu, mm = b.update(0.01, 0.55, _tf(0.3, 0.1, lb=0.1))  # 0.5 < 0.55: shown; 0.4 believed
    assert mm and mu == pytest.approx(0.4)


def test_steering_transient_leaves_the_lateral_channel_out(make):
    """While the steering wheel turns fast (and for steering_hold_s after)
    the lateral force estimates lag the slip angles: saturated cornering
    data then give no estimate, nor a lower one; once the steering is steady
    past the hold, the same data give the model's mu. The longitudinal
    channel does not wait."""
    mu, alpha = 0.4, math.radians(8.0)
    _, fy = _rear_data(0.0, alpha, mu)
    vy = VX * math.tan(alpha)
    w = VX / V.wheel_radius_m
    est = make()
    rate = math.radians(2.0 * CFG.steady_steering_rate_degps)
    res = None
    for k in range(20):  # 0.2 s of fast steering
        res = est.step(k * 0.01, 0.0, 0.0, FZF, 0.0, fy, FZR, w, w, VX, vy, 0.0, 0.0, steering_rate_radps=rate)
    assert math.isnan(res.mu_rear) and math.isnan(res.mu_any)
    assert res.lower_bound_rear > 0.0  # the bound does not wait
    k0 = 20
    for k in range(k0, k0 + int(CFG.steering_hold_s / 0.01) - 2):  # steady, still inside the hold
        res = est.step(k * 0.01, 0.0, 0.0, FZF, 0.0, fy, FZR, w, w, VX, vy, 0.0, 0.0, steering_rate_radps=0.0)
        assert math.isnan(res.mu_rear)
    for k in range(k0 + 40, k0 + 60):
        res = est.step(k * 0.01, 0.0, 0.0, FZF, 0.0, fy, FZR, w, w, VX, vy, 0.0, 0.0, steering_rate_radps=-0.01)
    assert res.valid and res.mu == pytest.approx(mu, abs=0.03)
    # an unknown steering rate counts as a transient; braking data are used all the same
    s = -0.25
    fx, fy2 = _rear_data(s, 0.0, mu)
    braking = make()
    for k in range(20):
        res = braking.step(k * 0.01, 0.0, 0.0, FZF, fx, fy2, FZR, w, VX * (1 + s) / V.wheel_radius_m, VX, 0.0, 0.0,
                           0.0, steering_rate_radps=math.nan)
    assert res.valid and res.mu == pytest.approx(mu, abs=0.02)


# ---- the two-axle slip fit ------------------------------------------------------------------------------


def _excitation(mu, share, *, rear_sign=1.0, force_scale=1.0, offset=0.004, seed=0, hold_s=1.5, saturate=False):
    """A straight-line probe excitation on the monitor's own tire model: 1 s
    free rolling, a 0.5 s ramp of the rear brake force to ``share`` of the
    rear axle's peak (the front driving with the same force), a hold. The
    slips the estimator sees carry a common error drifting up to ``offset``
    (the speed estimate's) and wheel-speed noise of 0.0003; rear_sign -1
    flips the rear force (a sign error), force_scale scales both (a unit
    error). ``saturate``: the rear brake then locks the axle up to s = -0.2
    with the force past the peak. Yields the step arguments per cycle."""
    rng = np.random.default_rng(seed)
    dt = 0.01
    n0, nr, nh = 100, 50, int(hold_s / dt)
    peak_r = float(np.max(np.abs(REAR.forces(-np.linspace(0.0, 0.3, 3001), 0.0, FZR, mu)[0])))
    for k in range(n0 + nr + nh):
        t = k * dt
        a = 0.0 if k < n0 else min(1.0, (k - n0 + 1) / nr)
        f = a * share * peak_r
        s_r = REAR.slip_for_fx(-f, FZR, mu, 0.0) if f > 0 else 0.0
        s_f = FRONT.slip_for_fx(f, FZF, mu, 0.0) if f > 0 else 0.0
        fx_r = -f
        if saturate and k >= n0 + nr:
            s_r = -min(0.2, 0.03 + 0.01 * (k - n0 - nr))
            fx_r = float(REAR.forces(s_r, 0.0, FZR, mu)[0])
        e = offset * (0.5 + 0.5 * math.sin(2 * math.pi * t / 1.7)) + 0.0003 * rng.standard_normal()
        e_f, e_r = e + 0.0003 * rng.standard_normal(), e + 0.0003 * rng.standard_normal()

        def w(s):  # wheel speed [rad/s] giving slip s at VX (seed eq. 2.1)
            w_re = VX * (1.0 + s) if s <= 0 else VX / (1.0 - s)
            return w_re / V.wheel_radius_m

        yield (t, force_scale * f, 0.0, FZF, force_scale * rear_sign * fx_r, 0.0, FZR, w(s_f + e_f), w(s_r + e_r), VX,
               0.0, 0.0, 0.0, k >= n0, 0.05, 0.0)


def _feed(est, cycles):
    return [est.step(*c) for c in cycles]


@pytest.mark.parametrize("mu, share", [(0.2, 0.9), (0.3, 0.7), (0.5, 0.7), (1.0, 0.7)])
def test_fit_tells_mu_at_0_7_of_the_capacity(make, mu, share):
    """At 0.7 of the rear axle's peak (on mu 0.2, whose forces are small
    against the slip noise, 0.9) the force at the measured slip alone
    does not tell mu (the per-cycle channels stay silent), but the
    front-minus-rear slip, free of the common speed error, against both
    axles' forces does: published within 0.1 of the model's mu."""
    res = _feed(make(), _excitation(mu, share))
    if share < 0.9:
        assert all(math.isnan(r.mu_rear) for r in res)  # the single-axle channel: no upper bound on mu
    last = res[-1]
    assert last.valid and last.mu == pytest.approx(mu, abs=0.1) and last.sigma <= CFG.sigma_max
    assert last.mu_fit == pytest.approx(last.mu, abs=0.01)  # the published value is the filtered fit
    pub = [r.mu for r in res if r.valid]
    assert len(pub) >= 100 and max(abs(m - mu) for m in pub) <= 0.1


@pytest.mark.parametrize("mu", [0.3, 0.5])
def test_fit_at_0_4_of_the_capacity_says_it_cannot_tell(make, mu):
    """At 0.4 of the peak the curve's bend is within the slip errors: no
    published estimate and no mismatch with the right bus value."""
    res = _feed(make(), _excitation(mu, 0.4))
    assert not any(r.valid for r in res)
    assert all(math.isnan(r.mu_any) or r.mu_any + CFG.mismatch_sigmas * r.sigma >= mu for r in res)


_S_GRID = np.linspace(0.0, 0.3, 601)


def _wheel_slip(tire, f, fz_w, mu, alpha):
    """Slip ratio of one wheel at load fz_w [N] carrying f [N] (the axle
    model at 2 fz_w carrying 2 f) on the force curve's branch before the
    peak; None past the peak."""
    if f == 0.0:
        return 0.0
    s = _S_GRID if f > 0 else -_S_GRID
    fx = np.abs(tire.forces(s, alpha, 2.0 * fz_w, mu)[0])
    k = int(np.argmax(fx))
    if abs(2.0 * f) >= fx[k]:
        return None
    return float(np.interp(abs(2.0 * f), fx[:k + 1], _S_GRID[:k + 1])) * (1.0 if f > 0 else -1.0)


def _cornering_axle(tire, f, fz, dfz, mu, fy):
    """(slip angle, light wheel's slip, heavy wheel's slip) of an axle whose
    two wheels, at loads fz / 2 -+ dfz [N] and carrying f / 2 [N] each,
    carry the lateral force fy > 0 [N] together: bisection on the slip angle
    (negative for a force to the left)."""
    lo, hi = -0.15, 0.0
    a = s_l = s_h = 0.0
    for _ in range(30):
        a = 0.5 * (lo + hi)
        s_l, s_h = _wheel_slip(tire, f / 2, fz / 2 - dfz, mu, a), _wheel_slip(tire, f / 2, fz / 2 + dfz, mu, a)
        if s_l is None or s_h is None:
            lo = a  # a wheel past its peak: less slip angle
            continue
        got = 0.5 * float(tire.forces(s_l, a, fz - 2 * dfz, mu)[1] + tire.forces(s_h, a, fz + 2 * dfz, mu)[1])
        hi, lo = (a, lo) if got < fy else (hi, a)
    return a, s_l, s_h


def _braked_corner(mu, share, ay_g, rear_fy_share, seed=0):
    """A left-hand corner at VX and lateral acceleration ay_g [g] held while
    the probe excitation runs (1 s free rolling, a 0.5 s ramp of the rear
    brake force to ``share`` of the rear axle's straight-line peak, the
    front driving with the same force, a 1.5 s hold), on the monitor's own
    tire model, every wheel at its own slip: each wheel carries half its
    axle's force at its load Fz / 2 -+ phi h m ay / t, the body's lateral
    force split by the roll stiffness (phi = load_transfer_front_share
    front, 1 - phi rear), the rear axle carrying ``rear_fy_share`` of m ay
    and the front the rest (the slip angles solved for it). The slips carry
    a common error drifting up to 0.004 (the speed estimate's) and
    wheel-speed noise of 0.0003, as in _excitation. Yields the step
    arguments per cycle."""
    rng = np.random.default_rng(seed)
    phi, h = CFG.load_transfer_front_share, V.cog_height_m
    fy_b = V.mass_kg * ay_g * G
    r = ay_g * G / VX
    dfz_f, dfz_r = phi * h * fy_b / V.track_front_m, (1.0 - phi) * h * fy_b / V.track_rear_m
    peak_r = float(np.max(np.abs(REAR.forces(-_S_GRID, 0.0, FZR, mu)[0])))
    n0, nr, nh = 100, 50, 150
    states = {}
    for k in range(n0 + nr + nh):
        a = 0.0 if k < n0 else min(1.0, (k - n0 + 1) / nr)
        if a not in states:
            f = a * share * peak_r
            delta = 0.0
            for _ in range(3):  # the steer angle enters the body's lateral force (Fxf sin delta)
                a_r, s_rl, s_rh = _cornering_axle(REAR, -f, FZR, dfz_r, mu, rear_fy_share * fy_b)
                fyf = ((1.0 - rear_fy_share) * fy_b - f * math.sin(delta)) / math.cos(delta)
                a_f, s_fl, s_fh = _cornering_axle(FRONT, f, FZF, dfz_f, mu, fyf)
                vy = VX * math.tan(a_r) + V.lr_m * r
                delta = math.atan((vy + V.lf_m * r) / VX) - a_f
            states[a] = (f, fyf, vy, delta, 0.5 * (s_fl + s_fh), s_rl, s_rh)
        f, fyf, vy, delta, s_f, s_rl, s_rh = states[a]
        e = 0.004 * (0.5 + 0.5 * math.sin(2 * math.pi * k * 0.01 / 1.7)) + 0.0003 * rng.standard_normal()
        e_f, e_r = e + 0.0003 * rng.standard_normal(), e + 0.0003 * rng.standard_normal()

        def w(s, v):  # wheel speed [rad/s] giving slip s at the wheel-centre speed v (seed eq. 2.1)
            return (v * (1.0 + s) if s <= 0 else v / (1.0 - s)) / V.wheel_radius_m

        v_wf = VX * math.cos(delta) + (vy + V.lf_m * r) * math.sin(delta)
        # the left (light) rear wheel first: the body's lateral force points left
        yield (k * 0.01, f, fyf, FZF, -f, rear_fy_share * fy_b, FZR, w(s_f + e_f, v_wf),
               w(0.5 * (s_rl + s_rh) + e_r, VX), VX, vy, r, delta, k >= n0, 0.05, 0.0, s_rl + e_r, s_rh + e_r)


@pytest.mark.parametrize("rear_fy_share", [V.lf_m / V.wheelbase_m, 0.46])
def test_fit_in_a_braked_corner_on_mu_1_reads_the_road(make, rear_fy_share):
    """A braked corner on mu 1.0 at 0.35 g and 0.6 of the rear capacity:
    the light rear wheel rolls near its own peak (slip -0.07), where its
    slip for the force depends steeply on its load. The wheels' loads
    follow the body's lateral force split by the roll stiffness, not each
    axle's own lateral force: in the steady corner (the rear axle carrying
    lf / L of m ay) and with the rear carrying more (0.46, the car yawing
    into the corner as the rear is braked) every published estimate is
    within 0.05 of the road's mu. The rear axle's own Fy taken for its load
    transfer (h |Fyr| / t) puts the light wheel 180 N too light in the
    second case, and the fit then reads 1.08."""
    res = _feed(make(), _braked_corner(1.0, 0.6, 0.35, rear_fy_share))
    last = res[-1]
    assert last.valid and last.mu_fit == pytest.approx(1.0, abs=0.05)
    pub = [r.mu for r in res if r.valid]
    assert len(pub) >= 100 and max(abs(m - 1.0) for m in pub) <= 0.05


def test_fit_common_speed_error_cancels(make):
    """The same excitation with a common slip error of 0.012 instead of
    0.004 (a speed estimate 0.18 m/s off at 54 km/h, three times the
    largest seen): the slip difference does not see it."""
    a = _feed(make(), _excitation(0.3, 0.7, offset=0.004))[-1]
    b = _feed(make(), _excitation(0.3, 0.7, offset=0.012))[-1]
    assert a.valid and b.valid and b.mu == pytest.approx(a.mu, abs=0.02)


def _slow_force_frames(cycles):
    """The cycles of _excitation with the forces as a 50 Hz brake and
    torque frame gives them to 100 Hz cycles: each cycle's forces are those
    of the latest even cycle before it (10 or 20 ms old), with that cycle's
    time as the force frame's; the wheel frame is the cycle's own. Yields
    (step arguments, kinematics_time, force_time)."""
    cycles = list(cycles)
    for k, c in enumerate(cycles):
        j = max(0, 2 * ((k - 1) // 2))
        old = cycles[j]
        args = list(c)
        args[1], args[4] = old[1], old[4]  # fxf, fxr
        yield args, c[0], old[0]


def test_kinematics_are_taken_at_the_force_frames_time():
    """align_kinematics: linear inputs are interpolated exactly between the
    wheel frames that enclose the force frame's time; unchanged without a
    force time or with one not older than the wheels'; the oldest row kept
    for an older one; a wheel frame older than the newest row starts anew."""
    from monitor.estimation.friction import KH_N, KH_ROWS, align_kinematics

    hist = np.full((KH_ROWS, KH_N), np.nan)
    x_at = lambda t: np.array([10.0 + t, -3.0 * t, 15.0, 0.1 * t, 0.0, 0.02, 0.05, 0.0, -t, 2.0 * t])  # noqa: E731
    for k in range(6):
        t = 0.01 * k
        x = x_at(t)
        align_kinematics(hist, t, np.nan, x)
        np.testing.assert_array_equal(x, x_at(t))
    x = x_at(0.06)
    align_kinematics(hist, 0.06, 0.043, x)
    np.testing.assert_allclose(x, x_at(0.043), rtol=0, atol=1e-12)
    x = x_at(0.06)  # the same wheel frame again: the row renewed, not a new one
    align_kinematics(hist, 0.06, 0.061, x)
    np.testing.assert_array_equal(x, x_at(0.06))
    x = x_at(0.06)
    align_kinematics(hist, 0.06, 0.0, x)  # older than the history (0.03 .. 0.06): its oldest row
    np.testing.assert_allclose(x, x_at(0.06 - 0.01 * (KH_ROWS - 1)), atol=1e-12)
    x = x_at(0.02)
    align_kinematics(hist, 0.02, 0.015, x)  # another log: no history older than its first frame
    np.testing.assert_array_equal(x, x_at(0.02))


@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_fit_pairs_forces_with_the_slips_of_their_frames(make, mu):
    """The excitation of the fit tests with its forces from 50 Hz frames
    (10-20 ms older than the 100 Hz wheel speeds): given both frames' times,
    the estimator reads the slips of the forces' time and finds the mu of
    forces and slips measured together; without them the ramp's forces
    trail its slips and the reading comes out 0.08-0.25 too high."""
    ref = _feed(make(), _excitation(mu, 0.8))[-1]
    est = make()
    for args, t_kin, t_force in _slow_force_frames(_excitation(mu, 0.8)):
        last = est.step(*args, kinematics_time=t_kin, force_time=t_force)
    est_plain = make()
    for args, _, _ in _slow_force_frames(_excitation(mu, 0.8)):
        plain = est_plain.step(*args)
    assert ref.valid and last.valid
    assert last.mu == pytest.approx(ref.mu, abs=0.01)
    assert abs(plain.mu_any - ref.mu) > 0.05  # 0.08 on mu 0.3, 0.25 on mu 1.0


def test_fit_wrong_sign_of_the_rear_force_gives_no_estimate(make):
    """A rear brake force booked as propulsion (sign error in the brake
    chain): the slips contradict the forces at every friction; never a
    published value, never a mismatch with the road's mu."""
    res = _feed(make(), _excitation(0.5, 0.7, rear_sign=-1.0))
    assert not any(r.valid and abs(r.mu - 0.5) > 0.1 for r in res)
    assert all(math.isnan(r.mu_fit) or r.sigma_fit > CFG.sigma_max or abs(r.mu_fit - 0.5) <= 0.1 for r in res)


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_fit_wrong_force_unit_gives_no_made_up_value(make, scale):
    """Forces in kN (1e-3) or mN (1e3) instead of N: no published value
    within 0.1 of nothing: either none, or (forces far beyond any tire)
    none below the lower bound."""
    res = _feed(make(), _excitation(0.5, 0.7, force_scale=scale))
    assert not any(r.valid and r.mu < 1.0 for r in res)  # the kN forces never read as a low-friction road


def test_fit_with_a_saturated_axle_stays_right_or_silent(make):
    """The rear brake locks the axle up (s to -0.2, the force past its
    peak) after a ramp to 0.9 of the peak: samples past the peak do not
    enter the fit (the per-cycle channels judge them), every published
    value stays within 0.1 of the model's mu."""
    mu = 0.3
    res = _feed(make(), _excitation(mu, 0.9, saturate=True))
    pub = [r.mu for r in res if r.valid]
    assert pub and max(abs(m - mu) for m in pub) <= 0.1
    assert res[-1].valid


def test_a_gap_in_the_inputs_drops_the_evidence_of_the_road_before(make):
    """An excitation on mu 1.0, then 0.3 s with the speed unknown (an input missing: a silent bus
    between two drives), then one on mu 0.3. The fit's window forgets over fit_tau_s, and the second
    drive's free rolling tells nothing of mu: were the first road's sums kept over the gap, the second
    excitation's first samples would be read against them (its fit near 1.0 on the slippery road).
    After the gap the estimator answers as a fresh one does."""
    est = make()
    first = _feed(est, _excitation(1.0, 0.7))
    assert first[-1].valid and first[-1].mu == pytest.approx(1.0, abs=0.1)
    nan = math.nan
    for k in range(30):  # (the steering rate known: an unknown one would hold the lateral data back after the gap)
        gap = est.step(2.5 + 0.01 * k, nan, nan, FZF, nan, nan, FZR, nan, nan, nan, nan, nan, nan, False, nan, 0.0)
    assert not gap.valid and math.isnan(gap.mu)
    t0 = 2.8
    second = [est.step(t0 + c[0], *c[1:]) for c in _excitation(0.3, 0.7)]
    fresh = _feed(make(), _excitation(0.3, 0.7))
    assert [r.valid for r in second] == [r.valid for r in fresh]
    for a, b in zip(second, fresh):
        for x, y in ((a.mu, b.mu), (a.mu_fit, b.mu_fit)):
            assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, abs=1e-9)
    assert second[-1].valid and second[-1].mu == pytest.approx(0.3, abs=0.1)


def test_a_gap_with_frame_times_drops_the_evidence_too(make):
    """The gap test with the forces from 50 Hz frames and both frames'
    times (no wheel frame usable during the gap): the second drive, at 0.8
    of the capacity on mu 0.3, reads as a fresh estimator does."""
    def timed(est, cycles, t0=0.0):
        return [est.step(t0 + a[0], *a[1:], kinematics_time=t0 + tk, force_time=t0 + tf)
                for a, tk, tf in _slow_force_frames(cycles)]

    est = make()
    first = timed(est, _excitation(1.0, 0.7))
    assert first[-1].valid and first[-1].mu == pytest.approx(1.0, abs=0.1)
    nan = math.nan
    for k in range(30):
        est.step(2.5 + 0.01 * k, nan, nan, FZF, nan, nan, FZR, nan, nan, nan, nan, nan, nan, False, nan, 0.0,
                 kinematics_time=nan, force_time=2.5 + 0.02 * (k // 2))
    second = timed(est, _excitation(0.3, 0.8), t0=2.8)
    fresh = timed(make(), _excitation(0.3, 0.8), t0=2.8)
    assert [r.valid for r in second] == [r.valid for r in fresh]
    for a, b in zip(second, fresh):
        for x, y in ((a.mu, b.mu), (a.mu_fit, b.mu_fit)):
            assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, abs=1e-9)
    assert second[-1].valid and second[-1].mu == pytest.approx(0.3, abs=0.1)


@pytest.mark.parametrize("axle", ["front", "rear"])
def test_linear_range_slips_do_not_depend_on_mu(axle):
    """The premise of the fit's shared slips (LINEAR_SHARE): where an
    axle's combined force is under that share of mu Fz, the model's slip for
    its Fx differs from the slip at the grid's highest friction by less than
    1e-5 (the slip difference's noise is 8e-4), on every friction of the
    grid and at slip angles up to 1 deg; at three times the share it does
    not any more on the lower frictions (the share is not far too loose)."""
    from monitor.estimation.friction import LINEAR_SHARE

    tire, fz = (FRONT, FZF) if axle == "front" else (REAR, FZR)
    grid = np.geomspace(CFG.mu_min, CFG.mu_max, int(CFG.fit_grid_points))
    worst = {1.0: 0.0, 3.0: 0.0}
    for mu in grid:
        for alpha in np.radians([0.0, 0.5, 1.0]):
            fy = abs(float(tire.forces(0.0, alpha, fz, CFG.mu_max)[1]))
            for k in worst:
                f_c = k * LINEAR_SHARE * mu * fz
                if fy >= 0.9 * f_c:
                    continue  # the lateral force alone uses the share
                fx = -math.sqrt(f_c ** 2 - fy ** 2)
                s = tire.slip_for_fx(fx, fz, mu, alpha)
                s_top = tire.slip_for_fx(fx, fz, CFG.mu_max, alpha)
                worst[k] = max(worst[k], abs(s - s_top))
    assert worst[1.0] < 1e-5
    assert worst[3.0] > 1e-4
