"""Scalar filters of the estimators: exact discretization, derivative of
ramps and sines against the analytic transfer function, quantization."""

from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.estimation.filters import FilteredDerivative, LowPass


def test_lowpass_step_response_is_exact_exponential():
    f = LowPass(cutoff_hz=2.0)
    f.update(0.0, 0.0)
    tau = 1.0 / (2 * math.pi * 2.0)
    dt = 0.01
    for k in range(1, 51):
        y = f.update(1.0, dt)
        assert y == pytest.approx(1.0 - math.exp(-k * dt / tau), rel=1e-12)


def test_lowpass_nonpositive_dt_holds_and_gap_restarts():
    f = LowPass(5.0)
    f.update(1.0, 0.0)
    y = f.update(3.0, 0.01)
    assert f.update(100.0, 0.0) == y
    assert f.update(7.0, 1.0) == 7.0  # gap longer than reset_gap_s


@pytest.mark.parametrize("dt", [0.0005, 0.01])
def test_derivative_of_a_ramp_converges_to_the_slope(dt):
    """Sampled and held, a ramp is a staircase; its filtered derivative at the
    samples equals the slope up to the hold's O(wn dt) ripple (exact as dt -> 0),
    and the filtered value lags by the group delay 2 / wn less dt / 2 (the new
    sample is applied over the step that ends with it)."""
    f = FilteredDerivative(cutoff_hz=8.0)
    slope = 2.5
    n = int(round(2.0 / dt))
    for k in range(n):
        d = f.update(slope * k * dt, dt)
    wdt = f.wn * dt
    assert d == pytest.approx(slope, rel=0.25 * wdt * wdt + 1e-6)
    lag = slope * (n - 1) * dt - f.value
    assert lag == pytest.approx(slope * (2.0 / f.wn - dt / 2), rel=0.1 * wdt * wdt + 1e-6)


@pytest.mark.parametrize("freq_hz", [0.5, 2.0, 5.0])
def test_derivative_of_a_sine_matches_the_transfer_function(freq_hz):
    """x2 = s wn^2 / (s + wn)^2 u: amplitude w wn^2 / (w^2 + wn^2), phase
    pi/2 - 2 atan(w / wn) (exact ZOH discretization, small dt)."""
    fc = 8.0
    f = FilteredDerivative(cutoff_hz=fc)
    dt = 0.0005
    w = 2 * math.pi * freq_hz
    t = np.arange(0, 6.0, dt)
    y = np.array([f.update(math.sin(w * ti), dt) for ti in t])
    wn = f.wn
    amp = w * wn**2 / (w**2 + wn**2)
    phase = math.pi / 2 - 2 * math.atan(w / wn)
    tail = t > 3.0
    expected = amp * np.sin(w * t[tail] + phase)
    assert np.max(np.abs(y[tail] - expected)) < 0.01 * amp + 2 * w * w * dt


def test_quantized_signal_derivative_is_smooth_unlike_finite_differences():
    """A quantized ramp (wheel speed, LSB 0.027 rad/s) differentiated at 100 Hz."""
    lsb, slope, dt = 0.0271, 1.3, 0.01
    t = np.arange(0, 3.0, dt)
    u = np.round((40.0 + slope * t) / lsb) * lsb
    f = FilteredDerivative(8.0)
    d = np.array([f.update(x, dt) for x in u])
    raw = np.diff(u) / dt
    tail = t > 1.0
    assert np.std(raw[tail[1:]]) > 1.0  # the raw difference jumps by lsb / dt = 2.7 rad/s^2
    assert np.max(np.abs(d[tail] - slope)) < 0.35
    assert np.std(d[tail]) < 0.1 * np.std(raw[tail[1:]])


def test_nan_state_restarts_and_rejects_bad_cutoff():
    with pytest.raises(ValueError):
        FilteredDerivative(0.0)
    with pytest.raises(ValueError):
        LowPass(-1.0)
    f = FilteredDerivative(5.0)
    assert f.update(3.0, 0.01) == 0.0
    f.reset()
    assert math.isnan(f.value)
    assert f.update(4.0, 0.01) == 0.0 and f.value == 4.0
