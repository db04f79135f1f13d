"""beta / beta-dot phase-plane criterion (Inagaki et al. 1995, used in ESC) - a
comparison monitor, gating nothing unless configured.

Stable while |B1 beta_dot + B2 beta| <= 1, beta [rad], beta_dot [rad/s],
B1 [s], B2 [1/rad]. The coefficients come from the config: one pair for
every mu, or a per-mu table (linear interpolation in mu, clamped at the
ends).
"""

from __future__ import annotations

import math

from monitor.monitors.config import BetaPhasePlaneMonitorConfig

_NAN = math.nan


def _interp(x: float, xs: tuple[float, ...], ys: tuple[float, ...]) -> float:
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    for i in range(1, len(xs)):
        if x <= xs[i]:
            w = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
            return ys[i - 1] + w * (ys[i] - ys[i - 1])
    return ys[-1]  # pragma: no cover


class BetaPhasePlaneMonitor:
    """Per-cycle phase-plane check: ``index`` = |B1 beta_dot + B2 beta|, ``ok``, ``margin``."""

    __slots__ = ("cfg", "b1_s", "b2", "index", "ok", "margin")

    def __init__(self, cfg: BetaPhasePlaneMonitorConfig):
        self.cfg = cfg
        self.b1_s, self.b2 = cfg.b1_s, cfg.b2
        self.index = self.margin = _NAN
        self.ok = False

    def coefficients(self, mu: float) -> tuple[float, float]:
        """(B1 [s], B2 [1/rad]) for friction mu."""
        c = self.cfg
        if not c.mu_points or not mu == mu:
            return c.b1_s, c.b2
        return _interp(mu, c.mu_points, c.b1_s_points), _interp(mu, c.mu_points, c.b2_points)

    def update(self, beta_rad: float, beta_dot_radps: float, mu: float) -> bool:
        """One cycle; returns ``ok``. Unknown inputs are not ok."""
        self.b1_s, self.b2 = self.coefficients(mu)
        idx = abs(self.b1_s * beta_dot_radps + self.b2 * beta_rad)
        if not idx == idx:
            self.index = self.margin = _NAN
            self.ok = False
            return False
        self.index = idx
        self.ok = idx <= 1.0
        self.margin = 1.0 - idx
        return self.ok
