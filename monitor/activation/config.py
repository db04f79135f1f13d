"""The ``activation`` config section: thresholds of the activation / abort
state machine."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monitor.config.schema import field


@dataclass(frozen=True)
class ActivationConfig:
    speed_min_kmh: float = field(default=18.0, metadata={"min": 0, "unit": "km/h", "doc": "ACTIVATE only above"})
    speed_max_kmh: float = field(default=120.0, metadata={"gt": 0, "unit": "km/h", "doc": "ACTIVATE only below"})
    default_friction: float = field(default=0.3, metadata={"gt": 0, "max": 1.5, "unit": "-", "doc": "mu when no estimate is on the bus"})
    required_margin: float = field(default=0.02, metadata={"min": 0, "max": 1, "unit": "-", "doc": "region margin needed to ACTIVATE, in the state grid's normalized units (0.05 = one state cell of the default grid: 1 deg of beta or 3 deg/s of r at mu = 1, mu times that on friction mu); 0.02: no node of the state's cell has an outside node beside it, so the nearest unstable node is at least 1.4 cells away"})
    rear_lock_slip: float = field(default=-0.15, metadata={"min": -1, "lt": 0, "unit": "-", "doc": "rear slip ratio below this is lock-up"})
    rear_lock_time_s: float = field(default=0.05, metadata={"min": 0, "unit": "s"})
    max_duration_s: float = field(default=3.0, metadata={"gt": 0, "unit": "s", "doc": "maximum excitation duration"})
    holdoff_s: float = field(default=2.0, metadata={"min": 0, "unit": "s", "doc": "after ABORT before ARMED again"})
    fault_clear_s: float = field(default=0.5, metadata={"min": 0, "unit": "s", "doc": "fresh valid signals needed to leave FAULT"})
    max_steering_angle_deg: float = field(default=90.0, metadata={"gt": 0, "unit": "deg", "doc": "steering-wheel angle limit for ACTIVATE"})
    max_steering_rate_degps: float = field(default=300.0, metadata={"gt": 0, "unit": "deg/s", "doc": "faster steering is driver intervention"})
    max_yaw_rate_degps: float = field(default=40.0, metadata={"gt": 0, "unit": "deg/s", "doc": "yaw-rate limit for ACTIVATE"})
    hard_brake_pressure_bar: float = field(default=60.0, metadata={"gt": 0, "unit": "bar", "doc": "driver brake pressure that aborts"})
    activate_debounce_cycles: int = field(default=3, metadata={"min": 1, "max": 10, "unit": "cycles", "doc": "consecutive cycles a request must pass every gate before ACTIVATE"})
    abort_debounce_cycles: int = field(default=3, metadata={"min": 1, "max": 10, "unit": "cycles", "doc": "consecutive cycles before the lookup aborts when the state is outside its region by less than debounce_margin, or the inputs have no region or an empty corner"})
    debounce_margin: float = field(default=0.05, metadata={"min": 0, "unit": "-", "doc": "outside the region by more than this (normalized) aborts at once, without the debounce"})
    require_request_release: bool = field(default=True, metadata={"doc": "after an excitation (ended or aborted) the request must drop before the next ACTIVATE"})
    unpermitted_rear_torque_nm: float = field(default=100.0, metadata={"gt": 0, "unit": "Nm", "doc": "estimated rear brake torque while the front axle drives at or above which an excitation counts as applied"})
    unpermitted_detect_time_s: float = field(default=0.02, metadata={"min": 0, "unit": "s", "doc": "the estimated-torque signature must hold this long"})
    unpermitted_grace_s: float = field(default=0.3, metadata={"min": 0, "max": 1, "unit": "s", "doc": "after ACTIVE ends, the controller's ramp-off (ramp plus actuator lag) is not an unpermitted excitation for this long"})
    fusion: Literal["either", "lookup", "rear_slip"] = field(default="either", metadata={"doc": "which monitor(s) abort"})

    def validate(self) -> None:
        if self.speed_max_kmh <= self.speed_min_kmh:
            raise ValueError("speed_max_kmh must be greater than speed_min_kmh")
