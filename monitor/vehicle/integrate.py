"""Fixed-step batch integration of the 5-DoF bicycle model with early stopping.

Scheme (both backends, one step of dt from state y_n):

* ROS2, the two-stage Rosenbrock-W method of Verwer, Spee, Blom and
  Hundsdorfer (1999), gamma = 1 + 1/sqrt(2): (I - gamma dt J) k1 = f(y_n),
  (I - gamma dt J) k2 = f(y_n + dt k1) - 2 k1, y_{n+1} = y_n + dt (3 k1 + k2)/2.
  It is second order for any J in the non-stiff sense and L-stable for the
  modes J captures. J is the stiff block over (vx, w_f, w_r)
  (:func:`monitor.vehicle.equations.wheel_jacobian_block`): the wheel-spin
  modes and their coupling to the speed through the slip ratio, with
  dFx/ds from one extra tire evaluation (one-sided difference FD_SLIP,
  re-taken only when the axle's slip, slip angle or load moved by more than
  kernel.JAC_REUSE_*), and the brake's regularized friction. Negative
  (post-peak, unstable) slip slopes are taken as 0, i.e. explicit. vy and r
  get Heun's explicit RK2. The (I - gamma dt J) systems are solved in closed
  form. Cost: two right-hand sides (two tire calls per axle each) per step,
  plus the occasional slope.
* Load transfer: the loads of stage 1 use ax from stage 2 of the previous
  step, stage 2 uses ax from stage 1 (the algebraic loop is lagged by one
  stage; the initial ax comes from three fixed-point iterations).
* A brake never reverses a wheel: if a braked wheel would cross w = 0 in one
  step it is set to 0 (locked); the regularized friction then holds it.

Accuracy and step: the wheel modes (time constant J v / (Re^2 Cx), a few ms
at low speed) do not limit dt. The body modes are explicit; their rate is
about (Cf + Cr) / (m vx) (~35 1/s at 20 km/h). Because the wheel modes'
couplings to vy, r (through the combined slip) and the lagged load transfer
are not in J, the convergence against scipy's Radau (:func:`simulate_reference`)
lies between first and second order; tests/test_vehicle_integrate.py bounds
the difference at DEFAULT_DT_S.

Stop rule (:class:`StopRule`), checked at every step on the current state:
non-finite -> NONFINITE; |beta| > beta_max -> BETA_BOUND; |r| > r_max ->
YAW_BOUND; vx < vx_min -> SLOW; rear slip ratio below lock_slip for longer
than rear_lock_max_s -> REAR_LOCK; settled (|beta'|, |r'|, |wheel slip
acceleration w' Re - vx'| below their tolerances, and within tolerances of
the optional target (beta_eq, r_eq, and the rear slip ratio s_eq, its
tolerance per unit of the trajectory's mu: slips scale with mu)) for
settle_hold_s -> SETTLED; otherwise
HORIZON after n_steps.

Backends: ``"numba"`` (compiled, :mod:`monitor.vehicle.kernel`) for Magic
Formula tires on both axles;
``"numpy"`` for any TireModel (vectorized over the active trajectories, one
Python loop over steps, finished trajectories compacted out); ``"auto"``
picks numba when it can.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from monitor.tires.base import KernelTireModel
from monitor.vehicle import equations as eq
from monitor.vehicle import kernel as kn
from monitor.vehicle.fivedof import P_RE, VX, VY, WF, WR, FiveDofInputs, FiveDofModel, R

#: default fixed step [s] (see module doc)
DEFAULT_DT_S = 0.002

__all__ = ["DEFAULT_DT_S", "Status", "StopRule", "BatchResult", "simulate_batch", "simulate_reference"]


class Status(enum.IntEnum):
    """Why a trajectory stopped."""

    HORIZON = kn.ST_HORIZON  #: ran all n_steps
    SETTLED = kn.ST_SETTLED  #: derivatives (and distance to target) small for settle_hold_s
    BETA_BOUND = kn.ST_BETA  #: |beta| exceeded beta_max_rad
    YAW_BOUND = kn.ST_YAW  #: |r| exceeded r_max_radps
    SLOW = kn.ST_SLOW  #: vx fell below vx_min_mps
    REAR_LOCK = kn.ST_LOCK  #: rear slip below lock_slip longer than rear_lock_max_s
    NONFINITE = kn.ST_NONFINITE  #: NaN/inf state


@dataclass(frozen=True)
class StopRule:
    """When a trajectory stops early (module doc). Defaults follow the table
    classification defaults (monitor.regions.config.ClassificationSettings);
    :meth:`never` gives a rule that only stops on non-finite states."""

    beta_max_rad: float = math.radians(30.0)
    r_max_radps: float = 2.0
    vx_min_mps: float = 5.0 / 3.6
    lock_slip: float = -0.9  #: rear slip ratio below this counts as locked [-]
    rear_lock_max_s: float = 0.5
    settle: bool = True
    settle_beta_rate_radps: float = math.radians(0.2)
    settle_r_rate_radps2: float = math.radians(0.5)
    settle_wheel_mps2: float = 0.5  #: |w' Re - vx'| limit per axle [m/s^2]
    settle_hold_s: float = 0.1
    settle_beta_tol_rad: float = math.inf  #: distance to target beta_eq (used when targets are given)
    settle_r_tol_radps: float = math.inf
    #: distance of the rear slip ratio to the target's s_eq per unit of mu [-]: near the equilibrium in
    #: (beta, r) with the rear wheel still sliding towards its peak is not settled
    settle_rear_slip_tol: float = math.inf

    @classmethod
    def never(cls) -> StopRule:
        """Run every trajectory to the horizon (unless it becomes non-finite)."""
        return cls(beta_max_rad=math.inf, r_max_radps=math.inf, vx_min_mps=-math.inf, lock_slip=-math.inf,
                   rear_lock_max_s=math.inf, settle=False)

    def vector(self) -> np.ndarray:
        """The float64 layout the compiled kernel reads (kernel.RULE_*)."""
        v = np.empty(kn.N_RULE)
        v[kn.RULE_BETA_MAX] = self.beta_max_rad
        v[kn.RULE_R_MAX] = self.r_max_radps
        v[kn.RULE_VX_MIN] = self.vx_min_mps
        v[kn.RULE_LOCK_SLIP] = self.lock_slip
        v[kn.RULE_LOCK_MAX_S] = self.rear_lock_max_s
        v[kn.RULE_SETTLE_ON] = 1.0 if self.settle else 0.0
        v[kn.RULE_SETTLE_BETA_RATE] = self.settle_beta_rate_radps
        v[kn.RULE_SETTLE_R_RATE] = self.settle_r_rate_radps2
        v[kn.RULE_SETTLE_WHEEL] = self.settle_wheel_mps2
        v[kn.RULE_SETTLE_HOLD_S] = self.settle_hold_s
        v[kn.RULE_SETTLE_BETA_TOL] = self.settle_beta_tol_rad
        v[kn.RULE_SETTLE_R_TOL] = self.settle_r_tol_radps
        v[kn.RULE_SETTLE_SLIP_TOL] = self.settle_rear_slip_tol
        return v


@dataclass(frozen=True)
class BatchResult:
    """Outcome of :func:`simulate_batch` for N trajectories (SI units).

    x_final (N, 5): state when stopped (or at the horizon); status (N,) int8
    (:class:`Status`); t_stop (N,) [s]; rear_lock_time_s (N,): how long the
    rear axle had been locked when stopped; max_abs_beta_rad, max_abs_r_radps
    (N,): largest |beta|, |r| seen; records (N, n_steps // record_every + 1,
    5) or None: the state every record_every steps (t = j record_every dt),
    the stop state in the slot after the last full one, NaN after it."""

    x_final: np.ndarray
    status: np.ndarray
    t_stop: np.ndarray
    rear_lock_time_s: np.ndarray
    max_abs_beta_rad: np.ndarray
    max_abs_r_radps: np.ndarray
    records: np.ndarray | None
    dt: float
    record_every: int

    @property
    def beta_final(self) -> np.ndarray:
        """Final side-slip angle [rad]."""
        return np.arctan2(self.x_final[:, VY], self.x_final[:, VX])

    @property
    def record_times(self) -> np.ndarray:
        """Times of the record slots [s]."""
        if self.records is None:
            return np.empty(0)
        return np.arange(self.records.shape[1]) * self.record_every * self.dt


def _kernel_tires(model: FiveDofModel):
    """(params_f, params_r) of the Magic Formula kernel, or None when an axle
    model is not one (the compiled kernel calls mf_forces)."""
    from monitor.tires.magic_formula_kernel import mf_forces

    out = []
    for tire in (model.front_tire, model.rear_tire):
        if not isinstance(tire, KernelTireModel) or type(tire).kernel is not mf_forces:
            return None
        out.append(np.ascontiguousarray(tire.kernel_params(), dtype=np.float64))
    return tuple(out)


def simulate_batch(model: FiveDofModel, x0: ArrayLike, inputs: FiveDofInputs, dt: float = DEFAULT_DT_S,
                   n_steps: int = 1500, stop: StopRule | None = None, targets: tuple[ArrayLike, ...] | None = None,
                   record_every: int = 0, backend: str = "auto") -> BatchResult:
    """Integrate N trajectories of the 5-DoF model from x0 (N, 5) with constant
    inputs (broadcast to N) for n_steps fixed steps of dt [s], stopping each
    early by ``stop`` (default StopRule()). ``targets`` = (beta_eq [rad],
    r_eq [rad/s]) or (beta_eq, r_eq, s_eq [-], the rear slip ratio) per
    trajectory for the settle test. ``backend``: "auto",
    "numba" or "numpy" (module doc)."""
    x0 = np.ascontiguousarray(np.atleast_2d(np.asarray(x0, dtype=float)))
    if x0.ndim != 2 or x0.shape[1] != 5:
        raise ValueError(f"x0 must have shape (N, 5), got {x0.shape}")
    if not dt > 0 or n_steps < 0 or record_every < 0:
        raise ValueError("need dt > 0, n_steps >= 0, record_every >= 0")
    n = x0.shape[0]
    stop = StopRule() if stop is None else stop
    delta, tf, tr, mu, jf = inputs.arrays(n, model.front_inertia)
    if targets is None:
        targets = (0.0, 0.0)
        if math.isfinite(stop.settle_beta_tol_rad) or math.isfinite(stop.settle_r_tol_radps):
            raise ValueError("settle tolerances to a target need targets=(beta_eq, r_eq)")
    if len(targets) not in (2, 3):
        raise ValueError("targets must be (beta_eq, r_eq) or (beta_eq, r_eq, s_eq)")
    if len(targets) == 2 and math.isfinite(stop.settle_rear_slip_tol):
        raise ValueError("a rear slip tolerance needs targets=(beta_eq, r_eq, s_eq)")
    beta_eq, r_eq, s_eq = (np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n,)))
                           for a in (*targets, 0.0)[:3])
    kt = _kernel_tires(model)
    if backend == "auto":
        backend = "numba" if kt is not None else "numpy"
    n_rec = n_steps // record_every + 1 if record_every > 0 else 0
    records = np.full((n, n_rec, 5), np.nan) if record_every > 0 else None
    if backend == "numba":
        if kt is None:
            raise ValueError("backend 'numba' needs Magic Formula tires on both axles (kernel mf_forces)")
        out_x = np.empty((n, 5))
        out_status = np.empty(n, dtype=np.int8)
        out_t, out_lock, out_b, out_r = (np.empty(n) for _ in range(4))
        rec = records if records is not None else np.empty((0, 0, 5))
        # fresh writable C arrays: one compiled signature whatever the callers pass
        c = [np.array(a, dtype=np.float64, order="C", copy=True)
             for a in (x0, delta, tf, tr, mu, jf, model.params, kt[0], kt[1], stop.vector(), beta_eq, r_eq, s_eq)]
        kn.simulate_kernel(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], float(dt), int(n_steps), c[9],
                           c[10], c[11], c[12], int(record_every), out_x, out_status, out_t, out_lock, out_b, out_r,
                           rec)
        return BatchResult(out_x, out_status, out_t, out_lock, out_b, out_r, records, float(dt), int(record_every))
    if backend != "numpy":
        raise ValueError(f"unknown backend {backend!r}; expected 'auto', 'numba' or 'numpy'")
    return _simulate_numpy(model, x0, (delta, tf, tr, mu, jf), float(dt), int(n_steps), stop, beta_eq, r_eq, s_eq,
                           int(record_every), records)


def _simulate_numpy(model, x0, arrays, dt, n_steps, stop, beta_eq, r_eq, s_eq, record_every, records) -> BatchResult:
    """numpy backend of :func:`simulate_batch` (same scheme as the kernel)."""
    n = x0.shape[0]
    delta, tf, tr, mu, jf = arrays
    re = model.params[P_RE]
    gamma = kn.ROS2_GAMMA
    out_x = x0.copy()
    out_status = np.full(n, Status.HORIZON, dtype=np.int8)
    out_t = np.full(n, n_steps * dt)
    out_lock = np.zeros(n)
    max_b = np.zeros(n)
    max_r = np.zeros(n)

    idx = np.arange(n)  # active trajectories
    x = x0.copy()
    u = FiveDofInputs(delta, tf, tr, mu, jf)
    ax = np.zeros(n)
    for _ in range(3):
        ax = model.evaluate(x, u, ax).ax
    lock_t = np.zeros(n)
    settle_t = np.zeros(n)
    b_eq, r_target, s_target = beta_eq.copy(), r_eq.copy(), s_eq.copy()
    slip_tol = (stop.settle_rear_slip_tol * np.broadcast_to(mu, (n,)) if math.isfinite(stop.settle_rear_slip_tol)
                else np.full(n, math.inf))
    # cached slip slopes dFx/ds and where they were taken (kernel.JAC_REUSE_*)
    cache = {axle: [np.zeros(n), np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)] for axle in ("front", "rear")}
    jr_wheel = model.rear_inertia
    m_car = model.vehicle.mass_kg
    for k in range(n_steps + 1):
        if records is not None and k % record_every == 0:
            records[idx, k // record_every] = x
        e1 = model.evaluate(x, u, ax)
        f1 = e1.xdot
        beta = np.arctan2(x[:, VY], x[:, VX])
        max_b[idx] = np.maximum(max_b[idx], np.abs(beta))
        max_r[idx] = np.maximum(max_r[idx], np.abs(x[:, R]))
        status = np.full(idx.size, Status.HORIZON, dtype=np.int8)
        finite = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(f1), axis=1)
        status[~finite] = Status.NONFINITE
        live = status == Status.HORIZON
        status[live & (np.abs(beta) > stop.beta_max_rad)] = Status.BETA_BOUND
        live = status == Status.HORIZON
        status[live & (np.abs(x[:, R]) > stop.r_max_radps)] = Status.YAW_BOUND
        live = status == Status.HORIZON
        status[live & (x[:, VX] < stop.vx_min_mps)] = Status.SLOW
        live = status == Status.HORIZON
        locked = live & (e1.s_r < stop.lock_slip)
        lock_t = np.where(locked, lock_t + dt, np.where(live, 0.0, lock_t))
        status[locked & (lock_t > stop.rear_lock_max_s)] = Status.REAR_LOCK
        live = status == Status.HORIZON
        if stop.settle:
            beta_dot = eq.side_slip_rate(x[:, VX], x[:, VY], f1[:, VX], f1[:, VY])
            calm = (live & (np.abs(beta_dot) < stop.settle_beta_rate_radps)
                    & (np.abs(f1[:, R]) < stop.settle_r_rate_radps2)
                    & (np.abs(f1[:, WF] * re - f1[:, VX]) < stop.settle_wheel_mps2)
                    & (np.abs(f1[:, WR] * re - f1[:, VX]) < stop.settle_wheel_mps2)
                    & (np.abs(beta - b_eq) < stop.settle_beta_tol_rad)
                    & (np.abs(x[:, R] - r_target) < stop.settle_r_tol_radps)
                    & (np.abs(e1.s_r - s_target) < slip_tol))
            settle_t = np.where(calm, settle_t + dt, 0.0)
            status[calm & (settle_t >= stop.settle_hold_s)] = Status.SETTLED
        done = status != Status.HORIZON
        if k == n_steps:
            done[:] = True
        if np.any(done):
            gi = idx[done]
            out_x[gi] = x[done]
            out_status[gi] = status[done]
            out_t[gi] = k * dt
            out_lock[gi] = lock_t[done]
            if records is not None and k % record_every != 0:
                j = k // record_every + 1
                if j < records.shape[1]:
                    records[gi, j] = x[done]
            keep = ~done
            if not np.any(keep):
                break
            idx = idx[keep]
            x, ax, lock_t, settle_t = x[keep], ax[keep], lock_t[keep], settle_t[keep]
            b_eq, r_target, s_target, slip_tol = b_eq[keep], r_target[keep], s_target[keep], slip_tol[keep]
            for c in cache.values():
                c[:] = [a[keep] for a in c]
            e1 = type(e1)(*(a[keep] for a in e1))
            f1 = e1.xdot
            u = FiveDofInputs(delta[idx], tf[idx], tr[idx], mu[idx], jf[idx])
        ax1 = e1.ax
        slopes = {}
        for axle, (s_, a_, fz_) in {"front": (e1.s_f, e1.alpha_f, e1.fz_f), "rear": (e1.s_r, e1.alpha_r, e1.fz_r)}.items():
            slope, c_s, c_a, c_fz = cache[axle]
            stale = ~np.isfinite(c_s) | (np.abs(s_ - c_s) > kn.JAC_REUSE_SLIP) \
                | (np.abs(a_ - c_a) > kn.JAC_REUSE_ALPHA_RAD) | (np.abs(fz_ - c_fz) > kn.JAC_REUSE_LOAD_REL * c_fz)
            if np.any(stale):
                where = np.flatnonzero(stale)
                slope[where] = model.slip_slopes(e1, u.mu, where, axle)
                c_s[where], c_a[where], c_fz[where] = s_[where], a_[where], fz_[where]
            slopes[axle] = slope
        block = eq.wheel_jacobian_block(slopes["front"], slopes["rear"], e1.ds_f, e1.ds_r, e1.dsv_f, e1.dsv_r,
                                        e1.dtorque_f, e1.dtorque_r, np.asarray(u.delta_rad), re,
                                        np.asarray(u.front_inertia_kgm2), jr_wheel, m_car)
        gh = gamma * dt
        k1 = f1.copy()
        k1[:, VX], k1[:, WF], k1[:, WR] = eq.implicit_block_solve(gh, f1[:, VX], f1[:, WF], f1[:, WR], *block)
        e2 = model.evaluate(x + dt * k1, u, ax1)
        k2 = e2.xdot - 2.0 * k1
        k2[:, VX], k2[:, WF], k2[:, WR] = eq.implicit_block_solve(gh, k2[:, VX], k2[:, WF], k2[:, WR], *block)
        x_new = x + dt * (1.5 * k1 + 0.5 * k2)
        t_f, t_r = np.asarray(u.torque_front_nm), np.asarray(u.torque_rear_nm)
        x_new[:, WF] = np.where((t_f < 0) & (x[:, WF] >= 0) & (x_new[:, WF] < 0), 0.0, x_new[:, WF])
        x_new[:, WR] = np.where((t_r < 0) & (x[:, WR] >= 0) & (x_new[:, WR] < 0), 0.0, x_new[:, WR])
        x = x_new
        ax = e2.ax
    return BatchResult(out_x, out_status, out_t, out_lock, max_b, max_r, records, dt, record_every)


def simulate_reference(model: FiveDofModel, x0: ArrayLike, inputs: FiveDofInputs, t_end: float,
                       t_eval: ArrayLike | None = None, method: str = "Radau", rtol: float = 1e-9,
                       atol: ArrayLike | None = None):
    """One trajectory with scipy.integrate.solve_ivp (stiff method, exact load
    transfer, no brake-lock projection): the reference for the fixed-step
    scheme. Returns the solve_ivp result (y shape (5, len(t)))."""
    from scipy.integrate import solve_ivp

    y0 = np.asarray(x0, dtype=float).reshape(5)
    if atol is None:
        atol = np.array([1e-8, 1e-8, 1e-9, 1e-7, 1e-7])
    sol = solve_ivp(model.ode(inputs), (0.0, float(t_end)), y0, method=method, rtol=rtol, atol=atol,
                    t_eval=None if t_eval is None else np.asarray(t_eval, dtype=float))
    if not sol.success:
        raise RuntimeError(f"solve_ivp ({method}) failed: {sol.message}")
    return sol
