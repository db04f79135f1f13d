"""5-DoF bicycle model, states (vx, vy, r, w_f, w_r),
numpy form: every method evaluates N states at once (arrays of shape (N, 5)),
with per-trajectory inputs broadcastable to N, for any
:class:`~monitor.tires.base.TireModel` pair (axle models, Fz = axle load).

Equations: :mod:`monitor.vehicle.equations` (shared with the compiled kernel
:mod:`monitor.vehicle.kernel`). Inputs (:class:`FiveDofInputs`): road-wheel
angle delta [rad], net axle torques Tf, Tr [Nm] (positive = propulsion,
negative = brake, which opposes the spin and can lock but never reverse a
wheel), road friction mu [-], and optionally the front-axle spin inertia
[kg m^2] (wheels plus the reflected driveline, :mod:`monitor.vehicle.driveline`).

Longitudinal load transfer (Fz from ax) makes the model an algebraic loop,
since ax depends on the tire forces which depend on Fz. :meth:`derivatives`
with ``ax=None`` solves the loop exactly (secant iteration to 1e-10 m/s^2):
that is the reference ODE used by scipy and by the equilibrium solver. The
fixed-step integrator instead lags ax by one stage (:mod:`monitor.vehicle.integrate`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from monitor.tires.base import STANDSTILL_SPEED_MPS, TireModel
from monitor.vehicle import equations as eq
from monitor.vehicle.params import G, VehicleParams

#: state names, in column order
STATE_NAMES = ("vx", "vy", "r", "wf", "wr")
VX, VY, R, WF, WR = range(5)

#: regularization speed of the brake's Coulomb friction [rad/s]: a locked
#: wheel creeps below this (0.1 rad/s = 3 cm/s at Re = 0.32 m)
BRAKE_LOCK_SPEED_RADPS = 0.1

#: slip-ratio step of the one-sided difference dFx/ds used by the implicit wheel update [-]
FD_SLIP = 1e-4

# layout of the parameter vector shared with the compiled kernel
(P_M, P_IZ, P_LF, P_LR, P_H, P_RE, P_JR, P_G, P_HALF_RHO_CDA, P_FRR, P_V0, P_WLOCK, P_FZMIN_F, P_FZMIN_R) = range(14)
N_PARAMS = 14


@dataclass(frozen=True)
class FiveDofInputs:
    """Inputs held constant over a trajectory; each field is a scalar or an
    array broadcastable to the number of trajectories N.

    delta_rad: road-wheel angle [rad] (steering-wheel angle / steering ratio);
    torque_front_nm, torque_rear_nm: net axle torques [Nm] (+ propulsion,
    - brake; see :func:`monitor.vehicle.excitation.excitation_axle_torques`);
    mu: road friction [-]; front_inertia_kgm2: front-axle spin inertia
    [kg m^2], None = the model's."""

    delta_rad: ArrayLike = 0.0
    torque_front_nm: ArrayLike = 0.0
    torque_rear_nm: ArrayLike = 0.0
    mu: ArrayLike = 1.0
    front_inertia_kgm2: ArrayLike | None = None

    def arrays(self, n: int, default_front_inertia: float) -> tuple[np.ndarray, ...]:
        """(delta, Tf, Tr, mu, Jf) as contiguous float64 arrays of shape (n,)."""
        jf = default_front_inertia if self.front_inertia_kgm2 is None else self.front_inertia_kgm2
        out = []
        for name, v in zip(("delta_rad", "torque_front_nm", "torque_rear_nm", "mu", "front_inertia_kgm2"),
                           (self.delta_rad, self.torque_front_nm, self.torque_rear_nm, self.mu, jf)):
            a = np.asarray(v, dtype=float)
            try:
                a = np.broadcast_to(a.reshape(-1) if a.ndim > 1 else a, (n,))
            except ValueError:
                raise ValueError(f"input {name} of shape {np.shape(v)} does not broadcast to {n} trajectories") from None
            out.append(np.ascontiguousarray(a))
        return tuple(out)

    def take(self, index: np.ndarray, n: int, default_front_inertia: float) -> FiveDofInputs:
        """The inputs of the trajectories ``index`` (of n), as arrays."""
        d, tf, tr, mu, jf = self.arrays(n, default_front_inertia)
        return FiveDofInputs(d[index], tf[index], tr[index], mu[index], jf[index])


class FiveDofEvaluation(NamedTuple):
    """One right-hand-side evaluation (arrays of shape (N,)) [SI]."""

    xdot: np.ndarray  # (N, 5) state derivatives
    ax: np.ndarray  # longitudinal acceleration vx' - vy r [m/s^2] computed from the forces
    jac_wf: np.ndarray  # d(wf')/d(wf) [1/s] (zeros unless requested)
    jac_wr: np.ndarray  # d(wr')/d(wr) [1/s]
    s_f: np.ndarray
    alpha_f: np.ndarray
    s_r: np.ndarray
    alpha_r: np.ndarray
    fz_f: np.ndarray
    fz_r: np.ndarray
    fx_f: np.ndarray
    fy_f: np.ndarray
    fx_r: np.ndarray
    fy_r: np.ndarray
    ds_f: np.ndarray  # ds_f/dw_f [s/rad]
    ds_r: np.ndarray
    dsv_f: np.ndarray  # ds_f/dvx [s/m]
    dsv_r: np.ndarray
    dtorque_f: np.ndarray  # d(net wheel torque)/dw [Nm s/rad] (brake friction)
    dtorque_r: np.ndarray


@dataclass(frozen=True)
class FiveDofModel:
    """The 5-DoF bicycle model (vx, vy, r, wf, wr) with axle tire models.

    front_inertia_kgm2: front-axle spin inertia [kg m^2]; None = two wheels,
    2 * vehicle.wheel_inertia_kgm2 (add the driveline with
    :func:`monitor.vehicle.driveline.front_axle_inertia_kgm2`). The rear axle
    always has two wheels' inertia. Resistances come from the vehicle's
    drag_coefficient_area_m2 and rolling_resistance (0 disables them)."""

    vehicle: VehicleParams
    front_tire: TireModel
    rear_tire: TireModel
    front_inertia_kgm2: float | None = None
    standstill_speed_mps: float = STANDSTILL_SPEED_MPS
    brake_lock_speed_radps: float = BRAKE_LOCK_SPEED_RADPS
    params: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        v = self.vehicle
        fzf, fzr = v.static_axle_loads_n()
        p = np.zeros(N_PARAMS)
        p[P_M], p[P_IZ], p[P_LF], p[P_LR], p[P_H] = v.mass_kg, v.yaw_inertia_kgm2, v.lf_m, v.lr_m, v.cog_height_m
        p[P_RE], p[P_JR], p[P_G] = v.wheel_radius_m, 2.0 * v.wheel_inertia_kgm2, G
        p[P_HALF_RHO_CDA] = 0.5 * v.air_density_kgpm3 * v.drag_coefficient_area_m2
        p[P_FRR], p[P_V0], p[P_WLOCK] = v.rolling_resistance, self.standstill_speed_mps, self.brake_lock_speed_radps
        p[P_FZMIN_F], p[P_FZMIN_R] = 0.05 * fzf, 0.05 * fzr
        p.setflags(write=False)
        object.__setattr__(self, "params", p)
        if self.front_inertia_kgm2 is not None and not self.front_inertia_kgm2 > 0:
            raise ValueError(f"front_inertia_kgm2 must be > 0, got {self.front_inertia_kgm2}")

    @property
    def front_inertia(self) -> float:
        """Front-axle spin inertia in use [kg m^2]."""
        if self.front_inertia_kgm2 is None:
            return 2.0 * self.vehicle.wheel_inertia_kgm2
        return float(self.front_inertia_kgm2)

    @property
    def rear_inertia(self) -> float:
        """Rear-axle spin inertia [kg m^2] (two wheels)."""
        return 2.0 * self.vehicle.wheel_inertia_kgm2

    # ------------------------------------------------------------------ states
    def free_rolling_state(self, vx: ArrayLike, beta: ArrayLike = 0.0, r: ArrayLike = 0.0,
                           delta: ArrayLike = 0.0) -> np.ndarray:
        """States (N, 5) for speed vx [m/s], side-slip beta [rad] and yaw rate r
        [rad/s] with free-rolling wheels (w = v_wheel / Re, zero slip ratio);
        vy = vx tan(beta)."""
        vx, beta, r, delta = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (vx, beta, r, delta)))
        vx, beta, r, delta = (a.reshape(-1) for a in (vx, beta, r, delta))
        vy = vx * np.tan(beta)
        re = self.vehicle.wheel_radius_m
        v_long_f = vx * np.cos(delta) + (vy + self.vehicle.lf_m * r) * np.sin(delta)
        return np.stack([vx, vy, r, v_long_f / re, vx / re], axis=1)

    # ------------------------------------------------------------- evaluation
    def evaluate(self, x: ArrayLike, inputs: FiveDofInputs, ax: ArrayLike, jacobian: bool = False) -> FiveDofEvaluation:
        """Right-hand side at states x (N, 5) with the loads taken at the given
        longitudinal acceleration ax [m/s^2] (scalar or (N,)). With
        ``jacobian`` also the diagonal wheel Jacobians (one extra tire call
        per axle, one-sided difference in s of FD_SLIP)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n = x.shape[0]
        delta, tf, tr, mu, jf = inputs.arrays(n, self.front_inertia)
        p = self.params
        vx, vy, r, wf, wr = x[:, VX], x[:, VY], x[:, R], x[:, WF], x[:, WR]
        s_f, a_f, s_r, a_r, dsf, dsr, dsv_f, dsv_r = eq.axle_slips(vx, vy, r, wf, wr, delta, p[P_LF], p[P_LR], p[P_RE], p[P_V0])
        ax = np.broadcast_to(np.asarray(ax, dtype=float), (n,))
        fz_f, fz_r = eq.axle_loads(ax, p[P_M], p[P_LF], p[P_LR], p[P_H], p[P_G], p[P_FZMIN_F], p[P_FZMIN_R])
        fx_f, fy_f = self.front_tire.forces(s_f, a_f, fz_f, mu)
        fx_r, fy_r = self.rear_tire.forces(s_r, a_r, fz_r, mu)
        f_res = eq.resistance_force(vx, p[P_M], p[P_G], p[P_FRR], p[P_HALF_RHO_CDA], p[P_V0])
        dvx, dvy, dr, ax_new = eq.body_accelerations(vx, vy, r, delta, fx_f, fy_f, fx_r, fy_r, f_res,
                                                     p[P_M], p[P_IZ], p[P_LF], p[P_LR])
        torque_f, dtorque_f = eq.wheel_torque(tf, wf, p[P_WLOCK])
        torque_r, dtorque_r = eq.wheel_torque(tr, wr, p[P_WLOCK])
        if jacobian:
            h_f = np.where(s_f > 0.0, -FD_SLIP, FD_SLIP)
            h_r = np.where(s_r > 0.0, -FD_SLIP, FD_SLIP)
            dfx_f = (self.front_tire.forces(s_f + h_f, a_f, fz_f, mu)[0] - fx_f) / h_f
            dfx_r = (self.rear_tire.forces(s_r + h_r, a_r, fz_r, mu)[0] - fx_r) / h_r
        else:
            dfx_f = dfx_r = np.zeros(n)
        dwf, jac_f = eq.wheel_acceleration(torque_f, dtorque_f, fx_f, dfx_f, dsf, p[P_RE], jf)
        dwr, jac_r = eq.wheel_acceleration(torque_r, dtorque_r, fx_r, dfx_r, dsr, p[P_RE], p[P_JR])
        xdot = np.stack([dvx, dvy, dr, dwf, dwr], axis=1)
        if not jacobian:
            jac_f = jac_r = np.zeros(n)
        return FiveDofEvaluation(xdot, ax_new, jac_f, jac_r, s_f, a_f, s_r, a_r, fz_f, fz_r, fx_f, fy_f, fx_r, fy_r,
                                 dsf, dsr, dsv_f, dsv_r, dtorque_f, dtorque_r)

    def slip_slopes(self, ev: FiveDofEvaluation, mu: ArrayLike, index: np.ndarray | None = None,
                    axle: str = "front") -> np.ndarray:
        """dFx/ds [N] of one axle at the slips of ``ev`` (one-sided difference
        of FD_SLIP towards s = 0), for the trajectories ``index`` (None = all)."""
        sel = slice(None) if index is None else index
        tire = self.front_tire if axle == "front" else self.rear_tire
        s, a, fz, fx = ((ev.s_f, ev.alpha_f, ev.fz_f, ev.fx_f) if axle == "front"
                        else (ev.s_r, ev.alpha_r, ev.fz_r, ev.fx_r))
        s, a, fz, fx = s[sel], a[sel], fz[sel], fx[sel]
        mu = np.broadcast_to(np.asarray(mu, dtype=float), ev.s_f.shape)[sel]
        h = np.where(s > 0.0, -FD_SLIP, FD_SLIP)
        return (tire.forces(s + h, a, fz, mu)[0] - fx) / h

    def solve_ax(self, x: ArrayLike, inputs: FiveDofInputs, ax0: ArrayLike = 0.0, tol: float = 1e-10,
                 max_iter: int = 30) -> np.ndarray:
        """The longitudinal acceleration [m/s^2] consistent with its own load
        transfer: the root of g(ax) = A(ax) - ax, A the acceleration computed
        from the forces at loads Fz(ax) (secant iteration, per trajectory)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n = x.shape[0]
        a0 = np.broadcast_to(np.asarray(ax0, dtype=float), (n,)).copy()
        g0 = self.evaluate(x, inputs, a0).ax - a0
        a1 = a0 + g0
        g1 = self.evaluate(x, inputs, a1).ax - a1
        for _ in range(max_iter):
            done = np.abs(g1) <= tol
            if np.all(done | ~np.isfinite(g1)):
                break
            denom = g1 - g0
            safe = np.abs(denom) > 1e-300
            step = np.where(safe, -g1 * (a1 - a0) / np.where(safe, denom, 1.0), g1)
            a0, g0 = a1, g1
            a1 = np.where(done, a1, a1 + step)
            g1 = np.where(done, g1, self.evaluate(x, inputs, a1).ax - a1)
        return a1

    def derivatives(self, x: ArrayLike, inputs: FiveDofInputs, ax: ArrayLike | None = None) -> np.ndarray:
        """State derivatives (N, 5) [SI]; ``ax=None`` solves the load-transfer
        loop exactly (:meth:`solve_ax`), otherwise the loads use the given ax."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if ax is None:
            ax = self.solve_ax(x, inputs)
        return self.evaluate(x, inputs, ax).xdot

    def evaluate_consistent(self, x: ArrayLike, inputs: FiveDofInputs) -> FiveDofEvaluation:
        """:meth:`evaluate` at the loop-solved ax (all axle quantities)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        return self.evaluate(x, inputs, self.solve_ax(x, inputs))

    def ode(self, inputs: FiveDofInputs):
        """f(t, y) for scipy.integrate.solve_ivp: one trajectory (y shape (5,)),
        scalar inputs, exact load transfer."""

        def f(_t: float, y: np.ndarray) -> np.ndarray:
            return self.derivatives(y[None, :], inputs)[0]

        return f
