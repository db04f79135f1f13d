"""Known-input test data for the estimator and pipeline tests: the 5-DoF
bicycle model (monitor.vehicle) driven cycle by cycle (100 Hz, inputs held
over a cycle), its true states, forces and accelerations, and the
SignalSnapshots a car with the default database would deliver (per-wheel
speeds from the axle speeds with the track geometry, quantized to the DBC
resolutions, optional sensor noise and bias).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from monitor.busio.signals import SignalSnapshot, SignalStatus, SignalValue
from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.vehicle.fivedof import VX, VY, WF, WR, FiveDofInputs, FiveDofModel, R
from monitor.vehicle.integrate import StopRule, simulate_batch
from monitor.vehicle.params import BrakeParams, DrivelineParams, VehicleParams

VEHICLE = VehicleParams()
DRIVELINE = DrivelineParams()
BRAKES = BrakeParams()
CYCLE_S = 0.01

# DBC resolutions (dbc/stabmon.dbc)
WHEEL_LSB_RADPS = 0.03125 / 3.6 / VEHICLE.wheel_radius_m
YAW_LSB_RADPS = math.radians(0.01)
ACCEL_LSB = 0.001
STEER_LSB_RAD = math.radians(0.05)

_TIRES: tuple | None = None


def tires():
    """(front, rear) default axle tire models (built once)."""
    global _TIRES
    if _TIRES is None:
        _TIRES = axle_tire_models(TireConfig(), VEHICLE)
    return _TIRES


def front_inertia(gear: int) -> float:
    """Front-axle spin inertia: two wheels plus the engine reflected through gear [kg m^2]."""
    return 2.0 * VEHICLE.wheel_inertia_kgm2 + DRIVELINE.reflected_inertia_kgm2(gear)


Schedule = Callable[[float], float]


def const(v: float) -> Schedule:
    return lambda t: v


def ramp(t0: float, t1: float, v0: float, v1: float) -> Schedule:
    """v0 before t0, linear to v1 at t1, v1 after."""
    def f(t: float) -> float:
        if t <= t0:
            return v0
        if t >= t1:
            return v1
        return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    return f


@dataclass
class Truth:
    """True trajectory at the cycle times (arrays of length N, SI)."""

    t: np.ndarray
    x: np.ndarray  #: (N, 5) vx, vy, r, wf, wr
    delta: np.ndarray
    propulsion: np.ndarray  #: front hub propulsion torque Te i eta [Nm]
    brake_front: np.ndarray  #: front axle brake torque (magnitude) [Nm]
    brake_rear: np.ndarray
    mu: float
    gear: int
    ax: np.ndarray  #: measured-style longitudinal acceleration (vx' - vy r)
    ay: np.ndarray  #: vy' + vx r
    r_dot: np.ndarray
    fxf: np.ndarray
    fyf: np.ndarray
    fxr: np.ndarray
    fyr: np.ndarray
    fzf: np.ndarray
    fzr: np.ndarray

    @property
    def vx(self) -> np.ndarray:
        return self.x[:, VX]

    @property
    def beta(self) -> np.ndarray:
        return np.arctan2(self.x[:, VY], self.x[:, VX])

    @property
    def alpha_r(self) -> np.ndarray:
        return np.arctan((self.x[:, VY] - VEHICLE.lr_m * self.x[:, R]) / self.x[:, VX])

    def window(self, t0: float, t1: float) -> np.ndarray:
        return (self.t >= t0 - 1e-9) & (self.t <= t1 + 1e-9)


def simulate(
    vx0: float,
    t_end: float,
    delta: Schedule = const(0.0),
    propulsion: Schedule = const(0.0),
    brake_rear: Schedule = const(0.0),
    brake_front: Schedule = const(0.0),
    mu: float = 1.0,
    gear: int = 4,
    beta0: float = 0.0,
    r0: float = 0.0,
    substeps: int = 10,
) -> Truth:
    """Drive the 5-DoF model for t_end [s] with the schedules (functions of
    time; delta the road-wheel angle [rad], torques [Nm], brakes as positive
    magnitudes), inputs held over each 10 ms cycle."""
    front, rear = tires()
    model = FiveDofModel(VEHICLE, front, rear, front_inertia_kgm2=front_inertia(gear))
    n = int(round(t_end / CYCLE_S)) + 1
    t = np.arange(n) * CYCLE_S
    d = np.array([delta(ti) for ti in t])
    tp = np.array([propulsion(ti) for ti in t])
    tbf = np.array([brake_front(ti) for ti in t])
    tbr = np.array([brake_rear(ti) for ti in t])
    x = np.empty((n, 5))
    x[0] = model.free_rolling_state(vx0, beta0, r0, d[0])[0]
    rule = StopRule.never()
    for k in range(n - 1):
        inp = FiveDofInputs(delta_rad=d[k], torque_front_nm=tp[k] - tbf[k], torque_rear_nm=-tbr[k], mu=mu)
        res = simulate_batch(model, x[k][None, :], inp, dt=CYCLE_S / substeps, n_steps=substeps, stop=rule)
        x[k + 1] = res.x_final[0]
    inp_all = FiveDofInputs(delta_rad=d, torque_front_nm=tp - tbf, torque_rear_nm=-tbr, mu=mu)
    ev = model.evaluate_consistent(x, inp_all)
    xd = ev.xdot
    ay = xd[:, VY] + x[:, VX] * x[:, R]
    return Truth(t, x, d, tp, tbf, tbr, mu, gear, np.asarray(ev.ax), ay, xd[:, R].copy(),
                 np.asarray(ev.fx_f), np.asarray(ev.fy_f), np.asarray(ev.fx_r), np.asarray(ev.fy_r),
                 np.asarray(ev.fz_f), np.asarray(ev.fz_r))


def _q(v: np.ndarray, lsb: float, on: bool) -> np.ndarray:
    return np.round(v / lsb) * lsb if on else v


def signals(
    truth: Truth,
    quantize: bool = True,
    noise: bool = True,
    seed: int = 1,
    ay_bias: float = 0.0,
    ax_bias: float = 0.0,
    friction: bool = True,
    gear_signal: bool = True,
) -> dict[str, np.ndarray]:
    """Per-cycle canonical signal values (SI) a car would report."""
    rng = np.random.default_rng(seed)
    n = truth.t.size
    x = truth.x
    vx, vy, r, wf, wr = x[:, VX], x[:, VY], x[:, R], x[:, WF], x[:, WR]
    v = VEHICLE
    d = truth.delta
    # per-wheel speeds keep the axle's slip ratio: w_wheel = w_axle v_wheel / v_axle
    v_pf = vx * np.cos(d) + (vy + v.lf_m * r) * np.sin(d)
    half_f, half_r = 0.5 * v.track_front_m, 0.5 * v.track_rear_m
    w_fl = wf * (v_pf - r * half_f * np.cos(d)) / v_pf
    w_fr = wf * (v_pf + r * half_f * np.cos(d)) / v_pf
    w_rl = wr * (vx - r * half_r) / vx
    w_rr = wr * (vx + r * half_r) / vx

    def nz(s: float) -> np.ndarray:
        return rng.normal(0.0, s, n) if noise else np.zeros(n)

    ratio = DRIVELINE.total_ratio(truth.gear)
    out = {
        "wheel_speed_fl": _q(w_fl, WHEEL_LSB_RADPS, quantize),
        "wheel_speed_fr": _q(w_fr, WHEEL_LSB_RADPS, quantize),
        "wheel_speed_rl": _q(w_rl, WHEEL_LSB_RADPS, quantize),
        "wheel_speed_rr": _q(w_rr, WHEEL_LSB_RADPS, quantize),
        "yaw_rate": _q(r + nz(math.radians(0.1)), YAW_LSB_RADPS, quantize),
        "accel_x": _q(truth.ax + ax_bias + nz(0.05), ACCEL_LSB, quantize),
        "accel_y": _q(truth.ay + ay_bias + nz(0.05), ACCEL_LSB, quantize),
        "steering_wheel_angle": _q(d * v.steering_ratio, STEER_LSB_RAD, quantize),
        "engine_torque": _q(truth.propulsion / (ratio * DRIVELINE.efficiency), 0.1, quantize),
        "engine_speed": wf * ratio,
        "brake_pressure_fl": truth.brake_front / 2 / BRAKES.gain_front_nm_per_bar * 1e5,
        "brake_pressure_fr": truth.brake_front / 2 / BRAKES.gain_front_nm_per_bar * 1e5,
        "brake_pressure_rl": truth.brake_rear / 2 / BRAKES.gain_rear_nm_per_bar * 1e5,
        "brake_pressure_rr": truth.brake_rear / 2 / BRAKES.gain_rear_nm_per_bar * 1e5,
    }
    if gear_signal:
        out["gear"] = np.full(n, float(truth.gear))
    if friction:
        out["friction_estimate"] = np.full(n, truth.mu)
    return out


def snapshots(values: dict[str, np.ndarray], t: np.ndarray, extra: dict[str, float] | None = None) -> list[SignalSnapshot]:
    """SignalSnapshots (all OK) from per-cycle values; ``extra`` adds constant signals."""
    names = list(values)
    cols = [values[k].tolist() for k in names]
    out = []
    ok = SignalStatus.OK
    for i, ti in enumerate(t.tolist()):
        d = {k: SignalValue(c[i], ti, ok) for k, c in zip(names, cols)}
        if extra:
            for k, v in extra.items():
                d[k] = SignalValue(float(v), ti, ok)
        out.append(SignalSnapshot(ti, d))
    return out


def with_status(snaps: list[SignalSnapshot], name: str, status: SignalStatus, k0: int, k1: int | None = None,
                value: float | None = None) -> list[SignalSnapshot]:
    """Copy of ``snaps`` with signal ``name`` given ``status`` (and optionally
    ``value``) in cycles k0 .. k1-1 (to the end when k1 is None)."""
    out = list(snaps)
    for k in range(k0, len(snaps) if k1 is None else k1):
        s = snaps[k]
        vals = {n: s[n] for n in s}
        old = s[name]
        vals[name] = SignalValue(old.value if value is None else value, old.timestamp, status)
        out[k] = SignalSnapshot(s.time, vals)
    return out


def request_values(t: np.ndarray, t_request: float, torque: float, bias: float,
                   t_end: float = math.inf) -> dict[str, np.ndarray]:
    """Excitation request signals: requested from t_request to t_end."""
    on = (t >= t_request - 1e-9) & (t < t_end - 1e-9)
    return {
        "excitation_request": on.astype(float),
        "requested_torque": np.full(t.size, float(torque)),
        "requested_bias": np.full(t.size, float(bias)),
    }
