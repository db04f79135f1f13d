"""Road friction from the tires' own force-slip data.

While an axle is excited its estimated forces, load and slips show the
friction the road gives it. Per axle and per cycle, with the configured tire
model ``F(s, alpha, Fz, mu)`` (its slip and cornering stiffness):

* **point estimate**, one per channel: longitudinal (Fx against the slip
  ratio s) and lateral (Fy against the slip angle alpha). At fixed slips the
  model force grows monotonically with mu and saturates at the linear value
  (C s, C alpha), so ``F(s, alpha, Fz, mu) = F_measured`` is solved for mu by
  bisection on [mu_min, mu_max]. Its uncertainty comes from the same
  equation solved again under one standard deviation of each error, the
  changes added in quadrature: the force raised by sigma_F (the force
  estimate's error, sigma_F_abs + rel |F|), the slip ratio and the slip
  angle each reduced in magnitude by

      sigma_s' = hypot(sigma_s, k |s|), sigma_alpha' = hypot(sigma_alpha, k |alpha|),

  where sigma_s holds the speed estimate's sigma (ds/dvx ~ -1 / vx) and k
  is the model's relative stiffness error (a stiffness error shifts the
  curve like a slip error in proportion to the slip: B x = K x / (C D)).
  The force's sensitivity to mu grows from nothing in the linear range (about
  0.08 Fz per unit mu at half the peak force, against errors of 0.1 F and
  more) to its largest at the peak, so the point estimate's sigma reaches
  0.1 only near the force peak (README: which excitations make it
  observable). In the linear range the raised force is
  out of the model's reach at any mu and sigma_mu is infinite: a weak
  excitation gives no estimate, never a made-up one. A measured force
  of the wrong sign for the slip, or larger than the model gives even at
  mu_max (more grip than the model at any mu: no upper information), gives
  no estimate either. Channels combine by their inverse variances; the
  per-cycle estimate then enters an exponentially forgetting mean (time
  constant ``tau_s``), published once its sigma is below ``sigma_max``.

* **lower bound**, at any time: no tire transmits more than its peak force,
  k_peak mu Fz (k_peak = the model's largest |F| / (mu Fz) over combined
  slip, about 1.1 for the Magic Formula), so

      mu >= |F|_low / ((1 + peak_margin) k_peak (1 + fz_rel) Fz),

  with each force component reduced by its error bound (|Fi| (1 - rel) -
  abs_i, floored at 0), the load raised by its relative error bound and the
  peak ratio raised by ``peak_margin`` for a real tire peaking above the
  model (load sensitivity, tire spread). The bound holds as long as the
  estimation errors stay inside these bounds.

* **two-axle slip fit**, the curve before the peak: the probe excitation
  drives the front axle and brakes the rear at once, and the difference of
  their slip ratios d = s_f - s_r does not depend on the vehicle-speed
  estimate, whose error (common to both slips, drifting slowly) is larger
  than the bend of the force curve that tells mu below the peak. With the
  model's slip S(F, alpha, Fz, mu) at the measured force (the inverse of
  the tire model, per wheel: each wheel of an axle carries half its force
  at its load Fz / 2 -+ phi h |Fy_b| / t, the roll moment of the body's
  lateral force Fy_b = m ay = Fyf cos(delta) + Fxf sin(delta) + Fyr split
  between the axles by their roll stiffness, phi = phi_f =
  ``load_transfer_front_share`` front and 1 - phi_f rear), every cycle's
  sample is

      d = c0 + lambda_f S_f(Fx_f; mu) - lambda_r S_r(Fx_r; mu) + noise,

  with an offset c0 (the axles' rolling radii; prior sigma
  ``fit_offset_sigma``) and stiffness scales lambda (the road's tire against
  the model; prior 1 +- ``sigma_stiffness_rel``); the rear slip itself,
  s_r = lambda_r S_r + the common speed error, enters too, weighted as one
  sample per ``speed_error_cycles`` (that error is correlated over many
  cycles). For each mu of a geometric grid the sums of the normal
  equations are kept with exponential forgetting (``fit_tau_s``), so a
  cycle costs one inverse per wheel and grid point (one for all the grid
  points at which an axle's force is in the curve's linear range, where the
  slip does not depend on mu: ``LINEAR_SHARE``) and one 3 x 3 solve per
  grid point. The noise is the residuals' (never below
  ``sigma_slip_difference``), its lag-1 correlation rho counting
  (1 + rho) / (1 - rho) samples as one; a force the model cannot carry at a
  grid point's mu (beyond the force errors) and mu below the lower bound
  exclude it. The result is the posterior over the grid (uniform in mu):
  its mean and standard deviation (a parabola through the three lowest
  chi-square points when narrower than the grid, and at least
  ``fit_model_sigma_rel`` of mu for the road's tire against the model);
  none while the posterior is nearly the prior, or when no friction
  explains the data with stiffness scales and a speed error within three
  of their sigma (a force of the wrong sign or unit). Samples enter while
  the excitation runs or both axles roll free (|Fx| below
  ``force_min_ratio`` Fz: they tell c0), both axles roll, no steering
  transient, and neither axle is near its peak (its per-cycle channel
  bounds mu from above: the channels' case; past the peak the fit's curve
  does not hold). While the excitation runs, each cycle's estimate is the
  fit's or the channels', whichever has the smaller sigma (they share the
  data: they are not combined), and enters the forgetting mean below;
  without an excitation the fit keeps its sums but gives no result.

Forces and slips are paired as measured: the forces come from the brake
pressures and the propulsion torque, sent less often than the wheel speeds
(50 Hz against 100 Hz), so each cycle's kinematic inputs (wheel speeds to the
rear wheels' slips) are taken at the receive time of the rear brake
pressures' frame, interpolated between the last cycles' wheel frames
(:func:`align_kinematics`).

The point estimate runs only while an excitation runs (the bus shows it
applied): the excitation is the known, slowly varying input under which the
force estimates hold; a fast steering transient, where the lateral force
estimate (from ay and the yaw acceleration) and the side-slip lag, is not.

The lateral channels also wait for a steady steering: while the
steering-wheel rate is above ``steady_steering_rate_degps`` and for
``steering_hold_s`` after, the lateral force estimates (from ay and the yaw
acceleration, both filtered) lag the slip angles, which follow the steering
at once; a step steer's first 0.2 s would read the front axle's lagging Fy
at its full slip angle as a friction of 0.07 on a road of 0.4.

An axle whose wheels slide (|s| above ``rolling_slip_max``: locked or
spinning) has no usable longitudinal force: the brake or drive torque then
exceeds what the road transmits and Fx = (T - J w') / Re overstates it.
Its longitudinal channel and its Fx in the lower bound are left out.

The equations are one compiled (numba) function, :func:`friction_step`,
over float64 parameter and state vectors like the estimator bank's; the
tire model is evaluated through monitor.estimation.tire_eval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

import monitor.estimation.bank as _bank
import monitor.estimation.tire_eval as _tire_eval
from monitor.estimation.config import FrictionEstimatorConfig
from monitor.numba_cache import drop_stale_cache
from monitor.tires.base import TireModel
from monitor.vehicle.params import VehicleParams

# friction_step has the tire kernels (through tire_eval) and the bank's slip ratio compiled into it
drop_stale_cache(__file__, [_tire_eval, _bank])

from monitor.estimation.bank import wheel_slip_ratio  # noqa: E402
from monitor.estimation.tire_eval import ScalarTire, slip_for_fx_nb, tire_forces  # noqa: E402

_NAN = math.nan
_INF = math.inf

# ---- parameters -------------------------------------------------------------------
(FP_MU_MIN, FP_MU_MAX, FP_SFX, FP_SFY, FP_SREL, FP_SSLIP, FP_SALPHA, FP_SIGMA_MAX, FP_SIGMA_CYCLE, FP_KPEAK_F,
 FP_KPEAK_R, FP_PEAK_MARGIN, FP_FZ_REL, FP_BX_ABS, FP_BY_ABS, FP_B_REL, FP_FORCE_MIN, FP_ROLL_MAX, FP_TAU, FP_N_MIN,
 FP_LF, FP_LR, FP_RE, FP_V_MIN, FP_ITER, FP_KREL, FP_STEER_RATE, FP_STEER_HOLD, FP_H, FP_TF, FP_TR, FP_FIT_TAU,
 FP_SIG_D, FP_C0_SIG, FP_FIT_SD0, FP_FIT_REL, FP_SPEED_CYC, FP_FIT_ON, FP_SLIDE_HOLD, FP_LT_F) = range(40)
FP_N = 40
# ---- state: filter sums, then the latest outputs ----------------------------------------
(FS_T_PREV, FS_INFO, FS_SUM, FS_COUNT, FS_MU, FS_SIGMA, FS_VALID, FS_LB, FS_LB_F, FS_LB_R, FS_MU_F, FS_SIG_F,
 FS_MU_R, FS_SIG_R, FS_MU_CYCLE, FS_SIG_CYCLE, FS_S_F, FS_S_R, FS_A_F, FS_A_R, FS_MU_ANY, FS_T_STEER, FS_FIT_HAVE,
 FS_FIT_DPREV, FS_FIT_MU, FS_FIT_SIG, FS_T_SLIDE_F, FS_T_SLIDE_R) = range(28)
FS_N = 28
# ---- the two-axle slip fit: one row of forgetting sums per friction value of its grid ------------------
#: x = (1, S_f, -S_r) the regressors, d the front-minus-rear slip ratio: G = sum x x^T (3 x 3), B = sum x d,
#: DD = sum d^2, W = sum of the weights; the lag-1 sums L = sum x_k x_(k-1)^T, U = sum x_k d_(k-1),
#: V = sum x_(k-1) d_k, DDL = sum d_k d_(k-1), WL; P the force-deficit penalty (forgetting maximum); XP the
#: previous sample's x; S0 the wheel inversions' warm starts (front light, heavy; rear light, heavy); X this
#: sample's S_f, -S_r and penalty; E the rear slip's own sums (y = measured rear slip over its error):
#: sum y^2, sum x_2 y, sum x_2^2 (x_2 over the same error)
FA_G, FA_B, FA_DD, FA_W, FA_L, FA_U, FA_V, FA_DDL, FA_WL, FA_E, FA_P, FA_XP, FA_S0, FA_X = (
    0, 9, 12, 13, 14, 23, 26, 29, 30, 31, 34, 35, 38, 42)
FA_N = 45
#: an axle force below this share of its light wheel's mu Fz is in the linear range for the fit (fit_update)
LINEAR_SHARE = 0.1


@njit(cache=True, nogil=True)
def _pair_loads(fz, dfz):  # pragma: no cover - compiled
    """The axle model's loads [N] for the light and the heavy wheel of an
    axle at load fz [N] with the lateral load transfer dfz [N] per wheel: a
    wheel at load fz / 2 -+ dfz is the axle model (two wheels at half its
    load) at twice that, the light one at least 0.05 fz."""
    fz_l = fz - 2.0 * dfz
    if fz_l < 0.05 * fz:
        fz_l = 0.05 * fz
    return fz_l, fz + 2.0 * dfz


@njit(cache=True, nogil=True)
def _component(kind, slot, p, s, s_h, alpha, fz, dfz, mu, comp):  # pragma: no cover - compiled
    """The axle's force component comp (0: Fx, 1: Fy) [N] at friction mu:
    the mean of the axle model at its light wheel (slip ratio s, load
    fz / 2 - dfz) and at its heavy wheel (s_h, fz / 2 + dfz) (_pair_loads),
    each wheel carrying half the axle's force; one evaluation at fz when
    the wheels are alike (dfz 0, s_h = s)."""
    if dfz == 0.0 and s_h == s:
        f = tire_forces(kind, slot, s, alpha, fz, mu, p)
        return f[0] if comp == 0 else f[1]
    fz_l, fz_h = _pair_loads(fz, dfz)
    f_l = tire_forces(kind, slot, s, alpha, fz_l, mu, p)
    f_h = tire_forces(kind, slot, s_h, alpha, fz_h, mu, p)
    return 0.5 * (f_l[0] + f_h[0]) if comp == 0 else 0.5 * (f_l[1] + f_h[1])


@njit(cache=True, nogil=True)
def solve_mu(kind, slot, p, s, s_h, alpha, fz, dfz, target, comp, sgn, mu_min, mu_max,
             iterations):  # pragma: no cover - compiled
    """mu [-] at which the axle's force component comp (0: Fx, 1: Fy),
    taken with the sign sgn, equals target > 0 [N] at the slip angle alpha,
    the light and heavy wheels' slip ratios s, s_h, load fz [N] and load
    transfer dfz [N] (_component): bisection on [mu_min, mu_max] (the force
    grows with mu at fixed slips). mu_min when even mu_min gives that much;
    NaN when mu_max does not (no upper limit on mu)."""
    if not target < sgn * _component(kind, slot, p, s, s_h, alpha, fz, dfz, mu_max, comp):
        return _NAN
    if target <= sgn * _component(kind, slot, p, s, s_h, alpha, fz, dfz, mu_min, comp):
        return mu_min
    lo, hi = mu_min, mu_max
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if sgn * _component(kind, slot, p, s, s_h, alpha, fz, dfz, mid, comp) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@njit(cache=True, nogil=True)
def channel_mu(kind, slot, p, s, s_h, alpha, fz, dfz, f_meas, comp, sigma_f, sigma_s, sigma_a, k_rel, mu_min, mu_max,
               iterations):  # pragma: no cover - compiled
    """(mu, sigma_mu) [-] of one channel of an axle (comp 0: Fx against the
    slip ratios, 1: Fy against the slip angle alpha [rad]) from the
    measured force f_meas [N] at load fz [N], its light wheel at slip ratio
    s and load fz / 2 - dfz, its heavy one at s_h and fz / 2 + dfz
    (_component; s_h = s, dfz = 0: one wheel at the axle's mean slip);
    (NaN, inf) without information.

    mu solves model force = |f_meas|; sigma_mu adds in quadrature the
    changes of that solution under one standard deviation of each error:
    the force raised by sigma_f, the slip ratios and the slip angle each
    reduced in magnitude by its error (less slip for the force is more
    friction), sigma_s' = hypot(sigma_s, k_rel |s|) per wheel, sigma_a' =
    hypot(sigma_a, k_rel |alpha|): a relative stiffness error k_rel of the
    model against the road's tire moves the curve like a slip error in
    proportion to the slip (the Magic Formula's B x = K x / (C D)). Solving
    again rather than through the slopes keeps the curve's bend: near the
    peak the force hardly changes with the slip, but the friction that
    explains it does. sigma_mu is inf when some such solution does not
    exist up to mu_max (the data do not bound mu from above: the linear
    range), or when a slip error reaches zero slip (both wheels' slip
    ratios for Fx)."""
    if not (fz > 0.0 and f_meas == f_meas and s == s and s_h == s_h and alpha == alpha and dfz == dfz):
        return _NAN, _INF
    g_hi = _component(kind, slot, p, s, s_h, alpha, fz, dfz, mu_max, comp)
    if not g_hi * f_meas > 0.0:
        return _NAN, _INF  # no force at these slips, or the measured one has the wrong sign
    sgn = 1.0 if g_hi > 0.0 else -1.0
    mu = solve_mu(kind, slot, p, s, s_h, alpha, fz, dfz, abs(f_meas), comp, sgn, mu_min, mu_max, iterations)
    if mu != mu:
        return _NAN, _INF
    # one standard deviation of each error, carried through the model by solving again with it (a secant,
    # not the tangent: near the peak a slip error moves mu far more than the force's slope there says)
    ea = math.hypot(sigma_a, k_rel * alpha)
    target = abs(f_meas)
    mu_f = solve_mu(kind, slot, p, s, s_h, alpha, fz, dfz, target + sigma_f, comp, sgn, mu_min, mu_max, iterations)
    # less slip for the same force is more friction: each slip reduced in magnitude by its error (the speed
    # error is common to both wheels), a wheel's slip ratio to zero at most; the channel's own slip not
    # through zero (no information: both wheels' slip ratios for Fx, alpha for Fy), the other one to zero at
    # most (it only weights the combined force)
    s_lo = s - math.hypot(sigma_s, k_rel * s) if s > 0.0 else s + math.hypot(sigma_s, k_rel * s)
    sh_lo = s_h - math.hypot(sigma_s, k_rel * s_h) if s_h > 0.0 else s_h + math.hypot(sigma_s, k_rel * s_h)
    a_lo = alpha - ea if alpha > 0.0 else alpha + ea
    s_zero = s_lo * s <= 0.0
    sh_zero = sh_lo * s_h <= 0.0
    if s_zero:
        s_lo = 0.0
    if sh_zero:
        sh_lo = 0.0
    if a_lo * alpha <= 0.0:
        a_lo = _NAN if comp == 1 else 0.0
    mu_s = mu_a = mu
    if s != 0.0 or s_h != 0.0:
        mu_s = _NAN if (comp == 0 and s_zero and sh_zero) else \
            solve_mu(kind, slot, p, s_lo, sh_lo, alpha, fz, dfz, target, comp, sgn, mu_min, mu_max, iterations)
    if alpha != 0.0:
        mu_a = solve_mu(kind, slot, p, s, s_h, a_lo, fz, dfz, target, comp, sgn, mu_min, mu_max, iterations) \
            if a_lo == a_lo else _NAN
    if mu_f != mu_f or mu_s != mu_s or mu_a != mu_a:
        return mu, _INF
    sigma = math.sqrt((mu_f - mu) ** 2 + (mu_s - mu) ** 2 + (mu_a - mu) ** 2)
    return mu, max(sigma, 1e-3)


@njit(cache=True, nogil=True)
def lower_bound(fx, fy, fz, fx_err_n, fy_err_n, rel_err, k_peak, fz_rel):  # pragma: no cover - compiled
    """Lower bound on mu [-] from what the axle transmits (module doc): the
    forces [N] reduced by their error bounds (absolute fx_err_n, fy_err_n
    plus rel_err of the force), the load fz [N] raised by fz_rel, over the
    peak ratio k_peak. fx NaN when it is not usable (sliding wheels); 0
    without information."""
    if not fz > 0.0:
        return 0.0
    ax = abs(fx) * (1.0 - rel_err) - fx_err_n if fx == fx else 0.0
    ay = abs(fy) * (1.0 - rel_err) - fy_err_n if fy == fy else 0.0
    ax = ax if ax > 0.0 else 0.0
    ay = ay if ay > 0.0 else 0.0
    return math.hypot(ax, ay) / (k_peak * (1.0 + fz_rel) * fz)


@njit(cache=True, nogil=True)
def axle_friction(kind, slot, tp, pp, s, s_h, alpha, fx, fy, fz, dfz, k_peak, sigma_s, excited, lateral,
                  sliding, recovering):  # pragma: no cover - compiled
    """(mu, sigma, lower bound) of one axle from both channels (module doc),
    its light and heavy wheels at slip ratios s, s_h and loads fz / 2 -+
    dfz (channel_mu); the point estimate only while ``excited``, its
    lateral channel only while ``lateral`` (no steering transient); its Fx
    (in both) not while ``sliding`` (a wheel slides) or ``recovering`` (a
    wheel slid within slide_hold_s), its Fy not while ``recovering``."""
    rel = pp[FP_SREL]
    sfx = pp[FP_SFX] + rel * abs(fx) if fx == fx else _INF
    sfy = pp[FP_SFY] + rel * abs(fy) if fy == fy else _INF
    fx_use = _NAN if (sliding or recovering) else fx
    fy_use = _NAN if recovering else fy
    lb = lower_bound(fx_use, fy_use, fz, pp[FP_BX_ABS], pp[FP_BY_ABS], pp[FP_B_REL], k_peak * (1.0 + pp[FP_PEAK_MARGIN]),
                     pp[FP_FZ_REL])
    if not excited:
        return _NAN, _INF, lb
    f_min = pp[FP_FORCE_MIN] * fz
    w = 0.0
    wm = 0.0
    it = int(pp[FP_ITER])
    if fx_use == fx_use and abs(fx) > f_min:
        m, sg = channel_mu(kind, slot, tp, s, s_h, alpha, fz, dfz, fx, 0, sfx, sigma_s, pp[FP_SALPHA], pp[FP_KREL],
                           pp[FP_MU_MIN], pp[FP_MU_MAX], it)
        if m == m and sg < _INF:
            wi = 1.0 / (sg * sg)
            w += wi
            wm += wi * m
    if lateral and fy_use == fy_use and abs(fy) > f_min:
        m, sg = channel_mu(kind, slot, tp, s, s_h, alpha, fz, dfz, fy, 1, sfy, sigma_s, pp[FP_SALPHA], pp[FP_KREL],
                           pp[FP_MU_MIN], pp[FP_MU_MAX], it)
        if m == m and sg < _INF:
            wi = 1.0 / (sg * sg)
            w += wi
            wm += wi * m
    if w > 0.0:
        return wm / w, 1.0 / math.sqrt(w), lb
    return _NAN, _INF, lb


@njit(cache=True, nogil=True)
def _converged_at(s_start, s_end, s_max):  # pragma: no cover - compiled
    """Whether the slip inversion (slip_for_fx_nb) that went from s_start
    to s_end converged there on the force curve's rising branch: it ended
    less than its step tolerance (1e-7) away, by a step taken (a stop at the
    peak or at s_max leaves the slip where it was). The force's residual is
    then below slope x 1e-7 (under 0.1 N): no deficit."""
    step = abs(s_end - s_start)
    return 0.0 < step < 1e-7 and abs(s_end) < s_max


@njit(cache=True, nogil=True)
def _wheel_slip(kind, slot, p, f, fz, mu, alpha, row, k, s_max, guess):  # pragma: no cover - compiled
    """(slip ratio [-], force deficit [N]) of one wheel of the axle model
    at load fz [N] carrying f [N] at friction mu, on the force curve's
    branch before the peak; the deficit is the part of |f| the model cannot
    carry at mu (the slip then stops at the peak). Warm start in row[k];
    first one inversion step from ``guess`` (NaN: none), kept where it
    converges in that step; the inversion goes on from there where the
    force rises at the guess, and starts from row[k] where it does not (a
    guess past the peak would stop there)."""
    s0, it = row[k], 8
    if guess == guess:
        s_g = slip_for_fx_nb(kind, slot, p, f, fz, mu, alpha, guess, s_max, 1)
        if _converged_at(guess, s_g, s_max):
            row[k] = s_g
            return s_g, 0.0
        if s_g != guess:  # the step was taken: the force rises at the guess (before the peak), go on from there
            s0, it = s_g, 7
    s_pre = slip_for_fx_nb(kind, slot, p, f, fz, mu, alpha, s0, s_max, it)
    if _converged_at(s0, s_pre, s_max):
        row[k] = s_pre
        return s_pre, 0.0
    e = abs(f) - abs(tire_forces(kind, slot, s_pre, alpha, fz, mu, p)[0])
    # keep a converged slip as the next warm start; one stopped at the peak would stop the next one too
    row[k] = s_pre if abs(e) < 1.0 else 0.0
    return s_pre, (e if e > 0.0 else 0.0)


@njit(cache=True, nogil=True)
def _wheel_pair_slip(kind, slot, p, f, fz, dfz, alpha, mu, row, k0, s_max, guess):  # pragma: no cover - compiled
    """(mean slip ratio [-], force deficit [N]) of an axle carrying f [N]
    on two wheels at loads fz / 2 -+ dfz [N], each wheel half the force
    (the same torque on both: open differential, equal brake pressures).
    A wheel at load fz_w is the axle model at 2 fz_w carrying f (the axle
    model is two wheels at half its load). Warm starts in row[k0],
    row[k0 + 1], first guesses in guess[k0 - FA_S0], guess[k0 - FA_S0 + 1]
    (_wheel_slip)."""
    fz_l, fz_h = _pair_loads(fz, dfz)
    s_l, e_l = _wheel_slip(kind, slot, p, f, fz_l, mu, alpha, row, k0, s_max, guess[k0 - FA_S0])
    if fz_h - fz_l < 1.0:  # no load transfer: the two wheels are alike
        return s_l, e_l
    s_h, e_h = _wheel_slip(kind, slot, p, f, fz_h, mu, alpha, row, k0 + 1, s_max, guess[k0 - FA_S0 + 1])
    return 0.5 * (s_l + s_h), 0.5 * (e_l + e_h)


@njit(cache=True, nogil=True)
def fit_update(fa, grid, pp, kf, slf, tpf, kr, slr, tpr, st, dt, accept, sf_meas, sr_meas, fxf, fzf, dfzf, af,
               fxr, fzr, dfzr, ar, sigma_s):  # pragma: no cover - compiled
    """One cycle of the two-axle slip fit (module doc): the sums of every
    grid row forget with exp(-dt / tau); an accepted sample (the measured
    slip ratios s_meas, whose difference d = sf - sr is fitted, axle
    forces fx [N], loads fz [N], lateral load transfers dfz [N], slip
    angles a [rad], the measured slip ratio's error sigma_s) enters each
    row with the model's slips at that row's friction."""
    a = math.exp(-dt / pp[FP_FIT_TAU]) if dt > 0.0 else 1.0
    m = grid.shape[0]
    if a < 1.0:
        for j in range(m):
            for k in range(FA_P + 1):
                fa[j, k] *= a
    if not accept:
        st[FS_FIT_HAVE] = 0.0
        return
    have = st[FS_FIT_HAVE] == 1.0
    d_prev = st[FS_FIT_DPREV]
    d = sf_meas - sr_meas
    rel = pp[FP_SREL]
    sig_f = pp[FP_SFX] + rel * abs(fxf)
    sig_r = pp[FP_SFX] + rel * abs(fxr)
    s_max = pp[FP_ROLL_MAX]
    # the model's slips before the peak at every row's friction, and the largest of those rows that carry
    # the force: the peak slip at the lowest friction that can
    pk_f = pk_r = 0.0
    # first guesses: a row's previous-cycle slip moved by this cycle's change of the slip in the rows below
    # (linear in the row index from the two rows below, else the one row's; only changes between converged
    # slips, 0 marking a force deficit); that change varies little from row to row, so the guess is within
    # the inversion's tolerance of the row's root far more often than its previous slip: the same root, in
    # one step
    ds = np.zeros(4)
    ds2 = np.zeros(4)
    ok = np.zeros(4, np.bool_)
    ok2 = np.zeros(4, np.bool_)
    s_prev = np.empty(4)
    guess = np.empty(4)
    # far below the peak the slip hardly depends on mu (the Magic Formula's stiffness B C D does not): where
    # an axle's combined force (its Fx, and the Fy of its slip angle) is under LINEAR_SHARE of its light
    # wheel's mu Fz, the rows share the slips at the grid's highest friction (the difference is under 1e-5 of
    # slip, against a slip-difference noise of 8e-4)
    top = fa[m - 1]
    mu_top = grid[m - 1]
    nan4 = np.full(4, _NAN)
    sf_top, _ = _wheel_pair_slip(kf, slf, tpf, fxf, fzf, dfzf, af, mu_top, top, FA_S0, s_max, nan4)
    sr_top, _ = _wheel_pair_slip(kr, slr, tpr, fxr, fzr, dfzr, ar, mu_top, top, FA_S0 + 2, s_max, nan4)
    top_slips = top[FA_S0:FA_S0 + 4].copy()
    fz_lf, fz_lr = _pair_loads(fzf, dfzf)[0], _pair_loads(fzr, dfzr)[0]
    fy_f = tire_forces(kf, slf, top_slips[0], af, fz_lf, mu_top, tpf)[1]
    fy_r = tire_forces(kr, slr, top_slips[2], ar, fz_lr, mu_top, tpr)[1]
    lin_f = math.hypot(fxf, fy_f) / (LINEAR_SHARE * fz_lf)  # the rows with mu above this share
    lin_r = math.hypot(fxr, fy_r) / (LINEAR_SHARE * fz_lr)
    for j in range(m):
        row = fa[j]
        mu = grid[j]
        for k in range(4):
            s_prev[k] = row[FA_S0 + k]
            guess[k] = _NAN
            if ok[k] and ok2[k] and s_prev[k] != 0.0:
                guess[k] = s_prev[k] + 2.0 * ds[k] - ds2[k]
            elif ok[k] and s_prev[k] != 0.0:
                guess[k] = s_prev[k] + ds[k]
        if mu > lin_f:
            s_f, def_f = sf_top, 0.0
            row[FA_S0], row[FA_S0 + 1] = top_slips[0], top_slips[1]
        else:
            s_f, def_f = _wheel_pair_slip(kf, slf, tpf, fxf, fzf, dfzf, af, mu, row, FA_S0, s_max, guess)
        if mu > lin_r:
            s_r, def_r = sr_top, 0.0
            row[FA_S0 + 2], row[FA_S0 + 3] = top_slips[2], top_slips[3]
        else:
            s_r, def_r = _wheel_pair_slip(kr, slr, tpr, fxr, fzr, dfzr, ar, mu, row, FA_S0 + 2, s_max, guess)
        for k in range(4):
            s_now = row[FA_S0 + k]  # the converged slip, 0 after a force deficit (_wheel_slip)
            ok2[k], ds2[k] = ok[k], ds[k]
            ok[k] = s_now != 0.0 and s_prev[k] != 0.0
            ds[k] = s_now - s_prev[k]
        row[FA_X], row[FA_X + 1] = s_f, -s_r
        row[FA_X + 2] = (def_f / sig_f) ** 2 + (def_r / sig_r) ** 2
        if def_f <= 1.0 and abs(s_f) > pk_f:
            pk_f = abs(s_f)
        if def_r <= 1.0 and abs(s_r) > pk_r:
            pk_r = abs(s_r)
    # a measured slip beyond that (by more than the stiffness and offset errors make) is past the peak at
    # any friction: the fit models the curve before the peak (past it, the per-cycle channels tell mu)
    if abs(sf_meas) > 1.5 * pk_f + 0.01 or abs(sr_meas) > 1.5 * pk_r + 0.01:
        st[FS_FIT_HAVE] = 0.0
        return
    x = np.empty(3)
    for j in range(m):
        row = fa[j]
        x[0], x[1], x[2] = 1.0, row[FA_X], row[FA_X + 1]
        pen = row[FA_X + 2]
        if pen > row[FA_P]:
            row[FA_P] = pen
        for i in range(3):
            for k in range(3):
                row[FA_G + 3 * i + k] += x[i] * x[k]
            row[FA_B + i] += x[i] * d
        row[FA_DD] += d * d
        row[FA_W] += 1.0
        ye, xe = sr_meas / sigma_s, x[2] / sigma_s
        row[FA_E] += ye * ye
        row[FA_E + 1] += xe * ye
        row[FA_E + 2] += xe * xe
        if have:
            for i in range(3):
                for k in range(3):
                    row[FA_L + 3 * i + k] += x[i] * row[FA_XP + k]
                row[FA_U + i] += x[i] * d_prev
                row[FA_V + i] += row[FA_XP + i] * d
            row[FA_DDL] += d * d_prev
            row[FA_WL] += 1.0
        for i in range(3):
            row[FA_XP + i] = x[i]
    st[FS_FIT_HAVE] = 1.0
    st[FS_FIT_DPREV] = d


@njit(cache=True, nogil=True)
def _fit_row(row, prec, prec_e, lam, theta):  # pragma: no cover - compiled
    """theta = (c0, lambda_f, lambda_r) minimizing

        prec sum (d - x theta)^2 + prec_e sum ((s_r - lambda_r S_r) / sigma_s)^2
            + sum lam_i (theta_i - theta0_i)^2,   theta0 = (0, 1, 1):

    the slip difference's residuals, the rear slip's own (the common speed
    error, correlated over many cycles: prec_e small) and the prior; the
    3 x 3 normal equations by Cholesky (positive definite: the prior).
    Returns (the slip difference's residual sum of squares, the rear slip
    term's) at theta, written into theta."""
    g = row[FA_G:FA_G + 9]
    b = row[FA_B:FA_B + 3]
    eyy, exy, exx = row[FA_E], row[FA_E + 1], row[FA_E + 2]
    a00 = prec * g[0] + lam[0]
    a10 = prec * g[3]
    a11 = prec * g[4] + lam[1]
    a20 = prec * g[6]
    a21 = prec * g[7]
    a22 = prec * g[8] + prec_e * exx + lam[2]
    r0 = prec * b[0]
    r1 = prec * b[1] + lam[1]
    r2 = prec * b[2] - prec_e * exy + lam[2]
    l00 = math.sqrt(a00)
    l10 = a10 / l00
    l20 = a20 / l00
    l11 = math.sqrt(a11 - l10 * l10)
    l21 = (a21 - l20 * l10) / l11
    l22 = math.sqrt(a22 - l20 * l20 - l21 * l21)
    y0 = r0 / l00
    y1 = (r1 - l10 * y0) / l11
    y2 = (r2 - l20 * y0 - l21 * y1) / l22
    t2 = y2 / l22
    t1 = (y1 - l21 * t2) / l11
    t0 = (y0 - l10 * t1 - l20 * t2) / l00
    theta[0], theta[1], theta[2] = t0, t1, t2
    rss = (row[FA_DD] - 2.0 * (t0 * b[0] + t1 * b[1] + t2 * b[2])
           + t0 * t0 * g[0] + t1 * t1 * g[4] + t2 * t2 * g[8]
           + 2.0 * (t0 * t1 * g[1] + t0 * t2 * g[2] + t1 * t2 * g[5]))
    rss_e = eyy + 2.0 * t2 * exy + t2 * t2 * exx  # sum (y + lambda_r x_2)^2, x_2 = -S_r / sigma_s
    return (rss if rss > 0.0 else 0.0), (rss_e if rss_e > 0.0 else 0.0)


@njit(cache=True, nogil=True)
def fit_result(fa, grid, pp, mu_low):  # pragma: no cover - compiled
    """(mu, sigma) [-] of the two-axle slip fit: the posterior over the
    grid (uniform in mu, none below the lower bound mu_low) of the profile
    chi-square (module doc); (NaN, inf) before any sample."""
    m = grid.shape[0]
    w_sum = fa[0, FA_W]
    if not w_sum > 3.0:
        return _NAN, _INF
    lam = np.empty(3)
    lam[0] = 1.0 / pp[FP_C0_SIG] ** 2
    lam[1] = lam[2] = 1.0 / pp[FP_KREL] ** 2
    theta = np.empty(3)
    sig2 = pp[FP_SIG_D] ** 2
    prec_e = 1.0 / pp[FP_SPEED_CYC]
    # pass 1: the noise from the best row's residuals (never below the configured floor), and their lag-1
    # correlation rho: n_corr = (1 + rho) / (1 - rho) samples carry the information of one
    best, rss_best = 0, _INF
    for j in range(m):
        rss = _fit_row(fa[j], 1.0 / sig2, prec_e, lam, theta)[0]
        if rss < rss_best:
            best, rss_best = j, rss
    s2 = rss_best / (w_sum - 3.0)
    if s2 > sig2:
        sig2 = s2
    row = fa[best]
    rss = _fit_row(row, 1.0 / sig2, prec_e, lam, theta)[0]
    rho = 0.0
    if row[FA_WL] > 3.0 and rss > 0.0:
        rl = row[FA_DDL]
        for i in range(3):
            rl -= theta[i] * (row[FA_U + i] + row[FA_V + i])
            for k in range(3):
                rl += theta[i] * row[FA_L + 3 * i + k] * theta[k]
        rho = (rl / row[FA_WL]) / (rss / w_sum)
        rho = 0.0 if rho < 0.0 else (0.9 if rho > 0.9 else rho)
    prec = (1.0 - rho) / ((1.0 + rho) * sig2)
    # pass 2: chi-square per row, the posterior's mean and standard deviation (cell widths d mu ~ mu)
    q = np.empty(m)
    q_min, j_min = _INF, 0
    for j in range(m):
        rss, rss_e = _fit_row(fa[j], prec, prec_e, lam, theta)
        qj = (prec * rss + prec_e * rss_e + lam[0] * theta[0] ** 2 + lam[1] * (theta[1] - 1.0) ** 2
              + lam[2] * (theta[2] - 1.0) ** 2)
        qj += fa[j, FA_P]
        if grid[j] < mu_low:  # the axles transmit more than the tires give at this friction
            qj = _INF
        q[j] = qj
        if qj < q_min:
            q_min, j_min = qj, j
    if not q_min < _INF:
        return _NAN, _INF
    # goodness of fit at the best friction: the stiffness scales within 3 of their sigma and the implied
    # common slip error within 3 of its; data no friction explains so (a force of the wrong sign or unit)
    # give no estimate
    rss, rss_e = _fit_row(fa[j_min], prec, prec_e, lam, theta)
    if (lam[1] * (theta[1] - 1.0) ** 2 > 9.0 or lam[2] * (theta[2] - 1.0) ** 2 > 9.0
            or rss_e > 9.0 * w_sum):
        return _NAN, _INF
    w_tot = mean = 0.0
    for j in range(m):
        w = math.exp(-0.5 * (q[j] - q_min)) * grid[j]
        w_tot += w
        mean += w * grid[j]
    mean /= w_tot
    var = 0.0
    for j in range(m):
        w = math.exp(-0.5 * (q[j] - q_min)) * grid[j]
        var += w * (grid[j] - mean) ** 2
    var /= w_tot
    sd = math.sqrt(var)
    if not sd < pp[FP_FIT_SD0]:
        return _NAN, _INF  # the data leave (nearly) the whole prior range: nothing learnt
    # a posterior narrower than the grid's spacing: the parabola through the chi-square's three lowest grid
    # points in ln mu (equal steps h), q = q0 + (x - x0)^2 / sx^2, gives the mean exp(x0) and sd exp(x0) sx
    h = math.log(grid[1] / grid[0])
    if sd < mean * h and 0 < j_min < m - 1:
        qa, qb, qc = q[j_min - 1], q[j_min], q[j_min + 1]
        c2 = qa - 2.0 * qb + qc
        if c2 > 0.0 and c2 < _INF:
            off = 0.5 * h * (qa - qc) / c2
            off = -h if off < -h else (h if off > h else off)
            mean = grid[j_min] * math.exp(off)
            sd = mean * h * math.sqrt(2.0 / c2)
    # the road's tire is not the model (its peak, load sensitivity and shape): a relative floor
    floor = pp[FP_FIT_REL] * mean
    return mean, (sd if sd > floor else floor)


#: columns of the kinematics history (align_kinematics): the wheel speeds' frame time, then the inputs
KH_T = 0
KH_N = 11
#: cycles of kinematics kept: the forces' frames (50 Hz) are up to two 100 Hz cycles older than the wheels'
KH_ROWS = 4


@njit(cache=True, nogil=True)
def align_kinematics(hist, t_kin, t_force, x):  # pragma: no cover - compiled
    """The kinematic inputs x (friction_step's wf .. slip_rr, in that
    order; changed in place) at the time t_force [s] the forces were
    measured, from the history hist (KH_ROWS x KH_N, newest row first: the
    wheel speeds' frame time t_kin [s], then x) of the last cycles.

    The force estimates come from the brake pressures and the propulsion
    torque, sent less often than the wheel speeds (50 Hz against 100 Hz in
    the project's DBC): a cycle's forces are 0-20 ms older than its slips.
    On the excitation's ramp that age moves each force against its slip by
    about as much as the curve's bend that tells mu (README: friction from
    the excitation). The inputs are interpolated linearly between the two
    cycles whose wheel frames enclose t_force, the oldest row kept when
    t_force is older; no change when t_force is unknown (NaN) or not older
    than t_kin. A t_kin older than the newest row (another log) or unknown
    starts the history anew."""
    if not t_kin == t_kin:
        hist[:, KH_T] = _NAN
        return
    t_new = hist[0, KH_T]
    if t_new == t_new and t_kin < t_new:
        hist[:, KH_T] = _NAN
        t_new = _NAN
    if not t_kin == t_new:  # a new wheel frame: the rows move down by one (the same frame again: row 0 renewed)
        for i in range(hist.shape[0] - 1, 0, -1):
            hist[i, :] = hist[i - 1, :]
    hist[0, KH_T] = t_kin
    hist[0, 1:] = x
    if not (t_force == t_force and t_force < t_kin):
        return
    for i in range(1, hist.shape[0]):
        t_i = hist[i, KH_T]
        if not t_i == t_i:
            i -= 1  # no older row: the oldest kept
            break
        if t_i <= t_force:
            t_j = hist[i - 1, KH_T]
            w = (t_force - t_i) / (t_j - t_i)
            for k in range(x.size):
                x[k] = hist[i, 1 + k] + w * (hist[i - 1, 1 + k] - hist[i, 1 + k])
            return
    x[:] = hist[i, 1:]


@njit(cache=True)
def friction_step(st, pp, fa, grid, kf, slf, tpf, kr, slr, tpr, t, fxf, fyf, fzf, fxr, fyr, fzr, wf, wr, vx, vy, r,
                  delta, excited, vx_sigma, steer_rate, slip_rl, slip_rr, hist, t_kin,
                  t_force):  # pragma: no cover - compiled
    """One cycle at time t [s]: axle forces [N], mean axle wheel speeds
    [rad/s], vx, vy [m/s], yaw rate r [rad/s], road-wheel angle delta
    [rad], whether an excitation runs, the speed estimate's standard
    deviation vx_sigma [m/s], the steering-wheel rate [rad/s] (NaN: unknown,
    taken as a transient), the rear wheels' own slip ratios [-] (NaN:
    unknown, both at the axle's mean); the kinematic inputs (wf .. slip_rr)
    are taken at the forces' time t_force [s] from their history hist
    (align_kinematics; t_kin [s] the wheel speeds' frame time, NaN for
    both: as given); results in the state vector st (FS_*), the two-axle
    slip fit's sums in fa (rows: the friction values of grid)."""
    x = np.array((wf, wr, vx, vy, r, delta, vx_sigma, steer_rate, slip_rl, slip_rr))
    # without a speed estimate the cycle is taken as it is: the gap rule below sees it at once
    align_kinematics(hist, t_kin, t_force if vx == vx else _NAN, x)
    wf, wr, vx, vy, r, delta, vx_sigma, steer_rate, slip_rl, slip_rr = (
        x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9])
    t_prev = st[FS_T_PREV]
    dt = t - t_prev if (t_prev == t_prev and t > t_prev) else 0.0
    st[FS_T_PREV] = t
    if not vx == vx:
        # the speed is unknown: an input is missing (a silent bus between two drives, a broken sensor). The
        # windows hold the road of before the gap; the drive after it may be on another road, whose first weak
        # excitation samples would be read against that evidence: it is dropped
        fa[:, :] = 0.0
        st[FS_INFO] = st[FS_SUM] = st[FS_COUNT] = 0.0
        st[FS_FIT_HAVE] = 0.0
    # a steering transient: the lateral force estimates (from the filtered ay and yaw acceleration) lag the
    # slip angles, which follow the steering at once; no lateral channel during it and for a hold after it
    if not abs(steer_rate) <= pp[FP_STEER_RATE]:
        st[FS_T_STEER] = t
    t_steer = st[FS_T_STEER]
    lateral = not (t_steer == t_steer and t - t_steer < pp[FP_STEER_HOLD])
    re, lf, lr = pp[FP_RE], pp[FP_LF], pp[FP_LR]
    mu_f = sg_f = mu_r = sg_r = _NAN
    lb_f = lb_r = 0.0
    s_f = s_r = a_f = a_r = _NAN
    mu_c, sg_c = _NAN, _INF
    accept = False
    dfz_f = dfz_r = 0.0
    sigma_s_fit = 1.0
    if vx == vx and vx >= pp[FP_V_MIN] and vy == vy and r == r and delta == delta:
        v_wf = vx * math.cos(delta) + (vy + lf * r) * math.sin(delta)
        s_f = wheel_slip_ratio(wf * re, v_wf)
        s_r = wheel_slip_ratio(wr * re, vx)
        a_f = math.atan((vy + lf * r) / vx) - delta
        a_r = math.atan((vy - lr * r) / vx)
        # slip-ratio error: the configured part and the speed estimate's, ds/dvx = -(1 + s) / vx ~ -1 / vx
        sigma_s = math.hypot(pp[FP_SSLIP], vx_sigma / vx)
        sigma_s_fit = sigma_s if sigma_s > 0.0 else 1.0
        # the lateral load transfer: the body's lateral force m ay = Fyf cos(delta) + Fxf sin(delta) + Fyr (its
        # roll moment h m ay) split between the axles by their roll stiffness, dFz = phi h |m ay| / t per wheel
        # (phi_f front, 1 - phi_f rear); under braking the rear axle's own Fy falls while ay and the rear's
        # share of the roll moment stay
        fy_b = fyf * math.cos(delta) + (fxf * math.sin(delta) if fxf == fxf else 0.0) + fyr
        phi_f = pp[FP_LT_F]
        dfz_f = phi_f * pp[FP_H] * abs(fy_b) / pp[FP_TF] if fy_b == fy_b else 0.0
        dfz_r = (1.0 - phi_f) * pp[FP_H] * abs(fy_b) / pp[FP_TR] if fy_b == fy_b else 0.0
        # the rear wheels one by one: under the excitation's braking the light (inner) wheel locks first while
        # the heavy one still rolls near its peak, and the axle's mean slip is neither wheel's; the light wheel
        # is the one on the side the body's lateral force points to (m ay > 0, to the left: the left wheel)
        if slip_rl == slip_rl and slip_rr == slip_rr:
            s_rl_w, s_rh_w = (slip_rr, slip_rl) if fy_b < 0.0 else (slip_rl, slip_rr)
        else:
            s_rl_w = s_rh_w = s_r
        # a sliding wheel (locked or spinning) brakes or drives with more torque than the road transmits: the
        # axle's Fx is not used while any of its wheels slides; as the wheel rolls again its forces rise within
        # a few hundredths of a second, and the estimates trail them (Fx from the filtered wheel acceleration,
        # Fy from the filtered ay and yaw acceleration): neither is used for slide_hold_s after
        roll_max, hold = pp[FP_ROLL_MAX], pp[FP_SLIDE_HOLD]
        sliding_f = not abs(s_f) <= roll_max
        sliding_r = not (abs(s_rl_w) <= roll_max and abs(s_rh_w) <= roll_max)
        if sliding_f:
            st[FS_T_SLIDE_F] = t
        if sliding_r:
            st[FS_T_SLIDE_R] = t
        t_sf, t_sr = st[FS_T_SLIDE_F], st[FS_T_SLIDE_R]
        recovering_f = not sliding_f and t_sf == t_sf and t - t_sf < hold
        recovering_r = not sliding_r and t_sr == t_sr and t - t_sr < hold
        # the front wheels' own slips are not estimated: the axle's mean slip on one wheel at its load
        mu_f, sg_f, lb_f = axle_friction(kf, slf, tpf, pp, s_f, s_f, a_f, fxf, fyf, fzf, 0.0, pp[FP_KPEAK_F], sigma_s,
                                         excited, lateral, sliding_f, recovering_f)
        mu_r, sg_r, lb_r = axle_friction(kr, slr, tpr, pp, s_rl_w, s_rh_w, a_r, fxr, fyr, fzr, dfz_r, pp[FP_KPEAK_R],
                                         sigma_s, excited, lateral, sliding_r, recovering_r)
        w = 0.0
        wm = 0.0
        if mu_f == mu_f and sg_f <= pp[FP_SIGMA_CYCLE]:
            w += 1.0 / (sg_f * sg_f)
            wm += mu_f / (sg_f * sg_f)
        if mu_r == mu_r and sg_r <= pp[FP_SIGMA_CYCLE]:
            w += 1.0 / (sg_r * sg_r)
            wm += mu_r / (sg_r * sg_r)
        if w > 0.0:
            mu_c, sg_c = wm / w, 1.0 / math.sqrt(w)
        # the two-axle slip fit's sample: both axles rolling, forces and loads known, no steering transient
        # (the load transfer comes from the lateral forces), and the excitation running or both axles free
        # rolling (those samples tell the slip difference's offset)
        f_min = pp[FP_FORCE_MIN]
        if (not (sliding_f or recovering_f or sliding_r or recovering_r) and fxf == fxf and fxr == fxr and fzf > 0.0
                and fzr > 0.0 and lateral and a_f == a_f and a_r == a_r):
            free = abs(fxf) <= f_min * fzf and abs(fxr) <= f_min * fzr
            # an axle near its force peak (its per-cycle channel bounds mu from above) is the channels' case:
            # the fit models the curve before the peak, where the per-cycle data do not tell mu
            near_peak = (mu_f == mu_f and sg_f <= pp[FP_SIGMA_CYCLE]) or (mu_r == mu_r and sg_r <= pp[FP_SIGMA_CYCLE])
            # and so is a rear axle whose light wheel nears its own peak before the axle does: that wheel alone
            # (the axle model at twice its load carrying the axle's force, as in the fit) bounds mu from above
            if excited and not near_peak and (s_rl_w != s_rh_w or dfz_r > 0.0) and abs(fxr) > f_min * fzr:
                fz_lw = _pair_loads(fzr, dfz_r)[0]
                sfx_r = pp[FP_SFX] + pp[FP_SREL] * abs(fxr)
                m_l, sg_l = channel_mu(kr, slr, tpr, s_rl_w, s_rl_w, a_r, fz_lw, 0.0, fxr, 0, sfx_r, sigma_s,
                                       pp[FP_SALPHA], pp[FP_KREL], pp[FP_MU_MIN], pp[FP_MU_MAX], int(pp[FP_ITER]))
                near_peak = m_l == m_l and sg_l <= pp[FP_SIGMA_CYCLE]
            accept = (excited or free) and not near_peak
    mu_fit, sg_fit = _NAN, _INF
    if pp[FP_FIT_ON] != 0.0:
        fit_update(fa, grid, pp, kf, slf, tpf, kr, slr, tpr, st, dt, accept, s_f, s_r, fxf, fzf, dfz_f, a_f, fxr, fzr,
                   dfz_r, a_r, sigma_s_fit)
        # the fit's result counts only while the excitation runs (below): evaluated then only
        if excited:
            mu_fit, sg_fit = fit_result(fa, grid, pp, lb_f if lb_f > lb_r else lb_r)
    st[FS_FIT_MU], st[FS_FIT_SIG] = mu_fit, sg_fit
    # while the excitation runs, this cycle's estimate is the fit's or the per-cycle channels', whichever is
    # the more certain (they share the data: not combined); the fit's window outlasts the excitation, its
    # result counts only during it
    if excited and mu_fit == mu_fit and sg_fit <= pp[FP_SIGMA_CYCLE] and (not sg_c <= sg_fit):
        mu_c, sg_c = mu_fit, sg_fit
    # exponentially forgetting mean of the per-cycle estimates (weights 1 / sigma^2): one cycle's jump (a
    # transient at the excitation's start) does not decide
    a = math.exp(-dt / pp[FP_TAU]) if dt > 0.0 else 1.0
    info, total, count = a * st[FS_INFO], a * st[FS_SUM], a * st[FS_COUNT]
    if mu_c == mu_c:
        wi = 1.0 / (sg_c * sg_c)
        info += wi
        total += wi * mu_c
        count += 1.0
    st[FS_INFO], st[FS_SUM], st[FS_COUNT] = info, total, count
    if info > 0.0 and count >= pp[FP_N_MIN]:
        mu = total / info
        sigma = math.sqrt(count / info)  # the window's RMS sigma: errors of one run are correlated
    else:
        mu, sigma = _NAN, _INF
    valid = mu == mu and sigma <= pp[FP_SIGMA_MAX]
    st[FS_MU_ANY] = mu
    st[FS_MU] = mu if valid else _NAN
    st[FS_SIGMA] = sigma
    st[FS_VALID] = 1.0 if valid else 0.0
    st[FS_LB_F], st[FS_LB_R] = lb_f, lb_r
    st[FS_LB] = lb_f if lb_f > lb_r else lb_r
    st[FS_MU_F], st[FS_SIG_F], st[FS_MU_R], st[FS_SIG_R] = mu_f, sg_f, mu_r, sg_r
    st[FS_MU_CYCLE], st[FS_SIG_CYCLE] = mu_c, sg_c
    st[FS_S_F], st[FS_S_R], st[FS_A_F], st[FS_A_R] = s_f, s_r, a_f, a_r


def observability(tire: TireModel, fz_n: float, mu: float, utilization: float, comp: int,
                  cfg: FrictionEstimatorConfig = FrictionEstimatorConfig(), vx_mps: float = 15.0,
                  vx_sigma_mps: float = 0.05, stiffness_error: float = 0.0) -> tuple[float, float]:
    """(mu, sigma_mu) [-] one cycle of pure-slip data gives (comp 0: braking
    Fx against the slip ratio, 1: Fy against the slip angle) with the axle
    at ``utilization`` of its peak force on a road of friction ``mu``, load
    fz_n [N], at speed vx_mps with the speed estimate's sigma vx_sigma_mps
    [m/s]; the same equations as the cycle (:func:`channel_mu`). The data
    come from the model itself, its stiffness changed by the relative
    ``stiffness_error`` (a road tire stiffer than the model: > 0); (NaN,
    inf) where the data do not tell."""
    if not 0.0 < utilization <= 1.0:
        raise ValueError(f"utilization must be in (0, 1], got {utilization}")
    st = ScalarTire(tire)
    x = np.linspace(1e-5, 0.3 if comp == 0 else math.radians(15.0), 6001)
    sgn = -1.0 if comp == 0 else 1.0  # braking slip; the slip angle's force is negative for alpha > 0
    f = np.abs(tire.forces(sgn * x, 0.0, fz_n, mu)[0] if comp == 0 else tire.forces(0.0, x, fz_n, mu)[1])
    k_peak = int(np.argmax(f))
    i = int(np.argmax(f[:k_peak + 1] >= utilization * f[k_peak])) if utilization < 1.0 else k_peak
    x_meas = x[i] / (1.0 + stiffness_error)  # a stiffer tire reaches the force at less slip (B x = K x / (C D))
    s, alpha = (sgn * x_meas, 0.0) if comp == 0 else (0.0, x_meas)
    f_meas = (sgn if comp == 0 else -1.0) * float(f[i])
    sigma_s = math.hypot(cfg.sigma_slip, vx_sigma_mps / vx_mps)
    sigma_f = (cfg.sigma_fx_n if comp == 0 else cfg.sigma_fy_n) + cfg.sigma_force_rel * abs(f_meas)
    return channel_mu(st.kind, st.slot, st.params, s, s, alpha, float(fz_n), 0.0, f_meas, comp, sigma_f, sigma_s,
                      math.radians(cfg.sigma_slip_angle_deg), cfg.sigma_stiffness_rel, cfg.mu_min, cfg.mu_max, 30)


def peak_force_ratio(tire: TireModel, fz_n: float) -> float:
    """The model's largest combined |F| / (mu Fz) [-] at load fz_n: one
    vectorized ``forces`` call over slip ratio, slip angle and mu."""
    s = np.linspace(-1.0, 1.0, 201)[:, None, None]
    alpha = np.radians(np.linspace(0.0, 30.0, 61))[None, :, None]
    mu = np.array([0.2, 0.5, 1.0, 1.5])[None, None, :]
    fx, fy = tire.forces(s, alpha, fz_n, mu)
    return float(np.max(np.hypot(fx, fy) / (mu * fz_n)))


@dataclass(slots=True)
class TireFriction:
    """One cycle's friction from the tires (SI, [-]); NaN where unknown. A
    new one every cycle (not frozen: a frozen dataclass's __init__ sets each
    of its 17 fields through object.__setattr__, a cost paid every cycle)."""

    mu: float  #: filtered point estimate, NaN while its sigma is above sigma_max
    sigma: float  #: its standard deviation (inf while nothing is known)
    valid: bool  #: sigma <= sigma_max
    lower_bound: float  #: max over the axles, this cycle
    lower_bound_front: float
    lower_bound_rear: float
    mu_front: float  #: this cycle's front-axle estimate (NaN: none)
    sigma_front: float
    mu_rear: float
    sigma_rear: float
    slip_front: float  #: the slips used [-, rad]
    slip_rear: float
    alpha_front_rad: float
    alpha_rear_rad: float
    mu_any: float  #: the filtered estimate whatever its sigma (NaN: nothing known), for the mismatch test
    mu_fit: float = _NAN  #: the two-axle slip fit's friction while an excitation runs (NaN: none, or no excitation)
    sigma_fit: float = _INF  #: its standard deviation


class TireFrictionEstimator:
    """The estimator of the module doc; ``update(estimates) -> TireFriction``."""

    def __init__(self, vehicle: VehicleParams, front_tire: TireModel, rear_tire: TireModel,
                 cfg: FrictionEstimatorConfig = FrictionEstimatorConfig()):
        if not cfg.mu_max > cfg.mu_min:
            raise ValueError("estimators.friction: mu_max must be greater than mu_min")
        self.cfg = cfg
        self._front = ScalarTire(front_tire)
        self._rear = ScalarTire(rear_tire)
        fzf, fzr = vehicle.static_axle_loads_n()
        self.k_peak_front = peak_force_ratio(front_tire, fzf)
        self.k_peak_rear = peak_force_ratio(rear_tire, fzr)
        p = self._p = np.zeros(FP_N)
        p[FP_MU_MIN], p[FP_MU_MAX] = cfg.mu_min, cfg.mu_max
        p[FP_SFX], p[FP_SFY], p[FP_SREL] = cfg.sigma_fx_n, cfg.sigma_fy_n, cfg.sigma_force_rel
        p[FP_SSLIP], p[FP_SALPHA] = cfg.sigma_slip, math.radians(cfg.sigma_slip_angle_deg)
        p[FP_KREL] = cfg.sigma_stiffness_rel
        p[FP_SIGMA_MAX], p[FP_SIGMA_CYCLE] = cfg.sigma_max, cfg.sigma_cycle_max
        p[FP_KPEAK_F], p[FP_KPEAK_R] = self.k_peak_front, self.k_peak_rear
        p[FP_PEAK_MARGIN], p[FP_FZ_REL] = cfg.peak_margin, cfg.bound_fz_rel
        p[FP_BX_ABS], p[FP_BY_ABS], p[FP_B_REL] = cfg.bound_fx_n, cfg.bound_fy_n, cfg.bound_force_rel
        p[FP_FORCE_MIN], p[FP_ROLL_MAX] = cfg.force_min_ratio, cfg.rolling_slip_max
        p[FP_TAU], p[FP_N_MIN] = cfg.tau_s, cfg.min_cycles
        p[FP_LF], p[FP_LR], p[FP_RE] = vehicle.lf_m, vehicle.lr_m, vehicle.wheel_radius_m
        p[FP_V_MIN], p[FP_ITER] = cfg.min_speed_kmh / 3.6, 12
        p[FP_STEER_RATE], p[FP_STEER_HOLD] = math.radians(cfg.steady_steering_rate_degps), cfg.steering_hold_s
        p[FP_SLIDE_HOLD] = cfg.slide_hold_s
        p[FP_H], p[FP_TF], p[FP_TR] = vehicle.cog_height_m, vehicle.track_front_m, vehicle.track_rear_m
        p[FP_FIT_TAU], p[FP_SIG_D], p[FP_C0_SIG] = cfg.fit_tau_s, cfg.sigma_slip_difference, cfg.fit_offset_sigma
        p[FP_FIT_REL], p[FP_SPEED_CYC] = cfg.fit_model_sigma_rel, cfg.speed_error_cycles
        p[FP_FIT_ON] = 1.0 if cfg.slip_fit else 0.0
        p[FP_LT_F] = cfg.load_transfer_front_share
        self.grid = g = np.geomspace(cfg.mu_min, cfg.mu_max, int(cfg.fit_grid_points))
        # the fit says nothing while its posterior is nearly the prior (uniform in mu on the grid): 0.8 of its sd
        p[FP_FIT_SD0] = 0.8 * float(np.sqrt(np.average((g - np.average(g, weights=g)) ** 2, weights=g)))
        self._fa = np.zeros((self.grid.size, FA_N))
        self._s = np.zeros(FS_N)
        self._hist = np.full((KH_ROWS, KH_N), _NAN)
        self.reset()

    def reset(self) -> None:
        s = self._s
        s[:] = _NAN
        s[FS_INFO] = s[FS_SUM] = s[FS_COUNT] = 0.0
        s[FS_SIGMA] = _INF
        s[FS_VALID] = 0.0
        s[FS_LB] = s[FS_LB_F] = s[FS_LB_R] = 0.0
        s[FS_FIT_HAVE] = 0.0
        s[FS_FIT_SIG] = _INF
        self._fa[:] = 0.0
        self._hist[:] = _NAN

    def step(self, t: float, fxf: float, fyf: float, fzf: float, fxr: float, fyr: float, fzr: float,
             wheel_front_radps: float, wheel_rear_radps: float, vx_mps: float, vy_mps: float,
             yaw_rate_radps: float, delta_rad: float, excited: bool = True,
             vx_sigma_mps: float = 0.0, steering_rate_radps: float = 0.0, slip_rl: float = _NAN,
             slip_rr: float = _NAN, kinematics_time: float = _NAN, force_time: float = _NAN) -> TireFriction:
        """One cycle from explicit inputs (SI; see friction_step): the
        kinematic inputs measured at ``kinematics_time`` [s] (the wheel
        speeds' frame), the forces at ``force_time`` [s] (the rear brake
        pressures' frame); NaN: both at t."""
        f, r = self._front, self._rear
        friction_step(self._s, self._p, self._fa, self.grid, f.kind, f.slot, f.params, r.kind, r.slot, r.params,
                      float(t), float(fxf),
                      float(fyf), float(fzf), float(fxr), float(fyr), float(fzr), float(wheel_front_radps),
                      float(wheel_rear_radps), float(vx_mps), float(vy_mps),
                      float(yaw_rate_radps), float(delta_rad), bool(excited), float(vx_sigma_mps),
                      float(steering_rate_radps), float(slip_rl), float(slip_rr), self._hist,
                      float(kinematics_time), float(force_time))
        return self.result()

    def update(self, t: float, e, excited: bool, kinematics_time: float = _NAN,
               force_time: float = _NAN) -> TireFriction:
        """One cycle from the bank's Estimates ``e`` at time t [s] (frame
        times as in :meth:`step`)."""
        return self.step(t, e.fx_front_n, e.fy_front_n, e.fz_front_n, e.fx_rear_n, e.fy_rear_n, e.fz_rear_n,
                         e.wheel_speed_front_radps, e.wheel_speed_rear_radps, e.vx_mps, e.vy_mps,
                         e.yaw_rate_radps, e.delta_rad, excited, e.vx_sigma_mps, e.steering_wheel_rate_radps,
                         e.slip_rl, e.slip_rr, kinematics_time, force_time)

    def result(self) -> TireFriction:
        s = self._s.tolist()
        return TireFriction(s[FS_MU], s[FS_SIGMA], s[FS_VALID] != 0.0, s[FS_LB], s[FS_LB_F], s[FS_LB_R], s[FS_MU_F],
                            s[FS_SIG_F], s[FS_MU_R], s[FS_SIG_R], s[FS_S_F], s[FS_S_R], s[FS_A_F], s[FS_A_R], s[FS_MU_ANY],
                            s[FS_FIT_MU], s[FS_FIT_SIG])


class FrictionBelief:
    """The friction the monitor judges with: the bus
    estimate (or the configured default), unless the tires show less.

    The tires show less when their filtered estimate plus ``mismatch_sigmas``
    standard deviations is below the bus value: then the monitor believes
    the tires' estimate plus ``believe_sigmas`` standard deviations (default
    0: the estimate itself; never below their lower bound, never above the
    bus value) and reports a mismatch, and keeps both for
    ``mismatch_hold_s`` after the tires last showed it. The mismatch can be
    shown before the estimate is published (sigma above sigma_max): the
    data then exclude the bus value without telling the road's mu to 0.1,
    and the estimate may lie up to a sigma below the road's mu; judging with
    less friction than the road has can abort a harmless excitation, while
    the upper end of the band (a sigma of 0.06-0.07 above the estimate) can
    lie inside a region the road's friction does not give. Tires showing
    more friction than the bus never raise the friction used (the lower
    value is the safe one).
    """

    __slots__ = ("k", "k_believe", "hold_s", "mu_low", "last_t", "mu", "mismatch")

    def __init__(self, cfg: FrictionEstimatorConfig = FrictionEstimatorConfig()):
        self.k = cfg.mismatch_sigmas
        self.k_believe = cfg.believe_sigmas
        self.hold_s = cfg.mismatch_hold_s
        self.mu_low = _NAN  #: the tires' friction of the latest mismatch
        self.last_t = -_INF  #: time of the latest cycle showing the mismatch [s]
        self.mu = _NAN  #: believed friction [-]
        self.mismatch = False

    def update(self, t: float, mu_bus: float, tf: TireFriction) -> tuple[float, bool]:
        """(mu believed [-], mismatch) at time t [s] for the bus value mu_bus."""
        m = tf.mu_any
        if m == m and m + self.k * tf.sigma < mu_bus:
            self.last_t = t
            lb = tf.lower_bound
            m = m + self.k_believe * tf.sigma
            self.mu_low = m if not lb > m else lb
        self.mismatch = t - self.last_t <= self.hold_s
        if self.mismatch:
            self.mu = self.mu_low if self.mu_low < mu_bus else mu_bus
        else:
            self.mu = mu_bus
        return self.mu, self.mismatch
