"""Slip quantities (seed eq. 2.1).

The tire models take the slip ratio ``s`` of seed eq. 2.1 (traction
``s = (w Re - v) / (w Re)`` in 0..1, braking ``s = (w Re - v) / v`` in
-1..0, locked wheel ``s = -1``) and the slip angle ``alpha`` [rad] (ISO 8855,
``alpha = atan(v_y / v_x)`` of the wheel centre in wheel axes, lateral force
opposing it). Because ``s`` carries the regime in its sign, every other slip a
model needs follows from it alone:

* ``q = w Re / v``: ``1 + s`` when braking, ``1 / (1 - s)`` in traction;
* practical (SAE / Pacejka) slip ``kappa = (w Re - v) / v``: ``s`` when braking,
  ``s / (1 - s)`` in traction.

The scalar helpers are numba-compiled so tire kernels (and compiled vehicle
integrators) can call them; :func:`slip_ratio` and :func:`slip_angle` are the
vectorized numpy forms for measured or simulated wheel speeds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

import monitor.numba_cache  # noqa: F401  (numba's on-disk cache made process-safe before anything compiles)
from monitor.tires.base import STANDSTILL_SPEED_MPS

#: floor for 1 - |s| and similar denominators, so s = +-1 stays finite
SLIP_EPS = 1e-9


@njit(cache=True)
def clip_slip(s: float) -> float:
    """Slip ratio limited to its physical range [-1, 1] (NaN stays NaN)."""
    if s > 1.0:
        return 1.0
    if s < -1.0:
        return -1.0
    return s


@njit(cache=True)
def clip_slip_angle(alpha: float) -> float:
    """Slip angle limited to [-pi/2, pi/2] [rad] (NaN stays NaN): beyond
    90 deg the wheel rolls backwards, which the models do not describe."""
    half_pi = 0.5 * math.pi
    if alpha > half_pi:
        return half_pi
    if alpha < -half_pi:
        return -half_pi
    return alpha


@njit(cache=True)
def speed_ratio(s: float) -> float:
    """q = w Re / v [-] for slip ratio s of seed eq. 2.1 (0 at lock, large
    but finite at s = 1)."""
    s = clip_slip(s)
    if s <= 0.0:
        return 1.0 + s
    return 1.0 / max(1.0 - s, SLIP_EPS)


@njit(cache=True)
def practical_slip(s: float) -> float:
    """Practical slip kappa = (w Re - v) / v [-] (Pacejka's kappa) for the slip
    ratio s of seed eq. 2.1: s when braking, s / (1 - s) in traction."""
    s = clip_slip(s)
    if s <= 0.0:
        return s
    return s / max(1.0 - s, SLIP_EPS)


def slip_ratio(omega_re: ArrayLike, v_wheel: ArrayLike, standstill_mps: float = STANDSTILL_SPEED_MPS) -> np.ndarray:
    """Slip ratio s [-] of seed eq. 2.1 from the wheel's circumferential speed
    ``omega_re`` = w Re [m/s] and the wheel-centre speed along the wheel plane
    ``v_wheel`` [m/s]. Below ``standstill_mps`` (both speeds) s is defined 0."""
    wr = np.asarray(omega_re, dtype=float)
    v = np.asarray(v_wheel, dtype=float)
    traction = np.abs(wr) > np.abs(v)
    denom = np.where(traction, np.abs(wr), np.abs(v))
    moving = np.maximum(np.abs(wr), np.abs(v)) >= standstill_mps
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(moving & (denom > 0), (wr - v) / np.where(denom > 0, denom, 1.0), 0.0)
    return np.clip(s, -1.0, 1.0)


def slip_angle(v_lateral: ArrayLike, v_longitudinal: ArrayLike, standstill_mps: float = STANDSTILL_SPEED_MPS) -> np.ndarray:
    """Slip angle alpha = atan(v_y / v_x) [rad] of the wheel centre in wheel
    axes (ISO 8855); defined 0 when the speed is below ``standstill_mps``."""
    vy = np.asarray(v_lateral, dtype=float)
    vx = np.asarray(v_longitudinal, dtype=float)
    moving = np.hypot(vx, vy) >= standstill_mps
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.arctan(vy / np.abs(vx))
    a = np.where(np.abs(vx) > 0, a, np.sign(vy) * np.pi / 2)
    return np.where(moving, a, 0.0)
