"""A small boolean-grid stability region built by hand for the monitor
tests, implementing the region-lookup protocol of monitor.monitors.lookup
honestly: input grid with 2^k-corner intersection, conservative cell
membership on a (beta, r) node grid, signed node distances, point
reflection for negative steering, "outside grid" as no region."""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass

import numpy as np

AXES = {
    "mu": (0.2, 0.5, 1.0),
    "vx_mps": (20 / 3.6, 60 / 3.6, 120 / 3.6),
    "steer_wheel_rad": (0.0, math.radians(45.0), math.radians(90.0)),
    "torque_nm": (0.0, 600.0, 1200.0),
    "bias_front": (0.3, 0.5, 0.7),
}
BETA_NODES = np.deg2rad(np.arange(-20.0, 20.01, 1.0))
R_NODES = np.deg2rad(np.arange(-60.0, 60.01, 3.0))
MARGIN_SCALE = 10.0  #: margin = node distance [grid steps] / MARGIN_SCALE


@dataclass(frozen=True)
class HandResult:
    inside: bool
    margin: float
    cell: tuple | None
    reason: str
    input_side: bool = False  #: no region for the inputs (the hand grid has no empty regions)


def semi_axes(mu: float, vx: float, steer: float, torque: float, bias: float) -> tuple[float, float]:
    """Ellipse semi-axes (beta [rad], r [rad/s]) of the stable set at a grid
    node: larger with friction, smaller with torque, speed, steering and a
    rear-heavy bias."""
    k = mu * (1.0 - torque / 2000.0 * (1.3 - bias)) * (1.0 - 0.3 * vx / 33.3) * (1.0 - 0.3 * steer / 1.6)
    return math.radians(16.0) * k, math.radians(50.0) * k


def node_mask(a: tuple[float, float]) -> np.ndarray:
    B, R = np.meshgrid(BETA_NODES, R_NODES, indexing="ij")
    return (B / a[0]) ** 2 + (R / a[1]) ** 2 <= 1.0


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """Per node: + distance [steps] to the nearest outside node (inside
    nodes), - distance to the nearest inside node (outside nodes)."""
    from scipy.ndimage import distance_transform_edt

    if mask.all() or not mask.any():
        return np.full(mask.shape, 99.0 if mask.all() else -99.0)
    return np.where(mask, distance_transform_edt(mask), -distance_transform_edt(~mask))


class HandRegionLookup:
    """Region lookup over the hand-built grid (module doc)."""

    def __init__(self, shrink: float = 1.0):
        self.shrink = shrink
        self.queries = 0
        self._cache: dict = {}

    def _bounds(self, axis: tuple[float, ...], x: float) -> tuple[int, int] | None:
        if x < axis[0] - 1e-12 or x > axis[-1] + 1e-12:
            return None
        j = bisect.bisect_left(axis, x)
        if j < len(axis) and abs(axis[j] - x) < 1e-12:
            return j, j
        return j - 1, j

    def region(self, corner: tuple[int, ...]) -> np.ndarray:
        if corner not in self._cache:
            vals = [AXES[n][i] for n, i in zip(AXES, corner)]
            a = semi_axes(*vals)
            self._cache[corner] = node_mask((a[0] * self.shrink, a[1] * self.shrink))
        return self._cache[corner]

    def query(self, mu, vx_mps, steer_wheel_rad, torque_nm, bias_front, beta_rad, r_radps) -> HandResult:
        self.queries += 1
        args = (mu, vx_mps, steer_wheel_rad, torque_nm, bias_front, beta_rad, r_radps)
        if not all(math.isfinite(a) for a in args):
            return HandResult(False, -9.9, None, "invalid input")
        if steer_wheel_rad < 0:
            steer_wheel_rad, beta_rad, r_radps = -steer_wheel_rad, -beta_rad, -r_radps
        cell = []
        for name, x in zip(AXES, (mu, vx_mps, steer_wheel_rad, torque_nm, bias_front)):
            b = self._bounds(AXES[name], x)
            if b is None:
                return HandResult(False, -9.9, None, f"no region: {name} outside the grid", input_side=True)
            cell.append(b)
        mask = np.ones((BETA_NODES.size, R_NODES.size), bool)
        for corner in itertools.product(*({lo, hi} for lo, hi in cell)):
            mask &= self.region(corner)
        ib = self._bounds(tuple(BETA_NODES), beta_rad)
        ir = self._bounds(tuple(R_NODES), r_radps)
        if ib is None or ir is None:
            return HandResult(False, -9.9, tuple(cell), "outside state grid")
        if ib[0] == ib[1]:
            ib = (ib[0], min(ib[0] + 1, BETA_NODES.size - 1))
        if ir[0] == ir[1]:
            ir = (ir[0], min(ir[0] + 1, R_NODES.size - 1))
        sd = signed_distance(mask)[ib[0]:ib[1] + 1, ir[0]:ir[1] + 1]
        margin = float(sd.min()) / MARGIN_SCALE
        inside = margin > 0
        return HandResult(inside, margin, tuple(cell), "inside" if inside else "outside region")
