"""Vehicle longitudinal speed fused from wheel speeds and ax (04-monitor.md
4.1 and its practical note).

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
"""

from __future__ import annotations

import math

from monitor.vehicle.params import VehicleParams

_NAN = math.nan


def wheel_centre_speed(w_re: float, s: float) -> float:
    """Wheel-centre speed v [m/s] from w Re [m/s] and slip ratio s (seed eq. 2.1):
    v = w Re (1 - s) in traction, w Re / (1 + s) when braking."""
    if s >= 0.0:
        return w_re * (1.0 - s)
    return w_re / (1.0 + s)


class VehicleSpeedEstimator:
    """Fused longitudinal speed vx [m/s] and accelerometer bias [m/s^2] (module doc)."""

    __slots__ = (
        "re", "lf", "half_tf", "half_tr", "cx_f", "cx_r",
        "sigma_ax", "sigma_bias_rw", "sigma_wheel", "sigma_wheel_rel", "slip_uncertainty",
        "utilization_linear", "saturation_sigma_rel", "sigma_ground", "max_expected_slip",
        "vx_mps", "ax_bias_mps2", "p11", "p12", "p22",
        "vx_front_mps", "vx_rear_mps", "sigma_front_mps", "sigma_rear_mps", "gate_sigmas",
        "used_front", "used_rear", "accel_mismatch_mps2", "slip_hold_s", "hold_front_s", "hold_rear_s",
        "valid", "_init",
    )

    def __init__(
        self,
        vehicle: VehicleParams,
        sigma_ax: float = 0.3,
        sigma_bias_rw: float = 0.002,
        sigma_wheel: float = 0.08,
        sigma_wheel_rel: float = 0.004,
        slip_uncertainty: float = 0.5,
        utilization_linear: float = 0.4,
        saturation_sigma_rel: float = 0.5,
        sigma_ground: float = 0.05,
        max_expected_slip: float = 0.3,
        gate_sigmas: float = 5.0,
        accel_mismatch_mps2: float = 2.0,
        slip_hold_s: float = 0.5,
    ):
        self.re = vehicle.wheel_radius_m
        self.lf = vehicle.lf_m
        self.half_tf = 0.5 * vehicle.track_front_m
        self.half_tr = 0.5 * vehicle.track_rear_m
        self.cx_f = vehicle.slip_stiffness_front_n
        self.cx_r = vehicle.slip_stiffness_rear_n
        self.sigma_ax = sigma_ax  #: accelerometer noise density [m/s^2 / sqrt(Hz)-ish]
        self.sigma_bias_rw = sigma_bias_rw  #: bias random walk [m/s^2 per sqrt(s)]
        self.sigma_wheel = sigma_wheel  #: wheel-speed noise floor [m/s]
        self.sigma_wheel_rel = sigma_wheel_rel  #: rolling-radius uncertainty [-]
        self.slip_uncertainty = slip_uncertainty  #: relative error of the linear slip correction [-]
        self.utilization_linear = utilization_linear  #: |Fx|/(mu Fz) up to which the slip is linear
        self.saturation_sigma_rel = saturation_sigma_rel  #: extra relative noise at full utilization
        self.sigma_ground = sigma_ground  #: ground-speed noise [m/s]
        self.max_expected_slip = max_expected_slip
        self.gate_sigmas = gate_sigmas  #: innovation gate [standard deviations]
        self.used_front = self.used_rear = False
        self.accel_mismatch_mps2 = accel_mismatch_mps2  #: |w' Re - vx'| that marks a slipping axle
        self.slip_hold_s = slip_hold_s  #: how long a slipping axle stays distrusted
        self.hold_front_s = self.hold_rear_s = 0.0
        self.vx_mps = _NAN
        self.ax_bias_mps2 = 0.0
        self.p11, self.p12, self.p22 = 1.0, 0.0, 0.3**2
        self.vx_front_mps = self.vx_rear_mps = _NAN
        self.sigma_front_mps = self.sigma_rear_mps = _NAN
        self.valid = False
        self._init = False

    @property
    def sigma_vx_mps(self) -> float:
        """Standard deviation of the speed estimate [m/s]."""
        return math.sqrt(max(self.p11, 0.0))

    def reset(self) -> None:
        self._init = False
        self.valid = False
        self.vx_mps = _NAN

    def _axle(self, w_l, w_r, fx, fy, fz, mu, cx, half_t, r, front, vy, delta, v_ref) -> tuple[float, float]:
        """CoG speed [m/s] seen by one axle's least-slipping wheel, and its noise [m/s]."""
        if fx == fx and cx > 0.0:
            s = max(-self.max_expected_slip, min(self.max_expected_slip, fx / cx))
            known = True
        else:
            s, known = 0.0, False
        re = self.re
        v_l = wheel_centre_speed(w_l * re, s)
        v_r = wheel_centre_speed(w_r * re, s)
        if front:
            sd, cd = math.sin(delta), math.cos(delta)
            lat = (vy + self.lf * r) * sd if vy == vy else self.lf * r * sd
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
        sigma = self.sigma_wheel + self.sigma_wheel_rel * va
        if known:
            cap = mu * fz
            u = abs(fx) / cap if cap > 0.0 else 1.0
            u_tot = math.hypot(fx, fy) / cap if (cap > 0.0 and fy == fy) else u
            amp = 1.0 / (1.0 - min(u_tot, 0.95)) ** 2  # combined slip: lateral load raises the slip
            sigma += self.slip_uncertainty * abs(s) * amp * va
            sat = (u - self.utilization_linear) / (1.0 - self.utilization_linear)
            if sat > 0.0:
                sigma += self.saturation_sigma_rel * min(sat, 1.0) ** 2 * va
        else:
            sigma += 0.05 * va  # torque unknown: slip unknown
        return v, sigma

    def _slip_hold(self, hold: float, w_dot: float, a_car: float, dt: float) -> float:
        if w_dot == w_dot and abs(w_dot * self.re - a_car) > self.accel_mismatch_mps2:
            return self.slip_hold_s
        return hold - max(dt, 0.0) if hold > 0.0 else 0.0

    def _measure(self, z: float, sigma: float) -> bool:
        """Scalar Kalman update with measurement z of vx; rejected (False)
        when the innovation exceeds ``gate_sigmas`` standard deviations (a
        locking or spinning wheel the slip model did not foresee)."""
        s = self.p11 + sigma * sigma
        y = z - self.vx_mps
        if y * y > self.gate_sigmas * self.gate_sigmas * s:
            return False
        k1 = self.p11 / s
        k2 = self.p12 / s
        self.vx_mps += k1 * y
        self.ax_bias_mps2 += k2 * y
        p12 = self.p12
        self.p22 -= k2 * p12
        self.p11 *= 1.0 - k1
        self.p12 = p12 * (1.0 - k1)
        return True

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
        r = yaw_rate_radps
        wheels_ok = w_fl == w_fl and w_fr == w_fr and w_rl == w_rl and w_rr == w_rr
        if not (wheels_ok and r == r and delta_rad == delta_rad and ax_mps2 == ax_mps2):
            self.valid = False
            self.vx_front_mps = self.vx_rear_mps = _NAN
            return _NAN
        v_ref = abs(self.vx_mps) if self._init and self.vx_mps == self.vx_mps else 0.0
        vf, sf = self._axle(w_fl, w_fr, fxf_n, fyf_n, fzf_n, mu, self.cx_f, self.half_tf, r, True, vy_mps, delta_rad, v_ref)
        vr, sr = self._axle(w_rl, w_rr, fxr_n, fyr_n, fzr_n, mu, self.cx_r, self.half_tr, r, False, vy_mps, delta_rad, v_ref)
        # an axle whose wheels accelerate unlike the car is spinning up or locking
        vy0 = vy_mps if vy_mps == vy_mps else 0.0
        a_car = ax_mps2 - self.ax_bias_mps2 + r * vy0
        self.hold_front_s = self._slip_hold(self.hold_front_s, wf_dot, a_car, dt)
        self.hold_rear_s = self._slip_hold(self.hold_rear_s, wr_dot, a_car, dt)
        if self.hold_front_s > 0.0:
            sf += self.saturation_sigma_rel * max(abs(vf), v_ref)
        if self.hold_rear_s > 0.0:
            sr += self.saturation_sigma_rel * max(abs(vr), v_ref)
        self.vx_front_mps, self.vx_rear_mps = vf, vr
        self.sigma_front_mps, self.sigma_rear_mps = sf, sr
        ground_ok = ground_speed_mps == ground_speed_mps
        if not self._init or dt > 0.5 or not math.isfinite(self.vx_mps):
            if ground_ok:
                self.vx_mps = ground_speed_mps
            else:
                wf, wr = 1.0 / (sf * sf), 1.0 / (sr * sr)
                self.vx_mps = (wf * vf + wr * vr) / (wf + wr)
            self.ax_bias_mps2 = 0.0
            self.p11, self.p12, self.p22 = min(sf, sr) ** 2, 0.0, 0.3**2
            self._init = True
        elif dt > 0.0:
            vy = vy_mps if vy_mps == vy_mps else 0.0
            self.vx_mps += dt * (ax_mps2 - self.ax_bias_mps2 + r * vy)
            p11, p12, p22 = self.p11, self.p12, self.p22
            self.p11 = p11 - 2.0 * dt * p12 + dt * dt * p22 + self.sigma_ax**2 * dt
            self.p12 = p12 - dt * p22
            self.p22 = p22 + self.sigma_bias_rw**2 * dt
            self.used_front = self._measure(vf, sf)
            self.used_rear = self._measure(vr, sr)
            if ground_ok:
                self._measure(ground_speed_mps, self.sigma_ground)
        self.valid = math.isfinite(self.vx_mps)
        return self.vx_mps
