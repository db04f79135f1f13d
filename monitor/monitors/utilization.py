"""Tire-utilization monitor (seed 6.1.5).

Combined utilization per axle, eta = sqrt(Fx^2 + Fy^2) / (mu Fz), with the
friction the monitor believes (the bus estimate, or the lower friction the
tires show; monitor.estimation.friction). The monitor trips when the rear
axle's eta stays above ``limit`` for ``time_s``: a rear axle using (nearly)
all its friction has no lateral reserve left, whatever the region lookup
says. The margins are 1 - eta / limit per axle (1 unloaded, 0 at the limit,
negative above).

Fail-safe: an unknown rear utilization (NaN force, load or friction, an
unloaded axle) counts as above the limit.
"""

from __future__ import annotations

import math

from monitor.monitors.config import UtilizationMonitorConfig

_NAN = math.nan
_EPS_T = 1e-9


def axle_utilization(fx_n: float, fy_n: float, fz_n: float, mu: float) -> float:
    """eta = sqrt(Fx^2 + Fy^2) / (mu Fz) [-]; NaN for an unloaded axle,
    a non-positive friction or unknown inputs."""
    cap = mu * fz_n
    if not cap > 0.0:
        return _NAN
    return math.hypot(fx_n, fy_n) / cap


class UtilizationMonitor:
    """The monitor of the module doc; ``update(...) -> tripped``."""

    __slots__ = ("cfg", "front", "rear", "margin_front", "margin_rear", "over_since", "tripped")

    def __init__(self, cfg: UtilizationMonitorConfig):
        self.cfg = cfg
        self.front = _NAN
        self.rear = _NAN
        self.margin_front = _NAN
        self.margin_rear = _NAN
        self.over_since = _NAN  #: time [s] the rear axle went above the limit, NaN while below
        self.tripped = False

    def update(self, t: float, fxf_n: float, fyf_n: float, fzf_n: float, fxr_n: float, fyr_n: float, fzr_n: float,
               mu: float) -> bool:
        """One cycle at time t [s] with axle forces [N] and friction mu [-]."""
        lim = self.cfg.limit
        self.front = f = axle_utilization(fxf_n, fyf_n, fzf_n, mu)
        self.rear = r = axle_utilization(fxr_n, fyr_n, fzr_n, mu)
        self.margin_front = 1.0 - f / lim
        self.margin_rear = 1.0 - r / lim
        if r <= lim:  # NaN fails: unknown counts as above
            self.over_since = _NAN
            self.tripped = False
            return False
        if self.over_since != self.over_since:
            self.over_since = t
        self.tripped = t - self.over_since >= self.cfg.time_s - _EPS_T
        return self.tripped
