"""Scalar evaluation of a tire model for the per-cycle path.

A :class:`~monitor.tires.base.TireModel` is vectorized over numpy arrays;
one cycle needs it at one or two points, where a numpy call costs tens of
microseconds. A :class:`~monitor.tires.base.KernelTireModel` exposes its
numba scalar kernel, which costs about a microsecond from Python: this
adapter calls the kernel when there is one and falls back to ``forces`` on
0-d arrays otherwise. Same physics either way.
"""

from __future__ import annotations

import math

import numpy as np

from monitor.tires.base import TireModel

try:  # the kernel base class is part of the tire package
    from monitor.tires.base import KernelTireModel
except ImportError:  # pragma: no cover - older tire package
    KernelTireModel = ()  # type: ignore[assignment,misc]


class ScalarTire:
    """``forces(s, alpha, fz, mu) -> (fx, fy)`` on floats [N] for one model."""

    __slots__ = ("model", "_kernel", "_params")

    def __init__(self, model: TireModel):
        self.model = model
        if KernelTireModel and isinstance(model, KernelTireModel):
            self._kernel = type(model).kernel
            self._params = np.ascontiguousarray(model.kernel_params(), dtype=np.float64)
        else:
            self._kernel = None
            self._params = None
        self.forces(0.0, 0.0, 1000.0, 1.0)  # warm the compiled dispatch now, not in the first cycle

    def forces(self, s: float, alpha: float, fz: float, mu: float) -> tuple[float, float]:
        if self._kernel is not None:
            fx, fy = self._kernel(s, alpha, fz, mu, self._params)
            return float(fx), float(fy)
        fx, fy = self.model.forces(s, alpha, fz, mu)
        return float(fx), float(fy)

    def slip_for_fx(self, fx: float, fz: float, mu: float, alpha: float, s0: float = 0.0,
                    s_max: float = 0.3, iterations: int = 3) -> float:
        """Slip ratio s [-] giving longitudinal force fx [N] at (alpha, fz,
        mu): a few secant-Newton steps from the warm start s0 (the previous
        cycle's slip), kept on the pre-peak branch |s| <= s_max; a step that
        meets a non-positive slope (beyond the peak) stops there. Meant for
        the per-cycle observer; the analysis uses the bracketing inverse of
        monitor.tires.inverse."""
        if not (fx == fx and fz > 0.0 and mu > 0.0):
            return 0.0
        s = max(-s_max, min(s_max, s0 if s0 == s0 else 0.0))
        h = 1e-5
        kernel, params = self._kernel, self._params
        forces = self.forces
        for _ in range(iterations):
            if kernel is not None:  # the kernel's fx directly (forces() would only wrap it)
                f0 = float(kernel(s, alpha, fz, mu, params)[0])
                f1 = float(kernel(s + h, alpha, fz, mu, params)[0])
            else:
                f0 = forces(s, alpha, fz, mu)[0]
                f1 = forces(s + h, alpha, fz, mu)[0]
            slope = (f1 - f0) / h
            if not slope > 0.0:
                break
            s_new = max(-s_max, min(s_max, s - (f0 - fx) / slope))
            if abs(s_new - s) < 1e-7:
                s = s_new
                break
            s = s_new
        return s if math.isfinite(s) else 0.0
