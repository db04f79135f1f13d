"""Cross-signal plausibility: signals that each
pass their own supervision (fresh, CRC, counter, range) but contradict each
other. A failed check counts as an invalid signal: the pipeline gives
reason IMPLAUSIBLE_SIGNAL, so the monitor never ACTIVATEs on it and ABORTs a
running excitation (a check must fail ``cycles_to_fail`` cycles in a row,
at most 2 by default, so the ABORT comes within three cycles).

The checks, each only when its signals are mapped and OK (a signal that is
not usable is the signal health's business):

* ``wheel_speeds``: the fastest wheel (speed at the rolling radius) no more
  than ``wheel_speed_tol_mps`` + ``wheel_speed_tol_rel`` x speed above the
  second fastest (one wheel alone cannot outrun all others; an axle spinning
  together, or braked and locked wheels, are physical: locking is the
  rear-lock monitor's), and the speed estimate vx no more than that above
  the fastest wheel (without ESC/ABS/TCS intervention);
* ``yaw_vs_ay``: in steady conditions (all four wheels within the wheel
  tolerance of each other, so the car does not slide and vx is known;
  small yaw acceleration and steering rate; vx above
  ``steady_min_speed_mps``; no intervention) |ay - vx r| <= ``ay_tol_mps2``
  (ay = vx (r + beta_dot), beta_dot ~ 0);
* ``brake_pressures``: without ESC/ABS/TCS intervention, each front wheel
  pressure within ``brake_tol_bar`` of the master cylinder, and no rear
  wheel pressure above the master plus the pressure of the requested rear
  braking (T_rear / gain_rear: the excitation brakes the rear axle) plus
  the tolerance (below the master is brake-force distribution);
* ``request``: with both forms of the excitation request mapped, T and b_f
  against the axle torques (T = |front| + |rear|, b_f = |front| / T,
  monitor.monitors.lookup.excitation_from_request);
* ``redundant``: per-axle pressures against the mean of that axle's wheel
  pressures, the ground speed (INS) against vx; and a mapped signal whose
  own frames carry an out-of-range or invalid value (RANGE / INVALID), even
  where another source could stand in for it, is never ignored.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

from monitor.busio.signals import CANONICAL_INDEX, SignalSnapshot, SignalStatus
from monitor.config.schema import field

__all__ = ["PlausibilityConfig", "PlausibilityMonitor", "CHECKS"]

CHECKS = ("wheel_speeds", "yaw_vs_ay", "brake_pressures", "request", "redundant")

_BAD_VALUE = frozenset((SignalStatus.RANGE, SignalStatus.INVALID))
_PA_PER_BAR = 1e5
#: the signals the checks read, in the order check() unpacks them
_NAMES = ("wheel_speed_fl", "wheel_speed_fr", "wheel_speed_rl", "wheel_speed_rr", "accel_y", "yaw_rate",
          "steering_wheel_rate", "esc_active", "abs_active", "tcs_active", "brake_pressure_master",
          "brake_pressure_fl", "brake_pressure_fr", "brake_pressure_front", "brake_pressure_rl", "brake_pressure_rr",
          "brake_pressure_rear", "excitation_request", "excitation_active", "requested_torque", "requested_bias",
          "requested_front_torque", "requested_rear_torque", "ground_speed")
_PICK = operator.itemgetter(*(CANONICAL_INDEX[n] for n in _NAMES))


@dataclass(frozen=True)
class PlausibilityConfig:
    """Thresholds of the cross-signal checks (monitor.monitors.plausibility)."""

    enabled: bool = field(default=True, metadata={"doc": "run the checks (off: only each signal's own supervision)"})
    cycles_to_fail: int = field(default=2, metadata={"min": 1, "max": 3, "unit": "cycles", "doc": "consecutive failing cycles before IMPLAUSIBLE_SIGNAL (3 at most: the three-cycle rule)"})
    wheel_speed_tol_mps: float = field(default=2.0, metadata={"gt": 0, "unit": "m/s", "doc": "wheel speed vs the median wheel and vx: fixed part"})
    wheel_speed_tol_rel: float = field(default=0.25, metadata={"min": 0, "unit": "-", "doc": "wheel speed vs the median wheel and vx: part proportional to the speed"})
    ay_tol_mps2: float = field(default=2.5, metadata={"gt": 0, "unit": "m/s^2", "doc": "|ay - vx r| in steady conditions"})
    steady_yaw_accel_radps2: float = field(default=0.3, metadata={"gt": 0, "unit": "rad/s^2", "doc": "steady: |yaw acceleration| below this"})
    steady_steering_rate_degps: float = field(default=30.0, metadata={"gt": 0, "unit": "deg/s", "doc": "steady: |steering-wheel rate| below this"})
    steady_min_speed_mps: float = field(default=5.0, metadata={"min": 0, "unit": "m/s", "doc": "ay vs vx r only above this speed"})
    brake_tol_bar: float = field(default=30.0, metadata={"gt": 0, "unit": "bar", "doc": "wheel pressure vs master (+ requested rear braking)"})
    request_torque_tol_nm: float = field(default=50.0, metadata={"gt": 0, "unit": "Nm", "doc": "requested T vs |front| + |rear|"})
    request_bias_tol: float = field(default=0.1, metadata={"gt": 0, "unit": "-", "doc": "requested b_f vs |front| / T"})
    request_min_torque_nm: float = field(default=50.0, metadata={"min": 0, "unit": "Nm", "doc": "b_f is compared only above this T"})
    redundant_pressure_tol_bar: float = field(default=10.0, metadata={"gt": 0, "unit": "bar", "doc": "per-axle pressure vs the mean of its wheels"})


class PlausibilityMonitor:
    """Per cycle: :meth:`update` with the snapshot and the speed estimate;
    ``ok`` False after ``cycles_to_fail`` failing cycles in a row, ``failed``
    names the check (one of CHECKS) that failed last ("" when none)."""

    __slots__ = ("cfg", "wheel_radius_m", "gain_rear_nm_per_bar", "ok", "failed", "_run", "_steady_rate")

    def __init__(self, cfg: PlausibilityConfig, wheel_radius_m: float, gain_rear_nm_per_bar: float):
        self.cfg = cfg
        self.wheel_radius_m = wheel_radius_m
        self.gain_rear_nm_per_bar = gain_rear_nm_per_bar
        self._steady_rate = math.radians(cfg.steady_steering_rate_degps)
        self.ok = True
        self.failed = ""
        self._run = 0

    def update(self, snap: SignalSnapshot, vx_mps: float, yaw_accel_radps2: float = math.nan) -> bool:
        """Run the checks on this cycle; returns ``ok``."""
        if not self.cfg.enabled:
            return True
        why = self.check(snap, vx_mps, yaw_accel_radps2)
        if why:
            self._run += 1
            self.failed = why
            if self._run >= self.cfg.cycles_to_fail:
                self.ok = False
        else:
            self._run = 0
            self.failed = ""
            self.ok = True
        return self.ok

    def check(self, snap: SignalSnapshot, vx: float, yaw_accel: float = math.nan) -> str:
        """The first failing check's name, "" when all pass (module doc)."""
        cfg = self.cfg
        # -- a mapped signal whose own frames carry a bad value is never ignored
        if not _BAD_VALUE.isdisjoint(snap.statuses()):
            return "redundant"
        vals = _PICK(snap.usable_values())
        (wfl, wfr, wrl, wrr, ay, r, sw_rate, esc, abs_, tcs, pm, pfl, pfr, pf, prl, prr, pr, req, act, t_req, bf_req,
         front, rear, ground) = vals
        intervening = esc >= 0.5 or abs_ >= 0.5 or tcs >= 0.5  # an unusable flag (NaN) is not set
        tol_w, rel_w = cfg.wheel_speed_tol_mps, cfg.wheel_speed_tol_rel
        # -- wheel speeds against each other and vx
        re = self.wheel_radius_m
        w = sorted((wfl * re, wfr * re, wrl * re, wrr * re))
        rolling = False  #: every wheel rolls at about one speed (vx from the wheels can be trusted)
        if w[0] == w[0] and w[1] == w[1] and w[2] == w[2] and w[3] == w[3]:
            rolling = w[3] - w[0] <= tol_w + rel_w * abs(w[0])
            second, fastest = w[2], w[3]
            if fastest - second > tol_w + rel_w * abs(second):
                return "wheel_speeds"
            if vx == vx and not intervening and vx - fastest > tol_w + rel_w * abs(fastest):
                return "wheel_speeds"
        # -- ay against vx r in steady conditions
        if (rolling and vx == vx and vx > cfg.steady_min_speed_mps and ay == ay and r == r
                and not abs(yaw_accel) > cfg.steady_yaw_accel_radps2
                and not abs(sw_rate) > self._steady_rate and not intervening
                and abs(ay - vx * r) > cfg.ay_tol_mps2):
            return "yaw_vs_ay"
        # -- brake pressures against the master cylinder and the request
        if pm == pm and not intervening:
            tol_pa = cfg.brake_tol_bar * _PA_PER_BAR
            for p in (pfl, pfr, pf):
                if p == p and abs(p - pm) > tol_pa:
                    return "brake_pressures"
            rear_req = rear
            if rear_req != rear_req and t_req == t_req and bf_req == bf_req:
                rear_req = t_req * (1.0 - bf_req)
            extra = abs(rear_req) / self.gain_rear_nm_per_bar * _PA_PER_BAR if rear_req == rear_req else 0.0
            if req != 1.0 and act != 1.0:
                extra = 0.0  # no excitation asked for: the rear sees the master's pressure only
            for p in (prl, prr, pr):
                if p == p and p > pm + extra + tol_pa:
                    return "brake_pressures"
        # -- the two forms of the request against each other
        if t_req == t_req and front == front and rear == rear:
            t_axles = abs(front) + abs(rear)
            if abs(t_req - t_axles) > cfg.request_torque_tol_nm:
                return "request"
            if bf_req == bf_req and t_axles > cfg.request_min_torque_nm and \
                    abs(bf_req - abs(front) / t_axles) > cfg.request_bias_tol:
                return "request"
        # -- redundant signals against each other
        tol_red = cfg.redundant_pressure_tol_bar * _PA_PER_BAR
        if pf == pf and pfl == pfl and pfr == pfr and abs(pf - 0.5 * (pfl + pfr)) > tol_red:
            return "redundant"
        if pr == pr and prl == prl and prr == prr and abs(pr - 0.5 * (prl + prr)) > tol_red:
            return "redundant"
        if ground == ground and vx == vx and abs(ground - vx) > tol_w + rel_w * abs(vx):
            return "redundant"
        return ""
