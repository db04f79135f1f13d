"""Ground truth: loss of control judged from the plant's true state.

Criteria (each debounced by ``hold_s``; the reported time is the onset):

- side slip: |beta| > ``beta_max`` while moving (vx > ``min_speed``);
- excess yaw: the yaw rate exceeds the driver's reference by more than
  ``yaw_excess_max`` [rad/s] (|r| > |r_ref|, or opposite signs), the
  reference being the ESC-style linear single-track model driven by the actual road-wheel angle at
  the true speed, its steady state bounded by mu g / vx.

A spin needs no criterion of its own: |beta| passes ``beta_max`` long
before the car turns sideways (beta = atan2(vy, vx) covers |beta| > 90 deg,
and a car sliding sideways counts as moving through |vy| > ``min_speed``).

The monitor never sees these numbers; they are the expected outcomes beside
the simulated logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monitor.vehicle.params import G, VehicleParams

__all__ = ["LossOfControlCriteria", "LossOfControl", "YawReference", "LossOfControlDetector"]


@dataclass(frozen=True)
class LossOfControlCriteria:
    beta_max: float = math.radians(10.0)  #: [rad]
    yaw_excess_max: float = 0.15  #: [rad/s]
    hold_s: float = 0.1  #: a criterion must hold this long [s]
    min_speed: float = 2.0  #: [m/s]


@dataclass(frozen=True)
class LossOfControl:
    """The first loss of control of a run."""

    t: float  #: onset time [s] (run time, since the simulation start)
    criterion: str  #: "sideslip" or "yaw_excess"
    value: float  #: the criterion's value at detection [rad or rad/s]


class YawReference:
    """Linear single-track yaw-rate reference (states vy, r), backward-Euler
    integrated so it is stable at any speed and step."""

    def __init__(self, vehicle: VehicleParams, mu: float):
        self.v = vehicle
        self.mu = mu
        self.vy = 0.0
        self.r = 0.0

    def reset(self, vy: float, r: float) -> None:
        self.vy, self.r = vy, r

    def update(self, delta: float, vx: float, dt: float) -> float:
        """Advance by dt [s] with road-wheel angle delta [rad] at vx [m/s];
        returns r_ref [rad/s]."""
        v = self.v
        vx = max(vx, 1.0)
        cf, cr, m, iz, a, b = (v.cornering_stiffness_front_npr, v.cornering_stiffness_rear_npr, v.mass_kg,
                               v.yaw_inertia_kgm2, v.lf_m, v.lr_m)
        # x' = A x + B delta, x = (vy, r)
        a11 = -(cf + cr) / (m * vx)
        a12 = -(a * cf - b * cr) / (m * vx) - vx
        a21 = -(a * cf - b * cr) / (iz * vx)
        a22 = -(a * a * cf + b * b * cr) / (iz * vx)
        b1 = cf / m
        b2 = a * cf / iz
        # (I - dt A) x+ = x + dt B delta
        m11, m12, m21, m22 = 1 - dt * a11, -dt * a12, -dt * a21, 1 - dt * a22
        r1 = self.vy + dt * b1 * delta
        r2 = self.r + dt * b2 * delta
        det = m11 * m22 - m12 * m21
        self.vy = (r1 * m22 - m12 * r2) / det
        self.r = (m11 * r2 - m21 * r1) / det
        bound = self.mu * G / vx
        if abs(self.r) > bound:
            self.r = math.copysign(bound, self.r)
        return self.r


class LossOfControlDetector:
    """Watches the true state block by block and keeps the first loss of
    control (later ones are not reported: the run is lost)."""

    def __init__(self, vehicle: VehicleParams, mu: float, criteria: LossOfControlCriteria = LossOfControlCriteria()):
        self.c = criteria
        self.reference = YawReference(vehicle, mu)
        self.first: LossOfControl | None = None
        self._since: dict[str, float | None] = {"sideslip": None, "yaw_excess": None}
        self.r_ref = 0.0
        self.max_abs_beta = 0.0
        self.max_yaw_excess = 0.0

    def reset(self, vy: float, r: float) -> None:
        self.reference.reset(vy, r)
        self.r_ref = r

    def update(self, t: np.ndarray, vx: np.ndarray, vy: np.ndarray, r: np.ndarray, delta: float, dt_block: float) -> LossOfControl | None:
        """Check one block of true states (arrays over the block's internal
        steps, times t [s]); ``delta`` is the mean front road-wheel angle
        [rad] at the block's end. Returns the first loss of control so far."""
        self.r_ref = self.reference.update(delta, float(vx[-1]), dt_block)
        beta = np.arctan2(vy, vx)
        moving = vx > self.c.min_speed
        abs_beta = np.where(moving | (np.abs(vy) > self.c.min_speed), np.abs(beta), 0.0)
        rr = self.r_ref
        excess = np.where((np.abs(r) > abs(rr)) | (r * rr < 0), np.abs(r - rr), 0.0)
        self.max_abs_beta = max(self.max_abs_beta, float(abs_beta.max()))
        self.max_yaw_excess = max(self.max_yaw_excess, float(excess.max()))
        if self.first is None:
            for name, values, limit in (("sideslip", abs_beta, self.c.beta_max),
                                        ("yaw_excess", excess, self.c.yaw_excess_max)):
                over = values > limit
                if not over.any():
                    self._since[name] = None
                    continue
                for k in range(len(t)):  # rare: only blocks where a limit is crossed
                    if over[k]:
                        since = self._since[name]
                        if since is None:
                            since = self._since[name] = float(t[k])
                        if t[k] - since >= self.c.hold_s - 1e-9:
                            self.first = LossOfControl(since, name, float(values[k]))
                            break
                    else:
                        self._since[name] = None
                if self.first is not None:
                    break
        return self.first
