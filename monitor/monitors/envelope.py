"""Stable handling envelope (Beal & Gerdes 2013, Brown et al. 2017) - a
comparison monitor, gating nothing unless configured.

The envelope in the (beta, r) plane is bounded by

* two sloped lines |alpha_r| <= alpha_r,lim with the small-angle rear slip
  angle alpha_r = beta - lr r / vx (i.e. beta = +-alpha_r,lim + lr r / vx), and
* |r| <= r_max, with r_max = mu g / vx (``yaw_limit: mu_g``) or the rear-force
  form r_ss,max = Fyr,max (1 + lr / lf) / (m vx) (``yaw_limit: rear_force``),
  the steady-state yaw rate at which the saturated rear axle carries its
  share of the lateral force.

alpha_r,lim is the Fiala saturation angle atan(3 xi mu Fz / C_alpha) derated
by the rear longitudinal force, xi = sqrt((mu Fz)^2 - Fx^2) / (mu Fz); the
Fiala force at that angle is Fyr,max = xi mu Fz. Fz, Fx are the rear-axle
loads and forces [N], C_alpha the rear axle cornering stiffness [N/rad].
"""

from __future__ import annotations

import math

from monitor.monitors.config import EnvelopeMonitorConfig
from monitor.vehicle.params import G, VehicleParams

_NAN = math.nan


def fiala_derating(mu: float, fz_n: float, fx_n: float) -> float:
    """xi = sqrt((mu Fz)^2 - Fx^2) / (mu Fz) [-], 0 when |Fx| >= mu Fz."""
    cap = mu * fz_n
    if not cap > 0.0:
        return _NAN
    q = 1.0 - (fx_n / cap) ** 2
    return math.sqrt(q) if q > 0.0 else 0.0


class EnvelopeMonitor:
    """Per-cycle envelope check: ``slip_ok``, ``yaw_ok``, ``ok``, ``margin``."""

    __slots__ = ("cfg", "m", "lf", "lr", "c_alpha", "alpha_r_rad", "alpha_lim_rad", "r_max_radps",
                 "slip_ok", "yaw_ok", "ok", "margin")

    def __init__(self, cfg: EnvelopeMonitorConfig, vehicle: VehicleParams):
        self.cfg = cfg
        self.m = vehicle.mass_kg
        self.lf, self.lr = vehicle.lf_m, vehicle.lr_m
        self.c_alpha = vehicle.cornering_stiffness_rear_npr
        self.alpha_r_rad = self.alpha_lim_rad = self.r_max_radps = _NAN
        self.slip_ok = self.yaw_ok = self.ok = False
        self.margin = _NAN

    def update(self, beta_rad: float, r_radps: float, vx_mps: float, mu: float,
               fzr_n: float, fxr_n: float) -> bool:
        """One cycle; returns ``ok``. Unknown inputs are not ok."""
        xi = fiala_derating(mu, fzr_n, fxr_n)
        if not (vx_mps > 0.0 and xi == xi and beta_rad == beta_rad and r_radps == r_radps):
            self.alpha_r_rad = self.alpha_lim_rad = self.r_max_radps = self.margin = _NAN
            self.slip_ok = self.yaw_ok = self.ok = False
            return False
        cap = mu * fzr_n
        alpha_lim = math.atan(3.0 * xi * cap / self.c_alpha)
        alpha_r = beta_rad - self.lr * r_radps / vx_mps
        if self.cfg.yaw_limit == "rear_force":
            r_max = xi * cap * (1.0 + self.lr / self.lf) / (self.m * vx_mps)
        else:
            r_max = mu * G / vx_mps
        self.alpha_r_rad, self.alpha_lim_rad, self.r_max_radps = alpha_r, alpha_lim, r_max
        self.slip_ok = abs(alpha_r) <= alpha_lim
        self.yaw_ok = abs(r_radps) <= r_max
        self.ok = self.slip_ok and self.yaw_ok
        m_a = 1.0 - abs(alpha_r) / alpha_lim if alpha_lim > 0.0 else -1.0
        m_r = 1.0 - abs(r_radps) / r_max if r_max > 0.0 else -1.0
        self.margin = min(m_a, m_r)
        return self.ok
