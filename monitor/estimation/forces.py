"""Axle force estimators: vertical, longitudinal and lateral axle forces and
the tire utilization (seed 6.1.3, 6.1.5, fig. 2.18).

Forces are axle forces [N] in the axle's wheel frame (front: rotated by the
road-wheel angle delta), ISO 8855 signs: Fx > 0 propels, Fy > 0 pushes left.

The equations are numba functions over each estimator's float64 parameter
and state vectors (monitor.estimation._state), called by the classes and,
in one compiled call, by the estimator bank.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from monitor.estimation._state import bind, flag, slot
from monitor.vehicle.params import G, VehicleParams

_NAN = math.nan

# ---- parameter and state vectors ----------------------------------------------------
#: axle loads: parameters m, lf, lr, h, L; state Fzf, Fzr, valid
AL_M, AL_LF, AL_LR, AL_H, AL_L = range(5)
AL_NP = 5
AL_FZF, AL_FZR, AL_VALID = range(3)
AL_NS = 3
#: longitudinal forces: parameters Re, J per axle, rolling resistance coefficient; state Fxf, Fxr, valid
LO_RE, LO_J, LO_FRR = range(3)
LO_NP = 3
#: wheel speed [rad/s] below which the rolling resistance fades out linearly (it opposes the rotation)
LO_W_ROLL = 1.0
LO_FXF, LO_FXR, LO_VALID = range(3)
LO_NS = 3
#: lateral forces: parameters m, Iz, lf, lr, L; state Fyf, Fyr, valid
LA_M, LA_IZ, LA_LF, LA_LR, LA_L = range(5)
LA_NP = 5
LA_FYF, LA_FYR, LA_VALID = range(3)
LA_NS = 3
#: utilization: state front, rear, valid
UT_FRONT, UT_REAR, UT_VALID = range(3)
UT_NS = 3


@njit(cache=True, nogil=True)
def axle_load_update(s, p, ax_mps2):  # pragma: no cover - compiled
    """AxleLoadEstimator.update on state s, parameters p."""
    k = p[AL_M] / p[AL_L]
    if ax_mps2 == ax_mps2:
        s[AL_FZF] = max(k * (G * p[AL_LR] - p[AL_H] * ax_mps2), 0.0)
        s[AL_FZR] = max(k * (G * p[AL_LF] + p[AL_H] * ax_mps2), 0.0)
        s[AL_VALID] = 1.0
    else:
        s[AL_FZF] = s[AL_FZR] = math.nan
        s[AL_VALID] = 0.0


@njit(cache=True, nogil=True)
def _rolling_resistance(frr, fz_n, w_radps):  # pragma: no cover - compiled
    """Rolling resistance [N] of an axle at load fz_n turning at w_radps:
    f_rr Fz, opposing the rotation, faded out linearly below LO_W_ROLL; 0
    when the load or the speed is unknown."""
    if not (frr > 0.0 and fz_n > 0.0 and w_radps == w_radps):
        return 0.0
    x = w_radps / LO_W_ROLL
    return frr * fz_n * (x if -1.0 < x < 1.0 else (1.0 if x > 0.0 else -1.0))


@njit(cache=True, nogil=True)
def longitudinal_update(s, p, propulsion_nm, brake_front_nm, brake_rear_nm, front_wheel_accel_radps2,
                        rear_wheel_accel_radps2, fz_front_n=0.0, fz_rear_n=0.0, front_wheel_radps=0.0,
                        rear_wheel_radps=0.0):  # pragma: no cover - compiled
    """LongitudinalForceEstimator.update on state s, parameters p."""
    fxf = ((propulsion_nm - brake_front_nm - p[LO_J] * front_wheel_accel_radps2) / p[LO_RE]
           - _rolling_resistance(p[LO_FRR], fz_front_n, front_wheel_radps))
    fxr = ((-brake_rear_nm - p[LO_J] * rear_wheel_accel_radps2) / p[LO_RE]
           - _rolling_resistance(p[LO_FRR], fz_rear_n, rear_wheel_radps))
    if math.isfinite(fxf) and math.isfinite(fxr):
        s[LO_FXF], s[LO_FXR], s[LO_VALID] = fxf, fxr, 1.0
    else:
        s[LO_FXF], s[LO_FXR], s[LO_VALID] = math.nan, math.nan, 0.0


@njit(cache=True, nogil=True)
def lateral_update(s, p, ay_mps2, yaw_accel_radps2, delta_rad, fxf_n):  # pragma: no cover - compiled
    """LateralForceEstimator.update on state s, parameters p."""
    may = p[LA_M] * ay_mps2
    izr = p[LA_IZ] * yaw_accel_radps2
    a = (may * p[LA_LR] + izr) / p[LA_L]
    fyr = (may * p[LA_LF] - izr) / p[LA_L]
    # Fxf unknown makes the sin(delta) term unknown; at delta = 0 it drops out.
    fx_term = fxf_n * math.sin(delta_rad) if delta_rad != 0.0 else 0.0
    fyf = (a - fx_term) / math.cos(delta_rad)
    if math.isfinite(fyf) and math.isfinite(fyr):
        s[LA_FYF], s[LA_FYR], s[LA_VALID] = fyf, fyr, 1.0
    else:
        s[LA_FYF], s[LA_FYR], s[LA_VALID] = math.nan, math.nan, 0.0


@njit(cache=True, nogil=True)
def utilization(fx_n, fy_n, fz_n, mu):  # pragma: no cover - compiled
    """Tire utilization eta = sqrt(Fx^2 + Fy^2) / (mu Fz) [-] (seed 6.1.5);
    NaN for an unloaded axle or unknown inputs."""
    cap = mu * fz_n
    if not cap > 0.0:
        return math.nan
    return math.hypot(fx_n, fy_n) / cap


@njit(cache=True, nogil=True)
def utilization_update(s, fxf, fyf, fzf, fxr, fyr, fzr, mu):  # pragma: no cover - compiled
    """UtilizationEstimator.update on state s."""
    front = utilization(fxf, fyf, fzf, mu)
    rear = utilization(fxr, fyr, fzr, mu)
    s[UT_FRONT] = front
    s[UT_REAR] = rear
    s[UT_VALID] = 1.0 if (math.isfinite(front) and math.isfinite(rear)) else 0.0


def axle_load_params(vehicle: VehicleParams, out: np.ndarray | None = None) -> np.ndarray:
    p = bind(out, AL_NP, "AxleLoadEstimator parameters")
    p[:] = (vehicle.mass_kg, vehicle.lf_m, vehicle.lr_m, vehicle.cog_height_m, vehicle.wheelbase_m)
    return p


def longitudinal_params(vehicle: VehicleParams, out: np.ndarray | None = None,
                        rolling_resistance: float | None = None) -> np.ndarray:
    p = bind(out, LO_NP, "LongitudinalForceEstimator parameters")
    frr = vehicle.rolling_resistance if rolling_resistance is None else rolling_resistance
    p[:] = (vehicle.wheel_radius_m, 2.0 * vehicle.wheel_inertia_kgm2, frr)
    return p


def lateral_params(vehicle: VehicleParams, out: np.ndarray | None = None) -> np.ndarray:
    p = bind(out, LA_NP, "LateralForceEstimator parameters")
    p[:] = (vehicle.mass_kg, vehicle.yaw_inertia_kgm2, vehicle.lf_m, vehicle.lr_m, vehicle.wheelbase_m)
    return p


def _nan_state(state: np.ndarray | None, n: int, valid: int, name: str) -> np.ndarray:
    s = bind(state, n, name)
    s[:] = _NAN
    s[valid] = 0.0
    return s


class AxleLoadEstimator:
    """Vertical axle loads with longitudinal load transfer:
    Fzf = m (g lr - h ax) / L, Fzr = m (g lf + h ax) / L [N], from the
    measured longitudinal acceleration ax [m/s^2]; each floored at zero."""

    __slots__ = ("_p", "_s")

    m = slot(AL_M, params=True)
    lf = slot(AL_LF, params=True)
    lr = slot(AL_LR, params=True)
    h = slot(AL_H, params=True)
    L = slot(AL_L, params=True)
    fzf_n = slot(AL_FZF)
    fzr_n = slot(AL_FZR)
    valid = flag(AL_VALID)

    def __init__(self, vehicle: VehicleParams, *, params: np.ndarray | None = None, state: np.ndarray | None = None):
        self._p = axle_load_params(vehicle, params)
        self._s = _nan_state(state, AL_NS, AL_VALID, "AxleLoadEstimator state")

    def update(self, ax_mps2: float) -> None:
        axle_load_update(self._s, self._p, float(ax_mps2))


class LongitudinalForceEstimator:
    """Longitudinal axle forces from the wheel spin equations (seed 6.1.3):
    J w' = T - Re Fx - Re f_rr Fz sgn(w), so

        Fxf = (Tp - Tb_f - J_wf w_f') / Re - f_rr Fzf,   Fxr = (-Tb_r - J_wr w_r') / Re - f_rr Fzr,

    with the propulsion torque Tp already net of the driveline inertia it
    reflects (see PropulsionTorqueEstimator), J_w = 2 x wheel spin inertia per
    axle, and w' the filtered wheel accelerations [rad/s^2] (never a raw
    finite difference). Fx is the tires' slip force, the force the road
    puts on the car through the tire's slip; the rolling resistance f_rr Fz
    (the contact patch's pressure ahead of the axle: a moment on the wheel,
    no slip) is the rest of the torque balance, taken off with the axle
    load Fz [N] and opposing the wheel's rotation (faded out below 1 rad/s).
    The coefficient is ``rolling_resistance`` (the estimators' setting), by
    default the vehicle's; 0 books it as slip force."""

    __slots__ = ("_p", "_s")

    re = slot(LO_RE, params=True)
    j_axle = slot(LO_J, params=True)
    fxf_n = slot(LO_FXF)
    fxr_n = slot(LO_FXR)
    valid = flag(LO_VALID)

    def __init__(self, vehicle: VehicleParams, *, params: np.ndarray | None = None, state: np.ndarray | None = None,
                 rolling_resistance: float | None = None):
        self._p = longitudinal_params(vehicle, params, rolling_resistance)
        self._s = _nan_state(state, LO_NS, LO_VALID, "LongitudinalForceEstimator state")

    def update(
        self,
        propulsion_nm: float,
        brake_front_nm: float,
        brake_rear_nm: float,
        front_wheel_accel_radps2: float,
        rear_wheel_accel_radps2: float,
        fz_front_n: float = 0.0,
        fz_rear_n: float = 0.0,
        front_wheel_radps: float = 0.0,
        rear_wheel_radps: float = 0.0,
    ) -> None:
        """Axle torques [Nm], filtered wheel accelerations [rad/s^2]; the
        axle loads [N] and mean wheel speeds [rad/s] for the rolling
        resistance (0: none taken off)."""
        longitudinal_update(self._s, self._p, float(propulsion_nm), float(brake_front_nm), float(brake_rear_nm),
                            float(front_wheel_accel_radps2), float(rear_wheel_accel_radps2), float(fz_front_n),
                            float(fz_rear_n), float(front_wheel_radps), float(rear_wheel_radps))


class LateralForceEstimator:
    """Lateral axle forces from the planar force and yaw balances (seed fig. 2.18):

        m ay   = Fyf cos(delta) + Fxf sin(delta) + Fyr
        Iz r'  = lf (Fyf cos(delta) + Fxf sin(delta)) - lr Fyr

    solved in closed form with A = Fyf cos(delta) + Fxf sin(delta):
    A = (m ay lr + Iz r') / L, Fyr = (m ay lf - Iz r') / L,
    Fyf = (A - Fxf sin(delta)) / cos(delta). ay [m/s^2] and r' [rad/s^2]
    should be filtered alike (same group delay)."""

    __slots__ = ("_p", "_s")

    m = slot(LA_M, params=True)
    iz = slot(LA_IZ, params=True)
    lf = slot(LA_LF, params=True)
    lr = slot(LA_LR, params=True)
    L = slot(LA_L, params=True)
    fyf_n = slot(LA_FYF)
    fyr_n = slot(LA_FYR)
    valid = flag(LA_VALID)

    def __init__(self, vehicle: VehicleParams, *, params: np.ndarray | None = None, state: np.ndarray | None = None):
        self._p = lateral_params(vehicle, params)
        self._s = _nan_state(state, LA_NS, LA_VALID, "LateralForceEstimator state")

    def update(self, ay_mps2: float, yaw_accel_radps2: float, delta_rad: float, fxf_n: float) -> None:
        lateral_update(self._s, self._p, float(ay_mps2), float(yaw_accel_radps2), float(delta_rad), float(fxf_n))


class UtilizationEstimator:
    """Per-axle utilization from the estimated forces and the friction used."""

    __slots__ = ("_s",)

    front = slot(UT_FRONT)
    rear = slot(UT_REAR)
    valid = flag(UT_VALID)

    def __init__(self, *, state: np.ndarray | None = None) -> None:
        self._s = _nan_state(state, UT_NS, UT_VALID, "UtilizationEstimator state")

    def update(self, fxf: float, fyf: float, fzf: float, fxr: float, fyr: float, fzr: float, mu: float) -> None:
        utilization_update(self._s, float(fxf), float(fyf), float(fzf), float(fxr), float(fyr), float(fzr),
                           float(mu))
