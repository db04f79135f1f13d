"""What the simulated car's ECUs put into each message of the default
database (dbc/stabmon.dbc), as physical values in the DBC's units (this is
the CAN edge: km/h, deg, deg/s, rpm, bar).

:class:`BusSample` is one instant of the car as the ECUs see it (measured
values, SI units, canonical names of monitor.busio.signals, plus the
excitation controller's own flags); :data:`DEFAULT_MESSAGES` turns it into
the signal dictionary of every input message. Counters and CRCs are not set
here (the encoder does that).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["BusSample", "MessageContent", "DEFAULT_MESSAGES", "INS_MESSAGE"]

KMH_PER_MPS = 3.6
DEG = 180.0 / math.pi
RPM_PER_RADPS = 60.0 / (2.0 * math.pi)
BAR_PER_PA = 1e-5


@dataclass
class BusSample:
    """The car's measured state at one frame time (SI units). Only the
    sensor groups a message needs (:attr:`MessageContent.needs`) are filled."""

    wheel_radius: float = 0.32  #: rolling radius the ESC uses to report speeds [m]
    # group "wheels"
    wheel_speed: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  #: |w| fl, fr, rl, rr [rad/s]
    # group "inertial"
    yaw_rate: float = 0.0  #: [rad/s]
    accel_x: float = 0.0  #: [m/s^2]
    accel_y: float = 0.0  #: [m/s^2]
    # group "steering"
    steering_wheel_angle: float = 0.0  #: [rad]
    steering_wheel_rate: float = 0.0  #: [rad/s]
    # group "engine"
    engine_torque: float = 0.0  #: [Nm]
    engine_speed: float = 0.0  #: [rad/s]
    gear: int = 0
    front_axle_torque: float = 0.0  #: [Nm]
    # group "brakes"
    brake_pressure: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  #: [Pa]
    # group "pedal"
    master_cylinder_pressure: float = 0.0  #: [Pa]
    brake_pedal: bool = False
    brake_pedal_travel: float = 0.0  #: [0..1]
    # group "excitation"
    excitation_request: bool = False
    excitation_active: bool = False
    requested_torque: float = 0.0  #: T [Nm]
    requested_bias: float = 0.5  #: b_f [-]
    # group "friction"
    friction_estimate: float = 0.0  #: mu [-]
    friction_quality: float = 0.0  #: [0..1]
    # group "ins"
    sideslip_angle: float = 0.0  #: INS beta [rad]
    lateral_velocity: float = 0.0  #: INS vy [m/s]
    ground_speed: float = 0.0  #: INS vx [m/s]


@dataclass(frozen=True)
class MessageContent:
    """One message: its name in the database, the sensor groups of
    :class:`BusSample` it needs and the function that fills its data signals."""

    name: str
    needs: str
    signals: Callable[[BusSample], dict[str, float]]


def _wheels(s: BusSample) -> dict[str, float]:
    k = s.wheel_radius * KMH_PER_MPS
    fl, fr, rl, rr = s.wheel_speed
    return {"WheelSpeed_FL": fl * k, "WheelSpeed_FR": fr * k, "WheelSpeed_RL": rl * k, "WheelSpeed_RR": rr * k}


def _inertial(s: BusSample) -> dict[str, float]:
    return {"YawRateAccel_Qualifier": 0, "YawRate": s.yaw_rate * DEG,
            "LongitudinalAccel": s.accel_x, "LateralAccel": s.accel_y}


def _steering(s: BusSample) -> dict[str, float]:
    return {"SteeringAngle_Qualifier": 0, "SteeringWheelAngle": s.steering_wheel_angle * DEG,
            "SteeringWheelRate": s.steering_wheel_rate * DEG}


def _excitation(s: BusSample) -> dict[str, float]:
    t, b = s.requested_torque, s.requested_bias
    return {"ExcitationRequested": int(s.excitation_request), "ExcitationActive": int(s.excitation_active),
            "RequestedTorque": t, "RequestedFrontBias": b,
            "RequestedFrontTorque": b * t, "RequestedRearTorque": -(1.0 - b) * t}


def _engine(s: BusSample) -> dict[str, float]:
    return {"EngineGear": s.gear, "EngineTorque": s.engine_torque, "EngineSpeed": s.engine_speed * RPM_PER_RADPS,
            "FrontAxleTorque": s.front_axle_torque}


def _brakes(s: BusSample) -> dict[str, float]:
    fl, fr, rl, rr = (p * BAR_PER_PA for p in s.brake_pressure)
    return {"BrakePressure_FL": fl, "BrakePressure_FR": fr, "BrakePressure_RL": rl, "BrakePressure_RR": rr}


def _pedal(s: BusSample) -> dict[str, float]:
    return {"BrakePedalPressed": int(s.brake_pedal), "MasterCylinderPressure": s.master_cylinder_pressure * BAR_PER_PA,
            "BrakePedalTravel": 100.0 * s.brake_pedal_travel}


def _esc(s: BusSample) -> dict[str, float]:
    # the simulated car has no ESC intervention: it is switched on and idle
    return {"EscActive": 0, "AbsActive": 0, "TcsActive": 0, "EscSwitchedOff": 0, "EscSystemState": 0}


def _friction(s: BusSample) -> dict[str, float]:
    return {"RoadFriction": s.friction_estimate, "RoadFrictionQuality": s.friction_quality}


def _ins(s: BusSample) -> dict[str, float]:
    return {"InsMotion_Qualifier": 0, "SideslipAngle": s.sideslip_angle * DEG, "LateralVelocity": s.lateral_velocity,
            "GroundSpeed": s.ground_speed * KMH_PER_MPS}


#: every input message of dbc/stabmon.dbc the car sends (INS only on request;
#: FrictionEstimate only while an estimate exists)
DEFAULT_MESSAGES: tuple[MessageContent, ...] = (
    MessageContent("WheelSpeeds", "wheels", _wheels),
    MessageContent("YawRateAccel", "inertial", _inertial),
    MessageContent("SteeringAngle", "steering", _steering),
    MessageContent("ExcitationRequest", "excitation", _excitation),
    MessageContent("EngineStatus", "engine", _engine),
    MessageContent("BrakePressures", "brakes", _brakes),
    MessageContent("BrakePedal", "pedal", _pedal),
    MessageContent("EscAbsStatus", "none", _esc),
    MessageContent("FrictionEstimate", "friction", _friction),
)

INS_MESSAGE = MessageContent("InsMotion", "ins", _ins)
