"""The numba kernel of the two-track plant: integrates the planar body (vx,
vy, r, X, Y, psi), four wheel spin rates, the load-transfer filters and the
actuator lags over a block of internal steps with the inputs held.

Equations (ISO 8855, SI units; wheel order fl, fr, rl, rr):

- wheel-centre velocity in body axes: v_i = (vx - r y_i, vy + r x_i); in the
  wheel frame (steer angle delta_i): v_long, v_lat.
- slip ratio (seed eq. 2.1), slip angle
  alpha_i = atan2(v_lat, |v_long|); both 0 below the standstill speed.
- tire forces per wheel from the PAC2002 Magic Formula under combined slip,
  :func:`monitor.tires.magic_formula_kernel.mf_forces` (s, alpha, Fz, mu,
  coef[i]) -> (Fx, Fy) in the wheel frame, row i of ``coef`` the wheel's
  parameter vector; rotated into body axes.
- body: m (vx' - vy r) = sum Fx - F_drag; m (vy' + vx r) = sum Fy;
  Iz r' = sum (x_i Fy_i - y_i Fx_i).
- loads, quasi-static from the lagged accelerations (ax_f, ay_f):
  Fz_i = Fz_i,static -+ m h ax_f / (2 L) -+ phi_axle m h ay_f / t_axle, with
  phi_f the front share of the roll stiffness; a lifted wheel is clamped at 0.
- wheels: J w_i' = T_drive,i - Re Fx_i - T_brake,i sat(w_i / w_eps) -
  f_rr Fz_i Re sat(w_i / w_eps); the front pair drives through an open
  differential whose carrier carries the reflected engine inertia
  J_e (i_gear i_final)^2, so the two front wheels are one 2x2 system.
  Brakes are regularized Coulomb friction (w_eps = 0.05 rad/s: a locked wheel
  creeps at under 2 cm/s).

Integration: the wheel modes are stiff (time constant J v / (Re^2 C_x), about
1 ms at 30 km/h), so wheel speeds use a linearly implicit Euler step with the
diagonal Jacobian d(net torque)/dw taken numerically from a second tire
evaluation at w + 1e-4 rad/s (the steady state is exact, the step is stable
for any dt). The body uses semi-implicit (symplectic) Euler; load transfer
and the actuators use the exact discretization of their first-order lags.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

import monitor.tires.magic_formula_kernel as mfk
import monitor.tires.slip as slip
from monitor.numba_cache import drop_stale_cache
from monitor.tires.magic_formula_kernel import mf_forces

# the tire kernel (and its slip helpers) is compiled into evaluate/derivatives/advance
drop_stale_cache(__file__, [mfk, slip])

# ---- state vector -----------------------------------------------------------
S_X, S_Y, S_PSI, S_VX, S_VY, S_R = 0, 1, 2, 3, 4, 5
S_W = 6  # 6..9 wheel spin rates fl, fr, rl, rr [rad/s]
S_AXF, S_AYF = 10, 11  # lagged accelerations for the load transfer [m/s^2]
S_TE = 12  # engine torque (after the drive lag) [Nm]
S_TB = 13  # 13..16 brake torques per wheel (after the brake lag) [Nm]
S_T = 17  # time [s]
N_STATE = 18

# ---- inputs held over one block ---------------------------------------------
I_SW0, I_SW1 = 0, 1  # steering-wheel angle at block start and end [rad] (linear in between)
I_TE_CMD = 2  # engine torque command [Nm]
I_RATIO = 3  # total ratio i_gear * i_final [-] (0 = neutral)
I_TB_CMD = 4  # 4..7 brake torque commands per wheel [Nm]
I_MU = 8  # 8..11 road friction under each wheel [-]
N_INPUT = 12

# ---- parameters -------------------------------------------------------------
(
    P_M, P_IZ, P_LF, P_LR, P_H, P_TF, P_TR, P_RE, P_JW, P_SR,
    P_JE, P_ETA, P_TAU_D, P_TAU_B, P_TAU_LT, P_PHI_F, P_CDA, P_RHO, P_FRR,
    P_ACK, P_VSTAND, P_G,
) = range(22)
N_PARAM = 22

# ---- record columns (one row per internal step, after the step) -------------
R_T, R_X, R_Y, R_PSI, R_VX, R_VY, R_R = range(7)
R_W = 7  # 7..10
R_SW = 11  # steering-wheel angle [rad]
R_DELTA = 12  # 12..15 road-wheel angles [rad]
R_FZ = 16  # 16..19
R_FX = 20  # 20..23 wheel-frame longitudinal tire force [N]
R_FY = 24  # 24..27 wheel-frame lateral tire force [N]
R_S = 28  # 28..31 slip ratio [-]
R_ALPHA = 32  # 32..35 slip angle [rad]
R_AX, R_AY = 36, 37  # body accelerations (IMU specific force, no gravity terms) [m/s^2]
R_TE = 38  # engine torque [Nm]
R_TP = 39  # front-axle propulsion torque Te i eta [Nm]
R_TB = 40  # 40..43 brake torques [Nm]
R_RDOT = 44  # yaw acceleration [rad/s^2]
R_ENGINE_SPEED = 45  # engine speed (carrier speed x ratio) [rad/s]
N_RECORD = 46

_W_EPS = 0.05  # brake / rolling-resistance regularization speed [rad/s]
_DW = 1e-4  # perturbation for the numeric wheel Jacobian [rad/s]


@njit(cache=True, inline="always")
def _sat(x):
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


@njit(cache=True, inline="always")
def slip_ratio(w_re, v_long, v_stand):
    """Seed eq. 2.1; 0 below the standstill speed."""
    aw = abs(w_re)
    av = abs(v_long)
    if aw < v_stand and av < v_stand:
        return 0.0
    if aw > av:
        return (w_re - v_long) / aw
    return (w_re - v_long) / av


@njit(cache=True)
def road_wheel_angles(sw, ratio, wheelbase, track_front, ackermann, out):
    """Road-wheel angles [rad] of fl, fr, rl, rr into ``out`` for the
    steering-wheel angle sw [rad]: delta = sw / ratio, blended by
    ``ackermann`` (0..1) toward the Ackermann angles
    atan(L / (R -+ t/2)) of the inner/outer wheel; rear wheels 0."""
    d0 = sw / ratio
    if ackermann > 0.0 and abs(d0) > 1e-6:
        rad = wheelbase / math.tan(d0)  # signed turn radius of the front axle centre
        d_left = math.atan(wheelbase / (rad - 0.5 * track_front))
        d_right = math.atan(wheelbase / (rad + 0.5 * track_front))
        out[0] = d0 + ackermann * (d_left - d0)
        out[1] = d0 + ackermann * (d_right - d0)
    else:
        out[0] = d0
        out[1] = d0
    out[2] = 0.0
    out[3] = 0.0


# ---- auxiliary outputs of evaluate() -----------------------------------------
A_DELTA = 0  # 0..3 road-wheel angles [rad]
A_FZ = 4  # 4..7 wheel loads [N]
A_FX = 8  # 8..11 wheel-frame longitudinal forces [N]
A_FY = 12  # 12..15 wheel-frame lateral forces [N]
A_S = 16  # 16..19 slip ratios [-]
A_ALPHA = 20  # 20..23 slip angles [rad]
A_TNET = 24  # 24..27 net wheel torque without the drive torque [Nm]
A_JAC = 28  # 28..31 -d(net torque)/dw >= 0 [Nm s/rad]
A_AX, A_AY, A_RDOT, A_TP = 32, 33, 34, 35
N_AUX = 36


@njit(cache=True)
def evaluate(state, sw, inp, par, coef, aux):
    """Forces, accelerations and wheel torques at ``state`` for the
    steering-wheel angle sw [rad] and inputs ``inp``; fills ``aux``
    (A_* layout). Pure function of its arguments: the stepper and the
    continuous right-hand side :func:`derivatives` share it."""
    m = par[P_M]
    lf = par[P_LF]
    lr = par[P_LR]
    h = par[P_H]
    tf = par[P_TF]
    tr = par[P_TR]
    re = par[P_RE]
    g = par[P_G]
    v_stand = par[P_VSTAND]
    frr = par[P_FRR]
    wb = lf + lr
    ratio = inp[I_RATIO]
    aux[A_TP] = state[S_TE] * ratio * par[P_ETA] if ratio > 0.0 else 0.0

    road_wheel_angles(sw, par[P_SR], wb, tf, par[P_ACK], aux[A_DELTA:A_DELTA + 4])

    vx = state[S_VX]
    vy = state[S_VY]
    r = state[S_R]

    # quasi-static loads from the lagged accelerations
    fz_f = 0.5 * m * g * lr / wb
    fz_r = 0.5 * m * g * lf / wb
    d_long = m * h * state[S_AXF] / wb
    d_lat_f = par[P_PHI_F] * m * h * state[S_AYF] / tf
    d_lat_r = (1.0 - par[P_PHI_F]) * m * h * state[S_AYF] / tr
    aux[A_FZ + 0] = max(fz_f - 0.5 * d_long - d_lat_f, 0.0)
    aux[A_FZ + 1] = max(fz_f - 0.5 * d_long + d_lat_f, 0.0)
    aux[A_FZ + 2] = max(fz_r + 0.5 * d_long - d_lat_r, 0.0)
    aux[A_FZ + 3] = max(fz_r + 0.5 * d_long + d_lat_r, 0.0)

    sum_fx = 0.0
    sum_fy = 0.0
    sum_mz = 0.0
    for i in range(4):
        xi = lf if i < 2 else -lr
        half_t = 0.5 * tf if i < 2 else 0.5 * tr
        yi = half_t if i % 2 == 0 else -half_t
        vxi = vx - r * yi
        vyi = vy + r * xi
        d = aux[A_DELTA + i]
        c = math.cos(d)
        s_ = math.sin(d)
        v_long = vxi * c + vyi * s_
        v_lat = -vxi * s_ + vyi * c
        w = state[S_W + i]
        fz = aux[A_FZ + i]
        mu = inp[I_MU + i]
        if math.hypot(v_long, v_lat) < v_stand and abs(w * re) < v_stand:
            alpha = 0.0
        else:
            alpha = math.atan2(v_lat, abs(v_long))
        kappa = slip_ratio(w * re, v_long, v_stand)
        fxi, fyi = mf_forces(kappa, alpha, fz, mu, coef[i])
        aux[A_S + i] = kappa
        aux[A_ALPHA + i] = alpha
        aux[A_FX + i] = fxi
        aux[A_FY + i] = fyi
        fbx = fxi * c - fyi * s_
        fby = fxi * s_ + fyi * c
        sum_fx += fbx
        sum_fy += fby
        sum_mz += xi * fby - yi * fbx

        # net wheel torque without the drive torque, and its slope -d/dw (numeric)
        resist = state[S_TB + i] + frr * fz * re
        t_net = -re * fxi - resist * _sat(w / _W_EPS)
        w2 = w + _DW
        fx2, _fy2 = mf_forces(slip_ratio(w2 * re, v_long, v_stand), alpha, fz, mu, coef[i])
        t_net2 = -re * fx2 - resist * _sat(w2 / _W_EPS)
        aux[A_TNET + i] = t_net
        aux[A_JAC + i] = max(-(t_net2 - t_net) / _DW, 0.0)

    f_drag = 0.5 * par[P_RHO] * par[P_CDA] * vx * abs(vx)
    aux[A_AX] = (sum_fx - f_drag) / m
    aux[A_AY] = sum_fy / m
    aux[A_RDOT] = sum_mz / par[P_IZ]


@njit(cache=True)
def derivatives(state, inp, par, coef):
    """Continuous-time right-hand side dx/dt of the plant with inputs held
    and the steering-wheel angle at inp[I_SW1] (for reference solvers such as
    scipy's Radau); the front wheels solve the open differential's 2x2
    inertia system M w' = tau exactly."""
    aux = np.empty(N_AUX)
    evaluate(state, inp[I_SW1], inp, par, coef, aux)
    out = np.zeros(N_STATE)
    vx = state[S_VX]
    vy = state[S_VY]
    r = state[S_R]
    psi = state[S_PSI]
    out[S_X] = vx * math.cos(psi) - vy * math.sin(psi)
    out[S_Y] = vx * math.sin(psi) + vy * math.cos(psi)
    out[S_PSI] = r
    out[S_VX] = aux[A_AX] + vy * r
    out[S_VY] = aux[A_AY] - vx * r
    out[S_R] = aux[A_RDOT]
    jw = par[P_JW]
    a = 0.25 * par[P_JE] * inp[I_RATIO] * inp[I_RATIO]
    b1 = 0.5 * aux[A_TP] + aux[A_TNET + 0]
    b2 = 0.5 * aux[A_TP] + aux[A_TNET + 1]
    det = (jw + a) * (jw + a) - a * a
    out[S_W + 0] = (b1 * (jw + a) - a * b2) / det
    out[S_W + 1] = ((jw + a) * b2 - a * b1) / det
    out[S_W + 2] = aux[A_TNET + 2] / jw
    out[S_W + 3] = aux[A_TNET + 3] / jw
    out[S_AXF] = (aux[A_AX] - state[S_AXF]) / par[P_TAU_LT]
    out[S_AYF] = (aux[A_AY] - state[S_AYF]) / par[P_TAU_LT]
    out[S_TE] = (inp[I_TE_CMD] - state[S_TE]) / par[P_TAU_D]
    for i in range(4):
        out[S_TB + i] = (max(inp[I_TB_CMD + i], 0.0) - state[S_TB + i]) / par[P_TAU_B]
    out[S_T] = 1.0
    return out


@njit(cache=True)
def advance(state, n_steps, dt, inp, par, coef, rec):
    """Integrate ``n_steps`` steps of ``dt`` [s] in place on ``state`` with
    inputs ``inp`` held (steering linear from inp[I_SW0] to inp[I_SW1]);
    row k of ``rec`` gets the record after step k."""
    jw = par[P_JW]
    ratio = inp[I_RATIO]
    k_drive = 1.0 - math.exp(-dt / par[P_TAU_D])
    k_brake = 1.0 - math.exp(-dt / par[P_TAU_B])
    k_lt = 1.0 - math.exp(-dt / par[P_TAU_LT])
    a = 0.25 * par[P_JE] * ratio * ratio  # quarter of the reflected engine inertia at the front axle
    aux = np.empty(N_AUX)
    t0 = state[S_T]

    for k in range(n_steps):
        # actuators (exact first-order lag over the step)
        state[S_TE] += k_drive * (inp[I_TE_CMD] - state[S_TE])
        for i in range(4):
            state[S_TB + i] += k_brake * (max(inp[I_TB_CMD + i], 0.0) - state[S_TB + i])

        sw = inp[I_SW0] + (inp[I_SW1] - inp[I_SW0]) * ((k + 1.0) / n_steps)
        evaluate(state, sw, inp, par, coef, aux)
        vx = state[S_VX]
        vy = state[S_VY]
        r = state[S_R]
        ax = aux[A_AX]
        ay = aux[A_AY]
        tp = aux[A_TP]

        # wheels: linearly implicit Euler, (M + dt G) dw = dt tau; the front
        # pair is coupled by the open differential
        a11 = jw + dt * aux[A_JAC + 0] + a
        a22 = jw + dt * aux[A_JAC + 1] + a
        b1 = dt * (0.5 * tp + aux[A_TNET + 0])
        b2 = dt * (0.5 * tp + aux[A_TNET + 1])
        det = a11 * a22 - a * a
        state[S_W + 0] += (b1 * a22 - a * b2) / det
        state[S_W + 1] += (a11 * b2 - a * b1) / det
        for i in range(2, 4):
            state[S_W + i] += dt * aux[A_TNET + i] / (jw + dt * aux[A_JAC + i])

        # body: semi-implicit Euler
        state[S_VX] = vx + dt * (ax + vy * r)
        state[S_VY] = vy + dt * (ay - vx * r)
        state[S_R] = r + dt * aux[A_RDOT]
        psi = state[S_PSI]
        vxn = state[S_VX]
        vyn = state[S_VY]
        state[S_PSI] = psi + dt * state[S_R]
        cp = math.cos(psi)
        sp = math.sin(psi)
        state[S_X] += dt * (vxn * cp - vyn * sp)
        state[S_Y] += dt * (vxn * sp + vyn * cp)
        state[S_AXF] += k_lt * (ax - state[S_AXF])
        state[S_AYF] += k_lt * (ay - state[S_AYF])
        state[S_T] = t0 + (k + 1) * dt

        row = rec[k]
        row[R_T] = state[S_T]
        row[R_X] = state[S_X]
        row[R_Y] = state[S_Y]
        row[R_PSI] = state[S_PSI]
        row[R_VX] = state[S_VX]
        row[R_VY] = state[S_VY]
        row[R_R] = state[S_R]
        for i in range(4):
            row[R_W + i] = state[S_W + i]
            row[R_DELTA + i] = aux[A_DELTA + i]
            row[R_FZ + i] = aux[A_FZ + i]
            row[R_FX + i] = aux[A_FX + i]
            row[R_FY + i] = aux[A_FY + i]
            row[R_S + i] = aux[A_S + i]
            row[R_ALPHA + i] = aux[A_ALPHA + i]
            row[R_TB + i] = state[S_TB + i]
        row[R_SW] = sw
        row[R_AX] = ax
        row[R_AY] = ay
        row[R_TE] = state[S_TE]
        row[R_TP] = tp
        row[R_RDOT] = aux[A_RDOT]
        row[R_ENGINE_SPEED] = 0.5 * (state[S_W + 0] + state[S_W + 1]) * ratio
