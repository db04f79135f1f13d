"""Linear tire model (seed 2.2.1, eq. 2.2).

    Fx = Cx(Fz) s,   Fy = -Cy(Fz) alpha

with stiffnesses proportional to load, Cx(Fz) = cx Fz, Cy(Fz) = cy Fz
(cx = Cx0 / Fz0 [-], cy = Cy0 / Fz0 [1/rad] from the stiffness at a nominal
load), so at the nominal load they are the configured stiffnesses. No
saturation and no friction dependence: only valid for small slip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import guvectorize, njit
from numpy.typing import ArrayLike

import monitor.numba_cache  # noqa: F401  (numba's on-disk cache made process-safe before anything compiles)
from monitor.tires.base import GUFUNC_LAYOUT, GUFUNC_SIGNATURES, StiffnessPerLoadTire


@njit(cache=True)
def linear_forces(s: float, alpha: float, fz: float, mu: float, p: np.ndarray) -> tuple[float, float]:
    """(Fx, Fy) [N] = (cx Fz s, -cy Fz alpha); p = (cx [-], cy [1/rad]); mu
    unused (but NaN, like a NaN load, gives NaN); Fz <= 0 gives 0."""
    if fz != fz or mu != mu:
        return math.nan, math.nan
    if not fz > 0.0:
        return 0.0, 0.0
    return p[0] * fz * s, -p[1] * fz * alpha


@guvectorize(GUFUNC_SIGNATURES, GUFUNC_LAYOUT, cache=True)
def linear_forces_gufunc(s, alpha, fz, mu, p, fx, fy):  # pragma: no cover - compiled
    """numpy gufunc running :func:`linear_forces` element-wise."""
    fx[0], fy[0] = linear_forces(s, alpha, fz, mu, p)


@dataclass(frozen=True, eq=False)
class LinearTire(StiffnessPerLoadTire):
    """Linear model with slip stiffness per load cx [-] and cornering stiffness
    per load cy [1/rad] (Cx = cx Fz [N], Cy = cy Fz [N/rad]);
    ``from_stiffness(Cx, Cy, Fz0)``."""

    name = "linear"

    kernel = staticmethod(linear_forces)
    gufunc = staticmethod(linear_forces_gufunc)

    def slip_for_fx(self, fx: ArrayLike, fz: ArrayLike, mu: ArrayLike, alpha: ArrayLike = 0.0) -> np.ndarray:
        """s = Fx / (cx Fz), limited to [-1, 1] (closed form); 0 where Fz <= 0,
        NaN where fx, Fz, mu or alpha is NaN (mu and alpha do not enter)."""
        fx, fz, mu, alpha = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (fx, fz, mu, alpha)))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = fx / (self.slip_stiffness_per_load * fz)
        s = np.clip(np.where(fz > 0, s, 0.0), -1.0, 1.0)
        return np.where(np.isnan(fx) | np.isnan(fz) | np.isnan(mu) | np.isnan(alpha), np.nan, s)
