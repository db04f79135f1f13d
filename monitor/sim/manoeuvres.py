"""The test manoeuvres of the thesis matrix (seed section 6.3): straight
ahead, constant-radius cornering and step steer, each with an optional
excitation schedule (ramp to T, hold, ramp off).

Excitation inputs as the region table defines them: T is
the excitation torque magnitude (sum of the absolute axle torques added); the
front axle gets +b_f T (propulsive), the rear axle -(1 - b_f) T (braking).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from monitor.vehicle.params import G

__all__ = [
    "ExcitationSchedule",
    "StraightPath",
    "CirclePath",
    "StepSteer",
    "Manoeuvre",
    "straight_ahead",
    "constant_radius",
    "step_steer",
    "MANOEUVRES",
    "build_manoeuvre",
]

KMH = 1.0 / 3.6  #: km/h -> m/s


@dataclass(frozen=True)
class ExcitationSchedule:
    """The friction estimator's plan for one excitation.

    The request goes on the bus ``request_lead_s`` [s] before ``start_s``
    [s]; the application starts at ``start_s`` in open loop (whatever the
    monitor says) and on the first ACTIVATE after the request in closed loop.
    The torque ramps linearly from 0 to ``torque_nm`` [Nm] in ``ramp_s`` [s],
    holds for ``hold_s`` [s] and ramps off in ``ramp_s``. An ABORT ramps it
    off in ``abort_ramp_s`` [s]. In closed loop the request is withdrawn when
    no ACTIVATE came within ``wait_s`` [s].
    """

    torque_nm: float = 600.0
    bias: float = 0.5
    start_s: float = 4.0
    ramp_s: float = 0.5
    hold_s: float = 2.0
    abort_ramp_s: float = 0.1
    wait_s: float = 2.0
    request_lead_s: float = 0.1

    def __post_init__(self):
        if not self.torque_nm >= 0:
            raise ValueError(f"excitation torque must be >= 0 Nm, got {self.torque_nm}")
        if not 0.0 <= self.bias <= 1.0:
            raise ValueError(f"excitation bias b_f must be within 0..1, got {self.bias}")
        if (self.ramp_s < 0 or self.hold_s < 0 or self.abort_ramp_s <= 0 or self.wait_s < 0 or self.start_s < 0
                or self.request_lead_s < 0):
            raise ValueError("excitation times must be >= 0 (abort ramp > 0)")

    @property
    def request_s(self) -> float:
        """Time the request goes on the bus [s] (not before 0)."""
        return max(self.start_s - self.request_lead_s, 0.0)

    @property
    def front_torque_nm(self) -> float:
        """+b_f T [Nm], propulsive on the front axle."""
        return self.bias * self.torque_nm

    @property
    def rear_torque_nm(self) -> float:
        """-(1 - b_f) T [Nm], braking on the rear axle."""
        return -(1.0 - self.bias) * self.torque_nm

    @property
    def duration_s(self) -> float:
        """Ramp up + hold + ramp down [s]."""
        return 2.0 * self.ramp_s + self.hold_s

    def level(self, t_since_apply: float) -> float:
        """Fraction 0..1 of T planned at ``t_since_apply`` [s] after the start
        of application (trapezoid)."""
        t = t_since_apply
        if t <= 0.0:
            return 0.0
        if self.ramp_s > 0.0 and t < self.ramp_s:
            return t / self.ramp_s
        t -= self.ramp_s
        if t <= self.hold_s:
            return 1.0
        t -= self.hold_s
        if self.ramp_s > 0.0 and t < self.ramp_s:
            return 1.0 - t / self.ramp_s
        return 0.0


@dataclass(frozen=True)
class StraightPath:
    """The line y = 0 heading along +x (curvature 0)."""

    curvature: float = 0.0

    def errors(self, x: float, y: float, psi: float) -> tuple[float, float, float]:
        """(lateral error [m, + left of the path], heading error [rad], curvature [1/m])."""
        return y, _wrap(psi), 0.0


@dataclass(frozen=True)
class CirclePath:
    """A circle of radius ``radius_m`` [m] through the origin, tangent to +x
    there; ``direction`` +1 turns left (centre at (0, R)), -1 right."""

    radius_m: float
    direction: int = 1

    def __post_init__(self):
        if not self.radius_m > 0:
            raise ValueError(f"radius must be > 0 m, got {self.radius_m}")
        if self.direction not in (1, -1):
            raise ValueError("direction must be +1 (left) or -1 (right)")

    @property
    def curvature(self) -> float:
        """Signed path curvature [1/m], + for a left turn."""
        return self.direction / self.radius_m

    def errors(self, x: float, y: float, psi: float) -> tuple[float, float, float]:
        """(lateral error [m, + left of the path], heading error [rad], curvature [1/m])."""
        d = self.direction
        cy = d * self.radius_m
        dx, dy = x, y - cy
        dist = math.hypot(dx, dy)
        # left of the path = inside a left circle, outside a right circle
        e_y = d * (self.radius_m - dist)
        phi = math.atan2(dy, dx)  # polar angle of the car seen from the centre
        psi_path = phi + d * 0.5 * math.pi
        return e_y, _wrap(psi - psi_path), self.curvature


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class StepSteer:
    """Open-loop steering-wheel step: from 0 to ``angle_rad`` [rad, + left] at
    ``start_s`` [s] with rate ``rate_radps`` [rad/s]."""

    angle_rad: float
    start_s: float = 2.0
    rate_radps: float = math.radians(400.0)

    def angle(self, t: float) -> float:
        """Steering-wheel angle [rad] at time t [s]."""
        if t <= self.start_s:
            return 0.0
        ramp = abs(self.angle_rad) / self.rate_radps
        f = min((t - self.start_s) / ramp, 1.0) if ramp > 0 else 1.0
        return f * self.angle_rad


@dataclass(frozen=True)
class Manoeuvre:
    """One test run: road, target speed, steering task and excitation.

    ``mu`` is the road friction [-] under all four wheels; ``speed_mps`` the
    driver's target speed [m/s]; ``path`` a path the driver follows (closed
    loop steering) or ``steer`` an open-loop steering-wheel input; ``duration_s``
    the run length [s]."""

    name: str
    speed_mps: float
    mu: float = 1.0
    duration_s: float = 12.0
    path: StraightPath | CirclePath | None = field(default_factory=StraightPath)
    steer: StepSteer | None = None
    excitation: ExcitationSchedule | None = None

    def __post_init__(self):
        if not self.speed_mps > 0:
            raise ValueError(f"speed must be > 0, got {self.speed_mps} m/s")
        if not 0.05 <= self.mu <= 1.5:
            raise ValueError(f"road friction mu must be within 0.05..1.5, got {self.mu}")
        if not self.duration_s > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if (self.path is None) == (self.steer is None):
            raise ValueError("a manoeuvre needs exactly one of path (closed-loop steering) or steer (open loop)")

    @property
    def initial_curvature(self) -> float:
        """Path curvature at the start [1/m] (0 for open-loop steering)."""
        return self.path.curvature if self.path is not None else 0.0

    def mirrored(self) -> Manoeuvre:
        """The same run to the other side (left <-> right)."""
        path = self.path
        if isinstance(path, CirclePath):
            path = replace(path, direction=-path.direction)
        steer = replace(self.steer, angle_rad=-self.steer.angle_rad) if self.steer is not None else None
        return replace(self, path=path, steer=steer, name=self.name)


#: lateral acceleration used for default radii and steering angles, as a
#: fraction of mu g (the tests of the thesis matrix run well inside the limit)
DEFAULT_AY_FRACTION = 0.4


def straight_ahead(speed_kmh: float = 30.0, mu: float = 1.0, excitation: ExcitationSchedule | None = None,
                   duration_s: float = 10.0) -> Manoeuvre:
    """Straight-ahead driving at constant speed (seed 6.3.1)."""
    return Manoeuvre("straight", speed_kmh * KMH, mu, duration_s, StraightPath(), None, excitation)


def constant_radius(speed_kmh: float = 30.0, mu: float = 1.0, radius_m: float | None = None, direction: int = 1,
                    excitation: ExcitationSchedule | None = None, duration_s: float = 12.0) -> Manoeuvre:
    """Constant-radius cornering at constant speed (seed 6.3.2, 6.3.3). The
    default radius gives a steady lateral acceleration of
    ``DEFAULT_AY_FRACTION * mu * g``."""
    v = speed_kmh * KMH
    if radius_m is None:
        radius_m = v * v / (DEFAULT_AY_FRACTION * mu * G)
    return Manoeuvre("constant_radius", v, mu, duration_s, CirclePath(radius_m, direction), None, excitation)


def step_steer(speed_kmh: float = 65.0, mu: float = 1.0, steer_deg: float | None = None, start_s: float = 2.0,
               rate_degps: float = 400.0, excitation: ExcitationSchedule | None = None, duration_s: float = 10.0,
               steering_ratio: float = 15.8, wheelbase_m: float = 2.87, understeer_gradient: float = 3.0e-3) -> Manoeuvre:
    """High-speed step steer (seed 6.3.4): open-loop steering-wheel step at
    ``start_s`` while the driver holds the speed. The default angle gives a
    steady lateral acceleration of ``DEFAULT_AY_FRACTION * mu * g`` by the
    linear bicycle model, delta = (L + K_us v^2) ay / v^2."""
    v = speed_kmh * KMH
    if steer_deg is None:
        ay = DEFAULT_AY_FRACTION * mu * G
        steer_rad = steering_ratio * (wheelbase_m + understeer_gradient * v * v) * ay / (v * v)
    else:
        steer_rad = math.radians(steer_deg)
    return Manoeuvre("step_steer", v, mu, duration_s, None, StepSteer(steer_rad, start_s, math.radians(rate_degps)),
                     excitation)


MANOEUVRES: dict[str, str] = {
    "straight": "straight-ahead driving at constant speed",
    "constant-radius": "constant-radius cornering at constant speed (path-following driver)",
    "step-steer": "open-loop steering-wheel step while the driver holds the speed",
}

Kind = Literal["straight", "constant-radius", "step-steer"]


def build_manoeuvre(kind: str, *, speed_kmh: float | None = None, mu: float = 1.0, radius_m: float | None = None,
                    steer_deg: float | None = None, direction: int = 1, duration_s: float | None = None,
                    excitation: ExcitationSchedule | None = None, **step_kwargs) -> Manoeuvre:
    """A manoeuvre by its CLI name with the thesis defaults (30, 30 and
    65 km/h)."""
    kind = kind.replace("_", "-")
    if kind == "straight":
        m = straight_ahead(30.0 if speed_kmh is None else speed_kmh, mu, excitation)
    elif kind == "constant-radius":
        m = constant_radius(30.0 if speed_kmh is None else speed_kmh, mu, radius_m, direction, excitation)
    elif kind == "step-steer":
        m = step_steer(65.0 if speed_kmh is None else speed_kmh, mu, steer_deg, excitation=excitation, **step_kwargs)
        if direction == -1:
            m = m.mirrored()
    else:
        raise ValueError(f"unknown manoeuvre {kind!r}; expected one of {', '.join(MANOEUVRES)}")
    if duration_s is not None:
        m = replace(m, duration_s=duration_s)
    return m
