"""Quasi-steady equilibria of the 5-DoF model for many input sets at once
(stability from the Jacobian's eigenvalues).

Frozen speed: with an excitation that is not force neutral (b_f != 0.5) vx
drifts, so there is no true equilibrium of all five states. The
equilibrium used here holds vx fixed and solves the other four state
equations, vy' = r' = wf' = wr' = 0, for (vy, r, wf, wr) (the wheel
inertias' share of a slow acceleration is neglected, J ax / Re ~ 1 Nm
against hundreds). Its stability is that of the 4 x 4 Jacobian (finite
differences): stable when every eigenvalue has a negative real part. The
load transfer uses the exact ax of the forces (FiveDofModel.solve_ax).

Newton's method starts from the linear steady state (r = vx delta / (L +
K_us vx^2), rear slip angle from the lateral force, wheel slips from the
axle torques and the slip stiffness) and halves its step while the scaled
residual grows. No convergence (e.g. a brake torque the rear tire cannot
transmit: the wheel locks) means no equilibrium.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monitor.vehicle.fivedof import FiveDofInputs, FiveDofModel

#: residual tolerance of the steady-state equations [m/s^2, rad/s^2]
RESIDUAL_TOL = 1e-6
MAX_ITERATIONS = 60


@dataclass(frozen=True)
class Equilibria:
    """Per input set (arrays (n,)): found (Newton converged), stable (and
    every eigenvalue in the left half plane), the state (n, 5) [SI], side-slip
    beta_eq [rad], yaw rate r_eq [rad/s], longitudinal acceleration ax [m/s^2]
    at the equilibrium, rear slip ratio, largest eigenvalue real part [1/s]."""

    found: np.ndarray
    stable: np.ndarray
    state: np.ndarray
    beta_rad: np.ndarray
    r_radps: np.ndarray
    ax_mps2: np.ndarray
    slip_rear: np.ndarray
    max_real_eig: np.ndarray


def _residual(model: FiveDofModel, vx, z, inputs: FiveDofInputs):
    x = np.column_stack([vx, z])
    ev = model.evaluate_consistent(x, inputs)
    return ev.xdot[:, 1:], ev


def _jacobian(model, vx, z, inputs, f0, central=False):
    n = z.shape[0]
    scale = np.column_stack([np.maximum(np.abs(vx), 1.0) * 1e-6, np.full(n, 1e-6),
                             np.maximum(np.abs(z[:, 2]), 1.0) * 1e-6, np.maximum(np.abs(z[:, 3]), 1.0) * 1e-6])
    J = np.empty((n, 4, 4))
    for k in range(4):
        h = scale[:, k]
        zp = z.copy()
        zp[:, k] += h
        fp, _ = _residual(model, vx, zp, inputs)
        if central:
            zm = z.copy()
            zm[:, k] -= h
            fm, _ = _residual(model, vx, zm, inputs)
            J[:, :, k] = (fp - fm) / (2 * h[:, None])
        else:
            J[:, :, k] = (fp - f0) / h[:, None]
    return J


def _scaled_norm(f, vx):
    # wheel equations carry ~Re/vx more weight than the body ones; scale them alike
    return np.sqrt(f[:, 0] ** 2 + f[:, 1] ** 2 + (0.1 * f[:, 2]) ** 2 + (0.1 * f[:, 3]) ** 2)


def linear_guess(model: FiveDofModel, vx: np.ndarray, inputs: FiveDofInputs, friction_limited: bool = False) -> np.ndarray:
    """Start values (n, 4) = (vy, r, wf, wr) from the linear steady state;
    ``friction_limited`` caps the yaw rate at 0.9 mu g / vx (the front-
    saturated, plowing branch when the steering asks for more than the road
    can give)."""
    v = model.vehicle
    n = vx.size
    delta, tf, tr, mu, _ = inputs.arrays(n, model.front_inertia)
    L = v.wheelbase_m
    k_us = v.understeer_gradient()
    r = vx * delta / (L + k_us * vx * vx)
    if friction_limited:
        r_cap = 0.9 * mu * 9.81 / np.maximum(vx, 1.0)
        r = np.clip(r, -r_cap, r_cap)
    fyr = v.mass_kg * vx * r * v.lf_m / L
    alpha_r = -fyr / v.cornering_stiffness_rear_npr
    vy = vx * np.tan(alpha_r) + v.lr_m * r
    re = v.wheel_radius_m
    s_f = np.clip(tf / re / v.slip_stiffness_front_n, -0.05, 0.05)
    s_r = np.clip(tr / re / v.slip_stiffness_rear_n, -0.05, 0.05)
    v_long_f = vx * np.cos(delta) + (vy + v.lf_m * r) * np.sin(delta)

    def wheel(vw, s):
        return np.where(s >= 0, vw / (1 - s), vw * (1 + s)) / re

    return np.column_stack([vy, r, wheel(v_long_f, s_f), wheel(vx, s_r)])


def find_equilibria(model: FiveDofModel, vx_mps, inputs: FiveDofInputs) -> Equilibria:
    """Frozen-speed equilibria for speeds vx [m/s] and inputs (broadcast to
    n) (module docstring). Newton runs from two starts, the linear steady
    state and its friction-limited version; a stable solution is preferred,
    then the one from the linear start."""
    vx = np.atleast_1d(np.asarray(vx_mps, float)).reshape(-1)
    n = vx.size
    d, tf, tr, mu, jf = inputs.arrays(n, model.front_inertia)
    inputs = FiveDofInputs(d, tf, tr, mu, jf)
    a = _newton(model, vx, inputs, linear_guess(model, vx, inputs))
    b = _newton(model, vx, inputs, linear_guess(model, vx, inputs, friction_limited=True))
    take_b = (b.stable & ~a.stable) | (b.found & ~a.found)
    return Equilibria(*(np.where(take_b.reshape((-1,) + (1,) * (np.ndim(fa) - 1)), fb, fa)
                        for fa, fb in zip(_astuple(a), _astuple(b))))


def _newton_step(J: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Newton steps -J^-1 f of a batch (J (m, 4, 4), f (m, 4)); a row whose
    Jacobian is singular takes the least-squares step instead, that row
    alone, so every row's step (and equilibrium) is the same in any batch."""
    try:
        return -np.linalg.solve(J, f[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        pass
    step = np.empty_like(f)
    for k in range(f.shape[0]):  # only when some row is singular
        try:
            step[k] = -np.linalg.solve(J[k], f[k])
        except np.linalg.LinAlgError:
            step[k] = -np.linalg.lstsq(J[k], f[k], rcond=None)[0]
    return step


def _newton(model: FiveDofModel, vx: np.ndarray, inputs: FiveDofInputs, z: np.ndarray) -> Equilibria:
    n = vx.size
    d, tf, tr, mu, jf = inputs.arrays(n, model.front_inertia)
    f, _ = _residual(model, vx, z, inputs)
    norm = _scaled_norm(f, vx)
    active = np.isfinite(norm)
    for _ in range(MAX_ITERATIONS):
        conv = np.all(np.abs(f) < RESIDUAL_TOL, axis=1)
        todo = active & ~conv
        if not todo.any():
            break
        idx = np.flatnonzero(todo)
        sub = FiveDofInputs(d[idx], tf[idx], tr[idx], mu[idx], jf[idx])
        J = _jacobian(model, vx[idx], z[idx], sub, f[idx])
        step = _newton_step(J, f[idx])
        lam = np.ones(idx.size)
        accepted = np.zeros(idx.size, bool)
        z_new = z[idx].copy()
        f_new = f[idx].copy()
        n_new = norm[idx].copy()
        for _ in range(12):  # step halving
            pend = ~accepted
            if not pend.any():
                break
            pi = np.flatnonzero(pend)
            zt = z[idx[pi]] + lam[pi, None] * step[pi]
            zt[:, 2:] = np.maximum(zt[:, 2:], 0.0)  # wheels do not spin backwards
            ft, _ = _residual(model, vx[idx[pi]], zt, FiveDofInputs(d[idx[pi]], tf[idx[pi]], tr[idx[pi]], mu[idx[pi]], jf[idx[pi]]))
            nt = _scaled_norm(ft, vx[idx[pi]])
            ok = np.isfinite(nt) & (nt < norm[idx[pi]] * (1 - 1e-4 * lam[pi]))
            z_new[pi[ok]] = zt[ok]
            f_new[pi[ok]] = ft[ok]
            n_new[pi[ok]] = nt[ok]
            accepted[pi[ok]] = True
            lam[pi[~ok]] *= 0.5
        z[idx] = z_new
        f[idx] = f_new
        norm[idx] = n_new
        active[idx[~accepted]] = False  # stuck: no equilibrium reached
    found = active & np.all(np.abs(f) < RESIDUAL_TOL, axis=1)
    state = np.column_stack([vx, z])
    max_re = np.full(n, np.nan)
    slip_r = np.full(n, np.nan)
    ax = np.full(n, np.nan)
    if found.any():
        idx = np.flatnonzero(found)
        sub = FiveDofInputs(d[idx], tf[idx], tr[idx], mu[idx], jf[idx])
        f0, ev = _residual(model, vx[idx], z[idx], sub)
        J = _jacobian(model, vx[idx], z[idx], sub, f0, central=True)
        max_re[idx] = np.linalg.eigvals(J).real.max(axis=1)
        slip_r[idx] = ev.s_r
        ax[idx] = ev.ax
    stable = found & (max_re < 0)
    beta = np.arctan2(state[:, 1], state[:, 0])
    return Equilibria(found, stable, state, beta, state[:, 2], ax, slip_r, max_re)


def _astuple(e: Equilibria):
    return (e.found, e.stable, e.state, e.beta_rad, e.r_radps, e.ax_mps2, e.slip_rear, e.max_real_eig)
