"""Shared setup of the vehicle and analysis tests (tests/test_vehicle_*,
tests/test_analysis_*): the default car of config/default.yaml, its Magic
Formula axle tires and its 5-DoF model as module-scoped fixtures, and the
unit helpers. A test module imports the fixtures it uses by name."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import ArrayLike

from monitor.tires.config import TireConfig
from monitor.tires.factory import axle_tire_models
from monitor.vehicle.fivedof import FiveDofModel
from monitor.vehicle.params import VehicleParams

KMH = 1 / 3.6  #: km/h -> m/s


def road_wheel(vehicle: VehicleParams, steer_deg: ArrayLike):
    """Road-wheel angle [rad] for a steering-wheel angle [deg]."""
    return np.radians(steer_deg) / vehicle.steering_ratio


@pytest.fixture(scope="module")
def vehicle() -> VehicleParams:
    """The default car."""
    return VehicleParams()


@pytest.fixture(scope="module")
def tires(vehicle):
    """(front, rear) Magic Formula axle models of the default config."""
    return axle_tire_models(TireConfig(), vehicle)


@pytest.fixture(scope="module")
def model(vehicle, tires) -> FiveDofModel:
    """5-DoF model of the default car on its Magic Formula axle tires."""
    return FiveDofModel(vehicle, *tires)
