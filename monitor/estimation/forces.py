"""Axle force estimators: vertical, longitudinal and lateral axle forces and
the tire utilization (04-monitor.md 4.1; seed 6.1.3, 6.1.5, fig. 2.18).

Forces are axle forces [N] in the axle's wheel frame (front: rotated by the
road-wheel angle delta), ISO 8855 signs: Fx > 0 propels, Fy > 0 pushes left.
"""

from __future__ import annotations

import math

from monitor.vehicle.params import G, VehicleParams

_NAN = math.nan


class AxleLoadEstimator:
    """Vertical axle loads with longitudinal load transfer (02-models.md 2.4):
    Fzf = m (g lr - h ax) / L, Fzr = m (g lf + h ax) / L [N], from the
    measured longitudinal acceleration ax [m/s^2]; each floored at zero."""

    __slots__ = ("m", "lf", "lr", "h", "L", "fzf_n", "fzr_n", "valid")

    def __init__(self, vehicle: VehicleParams):
        self.m = vehicle.mass_kg
        self.lf, self.lr, self.h = vehicle.lf_m, vehicle.lr_m, vehicle.cog_height_m
        self.L = vehicle.wheelbase_m
        self.fzf_n = self.fzr_n = _NAN
        self.valid = False

    def update(self, ax_mps2: float) -> None:
        k = self.m / self.L
        self.fzf_n = max(k * (G * self.lr - self.h * ax_mps2), 0.0)
        self.fzr_n = max(k * (G * self.lf + self.h * ax_mps2), 0.0)
        self.valid = ax_mps2 == ax_mps2
        if not self.valid:
            self.fzf_n = self.fzr_n = _NAN


class LongitudinalForceEstimator:
    """Longitudinal axle forces from the wheel spin equations (02-models.md
    2.4, seed 6.1.3): J w' = T - Re Fx, so

        Fxf = (Tp - Tb_f - J_wf w_f') / Re,   Fxr = (-Tb_r - J_wr w_r') / Re,

    with the propulsion torque Tp already net of the driveline inertia it
    reflects (see PropulsionTorqueEstimator), J_w = 2 x wheel spin inertia per
    axle, and w' the filtered wheel accelerations [rad/s^2] (never a raw
    finite difference)."""

    __slots__ = ("re", "j_axle", "fxf_n", "fxr_n", "valid")

    def __init__(self, vehicle: VehicleParams):
        self.re = vehicle.wheel_radius_m
        self.j_axle = 2.0 * vehicle.wheel_inertia_kgm2
        self.fxf_n = self.fxr_n = _NAN
        self.valid = False

    def update(
        self,
        propulsion_nm: float,
        brake_front_nm: float,
        brake_rear_nm: float,
        front_wheel_accel_radps2: float,
        rear_wheel_accel_radps2: float,
    ) -> None:
        self.fxf_n = (propulsion_nm - brake_front_nm - self.j_axle * front_wheel_accel_radps2) / self.re
        self.fxr_n = (-brake_rear_nm - self.j_axle * rear_wheel_accel_radps2) / self.re
        self.valid = math.isfinite(self.fxf_n) and math.isfinite(self.fxr_n)
        if not self.valid:
            self.fxf_n = self.fxr_n = _NAN


class LateralForceEstimator:
    """Lateral axle forces from the planar force and yaw balances (04 section
    4.1, seed fig. 2.18):

        m ay   = Fyf cos(delta) + Fxf sin(delta) + Fyr
        Iz r'  = lf (Fyf cos(delta) + Fxf sin(delta)) - lr Fyr

    solved in closed form with A = Fyf cos(delta) + Fxf sin(delta):
    A = (m ay lr + Iz r') / L, Fyr = (m ay lf - Iz r') / L,
    Fyf = (A - Fxf sin(delta)) / cos(delta). ay [m/s^2] and r' [rad/s^2]
    should be filtered alike (same group delay)."""

    __slots__ = ("m", "iz", "lf", "lr", "L", "fyf_n", "fyr_n", "valid")

    def __init__(self, vehicle: VehicleParams):
        self.m, self.iz = vehicle.mass_kg, vehicle.yaw_inertia_kgm2
        self.lf, self.lr, self.L = vehicle.lf_m, vehicle.lr_m, vehicle.wheelbase_m
        self.fyf_n = self.fyr_n = _NAN
        self.valid = False

    def update(self, ay_mps2: float, yaw_accel_radps2: float, delta_rad: float, fxf_n: float) -> None:
        may = self.m * ay_mps2
        izr = self.iz * yaw_accel_radps2
        a = (may * self.lr + izr) / self.L
        self.fyr_n = (may * self.lf - izr) / self.L
        # Fxf unknown makes the sin(delta) term unknown; at delta = 0 it drops out.
        fx_term = fxf_n * math.sin(delta_rad) if delta_rad != 0.0 else 0.0
        self.fyf_n = (a - fx_term) / math.cos(delta_rad)
        self.valid = math.isfinite(self.fyf_n) and math.isfinite(self.fyr_n)
        if not self.valid:
            self.fyf_n = self.fyr_n = _NAN


def utilization(fx_n: float, fy_n: float, fz_n: float, mu: float) -> float:
    """Tire utilization eta = sqrt(Fx^2 + Fy^2) / (mu Fz) [-] (seed 6.1.5);
    NaN for an unloaded axle or unknown inputs."""
    cap = mu * fz_n
    if not cap > 0.0:
        return _NAN
    return math.hypot(fx_n, fy_n) / cap


class UtilizationEstimator:
    """Per-axle utilization from the estimated forces and the friction used."""

    __slots__ = ("front", "rear", "valid")

    def __init__(self) -> None:
        self.front = self.rear = _NAN
        self.valid = False

    def update(self, fxf: float, fyf: float, fzf: float, fxr: float, fyr: float, fzr: float, mu: float) -> None:
        self.front = utilization(fxf, fyf, fzf, mu)
        self.rear = utilization(fxr, fyr, fzr, mu)
        self.valid = math.isfinite(self.front) and math.isfinite(self.rear)
