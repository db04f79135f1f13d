"""Magic Formula (PAC2002) axle models with the project defaults."""

import math

import numpy as np
import pytest

from monitor.tires.config import MagicFormulaShape, TireConfig
from monitor.tires.factory import axle_tire_models, wheel_tire_models
from monitor.tires.magic_formula import MagicFormula
from monitor.tires.magic_formula_kernel import mf_forces
from monitor.vehicle.params import VehicleParams

VEHICLE = VehicleParams()
FZ = VEHICLE.static_axle_loads_n()
STIFF = ((VEHICLE.slip_stiffness_front_n, VEHICLE.cornering_stiffness_front_npr),
         (VEHICLE.slip_stiffness_rear_n, VEHICLE.cornering_stiffness_rear_npr))
AXLES = axle_tire_models(TireConfig(model="magic_formula"), VEHICLE)
CASES = [(AXLES[i], FZ[i], STIFF[i]) for i in range(2)]
IDS = ["front", "rear"]

S_DENSE = np.concatenate([-np.geomspace(1e-4, 1, 400)[::-1], [0.0], np.geomspace(1e-4, 1, 400)])
A_DENSE = np.linspace(-math.pi / 2, math.pi / 2, 1441)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
def test_default_ratios_at_mu_1(model, fz, stiff):
    """The default Magic Formula targets: Dx/Fz 1.08, Dy/Fz 1.10, Fx(-1)/Fz 0.71, Fy(90 deg)/Fz 0.11 (3 %)."""
    fx = model.fx_pure(S_DENSE, fz, 1.0) / fz
    fy = model.fy_pure(A_DENSE, fz, 1.0) / fz
    assert fx.max() == pytest.approx(1.08, rel=0.03)
    assert -fx.min() == pytest.approx(1.08, rel=0.03)
    assert -model.fx_pure(-1.0, fz, 1.0) / fz == pytest.approx(0.71, rel=0.03)
    assert -fy.min() == pytest.approx(1.10, rel=0.03)
    assert -model.fy_pure(math.pi / 2, fz, 1.0) / fz == pytest.approx(0.11, rel=0.03)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_small_slip_slope_is_configured_stiffness(model, fz, stiff, mu):
    h = 1e-5
    cx = (model.fx_pure(h, fz, mu) - model.fx_pure(-h, fz, mu)) / (2 * h)
    cy = -(model.fy_pure(h, fz, mu) - model.fy_pure(-h, fz, mu)) / (2 * h)
    assert cx == pytest.approx(stiff[0], rel=0.01)
    assert cy == pytest.approx(stiff[1], rel=0.01)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
def test_pure_slip_matches_the_magic_sine_by_hand(model, fz, stiff):
    """F = D sin(C atan(B x - E (B x - atan B x))) with B = K / (C D), x = kappa."""
    c = model.coefficient("PCX1")
    d = model.coefficient("PDX1") * 0.5 * fz
    b = model.coefficient("PKX1") * fz / (c * d)
    e = model.coefficient("PEX1")
    for s in (-0.8, -0.1, -0.02, 0.05, 0.3):
        kappa = s if s < 0 else s / (1 - s)
        x = b * kappa
        want = d * math.sin(c * math.atan(x - e * (x - math.atan(x))))
        assert model.fx_pure(s, fz, 0.5) == pytest.approx(want, rel=1e-12)
    c = model.coefficient("PCY1")
    d = model.coefficient("PDY1") * fz
    b = model.coefficient("PKY1") * fz / (c * d)  # PKY1 < 0: Fy opposes alpha
    e = model.coefficient("PEY1")
    for a in (-1.2, -0.1, 0.01, 0.2):
        x = b * a
        assert model.fy_pure(a, fz, 1.0) == pytest.approx(d * math.sin(c * math.atan(x - e * (x - math.atan(x)))), rel=1e-12)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
@pytest.mark.parametrize("mu", [0.3, 0.5, 1.0])
def test_combined_forces_stay_in_the_friction_ellipse(model, fz, stiff, mu):
    fx, fy = model.forces(S_DENSE[:, None], A_DENSE[None, ::4], fz, mu)
    dx, dy = 1.08 * mu * fz, 1.10 * mu * fz
    assert np.all((fx / dx) ** 2 + (fy / dy) ** 2 <= 1 + 1e-9)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
def test_signs_and_odd_symmetry(model, fz, stiff):
    s = S_DENSE[:, None]
    a = np.linspace(1e-3, math.pi / 2, 181)[None, :]
    fx_p, fy_p = model.forces(s, a, fz, 0.8)
    fx_m, fy_m = model.forces(s, -a, fz, 0.8)
    np.testing.assert_allclose(fy_m, -fy_p, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(fx_m, fx_p, rtol=1e-12, atol=1e-9)
    assert np.all(fy_p < 0)  # Fy opposes alpha
    nz = s[:, 0] != 0
    assert np.all(np.sign(fx_p[nz]) == np.sign(s[nz]))  # Fx follows s
    assert np.all(fx_p[~nz] == 0)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
@pytest.mark.parametrize("alpha_deg", [2.0, 5.0, 10.0])
def test_combined_slip_reduces_lateral_force_and_both_drop_near_lock(model, fz, stiff, alpha_deg):
    a = math.radians(alpha_deg)
    for side in (np.linspace(0, -1, 201), np.linspace(0, 1, 201)):
        fy = np.abs(model.forces(side, a, fz, 1.0)[1])
        assert np.all(np.diff(fy) < 0)
    s = np.linspace(-0.5, -1.0, 101)
    fx, fy = model.forces(s, a, fz, 1.0)
    assert np.all(np.diff(np.abs(fx)) < 0) and np.all(np.diff(np.abs(fy)) < 0)
    assert abs(fx[-1]) < np.abs(model.forces(S_DENSE[S_DENSE < 0], a, fz, 1.0)[0]).max()


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
def test_mu_scales_the_peak_not_the_stiffness(model, fz, stiff):
    peak = [np.abs(model.fx_pure(S_DENSE, fz, mu)).max() for mu in (0.3, 1.0)]
    assert peak[0] / peak[1] == pytest.approx(0.3, rel=1e-4)
    assert model.slip_stiffness(fz, 0.3) == pytest.approx(model.slip_stiffness(fz, 1.0), rel=1e-6)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
def test_stiffness_proportional_to_load(model, fz, stiff):
    s = np.linspace(-1, 1, 41)[:, None]
    a = np.linspace(-1, 1, 21)[None, :]
    f1 = np.array(model.forces(s, a, fz, 0.7)) / fz
    f2 = np.array(model.forces(s, a, 1.7 * fz, 0.7)) / (1.7 * fz)
    np.testing.assert_allclose(f1, f2, rtol=1e-12, atol=1e-14)


def test_wheel_models_carry_half_the_axle_at_half_the_load():
    wheels = wheel_tire_models(TireConfig(model="magic_formula"), VEHICLE)
    s = np.linspace(-1, 1, 21)[:, None]
    a = np.linspace(-1, 1, 11)[None, :]
    for wheel, axle, fz, (cx, cy) in zip(wheels, AXLES, FZ, STIFF):
        assert wheel.slip_stiffness(fz / 2) == pytest.approx(cx / 2, rel=1e-6)
        assert wheel.cornering_stiffness(fz / 2) == pytest.approx(cy / 2, rel=1e-6)
        np.testing.assert_allclose(np.array(wheel.forces(s, a, fz / 2, 0.5)) * 2, np.array(axle.forces(s, a, fz, 0.5)), rtol=1e-12)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
def test_standstill_lock_and_degenerate_inputs_are_finite(model, fz, stiff):
    s = np.array([-1.0, -1.0, 1.0, 1.0, 0.0, -2.0, 2.0])
    a = np.array([0.0, math.pi / 2, 0.0, -math.pi / 2, 0.0, 3.0, -3.0])
    fx, fy = model.forces(s, a, fz, 1.0)
    assert np.all(np.isfinite(fx)) and np.all(np.isfinite(fy))
    assert model.forces(0.0, 0.0, fz, 1.0) == (0.0, 0.0)
    for fz_bad, mu_bad in ((0.0, 1.0), (-100.0, 1.0), (fz, 0.0)):
        fx, fy = model.forces(s, a, fz_bad, mu_bad)
        assert np.all(fx == 0) and np.all(fy == 0)


def test_kernel_and_array_path_agree():
    model, fz = AXLES[0], FZ[0]
    rng = np.random.default_rng(3)
    s = rng.uniform(-1, 1, 200)
    a = rng.uniform(-1.5, 1.5, 200)
    z = rng.uniform(0.2, 2, 200) * fz
    mu = rng.uniform(0.1, 1.2, 200)
    fx, fy = model.forces(s, a, z, mu)
    p = model.kernel_params()
    for i in range(200):
        kx, ky = mf_forces(s[i], a[i], z[i], mu[i], p)
        assert (kx, ky) == (fx[i], fy[i])


def test_explicit_shape_from_config():
    shape = MagicFormulaShape(b_x=10.0, c_x=1.6, d_x=1.0, e_x=0.2, b_y=8.0, c_y=1.3, d_y=0.9, e_y=-0.5)
    cfg = TireConfig(model="magic_formula")
    cfg = TireConfig(model="magic_formula", magic_formula=type(cfg.magic_formula)(front=shape))
    front, rear = axle_tire_models(cfg, VEHICLE)
    fz = FZ[0]
    assert front.slip_stiffness(fz) == pytest.approx(10.0 * 1.6 * 1.0 * fz, rel=1e-6)
    assert front.cornering_stiffness(fz) == pytest.approx(8.0 * 1.3 * 0.9 * fz, rel=1e-6)
    x = 8.0 * 0.1
    assert front.fy_pure(0.1, fz, 1.0) == pytest.approx(-0.9 * fz * math.sin(1.3 * math.atan(x + 0.5 * (x - math.atan(x)))), rel=1e-12)
    assert rear.cornering_stiffness(FZ[1]) == pytest.approx(STIFF[1][1], rel=1e-6)


@pytest.mark.parametrize("model,fz,stiff", CASES, ids=IDS)
@pytest.mark.parametrize("alpha", [0.0, 0.05, -0.12])
def test_slip_for_fx_round_trips(model, fz, stiff, alpha):
    s_minus, s_plus = -0.12, 0.1
    s = np.linspace(s_minus, s_plus, 23)
    fx = model.forces(s, alpha, fz, 1.0)[0]
    mono = np.all(np.diff(fx) > 0)
    assert mono
    s_back = model.slip_for_fx(fx, fz, 1.0, alpha)
    np.testing.assert_allclose(s_back, s, atol=1e-9)
    # beyond the peak: the peak's slip, sign kept
    s_peak = model.slip_for_fx(np.array([-1e6, 1e6]), fz, 1.0, alpha)
    f_peak = model.forces(s_peak, alpha, fz, 1.0)[0]
    assert s_peak[0] < 0 < s_peak[1]
    grid = model.forces(S_DENSE, alpha, fz, 1.0)[0]
    assert grid.max() - 1e-9 <= f_peak[1] <= grid.max() * (1 + 1e-3)
    assert grid.min() * (1 + 1e-3) <= f_peak[0] <= grid.min() + 1e-9


def test_invalid_parameter_sets_are_rejected():
    with pytest.raises(KeyError):
        MagicFormula.from_coefficients({"PXX9": 1.0})
    with pytest.raises(ValueError):
        MagicFormula.from_coefficients({"FNOMIN": 4000.0, "PCX1": 1.6})  # PCY1 = 0


def test_bracketed_root_ends_at_adjacent_floats_and_needs_a_sign_change():
    from monitor.tires.magic_formula import bracketed_root

    r = bracketed_root(lambda x: x * x - 2.0, 0.0, 2.0)
    assert abs(r - math.sqrt(2.0)) <= math.ulp(math.sqrt(2.0))
    # the Dottie number, cos(x) = x, by its closed-form-free fixed point
    d = bracketed_root(lambda x: math.cos(x) - x, 0.0, 1.0)
    assert abs(math.cos(d) - d) < 2e-16
    assert bracketed_root(lambda x: x - 0.25, 0.25, 1.0) == 0.25  # a root on the bracket's end
    with pytest.raises(ValueError, match="no sign change"):
        bracketed_root(lambda x: x * x + 1.0, -1.0, 1.0)


def test_shape_factor_passes_the_curve_through_the_sliding_value():
    from monitor.tires.magic_formula import shape_factor_for_sliding

    k, peak, sliding, e = 20.0, 1.1, 0.8, -0.5
    c = shape_factor_for_sliding(k, peak, sliding, e, 1.0)
    bx = k / (c * peak)
    phase = c * math.atan(bx - e * (bx - math.atan(bx)))
    assert math.pi / 2 < phase < math.pi  # on the branch past the peak
    assert peak * math.sin(phase) == pytest.approx(sliding, abs=1e-14)
