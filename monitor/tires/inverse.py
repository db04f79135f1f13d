"""Inverse of the longitudinal characteristic: slip ratio for a given Fx.

Used by the analysis (invert Fx -> s first).
Vectorized over all samples at once: every step is one call of the model's
``forces`` on the whole array, no Python loop over samples.

Method (for each sample, at its alpha, Fz, mu):
1. sample Fx(s) on a fixed grid in [-1, 1] (geometric spacing, dense near 0);
   the grid's arg-max / arg-min bracket the traction and braking peaks;
2. refine both peaks by golden-section search inside their bracket;
3. the stable branch is [s_peak-, s_peak+], on which Fx increases; solve
   Fx(s) = fx there by the Illinois variant of regula falsi (bracketing, so
   it always converges; stops when every sample's bracket or residual is
   below tolerance). fx beyond a peak returns that peak's slip.

Inputs the tire cannot answer: NaN in fx, Fz, mu or alpha gives NaN (an
unknown slip, never a plausible number); a tire that carries no force
(Fz <= 0 or mu <= 0) gives s = 0 (free rolling, not a locked wheel).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def _slip_grid(n_half: int = 40) -> np.ndarray:
    """Symmetric slip grid in [-1, 1] with 0 and geometric spacing 1e-4..1."""
    pos = np.geomspace(1e-4, 1.0, n_half)
    return np.concatenate([-pos[::-1], [0.0], pos])


def _golden_max(f, lo: np.ndarray, hi: np.ndarray, iterations: int) -> np.ndarray:
    """Arg-max of a unimodal f on [lo, hi] per element (golden section)."""
    a, b = lo.copy(), hi.copy()
    c = b - _GOLDEN * (b - a)
    d = a + _GOLDEN * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iterations):
        left = fc >= fd  # maximum in [a, d]
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        new_c = b - _GOLDEN * (b - a)
        new_d = a + _GOLDEN * (b - a)
        c_next = np.where(left, new_c, d)
        d_next = np.where(left, c, new_d)
        # one new evaluation per element: at new_c (left) or new_d (right)
        x_new = np.where(left, new_c, new_d)
        f_new = f(x_new)
        fc_next = np.where(left, f_new, fd)
        fd_next = np.where(left, fc, f_new)
        c, d, fc, fd = c_next, d_next, fc_next, fd_next
    return np.where(fc >= fd, c, d)


def _unanswerable(*arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unknown, no_grip) masks for broadcast (fz, mu, alpha[, fx]) arrays:
    any NaN input; Fz <= 0 or mu <= 0 (the tire carries no force)."""
    unknown = np.any([np.isnan(a) for a in arrays], axis=0)
    fz, mu = arrays[0], arrays[1]
    no_grip = ~unknown & ((fz <= 0) | (mu <= 0))
    return unknown, no_grip


def peak_slips(model, fz: ArrayLike, mu: ArrayLike, alpha: ArrayLike = 0.0, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """(s_peak_braking, s_peak_traction) [-]: slip ratios of the most negative
    and most positive Fx in [-1, 1] at the given alpha [rad], fz [N], mu [-]."""
    fz, mu, alpha = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (fz, mu, alpha)))
    unknown, no_grip = _unanswerable(fz, mu, alpha)
    if np.any(unknown | no_grip):
        ok = ~(unknown | no_grip)
        s_minus, s_plus = np.zeros(fz.shape), np.zeros(fz.shape)
        if np.any(ok):
            s_minus[ok], s_plus[ok] = peak_slips(model, fz[ok], mu[ok], alpha[ok], iterations)
        s_minus[unknown] = s_plus[unknown] = np.nan
        return s_minus, s_plus
    grid = _slip_grid()
    ex = (...,) + (None,)
    fx_grid = model.forces(grid, alpha[ex], fz[ex], mu[ex])[0]
    n = grid.size
    i_max = np.argmax(fx_grid, axis=-1)
    i_min = np.argmin(fx_grid, axis=-1)

    def bracket(i):
        return grid[np.clip(i - 1, 0, n - 1)], grid[np.clip(i + 1, 0, n - 1)]

    lo_p, hi_p = bracket(i_max)
    lo_m, hi_m = bracket(i_min)
    s_plus = _golden_max(lambda s: model.forces(s, alpha, fz, mu)[0], lo_p, hi_p, iterations)
    s_minus = _golden_max(lambda s: -model.forces(s, alpha, fz, mu)[0], lo_m, hi_m, iterations)
    return s_minus, s_plus


def slip_for_fx(model, fx: ArrayLike, fz: ArrayLike, mu: ArrayLike, alpha: ArrayLike = 0.0,
                max_iterations: int = 60, tolerance: float = 1e-12) -> np.ndarray:
    """Slip ratio s [-] on the stable branch giving longitudinal force fx [N]
    at slip angle alpha [rad], load fz [N], friction mu [-] (module doc).
    Converged when the bracket is below ``tolerance`` in s or the residual
    below 1e-10 |Fz|."""
    fx, fz, mu, alpha = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (fx, fz, mu, alpha)))
    unknown, no_grip = _unanswerable(fz, mu, alpha, fx)
    if np.any(unknown | no_grip):
        ok = ~(unknown | no_grip)
        s = np.zeros(fx.shape)
        if np.any(ok):
            s[ok] = slip_for_fx(model, fx[ok], fz[ok], mu[ok], alpha[ok], max_iterations, tolerance)
        s[unknown] = np.nan
        return s
    s_minus, s_plus = peak_slips(model, fz, mu, alpha)
    f_minus = model.forces(s_minus, alpha, fz, mu)[0]
    f_plus = model.forces(s_plus, alpha, fz, mu)[0]
    inside = (fx > f_minus) & (fx < f_plus)
    lo, hi = s_minus.copy(), s_plus.copy()
    g_lo, g_hi = f_minus - fx, f_plus - fx  # g_lo < 0 < g_hi inside the branch
    s = 0.5 * (lo + hi)
    tol_f = 1e-10 * np.maximum(np.abs(fz), 1.0)
    side = np.zeros(fx.shape, dtype=np.int8)  # last endpoint kept: -1 lo, +1 hi
    for _ in range(max_iterations):
        with np.errstate(divide="ignore", invalid="ignore"):
            s = hi - g_hi * (hi - lo) / (g_hi - g_lo)
        bad = ~np.isfinite(s) | (s <= lo) | (s >= hi)
        s = np.where(bad, 0.5 * (lo + hi), s)
        g = model.forces(s, alpha, fz, mu)[0] - fx
        below = g < 0
        # Illinois: halve the function value of an endpoint kept twice in a row
        keep_hi = below & (side == 1)
        keep_lo = ~below & (side == -1)
        g_hi = np.where(keep_hi, 0.5 * g_hi, g_hi)
        g_lo = np.where(keep_lo, 0.5 * g_lo, g_lo)
        lo = np.where(below, s, lo)
        g_lo = np.where(below, g, g_lo)
        hi = np.where(below, hi, s)
        g_hi = np.where(below, g_hi, g)
        side = np.where(below, 1, -1).astype(np.int8)
        done = (hi - lo <= tolerance) | (np.abs(g) <= tol_f) | ~inside
        if np.all(done):
            break
    s = np.where(fx >= f_plus, s_plus, s)
    s = np.where(fx <= f_minus, s_minus, s)
    return s
