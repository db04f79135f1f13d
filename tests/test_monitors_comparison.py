"""The comparison monitors (handling envelope, phase plane) at hand-computed cases:
stable handling envelope (Beal & Gerdes 2013) and the beta / beta-dot
phase plane (Inagaki et al. 1995)."""

from __future__ import annotations

import math

import pytest

from monitor.config.schema import build
from monitor.errors import ConfigError
from monitor.monitors.config import BetaPhasePlaneMonitorConfig, EnvelopeMonitorConfig
from monitor.monitors.envelope import EnvelopeMonitor, fiala_derating
from monitor.monitors.phase_plane import BetaPhasePlaneMonitor
from monitor.vehicle.params import VehicleParams

V = VehicleParams()
MU, FZR, FXR, VX = 0.5, 7000.0, -2000.0, 20.0
# hand computation: xi = sqrt(3500^2 - 2000^2) / 3500, alpha_lim = atan(3 xi 3500 / 190000)
XI = math.sqrt(3500.0**2 - 2000.0**2) / 3500.0
ALPHA_LIM = math.atan(3 * XI * 3500.0 / 190000.0)
R_MAX_MUG = 0.5 * 9.81 / 20.0
R_MAX_FORCE = XI * 3500.0 * (1 + 1.72 / 1.15) / (1850.0 * 20.0)


def test_hand_computed_constants():
    assert XI == pytest.approx(0.82065, abs=1e-5)
    assert ALPHA_LIM == pytest.approx(0.045321, abs=1e-6)
    assert R_MAX_FORCE == pytest.approx(0.19374, abs=1e-5)
    assert fiala_derating(MU, FZR, FXR) == pytest.approx(XI)
    assert fiala_derating(MU, FZR, 4000.0) == 0.0


def test_envelope_sloped_slip_lines():
    m = EnvelopeMonitor(EnvelopeMonitorConfig(), V)
    r = 0.1  # inside the yaw bounds
    edge = ALPHA_LIM + V.lr_m * r / VX  # beta on the upper sloped line
    assert m.update(edge - 1e-5, r, VX, MU, FZR, FXR) and m.slip_ok
    assert m.alpha_lim_rad == pytest.approx(ALPHA_LIM)
    assert not m.update(edge + 1e-5, r, VX, MU, FZR, FXR) and not m.slip_ok and m.yaw_ok
    low = -ALPHA_LIM + V.lr_m * r / VX
    assert m.update(low + 1e-5, r, VX, MU, FZR, FXR)
    assert not m.update(low - 1e-5, r, VX, MU, FZR, FXR)
    assert m.margin < 0


@pytest.mark.parametrize("mode,r_max", [("mu_g", R_MAX_MUG), ("rear_force", R_MAX_FORCE)])
def test_envelope_yaw_bound(mode, r_max):
    m = EnvelopeMonitor(EnvelopeMonitorConfig(yaw_limit=mode), V)
    beta_for = lambda r: V.lr_m * r / VX  # noqa: E731 - alpha_r = 0 on this line
    assert m.update(beta_for(r_max - 1e-4), r_max - 1e-4, VX, MU, FZR, FXR) and m.yaw_ok
    assert m.r_max_radps == pytest.approx(r_max)
    assert not m.update(beta_for(r_max + 1e-4), r_max + 1e-4, VX, MU, FZR, FXR)
    assert m.slip_ok and not m.yaw_ok
    assert not m.update(beta_for(-r_max - 1e-4), -r_max - 1e-4, VX, MU, FZR, FXR)
    assert m.margin == pytest.approx(1 - (r_max + 1e-4) / r_max)


def test_envelope_unknown_is_not_ok():
    m = EnvelopeMonitor(EnvelopeMonitorConfig(), V)
    assert not m.update(math.nan, 0.0, VX, MU, FZR, FXR)
    assert not m.update(0.0, 0.0, VX, MU, 0.0, FXR)


def test_phase_plane_dry_road_values():
    m = BetaPhasePlaneMonitor(BetaPhasePlaneMonitorConfig())
    # 2.49 * 0.2 + 9.55 * 0.05 = 0.9755 -> ok; beta_dot 0.21 -> 1.0004 -> not ok
    assert m.update(0.05, 0.2, 1.0) and m.index == pytest.approx(0.9755)
    assert not m.update(0.05, 0.21, 1.0) and m.index == pytest.approx(1.0004)
    assert not m.update(-0.05, -0.21, 1.0)  # symmetric
    # opposite signs cancel: sliding back toward zero is fine
    assert m.update(0.08, -0.2, 1.0) and m.index == pytest.approx(abs(-0.498 + 0.764))
    assert m.margin == pytest.approx(1 - 0.266)
    assert not m.update(1.0 / 9.55 + 1e-4, 0.0, 1.0)
    assert not m.update(math.nan, 0.0, 1.0)


def test_phase_plane_per_mu_coefficients():
    cfg = BetaPhasePlaneMonitorConfig(mu_points=(0.3, 1.0), b1_s_points=(1.5, 2.49), b2_points=(20.0, 9.55))
    m = BetaPhasePlaneMonitor(cfg)
    assert m.coefficients(0.65) == (pytest.approx(1.995), pytest.approx(14.775))
    assert m.coefficients(0.1) == (1.5, 20.0) and m.coefficients(1.2) == (2.49, 9.55)
    # beta 0.05 rad: dry 0.4775 (ok), at mu 0.3: 20 * 0.05 = 1.0 + 1.5 * 0.01 -> not ok
    assert m.update(0.05, 0.0, 1.0)
    assert not m.update(0.05, 0.01, 0.3)
    with pytest.raises(ConfigError):
        build(BetaPhasePlaneMonitorConfig, {"mu_points": [0.3, 1.0], "b1_s_points": [1.5], "b2_points": [20, 9]})
