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


def _envelope(t: np.ndarray, y: np.ndarray, max_points: int = _MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to the min and max of each of ``max_points / 2`` buckets
    in time order, so a 10-minute replay draws fast and no spike is lost."""
    n = len(t)
    if n <= max_points:
        return t, y
    k = int(np.ceil(2 * n / max_points))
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


def _changes(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A step signal reduced to its change points (and the last sample)."""
    if len(t) < 2:
        return t, y
    keep = np.ones(len(t), dtype=bool)
    same = (y[1:] == y[:-1]) | (np.isnan(y[1:]) & np.isnan(y[:-1]))
    keep[1:] = ~same
    keep[-1] = True
    return t[keep], y[keep]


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


def _line(ax, t, y, *args, **kw):
    tt, yy = _envelope(t, np.asarray(y, dtype=float))
    return ax.plot(tt, yy, *args, **kw)


def _step(ax, t, y, **kw):
    tt, yy = _changes(t, np.asarray(y, dtype=float))
    return ax.step(tt, yy, where="post", **kw)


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


def _monitors_figure(table, summary: dict, path: pathlib.Path, title: str) -> None:
    t = table.numeric("t")
    num = table.numeric
    fig, axes = plt.subplots(7, 1, figsize=(10, 14), sharex=True)
    ax = axes[0]
    _line(ax, t, num("vx_mps") * 3.6, label="vx estimate [km/h]")
    ax.set_ylabel("speed [km/h]")
    ax2 = ax.twinx()
    _line(ax2, t, num("steering_wheel_angle") * _DEG, color="tab:gray", lw=0.8, label="steering wheel [deg]")
    ax2.set_ylabel("steering [deg]")
    ax.legend(loc="upper left", fontsize=7)
    ax2.legend(loc="upper right", fontsize=7)

    ax = axes[1]
    _line(ax, t, num("lookup_torque_nm"), label="T used by the lookup [Nm]")
    _line(ax, t, num("requested_torque"), lw=0.8, ls="--", label="requested T [Nm]")
    _line(ax, t, num("front_net_torque_nm"), lw=0.8, label="front axle net torque est. [Nm]")
    _line(ax, t, num("brake_torque_rear_nm"), lw=0.8, label="rear brake torque est. [Nm]")
    ax.set_ylabel("torque [Nm]")
    ax.legend(loc="upper left", fontsize=7)

    ax = axes[2]
    _line(ax, t, num("beta_rad") * _DEG, label="beta estimate [deg]")
    if np.isfinite(num("sideslip_angle")).any():
        _line(ax, t, num("sideslip_angle") * _DEG, lw=0.8, ls="--", label="beta measured [deg]")
    ax.set_ylabel("beta [deg]")
    ax2 = ax.twinx()
    _line(ax2, t, num("yaw_rate_radps") * _DEG, color="tab:brown", lw=0.8, label="yaw rate [deg/s]")
    ax2.set_ylabel("r [deg/s]")
    ax.legend(loc="upper left", fontsize=7)
    ax2.legend(loc="upper right", fontsize=7)

    ax = axes[3]
    _line(ax, t, num("rear_slip_alpha_rad") * _DEG, label="rear slip angle alpha_r [deg]")
    lim = num("rear_slip_limit_rad") * _DEG
    _line(ax, t, lim, color="k", lw=0.8, ls="--", label="+- limit [deg]")
    _line(ax, t, -lim, color="k", lw=0.8, ls="--")
    ax.set_ylabel("alpha_r [deg]")
    ax.legend(loc="upper left", fontsize=7)

    ax = axes[4]
    _line(ax, t, np.clip(num("lookup_margin"), -1.5, 3.0), label="region margin (lookup) [-]")
    _line(ax, t, np.clip(num("rear_slip_margin"), -1.5, 3.0), lw=0.8, label="rear-slip margin [-]")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("margin [-]")
    ax.legend(loc="upper left", fontsize=7)
    ax2 = ax.twinx()
    _step(ax2, t, num("lookup_stable"), lw=0.8, color="tab:purple", label="lookup stable (1/0)")
    _step(ax2, t, 1.0 - num("rear_slip_tripped") - 0.03, lw=0.8, color="tab:green", label="rear slip ok (1/0)")
    ax2.set_ylim(-0.2, 1.2)
    ax2.set_yticks([0, 1], ["no", "yes"])
    ax2.legend(loc="upper right", fontsize=7)

    ax = axes[5]
    _line(ax, t, num("utilization_front_believed"), label="utilization front [-]")
    _line(ax, t, num("utilization_rear_believed"), label="utilization rear [-]")
    ax.set_ylabel("eta [-]")
    ax.legend(loc="upper left", fontsize=7)

    ax = axes[6]
    cmd = np.array([_COMMAND_LEVEL.get(str(c), np.nan) for c in table.column("command")], dtype=float)
    _step(ax, t, cmd, color="k", label="command")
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


def _comparison_figure(table, summary: dict, path: pathlib.Path, title: str) -> None:
    t = table.numeric("t")
    num = table.numeric
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for w, lab in (("fl", "FL"), ("fr", "FR"), ("rl", "RL"), ("rr", "RR")):
        _line(a1, t, num(f"wheel_speed_{w}"), lw=0.9, label=f"wheel {lab} [rad/s]")
    a1.set_ylabel("wheel speed [rad/s]")
    a1.legend(loc="upper left", fontsize=7, ncol=4)
    _step(a2, t, num("lookup_stable"), color="tab:purple", label="lookup monitor stable")
    _step(a2, t, 1 - num("rear_slip_tripped") - 0.05, color="tab:green", label="rear-slip monitor ok")
    a2.set_yticks([0, 1], ["unstable", "stable"])
    a2.set_xlabel("time since the log's first frame [s]")
    a2.legend(loc="lower left", fontsize=7)
    _finish(fig, (a1, a2), summary, title, path)


def _worst_index(table, a: int, b: int) -> int:
    m = table.numeric("lookup_margin")[a : b + 1]
    if not np.isfinite(m).any():
        return a
    return a + int(np.nanargmin(m))


def _draw_region(ax, lookup: Any, num, k: int, color: str, alpha: float) -> str:
    """Shade the region the lookup used at cycle ``k``; returns a note."""
    inputs = (num("mu_believed")[k], num("vx_mps")[k], num("steering_wheel_angle_rad")[k],
              num("lookup_torque_nm")[k], num("lookup_bias_front")[k])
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


def _plane_figure(table, summary: dict, path: pathlib.Path, title: str, lookup: Any) -> None:
    t = table.numeric("t")
    num = table.numeric
    beta = num("beta_rad") * _DEG
    r = num("yaw_rate_radps") * _DEG
    exc = summary.get("excitations", [])[:4]
    windows = []
    for e in exc:
        a = int(np.searchsorted(t, e["t_start"]))
        b = max(a, int(np.searchsorted(t, e["t_end"], side="right")) - 1)
        windows.append((e, a, b))
    if not windows:  # no excitation: the whole log, worst moment overall
        windows.append((None, 0, len(t) - 1))
    fig, axes = plt.subplots(1, len(windows), figsize=(6.5 * len(windows), 6), squeeze=False)
    for ax, (e, a, b) in zip(axes[0], windows):
        k = _worst_index(table, a, b)
        lo = int(np.searchsorted(t, t[a] - 1.0))
        hi = min(len(t), int(np.searchsorted(t, t[b] + 1.0)))
        notes = []
        if lookup is None:
            notes.append("no region table given")
        else:
            moments = [(k, "tab:blue", 0.25, "worst moment")]
            if e is not None and a != k:
                moments.insert(0, (a, "tab:green", 0.12, "excitation start"))
            for idx, color, alpha, label in moments:
                notes.append(f"{label} t={t[idx]:.2f} s: " + _draw_region(ax, lookup, num, idx, color, alpha))
        ax.plot(beta[lo:hi], r[lo:hi], color="0.6", lw=0.8, label="track (+-1 s)")
        ax.plot(beta[a : b + 1], r[a : b + 1], color="tab:orange", lw=1.4, label="during excitation" if e else "track")
        ax.plot(beta[k], r[k], "kx", ms=8, label="worst moment (smallest margin)")
        if e and e.get("first_abort_t") is not None:
            j = int(np.searchsorted(t, e["first_abort_t"]))
            if j < len(t):
                ax.plot(beta[j], r[j], "o", color="tab:red", ms=6, label="first ABORT")
        fb, fr = beta[lo:hi], r[lo:hi]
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


def _friction_figure(table, summary: dict, path: pathlib.Path, title: str, utilization_limit: float | None) -> None:
    t = table.numeric("t")
    num = table.numeric
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    mu_t, sig = num("mu_tires"), num("mu_tires_sigma")
    _line(a1, t, num("mu"), color="k", lw=1.0, ls="--", label="friction estimate on the bus (or default) [-]")
    _line(a1, t, num("mu_believed"), color="tab:red", lw=3.0, alpha=0.45, label="friction judged with [-]")
    _line(a1, t, mu_t, color="tab:blue", lw=1.4, label="friction the tires show [-]")
    band = np.isfinite(mu_t) & np.isfinite(sig)
    if band.any():
        a1.fill_between(t, np.where(band, mu_t - sig, np.nan), np.where(band, mu_t + sig, np.nan),
                        color="tab:blue", alpha=0.2, lw=0, label="+- one sigma")
    _line(a1, t, num("mu_lower_bound"), color="tab:green", lw=0.9, label="lower bound from the forces [-]")
    mm = num("friction_mismatch")
    if np.nansum(mm) > 0:
        a1.fill_between(t, 0, 1, where=mm > 0.5, transform=a1.get_xaxis_transform(), color="tab:red", alpha=0.08,
                        lw=0, label="tires show less than the bus")
    a1.set_ylabel("mu [-]")
    a1.set_ylim(0.0, max(1.2, float(np.nanmax(num("mu"))) + 0.1) if np.isfinite(num("mu")).any() else 1.6)
    a1.legend(loc="upper left", fontsize=7)
    _line(a2, t, num("utilization_front_believed"), label="utilization front [-]")
    _line(a2, t, num("utilization_rear_believed"), label="utilization rear [-]")
    if utilization_limit is not None:
        a2.axhline(utilization_limit, color="k", lw=0.8, ls="--", label="rear limit")
    a2.set_ylabel("sqrt(Fx^2 + Fy^2) / (mu Fz) [-]")
    a2.set_ylim(0.0, 1.6)
    a2.set_xlabel("time since the log's first frame [s]")
    a2.legend(loc="upper left", fontsize=7)
    exc = summary.get("excitations", [])
    if exc:
        a2.set_xlim(max(float(t[0]), exc[0]["t_start"] - 1.0), min(float(t[-1]), exc[-1]["t_end"] + 1.0))
    _finish(fig, (a1, a2), summary, title, path)


def plot_replay(table, summary: dict, out_dir: pathlib.Path, lookup: Any = None,
                utilization_limit: float | None = None) -> list[pathlib.Path]:
    """Write the four figures of the module doc into ``out_dir``; returns
    their paths. ``lookup``: the RegionLookup used (for the region drawn in
    the beta-r plane); ``utilization_limit``: the utilization monitor's."""
    name = pathlib.Path(summary.get("log", "log")).name
    out = [out_dir / "monitors.png", out_dir / "beta_r_plane.png", out_dir / "monitor_comparison.png",
           out_dir / "friction.png"]
    _monitors_figure(table, summary, out[0], f"{name}: monitoring variables")
    _plane_figure(table, summary, out[1], f"{name}: states in the beta-r plane", lookup)
    _comparison_figure(table, summary, out[2], f"{name}: both monitors against the wheel speeds")
    _friction_figure(table, summary, out[3], f"{name}: friction on the bus and from the tires, utilization",
                     utilization_limit)
    return out
