"""Steady states (equilibria) of the 2-DoF and 5-DoF bicycle models, their
linearization and eigenvalues.
Batched: N operating points at once.

2-DoF: solve (vy', r') = 0 for (vy, r) at the given speed, steering and axle
forces. Start: the linear steady state with the axles' effective cornering
stiffnesses under their Fx; rows that fail are retried by continuation in
the steering angle (0 -> delta in CONTINUATION_STEPS steps).

5-DoF: vx is a state that drifts unless the axle torques balance the
resistances exactly, so the steady state is taken at frozen speed: solve
(vy', r', wf', wr') = 0 for (vy, r, wf, wr) at the given vx (exact load
transfer); the remaining vx' is reported as ``speed_rate`` (the drift). Local
stability is judged on the frozen-speed Jacobian (4 x 4, the fast lateral and
wheel modes); the full 5 x 5 Jacobian, whose extra eigenvalue is the slow
speed mode, is reported too. Start: the 2-DoF linear guess with the wheel
speeds at the slip that gives Fx = T / Re, then continuation in steering and
torques for rows that fail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from monitor.analysis.linearize import eigenvalues, is_stable, jacobian_fd
from monitor.analysis.newton import newton_batch
from monitor.analysis.understeer import understeer_gradient
from monitor.vehicle.fivedof import VX, VY, WF, WR, FiveDofEvaluation, FiveDofInputs, FiveDofModel, R
from monitor.vehicle.twodof import TwoDofInputs, TwoDofModel

CONTINUATION_STEPS = 8


# --------------------------------------------------------------------- 2-DoF
@dataclass(frozen=True)
class TwoDofSteadyState:
    """Equilibria of the 2-DoF model (arrays over N points, SI units)."""

    x: np.ndarray  # (N, 2) vy [m/s], r [rad/s]
    vx: np.ndarray
    converged: np.ndarray
    jacobian: np.ndarray  # (N, 2, 2)
    eigenvalues: np.ndarray  # (N, 2), largest real part first [1/s]
    axles: dict[str, np.ndarray]  # slip angles, loads, forces (TwoDofModel.axle_forces)

    @property
    def beta(self) -> np.ndarray:
        """Side-slip angle [rad]."""
        return np.arctan2(self.x[:, 0], self.vx)

    @property
    def r(self) -> np.ndarray:
        return self.x[:, 1]

    @property
    def stable(self) -> np.ndarray:
        """Converged and both eigenvalues in the left half plane."""
        return self.converged & is_stable(self.eigenvalues)


def linear_guess_2dof(model: TwoDofModel, inputs: TwoDofInputs, n: int) -> np.ndarray:
    """Linear steady state (vy, r) (N, 2) with the effective cornering
    stiffnesses under the axle forces: r = vx delta / (L + K vx^2),
    vy = lr r - m lf vx^2 r / (L Cr)."""
    v = model.vehicle
    vx, delta, fxf, fxr, mu = inputs.arrays(n)
    fz_f, fz_r = model.loads(fxf, fxr)
    cf = np.maximum(model.front.cornering_stiffness(fxf, fz_f, mu), 1.0)
    cr = np.maximum(model.rear.cornering_stiffness(fxr, fz_r, mu), 1.0)
    L = v.wheelbase_m
    k = understeer_gradient(v, cf, cr)
    r = vx * delta / (L + k * vx * vx)
    vy = v.lr_m * r - v.mass_kg * v.lf_m * vx * vx * r / (L * cr)
    return np.stack([vy, r], axis=1)


def _take2(inputs: TwoDofInputs, rows: np.ndarray, n: int, delta_scale: ArrayLike = 1.0) -> TwoDofInputs:
    vx, delta, fxf, fxr, mu = inputs.arrays(n)
    return TwoDofInputs(vx[rows], delta[rows] * delta_scale, fxf[rows], fxr[rows], mu[rows])


def steady_state_2dof(model: TwoDofModel, inputs: TwoDofInputs, n: int | None = None,
                      guess: ArrayLike | None = None, tol: float = 1e-10) -> TwoDofSteadyState:
    """Equilibria of the 2-DoF model for N input sets (module doc)."""
    n = n or max(np.size(getattr(inputs, f)) for f in ("vx", "delta_rad", "fx_front_n", "fx_rear_n", "mu"))
    x0 = linear_guess_2dof(model, inputs, n) if guess is None else np.array(guess, dtype=float).reshape(n, 2)

    def solve(start: np.ndarray, rows: np.ndarray, scale_delta: float) -> tuple[np.ndarray, np.ndarray]:
        def residual(z, sub):
            return model.derivatives(z, _take2(inputs, rows[sub], n, scale_delta))

        res = newton_batch(residual, start, scale=np.array([1.0, 1.0]), tol=tol)
        return res.x, res.converged

    rows = np.arange(n)
    x, ok = solve(x0, rows, 1.0)
    bad = np.flatnonzero(~ok)
    if bad.size:
        xb = np.zeros((bad.size, 2))
        okb = np.zeros(bad.size, dtype=bool)
        for k in range(1, CONTINUATION_STEPS + 1):
            xb, okb = solve(xb, bad, k / CONTINUATION_STEPS)
        x[bad] = np.where(okb[:, None], xb, x[bad])
        ok[bad] = okb
    vx = inputs.arrays(n)[0]
    jac = model.state_matrix(x, inputs)
    return TwoDofSteadyState(x, np.asarray(vx, dtype=float).copy(), ok, jac, eigenvalues(jac),
                             model.axle_forces(x, inputs))


# --------------------------------------------------------------------- 5-DoF
@dataclass(frozen=True)
class FiveDofSteadyState:
    """Frozen-speed equilibria of the 5-DoF model (module doc), over N points."""

    x: np.ndarray  # (N, 5) vx, vy, r, wf, wr
    converged: np.ndarray
    speed_rate: np.ndarray  # vx' at the equilibrium [m/s^2] (speed drift)
    jacobian: np.ndarray  # (N, 5, 5) full linearization
    eigenvalues: np.ndarray  # (N, 5)
    frozen_jacobian: np.ndarray  # (N, 4, 4) over (vy, r, wf, wr) at fixed vx
    frozen_eigenvalues: np.ndarray  # (N, 4)
    evaluation: FiveDofEvaluation  # slips, loads, forces at x
    mu: np.ndarray

    @property
    def beta(self) -> np.ndarray:
        return np.arctan2(self.x[:, VY], self.x[:, VX])

    @property
    def r(self) -> np.ndarray:
        return self.x[:, R]

    @property
    def stable(self) -> np.ndarray:
        """Converged and the frozen-speed eigenvalues all in the left half plane."""
        return self.converged & is_stable(self.frozen_eigenvalues)

    def utilization(self) -> tuple[np.ndarray, np.ndarray]:
        """Friction utilization per axle |(Fx, Fy)| / (mu Fz) [-] (front, rear)."""
        e = self.evaluation
        return (np.hypot(e.fx_f, e.fy_f) / (self.mu * e.fz_f), np.hypot(e.fx_r, e.fy_r) / (self.mu * e.fz_r))


def _guess_5dof(model: FiveDofModel, vx: np.ndarray, inputs: FiveDofInputs, n: int) -> np.ndarray:
    """Linear 2-DoF steady state plus the wheel speeds giving Fx = T / Re."""
    from monitor.vehicle.axle_lateral import TireAxle

    delta, tf, tr, mu, _ = inputs.arrays(n, model.front_inertia)
    re = model.vehicle.wheel_radius_m
    fxf, fxr = tf / re, tr / re
    two = TwoDofModel(model.vehicle, TireAxle(model.front_tire), TireAxle(model.rear_tire))
    vy, r = linear_guess_2dof(two, TwoDofInputs(vx, delta, fxf, fxr, mu), n).T
    fz_f, fz_r = two.loads(fxf, fxr)
    a_f, a_r = two.slip_angles(vy, r, vx, delta)
    s_f = model.front_tire.slip_for_fx(fxf, fz_f, mu, a_f)
    s_r = model.rear_tire.slip_for_fx(fxr, fz_r, mu, a_r)
    lf = model.vehicle.lf_m
    v_f = vx * np.cos(delta) + (vy + lf * r) * np.sin(delta)

    def spin(s, v):
        return np.where(s >= 0, v / np.maximum(1.0 - s, 1e-6), v * (1.0 + s)) / re

    return np.stack([vy, r, spin(s_f, v_f), spin(s_r, vx)], axis=1)


def steady_state_5dof(model: FiveDofModel, vx: ArrayLike, inputs: FiveDofInputs, n: int | None = None,
                      guess: ArrayLike | None = None, tol: float = 1e-8) -> FiveDofSteadyState:
    """Frozen-speed equilibria of the 5-DoF model at speeds vx [m/s] (module
    doc). ``guess``: (N, 4) starting (vy, r, wf, wr)."""
    sizes = [np.size(vx)] + [np.size(getattr(inputs, f)) for f in ("delta_rad", "torque_front_nm", "torque_rear_nm", "mu")]
    n = n or max(sizes)
    vx = np.broadcast_to(np.asarray(vx, dtype=float).reshape(-1) if np.ndim(vx) else np.asarray(vx, dtype=float), (n,)).copy()
    d_all, tf_all, tr_all, mu_all, jf_all = inputs.arrays(n, model.front_inertia)
    scale = np.array([1.0, 1.0, 1.0, 1.0])

    def solve(start, rows, s_delta, s_torque):
        def residual(z, sub):
            g = rows[sub]
            x = np.column_stack([vx[g], z])
            u = FiveDofInputs(d_all[g] * s_delta, tf_all[g] * s_torque, tr_all[g] * s_torque, mu_all[g], jf_all[g])
            return model.derivatives(x, u)[:, 1:]

        res = newton_batch(residual, start, scale=scale, tol=tol)
        return res.x, res.converged

    rows = np.arange(n)
    z0 = _guess_5dof(model, vx, inputs, n) if guess is None else np.array(guess, dtype=float).reshape(n, 4)
    z, ok = solve(z0, rows, 1.0, 1.0)
    bad = np.flatnonzero(~ok)
    if bad.size:
        zb = _guess_5dof(
            model, vx[bad], FiveDofInputs(0.0 * d_all[bad], 0.0 * tf_all[bad], 0.0 * tr_all[bad], mu_all[bad], jf_all[bad]), bad.size
        )
        okb = np.zeros(bad.size, dtype=bool)
        for k in range(1, CONTINUATION_STEPS + 1):
            zb, okb = solve(zb, bad, k / CONTINUATION_STEPS, k / CONTINUATION_STEPS)
        z[bad] = np.where(okb[:, None], zb, z[bad])
        ok[bad] = okb
    x = np.column_stack([vx, z])
    u = FiveDofInputs(d_all, tf_all, tr_all, mu_all, jf_all)
    jac = jacobian_fd(lambda y: model.derivatives(y, u), x)
    frozen = jac[:, 1:, 1:]
    ev = model.evaluate_consistent(x, u)
    return FiveDofSteadyState(x, ok, ev.xdot[:, VX], jac, eigenvalues(jac), frozen, eigenvalues(frozen), ev,
                              np.asarray(mu_all, dtype=float).copy())


__all__ = ["TwoDofSteadyState", "FiveDofSteadyState", "steady_state_2dof", "steady_state_5dof", "linear_guess_2dof",
           "WF", "WR"]
