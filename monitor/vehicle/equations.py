"""Elementwise equations of the 5-DoF bicycle model, written once and used
twice: called on numpy arrays by the numpy model
(:mod:`monitor.vehicle.fivedof`) and compiled with numba for the scalar
trajectory kernel (:mod:`monitor.vehicle.kernel`). Only arithmetic and ``np.``
ufuncs that both numpy (broadcasting) and numba (scalars) accept are used, so
both paths evaluate the same formulas.

Symbols (SI): vx, vy [m/s] body-axis CoG velocity, r [rad/s] yaw rate
(ISO 8855, + left), wf, wr [rad/s] axle spin rates, delta [rad] road-wheel
angle, lf, lr [m] CoG-axle distances, Re [m] rolling radius, v0 [m/s] the
standstill speed.

Standstill: the slip denominators are floored at v0 (s = (w Re - v) /
max(|w Re|, |v|, v0), alpha = atan(v_lat / max(v_long, v0))), so below v0 the
slips fade linearly to 0 with the speeds instead of jumping to 0: forces stay
finite and continuous at standstill, and above v0 they are the usual slip ratio
and slip angle. The model is meant for forward motion (vx >= 0).
"""

from __future__ import annotations

import numpy as np
from numba import njit

import monitor.numba_cache  # noqa: F401  (numba's on-disk cache made process-safe before anything compiles)


@njit(cache=True)
def slip_ratio_and_rate(w_re, v, v0):
    """(Compiled; works on scalars and numpy arrays alike, so the other
    shared functions can call it in both forms.) Slip ratio
    s = (w Re - v) / max(|w Re|, |v|, v0) [-] (seed eq. 2.1) and its
    derivatives ds/d(w Re), ds/dv [s/m] (for the implicit wheel update).

    ``w_re`` [m/s] is the circumferential wheel speed, ``v`` [m/s] the
    wheel-centre speed along the wheel plane."""
    aw = np.abs(w_re)
    av = np.abs(v)
    d = np.maximum(np.maximum(aw, av), v0)
    s = (w_re - v) / d
    by_wheel = aw >= np.maximum(av, v0)
    by_centre = (av > aw) & (av >= v0)
    ds_dw = (1.0 - by_wheel * s * np.sign(w_re)) / d
    ds_dv = -(1.0 + by_centre * s * np.sign(v)) / d
    return s, ds_dw, ds_dv


def axle_slips(vx, vy, r, wf, wr, delta, lf, lr, re, v0):
    """Axle slips of the bicycle model.

    Returns (s_f, alpha_f, s_r, alpha_r, ds_f/dw_f, ds_r/dw_r [s/rad],
    ds_f/dvx, ds_r/dvx [s/m]): slip ratios [-], slip angles [rad] and the
    slip-ratio sensitivities used by the implicit wheel update. The front
    wheel-plane speed is vx cos(delta) + (vy + lf r) sin(delta);
    alpha_f = atan(v_lat / v_long) in wheel axes, which equals
    atan((vy + lf r) / vx) - delta; alpha_r = atan((vy - lr r) / vx)."""
    cd = np.cos(delta)
    sd = np.sin(delta)
    vyf = vy + lf * r
    v_long_f = vx * cd + vyf * sd
    v_lat_f = vyf * cd - vx * sd
    alpha_f = np.arctan(v_lat_f / np.maximum(v_long_f, v0))
    alpha_r = np.arctan((vy - lr * r) / np.maximum(vx, v0))
    s_f, dsw_f, dsv_f = slip_ratio_and_rate(wf * re, v_long_f, v0)
    s_r, dsw_r, dsv_r = slip_ratio_and_rate(wr * re, vx, v0)
    return s_f, alpha_f, s_r, alpha_r, dsw_f * re, dsw_r * re, dsv_f * cd, dsv_r


def axle_loads(ax, m, lf, lr, h, g, fz_min_f, fz_min_r):
    """Axle loads with longitudinal load transfer [N]:
    Fzf = m (g lr - h ax) / L, Fzr = m (g lf + h ax) / L, floored at
    fz_min_* (a guard only; unreachable for |ax| < g lf / h)."""
    wl = m / (lf + lr)
    fzf = np.maximum(wl * (g * lr - h * ax), fz_min_f)
    fzr = np.maximum(wl * (g * lf + h * ax), fz_min_r)
    return fzf, fzr


def wheel_torque(t_axle, w, w_lock):
    """Net torque on an axle's wheels [Nm] from the axle torque input
    ``t_axle`` [Nm], and the Jacobian entry d/dw [Nm s/rad] the implicit
    wheel update uses.

    A positive input is propulsion and acts as given. A negative input is a
    brake torque of magnitude Tb = -t_axle: Coulomb friction opposing the
    spin, regularized as -Tb sat(w / w_lock), so it stops the wheel (a locked
    wheel creeps below w_lock [rad/s]) but never spins it backwards. The
    Jacobian entry is -Tb / max(|w|, w_lock): the exact slope inside the
    regularization band and the secant (torque / w) outside it, so a wheel
    braked towards standstill is already treated implicitly in the step that
    reaches the band (the ROS2-W scheme stays second order for any such
    entry)."""
    brake = np.maximum(-t_axle, 0.0)
    x = w / w_lock
    torque = np.maximum(t_axle, 0.0) - brake * np.minimum(np.maximum(x, -1.0), 1.0)
    dtorque = -brake / np.maximum(np.abs(w), w_lock)
    return torque, dtorque


def resistance_force(vx, m, g, rolling_resistance, half_rho_cda, v0):
    """Driving resistance [N]: aerodynamic 0.5 rho Cd A vx |vx| plus rolling
    f_rr m g sat(vx / v0) (smooth through standstill). Zero coefficients
    disable either term."""
    return half_rho_cda * vx * np.abs(vx) + rolling_resistance * m * g * np.minimum(np.maximum(vx / v0, -1.0), 1.0)


def body_accelerations(vx, vy, r, delta, fxf, fyf, fxr, fyr, f_res, m, iz, lf, lr):
    """Body equations of the 5-DoF model (tire forces in wheel axes [N]):

        m (vx' - vy r) = Fxf cos d - Fyf sin d + Fxr - F_resist
        m (vy' + vx r) = Fxf sin d + Fyf cos d + Fyr
        Iz r'          = lf (Fxf sin d + Fyf cos d) - lr Fyr

    Returns (vx', vy' [m/s^2], r' [rad/s^2], ax [m/s^2]) with ax = vx' - vy r
    the longitudinal acceleration that drives the load transfer."""
    cd = np.cos(delta)
    sd = np.sin(delta)
    fx_body_f = fxf * cd - fyf * sd
    fy_body_f = fxf * sd + fyf * cd
    ax = (fx_body_f + fxr - f_res) / m
    dvx = ax + vy * r
    dvy = (fy_body_f + fyr) / m - vx * r
    dr = (lf * fy_body_f - lr * fyr) / iz
    return dvx, dvy, dr, ax


def wheel_acceleration(torque, dtorque_dw, fx, dfx_ds, ds_dw, re, inertia):
    """Wheel spin equation J w' = T - Re Fx [rad/s^2] and
    its diagonal Jacobian dw'/dw [1/s] = (dT/dw - Re dFx/ds ds/dw) / J."""
    dw = (torque - re * fx) / inertia
    jac = (dtorque_dw - re * dfx_ds * ds_dw) / inertia
    return dw, jac


def wheel_jacobian_block(k_f, k_r, dsw_f, dsw_r, dsv_f, dsv_r, dtq_f, dtq_r, delta, re, jf, jr, m):
    """The stiff block of the Jacobian, over (vx, w_f, w_r), that the
    implicit update uses: returns (a, b_f, b_r, c_f, c_r, d_f, d_r) with
    a = dvx'/dvx, b = dvx'/dw, c = dw'/dvx, d = dw'/dw [SI], from the slip
    slopes k = dFx/ds [N] (negative, post-peak slopes are taken as 0: those
    wheel modes are unstable and left explicit), the slip sensitivities of
    :func:`axle_slips` and the brake-friction terms dT/dw [Nm s/rad].
    Lateral and yaw couplings are not stiff and are left out."""
    kf = np.maximum(k_f, 0.0)
    kr = np.maximum(k_r, 0.0)
    cd = np.cos(delta)
    a = (cd * kf * dsv_f + kr * dsv_r) / m
    b_f = cd * kf * dsw_f / m
    b_r = kr * dsw_r / m
    c_f = -re * kf * dsv_f / jf
    c_r = -re * kr * dsv_r / jr
    d_f = (np.minimum(dtq_f, 0.0) - re * kf * dsw_f) / jf
    d_r = (np.minimum(dtq_r, 0.0) - re * kr * dsw_r) / jr
    return a, b_f, b_r, c_f, c_r, d_f, d_r


def implicit_block_solve(gh, rhs_v, rhs_wf, rhs_wr, a, b_f, b_r, c_f, c_r, d_f, d_r):
    """Solve (I - gh J) k = rhs on the (vx, w_f, w_r) block of
    :func:`wheel_jacobian_block` (arrow matrix, closed-form elimination);
    gh = gamma dt [s]. Returns (k_vx, k_wf, k_wr)."""
    den_f = 1.0 - gh * d_f
    den_r = 1.0 - gh * d_r
    schur = 1.0 - gh * a - gh * gh * (b_f * c_f / den_f + b_r * c_r / den_r)
    k_v = (rhs_v + gh * (b_f * rhs_wf / den_f + b_r * rhs_wr / den_r)) / schur
    k_wf = (rhs_wf + gh * c_f * k_v) / den_f
    k_wr = (rhs_wr + gh * c_r * k_v) / den_r
    return k_v, k_wf, k_wr


def side_slip(vx, vy):
    """Side-slip angle beta = atan(vy / vx) [rad]."""
    return np.arctan2(vy, vx)


def side_slip_rate(vx, vy, dvx, dvy):
    """d(beta)/dt [rad/s] = (vx vy' - vy vx') / (vx^2 + vy^2)."""
    return (vx * dvy - vy * dvx) / np.maximum(vx * vx + vy * vy, 1e-12)


# numba-compiled twins for the trajectory kernel (same source)
slip_ratio_and_rate_nb = slip_ratio_and_rate
axle_slips_nb = njit(cache=True)(axle_slips)
axle_loads_nb = njit(cache=True)(axle_loads)
wheel_torque_nb = njit(cache=True)(wheel_torque)
resistance_force_nb = njit(cache=True)(resistance_force)
body_accelerations_nb = njit(cache=True)(body_accelerations)
wheel_acceleration_nb = njit(cache=True)(wheel_acceleration)
side_slip_nb = njit(cache=True)(side_slip)
wheel_jacobian_block_nb = njit(cache=True)(wheel_jacobian_block)
implicit_block_solve_nb = njit(cache=True)(implicit_block_solve)
side_slip_rate_nb = njit(cache=True)(side_slip_rate)
