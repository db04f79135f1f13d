"""Brush (seed 2.3-2.11), Dugoff (2.12-2.17) and modified Dugoff (2.18-2.21)
against the seed's equations evaluated by hand from wheel speeds."""

import math

import numpy as np
import pytest

from monitor.tires.brush import BrushTire
from monitor.tires.dugoff import DugoffTire, ModifiedDugoffTire

FZ = 5000.0
CX, CY = 80e3, 60e3  # N, N/rad at FZ


def slip_ratio_eq_2_1(omega_re, vx):
    """Seed eq. 2.1 with the braking branch signed: s < 0 when braking, -1 locked."""
    if abs(omega_re) > abs(vx):
        return (omega_re - vx) / abs(omega_re)
    return (omega_re - vx) / abs(vx)


# (omega Re [m/s], vx [m/s], alpha [rad]) at hand points: traction, braking, combined, near lock
WHEEL_POINTS = [
    (20.0, 20.0, 0.03),
    (20.4, 20.0, 0.0),
    (21.0, 20.0, -0.05),
    (19.5, 20.0, 0.0),
    (18.0, 20.0, 0.08),
    (12.0, 20.0, -0.2),
    (2.0, 20.0, 0.1),
    (20.0, 20.0, 0.6),
]


def brush_by_hand(omega_re, vx, alpha, mu, c, fz=FZ, a=0.07):
    """Seed eqs. 2.3-2.11 literally (isotropic, stiffness c), with the project's sign convention."""
    cp = c / (2 * a**2)  # 2.3
    theta = 2 * cp * a**2 / (3 * mu * fz)  # 2.4
    sigma_m = 1 / theta  # 2.5
    sx = (omega_re - vx) / omega_re  # 2.6
    sy = vx * math.tan(alpha) / omega_re  # 2.7
    sigma = math.hypot(sx, sy)  # 2.8
    if sigma == 0:
        return 0.0, 0.0
    ts = theta * sigma
    f = mu * fz * ts * (3 - 3 * abs(ts) + ts**2) if abs(sigma) < sigma_m else mu * fz  # 2.9
    return f * sx / sigma, -f * sy / sigma  # 2.10, 2.11 (Fy opposes alpha)


@pytest.mark.parametrize("omega_re,vx,alpha", WHEEL_POINTS)
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_isotropic_brush_matches_eqs_2_3_to_2_11(omega_re, vx, alpha, mu):
    model = BrushTire.from_stiffness(CY, CY, FZ)
    s = slip_ratio_eq_2_1(omega_re, vx)
    fx, fy = model.forces(s, alpha, FZ, mu)
    want = brush_by_hand(omega_re, vx, alpha, mu, CY)
    assert fx == pytest.approx(want[0], rel=1e-10, abs=1e-8)
    assert fy == pytest.approx(want[1], rel=1e-10, abs=1e-8)


@pytest.mark.parametrize("omega_re,vx", [(20.5, 20.0), (19.0, 20.0), (15.0, 20.0), (28.0, 20.0)])
def test_anisotropic_brush_pure_slip_is_eq_2_9_with_its_own_stiffness(omega_re, vx):
    model = BrushTire.from_stiffness(CX, CY, FZ)
    s = slip_ratio_eq_2_1(omega_re, vx)
    fx, fy = model.forces(s, 0.0, FZ, 0.8)
    assert fx == pytest.approx(brush_by_hand(omega_re, vx, 0.0, 0.8, CX)[0], rel=1e-10)
    assert fy == 0.0
    for alpha in (0.01, -0.1, 0.4):
        fy = model.fy_pure(alpha, FZ, 0.8)
        assert fy == pytest.approx(brush_by_hand(vx, vx, alpha, 0.8, CY)[1], rel=1e-10)


def test_brush_locked_wheel_slides_along_the_velocity():
    model = BrushTire.from_stiffness(CX, CY, FZ)
    for alpha in (0.0, 0.1, -0.5, 1.2):
        fx, fy = model.forces(-1.0, alpha, FZ, 0.6)
        assert fx == pytest.approx(-0.6 * FZ * math.cos(alpha), rel=1e-12)
        assert fy == pytest.approx(-0.6 * FZ * math.sin(alpha), rel=1e-12, abs=1e-9)


def test_brush_anisotropic_force_is_continuous_into_full_sliding():
    model = BrushTire.from_stiffness(CX, CY, FZ)
    s = np.linspace(-0.3, 0.3, 60001)
    fx, fy = model.forces(s, 0.04, FZ, 1.0)
    assert np.max(np.abs(np.diff(fx))) < 2.0 and np.max(np.abs(np.diff(fy))) < 2.0


def dugoff_by_hand(s, alpha, mu_x, mu_y, fz=FZ):
    """Seed eqs. 2.12-2.17 with |s|, mu_x in s_bar, mu_y in a_bar."""
    s_bar = s * CX / (mu_x * fz * (1 - abs(s)))  # 2.12
    a_bar = CY * math.tan(alpha) / (mu_y * fz * (1 - abs(s)))  # 2.13
    s_r = math.hypot(s_bar, a_bar)  # 2.14
    fr = s_r if s_r < 0.5 else 1 - 1 / (4 * s_r)  # 2.15 (Fr / (mu Fz))
    return mu_x * fz * fr * s_bar / s_r, -mu_y * fz * fr * a_bar / s_r  # 2.16, 2.17


@pytest.mark.parametrize("omega_re,vx,alpha", [p for p in WHEEL_POINTS if p[0] != p[1] or p[2] != 0])
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_dugoff_matches_eqs_2_12_to_2_17(omega_re, vx, alpha, mu):
    model = DugoffTire.from_stiffness(CX, CY, FZ)
    s = slip_ratio_eq_2_1(omega_re, vx)
    fx, fy = model.forces(s, alpha, FZ, mu)
    want = dugoff_by_hand(s, alpha, mu, mu)
    assert fx == pytest.approx(want[0], rel=1e-12, abs=1e-9)
    assert fy == pytest.approx(want[1], rel=1e-12, abs=1e-9)


@pytest.mark.parametrize("omega_re,vx,alpha", [p for p in WHEEL_POINTS if p[0] != p[1] or p[2] != 0])
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_modified_dugoff_matches_eqs_2_18_to_2_21(omega_re, vx, alpha, mu):
    model = ModifiedDugoffTire.from_stiffness(CX, CY, FZ)  # Table 2.1 defaults
    s = slip_ratio_eq_2_1(omega_re, vx)
    mu_x = mu * (1.215 - (1.215 - 0.8) * abs(s))  # 2.18, 2.20, scaled by road mu
    s_alpha = min(1.0, abs(vx * math.sin(alpha)) / max(vx * math.cos(alpha), omega_re))  # 2.21
    mu_y = mu * (1.265 - (1.265 - 0.13) * s_alpha)  # 2.19
    fx, fy = model.forces(s, alpha, FZ, mu)
    want = dugoff_by_hand(s, alpha, mu_x, mu_y)
    assert fx == pytest.approx(want[0], rel=1e-12, abs=1e-9)
    assert fy == pytest.approx(want[1], rel=1e-12, abs=1e-9)


def test_modified_dugoff_peaks_and_falls_to_the_sliding_friction():
    """Seed fig. 2.10: a distinct peak, then a fall towards mu_min at lock / 90 deg."""
    model = ModifiedDugoffTire.from_stiffness(CX, CY, FZ)
    s = np.linspace(-1, 0, 2001)
    fx = model.fx_pure(s, FZ, 1.0)
    assert -fx.min() / FZ > 1.0
    assert fx[0] == pytest.approx(-0.8 * FZ, rel=1e-6)  # mu_x_min at lock (f -> 1)
    a = np.linspace(0, math.pi / 2, 2001)
    fy = model.fy_pure(a, FZ, 0.5)
    assert -fy.min() / FZ > 0.5 * 1.0
    assert fy[-1] == pytest.approx(-0.5 * 0.13 * FZ, rel=1e-6)


def test_dugoff_locked_wheel_is_the_finite_limit():
    model = DugoffTire.from_stiffness(CX, CY, FZ)
    alpha = 0.1
    fx, fy = model.forces(-1.0, alpha, FZ, 1.0)
    direction = np.array([-CX, -CY * math.tan(alpha)])
    direction /= np.linalg.norm(direction)
    np.testing.assert_allclose([fx, fy], FZ * direction, rtol=1e-6)
