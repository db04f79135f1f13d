"""Input axes of the region table.

A table is indexed by one of two kinds of input axes:

``excitation``
    (mu [-], vx [m/s], steering-wheel angle >= 0 [rad], excitation torque T
    [Nm], front bias b_f [-]): the inputs as the bus reports them.

``utilization`` (the default)
    (mu, vx, lateral utilization u_y, rear utilization u_r, front utilization
    u_f): the steering and each axle's excitation force as shares of what the
    road can carry, so that the bounding corners of a lookup cell compare like
    with like. With the excitation torque and the steering of the query, a
    lower-mu corner is a proportionally milder condition, not the same
    torque on a slipperier road (which is where the excitation axes lose
    most of the region: a corner with no stable equilibrium at all); and a
    corner of the front axis is the same rear braking with a little more or
    less front drive, never a front axle that spins because the bias put the
    whole torque on it.

    * u_y = a_y,lin / (mu g), with a_y,lin = vx^2 delta / (L + K_us vx^2) the
      linear single-track steady-state lateral acceleration of the road-wheel
      angle delta = delta_sw / i_s (K_us >= 0, an oversteering car uses K_us = 0 here);
    * u_r = T_r / (mu Fz_r Re) and u_f = T_f / (mu Fz_f Re), with T_f = b_f T
      the front drive torque, T_r = (1 - b_f) T the rear brake torque and the
      axle loads the excitation leaves: its net force (T_f - T_r) / Re moves
      (T_f - T_r) h / (L Re) of load from the front to the rear axle
      (Fz_f = Fz_f0 - (T_f - T_r) h / (L Re), Fz_r = Fz_r0 + (T_f - T_r) h / (L Re);
      braking unloads the rear axle, so the same rear torque uses more of it).

    All three are coordinates, exact and invertible: a grid node (mu, vx, u_y,
    u_r, u_f) is simulated at delta_sw = u_y mu g (L + K_us vx^2) i_s / vx^2
    and the axle torques that solve the two linear equations
    T_r = u_r mu (C_r0 + k (T_f - T_r)), T_f = u_f mu (C_f0 - k (T_f - T_r))
    (C = Fz0 Re, k = h / L; determinant 1 + (u_r + u_f) mu k > 0).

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
    "utilization": ("mu", "vx_mps", "lateral_utilization", "rear_utilization", "front_utilization"),
}
#: the normalization constants, in the order of the compiled kernels' array
NORMALIZATION_KEYS = ("steering_ratio", "wheelbase_m", "understeer_gradient_radpmps2", "rear_capacity_nm_per_mu",
                      "g_mps2", "front_capacity_nm_per_mu", "load_transfer")


def normalization_for(vehicle) -> dict[str, float]:
    """The utilization axes' constants for a VehicleParams (module doc)."""
    fz_f, fz_r = vehicle.static_axle_loads_n()
    return {
        "steering_ratio": float(vehicle.steering_ratio),
        "wheelbase_m": float(vehicle.wheelbase_m),
        "understeer_gradient_radpmps2": max(float(vehicle.understeer_gradient()), 0.0),
        "rear_capacity_nm_per_mu": float(fz_r * vehicle.wheel_radius_m),
        "g_mps2": float(G),
        "front_capacity_nm_per_mu": float(fz_f * vehicle.wheel_radius_m),
        "load_transfer": float(vehicle.cog_height_m / vehicle.wheelbase_m),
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
def _axle_capacities(norm, mu, tf, tr):  # pragma: no cover - compiled
    """mu Fz Re of the front and rear axle [Nm] under the excitation's load transfer."""
    shift = norm[6] * (tf - tr)
    return mu * (norm[5] - shift), mu * (norm[3] + shift)


@numba.njit(cache=True, nogil=True)
def _share(torque, capacity):  # pragma: no cover - compiled
    if torque == 0.0:
        return 0.0
    return torque / capacity if capacity > 0.0 else np.inf


@numba.njit(cache=True, nogil=True)
def rear_utilization(norm, mu, torque, bias):  # pragma: no cover - compiled
    """u_r of an excitation T [Nm] with front bias b_f on friction mu."""
    tf, tr = bias * torque, (1.0 - bias) * torque
    return _share(tr, _axle_capacities(norm, mu, tf, tr)[1])


@numba.njit(cache=True, nogil=True)
def front_utilization(norm, mu, torque, bias):  # pragma: no cover - compiled
    """u_f of an excitation T [Nm] with front bias b_f on friction mu."""
    tf, tr = bias * torque, (1.0 - bias) * torque
    return _share(tf, _axle_capacities(norm, mu, tf, tr)[0])


@numba.njit(cache=True, nogil=True)
def _physical_rows(norm, rows, out):  # pragma: no cover - compiled
    k = norm[6]
    for i in range(rows.shape[0]):
        mu, vx, uy, ur, uf = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3], rows[i, 4]
        a, b = ur * mu, uf * mu
        det = 1.0 + (a + b) * k
        tr = (a * norm[3] * (1.0 + b * k) + a * k * b * norm[5]) / det
        tf = (b * norm[5] * (1.0 + a * k) + b * k * a * norm[3]) / det
        torque = tr + tf
        out[i, 0] = mu
        out[i, 1] = vx
        out[i, 2] = uy * mu * norm[4] * (norm[1] + norm[2] * vx * vx) / (vx * vx) * norm[0]
        out[i, 3] = torque
        out[i, 4] = tf / torque if torque > 0.0 else 0.5


@numba.njit(cache=True, nogil=True)
def _table_rows(norm, rows, out):  # pragma: no cover - compiled
    for i in range(rows.shape[0]):
        mu, vx, st, T, bf = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3], rows[i, 4]
        out[i, 0] = mu
        out[i, 1] = vx
        out[i, 2] = lateral_utilization(norm, mu, vx, st)
        out[i, 3] = rear_utilization(norm, mu, T, bf)
        out[i, 4] = front_utilization(norm, mu, T, bf)


def physical_rows(kind: str, norm: dict[str, float] | None, rows: np.ndarray) -> np.ndarray:
    """Grid rows (n, 5) in the table's axes -> (mu, vx, steer_wheel, T, b_f) rows
    the model simulates (b_f 0.5 where T = 0: it has no effect there)."""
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
