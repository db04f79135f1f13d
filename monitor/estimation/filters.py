"""Scalar discrete filters for the per-cycle estimators (04-monitor.md 4.1).

Pure Python on floats: one cycle costs a few multiplications, which is
faster than numpy on scalars. Both filters take the sample time from the
cycle (``dt`` [s]) so a jittery cycle keeps its meaning; a non-positive dt
leaves the state unchanged, a gap longer than ``reset_gap_s`` restarts the
filter at the new sample.
"""

from __future__ import annotations

import math


class LowPass:
    """First-order low-pass y' = (u - y) / tau, exact for a held input:
    y += (1 - exp(-dt / tau)) (u - y)."""

    __slots__ = ("tau", "y", "reset_gap_s", "_dt", "_a")

    def __init__(self, cutoff_hz: float, reset_gap_s: float = 0.5):
        if not cutoff_hz > 0:
            raise ValueError("cutoff_hz must be positive")
        self.tau = 1.0 / (2.0 * math.pi * cutoff_hz)
        self.reset_gap_s = reset_gap_s
        self.y = math.nan
        self._dt = -1.0
        self._a = 0.0

    def reset(self) -> None:
        self.y = math.nan

    def update(self, u: float, dt: float) -> float:
        """Feed sample u at time step dt [s]; return the filtered value."""
        if self.y != self.y or dt > self.reset_gap_s:  # NaN state: (re)start
            self.y = u
            return u
        if dt <= 0.0:
            return self.y
        if dt != self._dt:
            self._dt = dt
            self._a = 1.0 - math.exp(-dt / self.tau)
        self.y += self._a * (u - self.y)
        return self.y


class FilteredDerivative:
    """Critically damped second-order state-variable filter

        x1' = x2,  x2' = wn^2 (u - x1) - 2 wn x2,   wn = 2 pi f_c,

    i.e. x1 = wn^2 / (s + wn)^2 u (the filtered signal) and x2 = s x1 (its
    derivative, the same filter applied to du/dt). Discretized exactly for an
    input held over the step (zero-order hold):

        Phi = exp(-wn dt) [[1 + wn dt, dt], [-wn^2 dt, 1 - wn dt]],
        Gamma = (I - Phi) [1, 0]^T.

    Unlike a raw finite difference it does not turn the quantization steps
    of a wheel-speed or yaw-rate signal into spikes. Group delay at low
    frequency: 2 / wn [s], less dt / 2 (each update applies the new sample
    over the step that ends with it)."""

    __slots__ = ("wn", "x1", "x2", "reset_gap_s", "_dt", "_p")

    def __init__(self, cutoff_hz: float, reset_gap_s: float = 0.5):
        if not cutoff_hz > 0:
            raise ValueError("cutoff_hz must be positive")
        self.wn = 2.0 * math.pi * cutoff_hz
        self.reset_gap_s = reset_gap_s
        self.x1 = math.nan
        self.x2 = 0.0
        self._dt = -1.0
        self._p = (1.0, 0.0, 0.0, 1.0)

    @property
    def value(self) -> float:
        """Filtered signal x1 (unit of the input)."""
        return self.x1

    @property
    def derivative(self) -> float:
        """Filtered derivative x2 (unit of the input per second)."""
        return self.x2

    def reset(self) -> None:
        self.x1 = math.nan
        self.x2 = 0.0

    def update(self, u: float, dt: float) -> float:
        """Feed sample u at time step dt [s]; return the filtered derivative."""
        if self.x1 != self.x1 or dt > self.reset_gap_s:
            self.x1 = u
            self.x2 = 0.0
            return 0.0
        if dt <= 0.0:
            return self.x2
        if dt != self._dt:
            self._dt = dt
            wt = self.wn * dt
            e = math.exp(-wt)
            self._p = (e * (1.0 + wt), e * dt, -e * self.wn * self.wn * dt, e * (1.0 - wt))
        p11, p12, p21, p22 = self._p
        x1, x2 = self.x1, self.x2
        self.x1 = p11 * x1 + p12 * x2 + (1.0 - p11) * u
        self.x2 = p21 * x1 + p22 * x2 - p21 * u
        return self.x2
