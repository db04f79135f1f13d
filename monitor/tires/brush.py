"""Brush tire model, parabolic pressure, combined slip (seed 2.2.2, eqs. 2.3-2.11).

Slips on the wheel speed (seed 2.6-2.8), from the slip ratio s of eq. 2.1
with q = w Re / v (:func:`monitor.tires.slip.speed_ratio`)::

    sigma_x = (w Re - v) / (w Re) = (q - 1) / q     (= s in traction)
    sigma_y = v tan(alpha) / (w Re) = tan(alpha) / q

With cp = Cy / (2 a^2) (2.3) and theta = 2 cp a^2 / (3 mu Fz) = Cy / (3 mu Fz)
(2.4), the total force is (2.9, lambda = theta sigma)::

    F = mu Fz (3 lambda - 3 lambda^2 + lambda^3)  for lambda < 1,  mu Fz otherwise.

Isotropic bristles (Cx = Cy, the seed's case): Fx = F sigma_x / sigma,
Fy = -F sigma_y / sigma.

The configured Cx and Cy differ, so the model uses the anisotropic brush
(theta_x = Cx / (3 mu Fz), theta_y = Cy / (3 mu Fz),
lambda = |(theta_x sigma_x, theta_y sigma_y)|), which is exactly eqs. 2.3-2.11
when Cx = Cy and in pure slip: the adhesion part of the patch carries
(Cx sigma_x, Cy sigma_y) (1 - lambda)^2 along the bristle deflection, the
sliding part mu Fz lambda^2 (3 - 2 lambda) along the sliding direction
sigma / |sigma|; their sum has magnitude <= mu Fz and equals 2.9 in pure slip.
A locked wheel (q = 0) slides fully: F = mu Fz along (s, tan alpha), i.e.
Fx = -mu Fz cos(alpha), Fy = -mu Fz sin(alpha). Stiffnesses are proportional
to load (C = c Fz), so theta does not depend on Fz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import guvectorize, njit

from monitor.numba_cache import drop_stale_cache
from monitor.tires import slip
from monitor.tires.base import GUFUNC_LAYOUT, GUFUNC_SIGNATURES, StiffnessPerLoadTire
from monitor.tires.slip import clip_slip, clip_slip_angle

drop_stale_cache(__file__, [slip])  # the kernel compiles slip.clip_slip in


@njit(cache=True)
def brush_forces(s: float, alpha: float, fz: float, mu: float, p: np.ndarray) -> tuple[float, float]:
    """(Fx, Fy) [N] of the combined-slip brush model (module doc) for slip ratio
    s [-], slip angle alpha [rad], load fz [N], friction mu [-];
    p = (cx [-], cy [1/rad]) stiffness per unit load. NaN fz or mu gives NaN;
    fz <= 0 or mu <= 0 gives 0."""
    if fz != fz or mu != mu:
        return math.nan, math.nan
    if not (fz > 0.0 and mu > 0.0):
        return 0.0, 0.0
    s = clip_slip(s)
    ta = math.tan(clip_slip_angle(alpha))
    # slips scaled by q = w Re / v: n = q * sigma, finite at lock
    if s >= 0.0:
        q = 1.0 / max(1.0 - s, 1e-12)
        nx = s * q  # q - 1
    else:
        q = 1.0 + s
        nx = s
    ny = ta
    n = math.sqrt(nx * nx + ny * ny)
    if n == 0.0:
        return 0.0, 0.0
    mufz = mu * fz
    theta_x = p[0] / (3.0 * mu)
    theta_y = p[1] / (3.0 * mu)
    # lambda = |theta sigma| = |theta n| / q ; full sliding when q <= |theta n|
    tn = math.sqrt((theta_x * nx) ** 2 + (theta_y * ny) ** 2)
    if q <= tn:
        return mufz * nx / n, -mufz * ny / n
    lam = tn / q
    sx = nx / q
    sy = ny / q
    adh = (1.0 - lam) ** 2
    slide = mufz * lam * lam * (3.0 - 2.0 * lam) / (n / q)
    fx = p[0] * fz * sx * adh + slide * sx
    fy = p[1] * fz * sy * adh + slide * sy
    return fx, -fy


@guvectorize(GUFUNC_SIGNATURES, GUFUNC_LAYOUT, cache=True)
def brush_forces_gufunc(s, alpha, fz, mu, p, fx, fy):  # pragma: no cover - compiled
    """numpy gufunc running :func:`brush_forces` element-wise."""
    fx[0], fy[0] = brush_forces(s, alpha, fz, mu, p)


@dataclass(frozen=True, eq=False)
class BrushTire(StiffnessPerLoadTire):
    """Brush model (module doc) with slip stiffness per load cx [-] and
    cornering stiffness per load cy [1/rad]; ``from_stiffness(Cx, Cy, Fz0)``."""

    name = "brush"

    kernel = staticmethod(brush_forces)
    gufunc = staticmethod(brush_forces_gufunc)
