"""The ``estimators`` config section (design 04-monitor.md 4.1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monitor.config.schema import field


@dataclass(frozen=True)
class EstimatorConfig:
    wheel_accel_cutoff_hz: float = field(default=8.0, metadata={"gt": 0, "unit": "Hz", "doc": "filtered derivative of wheel speeds"})
    yaw_accel_cutoff_hz: float = field(default=5.0, metadata={"gt": 0, "unit": "Hz", "doc": "filtered derivative of yaw rate"})
    propulsion_source: Literal["engine", "front_axle_torque"] = field(default="engine", metadata={"doc": "engine torque through the driveline, or a reported e-axle torque"})
    sideslip_source: Literal["auto", "measured", "observer"] = field(default="auto", metadata={"doc": "auto: measured when mapped, else observer"})
