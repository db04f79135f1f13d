"""Run-time region lookup.

The measured inputs (mu, vx, delta_sw, T, b_f) are first put into the
table's coordinates (:mod:`monitor.regions.axes`): unchanged for a table on
excitation axes; (mu, vx, u_y, u_r, u_f) for one on utilization axes, with
the lateral, rear and front utilization of the measured steering, torque and
bias at the measured (clamped) mu. Each coordinate is bracketed by its lower and upper
grid values (one value when it sits on a grid value); the region used is the
intersection of the stored regions at all 2^k bounding grid points. Between
grid points that intersection is the working assumption (a state stable at
every corner of the cell is stable inside it); the table-accuracy benchmark
(tests/bench/bench_table_accuracy.py) checks it against fresh simulations at
exact off-grid inputs. Membership and margin of (beta, r) follow
:mod:`monitor.regions.region` (all nodes of the state cell in every corner
region). The node distances of every stored region are stored in the table
file (or computed when the lookup is built, for a version 1 table), so one
query is a handful of bisections and one min over at most 2^5 * 4 stored
int16 values (a few microseconds).

On utilization axes the corners of a cell are the query's steering and
each axle's excitation force as the same shares of each corner's friction: a
lower-mu corner is a proportionally milder manoeuvre, a corner of the front
axis the same rear braking with a little more or less front drive, so
neighbouring grid values compare like with like and a cell is rarely cut by
the boundary where the stable equilibrium ceases to exist (on excitation
axes the same torque at the lower mu often has none, and a front bias corner
of 0.7 puts a spinning front axle into the cell of a query at 0.55: the
whole cell is lost).

With a state scaling (the default table: ``mu_speed``) the state is
compared in the stored grid's coordinates (beta / k_beta, r / k_r) of the
query's (clamped) mu and its speed (monitor.regions.table.state_scale) at
every corner: the model's phase portrait is self-similar in mu, and with r
scaled by mu g / vx the steady state of a lateral utilization sits at the
same stored yaw rate at every speed (monitor.regions.config.RegionGrid), so
the corners at neighbouring mu, speed and steering values hold nearly the
same region in these coordinates and the intersection over the cell costs
little; on low friction and at any speed the grid is as fine, relative to
the region, as anywhere else. The margin is then in the stored grid's
normalized units too (one state cell, 1 deg of beta at mu = 1, is 0.2 deg
at mu = 0.2).

Negative steering uses the point-reflection symmetry: the region for
(-delta_sw) at (beta, r) is the region for (+delta_sw) at (-beta, -r).

Inputs outside the grid, and every clamp (decided by the physics; the tests
check the monotonicity each clamp relies on):

* mu below the lowest grid value: no region -> not stable.
* mu above the highest grid value: clamped to the highest value, and on
  utilization axes the utilizations are computed with the clamped mu (the
  same torque and steering on less friction). More road friction leaves every
  tire more force reserve for the same excitation and steering, so the region
  at the top grid value is the conservative one (tests check that regions
  grow with mu).
* vx below the lowest or above the highest grid speed: no region -> not stable
  (the activation window, 18..120 km/h by default, lies inside the grid).
* |delta_sw| above the largest grid angle, or u_y above the largest lateral
  utilization: no region -> not stable.
* T above the largest grid torque, or u_r above the largest rear utilization:
  no region. T below 0 is not a magnitude: 'invalid input'.
* u_f (utilization axes) above the grid: no region (beyond 1 the front
  wheels spin).
* b_f outside the grid range (excitation axes): no region, except within
  BIAS_SNAP (0.01) of its ends, where it is taken at the end (the bias's resolution on the bus and
  its estimate's noise), and at T = 0 exactly, where the bias has no physical
  effect (both axle torques are zero) and it is clamped into the grid range.
* (beta, r) outside the initial-state grid: not stable ('outside state grid').
* any NaN or infinite input: not stable ('invalid input').
* a corner without a stable equilibrium has an empty region, so the
  intersection is empty ('empty region').
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

import monitor.numba_cache  # noqa: F401  (numba's on-disk cache made process-safe before anything compiles)
from monitor.regions.axes import front_utilization, lateral_utilization, normalization_array, rear_utilization
from monitor.regions.region import FAR_OUTSIDE, SD_SCALE, Region
from monitor.regions.table import STATE_SCALINGS, STATUS_NO_STABLE_EQUILIBRIUM, RegionTable, state_scale

#: reasons reported by :meth:`RegionLookup.query`
REASON_INSIDE = "inside"
REASON_OUTSIDE = "outside region"
REASON_OUTSIDE_STATE_GRID = "outside state grid"
REASON_EMPTY = "empty region"
REASON_INVALID = "invalid input"
REASON_NO_REGION = "no region"  # followed by ": <input> below/above the grid"

_REL_SNAP = 1e-9
#: a front bias this close outside the grid's range is taken at its edge [-]: the resolution
#: of the bias on the bus (0.005) and the noise of its estimate from the axle torques; at the
#: same rear utilization the front torque changes by under 3 %
BIAS_SNAP = 0.01


class LookupResult(NamedTuple):
    """One lookup. inside: the state is in the conservative region; margin:
    signed distance to its boundary [normalized units, beta/beta_scale and
    r/r_scale], >= 0 exactly when inside; cell: (lo, hi) grid indices per
    input axis (mu, vx, steer, T, b_f) of the bounding corners, or None when
    the inputs are outside the grid; reason: one of the REASON_* texts;
    mirrored: negative steering answered through the point reflection;
    clamped: names of inputs that were clamped (module docstring);
    input_side: not inside because of the inputs, not the state (no region
    for them, or an empty region at a corner of their cell)."""

    inside: bool
    margin: float
    cell: tuple[tuple[int, int], ...] | None
    reason: str
    mirrored: bool = False
    clamped: tuple[str, ...] = ()
    input_side: bool = False


#: what :func:`_query_kernel` found (its first result)
_Q_REGION, _Q_INVALID, _Q_NO_REGION, _Q_STATE_INVALID, _Q_OUTSIDE_STATE, _Q_EMPTY = range(6)
#: its flags: reflected, mu clamped, bias clamped; for _Q_NO_REGION the axis
#: index (bits 4-6) and whether the input was above the grid (bit 7)
_F_MIRRORED, _F_MU_CLAMPED, _F_BIAS_CLAMPED, _F_ABOVE = 1, 2, 4, 128
_AXIS_SHIFT = 4
#: the names of the clamped inputs by flags & (_F_MU_CLAMPED | _F_BIAS_CLAMPED)
_CLAMPED = ((), (), ("mu",), ("mu",), ("bias_front",), ("bias_front",), ("mu", "bias_front"))
_REASON_TEXT = {_Q_INVALID: REASON_INVALID, _Q_STATE_INVALID: REASON_INVALID,
                _Q_OUTSIDE_STATE: REASON_OUTSIDE_STATE_GRID, _Q_EMPTY: REASON_EMPTY}


@numba.njit(cache=True, nogil=True)
def _bracket(axis, n, x, cell, k):  # pragma: no cover - compiled
    """Write (lo, hi), the indices of axis[:n]'s values around x, to
    cell[2k], cell[2k+1] (lo == hi on a grid value, within a relative 1e-9
    of the axis span); False when x is outside the axis."""
    tol = _REL_SNAP * (axis[n - 1] - axis[0])
    xt = x - tol
    lo, hi = 0, n  # bisect_left: first index whose value is >= x - tol
    while lo < hi:
        mid = (lo + hi) // 2
        if axis[mid] < xt:
            lo = mid + 1
        else:
            hi = mid
    i = lo
    if i < n and abs(axis[i] - x) <= tol:
        cell[2 * k] = i
        cell[2 * k + 1] = i
        return True
    if i == 0 or i == n:
        return False
    cell[2 * k] = i - 1
    cell[2 * k + 1] = i
    return True


@numba.njit(cache=True, nogil=True)
def _state_bounds(x, x0, h, n, cell, k):  # pragma: no cover - compiled
    """Node indices (lo, hi) of the state-grid cell around x into cell[2k],
    cell[2k+1] (lo == hi within 1e-7 of a node); False outside the grid."""
    u = (x - x0) / h
    j = np.floor(u + 0.5)
    if abs(u - j) < 1e-7:
        if 0 <= j <= n:
            cell[2 * k] = int(j)
            cell[2 * k + 1] = int(j)
            return True
        return False
    if u < 0 or u > n:
        return False
    lo = int(np.floor(u))
    cell[2 * k] = lo
    cell[2 * k + 1] = lo + 1
    return True


@numba.njit(cache=True, nogil=True)
def _answer(what, q, flags, cell):  # pragma: no cover - compiled
    """The kernel's result tuple: what, q, flags and the input cell's (lo, hi) per axis."""
    return (what, q, flags, cell[0], cell[1], cell[2], cell[3], cell[4], cell[5], cell[6], cell[7], cell[8],
            cell[9])


@numba.njit(cache=True, nogil=True)
def _query_kernel(axes, lengths, rows, fields, empty, sgrid, utilization, scaling, norm, mu, vx, steer, torque,
                  bias, beta, r):  # pragma: no cover - compiled
    """One query (:meth:`RegionLookup.query`): (what, q, flags, lo_0, hi_0, ..., lo_4, hi_4) with
    ``what`` one of _Q_*, q the minimum node distance over the cell (int16
    units, valid for _Q_REGION), flags _F_* and the input cell's grid indices
    per axis (valid from _Q_STATE_INVALID on; zeros before)."""
    cell = np.zeros(14, dtype=np.int64)  # (lo, hi) per input axis, then the state cell
    if not (np.isfinite(mu) and np.isfinite(vx) and np.isfinite(steer) and np.isfinite(torque)
            and np.isfinite(bias)):
        return _answer(_Q_INVALID, 0, 0, cell)
    flags = 0
    mirrored = steer < 0
    if mirrored:
        flags |= _F_MIRRORED
        steer = -steer
    if torque < 0:
        return _answer(_Q_INVALID, 0, flags, cell)
    n_mu = lengths[0]
    if mu > axes[0, n_mu - 1]:
        mu = axes[0, n_mu - 1]
        flags |= _F_MU_CLAMPED
    if utilization:  # the table's coordinates (monitor.regions.axes), with the clamped mu
        xs = (mu, vx, lateral_utilization(norm, mu, vx, steer), rear_utilization(norm, mu, torque, bias),
              front_utilization(norm, mu, torque, bias))
    else:
        n_b = lengths[4]
        b_lo, b_hi = axes[4, 0], axes[4, n_b - 1]
        if not (b_lo <= bias <= b_hi) and ((torque == 0.0 and axes[3, 0] == 0.0)
                                           or b_lo - BIAS_SNAP <= bias <= b_hi + BIAS_SNAP):
            bias = min(max(bias, b_lo), b_hi)
            flags |= _F_BIAS_CLAMPED
        xs = (mu, vx, steer, torque, bias)
    for k in range(5):
        x = xs[k]
        n = lengths[k]
        if not _bracket(axes[k], n, x, cell, k):
            flags |= k << _AXIS_SHIFT
            if not x < axes[k, 0]:
                flags |= _F_ABOVE
            return _answer(_Q_NO_REGION, 0, flags, cell)
    if not (np.isfinite(beta) and np.isfinite(r)):
        return _answer(_Q_STATE_INVALID, 0, flags, cell)
    if mirrored:
        beta, r = -beta, -r
    kb, kr = state_scale(scaling[0], scaling[1], scaling[2], scaling[3], mu, vx)  # into the stored grid's coordinates
    beta, r = beta / kb, r / kr
    if not (_state_bounds(beta, sgrid[0], sgrid[1], sgrid[2], cell, 5)
            and _state_bounds(r, sgrid[3], sgrid[4], sgrid[5], cell, 6)):
        return _answer(_Q_OUTSIDE_STATE, 0, flags, cell)
    a0, a1, b0, b1, c0, c1, d0, d1, e0, e1 = (cell[0], cell[1], cell[2], cell[3], cell[4], cell[5], cell[6],
                                              cell[7], cell[8], cell[9])
    i0, i1, j0, j1 = cell[10], cell[11], cell[12], cell[13]
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            for c in range(c0, c1 + 1):
                for d in range(d0, d1 + 1):
                    for e in range(e0, e1 + 1):
                        if empty[a, b, c, d, e]:
                            return _answer(_Q_EMPTY, 0, flags, cell)
    q = np.int64(fields[rows[a0, b0, c0, d0, e0], i0, j0])
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            for c in range(c0, c1 + 1):
                for d in range(d0, d1 + 1):
                    for e in range(e0, e1 + 1):
                        k = rows[a, b, c, d, e]  # the condition's field (RegionTable.distance_fields)
                        for i in range(i0, i1 + 1):
                            for j in range(j0, j1 + 1):
                                v = np.int64(fields[k, i, j])
                                if v < q:
                                    q = v
    return _answer(_Q_REGION, q, flags, cell)


class RegionLookup:
    """Conservative region lookup over a :class:`RegionTable` (module docstring)."""

    def __init__(self, table: RegionTable):
        self.table = table
        self.grid = table.grid
        self._rows, self._fields = table.distance_fields()
        self._empty = table.status == STATUS_NO_STABLE_EQUILIBRIUM
        if self._rows.ndim != 5 or self._fields.ndim != 3 or self._empty.ndim != 5:
            raise ValueError("region table: expected 5 input axes and a 2-D state grid")
        self._utilization = table.kind == "utilization"
        mu_exp, speed_exp = STATE_SCALINGS[table.state_scaling]
        self._scaling = (np.int64(mu_exp), np.int64(speed_exp), float(table.state_reference_speed_mps),
                         float(table.state_speed_floor_mps))
        self._norm = normalization_array(table.normalization)
        self._axis_names = table.axis_names
        axes = [np.asarray(table.axes[n], dtype=np.float64) for n in table.axis_names]
        self._lengths = np.array([a.size for a in axes], dtype=np.int64)
        self._axes = np.zeros((len(axes), int(self._lengths.max())), dtype=np.float64)
        for k, a in enumerate(axes):
            self._axes[k, :a.size] = a
        beta = table.grid.beta_rad
        r = table.grid.r_radps
        self._sgrid = np.array([beta[0], beta[1] - beta[0], beta.size - 1, r[0], r[1] - r[0], r.size - 1],
                               dtype=np.float64)
        self.query(float(axes[0][0]), float(axes[1][0]), 0.0, 0.0, float(axes[4][0]), 0.0,
                   0.0)  # compile (or load) the kernel now, not in the first cycle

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
        excitation torque T [Nm] and front bias b_f [-]? (module docstring)

        One compiled kernel brackets the inputs and takes the minimum."""
        what, q, flags, a0, a1, b0, b1, c0, c1, d0, d1, e0, e1 = _query_kernel(
            self._axes, self._lengths, self._rows, self._fields, self._empty, self._sgrid, self._utilization, self._scaling,
            self._norm, float(mu), float(vx_mps), float(steer_wheel_rad), float(torque_nm), float(bias_front),
            float(beta_rad), float(r_radps))
        mirrored = bool(flags & _F_MIRRORED)
        clamped = _CLAMPED[flags & (_F_MU_CLAMPED | _F_BIAS_CLAMPED)]
        if what == _Q_INVALID:
            return LookupResult(False, -FAR_OUTSIDE, None, REASON_INVALID, mirrored, ())
        if what == _Q_NO_REGION:
            name = self._axis_names[(flags >> _AXIS_SHIFT) & 7]
            side = "above" if flags & _F_ABOVE else "below"
            return LookupResult(False, -FAR_OUTSIDE, None, f"{REASON_NO_REGION}: {name} {side} the grid", mirrored,
                                clamped, True)
        in_cell = ((a0, a1), (b0, b1), (c0, c1), (d0, d1), (e0, e1))
        if what != _Q_REGION:
            return LookupResult(False, -FAR_OUTSIDE, in_cell, _REASON_TEXT[what], mirrored, clamped, what == _Q_EMPTY)
        inside = q >= 0
        return LookupResult(inside, q / SD_SCALE, in_cell, REASON_INSIDE if inside else REASON_OUTSIDE, mirrored,
                            clamped)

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
        mu_top = float(self.table.axes["mu"][-1])
        nd = self._fields[self._rows[sl].reshape(-1)].min(axis=0)
        mask = nd >= 0  # every corner's region (a region is its distance field's sign, RegionTable.validate)
        sd = nd.astype(np.float32) / SD_SCALE
        if res.mirrored:
            mask = mask[::-1, ::-1]
            sd = sd[::-1, ::-1]
        region = Region(self.table.state_grid_at(min(float(mu), mu_top), float(vx_mps)), mask)
        region._sd.append(np.ascontiguousarray(sd))
        return region, res
