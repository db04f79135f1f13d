"""All estimators of 04-monitor.md 4.1, updated once per cycle from a
:class:`~monitor.busio.signals.SignalSnapshot` in dependency order:

1. filtered wheel accelerations, yaw acceleration and ay (second-order
   state-variable filters, monitor.estimation.filters), steering rate (the
   signal, else derived);
2. propulsion torque (needs the front wheel acceleration), brake torques;
3. vertical axle loads (ax), longitudinal axle forces;
4. friction used: the bus estimate when usable (and of sufficient quality),
   else the configured conservative default;
5. lateral axle forces (they need no speed);
6. vehicle speed (wheel speeds + ax; uses vy of the previous cycle), utilization;
7. side-slip: the measurement when configured/usable, else the observer
   (which runs every cycle regardless, so it is warm when needed and its
   error against a measurement can be reported);
8. rear wheel slip ratios (lock-up detection).

Signals that are not usable enter as NaN; every output is NaN while its
estimator is invalid. No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from monitor.busio.signals import SignalSnapshot, SignalStatus
from monitor.estimation.config import EstimatorConfig
from monitor.estimation.filters import FilteredDerivative
from monitor.estimation.forces import (
    AxleLoadEstimator,
    LateralForceEstimator,
    LongitudinalForceEstimator,
    UtilizationEstimator,
)
from monitor.estimation.sideslip import SideslipObserver
from monitor.estimation.speed import VehicleSpeedEstimator
from monitor.estimation.torques import BrakeTorqueEstimator, PropulsionTorqueEstimator
from monitor.tires.base import TireModel
from monitor.vehicle.params import BrakeParams, DrivelineParams, VehicleParams

_NAN = math.nan
_OK = SignalStatus.OK

#: the signals EstimatorBank.update reads, in the order it unpacks them
_INPUTS = (
    "wheel_speed_fl", "wheel_speed_fr", "wheel_speed_rl", "wheel_speed_rr", "yaw_rate", "accel_x", "accel_y",
    "steering_wheel_angle", "steering_wheel_rate", "engine_torque", "engine_speed", "gear", "front_axle_torque",
    "brake_pressure_fl", "brake_pressure_fr", "brake_pressure_rl", "brake_pressure_rr", "brake_pressure_front",
    "brake_pressure_rear", "brake_pressure_master", "ground_speed",
)


def _usable_values(snap: SignalSnapshot, names: tuple[str, ...]) -> list[float]:
    """``snap.value(n)`` for each name (SI value when OK, else NaN) in one call."""
    if type(snap) is not SignalSnapshot:
        return [snap.value(n) for n in names]
    get = snap._values.get
    unmapped = SignalSnapshot._UNMAPPED
    return [sv.value if sv.status is _OK else _NAN for sv in [get(n, unmapped) for n in names]]
_MU_MAX = 1.5


def wheel_slip_ratio(w_re: float, v: float) -> float:
    """Slip ratio of seed eq. 2.1 [-] from w Re and the wheel-centre speed v
    [m/s]; 0 below 0.5 m/s (standstill, 02-models.md 2.1)."""
    if abs(w_re) < 0.5 and abs(v) < 0.5:
        return 0.0
    if abs(w_re) > abs(v):
        return (w_re - v) / abs(w_re)
    return (w_re - v) / abs(v)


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
        self.f_wheel_front = FilteredDerivative(cfg.wheel_accel_cutoff_hz)
        self.f_wheel_rear = FilteredDerivative(cfg.wheel_accel_cutoff_hz)
        self.f_yaw = FilteredDerivative(cfg.yaw_accel_cutoff_hz)
        self.f_ay = FilteredDerivative(cfg.yaw_accel_cutoff_hz)
        self.f_steer = FilteredDerivative(cfg.steering_rate_cutoff_hz)
        self.propulsion = PropulsionTorqueEstimator(
            driveline, cfg.propulsion_source, gear_tolerance=cfg.gear_tolerance,
            motor_inertia_kgm2=cfg.axle_motor_inertia_kgm2, gear_hold_s=cfg.gear_hold_s,
        )
        self.brakes = BrakeTorqueEstimator(brakes)
        self.loads = AxleLoadEstimator(vehicle)
        self.longitudinal = LongitudinalForceEstimator(vehicle)
        self.lateral = LateralForceEstimator(vehicle)
        self.utilization = UtilizationEstimator()
        sc = cfg.speed
        self.speed = VehicleSpeedEstimator(
            vehicle, sigma_ax=sc.sigma_ax, sigma_bias_rw=sc.sigma_bias_rw, sigma_wheel=sc.sigma_wheel,
            sigma_wheel_rel=sc.sigma_wheel_rel, slip_uncertainty=sc.slip_uncertainty,
            utilization_linear=sc.utilization_linear, saturation_sigma_rel=sc.saturation_sigma_rel,
            sigma_ground=sc.sigma_ground, gate_sigmas=sc.gate_sigmas, accel_mismatch_mps2=sc.accel_mismatch_mps2,
            slip_hold_s=sc.slip_hold_s,
        )
        oc = cfg.sideslip
        self.observer = SideslipObserver(
            vehicle, front_tire, rear_tire, sigma_vy=oc.sigma_vy, sigma_bias_rw=oc.sigma_bias_rw,
            sigma_ay=oc.sigma_ay, utilization_linear=oc.utilization_linear,
            utilization_saturated=oc.utilization_saturated, min_weight=oc.min_weight,
            min_speed_mps=oc.min_speed_kmh / 3.6,
        )
        self.t_prev = _NAN
        self.vy_prev = 0.0

    @staticmethod
    def _deriv(f: FilteredDerivative, u: float, dt: float) -> float:
        if u != u:
            f.reset()
            return _NAN
        return f.update(u, dt)

    def friction(self, snap: SignalSnapshot) -> tuple[float, bool]:
        """(mu used, came from the bus): the bus estimate when usable, in
        (0, 1.5] and of quality >= friction_quality_min (when a quality signal
        is mapped), else the configured default."""
        mu = snap.value("friction_estimate")
        if mu == mu and 0.0 < mu <= _MU_MAX:
            q = snap["friction_quality"]
            if self.cfg.friction_quality_min > 0.0 and q.status is not SignalStatus.NOT_MAPPED:
                if not (q.ok and q.value >= self.cfg.friction_quality_min):
                    return self.default_friction, False
            return mu, True
        return self.default_friction, False

    def update(self, snap: SignalSnapshot) -> Estimates:
        """Run every estimator once on this cycle's snapshot."""
        e = Estimates()
        t = snap.time
        dt = t - self.t_prev if self.t_prev == self.t_prev else 0.0
        self.t_prev = t
        e.dt_s = dt
        (w_fl, w_fr, w_rl, w_rr, r, ax, ay, sw, sw_rate, eng_t, eng_w, gear, axle_t,
         p_fl, p_fr, p_rl, p_rr, p_front, p_rear, p_master, v_ground) = _usable_values(snap, _INPUTS)
        wf, wr = 0.5 * (w_fl + w_fr), 0.5 * (w_rl + w_rr)
        e.wheel_speed_front_radps, e.wheel_speed_rear_radps = wf, wr
        wf_dot = self._deriv(self.f_wheel_front, wf, dt)
        wr_dot = self._deriv(self.f_wheel_rear, wr, dt)
        e.wheel_accel_front_radps2, e.wheel_accel_rear_radps2 = wf_dot, wr_dot
        e.yaw_rate_radps, e.ax_mps2, e.ay_mps2 = r, ax, ay
        r_dot = self._deriv(self.f_yaw, r, dt)
        self._deriv(self.f_ay, ay, dt)
        ay_f = self.f_ay.value if ay == ay else _NAN
        e.yaw_accel_radps2, e.ay_filtered_mps2 = r_dot, ay_f
        sw_rate_derived = self._deriv(self.f_steer, sw, dt)
        e.steering_wheel_angle_rad = sw
        e.steering_wheel_rate_radps = sw_rate if sw_rate == sw_rate else sw_rate_derived
        delta = sw / self.steering_ratio
        e.delta_rad = delta

        prop = self.propulsion
        prop.update(eng_t, eng_w, gear, axle_t, wf, wf_dot, dt)
        e.gear_used, e.gear_inferred = prop.gear, prop.gear_inferred
        e.propulsion_torque_nm = prop.torque_nm
        b = self.brakes
        b.update(p_fl, p_fr, p_rl, p_rr, p_front, p_rear, p_master)
        e.brake_torque_fl_nm, e.brake_torque_fr_nm, e.brake_torque_rl_nm, e.brake_torque_rr_nm = b.wheel_nm
        e.brake_torque_front_nm, e.brake_torque_rear_nm = b.front_nm, b.rear_nm
        e.front_net_torque_nm = prop.torque_nm - b.front_nm

        self.loads.update(ax)
        fzf, fzr = self.loads.fzf_n, self.loads.fzr_n
        e.fz_front_n, e.fz_rear_n = fzf, fzr
        lon = self.longitudinal
        lon.update(prop.torque_nm, b.front_nm, b.rear_nm, wf_dot, wr_dot)
        fxf, fxr = lon.fxf_n, lon.fxr_n
        e.fx_front_n, e.fx_rear_n = fxf, fxr

        mu, from_bus = self.friction(snap)
        e.mu, e.mu_from_bus = mu, from_bus

        lat = self.lateral
        lat.update(ay_f, r_dot, delta, fxf)
        fyf, fyr = lat.fyf_n, lat.fyr_n
        e.fy_front_n, e.fy_rear_n = fyf, fyr

        sp = self.speed
        vx = sp.update(dt, w_fl, w_fr, w_rl, w_rr, ax, r, self.vy_prev, delta, fxf, fxr, fzf, fzr, mu,
                       v_ground, fyf, fyr, wf_dot, wr_dot)
        e.vx_mps, e.vx_sigma_mps, e.ax_bias_mps2 = vx, sp.sigma_vx_mps, sp.ax_bias_mps2
        e.vx_front_wheels_mps, e.vx_rear_wheels_mps = sp.vx_front_mps, sp.vx_rear_mps
        u = self.utilization
        u.update(fxf, fyf, fzf, fxr, fyr, fzr, mu)
        e.utilization_front, e.utilization_rear = u.front, u.rear

        ob = self.observer
        ob.update(dt, vx, r, ay, ax, delta, fxf, fxr, fzf, fzr, mu, u.front, u.rear)
        e.beta_observer_rad = ob.beta_rad
        e.ay_bias_mps2, e.observer_weight = ob.ay_bias_mps2, ob.weight
        beta_meas = self._measured_beta(snap, vx)
        e.beta_measured_rad = beta_meas
        src = self.cfg.sideslip_source
        use_meas = src == "measured" or (src == "auto" and beta_meas == beta_meas)
        if use_meas:
            e.beta_rad, e.beta_measured = beta_meas, True
            # beta_dot: the kinematic rate of the observer (ay, r, vx measured)
            e.beta_dot_radps = ob.beta_dot_radps
        else:
            e.beta_rad, e.beta_measured = ob.beta_rad, False
            e.beta_dot_radps = ob.beta_dot_radps
        beta = e.beta_rad
        vy = vx * math.tan(beta) if beta == beta and vx == vx else _NAN
        e.vy_mps = vy
        self.vy_prev = vy if vy == vy else 0.0

        if vx == vx and r == r:
            re = self.re
            e.slip_rl = wheel_slip_ratio(w_rl * re, vx - r * self.half_tr)
            e.slip_rr = wheel_slip_ratio(w_rr * re, vx + r * self.half_tr)
        return e

    @staticmethod
    def _measured_beta(snap: SignalSnapshot, vx: float) -> float:
        """beta [rad] from a side-slip signal, or atan2(vy, vx) from a lateral
        velocity signal; NaN when neither is usable."""
        b = snap.value("sideslip_angle")
        if b == b:
            return b
        vy = snap.value("lateral_velocity")
        if vy == vy and vx == vx and vx > 0.0:
            return math.atan2(vy, vx)
        return _NAN
