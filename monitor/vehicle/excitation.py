"""The tire excitation as axle torques.

T is the excitation torque magnitude, the sum of the absolute axle torques
the excitation adds; b_f the front bias. The front axle gets +b_f T
(propulsion), the rear axle -(1 - b_f) T (braking). b_f = 0.5 is force
neutral (equal and opposite axle forces while neither axle slides); b_f > 0.5
accelerates the car, b_f < 0.5 decelerates it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def excitation_axle_torques(torque_nm: ArrayLike, bias_front: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(Tf, Tr) [Nm]: front +b_f T (propulsive), rear -(1 - b_f) T (braking),
    for T [Nm] >= 0 and b_f in [0, 1] (arrays broadcast)."""
    t = np.asarray(torque_nm, dtype=float)
    b = np.asarray(bias_front, dtype=float)
    if np.any(t < 0):
        raise ValueError("excitation torque T must be >= 0 (it is a magnitude)")
    if np.any((b < 0) | (b > 1)):
        raise ValueError("front bias b_f must lie in [0, 1]")
    return b * t, -(1.0 - b) * t


def excitation_axle_forces(torque_nm: ArrayLike, bias_front: ArrayLike, wheel_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(Fxf, Fxr) [N]: the axle longitudinal forces the excitation torques
    give at wheel equilibrium (J w' = 0): Fx = T_axle / Re. The inputs of the
    2-DoF model."""
    tf, tr = excitation_axle_torques(torque_nm, bias_front)
    return tf / wheel_radius_m, tr / wheel_radius_m
