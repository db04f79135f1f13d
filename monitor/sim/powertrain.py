"""Powertrain and brake control of the simulated car: the automatic
gearbox's shift schedule, the engine torque command for a front-axle torque
request (Tp = Te i_gear i_final eta), the driver's brake
distribution and the brake pressures behind the brake torques (Tb = k p).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from monitor.sim.plant_params import PlantParams

__all__ = ["Gearbox", "ActuatorCommands", "Powertrain", "RPM"]

RPM = 2.0 * math.pi / 60.0  #: rpm -> rad/s


class Gearbox:
    """Speed-based automatic shift schedule with hysteresis and a minimum
    time between shifts; gear 1..n (never neutral while driving)."""

    def __init__(self, params: PlantParams):
        self.ratios = params.driveline.gear_ratios
        self.final = params.driveline.final_drive_ratio
        self.pt = params.powertrain
        self.gear = 1
        self._since_shift = math.inf

    def total_ratio(self, gear: int | None = None) -> float:
        """i_gear i_final [-] of ``gear`` (default: the engaged one)."""
        g = self.gear if gear is None else gear
        return self.ratios[g - 1] * self.final

    def select_for(self, carrier_speed: float) -> int:
        """The gear the schedule would hold at steady ``carrier_speed``
        [rad/s] (front differential carrier speed): the highest gear whose
        engine speed stays above the midpoint of the shift band."""
        target = 0.5 * (self.pt.upshift_rpm + self.pt.downshift_rpm) * RPM
        for g in range(len(self.ratios), 0, -1):
            if carrier_speed * self.total_ratio(g) >= target:
                return g
        return 1

    def reset(self, carrier_speed: float) -> None:
        self.gear = self.select_for(carrier_speed)
        self._since_shift = math.inf

    def update(self, carrier_speed: float, dt: float) -> int:
        """Shift up/down one gear when the engine speed leaves the band;
        returns the engaged gear."""
        self._since_shift += dt
        if self._since_shift >= self.pt.shift_hold_s:
            n_e = carrier_speed * self.total_ratio() / RPM
            if n_e > self.pt.upshift_rpm and self.gear < len(self.ratios):
                self.gear += 1
                self._since_shift = 0.0
            elif n_e < self.pt.downshift_rpm and self.gear > 1:
                self.gear -= 1
                self._since_shift = 0.0
        return self.gear


@dataclass(frozen=True)
class ActuatorCommands:
    """Engine and brake commands for one control period."""

    engine_torque: float  #: [Nm]
    total_ratio: float  #: i_gear i_final [-]
    gear: int
    brake_torque: tuple[float, float, float, float]  #: per wheel [Nm], >= 0
    driver_brake_torque: float  #: the driver's share of the brake torque (all wheels) [Nm]


class Powertrain:
    """Turns the driver's force demand and the excitation's axle torques into
    engine and per-wheel brake commands.

    The excitation adds +b_f T at the front axle through the engine and
    -(1 - b_f) T at the rear axle through the rear brakes (split equally left
    and right); the driver's braking is split ``brake_balance_front`` to the
    front axle.
    """

    def __init__(self, params: PlantParams, brake_balance_front: float = 0.7):
        self.params = params
        self.gearbox = Gearbox(params)
        self.balance = brake_balance_front
        self.re = params.vehicle.wheel_radius_m
        self.eta = params.driveline.efficiency

    def command(self, force_demand: float, front_excitation_torque: float, rear_excitation_torque: float,
                carrier_speed: float, dt: float) -> ActuatorCommands:
        """Commands for the driver's wheel force demand [N] plus the
        excitation's axle torques [Nm] (front >= 0 propulsive, rear <= 0
        braking) at the differential carrier speed [rad/s]."""
        pt = self.params.powertrain
        gear = self.gearbox.update(carrier_speed, dt)
        ratio = self.gearbox.total_ratio()
        drive = max(force_demand, 0.0) * self.re
        brake = max(-force_demand, 0.0) * self.re
        axle = drive + max(front_excitation_torque, 0.0)
        # propulsion only: the driver's deceleration goes to the brakes (no engine braking)
        te = min(axle / (ratio * self.eta), pt.engine_torque_max_nm)
        front_b = 0.5 * self.balance * brake
        rear_b = 0.5 * (1.0 - self.balance) * brake + 0.5 * max(-rear_excitation_torque, 0.0)
        return ActuatorCommands(te, ratio, gear, (front_b, front_b, rear_b, rear_b), brake)

    def brake_pressures_pa(self, brake_torque) -> tuple[float, float, float, float]:
        """Wheel-cylinder pressures [Pa] behind brake torques [Nm]: p = Tb / k."""
        k = self.params.brake_gains_nm_per_pa()
        fl, fr, rl, rr = (max(float(tb), 0.0) / ki for tb, ki in zip(brake_torque, k))
        return fl, fr, rl, rr
