"""Side-slip observer.

A two-state extended Kalman filter over x = (vy [m/s], b_ay [m/s^2], the
lateral accelerometer bias) that blends the two designs the note names:

    predict (kinematics)   vy' = (ay_meas - b_ay) - vx r
    correct (tire model)   ay_meas = ay_model(vy) + b_ay + noise,
        ay_model = (Fyf cos(delta) + Fxf sin(delta) + Fyr) / m,
        Fy_axle = tire.forces(s_axle, alpha_axle(vy), Fz_axle, mu)[1],
        alpha_f = atan((vy + lf r) / vx) - delta, alpha_r = atan((vy - lr r) / vx)
       , s_axle the slip that gives the estimated Fx.

The measurement Jacobian is H = (d ay_model / d vy, 1). In the linear tire
range H is large and mu-independent: the model pins vy and the bias becomes
observable. As the tires saturate, H shrinks by itself and, because the
model then depends on the uncertain mu, the measurement noise is inflated by
a linearity weight w (1 while the largest axle utilization is below
``utilization_linear``, falling to ``min_weight`` at
``utilization_saturated``): the estimate becomes kinematic integration,
anchored at the model-based value from before the saturation. The bias is
learnt only while w = 1 (normal driving). mu for the model is never below the
friction the axles demonstrably use (1.05 x the largest utilization times
mu), so a conservative default mu does not make the model contradict the
measured forces.

Below ``min_speed_mps`` the side-slip is not defined by the tires; the
observer holds vy = 0 there. It starts from the linear model's steady
state (steady_vy_nb) at its first cycle, after more than 0.5 s between two
cycles and after any cycle with an input missing.

The observer's equations are numba functions over its float64 parameter
and state vectors (monitor.estimation._state), with the tires evaluated by
monitor.estimation.tire_eval; the class calls them, and so does the
estimator bank's compiled cycle.
"""


from __future__ import annotations

import math

import numpy as np
from numba import njit

import monitor.estimation.tire_eval as _tire_eval
import monitor.tires.brush as _brush
import monitor.tires.dugoff as _dugoff
import monitor.tires.linear as _linear
import monitor.tires.magic_formula_kernel as _mfk
import monitor.tires.slip as _slip
from monitor.estimation._state import bind, flag, slot
from monitor.numba_cache import drop_stale_cache
from monitor.tires.base import TireModel
from monitor.vehicle.params import VehicleParams

# the observer's compiled functions have the tire evaluation compiled into them
drop_stale_cache(__file__, [_tire_eval, _brush, _dugoff, _linear, _mfk, _slip])

from monitor.estimation.tire_eval import ScalarTire, slip_for_fx_nb, tire_forces  # noqa: E402

_NAN = math.nan

# ---- parameter vector -----------------------------------------------------------------
(SO_M, SO_LF, SO_LR, SO_SIGMA_VY, SO_SIGMA_BIAS_RW, SO_SIGMA_AY, SO_U_LIN, SO_U_SAT, SO_MIN_WEIGHT,
 SO_MIN_SPEED, SO_DV, SO_KIND_F, SO_SLOT_F, SO_KIND_R, SO_SLOT_R) = range(15)
SO_NP = 15
# ---- state vector
(SO_VY, SO_BIAS, SO_P11, SO_P12, SO_P22, SO_BETA, SO_BETA_DOT, SO_WEIGHT, SO_AY_MODEL, SO_AY_SLOPE, SO_MU_MODEL,
 SO_SLIP_F, SO_SLIP_R, SO_ALPHA_F, SO_ALPHA_R, SO_VALID, SO_INIT) = range(17)
SO_NS = 17


@njit(cache=True, nogil=True)
def linearity_weight_nb(p, eta_front, eta_rear):  # pragma: no cover - compiled
    """w in [min_weight, 1] from the larger axle utilization (NaN -> min_weight)."""
    eta = max(eta_front, eta_rear)
    if not eta == eta:
        return p[SO_MIN_WEIGHT]
    w = (p[SO_U_SAT] - eta) / (p[SO_U_SAT] - p[SO_U_LIN])
    return max(p[SO_MIN_WEIGHT], min(1.0, w))


@njit(cache=True, nogil=True)
def rear_stiffness_nb(p, pr, fzr, mu):  # pragma: no cover - compiled
    """The rear tire's cornering stiffness dFy/dalpha at zero slip [N/rad],
    signed as the tire model's convention (a secant over 1e-4 rad)."""
    eps = 1e-4
    return tire_forces(int(p[SO_KIND_R]), int(p[SO_SLOT_R]), 0.0, eps, fzr, mu, pr)[1] / eps


@njit(cache=True, nogil=True)
def steady_vy_nb(p, pr, vx, r, ay, fzr, mu):  # pragma: no cover - compiled
    """Lateral velocity [m/s] of the linear bicycle model's steady state at
    the measured yaw rate and (bias-corrected) lateral acceleration: the rear
    axle carries Fy_r = m ay lf / L (moment balance about the front axle), at
    the slip angle alpha_r = Fy_r / C_r of the rear tire's cornering
    stiffness C_r = dFy/dalpha at zero slip, and vy = vx tan(alpha_r) + lr r
    (alpha_r as in the module doc). The observer starts here rather than at vy = 0: at low
    friction and speed, vy = 0 in a turn puts the rear slip angle lr r / vx
    past the peak of the force-slip curve, where the model's slope has the
    wrong sign. The demand is capped at 0.8 mu Fz_r (the linear estimate of
    the slip stays on the rising branch); 0 when it cannot be formed."""
    if not (fzr > 0.0 and mu > 0.0 and vx > 0.0 and ay == ay and r == r):
        return 0.0
    lf, lr = p[SO_LF], p[SO_LR]
    c_r = rear_stiffness_nb(p, pr, fzr, mu)
    if not (c_r == c_r) or c_r == 0.0:
        return 0.0
    cap = 0.8 * mu * fzr
    fyr = min(cap, max(-cap, p[SO_M] * ay * lf / (lf + lr)))
    return vx * math.tan(fyr / c_r) + lr * r


@njit(cache=True, nogil=True)
def axle_slip_nb(kind, slot, pt, fx, fz, mu, alpha, s_warm):  # pragma: no cover - compiled
    """The slip ratio [-] at which the axle's tire model gives the estimated fx [N] (slip_for_fx_nb,
    3 steps, |s| <= 0.3), from the previous cycle's slip s_warm. The inversion stops where the force
    curve does not rise; a warm start past the peak (left by a wheel that locked or spun) would hold
    it there once the wheel rolls again, so when the force at the result misses fx by more than 1 N
    it is done again from s = 0, the rising branch."""
    s = slip_for_fx_nb(kind, slot, pt, fx, fz, mu, alpha, s_warm, 0.3, 3)
    if s_warm != 0.0 and abs(tire_forces(kind, slot, s, alpha, fz, mu, pt)[0] - fx) > 1.0:
        s = slip_for_fx_nb(kind, slot, pt, fx, fz, mu, alpha, 0.0, 0.3, 3)
    return s


@njit(cache=True, nogil=True)
def observer_update(s, p, pf, pr, dt, vx_mps, yaw_rate_radps, ay_mps2, ax_mps2, delta_rad, fxf_n, fxr_n, fzf_n,
                    fzr_n, mu, eta_front, eta_rear):  # pragma: no cover - compiled
    """SideslipObserver.update on state s, parameters p, front and rear tire
    kernel parameters pf, pr; returns beta [rad] (NaN when invalid)."""
    vx, r, ay, delta = vx_mps, yaw_rate_radps, ay_mps2, delta_rad
    if not (math.isfinite(vx) and r == r and ay == ay and delta == delta and mu == mu and mu > 0.0):
        s[SO_VALID] = 0.0
        s[SO_BETA] = s[SO_BETA_DOT] = math.nan
        # vy was not integrated while an input was missing: the next valid cycle starts from the steady
        # state, not from the vy of before the gap (after a spin that vy lies past the rear tire's peak,
        # where the correction is withheld and the estimate would stay there on a straight road)
        s[SO_INIT] = 0.0
        return math.nan
    if vx < p[SO_MIN_SPEED]:
        s[SO_VY] = 0.0
        s[SO_P11], s[SO_P12] = 1.0, 0.0
        s[SO_BETA] = 0.0
        s[SO_BETA_DOT] = 0.0
        s[SO_WEIGHT] = math.nan
        s[SO_INIT] = 0.0  # above the speed floor again: start from the steady state
        s[SO_VALID] = 1.0
        return 0.0
    b = s[SO_BIAS]
    if s[SO_INIT] == 0.0 or dt > 0.5:
        s[SO_VY] = steady_vy_nb(p, pr, vx, r, ay - b, fzr_n, mu)
        s[SO_P11], s[SO_P12] = 1.0, 0.0
        s[SO_INIT] = 1.0
    vy_dot_kin = ay - b - vx * r
    if dt > 0.0:
        # predict: vy += dt (ay - b - vx r); F = [[1, -dt], [0, 1]]
        s[SO_VY] += dt * vy_dot_kin
        p11, p12, p22 = s[SO_P11], s[SO_P12], s[SO_P22]
        s[SO_P11] = p11 - 2.0 * dt * p12 + dt * dt * p22 + p[SO_SIGMA_VY] ** 2 * dt
        s[SO_P12] = p12 - dt * p22
        s[SO_P22] = p22 + p[SO_SIGMA_BIAS_RW] ** 2 * dt
    # model correction
    eta_max = max(eta_front, eta_rear)
    mu_m = mu * max(1.0, 1.05 * eta_max) if eta_max == eta_max else mu
    s[SO_MU_MODEL] = mu_m
    fxf = fxf_n if fxf_n == fxf_n else 0.0
    fxr = fxr_n if fxr_n == fxr_n else 0.0
    vy = s[SO_VY]
    lf, lr = p[SO_LF], p[SO_LR]
    af = math.atan((vy + lf * r) / vx) - delta
    ar = math.atan((vy - lr * r) / vx)
    s[SO_ALPHA_F], s[SO_ALPHA_R] = af, ar
    if fzf_n > 0.0 and fzr_n > 0.0:
        kf, sl_f, kr, sl_r = int(p[SO_KIND_F]), int(p[SO_SLOT_F]), int(p[SO_KIND_R]), int(p[SO_SLOT_R])
        s_f = axle_slip_nb(kf, sl_f, pf, fxf, fzf_n, mu_m, af, s[SO_SLIP_F])
        s_r = axle_slip_nb(kr, sl_r, pr, fxr, fzr_n, mu_m, ar, s[SO_SLIP_R])
        s[SO_SLIP_F], s[SO_SLIP_R] = s_f, s_r
        # model_ay at vy (slip angles af, ar above) and at vy + dv, inlined
        m, dv = p[SO_M], p[SO_DV]
        cd, fx_sd = math.cos(delta), fxf * math.sin(delta)
        h0 = (tire_forces(kf, sl_f, s_f, af, fzf_n, mu_m, pf)[1] * cd + fx_sd
              + tire_forces(kr, sl_r, s_r, ar, fzr_n, mu_m, pr)[1]) / m
        vy1 = vy + dv
        af1 = math.atan((vy1 + lf * r) / vx) - delta
        ar1 = math.atan((vy1 - lr * r) / vx)
        h1 = (tire_forces(kf, sl_f, s_f, af1, fzf_n, mu_m, pf)[1] * cd + fx_sd
              + tire_forces(kr, sl_r, s_r, ar1, fzr_n, mu_m, pr)[1]) / m
        g = (h1 - h0) / dv
        # Trust region of the correction. Near the peak of the force-slip
        # curve the slope g is small and a Kalman step innov / g lands far on
        # the other side of the peak, where the model fits the measurement
        # again (a false root the kinematics cannot leave in steady
        # cornering). So a correction is made only while g has the sign of
        # the linear range (the rear cornering stiffness's), and one cycle
        # moves vy by at most half the rear axle's linear range of slip,
        # vx * 0.5 mu Fz_r / |C_r| (the slip angle at which the linear force
        # would reach the friction limit).
        # The bias is learnt only where the model is linear at the estimate
        # too (g at least half the linear-range slope (C_f cos delta + C_r) /
        # (m vx)): an innovation near the peak says vy is off, not the bias.
        c_r = rear_stiffness_nb(p, pr, fzr_n, mu_m)
        c_f = tire_forces(kf, sl_f, 0.0, 1e-4, fzf_n, mu_m, pf)[1] / 1e-4
        g_lin = (c_f * cd + c_r) / (m * vx)
        step_max = 0.5 * vx * mu_m * fzr_n / abs(c_r) if c_r != 0.0 and c_r == c_r else 0.0
        if eta_max == eta_max:
            w = linearity_weight_nb(p, eta_front / max(1.0, 1.05 * eta_max), eta_rear / max(1.0, 1.05 * eta_max))
        else:
            w = p[SO_MIN_WEIGHT]
        s[SO_WEIGHT], s[SO_AY_MODEL], s[SO_AY_SLOPE] = w, h0, g
        rn = (p[SO_SIGMA_AY] / w) ** 2
        p11, p12, p22 = s[SO_P11], s[SO_P12], s[SO_P22]
        a1 = g * p11 + p12
        a2 = g * p12 + p22
        sv = g * a1 + a2 + rn
        innov = ay - (h0 + b)
        rising = g * c_r > 0.0
        k1 = a1 / sv if rising else 0.0
        if w >= 1.0 and rising and g / g_lin >= 0.5:
            k2 = a2 / sv
            s[SO_BIAS] = b + k2 * innov
            s[SO_P22] = p22 - k2 * a2
        s[SO_VY] = vy + min(step_max, max(-step_max, k1 * innov))
        s[SO_P11] = p11 - k1 * a1
        s[SO_P12] = p12 - k1 * a2
    else:
        s[SO_WEIGHT] = s[SO_AY_MODEL] = s[SO_AY_SLOPE] = math.nan
    vy = s[SO_VY]
    beta = math.atan2(vy, vx)
    s[SO_BETA] = beta
    vx_dot = ax_mps2 + r * vy if ax_mps2 == ax_mps2 else 0.0
    beta_dot = (vx * vy_dot_kin - vy * vx_dot) / (vx * vx + vy * vy)
    s[SO_BETA_DOT] = beta_dot
    s[SO_VALID] = 1.0 if (math.isfinite(beta) and math.isfinite(beta_dot)) else 0.0
    return beta


class SideslipObserver:
    """Model-based / kinematic side-slip estimate beta [rad] (module doc).

    ``params``/``state``: float64 vectors of SO_NP/SO_NS to keep them in
    (views into the estimator bank's arrays), else the observer owns its own."""

    __slots__ = ("front", "rear", "_p", "_s")

    m = slot(SO_M, params=True)
    lf = slot(SO_LF, params=True)
    lr = slot(SO_LR, params=True)
    sigma_vy = slot(SO_SIGMA_VY, "vy process noise [m/s per sqrt(s)]", params=True)
    sigma_bias_rw = slot(SO_SIGMA_BIAS_RW, "ay bias random walk [m/s^2 per sqrt(s)]", params=True)
    sigma_ay = slot(SO_SIGMA_AY, "ay noise + model error in the linear range [m/s^2]", params=True)
    utilization_linear = slot(SO_U_LIN, params=True)
    utilization_saturated = slot(SO_U_SAT, params=True)
    min_weight = slot(SO_MIN_WEIGHT, params=True)
    min_speed_mps = slot(SO_MIN_SPEED, params=True)
    dv = slot(SO_DV, "vy step of the numeric Jacobian [m/s]", params=True)
    vy_mps = slot(SO_VY)
    ay_bias_mps2 = slot(SO_BIAS)
    p11 = slot(SO_P11)
    p12 = slot(SO_P12)
    p22 = slot(SO_P22)
    beta_rad = slot(SO_BETA)
    beta_dot_radps = slot(SO_BETA_DOT)
    weight = slot(SO_WEIGHT)
    ay_model_mps2 = slot(SO_AY_MODEL)
    ay_slope_1ps = slot(SO_AY_SLOPE)
    mu_model = slot(SO_MU_MODEL)
    slip_front = slot(SO_SLIP_F)
    slip_rear = slot(SO_SLIP_R)
    alpha_front_rad = slot(SO_ALPHA_F)
    alpha_rear_rad = slot(SO_ALPHA_R)
    valid = flag(SO_VALID)
    _init = flag(SO_INIT)

    def __init__(
        self,
        vehicle: VehicleParams,
        front_tire: TireModel,
        rear_tire: TireModel,
        sigma_vy: float = 0.2,
        sigma_bias_rw: float = 0.003,
        sigma_ay: float = 0.3,
        utilization_linear: float = 0.5,
        utilization_saturated: float = 0.85,
        min_weight: float = 0.03,
        min_speed_mps: float = 3.0,
        *,
        params: np.ndarray | None = None,
        state: np.ndarray | None = None,
    ):
        if not utilization_saturated > utilization_linear:
            raise ValueError("utilization_saturated must exceed utilization_linear")
        self.front = ScalarTire(front_tire)
        self.rear = ScalarTire(rear_tire)
        p = self._p = bind(params, SO_NP, "SideslipObserver parameters")
        p[SO_M] = vehicle.mass_kg
        p[SO_LF], p[SO_LR] = vehicle.lf_m, vehicle.lr_m
        p[SO_SIGMA_VY] = sigma_vy
        p[SO_SIGMA_BIAS_RW] = sigma_bias_rw
        p[SO_SIGMA_AY] = sigma_ay
        p[SO_U_LIN] = utilization_linear
        p[SO_U_SAT] = utilization_saturated
        p[SO_MIN_WEIGHT] = min_weight
        p[SO_MIN_SPEED] = min_speed_mps
        p[SO_DV] = 0.01
        p[SO_KIND_F], p[SO_SLOT_F] = self.front.kind, self.front.slot
        p[SO_KIND_R], p[SO_SLOT_R] = self.rear.kind, self.rear.slot
        s = self._s = bind(state, SO_NS, "SideslipObserver state")
        s[:] = _NAN
        s[SO_VY] = 0.0
        s[SO_BIAS] = 0.0
        s[SO_P11], s[SO_P12], s[SO_P22] = 1.0, 0.0, 0.2**2
        s[SO_SLIP_F] = s[SO_SLIP_R] = 0.0
        s[SO_VALID] = s[SO_INIT] = 0.0

    def reset(self) -> None:
        self._init = False
        self.valid = False
        self.vy_mps = 0.0

    def update(
        self,
        dt: float,
        vx_mps: float,
        yaw_rate_radps: float,
        ay_mps2: float,
        ax_mps2: float,
        delta_rad: float,
        fxf_n: float, fxr_n: float, fzf_n: float, fzr_n: float,
        mu: float,
        eta_front: float, eta_rear: float,
    ) -> float:
        """One cycle; returns beta [rad] (NaN when invalid)."""
        f = float
        return observer_update(self._s, self._p, self.front.params, self.rear.params, f(dt), f(vx_mps),
                               f(yaw_rate_radps), f(ay_mps2), f(ax_mps2), f(delta_rad), f(fxf_n), f(fxr_n),
                               f(fzf_n), f(fzr_n), f(mu), f(eta_front), f(eta_rear))
