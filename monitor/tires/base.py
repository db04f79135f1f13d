"""The interface every tire model implements (design 02-models.md 2.2).

Sign conventions (ISO 8855, 02-models.md 2.1): slip ratio s in [-1, 1]
(seed eq. 2.1; -1 is a locked wheel, positive is traction), slip angle alpha
[rad], lateral force opposes slip angle (Fy = -C alpha in the linear range).
All methods are vectorized over numpy arrays of any broadcastable shape; no
Python loops over samples. Forces are axle (or wheel) forces in N for the
load Fz [N] and road friction mu [-] given.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike

#: below this wheel-centre speed [m/s] slips are defined as 0 (standstill)
STANDSTILL_SPEED_MPS = 0.5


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
        the peak (sign kept)."""
