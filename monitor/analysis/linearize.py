"""Linearization by finite differences and local stability from eigenvalues,
batched over N operating points."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike


def jacobian_fd(f: Callable[[np.ndarray], np.ndarray], x: ArrayLike, step: float = 1e-6) -> np.ndarray:
    """Jacobian df/dx (N, m, n) of a batched function f: (N, n) -> (N, m) by
    central differences with steps step * max(1, |x_j|) per component."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n_pts, n = x.shape
    h = step * np.maximum(1.0, np.abs(x))
    cols = []
    for j in range(n):
        xp = x.copy()
        xm = x.copy()
        xp[:, j] += h[:, j]
        xm[:, j] -= h[:, j]
        cols.append((np.asarray(f(xp)) - np.asarray(f(xm))) / (2.0 * h[:, j, None]))
    return np.stack(cols, axis=-1)


def eigenvalues(jac: ArrayLike) -> np.ndarray:
    """Eigenvalues (N, n) of the state matrices (N, n, n), sorted by real
    part, largest first [1/s]."""
    ev = np.linalg.eigvals(np.asarray(jac, dtype=float))
    order = np.argsort(-ev.real, axis=-1, kind="stable")
    return np.take_along_axis(ev, order, axis=-1)


def is_stable(eig: ArrayLike, margin: float = 0.0) -> np.ndarray:
    """True where every eigenvalue has real part < -margin [1/s]."""
    return np.all(np.asarray(eig).real < -margin, axis=-1)
