"""Parameters of the simulator's two-track plant, in SI units.

The plant is deliberately *not* the monitor's model: it has four wheels with
their own spin dynamics, lateral and longitudinal load transfer, an open front
differential with the engine inertia behind it, actuator lags, rolling
resistance and drag, and its own tire parameter set (by default the monitor's
Magic Formula coefficients scaled by :class:`PlantTireScaling`, or a `.tir`
file). The geometric and mass data default to the same car.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from monitor.config.schema import field
from monitor.vehicle.params import BrakeParams, DrivelineParams, G, VehicleParams

__all__ = ["G", "PlantTireScaling", "PowertrainParams", "PlantParams"]


@dataclass(frozen=True)
class PlantTireScaling:
    """How the plant's per-wheel Magic Formula differs from the monitor's:
    multipliers on the peak friction (lambda_mu) and on the slip and cornering
    stiffnesses (lambda_Kx, lambda_Ky), plus a .tir file that, when given,
    replaces the scaled defaults entirely."""

    peak_friction_scale: float = field(default=0.97, metadata={"gt": 0, "max": 2, "unit": "-", "doc": "lambda_mu x and y"})
    slip_stiffness_scale: float = field(default=1.08, metadata={"gt": 0, "max": 3, "unit": "-", "doc": "lambda_Kx"})
    cornering_stiffness_scale: float = field(default=0.93, metadata={"gt": 0, "max": 3, "unit": "-", "doc": "lambda_Ky"})
    tir_file: str | None = field(default=None, metadata={"doc": "TNO/Adams .tir file for all four wheels; relative to the plant file"})


@dataclass(frozen=True)
class PowertrainParams:
    """Engine, automatic gearbox shift schedule and actuator lags of the plant."""

    engine_torque_max_nm: float = field(default=400.0, metadata={"gt": 0, "unit": "Nm"})
    idle_speed_rpm: float = field(default=750.0, metadata={"gt": 0, "unit": "rpm"})
    upshift_rpm: float = field(default=2200.0, metadata={"gt": 0, "unit": "rpm"})
    downshift_rpm: float = field(default=1100.0, metadata={"gt": 0, "unit": "rpm"})
    shift_hold_s: float = field(default=0.8, metadata={"min": 0, "unit": "s", "doc": "no new shift within this time"})
    drive_lag_s: float = field(default=0.06, metadata={"gt": 0, "unit": "s", "doc": "first-order lag of engine torque"})
    brake_lag_s: float = field(default=0.04, metadata={"gt": 0, "unit": "s", "doc": "first-order lag of brake torque"})

    def validate(self) -> None:
        if self.downshift_rpm * 1.3 > self.upshift_rpm:
            raise ValueError("upshift_rpm must exceed 1.3 x downshift_rpm (shift hysteresis)")


@dataclass(frozen=True)
class PlantParams:
    """Everything the two-track plant needs.

    Wheel order everywhere: fl, fr, rl, rr (index 0..3). Wheel positions in
    the body frame (ISO 8855): x = +lf front, -lr rear; y = +t/2 left, -t/2
    right.
    """

    vehicle: VehicleParams = field(default_factory=lambda: VehicleParams(drag_coefficient_area_m2=0.68, rolling_resistance=0.011))
    driveline: DrivelineParams = field(default_factory=DrivelineParams)
    brakes: BrakeParams = field(default_factory=BrakeParams)
    powertrain: PowertrainParams = field(default_factory=PowertrainParams)
    tires: PlantTireScaling = field(default_factory=PlantTireScaling)
    roll_stiffness_front_fraction: float = field(
        default=0.62, metadata={"gt": 0, "lt": 1, "unit": "-", "doc": "share of the lateral load transfer on the front axle"}
    )
    load_transfer_lag_s: float = field(
        default=0.025, metadata={"gt": 0, "unit": "s", "doc": "first-order lag of ax, ay used for load transfer (suspension)"}
    )
    ackermann_fraction: float = field(
        default=0.0, metadata={"min": 0, "max": 1, "unit": "-", "doc": "0 parallel steer, 1 full Ackermann"}
    )
    step_s: float = field(default=1e-3, metadata={"gt": 0, "max": 0.005, "unit": "s", "doc": "internal integration step"})
    standstill_speed_mps: float = field(
        default=0.5, metadata={"gt": 0, "unit": "m/s", "doc": "below this wheel speed slips are 0"}
    )

    def validate(self) -> None:
        if self.step_s > 0.2 * self.powertrain.brake_lag_s:
            raise ValueError("step_s must be at most 0.2 x powertrain.brake_lag_s")

    def with_vehicle(self, **changes) -> PlantParams:
        """A copy with some vehicle fields changed (e.g. mass_kg=2000)."""
        return replace(self, vehicle=replace(self.vehicle, **changes))

    # --- derived quantities -------------------------------------------------
    @property
    def wheelbase_m(self) -> float:
        return self.vehicle.wheelbase_m

    def static_wheel_loads_n(self) -> tuple[float, float, float, float]:
        """(Fz_fl, Fz_fr, Fz_rl, Fz_rr) at rest [N]."""
        f, r = self.vehicle.static_axle_loads_n()
        return f / 2, f / 2, r / 2, r / 2

    def brake_gains_nm_per_pa(self) -> tuple[float, float, float, float]:
        """Per-wheel brake gain Tb = k p [Nm/Pa] (bar only at the CAN edge)."""
        kf = self.brakes.gain_front_nm_per_bar / 1e5
        kr = self.brakes.gain_rear_nm_per_bar / 1e5
        return kf, kf, kr, kr
