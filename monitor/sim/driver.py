"""The simulated driver: speed control (PI on the speedometer speed) and
steering (path following with preview, or an open-loop steering profile),
sampled at the control period.

Path following (lookahead controller, as in Rossetter & Gerdes 2006 /
Kapania & Gerdes 2015): road-wheel angle

    delta = (L + K_us,drv v^2) kappa_path - k_la (e_y + x_la sin(e_psi + beta_ss)),
    x_la = max(x_min, t_preview v),

with e_y the lateral offset from the path (+ left) and e_psi the heading
error and beta_ss the linear steady-state side slip on the path's
curvature (so steady cornering has no offset), turned into a steering-wheel angle by the steering ratio and passed
through the driver's reaction delay, neuromuscular lag and rate limit.
The driver's understeer gradient K_us,drv is their experience of the car
(the nominal linear value), not the plant's truth.

Speed: longitudinal force demand F = m (k_p e_v + k_i int e_v) [N], e_v the
speed error, with anti-windup; split into propulsion (F > 0) and braking.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from monitor.sim.manoeuvres import Manoeuvre
from monitor.vehicle.params import VehicleParams

__all__ = ["DriverParams", "DriverCommand", "Driver"]


@dataclass(frozen=True)
class DriverParams:
    """Gains and human limits of the driver model."""

    speed_kp: float = 0.6  #: speed-loop proportional gain [1/s] (force = m kp e)
    speed_ki: float = 0.08  #: speed-loop integral gain [1/s^2]
    max_accel: float = 3.0  #: largest force demand / m [m/s^2]
    max_decel: float = 6.0  #: largest braking demand / m [m/s^2]
    lookahead_gain: float = 0.05  #: k_la, road-wheel angle per metre of preview error [rad/m]
    preview_time_s: float = 0.8  #: t_preview [s]
    preview_min_m: float = 5.0  #: x_min [m]
    reaction_delay_s: float = 0.12  #: pure delay of the steering response [s]
    neuromuscular_lag_s: float = 0.08  #: first-order lag of the arms [s]
    max_steering_rate: float = math.radians(700.0)  #: [rad/s]
    max_steering_angle: float = math.radians(540.0)  #: [rad]


@dataclass(frozen=True)
class DriverCommand:
    """What the driver asks for during one control period."""

    steering_wheel_angle: float  #: [rad, + left]
    force_demand: float  #: longitudinal force at the wheels [N], + propulsive
    brake_pedal: bool  #: the driver presses the brake pedal


class Driver:
    """Speed and steering driver for one manoeuvre; ``command`` is called
    once per control period ``dt`` [s] with the perceived (true) motion."""

    def __init__(self, manoeuvre: Manoeuvre, vehicle: VehicleParams, dt: float, params: DriverParams = DriverParams()):
        """``vehicle``: the nominal car the driver knows (mass, geometry,
        steering ratio, linear axle stiffnesses)."""
        self.manoeuvre = manoeuvre
        mass_kg, wheelbase_m = vehicle.mass_kg, vehicle.wheelbase_m
        steering_ratio, understeer_gradient = vehicle.steering_ratio, vehicle.understeer_gradient()
        self.lr = vehicle.lr_m
        self.c_rear = vehicle.cornering_stiffness_rear_npr
        self.p = params
        self.mass = mass_kg
        self.wheelbase = wheelbase_m
        self.ratio = steering_ratio
        self.k_us = understeer_gradient
        self.dt = dt
        self.integral = 0.0
        n_delay = max(int(round(params.reaction_delay_s / dt)), 0)
        self._delay: deque[float] = deque(maxlen=n_delay + 1)
        self.steering = 0.0
        self._lagged = 0.0

    def reset(self, steering_wheel_angle: float, force_demand: float) -> None:
        """Start settled at the given steering [rad] and force demand [N]."""
        self.steering = self._lagged = steering_wheel_angle
        self._delay.clear()
        for _ in range(self._delay.maxlen or 0):
            self._delay.append(steering_wheel_angle)
        self.integral = force_demand / (self.mass * self.p.speed_ki) if self.p.speed_ki > 0 else 0.0

    def feedforward_steering(self, speed: float, curvature: float) -> float:
        """Steering-wheel angle [rad] for steady cornering on ``curvature``
        [1/m] at ``speed`` [m/s] by the linear bicycle model."""
        return self.ratio * (self.wheelbase + self.k_us * speed * speed) * curvature

    def steady_sideslip(self, speed: float, curvature: float) -> float:
        """Linear steady-state side slip beta_ss = kappa (lr - m lf v^2 / (Cr L)) [rad]
        the driver expects on ``curvature`` [1/m] at ``speed`` [m/s]."""
        lf = self.wheelbase - self.lr
        return curvature * (self.lr - self.mass * lf * speed * speed / (self.c_rear * self.wheelbase))

    def _path_steering(self, x: float, y: float, psi: float, speed: float) -> float:
        path = self.manoeuvre.path
        assert path is not None  # called for path-following manoeuvres only
        e_y, e_psi, kappa = path.errors(x, y, psi)
        x_la = max(self.p.preview_min_m, self.p.preview_time_s * abs(speed))
        # heading error plus the expected steady side slip (Kapania & Gerdes): no offset in steady cornering
        delta_fb = -self.p.lookahead_gain * (e_y + x_la * math.sin(e_psi + self.steady_sideslip(speed, kappa)))
        return self.feedforward_steering(speed, kappa) + self.ratio * delta_fb

    def command(self, t: float, x: float, y: float, psi: float, speed: float) -> DriverCommand:
        """One control period at time t [s] with pose (x, y [m], psi [rad])
        and speedometer speed [m/s]."""
        p = self.p
        man = self.manoeuvre
        if man.steer is not None:
            self.steering = man.steer.angle(t)  # open loop: the driver follows the script exactly
        else:
            target = self._path_steering(x, y, psi, speed)
            self._delay.append(target)
            delayed = self._delay[0]
            k = 1.0 - math.exp(-self.dt / p.neuromuscular_lag_s)
            self._lagged += k * (delayed - self._lagged)
            step = max(-p.max_steering_rate * self.dt, min(p.max_steering_rate * self.dt, self._lagged - self.steering))
            self.steering = max(-p.max_steering_angle, min(p.max_steering_angle, self.steering + step))

        e_v = man.speed_mps - speed
        a_cmd = p.speed_kp * e_v + p.speed_ki * self.integral
        if -p.max_decel < a_cmd < p.max_accel or (a_cmd >= p.max_accel and e_v < 0) or (a_cmd <= -p.max_decel and e_v > 0):
            self.integral += e_v * self.dt  # anti-windup: integrate only when unsaturated or unwinding
        a_cmd = max(-p.max_decel, min(p.max_accel, a_cmd))
        force = self.mass * a_cmd
        return DriverCommand(self.steering, force, force < -0.05 * self.mass * 9.81)
