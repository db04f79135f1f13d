"""Driveline and brakes as inputs of the bicycle models (seed 2.3.2.1, fig.
2.14): front-wheel drive, engine torque through the gearbox and final drive
with efficiency, the engine inertia reflected to the front axle, brake torque
from pressure.

    Tp = Te i_gear i_final eta                  (front propulsion torque)
    Jf = 2 J_wheel + (i_gear i_final)^2 J_engine (front-axle spin inertia)
    Tb = k p                                    (per wheel; k in Nm/bar, p in Pa / 1e5)
    Tf = Tp - Tb_fl - Tb_fr,  Tr = -(Tb_rl + Tb_rr)   (net axle torques of the 5-DoF model)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from monitor.vehicle.params import BrakeParams, DrivelineParams, VehicleParams


def front_axle_inertia_kgm2(vehicle: VehicleParams, driveline: DrivelineParams, gear: int | None) -> float:
    """Front-axle spin inertia [kg m^2]: two wheels plus the engine inertia
    reflected through gear ``gear`` (None = clutch open / neutral: wheels only)."""
    wheels = 2.0 * vehicle.wheel_inertia_kgm2
    if gear is None:
        return wheels
    return wheels + driveline.reflected_inertia_kgm2(gear)


def front_axle_inertia_for_speed(vehicle: VehicleParams, driveline: DrivelineParams, vx_mps: float) -> tuple[int, float]:
    """(gear, front-axle inertia [kg m^2]) for a steady speed vx [m/s] with
    the gear chosen by :meth:`DrivelineParams.gear_for_speed`."""
    gear = driveline.gear_for_speed(vx_mps, vehicle.wheel_radius_m)
    return gear, front_axle_inertia_kgm2(vehicle, driveline, gear)


def propulsion_torque_nm(engine_torque_nm: ArrayLike, gear: int, driveline: DrivelineParams) -> np.ndarray:
    """Front-axle propulsion torque Tp = Te i_gear i_final eta [Nm]."""
    return np.asarray(engine_torque_nm, dtype=float) * driveline.total_ratio(gear) * driveline.efficiency


def engine_speed_rpm(front_axle_speed_radps: ArrayLike, gear: int, driveline: DrivelineParams) -> np.ndarray:
    """Engine speed [rpm] for the front-axle spin rate [rad/s] (clutch closed)."""
    return np.asarray(front_axle_speed_radps, dtype=float) * driveline.total_ratio(gear) * 60.0 / (2.0 * math.pi)


def net_axle_torques(engine_torque_nm: ArrayLike, gear: int, brake_pressures_pa: ArrayLike,
                     driveline: DrivelineParams, brakes: BrakeParams) -> tuple[np.ndarray, np.ndarray]:
    """(Tf, Tr) [Nm] for the 5-DoF model from the engine torque [Nm] in gear
    and the four brake pressures [Pa] (last axis: fl, fr, rl, rr)."""
    p = np.asarray(brake_pressures_pa, dtype=float)
    if p.shape[-1] != 4:
        raise ValueError(f"brake_pressures_pa needs 4 wheels (fl, fr, rl, rr) on its last axis, got shape {p.shape}")
    tb_f = brakes.axle_torque_nm(p[..., 0], p[..., 1], front=True)
    tb_r = brakes.axle_torque_nm(p[..., 2], p[..., 3], front=False)
    return propulsion_torque_nm(engine_torque_nm, gear, driveline) - tb_f, -tb_r
