"""Unit conversion at the CAN edge (database units -> SI)."""

import math

import pytest

from monitor.busio import units


@pytest.mark.parametrize(
    "unit, si, value, expected",
    [
        ("km/h", "m/s", 36.0, 10.0),
        ("kph", "m/s", 36.0, 10.0),
        ("mph", "m/s", 1.0, 0.44704),
        ("deg", "rad", 180.0, math.pi),
        ("Deg", "rad", 90.0, math.pi / 2),
        ("deg/s", "rad/s", 360.0, 2 * math.pi),
        ("rpm", "rad/s", 60.0, 2 * math.pi),
        ("bar", "Pa", 1.0, 1e5),
        ("Bar", "Pa", 2.5, 2.5e5),
        ("kPa", "Pa", 1.0, 1e3),
        ("g", "m/s^2", 1.0, 9.80665),
        ("m/s^2", "m/s^2", 3.0, 3.0),
        ("%", "-", 50.0, 0.5),
        ("-", "-", 0.7, 0.7),
        ("Nm", "Nm", 12.0, 12.0),
        ("kNm", "Nm", 1.0, 1000.0),
    ],
)
def test_conversions(unit, si, value, expected):
    a, b = units.conversion(unit, si)
    assert a * value + b == pytest.approx(expected)


def test_wheel_speed_kmh_to_spin_rate_needs_radius():
    # omega = v / Re: 72 km/h = 20 m/s on Re = 0.32 m -> 62.5 rad/s
    a, b = units.conversion("km/h", "rad/s", wheel_radius_m=0.32)
    assert a * 72.0 + b == pytest.approx(62.5)
    with pytest.raises(ValueError, match="wheel_radius"):
        units.conversion("km/h", "rad/s")


@pytest.mark.parametrize("unit, si", [("bar", "rad/s"), ("deg", "m/s"), ("Nm", "-"), ("furlong", "m")])
def test_mismatched_or_unknown_units_raise(unit, si):
    with pytest.raises(ValueError):
        units.conversion(unit, si)


def test_dimension_of():
    assert units.dimension_of("km/h") == "m/s"
    assert units.dimension_of("%") == "-"
