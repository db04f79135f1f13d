"""2-DoF bicycle model, states (vy, r) at constant speed vx, vectorized over N states:

    m (vy' + vx r) = Fyf cos(delta) + Fxf sin(delta) + Fyr
    Iz r'          = lf (Fyf cos(delta) + Fxf sin(delta)) - lr Fyr

alpha_f = atan((vy + lf r) / vx) - delta, alpha_r = atan((vy - lr r) / vx). The
axle longitudinal forces Fxf, Fxr [N] are inputs (the excitation, e.g.
:func:`monitor.vehicle.excitation.excitation_axle_forces`); the lateral forces
come from an :class:`~monitor.vehicle.axle_lateral.AxleLateral` per axle under
that Fx. Side-slip beta = atan(vy / vx).

Axle loads: static, or (``load_transfer=True``) with the longitudinal load
transfer of the net force, ax = (Fxf + Fxr) / m, as in the 5-DoF model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from monitor.vehicle.axle_lateral import AxleLateral, LinearAxle
from monitor.vehicle.equations import axle_loads
from monitor.vehicle.params import G, VehicleParams

VY2, R2 = 0, 1


@dataclass(frozen=True)
class TwoDofInputs:
    """Inputs, each a scalar or broadcastable to N: speed vx [m/s] (> 0),
    road-wheel angle delta [rad], axle longitudinal forces [N], friction mu [-]."""

    vx: ArrayLike
    delta_rad: ArrayLike = 0.0
    fx_front_n: ArrayLike = 0.0
    fx_rear_n: ArrayLike = 0.0
    mu: ArrayLike = 1.0

    def arrays(self, n: int) -> tuple[np.ndarray, ...]:
        """(vx, delta, Fxf, Fxr, mu) as float arrays of shape (n,)."""
        out = []
        for name in ("vx", "delta_rad", "fx_front_n", "fx_rear_n", "mu"):
            a = np.asarray(getattr(self, name), dtype=float)
            try:
                out.append(np.broadcast_to(a.reshape(-1) if a.ndim > 1 else a, (n,)))
            except ValueError:
                raise ValueError(f"input {name} of shape {a.shape} does not broadcast to {n} states") from None
        return tuple(out)


@dataclass(frozen=True)
class TwoDofModel:
    """The 2-DoF bicycle model with one lateral axle model per axle."""

    vehicle: VehicleParams
    front: AxleLateral
    rear: AxleLateral
    load_transfer: bool = True

    @classmethod
    def linear(cls, vehicle: VehicleParams) -> TwoDofModel:
        """Linear tires with the vehicle's axle cornering stiffnesses, no
        load transfer: the textbook linear bicycle model."""
        return cls(vehicle, LinearAxle(vehicle.cornering_stiffness_front_npr),
                   LinearAxle(vehicle.cornering_stiffness_rear_npr), load_transfer=False)

    def loads(self, fx_front: ArrayLike, fx_rear: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(Fzf, Fzr) [N] for the axle forces (module doc)."""
        v = self.vehicle
        fxf, fxr = np.broadcast_arrays(np.asarray(fx_front, dtype=float), np.asarray(fx_rear, dtype=float))
        ax = (fxf + fxr) / v.mass_kg if self.load_transfer else np.zeros_like(fxf)
        fz0f, fz0r = v.static_axle_loads_n()
        return axle_loads(ax, v.mass_kg, v.lf_m, v.lr_m, v.cog_height_m, G, 0.05 * fz0f, 0.05 * fz0r)

    def slip_angles(self, vy: ArrayLike, r: ArrayLike, vx: ArrayLike, delta: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(alpha_f, alpha_r) [rad]."""
        v = self.vehicle
        vy, r, vx, delta = (np.asarray(a, dtype=float) for a in (vy, r, vx, delta))
        return np.arctan((vy + v.lf_m * r) / vx) - delta, np.arctan((vy - v.lr_m * r) / vx)

    def axle_forces(self, x: ArrayLike, inputs: TwoDofInputs) -> dict[str, np.ndarray]:
        """Slip angles [rad], loads [N] and lateral forces [N] at states x (N, 2)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        vx, delta, fxf, fxr, mu = inputs.arrays(x.shape[0])
        a_f, a_r = self.slip_angles(x[:, VY2], x[:, R2], vx, delta)
        fz_f, fz_r = self.loads(fxf, fxr)
        return {"alpha_f": a_f, "alpha_r": a_r, "fz_f": fz_f, "fz_r": fz_r,
                "fy_f": self.front.fy(a_f, fxf, fz_f, mu), "fy_r": self.rear.fy(a_r, fxr, fz_r, mu),
                "fx_f": fxf, "fx_r": fxr}

    def derivatives(self, x: ArrayLike, inputs: TwoDofInputs) -> np.ndarray:
        """(vy', r') (N, 2) [m/s^2, rad/s^2] (module doc)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        v = self.vehicle
        vx, delta, fxf, _, _ = inputs.arrays(x.shape[0])
        f = self.axle_forces(x, inputs)
        fy_body_f = f["fy_f"] * np.cos(delta) + fxf * np.sin(delta)
        dvy = (fy_body_f + f["fy_r"]) / v.mass_kg - vx * x[:, R2]
        dr = (v.lf_m * fy_body_f - v.lr_m * f["fy_r"]) / v.yaw_inertia_kgm2
        return np.stack([dvy, dr], axis=1)

    def state_matrix(self, x: ArrayLike, inputs: TwoDofInputs, step: float = 1e-6) -> np.ndarray:
        """Jacobian d(vy', r')/d(vy, r) (N, 2, 2) by central differences."""
        from monitor.analysis.linearize import jacobian_fd

        return jacobian_fd(lambda z: self.derivatives(z, inputs), x, step)

    @staticmethod
    def beta(x: ArrayLike, vx: ArrayLike) -> np.ndarray:
        """Side-slip beta = atan(vy / vx) [rad]."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        return np.arctan2(x[:, VY2], np.asarray(vx, dtype=float))
