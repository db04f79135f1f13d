"""All estimators of the monitor, updated once per cycle from a
:class:`~monitor.busio.signals.SignalSnapshot` in dependency order:

1. filtered wheel accelerations, yaw acceleration and ay (second-order
   state-variable filters, monitor.estimation.filters), steering rate (the
   signal, else derived);
2. propulsion torque (needs the front wheel acceleration), brake torques;
3. vertical axle loads (ax), longitudinal axle forces (the tires' slip forces: net of
   the rolling resistance);
4. friction used: the bus estimate when usable (and of sufficient quality),
   else the configured conservative default;
5. lateral axle forces (they need no speed);
6. vehicle speed (wheel speeds + ax; uses vy of the previous cycle), utilization;
7. side-slip: the measurement when configured/usable, else the observer
   (which runs every cycle regardless, so it is warm when needed and its
   error against a measurement can be reported; with the friction the
   monitor believes when the tires showed less than the bus value);
8. rear wheel slip ratios (lock-up detection).

Signals that are not usable enter as NaN; every output is NaN while its
estimator is invalid. No I/O.

The whole cycle is one compiled (numba) call, :func:`bank_step`, over one
float64 parameter vector and one state vector shared by all estimators:
each estimator object of the bank (``bank.speed``, ``bank.observer``, ...)
is a view into its part of them, and the equations are each estimator
module's own compiled functions, so the bank runs the same code as the
estimators used on their own.
"""


from __future__ import annotations

import math
import operator
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

import monitor.estimation.filters as _filters
import monitor.estimation.forces as _forces
import monitor.estimation.sideslip as _sideslip
import monitor.estimation.speed as _speed
import monitor.estimation.tire_eval as _tire_eval
import monitor.estimation.torques as _torques
import monitor.tires.brush as _brush
import monitor.tires.dugoff as _dugoff
import monitor.tires.linear as _linear
import monitor.tires.magic_formula_kernel as _mfk
import monitor.tires.slip as _slip
from monitor.busio.signals import CANONICAL_INDEX, SignalSnapshot, SignalStatus
from monitor.codes import slot_enum
from monitor.estimation.config import EstimatorConfig
from monitor.numba_cache import drop_stale_cache
from monitor.tires.base import TireModel
from monitor.vehicle.params import BrakeParams, DrivelineParams, VehicleParams

# bank_step has every estimator's compiled functions (and the tire kernels) compiled into it
drop_stale_cache(__file__, [_filters, _forces, _sideslip, _speed, _tire_eval, _torques, _brush, _dugoff, _linear,
                            _mfk, _slip])

from monitor.estimation.filters import FD_GAP, FD_N, FD_NP, FD_WN, FD_X1, FilteredDerivative, fd_update_or_reset  # noqa: E402,E501
from monitor.estimation.forces import (  # noqa: E402
    AL_FZF,
    AL_FZR,
    AL_NP,
    AL_NS,
    LA_FYF,
    LA_FYR,
    LA_NP,
    LA_NS,
    LO_FXF,
    LO_FXR,
    LO_NP,
    LO_NS,
    UT_FRONT,
    UT_NS,
    UT_REAR,
    AxleLoadEstimator,
    LateralForceEstimator,
    LongitudinalForceEstimator,
    UtilizationEstimator,
    axle_load_update,
    lateral_update,
    longitudinal_update,
    utilization,
    utilization_update,
)
from monitor.estimation.sideslip import (  # noqa: E402
    SO_BETA,
    SO_BETA_DOT,
    SO_BIAS,
    SO_NP,
    SO_NS,
    SO_WEIGHT,
    SideslipObserver,
    observer_update,
)
from monitor.estimation.speed import (  # noqa: E402
    SP_BIAS,
    SP_NP,
    SP_NS,
    SP_P11,
    SP_VX_FRONT,
    SP_VX_REAR,
    VehicleSpeedEstimator,
    speed_update,
)
from monitor.estimation.torques import (  # noqa: E402
    BT_FL,
    BT_FR,
    BT_FRONT,
    BT_NP,
    BT_NS,
    BT_REAR,
    BT_RL,
    BT_RR,
    PT_GEAR,
    PT_INFERRED,
    PT_NP,
    PT_NS,
    BrakeTorqueEstimator,
    PropulsionTorqueEstimator,
    brake_update,
    propulsion_update,
)

_NAN = math.nan
_NOT_MAPPED = SignalStatus.NOT_MAPPED

#: the signals EstimatorBank.update reads, in the order of the input vector
_INPUTS = (
    "wheel_speed_fl", "wheel_speed_fr", "wheel_speed_rl", "wheel_speed_rr", "yaw_rate", "accel_x", "accel_y",
    "steering_wheel_angle", "steering_wheel_rate", "engine_torque", "engine_speed", "gear", "front_axle_torque",
    "brake_pressure_fl", "brake_pressure_fr", "brake_pressure_rl", "brake_pressure_rr", "brake_pressure_front",
    "brake_pressure_rear", "brake_pressure_master", "ground_speed", "friction_estimate", "friction_quality",
    "sideslip_angle", "lateral_velocity",
)
#: slot of each input signal in the input vector, named after the signal (``inp[IN.yaw_rate]``)
IN = slot_enum("IN", _INPUTS, __name__)


#: _INPUTS picked from SignalSnapshot.usable_values()
_PICK_INPUTS = operator.itemgetter(*(CANONICAL_INDEX[n] for n in _INPUTS))


_MU_MAX = 1.5

#: EstimatorConfig.sideslip_source by code
SIDESLIP_SOURCES = ("auto", "measured", "observer")


@njit(cache=True, nogil=True)
def wheel_slip_ratio(w_re, v):  # pragma: no cover - compiled
    """Slip ratio of seed eq. 2.1 [-] from w Re and the wheel-centre speed v
    [m/s]; 0 below 0.5 m/s (standstill)."""
    if abs(w_re) < 0.5 and abs(v) < 0.5:
        return 0.0
    if abs(w_re) > abs(v):
        return (w_re - v) / abs(w_re)
    return (w_re - v) / abs(v)


@njit(cache=True, nogil=True)
def friction_used(mu_bus, quality, quality_mapped, quality_min, default_friction):  # pragma: no cover - compiled
    """(mu used, came from the bus) (see EstimatorBank.friction); mu_bus and
    quality NaN when not usable."""
    if mu_bus == mu_bus and 0.0 < mu_bus <= _MU_MAX:
        if quality_min > 0.0 and quality_mapped:
            if not quality >= quality_min:
                return default_friction, False
        return mu_bus, True
    return default_friction, False


@njit(cache=True, nogil=True)
def measured_beta(beta_signal, vy_signal, vx):  # pragma: no cover - compiled
    """beta [rad] from a side-slip signal, or atan2(vy, vx) from a lateral
    velocity signal; NaN when neither is usable."""
    if beta_signal == beta_signal:
        return beta_signal
    if vy_signal == vy_signal and vx == vx and vx > 0.0:
        return math.atan2(vy_signal, vx)
    return math.nan


@dataclass(slots=True)
class Estimates:
    """One cycle's estimates (SI). NaN where unknown."""

    dt_s: float = _NAN
    wheel_speed_front_radps: float = _NAN  #: mean of the front wheels
    wheel_speed_rear_radps: float = _NAN
    wheel_accel_front_radps2: float = _NAN  #: filtered
    wheel_accel_rear_radps2: float = _NAN
    yaw_rate_radps: float = _NAN
    yaw_accel_radps2: float = _NAN  #: filtered
    ax_mps2: float = _NAN
    ay_mps2: float = _NAN
    ay_filtered_mps2: float = _NAN
    steering_wheel_angle_rad: float = _NAN
    steering_wheel_rate_radps: float = _NAN
    delta_rad: float = _NAN  #: road-wheel angle
    gear_used: int = -1  #: gear of the propulsion estimate (-1 unknown, 0 neutral)
    gear_inferred: bool = False
    propulsion_torque_nm: float = _NAN  #: front-axle hub torque, net of reflected inertia
    brake_torque_fl_nm: float = _NAN
    brake_torque_fr_nm: float = _NAN
    brake_torque_rl_nm: float = _NAN
    brake_torque_rr_nm: float = _NAN
    brake_torque_front_nm: float = _NAN
    brake_torque_rear_nm: float = _NAN
    front_net_torque_nm: float = _NAN  #: propulsion - front brake
    fz_front_n: float = _NAN
    fz_rear_n: float = _NAN
    fx_front_n: float = _NAN
    fx_rear_n: float = _NAN
    fy_front_n: float = _NAN
    fy_rear_n: float = _NAN
    mu: float = _NAN  #: friction used
    mu_from_bus: bool = False
    vx_mps: float = _NAN
    vx_sigma_mps: float = _NAN
    ax_bias_mps2: float = _NAN
    vx_front_wheels_mps: float = _NAN
    vx_rear_wheels_mps: float = _NAN
    utilization_front: float = _NAN
    utilization_rear: float = _NAN
    beta_rad: float = _NAN  #: the side-slip used
    beta_dot_radps: float = _NAN
    beta_measured: bool = False
    beta_observer_rad: float = _NAN
    beta_measured_rad: float = _NAN
    vy_mps: float = _NAN
    ay_bias_mps2: float = _NAN
    observer_weight: float = _NAN
    slip_rl: float = _NAN
    slip_rr: float = _NAN

    @property
    def rear_slip_ratio_min(self) -> float:
        """The lower (more braked) rear wheel slip ratio; NaN if unknown."""
        a, b = self.slip_rl, self.slip_rr
        if a != a or b != b:
            return _NAN
        return a if a < b else b


#: the output vector of bank_step: one slot per Estimates field, in field order, named after the field
#: (``out[E.slip_rr]``); numba compiles the members in as constants
E = slot_enum("E", (f.name for f in fields(Estimates)), __name__)
E_N = len(E)
#: the slots of int and bool fields (the vector holds float64)
_E_INT = tuple(E[f.name] for f in fields(Estimates) if f.type in (int, "int"))
_E_BOOL = tuple(E[f.name] for f in fields(Estimates) if f.type in (bool, "bool"))

# ---- the bank's own parameters and state, then every estimator's, in one vector each ----
BK_STEERING_RATIO, BK_RE, BK_HALF_TR, BK_DEFAULT_MU, BK_QUALITY_MIN, BK_SIDESLIP_SOURCE = range(6)
BK_NP = 6
BK_T_PREV, BK_VY_PREV = range(2)
BK_NS = 2


def _layout(blocks: tuple[tuple[str, int], ...]) -> tuple[dict[str, int], int]:
    off, at = {}, 0
    for name, n in blocks:
        off[name] = at
        at += n
    return off, at


_P_OFF, N_PARAMS = _layout((("bank", BK_NP), ("f_wheel_front", FD_NP), ("f_wheel_rear", FD_NP), ("f_yaw", FD_NP),
                            ("f_ay", FD_NP), ("f_steer", FD_NP), ("propulsion", PT_NP), ("brakes", BT_NP),
                            ("loads", AL_NP), ("longitudinal", LO_NP), ("lateral", LA_NP), ("speed", SP_NP),
                            ("observer", SO_NP)))
_S_OFF, N_STATE = _layout((("bank", BK_NS), ("f_wheel_front", FD_N), ("f_wheel_rear", FD_N), ("f_yaw", FD_N),
                           ("f_ay", FD_N), ("f_steer", FD_N), ("propulsion", PT_NS), ("brakes", BT_NS),
                           ("loads", AL_NS), ("longitudinal", LO_NS), ("lateral", LA_NS), ("utilization", UT_NS),
                           ("speed", SP_NS), ("observer", SO_NS)))
P_BANK, P_FWF, P_FWR, P_FYAW, P_FAY, P_FSTEER = (_P_OFF[k] for k in ("bank", "f_wheel_front", "f_wheel_rear",
                                                                     "f_yaw", "f_ay", "f_steer"))
P_PROP, P_BRAKE, P_LOAD, P_LON, P_LAT, P_SPEED, P_OBS = (_P_OFF[k] for k in ("propulsion", "brakes", "loads",
                                                                              "longitudinal", "lateral", "speed",
                                                                              "observer"))
S_BANK, S_FWF, S_FWR, S_FYAW, S_FAY, S_FSTEER = (_S_OFF[k] for k in ("bank", "f_wheel_front", "f_wheel_rear",
                                                                     "f_yaw", "f_ay", "f_steer"))
S_PROP, S_BRAKE, S_LOAD, S_LON, S_LAT, S_UTIL, S_SPEED, S_OBS = (_S_OFF[k] for k in (
    "propulsion", "brakes", "loads", "longitudinal", "lateral", "utilization", "speed", "observer"))


@njit(cache=True, nogil=True)
def _deriv(st, pp, s0, p0, u, dt):  # pragma: no cover - compiled
    return fd_update_or_reset(st[s0:s0 + FD_N], pp[p0 + FD_WN], pp[p0 + FD_GAP], u, dt)


@njit(cache=True, nogil=True)
def bank_step(st, pp, pf, pr, inp, t, quality_mapped, out, mu_cap=math.nan):  # pragma: no cover - compiled
    """One cycle of every estimator (module doc, steps 1-8): state st and
    parameters pp (the bank's layout, S_* / P_*), front and rear tire kernel
    parameters pf, pr, the input signals inp (order of _INPUTS, NaN when not
    usable) at time t [s], the friction the side-slip observer uses at most
    (mu_cap, NaN: the friction used); writes the Estimates fields into out."""
    t_prev = st[S_BANK + BK_T_PREV]
    dt = t - t_prev if t_prev == t_prev else 0.0
    st[S_BANK + BK_T_PREV] = t
    out[E.dt_s] = dt
    w_fl, w_fr = inp[IN.wheel_speed_fl], inp[IN.wheel_speed_fr]
    w_rl, w_rr = inp[IN.wheel_speed_rl], inp[IN.wheel_speed_rr]
    r, ax, ay = inp[IN.yaw_rate], inp[IN.accel_x], inp[IN.accel_y]
    sw, sw_rate = inp[IN.steering_wheel_angle], inp[IN.steering_wheel_rate]
    wf, wr = 0.5 * (w_fl + w_fr), 0.5 * (w_rl + w_rr)
    out[E.wheel_speed_front_radps], out[E.wheel_speed_rear_radps] = wf, wr
    # 1. filtered derivatives
    wf_dot = _deriv(st, pp, S_FWF, P_FWF, wf, dt)
    wr_dot = _deriv(st, pp, S_FWR, P_FWR, wr, dt)
    out[E.wheel_accel_front_radps2], out[E.wheel_accel_rear_radps2] = wf_dot, wr_dot
    out[E.yaw_rate_radps], out[E.ax_mps2], out[E.ay_mps2] = r, ax, ay
    r_dot = _deriv(st, pp, S_FYAW, P_FYAW, r, dt)
    _deriv(st, pp, S_FAY, P_FAY, ay, dt)
    ay_f = st[S_FAY + FD_X1] if ay == ay else math.nan
    out[E.yaw_accel_radps2], out[E.ay_filtered_mps2] = r_dot, ay_f
    sw_rate_derived = _deriv(st, pp, S_FSTEER, P_FSTEER, sw, dt)
    out[E.steering_wheel_angle_rad] = sw
    out[E.steering_wheel_rate_radps] = sw_rate if sw_rate == sw_rate else sw_rate_derived
    delta = sw / pp[P_BANK + BK_STEERING_RATIO]
    out[E.delta_rad] = delta

    # 2. torques
    sp = st[S_PROP:S_PROP + PT_NS]
    tp = propulsion_update(sp, pp[P_PROP:P_PROP + PT_NP], inp[IN.engine_torque], inp[IN.engine_speed], inp[IN.gear],
                           inp[IN.front_axle_torque], wf, wf_dot, dt)  # = the state's torque
    out[E.gear_used], out[E.gear_inferred] = sp[PT_GEAR], sp[PT_INFERRED]
    out[E.propulsion_torque_nm] = tp
    sb = st[S_BRAKE:S_BRAKE + BT_NS]
    brake_update(sb, pp[P_BRAKE:P_BRAKE + BT_NP], inp[IN.brake_pressure_fl], inp[IN.brake_pressure_fr],
                 inp[IN.brake_pressure_rl], inp[IN.brake_pressure_rr], inp[IN.brake_pressure_front],
                 inp[IN.brake_pressure_rear], inp[IN.brake_pressure_master])
    tb_front, tb_rear = sb[BT_FRONT], sb[BT_REAR]
    out[E.brake_torque_fl_nm], out[E.brake_torque_fr_nm] = sb[BT_FL], sb[BT_FR]
    out[E.brake_torque_rl_nm], out[E.brake_torque_rr_nm] = sb[BT_RL], sb[BT_RR]
    out[E.brake_torque_front_nm], out[E.brake_torque_rear_nm] = tb_front, tb_rear
    out[E.front_net_torque_nm] = tp - tb_front

    # 3. axle loads and longitudinal forces
    sl = st[S_LOAD:S_LOAD + AL_NS]
    axle_load_update(sl, pp[P_LOAD:P_LOAD + AL_NP], ax)
    fzf, fzr = sl[AL_FZF], sl[AL_FZR]
    out[E.fz_front_n], out[E.fz_rear_n] = fzf, fzr
    so = st[S_LON:S_LON + LO_NS]
    longitudinal_update(so, pp[P_LON:P_LON + LO_NP], tp, tb_front, tb_rear, wf_dot, wr_dot, fzf, fzr, wf, wr)
    fxf, fxr = so[LO_FXF], so[LO_FXR]
    out[E.fx_front_n], out[E.fx_rear_n] = fxf, fxr

    # 4. friction used
    mu, from_bus = friction_used(inp[IN.friction_estimate], inp[IN.friction_quality], quality_mapped,
                                 pp[P_BANK + BK_QUALITY_MIN], pp[P_BANK + BK_DEFAULT_MU])
    out[E.mu], out[E.mu_from_bus] = mu, 1.0 if from_bus else 0.0

    # 5. lateral forces
    sa = st[S_LAT:S_LAT + LA_NS]
    lateral_update(sa, pp[P_LAT:P_LAT + LA_NP], ay_f, r_dot, delta, fxf)
    fyf, fyr = sa[LA_FYF], sa[LA_FYR]
    out[E.fy_front_n], out[E.fy_rear_n] = fyf, fyr

    # 6. speed, utilization
    ss = st[S_SPEED:S_SPEED + SP_NS]
    vx = speed_update(ss, pp[P_SPEED:P_SPEED + SP_NP], dt, w_fl, w_fr, w_rl, w_rr, ax, r,
                      st[S_BANK + BK_VY_PREV], delta, fxf, fxr, fzf, fzr, mu, inp[IN.ground_speed], fyf, fyr, wf_dot,
                      wr_dot)
    out[E.vx_mps], out[E.vx_sigma_mps], out[E.ax_bias_mps2] = vx, math.sqrt(max(ss[SP_P11], 0.0)), ss[SP_BIAS]
    out[E.vx_front_wheels_mps], out[E.vx_rear_wheels_mps] = ss[SP_VX_FRONT], ss[SP_VX_REAR]
    su = st[S_UTIL:S_UTIL + UT_NS]
    utilization_update(su, fxf, fyf, fzf, fxr, fyr, fzr, mu)
    u_front, u_rear = su[UT_FRONT], su[UT_REAR]
    out[E.utilization_front], out[E.utilization_rear] = u_front, u_rear

    # 7. side-slip
    sv = st[S_OBS:S_OBS + SO_NS]
    # the observer's tire model and its linearity weight with the friction the monitor believes when the tires
    # have shown less than the bus value (mu_cap, the previous cycle's): with the bus's too high friction the
    # model calls a saturating axle linear and pins the slip angles short of the truth
    if mu_cap == mu_cap and 0.0 < mu_cap < mu:
        mu_obs = mu_cap
        u_front_obs = utilization(fxf, fyf, fzf, mu_obs)
        u_rear_obs = utilization(fxr, fyr, fzr, mu_obs)
    else:
        mu_obs, u_front_obs, u_rear_obs = mu, u_front, u_rear
    observer_update(sv, pp[P_OBS:P_OBS + SO_NP], pf, pr, dt, vx, r, ay, ax, delta, fxf, fxr, fzf, fzr, mu_obs,
                    u_front_obs, u_rear_obs)
    out[E.beta_observer_rad] = sv[SO_BETA]
    out[E.ay_bias_mps2], out[E.observer_weight] = sv[SO_BIAS], sv[SO_WEIGHT]
    beta_meas = measured_beta(inp[IN.sideslip_angle], inp[IN.lateral_velocity], vx)
    out[E.beta_measured_rad] = beta_meas
    src = pp[P_BANK + BK_SIDESLIP_SOURCE]
    if src == 1.0 or (src == 0.0 and beta_meas == beta_meas):  # measured, or auto with a measurement
        beta = beta_meas
        out[E.beta_measured] = 1.0
    else:
        beta = sv[SO_BETA]
        out[E.beta_measured] = 0.0
    out[E.beta_rad] = beta
    # beta_dot: the kinematic rate of the observer (ay, r, vx measured) either way
    out[E.beta_dot_radps] = sv[SO_BETA_DOT]
    vy = vx * math.tan(beta) if beta == beta and vx == vx else math.nan
    out[E.vy_mps] = vy
    st[S_BANK + BK_VY_PREV] = vy if vy == vy else 0.0

    # 8. rear wheel slip ratios
    if vx == vx and r == r:
        re, half_tr = pp[P_BANK + BK_RE], pp[P_BANK + BK_HALF_TR]
        out[E.slip_rl] = wheel_slip_ratio(w_rl * re, vx - r * half_tr)
        out[E.slip_rr] = wheel_slip_ratio(w_rr * re, vx + r * half_tr)
    else:
        out[E.slip_rl] = out[E.slip_rr] = math.nan


class EstimatorBank:
    """The estimators of 4.1 wired together (module doc)."""

    def __init__(
        self,
        vehicle: VehicleParams,
        driveline: DrivelineParams,
        brakes: BrakeParams,
        front_tire: TireModel,
        rear_tire: TireModel,
        cfg: EstimatorConfig,
        default_friction: float,
    ):
        self.vehicle = vehicle
        self.cfg = cfg
        self.default_friction = float(default_friction)
        self.re = vehicle.wheel_radius_m
        self.half_tr = 0.5 * vehicle.track_rear_m
        self.steering_ratio = vehicle.steering_ratio
        pp = self._pp = np.zeros(N_PARAMS, dtype=np.float64)
        st = self._st = np.zeros(N_STATE, dtype=np.float64)

        def views(name: str, n_params: int, n_state: int) -> dict:
            out = {"state": st[_S_OFF[name]:_S_OFF[name] + n_state]}
            if n_params:
                out["params"] = pp[_P_OFF[name]:_P_OFF[name] + n_params]
            return out

        self.f_wheel_front = FilteredDerivative(cfg.wheel_accel_cutoff_hz, **views("f_wheel_front", FD_NP, FD_N))
        self.f_wheel_rear = FilteredDerivative(cfg.wheel_accel_cutoff_hz, **views("f_wheel_rear", FD_NP, FD_N))
        self.f_yaw = FilteredDerivative(cfg.yaw_accel_cutoff_hz, **views("f_yaw", FD_NP, FD_N))
        self.f_ay = FilteredDerivative(cfg.yaw_accel_cutoff_hz, **views("f_ay", FD_NP, FD_N))
        self.f_steer = FilteredDerivative(cfg.steering_rate_cutoff_hz, **views("f_steer", FD_NP, FD_N))
        self.propulsion = PropulsionTorqueEstimator(
            driveline, cfg.propulsion_source, gear_tolerance=cfg.gear_tolerance,
            motor_inertia_kgm2=cfg.axle_motor_inertia_kgm2, gear_hold_s=cfg.gear_hold_s,
            **views("propulsion", PT_NP, PT_NS),
        )
        self.brakes = BrakeTorqueEstimator(brakes, **views("brakes", BT_NP, BT_NS))
        self.loads = AxleLoadEstimator(vehicle, **views("loads", AL_NP, AL_NS))
        self.longitudinal = LongitudinalForceEstimator(vehicle, rolling_resistance=cfg.rolling_resistance,
                                                       **views("longitudinal", LO_NP, LO_NS))
        self.lateral = LateralForceEstimator(vehicle, **views("lateral", LA_NP, LA_NS))
        self.utilization = UtilizationEstimator(**views("utilization", 0, UT_NS))
        self.speed = VehicleSpeedEstimator(vehicle, cfg.speed, **views("speed", SP_NP, SP_NS))
        oc = cfg.sideslip
        self.observer = SideslipObserver(
            vehicle, front_tire, rear_tire, sigma_vy=oc.sigma_vy, sigma_bias_rw=oc.sigma_bias_rw,
            sigma_ay=oc.sigma_ay, utilization_linear=oc.utilization_linear,
            utilization_saturated=oc.utilization_saturated, min_weight=oc.min_weight,
            min_speed_mps=oc.min_speed_kmh / 3.6, **views("observer", SO_NP, SO_NS),
        )
        if cfg.sideslip_source not in SIDESLIP_SOURCES:
            raise ValueError(f"estimators.sideslip_source: unknown {cfg.sideslip_source!r}; "
                             f"expected one of {', '.join(SIDESLIP_SOURCES)}")
        b = P_BANK
        pp[b + BK_STEERING_RATIO] = self.steering_ratio
        pp[b + BK_RE] = self.re
        pp[b + BK_HALF_TR] = self.half_tr
        pp[b + BK_DEFAULT_MU] = self.default_friction
        pp[b + BK_QUALITY_MIN] = cfg.friction_quality_min
        pp[b + BK_SIDESLIP_SOURCE] = SIDESLIP_SOURCES.index(cfg.sideslip_source)
        st[S_BANK + BK_T_PREV] = _NAN
        st[S_BANK + BK_VY_PREV] = 0.0
        self._pf = self.observer.front.params
        self._pr = self.observer.rear.params
        self._inp = np.full(len(_INPUTS), _NAN)
        self._out = np.full(E_N, _NAN)
        #: the last update's estimates as a record's values: Estimates field order, ints, booleans as 0/1
        self.record_values: list[float | int] = [_NAN] * E_N
        self._quality_checked = cfg.friction_quality_min > 0.0

    @property
    def t_prev(self) -> float:
        """Time of the previous cycle [s] (NaN before the first)."""
        return float(self._st[S_BANK + BK_T_PREV])

    def friction(self, snap: SignalSnapshot) -> tuple[float, bool]:
        """(mu used, came from the bus): the bus estimate when usable, in
        (0, 1.5] and of quality >= friction_quality_min (when a quality signal
        is mapped), else the configured default."""
        mu, from_bus = friction_used(snap.value("friction_estimate"), snap.value("friction_quality"),
                                     snap["friction_quality"].status is not _NOT_MAPPED,
                                     self.cfg.friction_quality_min, self.default_friction)
        return float(mu), bool(from_bus)

    def update(self, snap: SignalSnapshot, mu_cap: float = _NAN) -> Estimates:
        """Run every estimator once on this cycle's snapshot; the side-slip
        observer uses at most the friction mu_cap (the monitor's belief when
        the tires show less than the bus; NaN: the friction used)."""
        inp = self._inp
        inp[:] = _PICK_INPUTS(snap.usable_values())
        q_mapped = self._quality_checked and snap["friction_quality"].status is not _NOT_MAPPED
        out = self._out
        bank_step(self._st, self._pp, self._pf, self._pr, inp, float(snap.time), q_mapped, out, float(mu_cap))
        vals = out.tolist()
        for k in _E_INT:
            vals[k] = int(vals[k])
        rec = self.record_values = vals.copy()
        for k in _E_BOOL:
            b = vals[k] != 0.0
            vals[k], rec[k] = b, int(b)
        return Estimates(*vals)
