"""Properties every tire model must have, for the configured axle models of the default vehicle."""

import math

import numpy as np
import pytest

from monitor.tires.config import TireConfig
from monitor.tires.factory import MODEL_NAMES, axle_tire_models, wheel_tire_models
from monitor.vehicle.params import VehicleParams

VEHICLE = VehicleParams()
FZ = VEHICLE.static_axle_loads_n()
STIFF = ((VEHICLE.slip_stiffness_front_n, VEHICLE.cornering_stiffness_front_npr),
         (VEHICLE.slip_stiffness_rear_n, VEHICLE.cornering_stiffness_rear_npr))
CFG = TireConfig()
MODELS = {name: axle_tire_models(CFG, VEHICLE, model=name) for name in MODEL_NAMES}
SATURATING = [n for n in MODEL_NAMES if n != "linear"]
AXLE_CASES = [(name, axle) for name in MODEL_NAMES for axle in (0, 1)]
S = np.concatenate([-np.geomspace(1e-4, 1, 300)[::-1], [0.0], np.geomspace(1e-4, 1, 300)])
A = np.linspace(-math.pi / 2, math.pi / 2, 361)


def case_id(case):
    return f"{case[0]}-{'front' if case[1] == 0 else 'rear'}"


def friction_limit(name, fx, fy, fz, mu):
    """Normalized force against the model's limit: <= 1 inside it."""
    if name in ("brush", "dugoff"):
        return np.hypot(fx, fy) / (mu * fz)
    if name == "modified_dugoff":
        md = CFG.modified_dugoff
        return np.hypot(fx / (mu * md.mu_x_max * fz), fy / (mu * md.mu_y_max * fz))
    mf = CFG.magic_formula
    return np.hypot(fx / (mu * mf.peak_mu_x * fz), fy / (mu * mf.peak_mu_y * fz))


@pytest.mark.parametrize("case", AXLE_CASES, ids=case_id)
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_small_slip_slope_equals_configured_stiffness(case, mu):
    name, axle = case
    model, fz, (cx, cy) = MODELS[name][axle], FZ[axle], STIFF[axle]
    h = 1e-6
    assert (model.fx_pure(h, fz, mu) - model.fx_pure(-h, fz, mu)) / (2 * h) == pytest.approx(cx, rel=0.01)
    assert -(model.fy_pure(h, fz, mu) - model.fy_pure(-h, fz, mu)) / (2 * h) == pytest.approx(cy, rel=0.01)


@pytest.mark.parametrize("case", [c for c in AXLE_CASES if c[0] != "linear"], ids=case_id)
@pytest.mark.parametrize("mu", [0.3, 0.5, 1.0])
def test_forces_never_exceed_the_friction_limit(case, mu):
    name, axle = case
    model, fz = MODELS[name][axle], FZ[axle]
    fx, fy = model.forces(S[:, None], A[None, :], fz, mu)
    assert np.all(friction_limit(name, fx, fy, fz, mu) <= 1 + 1e-9)


@pytest.mark.parametrize("case", AXLE_CASES, ids=case_id)
def test_lateral_force_is_odd_in_alpha_and_opposes_it(case):
    name, axle = case
    model, fz = MODELS[name][axle], FZ[axle]
    a = np.linspace(1e-3, math.pi / 2, 91)[None, :]
    s = S[:, None]
    fx_p, fy_p = model.forces(s, a, fz, 0.7)
    fx_m, fy_m = model.forces(s, -a, fz, 0.7)
    np.testing.assert_allclose(fy_m, -fy_p, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(fx_m, fx_p, rtol=1e-12, atol=1e-9)
    assert np.all(fy_p < 0)


@pytest.mark.parametrize("case", AXLE_CASES, ids=case_id)
def test_longitudinal_force_follows_the_slip_ratio(case):
    name, axle = case
    model, fz = MODELS[name][axle], FZ[axle]
    fx, _ = model.forces(S[:, None], np.array([0.0, 0.05, -0.3, 1.2])[None, :], fz, 0.7)
    assert np.all(np.sign(fx) == np.sign(S)[:, None])


@pytest.mark.parametrize("name", ["linear", "brush", "dugoff"])
def test_symmetric_models_have_odd_fx_in_pure_slip(name):
    """Linear and Dugoff use |s| (traction and braking mirror); the brush's
    slips on the wheel speed make braking reach saturation at a smaller |s|."""
    model, fz = MODELS[name][0], FZ[0]
    s = np.geomspace(1e-4, 0.99, 200)
    fx_t, fx_b = model.fx_pure(s, fz, 1.0), model.fx_pure(-s, fz, 1.0)
    if name == "brush":
        assert np.all(-fx_b >= fx_t - 1e-9)
    else:
        np.testing.assert_allclose(-fx_b, fx_t, rtol=1e-12)


@pytest.mark.parametrize("case", [c for c in AXLE_CASES if c[0] != "linear"], ids=case_id)
@pytest.mark.parametrize("alpha_deg", [2.0, 5.0, 10.0])
def test_combined_slip_reduces_lateral_force(case, alpha_deg):
    """|Fy| falls as |s| grows. Brush and Dugoff define their slips with
    1 / (1 + s) (2.7) or 1 / (1 - |s|) (2.13), which lifts Fy by at most a few
    percent at small |s| before the fall; the Magic Formula falls from s = 0."""
    name, axle = case
    model, fz = MODELS[name][axle], FZ[axle]
    a = math.radians(alpha_deg)
    for side in (np.linspace(0, -1, 1001), np.linspace(0, 1, 1001)):
        fy = np.abs(model.forces(side, a, fz, 1.0)[1])
        i = int(np.argmax(fy))
        if name == "magic_formula":
            assert i == 0
        assert abs(side[i]) <= 0.03 and fy[i] <= 1.03 * fy[0]
        assert np.all(np.diff(fy[i:]) <= 1e-9)
        assert fy[-1] < 0.5 * fy[0]


@pytest.mark.parametrize("name", ["modified_dugoff", "magic_formula"])
@pytest.mark.parametrize("axle", [0, 1])
@pytest.mark.parametrize("alpha_deg", [2.0, 5.0, 10.0])
def test_both_forces_drop_near_lock(name, axle, alpha_deg):
    """Seed 2.2.4-2.2.5: past the longitudinal peak both forces fall to lock
    (checked on s = -0.7 .. -1; at 10 deg the modified Dugoff's Fx peaks
    near s = -0.55)."""
    model, fz = MODELS[name][axle], FZ[axle]
    a = math.radians(alpha_deg)
    s = np.linspace(-0.7, -1.0, 201)
    fx, fy = model.forces(s, a, fz, 1.0)
    assert np.all(np.diff(np.abs(fx)) < 0) and np.all(np.diff(np.abs(fy)) < 0)
    peak = np.abs(model.forces(S[S < 0], a, fz, 1.0)[0]).max()
    assert abs(fx[-1]) < 0.99 * peak


@pytest.mark.parametrize("name", ["brush", "dugoff"])
def test_brush_and_dugoff_do_not_drop_at_lock(name):
    """Seed 2.2.2-2.2.3: no peak; the longitudinal force saturates at mu Fz."""
    model, fz = MODELS[name][0], FZ[0]
    fx = -model.fx_pure(np.linspace(0, -1, 501), fz, 1.0)
    assert np.all(np.diff(fx) >= -1e-9)
    assert fx[-1] == pytest.approx(fz, rel=1e-6)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_standstill_lock_and_degenerate_inputs_are_finite(name):
    model, fz = MODELS[name][1], FZ[1]
    s = np.array([-1.0, -1.0, 1.0, 1.0, 0.0, -3.0, 3.0, 0.0])
    a = np.array([0.0, math.pi / 2, 0.0, -math.pi / 2, 0.0, 2.0, -2.0, math.pi / 2])
    for z, mu in ((fz, 1.0), (fz, 0.05), (0.0, 1.0), (-50.0, 1.0), (fz, 0.0)):
        fx, fy = model.forces(s, a, z, mu)
        assert np.all(np.isfinite(fx)) and np.all(np.isfinite(fy))
        if z <= 0:
            assert np.all(fx == 0) and np.all(fy == 0)
    assert tuple(map(float, model.forces(0.0, 0.0, fz, 1.0))) == (0.0, 0.0)  # standstill: s = alpha = 0


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_wheel_model_is_half_the_axle_at_half_the_load(name):
    wheels = wheel_tire_models(CFG, VEHICLE, model=name)
    s, a = S[::20, None], A[None, ::20]
    for axle in (0, 1):
        fw = np.array(wheels[axle].forces(s, a, FZ[axle] / 2, 0.6))
        fa = np.array(MODELS[name][axle].forces(s, a, FZ[axle], 0.6))
        np.testing.assert_allclose(2 * fw, fa, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("case", [c for c in AXLE_CASES if c[0] != "linear"], ids=case_id)
@pytest.mark.parametrize("alpha", [0.0, 0.06])
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_slip_for_fx_round_trips(case, alpha, mu):
    name, axle = case
    model, fz = MODELS[name][axle], FZ[axle]
    s_minus, s_plus = model.slip_for_fx(np.array([-1e7, 1e7]), fz, mu, alpha)
    f_minus, f_plus = model.forces(np.array([s_minus, s_plus]), alpha, fz, mu)[0]
    grid = model.forces(S, alpha, fz, mu)[0]
    assert f_plus >= grid.max() - 1e-6 * fz and f_minus <= grid.min() + 1e-6 * fz
    fx = np.linspace(0.999 * f_minus, 0.999 * f_plus, 41)
    s = model.slip_for_fx(fx, fz, mu, alpha)
    assert np.all((s >= s_minus) & (s <= s_plus))
    np.testing.assert_allclose(model.forces(s, alpha, fz, mu)[0], fx, rtol=1e-7, atol=1e-6 * fz)
    assert np.all(np.diff(s) > 0)  # the stable branch is monotone


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_slip_for_fx_of_unknown_or_unloaded_inputs(name):
    """Unknown inputs give an unknown slip (NaN), never a plausible number;
    a tire that carries no force (Fz <= 0 or mu <= 0) rolls freely (s = 0),
    it is not reported as a locked wheel. Valid neighbours are unaffected."""
    model, fz = MODELS[name][1], FZ[1]
    nan = math.nan
    fx = np.array([nan, 1000.0, 1000.0, 1000.0, 1000.0, -1000.0, 0.0, 800.0])
    z = np.array([fz, nan, fz, fz, 0.0, -10.0, 0.0, fz])
    mu = np.array([1.0, 1.0, nan, 1.0, 1.0, 1.0, 0.0, 1.0])
    alpha = np.array([0.0, 0.0, 0.0, nan, 0.0, 0.0, 0.05, 0.02])
    s = model.slip_for_fx(fx, z, mu, alpha)
    assert np.all(np.isnan(s[:4]))
    np.testing.assert_array_equal(s[4:7], 0.0)
    assert s[7] == pytest.approx(float(model.slip_for_fx(800.0, fz, 1.0, 0.02)), abs=1e-12)
    np.testing.assert_allclose(model.forces(s[7], 0.02, fz, 1.0)[0], 800.0, rtol=1e-7)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_unknown_load_or_friction_gives_unknown_forces(name):
    """A NaN load or friction is unknown, not 'no load': the forces are NaN
    (0 is reserved for Fz <= 0 / mu <= 0, a tire that carries nothing)."""
    model, fz = MODELS[name][0], FZ[0]
    for z, mu in ((math.nan, 1.0), (fz, math.nan), (math.nan, math.nan)):
        fx, fy = model.forces(np.array([0.05, -1.0]), np.array([0.02, 0.3]), z, mu)
        assert np.all(np.isnan(fx)) and np.all(np.isnan(fy)), (z, mu)
    fx, fy = model.forces(0.05, 0.02, np.array([fz, math.nan]), 1.0)
    assert np.isfinite(fx[0]) and np.isfinite(fy[0]) and np.isnan(fx[1]) and np.isnan(fy[1])
