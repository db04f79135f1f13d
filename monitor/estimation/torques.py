"""Propulsion and brake torque estimators (04-monitor.md 4.1; seed 6.1.2,
6.1.4; driveline 02-models.md 2.4).

Inputs are SI floats, NaN where the signal is not usable this cycle. Each
estimator keeps a ``valid`` flag; its outputs are NaN while it is False.
"""

from __future__ import annotations

import math

from monitor.vehicle.params import BrakeParams, DrivelineParams

_NAN = math.nan

#: 1 bar in Pa: brake gains are Nm/bar, pressures inside are Pa
PA_PER_BAR = 1e5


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
    """

    __slots__ = (
        "driveline", "source", "gear_tolerance", "min_wheel_speed_radps", "motor_inertia_kgm2",
        "_ratios", "_log_ratios", "torque_nm", "gross_torque_nm", "reflected_inertia_kgm2",
        "gear", "gear_inferred", "valid", "gear_hold_s", "_last_gear", "_mismatch_s",
    )

    def __init__(
        self,
        driveline: DrivelineParams,
        source: str = "engine",
        gear_tolerance: float = 0.15,
        min_wheel_speed_radps: float = 2.0,
        motor_inertia_kgm2: float = 0.0,
        gear_hold_s: float = 1.0,
    ):
        if source not in ("engine", "front_axle_torque"):
            raise ValueError(f"unknown propulsion source {source!r}")
        self.driveline = driveline
        self.source = source
        self.gear_tolerance = gear_tolerance
        self.min_wheel_speed_radps = min_wheel_speed_radps
        self.motor_inertia_kgm2 = motor_inertia_kgm2
        self.gear_hold_s = gear_hold_s
        self._last_gear = 1
        self._mismatch_s = 0.0
        self._ratios = tuple(g * driveline.final_drive_ratio for g in driveline.gear_ratios)
        self._log_ratios = tuple(math.log(r) for r in self._ratios)
        self.torque_nm = _NAN
        self.gross_torque_nm = _NAN
        self.reflected_inertia_kgm2 = _NAN
        self.gear = -1
        self.gear_inferred = False
        self.valid = False

    def infer_gear(self, engine_speed_radps: float, front_wheel_speed_radps: float) -> int:
        """Gear 1..n from engine speed / front wheel speed [rad/s], or -1 when
        no gear ratio matches within the tolerance."""
        if not (front_wheel_speed_radps > self.min_wheel_speed_radps and engine_speed_radps > 0.0):
            return -1
        lr = math.log(engine_speed_radps / front_wheel_speed_radps)
        best, err = -1, math.inf
        for i, lg in enumerate(self._log_ratios):
            e = abs(lr - lg)
            if e < err:
                best, err = i + 1, e
        return best if err <= math.log1p(self.gear_tolerance) else -1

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
        wdot = front_wheel_accel_radps2
        if self.source == "front_axle_torque":
            self.gear, self.gear_inferred = -1, False
            self.reflected_inertia_kgm2 = self.motor_inertia_kgm2
            self.gross_torque_nm = axle_torque_nm
        else:
            gear = -1
            inferred = False
            if gear_signal == gear_signal:  # usable gear signal
                g = int(round(gear_signal))
                if 0 <= g <= len(self._ratios):
                    gear = g
            if gear < 0:
                gear = self.infer_gear(engine_speed_radps, front_wheel_speed_radps)
                inferred = True
                if gear > 0:
                    self._last_gear, self._mismatch_s = gear, 0.0
                elif not front_wheel_speed_radps > self.min_wheel_speed_radps:
                    gear = self._last_gear  # too slow to tell: hold
                elif engine_speed_radps == engine_speed_radps:
                    self._mismatch_s += max(dt, 0.0)
                    if self._mismatch_s <= self.gear_hold_s:
                        gear = self._last_gear  # shifting: hold for a while
            elif gear > 0:
                self._last_gear, self._mismatch_s = gear, 0.0
            self.gear, self.gear_inferred = gear, inferred
            if gear < 0 or engine_torque_nm != engine_torque_nm:
                self._invalidate()
                return _NAN
            if gear == 0:
                self.reflected_inertia_kgm2 = 0.0
                self.gross_torque_nm = 0.0
            else:
                ratio = self._ratios[gear - 1]
                self.reflected_inertia_kgm2 = ratio * ratio * self.driveline.engine_inertia_kgm2
                self.gross_torque_nm = engine_torque_nm * ratio * self.driveline.efficiency
        t = self.gross_torque_nm - self.reflected_inertia_kgm2 * wdot
        if not math.isfinite(t):
            self._invalidate()
            return _NAN
        self.torque_nm = t
        self.valid = True
        return t

    def _invalidate(self) -> None:
        self.torque_nm = _NAN
        self.gross_torque_nm = _NAN
        self.reflected_inertia_kgm2 = _NAN
        self.valid = False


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

    __slots__ = (
        "k_front", "k_rear", "wheel_nm", "front_nm", "rear_nm",
        "source_front", "source_rear", "valid_front", "valid_rear", "valid",
    )

    def __init__(self, brakes: BrakeParams):
        self.k_front = brakes.gain_front_nm_per_bar / PA_PER_BAR  # Nm/Pa
        self.k_rear = brakes.gain_rear_nm_per_bar / PA_PER_BAR
        self.wheel_nm = (_NAN, _NAN, _NAN, _NAN)  #: fl, fr, rl, rr
        self.front_nm = _NAN
        self.rear_nm = _NAN
        self.source_front = ""
        self.source_rear = ""
        self.valid_front = self.valid_rear = self.valid = False

    @staticmethod
    def _axle(pl: float, pr: float, pa: float, pm: float) -> tuple[float, float, str]:
        if pl == pl and pr == pr:
            return max(pl, 0.0), max(pr, 0.0), "wheel"
        if pa == pa:
            p = max(pa, 0.0)
            return p, p, "axle"
        if pm == pm:
            p = max(pm, 0.0)
            return p, p, "master"
        return _NAN, _NAN, ""

    def update(
        self,
        p_fl: float, p_fr: float, p_rl: float, p_rr: float,
        p_front: float, p_rear: float, p_master: float,
    ) -> None:
        """One cycle from the pressures [Pa] (NaN when not usable)."""
        fl, fr, self.source_front = self._axle(p_fl, p_fr, p_front, p_master)
        rl, rr, self.source_rear = self._axle(p_rl, p_rr, p_rear, p_master)
        kf, kr = self.k_front, self.k_rear
        self.wheel_nm = (kf * fl, kf * fr, kr * rl, kr * rr)
        self.front_nm = kf * (fl + fr)
        self.rear_nm = kr * (rl + rr)
        self.valid_front = math.isfinite(self.front_nm)
        self.valid_rear = math.isfinite(self.rear_nm)
        self.valid = self.valid_front and self.valid_rear
