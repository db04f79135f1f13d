"""Vehicle longitudinal speed fused from wheel speeds and ax.

A two-state Kalman filter over x = (vx [m/s], b_ax [m/s^2], the
accelerometer bias):

    predict  vx += dt (ax_meas - b_ax + r vy)      (vx' = ax + r vy)
             b_ax random walk
    update   one scalar measurement per axle: the axle's wheel speed turned
             into a CoG speed, and the ground speed when mapped.

Each wheel's w Re is first freed of its expected slip (linear slip
stiffness, s = Fx / Cx_axle, seed eq. 2.1 solved for the wheel-centre
speed) and carried to the CoG (track half-width times r, and for the front
axle the road-wheel angle delta):

    rear:  vx = v_w +- r t_r / 2        (+ left wheel, - right wheel)
    front: vx = (v_w - (vy + lf r) sin(delta)) / cos(delta) +- r t_f / 2

Per axle the least-slipping wheel is trusted: the slower one while the axle
drives (Fx > 0), the faster one while it brakes, the mean when it is free.
The axle's measurement noise grows with its expected slip (amplified by
1 / (1 - eta)^2 with the combined utilization eta = |(Fx, Fy)| / (mu Fz), as
lateral load raises the slip a longitudinal force needs) and with its
longitudinal utilization |Fx| / (mu Fz) (relative to the larger of the
measured and the predicted speed, so a locked wheel's zero speed never looks
precise), so when both axles are excited beyond their linear range the
filter integrates ax (with the bias it learnt while the wheels were
trustworthy). An innovation gate rejects a wheel measurement more than
``gate_sigmas`` standard deviations from the prediction (a wheel locking or
spinning faster than the slip model foresees); and an axle whose filtered
wheel acceleration w' Re differs from the car's predicted acceleration by
more than ``accel_mismatch_mps2`` is distrusted for ``slip_hold_s`` (its
slip is changing faster than any model of it). A ground-speed signal
(GNSS/INS), when usable, is one more measurement with a small noise.

The filter starts from the wheels (or the ground speed) at its first cycle,
after more than 0.5 s between two cycles, and at the first valid cycle after
one with an input missing: it did not follow the car meanwhile, and a speed
left behind would put every wheel outside the innovation gate for good. That
restart keeps the accelerometer bias it has learnt.

The filter's equations are numba functions over the estimator's float64
parameter and state vectors (monitor.estimation._state), called by the
class and, in one compiled call, by the estimator bank.
"""


from __future__ import annotations

import math

import numpy as np
from numba import njit

from monitor.estimation._state import bind, flag, slot
from monitor.estimation.config import SpeedEstimatorConfig
from monitor.vehicle.params import VehicleParams

_NAN = math.nan

# ---- parameter vector -----------------------------------------------------------------
(SP_RE, SP_LF, SP_HALF_TF, SP_HALF_TR, SP_CX_F, SP_CX_R, SP_SIGMA_AX, SP_SIGMA_BIAS_RW, SP_SIGMA_WHEEL,
 SP_SIGMA_WHEEL_REL, SP_SLIP_UNC, SP_U_LIN, SP_SAT_SIGMA_REL, SP_SIGMA_GROUND, SP_MAX_SLIP, SP_GATE,
 SP_ACCEL_MISMATCH, SP_SLIP_HOLD_S) = range(18)
SP_NP = 18
# ---- state vector
(SP_VX, SP_BIAS, SP_P11, SP_P12, SP_P22, SP_VX_FRONT, SP_VX_REAR, SP_SIGMA_FRONT, SP_SIGMA_REAR, SP_USED_FRONT,
 SP_USED_REAR, SP_HOLD_FRONT, SP_HOLD_REAR, SP_VALID, SP_INIT) = range(15)
SP_NS = 15


@njit(cache=True, nogil=True)
def wheel_centre_speed(w_re, s):  # pragma: no cover - compiled
    """Wheel-centre speed v [m/s] from w Re [m/s] and slip ratio s (seed eq. 2.1):
    v = w Re (1 - s) in traction, w Re / (1 + s) when braking."""
    if s >= 0.0:
        return w_re * (1.0 - s)
    return w_re / (1.0 + s)


@njit(cache=True, nogil=True)
def _axle(p, w_l, w_r, fx, fy, fz, mu, cx, half_t, r, front, vy, delta, v_ref):  # pragma: no cover - compiled
    """CoG speed [m/s] seen by one axle's least-slipping wheel, and its noise [m/s]."""
    if fx == fx and cx > 0.0:
        ms = p[SP_MAX_SLIP]
        s = max(-ms, min(ms, fx / cx))
        known = True
    else:
        s, known = 0.0, False
    re = p[SP_RE]
    v_l = wheel_centre_speed(w_l * re, s)
    v_r = wheel_centre_speed(w_r * re, s)
    if front:
        sd, cd = math.sin(delta), math.cos(delta)
        lat = (vy + p[SP_LF] * r) * sd if vy == vy else p[SP_LF] * r * sd
        v_l = (v_l - lat) / cd
        v_r = (v_r - lat) / cd
    v_l += r * half_t
    v_r -= r * half_t
    if not known or abs(s) < 1e-3:
        v = 0.5 * (v_l + v_r)
    elif s > 0.0:
        v = min(v_l, v_r)
    else:
        v = max(v_l, v_r)
    va = max(abs(v), v_ref)  # a locked wheel's ~0 speed must not look precise
    sigma = p[SP_SIGMA_WHEEL] + p[SP_SIGMA_WHEEL_REL] * va
    if known:
        cap = mu * fz
        u = abs(fx) / cap if cap > 0.0 else 1.0
        u_tot = math.hypot(fx, fy) / cap if (cap > 0.0 and fy == fy) else u
        amp = 1.0 / (1.0 - min(u_tot, 0.95)) ** 2  # combined slip: lateral load raises the slip
        sigma += p[SP_SLIP_UNC] * abs(s) * amp * va
        u_lin = p[SP_U_LIN]
        sat = (u - u_lin) / (1.0 - u_lin)
        if sat > 0.0:
            sigma += p[SP_SAT_SIGMA_REL] * min(sat, 1.0) ** 2 * va
    else:
        sigma += 0.05 * va  # torque unknown: slip unknown
    return v, sigma


@njit(cache=True, nogil=True)
def _slip_hold(p, hold, w_dot, a_car, dt):  # pragma: no cover - compiled
    if w_dot == w_dot and abs(w_dot * p[SP_RE] - a_car) > p[SP_ACCEL_MISMATCH]:
        return p[SP_SLIP_HOLD_S]
    return hold - max(dt, 0.0) if hold > 0.0 else 0.0


@njit(cache=True, nogil=True)
def _measure(s, p, z, sigma):  # pragma: no cover - compiled
    """Scalar Kalman update with measurement z of vx; rejected (False)
    when the innovation exceeds ``gate_sigmas`` standard deviations (a
    locking or spinning wheel the slip model did not foresee)."""
    p11 = s[SP_P11]
    sv = p11 + sigma * sigma
    y = z - s[SP_VX]
    gate = p[SP_GATE]
    if y * y > gate * gate * sv:
        return False
    k1 = p11 / sv
    p12 = s[SP_P12]
    k2 = p12 / sv
    s[SP_VX] += k1 * y
    s[SP_BIAS] += k2 * y
    s[SP_P22] -= k2 * p12
    s[SP_P11] = p11 * (1.0 - k1)
    s[SP_P12] = p12 * (1.0 - k1)
    return True


@njit(cache=True, nogil=True)
def speed_update(s, p, dt, w_fl, w_fr, w_rl, w_rr, ax_mps2, yaw_rate_radps, vy_mps, delta_rad, fxf_n, fxr_n,
                 fzf_n, fzr_n, mu, ground_speed_mps, fyf_n, fyr_n, wf_dot, wr_dot):  # pragma: no cover - compiled
    """VehicleSpeedEstimator.update on state s, parameters p; returns vx [m/s]
    (NaN when invalid)."""
    r = yaw_rate_radps
    wheels_ok = w_fl == w_fl and w_fr == w_fr and w_rl == w_rl and w_rr == w_rr
    if not (wheels_ok and r == r and delta_rad == delta_rad and ax_mps2 == ax_mps2):
        s[SP_VALID] = 0.0
        s[SP_VX_FRONT] = s[SP_VX_REAR] = math.nan
        # vx was not followed while an input was missing (the car may have braked or sped up meanwhile,
        # and the wheels' speeds would then lie outside the innovation gate for good): the next valid
        # cycle starts again from the wheels, keeping the accelerometer bias learnt
        if s[SP_INIT] == 1.0:
            s[SP_INIT] = 2.0
        return math.nan
    init = s[SP_INIT] == 1.0  # following vx (0: never started, 2: to start again after a gap)
    vx0 = s[SP_VX]
    v_ref = abs(vx0) if init and vx0 == vx0 else 0.0
    vf, sf = _axle(p, w_fl, w_fr, fxf_n, fyf_n, fzf_n, mu, p[SP_CX_F], p[SP_HALF_TF], r, True, vy_mps, delta_rad,
                   v_ref)
    vr, sr = _axle(p, w_rl, w_rr, fxr_n, fyr_n, fzr_n, mu, p[SP_CX_R], p[SP_HALF_TR], r, False, vy_mps, delta_rad,
                   v_ref)
    # an axle whose wheels accelerate unlike the car is spinning up or locking
    vy0 = vy_mps if vy_mps == vy_mps else 0.0
    a_car = ax_mps2 - s[SP_BIAS] + r * vy0
    hold_f = _slip_hold(p, s[SP_HOLD_FRONT], wf_dot, a_car, dt)
    hold_r = _slip_hold(p, s[SP_HOLD_REAR], wr_dot, a_car, dt)
    s[SP_HOLD_FRONT] = hold_f
    s[SP_HOLD_REAR] = hold_r
    if hold_f > 0.0:
        sf += p[SP_SAT_SIGMA_REL] * max(abs(vf), v_ref)
    if hold_r > 0.0:
        sr += p[SP_SAT_SIGMA_REL] * max(abs(vr), v_ref)
    s[SP_VX_FRONT], s[SP_VX_REAR] = vf, vr
    s[SP_SIGMA_FRONT], s[SP_SIGMA_REAR] = sf, sr
    ground_ok = ground_speed_mps == ground_speed_mps
    if not init or dt > 0.5 or not math.isfinite(vx0):
        if ground_ok:
            s[SP_VX] = ground_speed_mps
        else:
            wf, wr = 1.0 / (sf * sf), 1.0 / (sr * sr)
            s[SP_VX] = (wf * vf + wr * vr) / (wf + wr)
        if s[SP_INIT] != 2.0:  # a first start (or a long pause): the bias is not known yet
            s[SP_BIAS] = 0.0
            s[SP_P22] = 0.3**2
        s[SP_P11], s[SP_P12] = min(sf, sr) ** 2, 0.0
        s[SP_INIT] = 1.0
    elif dt > 0.0:
        vy = vy_mps if vy_mps == vy_mps else 0.0
        s[SP_VX] = vx0 + dt * (ax_mps2 - s[SP_BIAS] + r * vy)
        p11, p12, p22 = s[SP_P11], s[SP_P12], s[SP_P22]
        s[SP_P11] = p11 - 2.0 * dt * p12 + dt * dt * p22 + p[SP_SIGMA_AX] ** 2 * dt
        s[SP_P12] = p12 - dt * p22
        s[SP_P22] = p22 + p[SP_SIGMA_BIAS_RW] ** 2 * dt
        s[SP_USED_FRONT] = 1.0 if _measure(s, p, vf, sf) else 0.0
        s[SP_USED_REAR] = 1.0 if _measure(s, p, vr, sr) else 0.0
        if ground_ok:
            _measure(s, p, ground_speed_mps, p[SP_SIGMA_GROUND])
    vx = s[SP_VX]
    s[SP_VALID] = 1.0 if math.isfinite(vx) else 0.0
    return vx


class VehicleSpeedEstimator:
    """Fused longitudinal speed vx [m/s] and accelerometer bias [m/s^2] (module doc).

    ``cfg``: the noise and gating settings (SpeedEstimatorConfig, default
    values when None); ``params``/``state``: float64 vectors of SP_NP/SP_NS to
    keep them in (views into the estimator bank's arrays), else the estimator
    owns its own."""

    __slots__ = ("_p", "_s")

    re = slot(SP_RE, params=True)
    lf = slot(SP_LF, params=True)
    half_tf = slot(SP_HALF_TF, params=True)
    half_tr = slot(SP_HALF_TR, params=True)
    cx_f = slot(SP_CX_F, params=True)
    cx_r = slot(SP_CX_R, params=True)
    sigma_ax = slot(SP_SIGMA_AX, params=True)
    sigma_bias_rw = slot(SP_SIGMA_BIAS_RW, params=True)
    sigma_wheel = slot(SP_SIGMA_WHEEL, params=True)
    sigma_wheel_rel = slot(SP_SIGMA_WHEEL_REL, params=True)
    slip_uncertainty = slot(SP_SLIP_UNC, params=True)
    utilization_linear = slot(SP_U_LIN, params=True)
    saturation_sigma_rel = slot(SP_SAT_SIGMA_REL, params=True)
    sigma_ground = slot(SP_SIGMA_GROUND, params=True)
    max_expected_slip = slot(SP_MAX_SLIP, params=True)
    gate_sigmas = slot(SP_GATE, params=True)
    accel_mismatch_mps2 = slot(SP_ACCEL_MISMATCH, params=True)
    slip_hold_s = slot(SP_SLIP_HOLD_S, params=True)
    vx_mps = slot(SP_VX)
    ax_bias_mps2 = slot(SP_BIAS)
    p11 = slot(SP_P11)
    p12 = slot(SP_P12)
    p22 = slot(SP_P22)
    vx_front_mps = slot(SP_VX_FRONT)
    vx_rear_mps = slot(SP_VX_REAR)
    sigma_front_mps = slot(SP_SIGMA_FRONT)
    sigma_rear_mps = slot(SP_SIGMA_REAR)
    used_front = flag(SP_USED_FRONT)
    used_rear = flag(SP_USED_REAR)
    hold_front_s = slot(SP_HOLD_FRONT)
    hold_rear_s = slot(SP_HOLD_REAR)
    valid = flag(SP_VALID)
    _init = flag(SP_INIT)

    def __init__(self, vehicle: VehicleParams, cfg: SpeedEstimatorConfig | None = None, max_expected_slip: float = 0.3,
                 *, params: np.ndarray | None = None, state: np.ndarray | None = None):
        c = cfg if cfg is not None else SpeedEstimatorConfig()
        p = self._p = bind(params, SP_NP, "VehicleSpeedEstimator parameters")
        p[SP_RE] = vehicle.wheel_radius_m
        p[SP_LF] = vehicle.lf_m
        p[SP_HALF_TF] = 0.5 * vehicle.track_front_m
        p[SP_HALF_TR] = 0.5 * vehicle.track_rear_m
        p[SP_CX_F] = vehicle.slip_stiffness_front_n
        p[SP_CX_R] = vehicle.slip_stiffness_rear_n
        p[SP_SIGMA_AX] = c.sigma_ax
        p[SP_SIGMA_BIAS_RW] = c.sigma_bias_rw
        p[SP_SIGMA_WHEEL] = c.sigma_wheel
        p[SP_SIGMA_WHEEL_REL] = c.sigma_wheel_rel
        p[SP_SLIP_UNC] = c.slip_uncertainty
        p[SP_U_LIN] = c.utilization_linear
        p[SP_SAT_SIGMA_REL] = c.saturation_sigma_rel
        p[SP_SIGMA_GROUND] = c.sigma_ground
        p[SP_MAX_SLIP] = max_expected_slip
        p[SP_GATE] = c.gate_sigmas
        p[SP_ACCEL_MISMATCH] = c.accel_mismatch_mps2
        p[SP_SLIP_HOLD_S] = c.slip_hold_s
        s = self._s = bind(state, SP_NS, "VehicleSpeedEstimator state")
        s[:] = 0.0
        s[SP_VX] = _NAN
        s[SP_P11], s[SP_P12], s[SP_P22] = 1.0, 0.0, 0.3**2
        s[SP_VX_FRONT] = s[SP_VX_REAR] = _NAN
        s[SP_SIGMA_FRONT] = s[SP_SIGMA_REAR] = _NAN

    def reset(self) -> None:
        self._init = False
        self.valid = False
        self.vx_mps = _NAN

    def update(
        self,
        dt: float,
        w_fl: float, w_fr: float, w_rl: float, w_rr: float,
        ax_mps2: float,
        yaw_rate_radps: float,
        vy_mps: float,
        delta_rad: float,
        fxf_n: float, fxr_n: float, fzf_n: float, fzr_n: float,
        mu: float,
        ground_speed_mps: float = _NAN,
        fyf_n: float = _NAN, fyr_n: float = _NAN,
        wf_dot: float = _NAN, wr_dot: float = _NAN,
    ) -> float:
        """One cycle; wheel speeds [rad/s], axle wheel accelerations wf_dot,
        wr_dot [rad/s^2] (filtered), returns vx [m/s] (NaN when invalid)."""
        f = float
        return speed_update(self._s, self._p, f(dt), f(w_fl), f(w_fr), f(w_rl), f(w_rr), f(ax_mps2),
                            f(yaw_rate_radps), f(vy_mps), f(delta_rad), f(fxf_n), f(fxr_n), f(fzf_n), f(fzr_n),
                            f(mu), f(ground_speed_mps), f(fyf_n), f(fyr_n), f(wf_dot), f(wr_dot))
