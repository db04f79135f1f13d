"""Linear tire model (seed eq. 2.2) and the factory's stiffness/load contract."""

import numpy as np
import pytest

from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models, wheel_tire_models
from monitor.vehicle.params import VehicleParams

VEHICLE = VehicleParams()
FZ = VEHICLE.static_axle_loads_n()


def test_linear_forces_are_stiffness_times_slip_at_the_static_load():
    front, rear = axle_tire_models(TireConfig(model="linear"), VEHICLE)
    s = np.array([-0.3, 0.0, 0.02, 0.5])
    a = np.array([0.1, -0.05, 0.0, 0.2])
    fx, fy = front.forces(s, a, FZ[0], 0.3)
    np.testing.assert_allclose(fx, VEHICLE.slip_stiffness_front_n * s, rtol=1e-12)
    np.testing.assert_allclose(fy, -VEHICLE.cornering_stiffness_front_npr * a, rtol=1e-12)
    fx, fy = rear.forces(s, a, FZ[1], 1.0)
    np.testing.assert_allclose(fx, VEHICLE.slip_stiffness_rear_n * s, rtol=1e-12)
    np.testing.assert_allclose(fy, -VEHICLE.cornering_stiffness_rear_npr * a, rtol=1e-12)


def test_linear_stiffness_scales_with_load_and_wheels_take_half():
    (front, _), (wheel, _) = axle_tire_models(TireConfig(model="linear"), VEHICLE), wheel_tire_models(TireConfig(model="linear"), VEHICLE)
    assert front.slip_stiffness(2 * FZ[0]) == pytest.approx(2 * VEHICLE.slip_stiffness_front_n, rel=1e-9)
    assert wheel.cornering_stiffness(FZ[0] / 2) == pytest.approx(VEHICLE.cornering_stiffness_front_npr / 2, rel=1e-9)
    assert front.forces(0.1, 0.1, 0.0, 1.0) == (0.0, 0.0)


def test_linear_inverse_is_closed_form_and_clipped():
    front, _ = axle_tire_models(TireConfig(model="linear"), VEHICLE)
    fx = np.array([-1e7, -2000.0, 0.0, 3000.0, 1e7])
    s = front.slip_for_fx(fx, FZ[0], 1.0)
    np.testing.assert_allclose(s[1:4], fx[1:4] / VEHICLE.slip_stiffness_front_n, rtol=1e-12)
    assert s[0] == -1.0 and s[-1] == 1.0
    np.testing.assert_allclose(front.fx_pure(s[1:4], FZ[0], 1.0), fx[1:4], rtol=1e-12)


def test_unknown_model_name_is_an_error():
    with pytest.raises(ValueError, match="unknown tire model"):
        axle_tire_models(TireConfig(), VEHICLE, model="fiala")
