"""Replay figures in the manner of seed figs. 6.9-6.16 (thesis 6.3):

* ``monitors.png``: monitoring variables against time (figs. 6.9-6.11,
  6.14): speed and steering, excitation torque, side-slip and yaw rate, the
  rear slip angle against its limit, the region margin, axle utilization and
  the command; excitations shaded, ABORTs and each monitor's first flag
  marked;
* ``beta_r_plane.png``: the state's track in the beta-r plane over the
  stability region looked up at the worst moment of each excitation (the
  cycle of smallest region margin; figs. 6.12, 6.15);
* ``monitor_comparison.png``: both monitors' stability signals against the
  wheel speeds (figs. 6.13, 6.16);
* ``friction.png``: the friction estimate on the bus against the friction
  the tires show (estimate with its one-sigma band, lower bound) and the
  friction judged with, and the utilization of both axles with that
  friction against the utilization monitor's limit, over the excitations.

Units convert to deg, deg/s and km/h here only.
"""

from __future__ import annotations

import math
import pathlib
import textwrap
from collections.abc import Callable, Iterator
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_replay"]

_DEG = 180.0 / math.pi
_COMMAND_LEVEL = {"INHIBIT": 0, "ACTIVATE": 1, "ABORT": 2}
#: a line with more samples than this is drawn as its per-bucket min/max envelope
_MAX_POINTS = 4000


def _bucket(n: int, max_points: int = _MAX_POINTS) -> int:
    """Samples per min/max bucket for a line of ``n`` samples (1: drawn as is)."""
    return 1 if n <= max_points else int(np.ceil(2 * n / max_points))


def _envelope(t: np.ndarray, y: np.ndarray, max_points: int = _MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to the min and max of each of ``max_points / 2`` buckets
    in time order, so a 10-minute replay draws fast and no spike is lost."""
    return _bucket_envelope(t, y, _bucket(len(t), max_points))


def _bucket_envelope(t: np.ndarray, y: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) as the samples of min and max y of each bucket of ``k``
    samples from the first, in time order (a bucket without a finite value:
    NaN), and the last ``len(t) % k`` samples as they are; ``k`` 1: as is.
    Buckets start at multiples of ``k``, so the envelope of a line read in
    parts of multiples of ``k`` samples is that of the whole line."""
    n = len(t)
    if k <= 1:
        return t, y
    m = (n // k) * k
    tb = t[:m].reshape(-1, k)
    yb = y[:m].reshape(-1, k)
    finite = np.isfinite(yb)
    safe_hi = np.where(finite, yb, -np.inf)
    safe_lo = np.where(finite, yb, np.inf)
    i_hi = safe_hi.argmax(axis=1)
    i_lo = safe_lo.argmin(axis=1)
    rows = np.arange(len(tb))
    first = np.minimum(i_lo, i_hi)
    second = np.maximum(i_lo, i_hi)
    tt = np.column_stack((tb[rows, first], tb[rows, second])).ravel()
    yy = np.column_stack((yb[rows, first], yb[rows, second])).ravel()
    none = ~finite.any(axis=1)
    yy.reshape(-1, 2)[none] = np.nan
    return np.concatenate((tt, t[m:])), np.concatenate((yy, y[m:]))


#: rows the figures read from the table at a time (rounded down to a multiple of the envelope's bucket)
_CHUNK_ROWS = 1 << 16
#: a beta-r track longer than this many samples is drawn from every k-th sample
_MAX_TRACK = 16 * _MAX_POINTS

class _Part:
    """Rows a..b-1 of the table: ``part(name)`` a column as float64 (NaN
    where not a number), ``part.text(name)`` as text."""

    def __init__(self, table: Any, a: int, b: int):
        self.table, self.a, self.b = table, a, b

    def __call__(self, name: str) -> np.ndarray:
        return np.asarray(self.table.numeric_range(name, self.a, self.b), dtype=float)

    def text(self, name: str) -> np.ndarray:
        return self.table.strings_range(name, self.a, self.b)


Column = _Part


class _Columns:
    """What the figures draw, read from the table (a CycleTable or the
    streamed replay's ColumnStore) in parts of at most ``_CHUNK_ROWS`` rows:
    lines as their min/max envelopes (at most ``max_points`` samples), step
    signals as their change points, per-bucket ranges, windows and single
    cycles. The figures' memory is that of one part and what they draw,
    whatever the log's length."""

    def __init__(self, table: Any, max_points: int = _MAX_POINTS):
        self.table = table
        self.n = len(table)
        self.k = _bucket(self.n, max_points)
        self.step = self.k * max(1, _CHUNK_ROWS // self.k)

    def parts(self) -> Iterator[tuple[int, int]]:
        for a in range(0, self.n, self.step):
            yield a, min(self.n, a + self.step)

    def column(self, a: int, b: int) -> _Part:
        return _Part(self.table, a, b)

    def _y(self, fn: str | Callable[[Column], np.ndarray], c: Column) -> np.ndarray:
        return c(fn) if isinstance(fn, str) else np.asarray(fn(c), dtype=float)

    def line(self, fn: str | Callable[[Column], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The envelope of a column (by name) or of ``fn`` of the columns."""
        tt, yy = [], []
        for a, b in self.parts():
            c = self.column(a, b)
            t_part, y_part = _bucket_envelope(c("t"), self._y(fn, c), self.k)
            tt.append(t_part)
            yy.append(y_part)
        return _joined(tt), _joined(yy)

    def steps(self, fn: str | Callable[[Column], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """A step signal's change points and its last sample (:func:`_changes`)."""
        tt, yy = [], []
        prev: float | None = None
        for a, b in self.parts():
            c = self.column(a, b)
            y = self._y(fn, c)
            t_part, y_part = _changes(c("t"), y, prev, last=b == self.n)
            prev = float(y[-1])
            tt.append(t_part)
            yy.append(y_part)
        return _joined(tt), _joined(yy)

    def ranges(self, fn: str | Callable[[Column], np.ndarray], reduce: np.ufunc) -> tuple[np.ndarray, np.ndarray]:
        """``fn`` reduced per bucket by ``reduce`` (np.fmin, np.fmax: NaN
        where a bucket has no number), at the bucket's first and last time;
        the last ``n % k`` samples as they are. The same times for every
        ``fn``: for bands between two reductions."""
        tt, yy = [], []
        for a, b in self.parts():
            c = self.column(a, b)
            t, y = c("t"), self._y(fn, c)
            k = self.k
            m = (len(t) // k) * k if k > 1 else 0
            if m:
                tb = t[:m].reshape(-1, k)
                tt.append(np.column_stack((tb[:, 0], tb[:, -1])).ravel())
                yy.append(np.repeat(reduce.reduce(y[:m].reshape(-1, k), axis=1), 2))
            tt.append(t[m:])
            yy.append(y[m:])
        return _joined(tt), _joined(yy)

    def index(self, x: float, side: str = "left") -> int:
        """np.searchsorted of the (rising) time column for ``x``."""
        for a, b in self.parts():
            t = self.column(a, b)("t")
            i = int(np.searchsorted(t, x, side=side))  # type: ignore[call-overload]
            if i < len(t):
                return a + i
        return self.n

    def at(self, name: str, k: int) -> float:
        return float(self.column(k, k + 1)(name)[0])

    def window(self, name: str, a: int, b: int) -> np.ndarray:
        """Rows a..b-1 of a column; every k-th of them where there are more than _MAX_TRACK."""
        stride = max(1, -(-(b - a) // _MAX_TRACK))
        out = []
        for p in range(a, b, self.step):
            q = min(b, p + self.step)
            out.append(self.column(p, q)(name)[(a - p) % stride :: stride])
        return _joined(out)

    def nanargmin(self, name: str, a: int, b: int) -> int | None:
        """The row of the smallest finite value in rows a..b-1 (the first of equals), None without one."""
        best, where = np.inf, None
        for p in range(a, b, self.step):
            v = self.column(p, min(b, p + self.step))(name)
            if np.isfinite(v).any():
                i = int(np.nanargmin(v))
                if v[i] < best:
                    best, where = float(v[i]), p + i
        return where

    def any_finite(self, name: str) -> bool:
        return any(bool(np.isfinite(self.column(a, b)(name)).any()) for a, b in self.parts())

    def nanmax(self, name: str) -> float:
        """The largest number of a column (NaN without one)."""
        out = np.nan
        for a, b in self.parts():
            out = np.fmax(out, np.fmax.reduce(self.column(a, b)(name), initial=-np.inf))
        return float(out) if np.isfinite(out) else float("nan")


def _joined(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.empty(0)


def _changes(t: np.ndarray, y: np.ndarray, prev: float | None = None,
             last: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """A step signal reduced to its change points (and the last sample).
    ``prev``: the value before ``t[0]`` (None: ``t[0]`` is the signal's first
    sample, kept); ``last`` False: a part of the signal that goes on."""
    if len(t) == 0:
        return t, y
    keep = np.empty(len(t), dtype=bool)
    keep[1:] = ~_same(y[1:], y[:-1])
    keep[0] = prev is None or not bool(_same(y[:1], np.array([prev], dtype=float))[0])
    if last:
        keep[-1] = True
    return t[keep], y[keep]


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a == b) | (np.isnan(a) & np.isnan(b))


def _finish(fig, axes, summary: dict, title: str, path: pathlib.Path) -> None:
    """Mark the excitations and ABORTs on every axis, add the grid and the
    title, write the figure and free it."""
    for a in axes:
        _mark_events(a, summary)
        a.grid(True, lw=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _save(fig, path: pathlib.Path) -> None:
    """PNG at 110 dpi, zlib level 1: about 10 % larger than matplotlib's
    default level 6 and 0.1 s faster per figure (a replay draws three)."""
    fig.savefig(path, dpi=110, pil_kwargs={"compress_level": 1})


def _line(ax, data: _Columns, fn, *args, **kw):
    """A column (by name) or ``fn`` of the columns against time, as its envelope."""
    return ax.plot(*data.line(fn), *args, **kw)


def _step(ax, data: _Columns, fn, **kw):
    """A step signal (by name or ``fn`` of the columns) at its change points."""
    return ax.step(*data.steps(fn), where="post", **kw)


def _mark_events(ax, summary: dict) -> None:
    for e in summary.get("excitations", []):
        ax.axvspan(e["t_start"], e["t_end"], color="tab:orange", alpha=0.12, lw=0)
        if e.get("first_abort_t") is not None:
            ax.axvline(e["first_abort_t"], color="tab:red", lw=1.2)
        if e.get("lookup_first_unstable_t") is not None:
            ax.axvline(e["lookup_first_unstable_t"], color="tab:purple", lw=0.9, ls="--")
        if e.get("rear_slip_first_trip_t") is not None:
            ax.axvline(e["rear_slip_first_trip_t"], color="tab:green", lw=0.9, ls=":")


def _legend_handles():
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    return [
        Patch(color="tab:orange", alpha=0.25, label="excitation applied"),
        Line2D([], [], color="tab:red", lw=1.2, label="first ABORT"),
        Line2D([], [], color="tab:purple", lw=0.9, ls="--", label="lookup monitor: first unstable"),
        Line2D([], [], color="tab:green", lw=0.9, ls=":", label="rear-slip monitor: first trip"),
    ]


def _monitors_figure(data: _Columns, summary: dict, path: pathlib.Path, title: str) -> None:
    fig, axes = plt.subplots(7, 1, figsize=(10, 14), sharex=True)
    ax = axes[0]
    _line(ax, data, lambda c: c("vx_mps") * 3.6, label="vx estimate [km/h]")
    ax.set_ylabel("speed [km/h]")
    ax2 = ax.twinx()
    _line(ax2, data, lambda c: c("steering_wheel_angle") * _DEG, color="tab:gray", lw=0.8,
          label="steering wheel [deg]")
    ax2.set_ylabel("steering [deg]")
    ax.legend(loc="upper left", fontsize=7)
    ax2.legend(loc="upper right", fontsize=7)

    ax = axes[1]
    _line(ax, data, "lookup_torque_nm", label="T used by the lookup [Nm]")
    _line(ax, data, "requested_torque", lw=0.8, ls="--", label="requested T [Nm]")
    _line(ax, data, "front_net_torque_nm", lw=0.8, label="front axle net torque est. [Nm]")
    _line(ax, data, "brake_torque_rear_nm", lw=0.8, label="rear brake torque est. [Nm]")
    ax.set_ylabel("torque [Nm]")
    ax.legend(loc="upper left", fontsize=7)

    ax = axes[2]
    _line(ax, data, lambda c: c("beta_rad") * _DEG, label="beta estimate [deg]")
    if data.any_finite("sideslip_angle"):
        _line(ax, data, lambda c: c("sideslip_angle") * _DEG, lw=0.8, ls="--", label="beta measured [deg]")
    ax.set_ylabel("beta [deg]")
    ax2 = ax.twinx()
    _line(ax2, data, lambda c: c("yaw_rate_radps") * _DEG, color="tab:brown", lw=0.8, label="yaw rate [deg/s]")
    ax2.set_ylabel("r [deg/s]")
    ax.legend(loc="upper left", fontsize=7)
    ax2.legend(loc="upper right", fontsize=7)

    ax = axes[3]
    _line(ax, data, lambda c: c("rear_slip_alpha_rad") * _DEG, label="rear slip angle alpha_r [deg]")
    _line(ax, data, lambda c: c("rear_slip_limit_rad") * _DEG, color="k", lw=0.8, ls="--", label="+- limit [deg]")
    _line(ax, data, lambda c: -c("rear_slip_limit_rad") * _DEG, color="k", lw=0.8, ls="--")
    ax.set_ylabel("alpha_r [deg]")
    ax.legend(loc="upper left", fontsize=7)

    ax = axes[4]
    _line(ax, data, lambda c: np.clip(c("lookup_margin"), -1.5, 3.0), label="region margin (lookup) [-]")
    _line(ax, data, lambda c: np.clip(c("rear_slip_margin"), -1.5, 3.0), lw=0.8, label="rear-slip margin [-]")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("margin [-]")
    ax.legend(loc="upper left", fontsize=7)
    ax2 = ax.twinx()
    _step(ax2, data, "lookup_stable", lw=0.8, color="tab:purple", label="lookup stable (1/0)")
    _step(ax2, data, lambda c: 1.0 - c("rear_slip_tripped") - 0.03, lw=0.8, color="tab:green",
          label="rear slip ok (1/0)")
    ax2.set_ylim(-0.2, 1.2)
    ax2.set_yticks([0, 1], ["no", "yes"])
    ax2.legend(loc="upper right", fontsize=7)

    ax = axes[5]
    _line(ax, data, "utilization_front_believed", label="utilization front [-]")
    _line(ax, data, "utilization_rear_believed", label="utilization rear [-]")
    ax.set_ylabel("eta [-]")
    ax.legend(loc="upper left", fontsize=7)

    ax = axes[6]
    _step(ax, data, lambda c: np.array([_COMMAND_LEVEL.get(str(v), np.nan) for v in c.text("command")], dtype=float),
          color="k", label="command")
    ax.set_yticks([0, 1, 2], ["INHIBIT", "ACTIVATE", "ABORT"])
    ax.set_ylim(-0.3, 2.3)
    ax.set_xlabel("time since the log's first frame [s]")
    ax.legend(loc="upper left", fontsize=7)
    for e in summary.get("excitations", []):  # each excitation's first ABORT, named by its reason
        if e.get("first_abort_t") is not None:
            ax.annotate(str(e.get("first_abort_reason") or ""), (e["first_abort_t"], 2.0), xytext=(3, -10),
                        textcoords="offset points", fontsize=7, color="tab:red")
    for a in axes:
        _mark_events(a, summary)
        a.grid(True, lw=0.3)
    fig.legend(handles=_legend_handles(), loc="upper center", ncol=4, fontsize=8, bbox_to_anchor=(0.5, 0.995))
    fig.suptitle(title, y=0.975, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.965))
    _save(fig, path)
    plt.close(fig)


def _comparison_figure(data: _Columns, summary: dict, path: pathlib.Path, title: str) -> None:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for w, lab in (("fl", "FL"), ("fr", "FR"), ("rl", "RL"), ("rr", "RR")):
        _line(a1, data, f"wheel_speed_{w}", lw=0.9, label=f"wheel {lab} [rad/s]")
    a1.set_ylabel("wheel speed [rad/s]")
    a1.legend(loc="upper left", fontsize=7, ncol=4)
    _step(a2, data, "lookup_stable", color="tab:purple", label="lookup monitor stable")
    _step(a2, data, lambda c: 1 - c("rear_slip_tripped") - 0.05, color="tab:green", label="rear-slip monitor ok")
    a2.set_yticks([0, 1], ["unstable", "stable"])
    a2.set_xlabel("time since the log's first frame [s]")
    a2.legend(loc="lower left", fontsize=7)
    _finish(fig, (a1, a2), summary, title, path)


def _worst_index(data: _Columns, a: int, b: int) -> int:
    """The cycle of smallest region margin in a..b (a without one)."""
    k = data.nanargmin("lookup_margin", a, b + 1)
    return a if k is None else k


def _draw_region(ax, lookup: Any, data: _Columns, k: int, color: str, alpha: float) -> str:
    """Shade the region the lookup used at cycle ``k``; returns a note."""
    inputs = tuple(data.at(name, k) for name in ("mu_believed", "vx_mps", "steering_wheel_angle_rad",
                                                 "lookup_torque_nm", "lookup_bias_front"))
    if not all(np.isfinite(inputs)):
        return "no region (inputs unknown)"
    try:
        region, res = lookup.intersected_region(*map(float, inputs))
    except Exception as exc:  # noqa: BLE001 - a figure must not stop the replay
        return f"region unavailable ({exc})"
    what = (f"mu {inputs[0]:.2f}, vx {inputs[1] * 3.6:.0f} km/h, steer {inputs[2] * _DEG:.0f} deg, "
            f"T {inputs[3]:.0f} Nm, b_f {inputs[4]:.2f}")
    if region is None:
        return f"no region: {res.reason} ({what})"
    if not region.mask.any():
        return f"EMPTY region, no stable equilibrium ({what})"
    # the lookup returns the region already reflected for negative steering
    bb, rr = region.grid.mesh()
    m = region.mask.astype(float)
    ax.contourf(bb * _DEG, rr * _DEG, m, levels=[0.5, 1.5], colors=[color], alpha=alpha)
    ax.contour(bb * _DEG, rr * _DEG, m, levels=[0.5], colors=[color], linewidths=0.8)
    return f"region shaded ({what})"


def _plane_figure(data: _Columns, summary: dict, path: pathlib.Path, title: str, lookup: Any) -> None:
    exc = summary.get("excitations", [])[:4]
    windows = []
    for e in exc:
        a = data.index(e["t_start"])
        b = max(a, data.index(e["t_end"], side="right") - 1)
        windows.append((e, a, b))
    if not windows:  # no excitation: the whole log, worst moment overall
        windows.append((None, 0, data.n - 1))
    fig, axes = plt.subplots(1, len(windows), figsize=(6.5 * len(windows), 6), squeeze=False)
    for ax, (e, a, b) in zip(axes[0], windows):
        k = _worst_index(data, a, b)
        lo = data.index(data.at("t", a) - 1.0)
        hi = min(data.n, data.index(data.at("t", b) + 1.0))
        notes = []
        if lookup is None:
            notes.append("no region table given")
        else:
            moments = [(k, "tab:blue", 0.25, "worst moment")]
            if e is not None and a != k:
                moments.insert(0, (a, "tab:green", 0.12, "excitation start"))
            for idx, color, alpha, label in moments:
                notes.append(f"{label} t={data.at('t', idx):.2f} s: " + _draw_region(ax, lookup, data, idx, color, alpha))
        fb, fr = data.window("beta_rad", lo, hi) * _DEG, data.window("yaw_rate_radps", lo, hi) * _DEG
        ax.plot(fb, fr, color="0.6", lw=0.8, label="track (+-1 s)")
        ax.plot(data.window("beta_rad", a, b + 1) * _DEG, data.window("yaw_rate_radps", a, b + 1) * _DEG,
                color="tab:orange", lw=1.4, label="during excitation" if e else "track")
        ax.plot(data.at("beta_rad", k) * _DEG, data.at("yaw_rate_radps", k) * _DEG, "kx", ms=8,
                label="worst moment (smallest margin)")
        if e and e.get("first_abort_t") is not None:
            j = data.index(e["first_abort_t"])
            if j < data.n:
                ax.plot(data.at("beta_rad", j) * _DEG, data.at("yaw_rate_radps", j) * _DEG, "o", color="tab:red", ms=6,
                        label="first ABORT")
        if np.isfinite(fb).any() and np.isfinite(fr).any():
            span_b = max(2.0, 1.5 * np.nanmax(np.abs(fb)))
            span_r = max(5.0, 1.5 * np.nanmax(np.abs(fr)))
            ax.set_xlim(-span_b, span_b)
            ax.set_ylim(-span_r, span_r)
        ax.set_xlabel("side-slip beta [deg]")
        ax.set_ylabel("yaw rate r [deg/s]")
        head = f"excitation {e['t_start']:.2f}-{e['t_end']:.2f} s" if e else "whole log"
        ax.set_title("\n".join([head, *(textwrap.fill(n, 80) for n in notes)]), fontsize=7)
        ax.grid(True, lw=0.3)
        ax.legend(loc="best", fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _friction_figure(data: _Columns, summary: dict, path: pathlib.Path, title: str,
                     utilization_limit: float | None) -> None:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    _line(a1, data, "mu", color="k", lw=1.0, ls="--", label="friction estimate on the bus (or default) [-]")
    _line(a1, data, "mu_believed", color="tab:red", lw=3.0, alpha=0.45, label="friction judged with [-]")
    _line(a1, data, "mu_tires", color="tab:blue", lw=1.4, label="friction the tires show [-]")

    def band(sign: float) -> Callable[[Column], np.ndarray]:
        def edge(c: Column) -> np.ndarray:
            mu_t, sig = c("mu_tires"), c("mu_tires_sigma")
            return np.where(np.isfinite(mu_t) & np.isfinite(sig), mu_t + sign * sig, np.nan)
        return edge

    tb, lower = data.ranges(band(-1.0), np.fmin)
    _, upper = data.ranges(band(1.0), np.fmax)
    if np.isfinite(lower).any():
        a1.fill_between(tb, lower, upper, color="tab:blue", alpha=0.2, lw=0, label="+- one sigma")
    _line(a1, data, "mu_lower_bound", color="tab:green", lw=0.9, label="lower bound from the forces [-]")
    tm, mismatch = data.ranges(lambda c: (c("friction_mismatch") > 0.5).astype(float), np.fmax)
    if (mismatch > 0.5).any():
        a1.fill_between(tm, 0, 1, where=mismatch > 0.5, transform=a1.get_xaxis_transform(), color="tab:red",
                        alpha=0.08, lw=0, label="tires show less than the bus")
    a1.set_ylabel("mu [-]")
    mu_max = data.nanmax("mu")
    a1.set_ylim(0.0, max(1.2, mu_max + 0.1) if np.isfinite(mu_max) else 1.6)
    a1.legend(loc="upper left", fontsize=7)
    _line(a2, data, "utilization_front_believed", label="utilization front [-]")
    _line(a2, data, "utilization_rear_believed", label="utilization rear [-]")
    if utilization_limit is not None:
        a2.axhline(utilization_limit, color="k", lw=0.8, ls="--", label="rear limit")
    a2.set_ylabel("sqrt(Fx^2 + Fy^2) / (mu Fz) [-]")
    a2.set_ylim(0.0, 1.6)
    a2.set_xlabel("time since the log's first frame [s]")
    a2.legend(loc="upper left", fontsize=7)
    exc = summary.get("excitations", [])
    if exc:
        a2.set_xlim(max(data.at("t", 0), exc[0]["t_start"] - 1.0), min(data.at("t", data.n - 1), exc[-1]["t_end"] + 1.0))
    _finish(fig, (a1, a2), summary, title, path)


def plot_replay(table, summary: dict, out_dir: pathlib.Path, lookup: Any = None,
                utilization_limit: float | None = None) -> list[pathlib.Path]:
    """Write the four figures of the module doc into ``out_dir``; returns
    their paths. ``lookup``: the RegionLookup used (for the region drawn in
    the beta-r plane); ``utilization_limit``: the utilization monitor's."""
    name = pathlib.Path(summary.get("log", "log")).name
    out = [out_dir / "monitors.png", out_dir / "beta_r_plane.png", out_dir / "monitor_comparison.png",
           out_dir / "friction.png"]
    data = _Columns(table)
    _monitors_figure(data, summary, out[0], f"{name}: monitoring variables")
    _plane_figure(data, summary, out[1], f"{name}: states in the beta-r plane", lookup)
    _comparison_figure(data, summary, out[2], f"{name}: both monitors against the wheel speeds")
    _friction_figure(data, summary, out[3], f"{name}: friction on the bus and from the tires, utilization",
                     utilization_limit)
    return out
