"""Propulsion and brake torque estimators (seed 6.1.2, 6.1.4).

Inputs are SI floats, NaN where the signal is not usable this cycle. Each
estimator keeps a ``valid`` flag; its outputs are NaN while it is False.

The equations are numba functions over the estimator's float64 parameter
and state vectors (monitor.estimation._state), called by the classes and,
all in one compiled call, by the estimator bank.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from monitor.estimation._state import bind, code, flag, slot
from monitor.vehicle.params import BrakeParams, DrivelineParams

_NAN = math.nan

#: 1 bar in Pa: brake gains are Nm/bar, pressures inside are Pa
PA_PER_BAR = 1e5

#: most forward gears a driveline may have (the parameter vector's ratio slots)
MAX_GEARS = 16

# ---- propulsion: parameter vector ---------------------------------------------
(PT_SOURCE, PT_GEAR_TOL, PT_MIN_WHEEL, PT_MOTOR_J, PT_HOLD_S, PT_ENGINE_J, PT_EFF, PT_N_GEARS,
 PT_LOG_TOL) = range(9)
PT_RATIOS = 9  #: MAX_GEARS total ratios (gear x final drive), then their logs
PT_LOG_RATIOS = PT_RATIOS + MAX_GEARS
PT_NP = PT_LOG_RATIOS + MAX_GEARS
#: PT_SOURCE values
SOURCE_ENGINE, SOURCE_AXLE = 0.0, 1.0
# ---- propulsion: state vector
PT_TORQUE, PT_GROSS, PT_REFL_J, PT_GEAR, PT_INFERRED, PT_VALID, PT_LAST_GEAR, PT_MISMATCH_S = range(8)
PT_NS = 8

# ---- brakes: parameters (gains Nm/Pa) and state
BT_KF, BT_KR = range(2)
BT_NP = 2
(BT_FL, BT_FR, BT_RL, BT_RR, BT_FRONT, BT_REAR, BT_SRC_FRONT, BT_SRC_REAR, BT_VALID_FRONT, BT_VALID_REAR,
 BT_VALID) = range(11)
BT_NS = 11
#: pressure sources by their code in BT_SRC_*
BRAKE_SOURCES = ("", "wheel", "axle", "master")


@njit(cache=True, nogil=True)
def infer_gear_nb(p, engine_speed_radps, front_wheel_speed_radps):  # pragma: no cover - compiled
    """Gear 1..n from engine speed / front wheel speed [rad/s], or -1 (see
    PropulsionTorqueEstimator.infer_gear); p: the estimator's parameters."""
    if not (front_wheel_speed_radps > p[PT_MIN_WHEEL] and engine_speed_radps > 0.0):
        return -1
    lr = math.log(engine_speed_radps / front_wheel_speed_radps)
    best = -1
    err = math.inf
    for i in range(int(p[PT_N_GEARS])):
        e = abs(lr - p[PT_LOG_RATIOS + i])
        if e < err:
            best, err = i + 1, e
    return best if err <= p[PT_LOG_TOL] else -1


@njit(cache=True, nogil=True)
def _propulsion_invalidate(s):  # pragma: no cover - compiled
    s[PT_TORQUE] = math.nan
    s[PT_GROSS] = math.nan
    s[PT_REFL_J] = math.nan
    s[PT_VALID] = 0.0


@njit(cache=True, nogil=True)
def propulsion_update(s, p, engine_torque_nm, engine_speed_radps, gear_signal, axle_torque_nm,
                      front_wheel_speed_radps, front_wheel_accel_radps2, dt):  # pragma: no cover - compiled
    """One cycle of PropulsionTorqueEstimator on state s, parameters p;
    returns the net hub torque [Nm] (NaN when invalid)."""
    wdot = front_wheel_accel_radps2
    if p[PT_SOURCE] == SOURCE_AXLE:
        s[PT_GEAR] = -1.0
        s[PT_INFERRED] = 0.0
        s[PT_REFL_J] = p[PT_MOTOR_J]
        s[PT_GROSS] = axle_torque_nm
    else:
        gear = -1
        inferred = False
        if gear_signal == gear_signal:  # usable gear signal
            if not math.isfinite(gear_signal):
                raise OverflowError("gear signal is infinite")
            g = int(round(gear_signal))
            if 0 <= g <= int(p[PT_N_GEARS]):
                gear = g
        if gear < 0:
            gear = infer_gear_nb(p, engine_speed_radps, front_wheel_speed_radps)
            inferred = True
            if gear > 0:
                s[PT_LAST_GEAR] = gear
                s[PT_MISMATCH_S] = 0.0
            elif not front_wheel_speed_radps > p[PT_MIN_WHEEL]:
                gear = int(s[PT_LAST_GEAR])  # too slow to tell: hold
            elif engine_speed_radps == engine_speed_radps:
                s[PT_MISMATCH_S] += max(dt, 0.0)
                if s[PT_MISMATCH_S] <= p[PT_HOLD_S]:
                    gear = int(s[PT_LAST_GEAR])  # shifting: hold for a while
        elif gear > 0:
            s[PT_LAST_GEAR] = gear
            s[PT_MISMATCH_S] = 0.0
        s[PT_GEAR] = gear
        s[PT_INFERRED] = 1.0 if inferred else 0.0
        if gear < 0 or engine_torque_nm != engine_torque_nm:
            _propulsion_invalidate(s)
            return math.nan
        if gear == 0:
            s[PT_REFL_J] = 0.0
            s[PT_GROSS] = 0.0
        else:
            ratio = p[PT_RATIOS + gear - 1]
            s[PT_REFL_J] = ratio * ratio * p[PT_ENGINE_J]
            s[PT_GROSS] = engine_torque_nm * ratio * p[PT_EFF]
    t = s[PT_GROSS] - s[PT_REFL_J] * wdot
    if not math.isfinite(t):
        _propulsion_invalidate(s)
        return math.nan
    s[PT_TORQUE] = t
    s[PT_VALID] = 1.0
    return t


@njit(cache=True, nogil=True)
def _brake_axle(pl, pr, pa, pm):  # pragma: no cover - compiled
    """(left, right pressure [Pa], source code) of one axle."""
    if pl == pl and pr == pr:
        return max(pl, 0.0), max(pr, 0.0), 1.0
    if pa == pa:
        q = max(pa, 0.0)
        return q, q, 2.0
    if pm == pm:
        q = max(pm, 0.0)
        return q, q, 3.0
    return math.nan, math.nan, 0.0


@njit(cache=True, nogil=True)
def brake_update(s, p, p_fl, p_fr, p_rl, p_rr, p_front, p_rear, p_master):  # pragma: no cover - compiled
    """One cycle of BrakeTorqueEstimator on state s, parameters p
    (pressures [Pa], NaN when not usable)."""
    fl, fr, sf = _brake_axle(p_fl, p_fr, p_front, p_master)
    rl, rr, sr = _brake_axle(p_rl, p_rr, p_rear, p_master)
    kf, kr = p[BT_KF], p[BT_KR]
    s[BT_SRC_FRONT] = sf
    s[BT_SRC_REAR] = sr
    s[BT_FL] = kf * fl
    s[BT_FR] = kf * fr
    s[BT_RL] = kr * rl
    s[BT_RR] = kr * rr
    front = kf * (fl + fr)
    rear = kr * (rl + rr)
    s[BT_FRONT] = front
    s[BT_REAR] = rear
    vf = math.isfinite(front)
    vr = math.isfinite(rear)
    s[BT_VALID_FRONT] = 1.0 if vf else 0.0
    s[BT_VALID_REAR] = 1.0 if vr else 0.0
    s[BT_VALID] = 1.0 if (vf and vr) else 0.0


def propulsion_params(driveline: DrivelineParams, source: str, gear_tolerance: float, min_wheel_speed_radps: float,
                      motor_inertia_kgm2: float, gear_hold_s: float, out: np.ndarray | None = None) -> np.ndarray:
    """The parameter vector of a PropulsionTorqueEstimator (into ``out`` when given)."""
    if source not in ("engine", "front_axle_torque"):
        raise ValueError(f"unknown propulsion source {source!r}")
    ratios = tuple(g * driveline.final_drive_ratio for g in driveline.gear_ratios)
    if len(ratios) > MAX_GEARS:
        raise ValueError(f"driveline.gear_ratios: {len(ratios)} gears, at most {MAX_GEARS} are supported")
    p = bind(out, PT_NP, "PropulsionTorqueEstimator parameters")
    p[:] = 0.0
    p[PT_SOURCE] = SOURCE_ENGINE if source == "engine" else SOURCE_AXLE
    p[PT_GEAR_TOL] = gear_tolerance
    p[PT_MIN_WHEEL] = min_wheel_speed_radps
    p[PT_MOTOR_J] = motor_inertia_kgm2
    p[PT_HOLD_S] = gear_hold_s
    p[PT_ENGINE_J] = driveline.engine_inertia_kgm2
    p[PT_EFF] = driveline.efficiency
    p[PT_N_GEARS] = len(ratios)
    p[PT_LOG_TOL] = math.log1p(gear_tolerance)
    for i, r in enumerate(ratios):
        p[PT_RATIOS + i] = r
        p[PT_LOG_RATIOS + i] = math.log(r)
    return p


class PropulsionTorqueEstimator:
    """Front-axle propulsion torque at the wheel hubs [Nm].

    ``source == "engine"``: Tp = Te i_gear i_final eta - (i_gear i_final)^2
    J_engine w_f' (the engine inertia reflected to the wheels, times the
    front wheel acceleration). The gear comes from the gear signal; when that
    is not usable it is inferred as the gear whose total ratio is nearest (in
    log ratio) to engine speed / front wheel speed, accepted only when within
    ``gear_tolerance`` (relative) and the wheels turn faster than
    ``min_wheel_speed_radps``. While no ratio matches (a shift, a slipping
    converter) the last gear is held for ``gear_hold_s``; while the wheels
    are too slow to tell (standstill) it is held indefinitely, 1st gear
    before any is known. Gear 0 (neutral) gives Tp = 0.

    ``source == "front_axle_torque"``: an e-axle (or wheel-torque) signal is
    the torque at the hubs; ``motor_inertia_kgm2`` (reflected to the wheels)
    times w_f' is subtracted.

    ``params``/``state``: float64 vectors of PT_NP/PT_NS to keep them in
    (views into the estimator bank's arrays), else the estimator owns its own.
    """

    __slots__ = ("driveline", "source", "_p", "_s")

    torque_nm = slot(PT_TORQUE, "net hub torque [Nm]")
    gross_torque_nm = slot(PT_GROSS, "hub torque before the reflected inertia [Nm]")
    reflected_inertia_kgm2 = slot(PT_REFL_J, "inertia reflected to the wheels [kg m^2]")
    gear_inferred = flag(PT_INFERRED)
    valid = flag(PT_VALID)
    gear_tolerance = slot(PT_GEAR_TOL, params=True)
    min_wheel_speed_radps = slot(PT_MIN_WHEEL, params=True)
    motor_inertia_kgm2 = slot(PT_MOTOR_J, params=True)
    gear_hold_s = slot(PT_HOLD_S, params=True)

    def __init__(
        self,
        driveline: DrivelineParams,
        source: str = "engine",
        gear_tolerance: float = 0.15,
        min_wheel_speed_radps: float = 2.0,
        motor_inertia_kgm2: float = 0.0,
        gear_hold_s: float = 1.0,
        *,
        params: np.ndarray | None = None,
        state: np.ndarray | None = None,
    ):
        self.driveline = driveline
        self.source = source
        self._p = propulsion_params(driveline, source, gear_tolerance, min_wheel_speed_radps, motor_inertia_kgm2,
                                    gear_hold_s, params)
        s = self._s = bind(state, PT_NS, "PropulsionTorqueEstimator state")
        s[:] = _NAN
        s[PT_GEAR] = -1.0
        s[PT_INFERRED] = s[PT_VALID] = 0.0
        s[PT_LAST_GEAR] = 1.0
        s[PT_MISMATCH_S] = 0.0

    @property
    def gear(self) -> int:
        """Gear of the estimate (-1 unknown, 0 neutral)."""
        return int(self._s[PT_GEAR])

    def infer_gear(self, engine_speed_radps: float, front_wheel_speed_radps: float) -> int:
        """Gear 1..n from engine speed / front wheel speed [rad/s], or -1 when
        no gear ratio matches within the tolerance."""
        return int(infer_gear_nb(self._p, float(engine_speed_radps), float(front_wheel_speed_radps)))

    def update(
        self,
        engine_torque_nm: float,
        engine_speed_radps: float,
        gear_signal: float,
        axle_torque_nm: float,
        front_wheel_speed_radps: float,
        front_wheel_accel_radps2: float,
        dt: float = 0.0,
    ) -> float:
        """One cycle (dt [s] since the last); returns the net hub torque [Nm]
        (NaN when invalid)."""
        return propulsion_update(self._s, self._p, float(engine_torque_nm), float(engine_speed_radps),
                                 float(gear_signal), float(axle_torque_nm), float(front_wheel_speed_radps),
                                 float(front_wheel_accel_radps2), float(dt))


class BrakeTorqueEstimator:
    """Brake torque per wheel and axle, Tb = k_brake p (seed 6.1.4) [Nm],
    as a positive magnitude opposing the wheel spin.

    Per axle, the pressure source is the first usable of: both wheel
    pressures, the axle pressure, the master-cylinder pressure (the master
    cylinder does not see pressure the ESC modulator builds on its own, e.g.
    the rear-axle excitation braking, so it is the last resort). Pressures
    below zero (sensor offset) count as zero. ``source_front``/``source_rear``
    say which was used ("wheel", "axle", "master", "" when none).
    """

    __slots__ = ("_p", "_s")

    k_front = slot(BT_KF, "front gain [Nm/Pa]", params=True)
    k_rear = slot(BT_KR, "rear gain [Nm/Pa]", params=True)
    front_nm = slot(BT_FRONT, "front axle brake torque [Nm]")
    rear_nm = slot(BT_REAR, "rear axle brake torque [Nm]")
    source_front = code(BT_SRC_FRONT, BRAKE_SOURCES)
    source_rear = code(BT_SRC_REAR, BRAKE_SOURCES)
    valid_front = flag(BT_VALID_FRONT)
    valid_rear = flag(BT_VALID_REAR)
    valid = flag(BT_VALID)

    def __init__(self, brakes: BrakeParams, *, params: np.ndarray | None = None, state: np.ndarray | None = None):
        p = self._p = bind(params, BT_NP, "BrakeTorqueEstimator parameters")
        p[BT_KF] = brakes.gain_front_nm_per_bar / PA_PER_BAR  # Nm/Pa
        p[BT_KR] = brakes.gain_rear_nm_per_bar / PA_PER_BAR
        s = self._s = bind(state, BT_NS, "BrakeTorqueEstimator state")
        s[:] = _NAN
        s[BT_SRC_FRONT] = s[BT_SRC_REAR] = 0.0
        s[BT_VALID_FRONT] = s[BT_VALID_REAR] = s[BT_VALID] = 0.0

    @property
    def wheel_nm(self) -> tuple[float, float, float, float]:
        """Brake torque per wheel fl, fr, rl, rr [Nm]."""
        return tuple(self._s[BT_FL:BT_RR + 1].tolist())

    def update(
        self,
        p_fl: float, p_fr: float, p_rl: float, p_rr: float,
        p_front: float, p_rear: float, p_master: float,
    ) -> None:
        """One cycle from the pressures [Pa] (NaN when not usable)."""
        brake_update(self._s, self._p, float(p_fl), float(p_fr), float(p_rl), float(p_rr), float(p_front),
                     float(p_rear), float(p_master))
