"""Sensor models of the simulated car: what the ECUs measure from the
plant's true state, in SI units and canonical signal names
(monitor.busio.signals), with white noise, constant biases drawn once per
run, and the sensors' own resolution. CAN quantization comes later, from
the DBC scaling, when the frames are encoded.

- wheel speeds: |w| [rad/s] (the DBC carries the unsigned speed), noise;
- inertial cluster at the CoG: yaw rate, accelerations ax = vx' - vy r,
  ay = vy' + vx r (no pitch/roll gravity terms: the plant is planar), noise
  and bias;
- steering angle sensor: angle and its rate (finite difference of the true
  angle), noise;
- engine: torque as the ECM computes it (true torque with a small relative
  error), speed, gear;
- brake pressures p = Tb / k per wheel;
- optional INS reference: side slip, lateral velocity and ground speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SensorNoise", "SensorModel"]


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations (white noise per sample) and bias magnitudes
    (1-sigma of a constant drawn once per run), SI units."""

    wheel_speed: float = 0.02  #: [rad/s]
    yaw_rate: float = math.radians(0.15)  #: [rad/s]
    yaw_rate_bias: float = math.radians(0.2)  #: [rad/s]
    accel: float = 0.04  #: ax, ay [m/s^2]
    accel_bias: float = 0.03  #: [m/s^2]
    steering_angle: float = math.radians(0.1)  #: [rad]
    engine_torque_rel: float = 0.02  #: relative error of the reported engine torque [-]
    brake_pressure: float = 0.05e5  #: [Pa]
    ins_sideslip: float = math.radians(0.1)  #: [rad]
    ins_speed: float = 0.02  #: [m/s]

    @classmethod
    def none(cls) -> SensorNoise:
        """No noise and no bias (for round-trip and physics tests)."""
        return cls(**{name: 0.0 for name in cls.__dataclass_fields__})


class SensorModel:
    """Draws the run's biases from ``rng`` at construction; ``measure`` maps
    one true sample to canonical signals."""

    def __init__(self, noise: SensorNoise, rng: np.random.Generator):
        self.noise = noise
        self.rng = rng
        self.bias_yaw = rng.normal(0.0, noise.yaw_rate_bias) if noise.yaw_rate_bias > 0 else 0.0
        self.bias_ax = rng.normal(0.0, noise.accel_bias) if noise.accel_bias > 0 else 0.0
        self.bias_ay = rng.normal(0.0, noise.accel_bias) if noise.accel_bias > 0 else 0.0

    def _n(self, sigma: float, size=None):
        if sigma <= 0.0:
            return 0.0 if size is None else np.zeros(size)
        return self.rng.normal(0.0, sigma, size)

    def wheel_speeds(self, w: np.ndarray) -> np.ndarray:
        """Measured |w| [rad/s] for true spin rates w (4,)."""
        return np.maximum(np.abs(w) + self._n(self.noise.wheel_speed, 4), 0.0)

    def inertial(self, yaw_rate: float, ax: float, ay: float) -> tuple[float, float, float]:
        """Measured (yaw rate [rad/s], ax, ay [m/s^2])."""
        n = self.noise
        return (yaw_rate + self.bias_yaw + self._n(n.yaw_rate),
                ax + self.bias_ax + self._n(n.accel),
                ay + self.bias_ay + self._n(n.accel))

    def steering(self, angle: float, rate: float) -> tuple[float, float]:
        """Measured (steering-wheel angle [rad], rate [rad/s])."""
        return angle + self._n(self.noise.steering_angle), rate

    def engine_torque(self, torque: float) -> float:
        """Reported engine torque [Nm]."""
        return torque * (1.0 + self._n(self.noise.engine_torque_rel))

    def brake_pressures(self, pressures_pa) -> np.ndarray:
        """Measured wheel-cylinder pressures [Pa] (never negative)."""
        return np.maximum(np.asarray(pressures_pa, dtype=float) + self._n(self.noise.brake_pressure, 4), 0.0)

    def ins(self, vx: float, vy: float) -> tuple[float, float, float]:
        """(side slip [rad], lateral velocity [m/s], ground speed [m/s])."""
        n = self.noise
        return (math.atan2(vy, vx) + self._n(n.ins_sideslip), vy + self._n(n.ins_speed),
                abs(vx) + self._n(n.ins_speed))
