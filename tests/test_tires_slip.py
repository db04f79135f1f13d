"""Slip definitions (seed eq. 2.1)."""

import math

import numpy as np
import pytest

from monitor.tires.slip import practical_slip, slip_angle, slip_ratio, speed_ratio


def test_slip_ratio_branches_of_eq_2_1():
    wr = np.array([22.0, 20.0, 18.0, 0.0, 10.0, -5.0])
    v = np.array([20.0, 20.0, 20.0, 20.0, 0.0, 20.0])
    s = slip_ratio(wr, v)
    np.testing.assert_allclose(s[:5], [2 / 22, 0.0, -0.1, -1.0, 1.0])
    assert s[5] == -1.0  # spinning backwards while moving forwards: clipped to lock


def test_standstill_defines_zero_slips():
    assert slip_ratio(0.3, 0.0) == 0.0 and slip_ratio(0.0, 0.0) == 0.0
    assert slip_angle(0.2, 0.1) == 0.0
    assert slip_ratio(0.6, 0.0) == 1.0  # above the standstill speed: spinning wheel


def test_slip_angle_is_atan_of_velocity_ratio():
    assert slip_angle(1.0, 10.0) == pytest.approx(math.atan(0.1))
    assert slip_angle(-2.0, 10.0) == pytest.approx(-math.atan(0.2))
    assert slip_angle(3.0, 0.0) == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("wr,v", [(22.0, 20.0), (18.0, 20.0), (0.0, 20.0), (20.0, 20.0), (35.0, 20.0)])
def test_speed_ratio_and_practical_slip_recover_the_wheel_speeds(wr, v):
    s = float(slip_ratio(wr, v))
    assert speed_ratio(s) == pytest.approx(wr / v, rel=1e-12)
    assert practical_slip(s) == pytest.approx((wr - v) / v, rel=1e-12, abs=1e-15)
    assert np.isfinite(speed_ratio(1.0)) and np.isfinite(practical_slip(1.0))
