"""Input axes of the region table.

A table is indexed by one of two kinds of input axes:

``excitation``
    (mu [-], vx [m/s], steering-wheel angle >= 0 [rad], excitation torque T
    [Nm], front bias b_f [-]): the inputs as the bus reports them.

``utilization`` (the default)
    (mu, vx, lateral utilization u_y, rear utilization u_r, b_f): the
    steering and the excitation's rear braking as shares of what the road
    can carry, so that the bounding corners of a lookup cell compare like
    with like. With the excitation torque and the steering of the query, a
    lower-mu corner is a proportionally milder condition, not the same
    torque on a slipperier road (which is where the excitation axes lose
    most of the region: a corner with no stable equilibrium at all).

    * u_y = a_y,lin / (mu g), with a_y,lin = vx^2 delta / (L + K_us vx^2) the
      linear single-track steady-state lateral acceleration of the road-wheel
      angle delta = delta_sw / i_s (K_us >= 0, an oversteering car uses K_us = 0 here);
    * u_r = (1 - b_f) T / (mu Fz_r Re), the excitation's rear brake force as a
      share of the rear axle's static friction capacity (Fz_r = m g lf / L).

    Both are coordinates, exact and invertible: a grid node (mu, vx, u_y, u_r,
    b_f) is simulated at delta_sw = u_y mu g (L + K_us vx^2) i_s / vx^2 and
    T = u_r mu Fz_r Re / (1 - b_f).

The constants (i_s, L, K_us, Fz_r Re, g) are the table's ``normalization``,
taken from the vehicle parameters it is built for and stored in its file; the
run-time lookup converts the measured inputs with the same numbers
(:func:`table_coordinates`, compiled, one formula for the builder's checks,
the lookup and the tests).
"""

from __future__ import annotations

import numba
import numpy as np

import monitor.numba_cache  # noqa: F401  (process-safe on-disk cache before anything compiles)
from monitor.vehicle.params import G

KINDS = ("excitation", "utilization")
AXES_BY_KIND = {
    "excitation": ("mu", "vx_mps", "steer_wheel_rad", "torque_nm", "bias_front"),
    "utilization": ("mu", "vx_mps", "lateral_utilization", "rear_utilization", "bias_front"),
}
#: the normalization constants, in the order of the compiled kernels' array
NORMALIZATION_KEYS = ("steering_ratio", "wheelbase_m", "understeer_gradient_radpmps2", "rear_capacity_nm_per_mu",
                      "g_mps2")


def normalization_for(vehicle) -> dict[str, float]:
    """The utilization axes' constants for a VehicleParams (module doc)."""
    fz_r = vehicle.static_axle_loads_n()[1]
    return {
        "steering_ratio": float(vehicle.steering_ratio),
        "wheelbase_m": float(vehicle.wheelbase_m),
        "understeer_gradient_radpmps2": max(float(vehicle.understeer_gradient()), 0.0),
        "rear_capacity_nm_per_mu": float(fz_r * vehicle.wheel_radius_m),
        "g_mps2": float(G),
    }


def normalization_array(norm: dict[str, float] | None) -> np.ndarray:
    """The constants as the compiled kernels take them (zeros when None)."""
    if norm is None:
        return np.zeros(len(NORMALIZATION_KEYS))
    return np.array([float(norm[k]) for k in NORMALIZATION_KEYS])


@numba.njit(cache=True, nogil=True)
def lateral_utilization(norm, mu, vx, steer_wheel):  # pragma: no cover - compiled
    """u_y of a steering-wheel angle [rad] at speed vx [m/s] on friction mu."""
    delta = steer_wheel / norm[0]
    return vx * vx * delta / ((norm[1] + norm[2] * vx * vx) * mu * norm[4])


@numba.njit(cache=True, nogil=True)
def rear_utilization(norm, mu, torque, bias):  # pragma: no cover - compiled
    """u_r of an excitation T [Nm] with front bias b_f on friction mu."""
    return (1.0 - bias) * torque / (mu * norm[3])


@numba.njit(cache=True, nogil=True)
def _physical_rows(norm, rows, out):  # pragma: no cover - compiled
    for k in range(rows.shape[0]):
        mu, vx, uy, ur, bf = rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3], rows[k, 4]
        out[k, 0] = mu
        out[k, 1] = vx
        out[k, 2] = uy * mu * norm[4] * (norm[1] + norm[2] * vx * vx) / (vx * vx) * norm[0]
        out[k, 3] = ur * mu * norm[3] / (1.0 - bf)
        out[k, 4] = bf


@numba.njit(cache=True, nogil=True)
def _table_rows(norm, rows, out):  # pragma: no cover - compiled
    for k in range(rows.shape[0]):
        mu, vx, st, T, bf = rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3], rows[k, 4]
        out[k, 0] = mu
        out[k, 1] = vx
        out[k, 2] = lateral_utilization(norm, mu, vx, st)
        out[k, 3] = rear_utilization(norm, mu, T, bf)
        out[k, 4] = bf


def physical_rows(kind: str, norm: dict[str, float] | None, rows: np.ndarray) -> np.ndarray:
    """Grid rows (n, 5) in the table's axes -> (mu, vx, steer_wheel, T, b_f) rows
    the model simulates. b_f must be below 1 where u_r > 0."""
    rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=np.float64)
    if kind == "excitation":
        return rows.copy()
    out = np.empty_like(rows)
    _physical_rows(normalization_array(norm), rows, out)
    return out


def table_coordinates(kind: str, norm: dict[str, float] | None, rows: np.ndarray) -> np.ndarray:
    """(mu, vx, steer_wheel, T, b_f) rows (n, 5) -> the table's axes."""
    rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=np.float64)
    if kind == "excitation":
        return rows.copy()
    out = np.empty_like(rows)
    _table_rows(normalization_array(norm), rows, out)
    return out
