"""Scalar discrete filters for the per-cycle estimators.

Scalar code on floats: one cycle costs a few multiplications. Both filters
take the sample time from the cycle (``dt`` [s]) so a jittery cycle keeps
its meaning; a non-positive dt leaves the state unchanged, a gap longer
than ``reset_gap_s`` restarts the filter at the new sample.

The bank's filter (:class:`FilteredDerivative`) is a numba function over a
float64 state vector (:func:`fd_update`), which the estimator bank's
compiled cycle calls directly; the class is a view of one such vector.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from monitor.estimation._state import bind, slot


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


#: state vector of a FilteredDerivative: x1, x2, the dt its coefficients
#: were computed for, and the coefficients Phi (row-major)
FD_X1, FD_X2, FD_DT, FD_P11, FD_P12, FD_P21, FD_P22 = range(7)
FD_N = 7
#: parameter vector: natural frequency wn [rad/s], reset gap [s]
FD_WN, FD_GAP = range(2)
FD_NP = 2


@njit(cache=True, nogil=True)
def fd_init(s):  # pragma: no cover - compiled
    """Initial state: no sample yet (x1 NaN), no coefficients (dt -1)."""
    s[FD_X1] = math.nan
    s[FD_X2] = 0.0
    s[FD_DT] = -1.0
    s[FD_P11] = 1.0
    s[FD_P12] = 0.0
    s[FD_P21] = 0.0
    s[FD_P22] = 1.0


@njit(cache=True, nogil=True)
def fd_reset(s):  # pragma: no cover - compiled
    """Forget the signal (the next sample restarts the filter)."""
    s[FD_X1] = math.nan
    s[FD_X2] = 0.0


@njit(cache=True, nogil=True)
def fd_update(s, wn, reset_gap_s, u, dt):  # pragma: no cover - compiled
    """Feed sample u at time step dt [s] into state s (FilteredDerivative
    with natural frequency wn [rad/s]); return the filtered derivative."""
    x1 = s[FD_X1]
    if x1 != x1 or dt > reset_gap_s:
        s[FD_X1] = u
        s[FD_X2] = 0.0
        return 0.0
    if dt <= 0.0:
        return s[FD_X2]
    if dt != s[FD_DT]:
        s[FD_DT] = dt
        wt = wn * dt
        e = math.exp(-wt)
        s[FD_P11] = e * (1.0 + wt)
        s[FD_P12] = e * dt
        s[FD_P21] = -e * wn * wn * dt
        s[FD_P22] = e * (1.0 - wt)
    p11, p12, p21, p22 = s[FD_P11], s[FD_P12], s[FD_P21], s[FD_P22]
    x2 = s[FD_X2]
    s[FD_X1] = p11 * x1 + p12 * x2 + (1.0 - p11) * u
    x2 = p21 * x1 + p22 * x2 - p21 * u
    s[FD_X2] = x2
    return x2


@njit(cache=True, nogil=True)
def fd_update_or_reset(s, wn, reset_gap_s, u, dt):  # pragma: no cover - compiled
    """The bank's use: an unusable sample (NaN) resets the filter and gives
    NaN; else :func:`fd_update`."""
    if u != u:
        fd_reset(s)
        return math.nan
    return fd_update(s, wn, reset_gap_s, u, dt)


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
    over the step that ends with it).

    ``params``/``state``: float64 vectors of FD_NP/FD_N to keep them in
    (views into the estimator bank's arrays), else the filter owns its own."""

    __slots__ = ("_p", "_s")

    wn = slot(FD_WN, "natural frequency 2 pi f_c [rad/s]", params=True)
    reset_gap_s = slot(FD_GAP, "a longer step restarts the filter [s]", params=True)
    x1 = slot(FD_X1, "filtered signal")
    x2 = slot(FD_X2, "filtered derivative")

    def __init__(self, cutoff_hz: float, reset_gap_s: float = 0.5, *, params: np.ndarray | None = None,
                 state: np.ndarray | None = None):
        if not cutoff_hz > 0:
            raise ValueError("cutoff_hz must be positive")
        p = self._p = bind(params, FD_NP, "FilteredDerivative parameters")
        p[FD_WN] = 2.0 * math.pi * cutoff_hz
        p[FD_GAP] = reset_gap_s
        self._s = bind(state, FD_N, "FilteredDerivative state")
        fd_init(self._s)

    @property
    def value(self) -> float:
        """Filtered signal x1 (unit of the input)."""
        return float(self._s[FD_X1])

    def reset(self) -> None:
        fd_reset(self._s)

    def update(self, u: float, dt: float) -> float:
        """Feed sample u at time step dt [s]; return the filtered derivative."""
        p = self._p
        return fd_update(self._s, p[FD_WN], p[FD_GAP], float(u), float(dt))
