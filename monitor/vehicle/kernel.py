"""Compiled (numba) batch integrator of the 5-DoF bicycle model with Magic
Formula axle tires: the kernel calls the tire kernel
:func:`monitor.tires.magic_formula_kernel.mf_forces` directly (front and rear
parameter vectors from ``MagicFormula.kernel_params()``). Calling it as a
global rather than taking the tire function as an argument keeps the
compiled code cacheable on disk (numba does not cache functions whose
arguments are other compiled functions).

Same equations as the numpy model (:mod:`monitor.vehicle.equations`), same
scheme and stop rule as :func:`monitor.vehicle.integrate.simulate_batch`
(documented there): ROS2 with the diagonal wheel Jacobian, ax lagged one
stage, brake-lock projection. One trajectory at a time (outer loop over
trajectories, inner loop over steps), so settled or diverged trajectories
stop early at no cost to the others.
"""

from __future__ import annotations

import math

from numba import njit

import monitor.tires.magic_formula_kernel as mfk
import monitor.tires.slip as slip
import monitor.vehicle.equations as equations
import monitor.vehicle.fivedof as fivedof
from monitor.numba_cache import drop_stale_cache

# numba's cache is keyed on this file only: drop it when the shared
# equations, the tire kernel and its slip helpers or the parameter layout
# (fivedof's P_* constants are frozen into the machine code) change
drop_stale_cache(__file__, [equations, fivedof, mfk, slip])

from monitor.tires.magic_formula_kernel import mf_forces  # noqa: E402 - after the cache check above
from monitor.vehicle.equations import (  # noqa: E402
    axle_loads_nb,
    axle_slips_nb,
    body_accelerations_nb,
    implicit_block_solve_nb,
    resistance_force_nb,
    side_slip_rate_nb,
    wheel_acceleration_nb,
    wheel_jacobian_block_nb,
    wheel_torque_nb,
)
from monitor.vehicle.fivedof import (  # noqa: E402
    FD_SLIP,
    P_FRR,
    P_FZMIN_F,
    P_FZMIN_R,
    P_G,
    P_H,
    P_HALF_RHO_CDA,
    P_IZ,
    P_JR,
    P_LF,
    P_LR,
    P_M,
    P_RE,
    P_V0,
    P_WLOCK,
)

#: ROS2 (Verwer et al. 1999) parameter gamma = 1 + 1/sqrt(2): L-stable, order 2 for any Jacobian
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)

# ---- status codes (see monitor.vehicle.integrate.Status) --------------------
ST_HORIZON, ST_SETTLED, ST_BETA, ST_YAW, ST_SLOW, ST_LOCK, ST_NONFINITE = 0, 1, 2, 3, 4, 5, 6

# ---- stop-rule vector layout -------------------------------------------------
(
    RULE_BETA_MAX, RULE_R_MAX, RULE_VX_MIN, RULE_LOCK_SLIP, RULE_LOCK_MAX_S,
    RULE_SETTLE_ON, RULE_SETTLE_BETA_RATE, RULE_SETTLE_R_RATE, RULE_SETTLE_WHEEL,
    RULE_SETTLE_HOLD_S, RULE_SETTLE_BETA_TOL, RULE_SETTLE_R_TOL, RULE_SETTLE_SLIP_TOL,
) = range(13)
N_RULE = 13

#: the wheel Jacobian's dFx/ds is re-evaluated only when the axle's slip
#: ratio, slip angle or load moved this far from where it was last taken
#: (the W-method stays second order with a stale Jacobian; this bounds the
#: staleness so the stiff wheel modes stay accurately damped)
JAC_REUSE_SLIP = 0.002
JAC_REUSE_ALPHA_RAD = 0.0035
JAC_REUSE_LOAD_REL = 0.02


@njit(cache=True)
def rhs_scalar(vx, vy, r, wf, wr, delta, tf, tr, mu, jf, ax, p, pf, pr):
    """One right-hand-side evaluation for one trajectory. Returns
    (vx', vy', r', wf', wr', ax, then per axle (front, rear): s, alpha, Fz,
    Fx, ds/dw, ds/dvx, dT/dw) for the wheel Jacobian."""
    s_f, a_f, s_r, a_r, dsf, dsr, dsv_f, dsv_r = axle_slips_nb(vx, vy, r, wf, wr, delta, p[P_LF], p[P_LR], p[P_RE], p[P_V0])
    fz_f, fz_r = axle_loads_nb(ax, p[P_M], p[P_LF], p[P_LR], p[P_H], p[P_G], p[P_FZMIN_F], p[P_FZMIN_R])
    fx_f, fy_f = mf_forces(s_f, a_f, fz_f, mu, pf)
    fx_r, fy_r = mf_forces(s_r, a_r, fz_r, mu, pr)
    f_res = resistance_force_nb(vx, p[P_M], p[P_G], p[P_FRR], p[P_HALF_RHO_CDA], p[P_V0])
    dvx, dvy, dr, ax_new = body_accelerations_nb(vx, vy, r, delta, fx_f, fy_f, fx_r, fy_r, f_res,
                                                 p[P_M], p[P_IZ], p[P_LF], p[P_LR])
    torque_f, dtorque_f = wheel_torque_nb(tf, wf, p[P_WLOCK])
    torque_r, dtorque_r = wheel_torque_nb(tr, wr, p[P_WLOCK])
    dwf = wheel_acceleration_nb(torque_f, dtorque_f, fx_f, 0.0, dsf, p[P_RE], jf)[0]
    dwr = wheel_acceleration_nb(torque_r, dtorque_r, fx_r, 0.0, dsr, p[P_RE], p[P_JR])[0]
    return (dvx, dvy, dr, dwf, dwr, ax_new,
            s_f, a_f, fz_f, fx_f, dsf, dsv_f, dtorque_f,
            s_r, a_r, fz_r, fx_r, dsr, dsv_r, dtorque_r)


@njit(cache=True)
def slip_slope(s, alpha, fz, mu, fx, pt):
    """dFx/ds [N] by a one-sided difference of FD_SLIP towards s = 0."""
    h = -FD_SLIP if s > 0.0 else FD_SLIP
    return (mf_forces(s + h, alpha, fz, mu, pt)[0] - fx) / h


@njit(cache=True)
def slope_is_stale(s, alpha, fz, s_c, alpha_c, fz_c):
    """True when the cached dFx/ds (taken at s_c, alpha_c, fz_c) must be
    recomputed (JAC_REUSE_* limits)."""
    return (abs(s - s_c) > JAC_REUSE_SLIP or abs(alpha - alpha_c) > JAC_REUSE_ALPHA_RAD
            or abs(fz - fz_c) > JAC_REUSE_LOAD_REL * fz_c)


@njit(cache=True)
def simulate_kernel(x0, delta, tf, tr, mu, jf, p, pf, pr, dt, n_steps, rule, beta_eq, r_eq, s_eq,
                    record_every, out_x, out_status, out_t, out_lock_t, out_max_beta, out_max_r, out_rec):
    """Integrate N trajectories (rows of x0) for up to n_steps steps of dt [s].
    Writes final states, status, stop time, rear-lock time, max |beta|, max
    |r| and (record_every > 0) every record_every-th state into out_rec
    (pre-filled with NaN by the caller)."""
    n = x0.shape[0]
    for i in range(n):
        vx, vy, r, wf, wr = x0[i, 0], x0[i, 1], x0[i, 2], x0[i, 3], x0[i, 4]
        d_i, tf_i, tr_i, mu_i, jf_i = delta[i], tf[i], tr[i], mu[i], jf[i]
        slip_tol = rule[RULE_SETTLE_SLIP_TOL] * mu_i if math.isfinite(rule[RULE_SETTLE_SLIP_TOL]) else math.inf
        ax = 0.0
        for _ in range(3):  # initial load transfer by fixed-point iteration
            ax = rhs_scalar(vx, vy, r, wf, wr, d_i, tf_i, tr_i, mu_i, jf_i, ax, p, pf, pr)[5]
        # cached slip slopes (NaN: take at the first step)
        sl_f = 0.0
        sl_r = 0.0
        c_sf, c_af, c_fzf = math.nan, math.nan, math.nan
        c_sr, c_ar, c_fzr = math.nan, math.nan, math.nan
        re = p[P_RE]
        lock_t = 0.0
        settle_t = 0.0
        status = ST_HORIZON
        n_done = n_steps
        max_b = 0.0
        max_r = 0.0
        for k in range(n_steps + 1):
            if record_every > 0 and k % record_every == 0:
                j = k // record_every
                out_rec[i, j, 0] = vx
                out_rec[i, j, 1] = vy
                out_rec[i, j, 2] = r
                out_rec[i, j, 3] = wf
                out_rec[i, j, 4] = wr
            (f_vx, f_vy, f_r, f_wf, f_wr, ax1, s_f, a_f, fz_f, fx_f, ds_f, dsv_f, dt_f,
             s_r, a_r, fz_r, fx_r, ds_r, dsv_r, dt_r) = rhs_scalar(
                vx, vy, r, wf, wr, d_i, tf_i, tr_i, mu_i, jf_i, ax, p, pf, pr)
            beta = math.atan2(vy, vx)
            ab = abs(beta)
            ar = abs(r)
            if ab > max_b:
                max_b = ab
            if ar > max_r:
                max_r = ar
            if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(r) and math.isfinite(wf)
                    and math.isfinite(wr) and math.isfinite(f_vx) and math.isfinite(f_wr) and math.isfinite(f_wf)):
                status = ST_NONFINITE
            elif ab > rule[RULE_BETA_MAX]:
                status = ST_BETA
            elif ar > rule[RULE_R_MAX]:
                status = ST_YAW
            elif vx < rule[RULE_VX_MIN]:
                status = ST_SLOW
            else:
                if s_r < rule[RULE_LOCK_SLIP]:
                    lock_t += dt
                    if lock_t > rule[RULE_LOCK_MAX_S]:
                        status = ST_LOCK
                else:
                    lock_t = 0.0
                if status == ST_HORIZON and rule[RULE_SETTLE_ON] > 0.0:
                    beta_dot = side_slip_rate_nb(vx, vy, f_vx, f_vy)
                    calm = (abs(beta_dot) < rule[RULE_SETTLE_BETA_RATE] and abs(f_r) < rule[RULE_SETTLE_R_RATE]
                            and abs(f_wf * re - f_vx) < rule[RULE_SETTLE_WHEEL]
                            and abs(f_wr * re - f_vx) < rule[RULE_SETTLE_WHEEL]
                            and abs(beta - beta_eq[i]) < rule[RULE_SETTLE_BETA_TOL]
                            and abs(r - r_eq[i]) < rule[RULE_SETTLE_R_TOL]
                            and abs(s_r - s_eq[i]) < slip_tol)
                    if calm:
                        settle_t += dt
                        if settle_t >= rule[RULE_SETTLE_HOLD_S]:
                            status = ST_SETTLED
                    else:
                        settle_t = 0.0
            if status != ST_HORIZON or k == n_steps:
                n_done = k
                break
            # ROS2 stage 1 (diagonal implicit wheel part; unstable wheel modes explicit)
            if not math.isfinite(c_sf) or slope_is_stale(s_f, a_f, fz_f, c_sf, c_af, c_fzf):
                sl_f = slip_slope(s_f, a_f, fz_f, mu_i, fx_f, pf)
                c_sf, c_af, c_fzf = s_f, a_f, fz_f
            if not math.isfinite(c_sr) or slope_is_stale(s_r, a_r, fz_r, c_sr, c_ar, c_fzr):
                sl_r = slip_slope(s_r, a_r, fz_r, mu_i, fx_r, pr)
                c_sr, c_ar, c_fzr = s_r, a_r, fz_r
            a_, b_f, b_r, c_f, c_r, d_f, d_r = wheel_jacobian_block_nb(
                sl_f, sl_r, ds_f, ds_r, dsv_f, dsv_r, dt_f, dt_r, d_i, re, jf_i, p[P_JR], p[P_M])
            gh = ROS2_GAMMA * dt
            k1_vx, k1_wf, k1_wr = implicit_block_solve_nb(gh, f_vx, f_wf, f_wr, a_, b_f, b_r, c_f, c_r, d_f, d_r)
            g = rhs_scalar(vx + dt * k1_vx, vy + dt * f_vy, r + dt * f_r, wf + dt * k1_wf, wr + dt * k1_wr,
                           d_i, tf_i, tr_i, mu_i, jf_i, ax1, p, pf, pr)
            k2_vx, k2_wf, k2_wr = implicit_block_solve_nb(gh, g[0] - 2.0 * k1_vx, g[3] - 2.0 * k1_wf,
                                                          g[4] - 2.0 * k1_wr, a_, b_f, b_r, c_f, c_r, d_f, d_r)
            wf_new = wf + dt * (1.5 * k1_wf + 0.5 * k2_wf)
            wr_new = wr + dt * (1.5 * k1_wr + 0.5 * k2_wr)
            vx_new = vx + dt * (1.5 * k1_vx + 0.5 * k2_vx)
            # a brake stops a wheel, it never reverses it
            if tf_i < 0.0 and wf >= 0.0 and wf_new < 0.0:
                wf_new = 0.0
            if tr_i < 0.0 and wr >= 0.0 and wr_new < 0.0:
                wr_new = 0.0
            vx = vx_new
            vy = vy + dt * (0.5 * f_vy + 0.5 * g[1])
            r = r + dt * (0.5 * f_r + 0.5 * g[2])
            wf = wf_new
            wr = wr_new
            ax = g[5]
        out_x[i, 0] = vx
        out_x[i, 1] = vy
        out_x[i, 2] = r
        out_x[i, 3] = wf
        out_x[i, 4] = wr
        out_status[i] = status
        out_t[i] = n_done * dt
        out_lock_t[i] = lock_t
        out_max_beta[i] = max_b
        out_max_r[i] = max_r
        if record_every > 0 and n_done % record_every != 0:
            j = n_done // record_every + 1
            if j < out_rec.shape[1]:
                out_rec[i, j, 0] = vx
                out_rec[i, j, 1] = vy
                out_rec[i, j, 2] = r
                out_rec[i, j, 3] = wf
                out_rec[i, j, 4] = wr
