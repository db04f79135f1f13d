"""Canonical signals computed from mapped ones, e.g. the
excitation torque T and front bias b_f from separate front and rear torque
requests. With the project's definition the front
axle gets +b_f T and the rear axle -(1 - b_f) T, so

    T   = front - rear          [Nm]
    b_f = front / T             [-]   (0.5, force neutral, when |T| < 1 Nm)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

#: |T| below this has no meaningful bias [Nm]
BIAS_MIN_TORQUE_NM = 1.0


def excitation_torque(front_nm: float, rear_nm: float) -> float:
    """T = front - rear [Nm] (rear is negative when braking)."""
    return front_nm - rear_nm


def excitation_front_bias(front_nm: float, rear_nm: float) -> float:
    """b_f = front / (front - rear) [-]; 0.5 when |T| < BIAS_MIN_TORQUE_NM."""
    total = front_nm - rear_nm
    if abs(total) < BIAS_MIN_TORQUE_NM:
        return 0.5
    return front_nm / total


def _mean(values: Sequence[float]) -> float:
    return math.fsum(values) / len(values)


FUNCTIONS: dict[str, Callable[[Sequence[float]], float]] = {
    "excitation_torque": lambda v: excitation_torque(v[0], v[1]),
    "excitation_front_bias": lambda v: excitation_front_bias(v[0], v[1]),
    "sum": lambda v: math.fsum(v),
    "difference": lambda v: v[0] - v[1],
    "mean": _mean,
    "product": lambda v: math.prod(v),
    "max": max,
    "min": min,
}
