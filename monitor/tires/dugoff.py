"""Dugoff and modified Dugoff tire models (seed 2.2.3-2.2.4, eqs. 2.12-2.23; 4).

Dugoff, uniform pressure (2.12-2.17), slip ratio s of eq. 2.1, with the
denominator 1 - |s| floored at 1e-9 so a locked or spinning wheel gives the
finite limit (force mu Fz along (Cx s, Cy tan(alpha)))::

    s_bar = Cx s / (mu Fz (1 - |s|))         a_bar = Cy tan(alpha) / (mu Fz (1 - |s|))
    s_r = |(s_bar, a_bar)|                   Fr / (mu Fz) = s_r (s_r < 0.5), 1 - 1 / (4 s_r) otherwise
    Fx = (s_bar / s_r) Fr                    Fy = -(a_bar / s_r) Fr   (Fy opposes alpha)

Modified Dugoff (2.18-2.21): friction falls linearly with slip::

    mu_x = mu (mu_x_max - (mu_x_max - mu_x_min) |s|)
    mu_y = mu (mu_y_max - (mu_y_max - mu_y_min) s_alpha)
    s_alpha = min(1, |v sin(alpha)| / max(v cos(alpha), w Re)) = min(1, |sin alpha| / max(cos alpha, q))

(q = w Re / v from s), then Dugoff with mu_x in s_bar and Fx, mu_y in a_bar
and Fy: Fx = mu_x Fz (s_bar / s_r) f(s_r), Fy = -mu_y Fz (a_bar / s_r) f(s_r).
Table 2.1 (road mu = 1) gives the four coefficients; the road mu scales all
four. Forces stay inside the ellipse with semi-axes mu mu_x_max Fz,
mu mu_y_max Fz. Stiffnesses proportional to load (C = c Fz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import guvectorize, njit

from monitor.numba_cache import drop_stale_cache
from monitor.tires import slip
from monitor.tires.base import GUFUNC_LAYOUT, GUFUNC_SIGNATURES, StiffnessPerLoadTire
from monitor.tires.slip import clip_slip, clip_slip_angle, speed_ratio

drop_stale_cache(__file__, [slip])  # the kernels compile slip's helpers in

#: floor of 1 - |s| (seed 2.12, 2.13 at a locked or spinning wheel)
DENOMINATOR_EPS = 1e-9


@njit(cache=True)
def _dugoff_core(s: float, ta: float, cx_fz: float, cy_fz: float, mux_fz: float, muy_fz: float) -> tuple[float, float]:
    """Eqs. 2.12-2.17 with separate friction forces mu_x Fz, mu_y Fz [N] and
    stiffnesses Cx [N], Cy [N/rad]; ta = tan(alpha)."""
    den = max(1.0 - abs(s), DENOMINATOR_EPS)
    s_bar = cx_fz * s / (mux_fz * den)
    a_bar = cy_fz * ta / (muy_fz * den)
    s_r = math.sqrt(s_bar * s_bar + a_bar * a_bar)
    if s_r == 0.0:
        return 0.0, 0.0
    f = s_r if s_r < 0.5 else 1.0 - 0.25 / s_r
    return mux_fz * f * s_bar / s_r, -muy_fz * f * a_bar / s_r


@njit(cache=True)
def dugoff_forces(s: float, alpha: float, fz: float, mu: float, p: np.ndarray) -> tuple[float, float]:
    """(Fx, Fy) [N] of the Dugoff model (2.12-2.17); p = (cx [-], cy [1/rad])
    stiffness per unit load. NaN fz or mu gives NaN; fz <= 0 or mu <= 0 gives 0."""
    if fz != fz or mu != mu:
        return math.nan, math.nan
    if not (fz > 0.0 and mu > 0.0):
        return 0.0, 0.0
    s = clip_slip(s)
    return _dugoff_core(s, math.tan(clip_slip_angle(alpha)), p[0] * fz, p[1] * fz, mu * fz, mu * fz)


@njit(cache=True)
def modified_dugoff_forces(s: float, alpha: float, fz: float, mu: float, p: np.ndarray) -> tuple[float, float]:
    """(Fx, Fy) [N] of the modified Dugoff model (2.18-2.21 with 2.12-2.17);
    p = (cx [-], cy [1/rad], mu_x_max, mu_x_min, mu_y_max, mu_y_min) at road mu 1.
    NaN fz or mu gives NaN; fz <= 0 or mu <= 0 gives 0."""
    if fz != fz or mu != mu:
        return math.nan, math.nan
    if not (fz > 0.0 and mu > 0.0):
        return 0.0, 0.0
    s = clip_slip(s)
    a = clip_slip_angle(alpha)
    s_s = abs(s)
    q = speed_ratio(s)
    s_a = min(1.0, abs(math.sin(a)) / max(math.cos(a), q))
    mu_x = mu * (p[2] - (p[2] - p[3]) * s_s)
    mu_y = mu * (p[4] - (p[4] - p[5]) * s_a)
    tiny = 1e-12 * mu
    return _dugoff_core(s, math.tan(a), p[0] * fz, p[1] * fz, max(mu_x, tiny) * fz, max(mu_y, tiny) * fz)


@guvectorize(GUFUNC_SIGNATURES, GUFUNC_LAYOUT, cache=True)
def dugoff_forces_gufunc(s, alpha, fz, mu, p, fx, fy):  # pragma: no cover - compiled
    """numpy gufunc running :func:`dugoff_forces` element-wise."""
    fx[0], fy[0] = dugoff_forces(s, alpha, fz, mu, p)


@guvectorize(GUFUNC_SIGNATURES, GUFUNC_LAYOUT, cache=True)
def modified_dugoff_forces_gufunc(s, alpha, fz, mu, p, fx, fy):  # pragma: no cover - compiled
    """numpy gufunc running :func:`modified_dugoff_forces` element-wise."""
    fx[0], fy[0] = modified_dugoff_forces(s, alpha, fz, mu, p)


@dataclass(frozen=True, eq=False)
class DugoffTire(StiffnessPerLoadTire):
    """Dugoff model (module doc) with stiffness per unit load cx [-], cy
    [1/rad]; ``from_stiffness(Cx, Cy, Fz0)``."""

    name = "dugoff"

    kernel = staticmethod(dugoff_forces)
    gufunc = staticmethod(dugoff_forces_gufunc)


@dataclass(frozen=True, eq=False)
class ModifiedDugoffTire(StiffnessPerLoadTire):
    """Modified Dugoff model (module doc): stiffness per unit load cx [-],
    cy [1/rad] and the friction coefficients of seed Table 2.1 at road mu = 1;
    ``from_stiffness(Cx, Cy, Fz0[, mu_x_max, mu_x_min, mu_y_max, mu_y_min])``."""

    mu_x_max: float = 1.215
    mu_x_min: float = 0.8
    mu_y_max: float = 1.265
    mu_y_min: float = 0.13
    name = "modified_dugoff"

    kernel = staticmethod(modified_dugoff_forces)
    gufunc = staticmethod(modified_dugoff_forces_gufunc)

    def __post_init__(self) -> None:
        if not (self.mu_x_max > 0 and self.mu_y_max > 0 and self.mu_x_min >= 0 and self.mu_y_min >= 0):
            raise ValueError("modified Dugoff friction coefficients must be >= 0 (maxima > 0)")

    def extra_kernel_params(self) -> tuple[float, ...]:
        return self.mu_x_max, self.mu_x_min, self.mu_y_max, self.mu_y_min
