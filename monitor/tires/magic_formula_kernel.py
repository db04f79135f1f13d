"""Numba kernel of the Magic Formula, Pacejka 2002 (PAC2002 / MF-Tyre 5.2)
longitudinal and lateral forces under combined slip, zero camber.

One source of truth: :func:`mf_forces` (scalar, ``@njit(cache=True)``) is
called by compiled vehicle integrators, and :func:`mf_forces_gufunc` runs it
over numpy arrays for :class:`monitor.tires.magic_formula.MagicFormula`.

Equations (Pacejka, *Tire and Vehicle Dynamics*, 2nd ed., sec. 4.3.2, with
camber gamma = 0; Fz0' = FNOMIN LFZO, dfz = (Fz - Fz0') / Fz0'; road friction
mu multiplies LMUX and LMUY):

Pure longitudinal slip (kappa = practical slip, from s by
:func:`monitor.tires.slip.practical_slip`)::

    SHx = (PHX1 + PHX2 dfz) LHX            kx = kappa + SHx
    Cx = PCX1 LCX                          mux = (PDX1 + PDX2 dfz) LMUX mu
    Dx = mux Fz                            Kx = Fz (PKX1 + PKX2 dfz) exp(PKX3 dfz) LKX
    Ex = (PEX1 + PEX2 dfz + PEX3 dfz^2) (1 - PEX4 sgn(kx)) LEX  (<= 1)
    Bx = Kx / (Cx Dx)                      SVx = Fz (PVX1 + PVX2 dfz) LVX LMUX mu
    Fx0 = Dx sin(Cx atan(Bx kx - Ex (Bx kx - atan(Bx kx)))) + SVx

Pure lateral slip (alpha in rad; ISO sign: PKY1 < 0 makes Fy oppose alpha)::

    SHy = (PHY1 + PHY2 dfz) LHY            ay = alpha + SHy
    Cy = PCY1 LCY                          muy = (PDY1 + PDY2 dfz) LMUY mu
    Dy = muy Fz                            Ey = (PEY1 + PEY2 dfz) (1 - PEY3 sgn(ay)) LEY  (<= 1)
    Ky = PKY1 Fz0' sin(2 atan(Fz / (PKY2 Fz0'))) LKY      (KY_MODE = 0, PAC2002)
    Ky = PKY1 Fz LKY                                      (KY_MODE = 1, proportional)
    By = Ky / (Cy Dy)                      SVy = Fz (PVY1 + PVY2 dfz) LVY LMUY mu
    Fy0 = Dy sin(Cy atan(By ay - Ey (By ay - atan(By ay)))) + SVy

Combined slip (weighting functions)::

    Bxa = RBX1 cos(atan(RBX2 kappa)) LXAL  Cxa = RCX1  Exa = REX1 + REX2 dfz (<= 1)
    SHxa = RHX1                            as = alpha + SHxa
    Gxa = cos(Cxa atan(Bxa as - Exa (Bxa as - atan(Bxa as)))) / (same at as = SHxa)
    Fx = Gxa Fx0
    Byk = RBY1 cos(atan(RBY2 (alpha - RBY3))) LYKA  Cyk = RCY1  Eyk = REY1 + REY2 dfz (<= 1)
    SHyk = RHY1 + RHY2 dfz                 ks = kappa + SHyk
    Gyk = cos(Cyk atan(Byk ks - Eyk (Byk ks - atan(Byk ks)))) / (same at ks = SHyk)
    DVyk = muy Fz (RVY1 + RVY2 dfz) cos(atan(RVY4 alpha))
    SVyk = DVyk sin(RVY5 atan(RVY6 kappa)) LVYKA
    Fy = Gyk Fy0 + SVyk

Road-friction similarity (MU_SIMILARITY = 1, an extension of PAC2002 that is
exact PAC2002 at mu = 1): since B = K / (C D) grows as 1 / mu, the pure-slip
curves obey F_mu(x) = mu F_1(x / mu); the weighting functions G_x_alpha,
G_y_kappa (not the pure curves, nor SVyk) are evaluated at kappa / mu and
alpha / mu so the combined forces obey the same similarity and stay inside the
friction ellipse at low mu (plain PAC2002 weights would let the combined force
exceed it by ~40 % at mu = 0.3). MU_SIMILARITY = 0 gives plain PAC2002.

N_TIRES lumps identical tires: the kernel returns N F_tire(Fz / N), so an axle
model is one tire file with N_TIRES = 2. Fz <= 0 or mu <= 0 gives zero force;
a NaN Fz or mu gives NaN (unknown, not unloaded).
"""

from __future__ import annotations

import math

import numpy as np
from numba import guvectorize, njit

from monitor.numba_cache import drop_stale_cache
from monitor.tires import slip
from monitor.tires.base import GUFUNC_LAYOUT, GUFUNC_SIGNATURES
from monitor.tires.slip import clip_slip, clip_slip_angle, practical_slip

drop_stale_cache(__file__, [slip])  # the kernel compiles slip's helpers in

#: layout of the kernel's parameter vector p (float64), in this order
PARAM_NAMES: tuple[str, ...] = (
    "N_TIRES", "KY_MODE", "MU_SIMILARITY", "FNOMIN",
    # scaling factors
    "LFZO", "LCX", "LMUX", "LEX", "LKX", "LHX", "LVX",
    "LCY", "LMUY", "LEY", "LKY", "LHY", "LVY", "LXAL", "LYKA", "LVYKA",
    # pure longitudinal
    "PCX1", "PDX1", "PDX2", "PEX1", "PEX2", "PEX3", "PEX4", "PKX1", "PKX2", "PKX3", "PHX1", "PHX2", "PVX1", "PVX2",
    # pure lateral
    "PCY1", "PDY1", "PDY2", "PEY1", "PEY2", "PEY3", "PKY1", "PKY2", "PHY1", "PHY2", "PVY1", "PVY2",
    # combined longitudinal
    "RBX1", "RBX2", "RCX1", "REX1", "REX2", "RHX1",
    # combined lateral
    "RBY1", "RBY2", "RBY3", "RCY1", "REY1", "REY2", "RHY1", "RHY2", "RVY1", "RVY2", "RVY4", "RVY5", "RVY6",
)

#: index of each parameter in p
INDEX: dict[str, int] = {name: i for i, name in enumerate(PARAM_NAMES)}

#: parameters that default to 1 (scaling factors, N_TIRES, MU_SIMILARITY); all others default to 0
UNIT_DEFAULTS = frozenset(n for n in PARAM_NAMES if n.startswith("L")) | {"N_TIRES", "MU_SIMILARITY"}

# compile-time constants for the kernel (numba freezes module-level ints)
(N_TIRES, KY_MODE, MU_SIMILARITY, FNOMIN,
 LFZO, LCX, LMUX, LEX, LKX, LHX, LVX,
 LCY, LMUY, LEY, LKY, LHY, LVY, LXAL, LYKA, LVYKA,
 PCX1, PDX1, PDX2, PEX1, PEX2, PEX3, PEX4, PKX1, PKX2, PKX3, PHX1, PHX2, PVX1, PVX2,
 PCY1, PDY1, PDY2, PEY1, PEY2, PEY3, PKY1, PKY2, PHY1, PHY2, PVY1, PVY2,
 RBX1, RBX2, RCX1, REX1, REX2, RHX1,
 RBY1, RBY2, RBY3, RCY1, REY1, REY2, RHY1, RHY2, RVY1, RVY2, RVY4, RVY5, RVY6) = range(len(PARAM_NAMES))
N_PARAMS = len(PARAM_NAMES)

assert INDEX["RVY6"] == RVY6 and INDEX["PCY1"] == PCY1 and INDEX["RBX1"] == RBX1 and INDEX["FNOMIN"] == FNOMIN


def default_params() -> np.ndarray:
    """A parameter vector with scaling factors and N_TIRES 1, everything else 0."""
    p = np.zeros(N_PARAMS)
    for name in UNIT_DEFAULTS:
        p[INDEX[name]] = 1.0
    return p


@njit(cache=True)
def cos_atan(x: float) -> float:
    """cos(atan(x)) = 1 / sqrt(1 + x^2) (exact identity, no trig call)."""
    return 1.0 / math.sqrt(1.0 + x * x)


@njit(cache=True)
def _phase(b: float, e: float, x: float) -> float:
    """B x - E (B x - atan(B x))."""
    bx = b * x
    if e == 0.0:
        return bx
    return bx - e * (bx - math.atan(bx))


@njit(cache=True)
def magic_sine(b: float, c: float, d: float, e: float, x: float) -> float:
    """D sin(C atan(B x - E (B x - atan(B x))))."""
    return d * math.sin(c * math.atan(_phase(b, e, x)))


@njit(cache=True)
def magic_cosine(b: float, c: float, e: float, x: float) -> float:
    """cos(C atan(B x - E (B x - atan(B x)))): the PAC2002 weighting shape."""
    phi = _phase(b, e, x)
    if c == 1.0:
        return cos_atan(phi)
    return math.cos(c * math.atan(phi))


@njit(cache=True)
def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True)
def mf_forces(s: float, alpha: float, fz: float, mu: float, p: np.ndarray) -> tuple[float, float]:
    """(Fx, Fy) [N] of the PAC2002 Magic Formula under combined slip for slip
    ratio s [-] (seed eq. 2.1), slip angle alpha [rad], load fz [N] (of all
    N_TIRES together) and road friction mu [-]; p from
    ``MagicFormula.kernel_params()`` (layout :data:`PARAM_NAMES`). NaN fz or
    mu gives NaN; fz <= 0 or mu <= 0 gives 0."""
    n = p[N_TIRES]
    if fz != fz or mu != mu:
        return math.nan, math.nan
    if not (fz > 0.0 and mu > 0.0):
        return 0.0, 0.0
    fzt = fz / n
    s = clip_slip(s)
    alpha = clip_slip_angle(alpha)
    kappa = practical_slip(s)
    fz0 = p[FNOMIN] * p[LFZO]
    dfz = (fzt - fz0) / fz0

    # pure longitudinal slip
    shx = (p[PHX1] + p[PHX2] * dfz) * p[LHX]
    kx = kappa + shx
    cx = p[PCX1] * p[LCX]
    mux = (p[PDX1] + p[PDX2] * dfz) * p[LMUX] * mu
    dx = mux * fzt
    ex = (p[PEX1] + p[PEX2] * dfz + p[PEX3] * dfz * dfz) * (1.0 - p[PEX4] * _sign(kx)) * p[LEX]
    ex = min(ex, 1.0)
    kkx = fzt * (p[PKX1] + p[PKX2] * dfz) * p[LKX]
    if p[PKX3] != 0.0:
        kkx *= math.exp(p[PKX3] * dfz)
    svx = fzt * (p[PVX1] + p[PVX2] * dfz) * p[LVX] * p[LMUX] * mu
    fx0 = svx
    if dx > 0.0:
        bx = kkx / (cx * dx)
        fx0 += magic_sine(bx, cx, dx, ex, kx)

    # pure lateral slip
    shy = (p[PHY1] + p[PHY2] * dfz) * p[LHY]
    ay = alpha + shy
    cy = p[PCY1] * p[LCY]
    muy = (p[PDY1] + p[PDY2] * dfz) * p[LMUY] * mu
    dy = muy * fzt
    ey = (p[PEY1] + p[PEY2] * dfz) * (1.0 - p[PEY3] * _sign(ay)) * p[LEY]
    ey = min(ey, 1.0)
    if p[KY_MODE] == 0.0:
        kky = p[PKY1] * fz0 * math.sin(2.0 * math.atan(fzt / (p[PKY2] * fz0))) * p[LKY]
    else:
        kky = p[PKY1] * fzt * p[LKY]
    svy = fzt * (p[PVY1] + p[PVY2] * dfz) * p[LVY] * p[LMUY] * mu
    fy0 = svy
    if dy > 0.0:
        by = kky / (cy * dy)
        fy0 += magic_sine(by, cy, dy, ey, ay)

    # combined slip: slips seen by the weighting functions (road-friction similarity)
    if p[MU_SIMILARITY] != 0.0:
        kw = kappa / mu
        aw = alpha / mu
    else:
        kw = kappa
        aw = alpha

    # combined slip: longitudinal weighting G_x_alpha
    bxa = p[RBX1] * cos_atan(p[RBX2] * kw) * p[LXAL]
    cxa = p[RCX1]
    exa = min(p[REX1] + p[REX2] * dfz, 1.0)
    shxa = p[RHX1]
    gxa = magic_cosine(bxa, cxa, exa, aw + shxa)
    if shxa != 0.0:
        gxa /= magic_cosine(bxa, cxa, exa, shxa)

    # combined slip: lateral weighting G_y_kappa and kappa-induced side force
    byk = p[RBY1] * cos_atan(p[RBY2] * (aw - p[RBY3])) * p[LYKA]
    cyk = p[RCY1]
    eyk = min(p[REY1] + p[REY2] * dfz, 1.0)
    shyk = p[RHY1] + p[RHY2] * dfz
    gyk = magic_cosine(byk, cyk, eyk, kw + shyk)
    if shyk != 0.0:
        gyk /= magic_cosine(byk, cyk, eyk, shyk)
    svyk = 0.0
    dvy_coef = p[RVY1] + p[RVY2] * dfz
    if dvy_coef != 0.0:
        dvyk = muy * fzt * dvy_coef * cos_atan(p[RVY4] * alpha)
        svyk = dvyk * math.sin(p[RVY5] * math.atan(p[RVY6] * kappa)) * p[LVYKA]

    return n * gxa * fx0, n * (gyk * fy0 + svyk)


@guvectorize(GUFUNC_SIGNATURES, GUFUNC_LAYOUT, cache=True)
def mf_forces_gufunc(s, alpha, fz, mu, p, fx, fy):  # pragma: no cover - compiled
    """numpy gufunc running :func:`mf_forces` element-wise with broadcasting."""
    fx[0], fy[0] = mf_forces(s, alpha, fz, mu, p)
