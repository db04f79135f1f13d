"""The interface every tire model implements.

Sign conventions (ISO 8855): slip ratio s in [-1, 1]
(seed eq. 2.1; -1 is a locked wheel, positive is traction), slip angle alpha
[rad], lateral force opposes slip angle (Fy = -C alpha in the linear range).
All methods are vectorized over numpy arrays of any broadcastable shape; no
Python loops over samples. Forces are axle (or wheel) forces in N for the
load Fz [N] and road friction mu [-] given.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

#: below this wheel-centre speed [m/s] slips are defined as 0 (standstill)
STANDSTILL_SPEED_MPS = 0.5

#: numba signature and layout of every tire kernel's gufunc,
#: ``gufunc(s, alpha, fz, mu, p) -> (fx, fy)`` (see KernelTireModel)
GUFUNC_SIGNATURES = ["void(float64, float64, float64, float64, float64[:], float64[:], float64[:])"]
GUFUNC_LAYOUT = "(),(),(),(),(n)->(),()"


class TireModel(ABC):
    """Combined-slip tire model: ``forces(s, alpha, Fz, mu) -> (Fx, Fy)``."""

    name: str = "tire"

    @abstractmethod
    def forces(self, s: ArrayLike, alpha: ArrayLike, fz: ArrayLike, mu: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Longitudinal and lateral force [N] for slip ratio s [-], slip angle
        alpha [rad], vertical load fz [N] and road friction mu [-]."""

    def fx_pure(self, s: ArrayLike, fz: ArrayLike, mu: ArrayLike) -> np.ndarray:
        """Pure longitudinal force Fx(s) at alpha = 0 [N]."""
        return self.forces(s, 0.0, fz, mu)[0]

    def fy_pure(self, alpha: ArrayLike, fz: ArrayLike, mu: ArrayLike) -> np.ndarray:
        """Pure lateral force Fy(alpha) at s = 0 [N]."""
        return self.forces(0.0, alpha, fz, mu)[1]

    @abstractmethod
    def slip_for_fx(self, fx: ArrayLike, fz: ArrayLike, mu: ArrayLike, alpha: ArrayLike = 0.0) -> np.ndarray:
        """Inverse: the slip ratio s [-] on the stable (pre-peak) branch that
        gives longitudinal force fx [N]; fx beyond the peak returns the slip at
        the peak (sign kept). NaN where any input is NaN; 0 where the tire
        carries no force (fz <= 0, or mu <= 0 for the saturating models)."""

    def slip_stiffness(self, fz: ArrayLike, mu: ArrayLike = 1.0) -> np.ndarray:
        """dFx/ds at s = 0, alpha = 0 [N] (central difference, h = 1e-6)."""
        h = 1e-6
        return (self.fx_pure(h, fz, mu) - self.fx_pure(-h, fz, mu)) / (2 * h)

    def cornering_stiffness(self, fz: ArrayLike, mu: ArrayLike = 1.0) -> np.ndarray:
        """-dFy/dalpha at alpha = 0, s = 0 [N/rad] (positive number; central
        difference, h = 1e-6 rad)."""
        h = 1e-6
        return -(self.fy_pure(h, fz, mu) - self.fy_pure(-h, fz, mu)) / (2 * h)


class KernelTireModel(TireModel):
    """A tire model whose physics is one numba-compiled scalar kernel
    ``kernel(s, alpha, fz, mu, p) -> (fx, fy)`` with a float64 parameter
    vector ``p = kernel_params()``. Compiled code (e.g. a vehicle integrator
    under ``numba.njit``) may call ``kernel`` directly; :meth:`forces` runs the
    same kernel through a numpy gufunc (``gufunc(s, alpha, fz, mu, p)``), so
    array and compiled paths share one source of truth."""

    #: scalar njit kernel (s, alpha, fz, mu, p) -> (fx, fy), set by subclasses
    kernel: Callable
    #: numba gufunc "(),(),(),(),(n)->(),()" running ``kernel``, set by subclasses
    gufunc: Callable

    @abstractmethod
    def kernel_params(self) -> np.ndarray:
        """The float64 parameter vector the kernel takes (read-only copy)."""

    def forces(self, s: ArrayLike, alpha: ArrayLike, fz: ArrayLike, mu: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        fx, fy = type(self).gufunc(
            np.asarray(s, dtype=float),
            np.asarray(alpha, dtype=float),
            np.asarray(fz, dtype=float),
            np.asarray(mu, dtype=float),
            self._params,
        )
        return np.asarray(fx), np.asarray(fy)

    @property
    def _params(self) -> np.ndarray:
        p = self.__dict__.get("_params_cache")
        if p is None:
            p = np.ascontiguousarray(self.kernel_params(), dtype=np.float64)
            p.setflags(write=False)
            self.__dict__["_params_cache"] = p
        return p

    def slip_for_fx(self, fx: ArrayLike, fz: ArrayLike, mu: ArrayLike, alpha: ArrayLike = 0.0) -> np.ndarray:
        from monitor.tires.inverse import slip_for_fx

        return slip_for_fx(self, fx, fz, mu, alpha)


@dataclass(frozen=True, eq=False)
class StiffnessPerLoadTire(KernelTireModel):
    """A kernel model parameterized by its slip stiffness per load cx [-] and
    cornering stiffness per load cy [1/rad] (Cx = cx Fz [N], Cy = cy Fz
    [N/rad]): the linear, brush and Dugoff models. Kernel parameters
    p = (cx, cy, *extra_kernel_params())."""

    slip_stiffness_per_load: float
    cornering_stiffness_per_load: float

    @classmethod
    def from_stiffness(cls, slip_stiffness_n: float, cornering_stiffness_npr: float, nominal_load_n: float,
                       *extra: float, **named: float):
        """From Cx [N] and Cy [N/rad] at the nominal load Fz0 [N]; the
        subclass's own fields follow (in order or by name)."""
        return cls(slip_stiffness_n / nominal_load_n, cornering_stiffness_npr / nominal_load_n, *extra, **named)

    def extra_kernel_params(self) -> tuple[float, ...]:
        """Kernel parameters after (cx, cy); none by default."""
        return ()

    def kernel_params(self) -> np.ndarray:
        return np.array([self.slip_stiffness_per_load, self.cornering_stiffness_per_load, *self.extra_kernel_params()],
                        dtype=np.float64)
