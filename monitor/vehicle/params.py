"""Vehicle, driveline and brake parameters, as frozen
objects in SI units. They are the ``vehicle``, ``driveline`` and ``brakes``
sections of the config (monitor.config), and what every model takes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monitor.config.schema import field

G = 9.81  #: gravitational acceleration [m/s^2]
PA_PER_BAR = 1e5  #: pressure conversion [Pa/bar]


@dataclass(frozen=True)
class VehicleParams:
    """Single-track (bicycle) parameters of the car."""

    mass_kg: float = field(default=1850.0, metadata={"gt": 0, "unit": "kg"})
    yaw_inertia_kgm2: float = field(default=3100.0, metadata={"gt": 0, "unit": "kg m^2"})
    lf_m: float = field(default=1.15, metadata={"gt": 0, "unit": "m", "doc": "CoG to front axle"})
    lr_m: float = field(default=1.72, metadata={"gt": 0, "unit": "m", "doc": "CoG to rear axle"})
    cog_height_m: float = field(default=0.55, metadata={"min": 0, "unit": "m"})
    track_front_m: float = field(default=1.58, metadata={"gt": 0, "unit": "m"})
    track_rear_m: float = field(default=1.58, metadata={"gt": 0, "unit": "m"})
    wheel_radius_m: float = field(default=0.32, metadata={"gt": 0, "unit": "m", "doc": "effective rolling radius Re"})
    wheel_inertia_kgm2: float = field(default=1.0, metadata={"gt": 0, "unit": "kg m^2", "doc": "spin inertia per wheel"})
    steering_ratio: float = field(default=15.8, metadata={"gt": 0, "unit": "-", "doc": "steering-wheel / road-wheel angle"})
    cornering_stiffness_front_npr: float = field(default=160e3, metadata={"gt": 0, "unit": "N/rad", "doc": "axle Cf"})
    cornering_stiffness_rear_npr: float = field(default=190e3, metadata={"gt": 0, "unit": "N/rad", "doc": "axle Cr"})
    slip_stiffness_front_n: float = field(default=180e3, metadata={"gt": 0, "unit": "N", "doc": "axle Cx_f per unit slip"})
    slip_stiffness_rear_n: float = field(default=120e3, metadata={"gt": 0, "unit": "N", "doc": "axle Cx_r per unit slip"})
    drag_coefficient_area_m2: float = field(default=0.0, metadata={"min": 0, "unit": "m^2", "doc": "Cd*A; 0 disables aerodynamic drag"})
    air_density_kgpm3: float = field(default=1.2, metadata={"gt": 0, "unit": "kg/m^3"})
    rolling_resistance: float = field(default=0.0, metadata={"min": 0, "max": 0.1, "unit": "-", "doc": "rolling resistance coefficient; 0 disables"})

    @property
    def wheelbase_m(self) -> float:
        """L = lf + lr [m]."""
        return self.lf_m + self.lr_m

    def static_axle_loads_n(self) -> tuple[float, float]:
        """(Fzf, Fzr) at rest [N]: m g lr / L, m g lf / L."""
        w = self.mass_kg * G / self.wheelbase_m
        return w * self.lr_m, w * self.lf_m

    def understeer_gradient(self) -> float:
        """Linear K_us = (m / L) (lr / Cf - lf / Cr) [rad/(m/s^2)]."""
        return self.mass_kg / self.wheelbase_m * (
            self.lr_m / self.cornering_stiffness_front_npr - self.lf_m / self.cornering_stiffness_rear_npr
        )


@dataclass(frozen=True)
class DrivelineParams:
    """Front-wheel-drive driveline (seed 2.3.2.1, fig. 2.14)."""

    gear_ratios: tuple[float, ...] = field(
        default=(5.25, 3.03, 1.95, 1.46, 1.22, 1.00, 0.81, 0.67), metadata={"gt": 0, "min_len": 1, "unit": "-"}
    )
    final_drive_ratio: float = field(default=3.33, metadata={"gt": 0, "unit": "-"})
    efficiency: float = field(default=0.90, metadata={"gt": 0, "max": 1, "unit": "-"})
    engine_inertia_kgm2: float = field(default=0.18, metadata={"min": 0, "unit": "kg m^2"})
    min_engine_speed_rpm: float = field(default=1300.0, metadata={"gt": 0, "unit": "rpm", "doc": "gear choice for a speed (analysis, region builder): the highest gear keeping the engine at least this fast"})

    def total_ratio(self, gear: int) -> float:
        """i_gear(gear) * i_final for gear 1..n [-]."""
        if not 1 <= gear <= len(self.gear_ratios):
            raise ValueError(f"gear {gear} outside 1..{len(self.gear_ratios)}")
        return self.gear_ratios[gear - 1] * self.final_drive_ratio

    def wheel_torque_nm(self, engine_torque_nm: float, gear: int) -> float:
        """Front-axle propulsion torque Tp = Te i_gear i_final eta [Nm]."""
        return engine_torque_nm * self.total_ratio(gear) * self.efficiency

    def reflected_inertia_kgm2(self, gear: int) -> float:
        """Engine inertia seen at the front axle, (i_gear i_final)^2 J_engine [kg m^2]."""
        return self.total_ratio(gear) ** 2 * self.engine_inertia_kgm2

    def gear_for_speed(self, vx_mps: float, wheel_radius_m: float) -> int:
        """The highest gear (1..n) whose engine speed at vx [m/s] (wheels
        rolling freely) is at least min_engine_speed_rpm; gear 1 below that."""
        wheel = abs(vx_mps) / wheel_radius_m  # rad/s
        for gear in range(len(self.gear_ratios), 0, -1):
            if wheel * self.total_ratio(gear) * 60.0 / (2.0 * math.pi) >= self.min_engine_speed_rpm:
                return gear
        return 1


@dataclass(frozen=True)
class BrakeParams:
    """Brake torque per wheel Tb = k p.
    Gains are per bar as in the config; pressures are Pa inside the program."""

    gain_front_nm_per_bar: float = field(default=25.0, metadata={"gt": 0, "unit": "Nm/bar", "doc": "per wheel"})
    gain_rear_nm_per_bar: float = field(default=12.0, metadata={"gt": 0, "unit": "Nm/bar", "doc": "per wheel"})

    def wheel_torque_nm(self, pressure_pa, front: bool):
        """Brake torque of one wheel [Nm] (magnitude) for its pressure [Pa]:
        Tb = k p, k in Nm/bar, p / 1e5 bar; negative pressures count as 0."""
        gain = self.gain_front_nm_per_bar if front else self.gain_rear_nm_per_bar
        return gain * np.maximum(np.asarray(pressure_pa, dtype=float), 0.0) / PA_PER_BAR

    def axle_torque_nm(self, pressure_left_pa, pressure_right_pa, front: bool):
        """Brake torque of an axle [Nm] (magnitude): the sum of its two wheels."""
        return self.wheel_torque_nm(pressure_left_pa, front) + self.wheel_torque_nm(pressure_right_pa, front)
