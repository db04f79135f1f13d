"""Rear-axle side-slip limit monitor: the peak-slip
table against a brute-force search of the tire model, the slip-angle
formula, trip at the limit and clear with hysteresis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.monitors.config import RearSlipMonitorConfig
from monitor.monitors.rear_slip import RearPeakSlipTable, RearSlipMonitor, rear_slip_angle
from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.vehicle.params import VehicleParams

V = VehicleParams()
FZR = V.static_axle_loads_n()[1]


@pytest.fixture(scope="module")
def rear_tire():
    return axle_tire_models(TireConfig(), V)[1]


@pytest.fixture(scope="module")
def table(rear_tire):
    return RearPeakSlipTable(rear_tire, FZR)


def brute_peak(tire, mu: float, u: float) -> float:
    """arg-max |Fy| over a dense alpha grid with Fx = u mu Fz held by the
    bracketing inverse of monitor.tires.inverse."""
    alpha = np.deg2rad(np.linspace(0.0, 20.0, 2001))
    s = tire.slip_for_fx(np.full_like(alpha, u * mu * FZR), FZR, mu, alpha)
    fx, fy = tire.forces(s, alpha, FZR, mu)
    ok = np.abs(fx - u * mu * FZR) < 1.0  # feasible: the force is reached
    return float(alpha[np.argmax(np.where(ok, np.abs(fy), -1.0))])


@pytest.mark.parametrize("mu,u", [(1.0, 0.0), (0.5, 0.0), (0.3, -0.5), (0.8, -0.8), (0.6, 0.4)])
def test_peak_table_matches_brute_force(rear_tire, table, mu, u):
    assert math.degrees(table.lookup(mu, u)) == pytest.approx(math.degrees(brute_peak(rear_tire, mu, u)), abs=0.06)


def test_peak_angle_shrinks_with_braking_utilization_and_grows_with_mu(table):
    braking = [table.lookup(0.8, -u) for u in (0.0, 0.3, 0.6, 0.9)]
    assert all(b > a for a, b in zip(braking[1:], braking[:-1]))
    assert table.lookup(0.3, 0.0) < table.lookup(0.6, 0.0) < table.lookup(1.0, 0.0)
    # clamped outside the grid, NaN stays NaN
    assert table.lookup(5.0, 0.0) == pytest.approx(table.lookup(1.5, 0.0), rel=1e-12)
    assert table.lookup(0.8, -3.0) == pytest.approx(table.lookup(0.8, -0.95), rel=1e-12)
    assert math.isnan(table.lookup(math.nan, 0.0))


def test_rear_slip_angle_formula_and_sign():
    # beta = 0, turning left: the rear axle slides outward, alpha_r < 0
    a = rear_slip_angle(0.0, 0.3, 15.0, V.lr_m)
    assert a == pytest.approx(math.atan(-V.lr_m * 0.3 / 15.0)) and a < 0
    assert rear_slip_angle(math.radians(-2.0), 0.0, 20.0, V.lr_m) == pytest.approx(math.radians(-2.0))


def test_constant_limit_trips_at_limit_and_clears_with_hysteresis():
    cfg = RearSlipMonitorConfig(limit_mode="constant", limit_constant_deg=4.0, hysteresis_deg=0.5)
    m = RearSlipMonitor(cfg, V.lr_m, None)
    vx, r = 20.0, 0.0

    def at(deg):
        return m.update(math.radians(deg), r, vx, 0.5, -1000.0, FZR)

    assert not at(3.99)
    assert at(4.01)  # trips just past the limit
    assert m.margin < 0
    assert at(3.6)  # inside the limit but within the hysteresis band: still tripped
    assert at(-3.6)
    assert not at(3.49)  # clears below limit - hysteresis
    assert not at(3.9)
    assert at(-4.01)  # either sign


def test_tire_peak_limit_uses_mu_and_rear_utilization(table):
    cfg = RearSlipMonitorConfig(limit_mode="tire_peak", safety_factor=0.8, hysteresis_deg=0.3)
    m = RearSlipMonitor(cfg, V.lr_m, table)
    mu, fxr = 0.5, -0.5 * 0.5 * FZR
    limit = 0.8 * table.lookup(mu, -0.5)
    assert m.limit(mu, fxr, FZR) == pytest.approx(limit)
    assert m.utilization_x == pytest.approx(-0.5)
    vx, r = 15.0, 0.2
    # beta that puts alpha_r just beyond / inside the limit (alpha_r < 0 side)
    beta_at = lambda a: math.atan((vx * math.tan(a) + V.lr_m * r) / vx)  # noqa: E731
    assert not m.update(beta_at(-(limit - 1e-4)), r, vx, mu, fxr, FZR)
    assert m.update(beta_at(-(limit + 1e-4)), r, vx, mu, fxr, FZR)
    assert m.alpha_r_rad == pytest.approx(-(limit + 1e-4))
    # lower friction: lower limit
    assert m.limit(0.3, fxr, FZR) < m.limit(0.5, fxr, FZR)


def test_unknown_inputs_trip():
    m = RearSlipMonitor(RearSlipMonitorConfig(limit_mode="constant"), V.lr_m, None)
    assert m.update(math.nan, 0.0, 20.0, 0.5, 0.0, FZR) and math.isnan(m.margin)
    with pytest.raises(ValueError):
        RearSlipMonitor(RearSlipMonitorConfig(limit_mode="tire_peak"), V.lr_m, None)
