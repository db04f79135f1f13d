"""Batched damped Newton iteration for steady states: N independent
n-dimensional systems solved at once, Jacobians by central differences
(:func:`monitor.analysis.linearize.jacobian_fd`), step halving until the scaled
residual norm decreases."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from monitor.analysis.linearize import jacobian_fd

#: residual(z (M, n), rows (M,)) -> (M, n): the systems of the given rows
RowResidual = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class NewtonResult:
    """x (N, n) solutions, converged (N,) bool, residual (N,) final scaled
    max-norm, iterations used."""

    x: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    iterations: int


def newton_batch(residual: RowResidual, x0: ArrayLike, *, scale: ArrayLike = 1.0, tol: float = 1e-9,
                 max_iter: int = 50, max_halvings: int = 12, step: float = 1e-6) -> NewtonResult:
    """Solve residual(x, rows) = 0 for each row of x0 (N, n). Convergence:
    max over components of |residual / scale| < tol. A row whose Newton step
    cannot reduce the residual (after max_halvings halvings) or whose
    Jacobian is singular stops there, not converged."""
    x = np.atleast_2d(np.array(x0, dtype=float))
    n_rows = x.shape[0]
    scale = np.broadcast_to(np.asarray(scale, dtype=float), x.shape[1:])

    def norm(r: np.ndarray) -> np.ndarray:
        return np.max(np.abs(r / scale), axis=-1)

    rows_all = np.arange(n_rows)
    r = np.asarray(residual(x, rows_all), dtype=float)
    res = norm(r)
    give_up = ~np.isfinite(res)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the iteration count is returned
        active = np.flatnonzero((res >= tol) & ~give_up)
        if active.size == 0:
            break
        jac = jacobian_fd(lambda z: residual(z, active), x[active], step)  # noqa: B023 - called at once
        ok_jac = np.all(np.isfinite(jac), axis=(1, 2)) & (np.abs(np.linalg.det(jac)) > 0)
        dx = np.zeros((active.size, x.shape[1]))
        if np.any(ok_jac):
            dx[ok_jac] = np.linalg.solve(jac[ok_jac], -r[active][ok_jac][..., None])[..., 0]
        give_up[active[~ok_jac]] = True
        pending = ok_jac.copy()
        lam = 1.0
        for _ in range(max_halvings + 1):
            idx = np.flatnonzero(pending)
            if idx.size == 0:
                break
            rows = active[idx]
            cand = x[rows] + lam * dx[idx]
            rc = np.asarray(residual(cand, rows), dtype=float)
            nc = norm(rc)
            better = np.isfinite(nc) & (nc < res[rows])
            good = rows[better]
            x[good], r[good], res[good] = cand[better], rc[better], nc[better]
            pending[idx[better]] = False
            lam *= 0.5
        give_up[active[pending]] = True
    return NewtonResult(x, res < tol, res, it)
