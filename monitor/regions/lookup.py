"""Run-time region lookup (design 03-stability-regions.md 3.4, 04-monitor.md 4.2).

For the measured inputs (mu, vx, delta_sw, T, b_f) each input is bracketed by
its lower and upper grid values (one value when it sits on a grid value); the
region used is the intersection of the stored regions at all 2^k bounding
grid points, which is conservative without assuming that the region changes
monotonically between grid values. Membership and margin of (beta, r) follow
:mod:`monitor.regions.region` (all nodes of the state cell in every corner
region). The node distances of every stored region are stored in the table
file (or computed when the lookup is built, for a version 1 table), so one query is a handful of bisections and one min over at
most 2^5 * 4 stored int16 values (a few microseconds).

Negative steering uses the point-reflection symmetry: the region for
(-delta_sw) at (beta, r) is the region for (+delta_sw) at (-beta, -r).

Inputs outside the grid, and every clamp (decided by the physics; the tests
check the monotonicity each clamp relies on):

* mu below the lowest grid value: no region -> not stable.
* mu above the highest grid value: clamped to the highest value. More road
  friction leaves every tire more force reserve for the same excitation, so
  the region at the top grid value is the conservative one (tests check that
  regions grow with mu).
* vx below the lowest or above the highest grid speed: no region -> not stable
  (the activation window, 20..120 km/h by default, lies inside the grid).
* |delta_sw| above the largest grid angle: no region -> not stable.
* T above the largest grid torque: no region. T below 0 is not a magnitude:
  'invalid input'.
* b_f outside the grid range: no region, except at T = 0 exactly, where the
  bias has no physical effect (both axle torques are zero) and it is clamped
  into the grid range.
* (beta, r) outside the initial-state grid: not stable ('outside state grid').
* any NaN or infinite input: not stable ('invalid input').
* a corner without a stable equilibrium has an empty region, so the
  intersection is empty ('empty region').
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numba
import numpy as np

import monitor.numba_cache  # noqa: F401  (numba's on-disk cache made process-safe before anything compiles)
from monitor.regions.region import FAR_OUTSIDE, SD_SCALE, Region
from monitor.regions.table import INPUT_AXES, STATUS_NO_STABLE_EQUILIBRIUM, RegionTable

#: reasons reported by :meth:`RegionLookup.query`
REASON_INSIDE = "inside"
REASON_OUTSIDE = "outside region"
REASON_OUTSIDE_STATE_GRID = "outside state grid"
REASON_EMPTY = "empty region"
REASON_INVALID = "invalid input"
REASON_NO_REGION = "no region"  # followed by ": <input> below/above the grid"

_REL_SNAP = 1e-9


@dataclass(frozen=True)
class LookupResult:
    """One lookup. inside: the state is in the conservative region; margin:
    signed distance to its boundary [normalized units, beta/beta_scale and
    r/r_scale], >= 0 exactly when inside; cell: (lo, hi) grid indices per
    input axis (mu, vx, steer, T, b_f) of the bounding corners, or None when
    the inputs are outside the grid; reason: one of the REASON_* texts;
    mirrored: negative steering answered through the point reflection;
    clamped: names of inputs that were clamped (module docstring)."""

    inside: bool
    margin: float
    cell: tuple[tuple[int, int], ...] | None
    reason: str
    mirrored: bool = False
    clamped: tuple[str, ...] = ()


@numba.njit(cache=True, nogil=True)
def _cell_query(node_distance, empty, a0, a1, b0, b1, c0, c1, d0, d1, e0, e1, i0, i1, j0, j1):
    """(any node of the 5-D input cell [a0..a1] x ... x [e0..e1] empty, the
    minimum of ``node_distance`` over that cell and the state nodes
    [i0..i1] x [j0..j1]); the minimum is not computed (0) when empty. The
    per-cycle core of :meth:`RegionLookup.query`, without numpy's per-call
    slicing overhead; integer results, identical to the sliced any()/min()."""
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            for c in range(c0, c1 + 1):
                for d in range(d0, d1 + 1):
                    for e in range(e0, e1 + 1):
                        if empty[a, b, c, d, e]:
                            return True, 0
    q = np.int64(node_distance[a0, b0, c0, d0, e0, i0, j0])
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            for c in range(c0, c1 + 1):
                for d in range(d0, d1 + 1):
                    for e in range(e0, e1 + 1):
                        for i in range(i0, i1 + 1):
                            for j in range(j0, j1 + 1):
                                v = np.int64(node_distance[a, b, c, d, e, i, j])
                                if v < q:
                                    q = v
    return False, q


def _bracket(axis: list[float], x: float) -> tuple[int, int] | None:
    """(lo, hi) indices of the grid values around x (lo == hi on a grid
    value, within a relative 1e-9 of the axis span); None outside."""
    tol = _REL_SNAP * (axis[-1] - axis[0])
    i = bisect.bisect_left(axis, x - tol)
    if i < len(axis) and abs(axis[i] - x) <= tol:
        return i, i
    if i == 0 or i == len(axis):
        return None
    return i - 1, i


class RegionLookup:
    """Conservative region lookup over a :class:`RegionTable` (module docstring)."""

    def __init__(self, table: RegionTable):
        self.table = table
        self.grid = table.grid
        self._axes = [table.axes[n].tolist() for n in INPUT_AXES]
        self._node_distance = table.node_distance_fixed()
        self._empty = table.status == STATUS_NO_STABLE_EQUILIBRIUM
        beta = table.grid.beta_rad
        r = table.grid.r_radps
        self._b0, self._hb, self._nb = float(beta[0]), float(beta[1] - beta[0]), beta.size - 1
        self._r0, self._hr, self._nr = float(r[0]), float(r[1] - r[0]), r.size - 1
        if self._node_distance.ndim != 7 or self._empty.ndim != 5:
            raise ValueError("region table: expected 5 input axes and a 2-D state grid")
        _cell_query(self._node_distance, self._empty, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)  # compile now

    # ---------------------------------------------------------------- inputs
    def bracket_inputs(
        self, mu: float, vx_mps: float, steer_wheel_rad: float, torque_nm: float, bias_front: float
    ) -> tuple[tuple[tuple[int, int], ...] | None, str, bool, tuple[str, ...]]:
        """(cell, reason, mirrored, clamped) for a set of inputs; cell is None
        when there is no region (reason says why)."""
        isf = math.isfinite
        if not (isf(mu) and isf(vx_mps) and isf(steer_wheel_rad) and isf(torque_nm) and isf(bias_front)):
            return None, REASON_INVALID, False, ()
        mirrored = steer_wheel_rad < 0
        steer = -steer_wheel_rad if mirrored else steer_wheel_rad
        a_mu, a_v, a_s, a_t, a_b = self._axes
        clamped: list[str] = []
        if torque_nm < 0:
            return None, REASON_INVALID, mirrored, ()
        if mu > a_mu[-1]:
            mu = a_mu[-1]
            clamped.append("mu")
        if torque_nm == 0.0 and a_t[0] == 0.0 and not a_b[0] <= bias_front <= a_b[-1]:
            bias_front = min(max(bias_front, a_b[0]), a_b[-1])
            clamped.append("bias_front")
        cell = []
        for name, axis, x in zip(INPUT_AXES, (a_mu, a_v, a_s, a_t, a_b), (mu, vx_mps, steer, torque_nm, bias_front)):
            b = _bracket(axis, x)
            if b is None:
                side = "below" if x < axis[0] else "above"
                return None, f"{REASON_NO_REGION}: {name} {side} the grid", mirrored, tuple(clamped)
            cell.append(b)
        return tuple(cell), "", mirrored, tuple(clamped)

    # ----------------------------------------------------------------- query
    def query(
        self,
        mu: float,
        vx_mps: float,
        steer_wheel_rad: float,
        torque_nm: float,
        bias_front: float,
        beta_rad: float,
        r_radps: float,
    ) -> LookupResult:
        """Is the state (beta [rad], r [rad/s]) inside the conservative region
        for road friction mu [-], speed vx [m/s], steering-wheel angle [rad],
        excitation torque T [Nm] and front bias b_f [-]? (module docstring)"""
        cell, reason, mirrored, clamped = self.bracket_inputs(mu, vx_mps, steer_wheel_rad, torque_nm, bias_front)
        if cell is None:
            return LookupResult(False, -FAR_OUTSIDE, None, reason, mirrored, clamped)
        if not (math.isfinite(beta_rad) and math.isfinite(r_radps)):
            return LookupResult(False, -FAR_OUTSIDE, cell, REASON_INVALID, mirrored, clamped)
        if mirrored:
            beta_rad, r_radps = -beta_rad, -r_radps
        ib = self._state_bounds(beta_rad, self._b0, self._hb, self._nb)
        ir = self._state_bounds(r_radps, self._r0, self._hr, self._nr)
        if ib is None or ir is None:
            return LookupResult(False, -FAR_OUTSIDE, cell, REASON_OUTSIDE_STATE_GRID, mirrored, clamped)
        (a0, a1), (b0, b1), (c0, c1), (d0, d1), (e0, e1) = cell
        empty, q = _cell_query(self._node_distance, self._empty, a0, a1, b0, b1, c0, c1, d0, d1, e0, e1,
                               ib[0], ib[1], ir[0], ir[1])
        if empty:
            return LookupResult(False, -FAR_OUTSIDE, cell, REASON_EMPTY, mirrored, clamped)
        margin = q / SD_SCALE
        inside = q >= 0
        return LookupResult(inside, margin, cell, REASON_INSIDE if inside else REASON_OUTSIDE, mirrored, clamped)

    @staticmethod
    def _state_bounds(x: float, x0: float, h: float, n: int) -> tuple[int, int] | None:
        u = (x - x0) / h
        k = round(u)
        if abs(u - k) < 1e-7:
            return (k, k) if 0 <= k <= n else None
        if u < 0 or u > n:
            return None
        lo = math.floor(u)
        return lo, lo + 1

    # ------------------------------------------------------------ for plots
    def intersected_region(
        self, mu: float, vx_mps: float, steer_wheel_rad: float, torque_nm: float, bias_front: float
    ) -> tuple[Region | None, LookupResult]:
        """The conservative region used for these inputs, in the query's own
        (beta, r) frame (already reflected for negative steering), and a
        LookupResult describing the cell (its inside/margin fields refer to the
        origin of the state plane). None when there is no region."""
        res = self.query(mu, vx_mps, steer_wheel_rad, torque_nm, bias_front, 0.0, 0.0)
        if res.cell is None:
            return None, res
        sl = tuple(slice(lo, hi + 1) for lo, hi in res.cell)
        nb, nr = self.grid.shape
        masks = self.table.masks[sl].reshape(-1, nb, nr)
        mask = masks.all(axis=0)
        sd = self._node_distance[sl].reshape(-1, nb, nr).min(axis=0).astype(np.float32) / SD_SCALE
        if res.mirrored:
            mask = mask[::-1, ::-1]
            sd = sd[::-1, ::-1]
        region = Region(self.grid, mask)
        region._sd.append(np.ascontiguousarray(sd))
        return region, res
