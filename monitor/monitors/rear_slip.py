"""Rear-axle side-slip limit monitor (seed 6.2).

alpha_r = atan((vy - lr r) / vx) with vy = vx tan(beta).
The axle is unstable when |alpha_r| exceeds the limit: ``safety_factor``
times the slip angle at which the rear tire's lateral force peaks for the
current mu and rear longitudinal utilization u = Fxr / (mu Fzr) (signed,
braking negative), or a configured constant. Trips at the limit, clears
below limit - hysteresis.

The peak angle comes from :class:`RearPeakSlipTable`, computed once from the
tire model on a (mu, u) grid at the static rear load and interpolated
bilinearly per cycle (the load dependence of the peak angle is neglected;
clamps at the grid edges are documented there).
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from monitor.monitors.config import RearSlipMonitorConfig
from monitor.tires.base import TireModel

_NAN = math.nan


class RearPeakSlipTable:
    """alpha_peak(mu, u) [rad]: slip angle of the largest |Fy| the tire can
    give while it carries the longitudinal force Fx = u mu Fz (combined slip).

    Computed with one vectorized ``forces`` call over (mu, s, alpha): for
    every (mu, alpha) the stable branch of Fx(s) (between its braking and
    traction peaks) is inverted by linear interpolation at each target Fx;
    alphas at which the target Fx exceeds the branch are infeasible. The
    arg-max over alpha is refined by a parabola through its neighbours.
    When no alpha is feasible (|u| beyond the tire's longitudinal peak) the
    peak angle is 0: no lateral capacity left, the monitor trips.

    Per cycle, ``lookup(mu, u)`` clamps mu to [mu_min, mu_max] and u to
    [-u_max, u_max] and interpolates bilinearly (pure Python, no numpy).
    """

    def __init__(
        self,
        tire: TireModel,
        fz_n: float,
        mu_grid: tuple[float, float, float] = (0.1, 1.5, 0.05),
        u_max: float = 0.95,
        u_step: float = 0.05,
        alpha_max_deg: float = 25.0,
        alpha_step_deg: float = 0.2,
        slip_max: float = 0.35,
        n_slip: int = 141,
    ):
        mu0, mu1, dmu = mu_grid
        self.mu = np.round(np.arange(mu0, mu1 + 0.5 * dmu, dmu), 10)
        self.u = np.round(np.arange(-u_max, u_max + 0.5 * u_step, u_step), 10)
        self.fz_n = float(fz_n)
        alpha = np.deg2rad(np.arange(0.0, alpha_max_deg + 0.5 * alpha_step_deg, alpha_step_deg))
        s = np.linspace(-slip_max, slip_max, n_slip)
        M, A, S = self.mu.size, alpha.size, s.size
        fx, fy = tire.forces(s[None, None, :], alpha[None, :, None], self.fz_n, self.mu[:, None, None])
        fx = np.asarray(fx, dtype=float).reshape(M, A, S)
        fy = np.abs(np.asarray(fy, dtype=float)).reshape(M, A, S)
        # stable branch of Fx(s) per (mu, alpha): indices between arg-min and arg-max
        i_lo = np.argmin(fx, axis=-1)
        i_hi = np.argmax(fx, axis=-1)
        idx = np.arange(S)
        # make Fx strictly usable for a count-based inversion: -inf before, +inf after the branch
        fx_b = np.where(idx < i_lo[..., None], -np.inf, np.where(idx > i_hi[..., None], np.inf, fx))
        fx_min = np.take_along_axis(fx, i_lo[..., None], -1)[..., 0]
        fx_max = np.take_along_axis(fx, i_hi[..., None], -1)[..., 0]
        target = (self.u[None, :] * self.mu[:, None] * self.fz_n)[:, None, :]  # (M, 1, U)
        # k = number of branch samples below the target -> target between k-1 and k
        k = np.sum(fx_b[:, :, None, :] < target[..., None], axis=-1)  # (M, A, U)
        k = np.clip(k, 1, S - 1)
        f0 = np.take_along_axis(fx_b, k - 1, -1)
        f1 = np.take_along_axis(fx_b, k, -1)
        y0 = np.take_along_axis(fy, k - 1, -1)
        y1 = np.take_along_axis(fy, k, -1)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.clip((target - f0) / (f1 - f0), 0.0, 1.0)
        fy_at = np.where(np.isfinite(w), y0 + w * (y1 - y0), np.maximum(y0, y1))
        feasible = (target >= fx_min[..., None]) & (target <= fx_max[..., None])
        fy_at = np.where(feasible, fy_at, -np.inf)  # (M, A, U)
        j = np.argmax(fy_at, axis=1)  # (M, U)
        any_ok = np.any(feasible, axis=1)
        jm = np.clip(j - 1, 0, A - 1)
        jp = np.clip(j + 1, 0, A - 1)
        g = lambda jj: np.take_along_axis(fy_at, jj[:, None, :], 1)[:, 0, :]  # noqa: E731
        ym, y0_, yp = g(jm), g(j), g(jp)
        da = alpha[1] - alpha[0]
        denom = ym - 2.0 * y0_ + yp
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = np.where((j > 0) & (j < A - 1) & np.isfinite(denom) & (denom < 0), 0.5 * (ym - yp) / denom, 0.0)
        shift = np.clip(np.nan_to_num(shift), -0.5, 0.5)
        peak = alpha[j] + shift * da
        self.alpha_peak_rad = np.where(any_ok, peak, 0.0)  # (M, U)
        self._table = self.alpha_peak_rad.tolist()
        self._mu0, self._dmu, self._nmu = float(self.mu[0]), float(dmu), int(M)
        self._u0, self._du, self._nu = float(self.u[0]), float(u_step), int(self.u.size)

    def lookup(self, mu: float, u: float) -> float:
        """alpha_peak [rad] at friction mu [-] and signed utilization u [-]."""
        if not (mu == mu and u == u):
            return _NAN
        x = (mu - self._mu0) / self._dmu
        y = (u - self._u0) / self._du
        x = min(max(x, 0.0), self._nmu - 1.0)
        y = min(max(y, 0.0), self._nu - 1.0)
        i = min(int(x), self._nmu - 2)
        j = min(int(y), self._nu - 2)
        fx, fy = x - i, y - j
        t = self._table
        a = t[i][j] + fy * (t[i][j + 1] - t[i][j])
        b = t[i + 1][j] + fy * (t[i + 1][j + 1] - t[i + 1][j])
        return float(a + fx * (b - a))


_TABLE_CACHE: OrderedDict[tuple[object, ...], tuple[TireModel, RearPeakSlipTable]] = OrderedDict()


def peak_slip_table(tire: TireModel, fz_n: float) -> RearPeakSlipTable:
    """A :class:`RearPeakSlipTable` for (tire, fz), shared between pipelines
    built for the same tire (a kernel model is identified by its parameter
    vector, any other model by identity); the 8 most recent are kept."""
    params = getattr(tire, "kernel_params", None)
    ident = params().tobytes() if callable(params) else id(tire)
    key = (type(tire).__qualname__, ident, float(fz_n))
    hit = _TABLE_CACHE.get(key)
    if hit is not None:
        _TABLE_CACHE.move_to_end(key)
        return hit[1]
    table = RearPeakSlipTable(tire, fz_n)
    _TABLE_CACHE[key] = (tire, table)  # the tire is kept alive so its id is not reused
    while len(_TABLE_CACHE) > 8:
        _TABLE_CACHE.popitem(last=False)
    return table


def rear_slip_angle(beta_rad: float, r_radps: float, vx_mps: float, lr_m: float) -> float:
    """alpha_r = atan((vy - lr r) / vx) [rad], vy = vx tan(beta)."""
    return math.atan((vx_mps * math.tan(beta_rad) - lr_m * r_radps) / vx_mps)


class RearSlipMonitor:
    """|alpha_r| against its limit, with hysteresis (module doc)."""

    __slots__ = ("cfg", "lr", "table", "hyst", "const", "alpha_r_rad", "limit_rad", "peak_rad",
                 "utilization_x", "margin", "tripped")

    def __init__(self, cfg: RearSlipMonitorConfig, lr_m: float, table: RearPeakSlipTable | None):
        if cfg.limit_mode == "tire_peak" and table is None:
            raise ValueError("limit_mode 'tire_peak' needs a RearPeakSlipTable")
        self.cfg = cfg
        self.lr = lr_m
        self.table = table
        self.hyst = math.radians(cfg.hysteresis_deg)
        self.const = math.radians(cfg.limit_constant_deg)
        self.alpha_r_rad = _NAN
        self.limit_rad = _NAN
        self.peak_rad = _NAN
        self.utilization_x = _NAN
        self.margin = _NAN
        self.tripped = False

    def limit(self, mu: float, fxr_n: float, fzr_n: float) -> float:
        """The slip-angle limit [rad] for friction mu, rear Fx and Fz [N]."""
        if self.cfg.limit_mode == "constant":
            self.peak_rad = _NAN
            self.utilization_x = _NAN
            return self.const
        cap = mu * fzr_n
        u = fxr_n / cap if cap > 0.0 else _NAN
        self.utilization_x = u
        self.peak_rad = self.table.lookup(mu, u)  # type: ignore[union-attr]
        return self.cfg.safety_factor * self.peak_rad

    def update(self, beta_rad: float, r_radps: float, vx_mps: float, mu: float,
               fxr_n: float, fzr_n: float) -> bool:
        """One cycle; returns ``tripped``. Unknown inputs trip it."""
        if vx_mps > 0.0:
            a = rear_slip_angle(beta_rad, r_radps, vx_mps, self.lr)
        else:
            a = _NAN
        lim = self.limit(mu, fxr_n, fzr_n)
        self.alpha_r_rad, self.limit_rad = a, lim
        mag = abs(a)
        if not (mag == mag and lim == lim):
            self.tripped = True
            self.margin = _NAN
            return True
        if self.tripped:
            self.tripped = not (mag < lim - self.hyst)
        else:
            self.tripped = mag > lim
        self.margin = 1.0 - mag / lim if lim > 0.0 else -1.0  # no lateral capacity left
        return self.tripped
