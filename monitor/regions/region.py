"""Stable regions in the (beta0, r0) plane.

A region is a boolean grid over the initial-state grid: ``mask[i, j]`` is the
classification of the node (beta_i, r_j). Membership of an arbitrary point is
exact at the nodes and conservative between them: the point's *cell* is the
set of nodes with indices floor(u)..ceil(u) along each axis (u the fractional
grid index), so a point on a node uses that node alone, a point on a grid
line the two nodes of that edge, and any other point the four corners of its
cell; the point is inside only when every node of its cell is inside. Points
outside the grid are outside (unknown means unsafe).

Signed margin. Distances are measured in normalized coordinates
(beta / beta_scale, r / r_scale; by default the half-ranges of the grid,
20 deg and 60 deg/s). For each node a signed distance is precomputed by a
Euclidean distance transform, with the grid padded by one ring of outside
nodes (beyond the grid nothing is known):

* inside node: max(d_out - h_max, 0), d_out the distance to the nearest
  outside node and h_max the larger normalized grid spacing; this is the
  distance to the boundary of the conservative region (the union of cells
  whose corners are all inside) at grid resolution, and 0 on its edge;
* outside node: -d_in, the distance to the nearest inside node (capped at
  :data:`FAR_OUTSIDE`).

The margin of a point is the smallest node distance over its cell, so
``inside == (margin >= 0)`` always holds and the lookup costs O(1). For the
intersection of several regions the margin is the minimum over the regions,
which is exact for points inside all of them (the distance to the complement
of an intersection is the smallest distance to the complements).

Point reflection: the region for -delta_sw is the image of
the region for +delta_sw under (beta, r) -> (-beta, -r); on a grid symmetric
about 0 that is ``mask[::-1, ::-1]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from monitor.regions.distance import signed_distance

#: normalized signed distance given to outside nodes of an empty region [-]
FAR_OUTSIDE = 4.0
#: fixed-point scale of the stored node distances (int16), 1/2048 normalized units
SD_SCALE = 2048.0
_SNAP = 1e-7  # fractional index closer than this to an integer counts as on the node


@dataclass(frozen=True)
class StateGrid:
    """Uniform initial-state grid: beta nodes [rad], r nodes [rad/s], both
    symmetric about 0; beta_scale [rad] and r_scale [rad/s] normalize distances."""

    beta_rad: np.ndarray
    r_radps: np.ndarray
    beta_scale_rad: float = 0.0
    r_scale_radps: float = 0.0

    def __post_init__(self) -> None:
        b = np.asarray(self.beta_rad, float)
        r = np.asarray(self.r_radps, float)
        for name, ax in (("beta", b), ("r", r)):
            if ax.ndim != 1 or ax.size < 3:
                raise ValueError(f"{name} axis needs at least 3 nodes")
            d = np.diff(ax)
            if np.any(d <= 0) or np.ptp(d) > 1e-9 * max(abs(d[0]), 1e-300) + 1e-12:
                raise ValueError(f"{name} axis must be uniform and increasing")
            if not np.allclose(ax, -ax[::-1], rtol=0, atol=1e-9 * d[0]):
                raise ValueError(f"{name} axis must be symmetric about 0")
        object.__setattr__(self, "beta_rad", b)
        object.__setattr__(self, "r_radps", r)
        if self.beta_scale_rad <= 0:
            object.__setattr__(self, "beta_scale_rad", float(b[-1]))
        if self.r_scale_radps <= 0:
            object.__setattr__(self, "r_scale_radps", float(r[-1]))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.beta_rad.size, self.r_radps.size)

    @property
    def spacing_normalized(self) -> tuple[float, float]:
        """Grid spacing in normalized units (beta, r) [-]."""
        return (
            float(self.beta_rad[1] - self.beta_rad[0]) / self.beta_scale_rad,
            float(self.r_radps[1] - self.r_radps[0]) / self.r_scale_radps,
        )

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(beta, r) node coordinates, each of shape ``self.shape``."""
        return np.meshgrid(self.beta_rad, self.r_radps, indexing="ij")

    def cell_bounds(self, beta_rad: float, r_radps: float) -> tuple[int, int, int, int] | None:
        """Node index bounds (ib_lo, ib_hi, ir_lo, ir_hi) of the cell holding
        the point, or None outside the grid (or for NaN)."""
        ib = _axis_bounds(self.beta_rad, beta_rad)
        if ib is None:
            return None
        ir = _axis_bounds(self.r_radps, r_radps)
        if ir is None:
            return None
        return ib[0], ib[1], ir[0], ir[1]

    def to_dict(self) -> dict:
        return {
            "beta_rad": self.beta_rad.tolist(),
            "r_radps": self.r_radps.tolist(),
            "beta_scale_rad": self.beta_scale_rad,
            "r_scale_radps": self.r_scale_radps,
        }


def _axis_bounds(axis: np.ndarray, x: float) -> tuple[int, int] | None:
    """floor/ceil fractional index of x on a uniform axis; None outside."""
    x0 = axis[0]
    h = axis[1] - axis[0]
    u = (x - x0) / h
    if not (u == u):  # NaN
        return None
    n = axis.size - 1
    k = round(u)
    if abs(u - k) < _SNAP:
        if 0 <= k <= n:
            return int(k), int(k)
        return None
    if u < 0 or u > n:
        return None
    lo = math.floor(u)
    return lo, lo + 1


def node_signed_distance(masks: np.ndarray, grid: StateGrid) -> np.ndarray:
    """Signed node distances [normalized units] of one or many regions.

    masks: bool array (..., n_beta, n_r). Returns float32 of the same shape,
    defined in the module docstring (positive inside, 0 on the conservative
    boundary, negative outside)."""
    return signed_distance(masks, grid.spacing_normalized, FAR_OUTSIDE)


def node_signed_distance_fixed(masks: np.ndarray, grid: StateGrid) -> np.ndarray:
    """:func:`node_signed_distance` as int16 fixed point, floor(sd * SD_SCALE):
    rounded toward -inf so a stored margin is never larger than the exact one;
    inside nodes stay >= 0 and outside nodes <= -1."""
    return signed_distance(masks, grid.spacing_normalized, FAR_OUTSIDE, SD_SCALE)


@dataclass(frozen=True, eq=False)
class Region:
    """A stable region on a :class:`StateGrid` (boolean node grid)."""

    grid: StateGrid
    mask: np.ndarray
    _sd: list = field(default_factory=list, repr=False)  # lazy cache of the node distances

    def __post_init__(self) -> None:
        m = np.asarray(self.mask, bool)
        if m.shape != self.grid.shape:
            raise ValueError(f"mask shape {m.shape} does not match grid {self.grid.shape}")
        m = m.copy()
        m.setflags(write=False)
        object.__setattr__(self, "mask", m)

    # -- construction -------------------------------------------------------------
    @classmethod
    def empty(cls, grid: StateGrid) -> Region:
        return cls(grid, np.zeros(grid.shape, bool))

    def reflected(self) -> Region:
        """Point reflection (beta, r) -> (-beta, -r): the region for -delta_sw."""
        return Region(self.grid, self.mask[::-1, ::-1])

    def intersect(self, *others: Region) -> Region:
        m = self.mask.copy()
        for o in others:
            if o.grid is not self.grid and not _same_grid(o.grid, self.grid):
                raise ValueError("regions on different grids")
            m &= o.mask
        return Region(self.grid, m)

    # -- queries --------------------------------------------------------------------
    @property
    def node_distance(self) -> np.ndarray:
        """Signed node distances [normalized] (see module docstring)."""
        if not self._sd:
            self._sd.append(node_signed_distance(self.mask, self.grid))
        return self._sd[0]

    @property
    def is_empty(self) -> bool:
        return not self.mask.any()

    def cell_inside(self) -> np.ndarray:
        """(n_beta-1, n_r-1) bool: cells whose four corners are all inside
        (the conservative region)."""
        m = self.mask
        return m[:-1, :-1] & m[1:, :-1] & m[:-1, 1:] & m[1:, 1:]

    def area_fraction(self) -> float:
        """Area of the conservative region over the area of the grid [-]."""
        return float(self.cell_inside().mean())

    def contains(self, beta_rad: float, r_radps: float) -> bool:
        """Conservative membership of one point (module docstring)."""
        cb = self.grid.cell_bounds(beta_rad, r_radps)
        if cb is None:
            return False
        return bool(self.mask[cb[0]:cb[1] + 1, cb[2]:cb[3] + 1].all())

    def margin(self, beta_rad: float, r_radps: float) -> float:
        """Signed margin [normalized]: >= 0 exactly when ``contains``; outside
        the grid -FAR_OUTSIDE."""
        cb = self.grid.cell_bounds(beta_rad, r_radps)
        if cb is None:
            return -FAR_OUTSIDE
        return float(self.node_distance[cb[0]:cb[1] + 1, cb[2]:cb[3] + 1].min())

    def contains_many(self, beta_rad: np.ndarray, r_radps: np.ndarray) -> np.ndarray:
        """Vectorized :meth:`contains` over arrays of points."""
        beta_rad, r_radps = np.broadcast_arrays(np.asarray(beta_rad, float), np.asarray(r_radps, float))
        ib_lo, ib_hi, okb = _axis_bounds_many(self.grid.beta_rad, beta_rad)
        ir_lo, ir_hi, okr = _axis_bounds_many(self.grid.r_radps, r_radps)
        m = self.mask
        inside = m[ib_lo, ir_lo] & m[ib_hi, ir_lo] & m[ib_lo, ir_hi] & m[ib_hi, ir_hi]
        return inside & okb & okr


def _axis_bounds_many(axis: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h = axis[1] - axis[0]
    u = (x - axis[0]) / h
    n = axis.size - 1
    k = np.round(u)
    on_node = np.abs(u - k) < _SNAP
    lo = np.where(on_node, k, np.floor(u))
    hi = np.where(on_node, k, np.floor(u) + 1)
    ok = np.isfinite(u) & (lo >= 0) & (hi <= n)
    lo = np.clip(np.nan_to_num(lo), 0, n).astype(np.intp)
    hi = np.clip(np.nan_to_num(hi), 0, n).astype(np.intp)
    return lo, hi, ok


def _same_grid(a: StateGrid, b: StateGrid) -> bool:
    return (
        a.shape == b.shape
        and np.array_equal(a.beta_rad, b.beta_rad)
        and np.array_equal(a.r_radps, b.r_radps)
        and a.beta_scale_rad == b.beta_scale_rad
        and a.r_scale_radps == b.r_scale_radps
    )
