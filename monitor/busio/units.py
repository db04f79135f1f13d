"""Unit conversion at the CAN edge: database units -> SI.

A database signal's physical value (after the DBC factor/offset) is in the
unit its database states, e.g. km/h, rpm, deg, deg/s, bar, g or %.
:func:`conversion` returns the affine map ``si = a * value + b`` into the SI
unit of a canonical signal, or raises ``ValueError`` when the dimensions do
not match. One special case couples two dimensions: a wheel speed given as a
linear speed (km/h, m/s, mph) becomes a spin rate [rad/s] by dividing by the
effective rolling radius Re (omega = v / Re).
"""

from __future__ import annotations

import math

STANDARD_GRAVITY = 9.80665  #: [m/s^2], for accelerations stated in g

#: unit spelling (lower case, spaces removed) -> (dimension, factor to SI, offset to SI)
_UNITS: dict[str, tuple[str, float, float]] = {}


def _add(dimension: str, factor: float, *names: str, offset: float = 0.0) -> None:
    for name in names:
        _UNITS[name] = (dimension, factor, offset)


_add("-", 1.0, "-", "", "1", "ratio", "bool", "boolean", "enum", "counter", "mu", "none")
_add("-", 0.01, "%", "percent", "pct")
_add("-", 1e-3, "permille", "\u2030")
_add("rad", 1.0, "rad", "radian", "radians")
_add("rad", math.pi / 180.0, "deg", "degree", "degrees", "\u00b0")
_add("rad", 1e-3, "mrad")
_add("rad/s", 1.0, "rad/s", "rad/sec", "radps")
_add("rad/s", math.pi / 180.0, "deg/s", "deg/sec", "degree/s", "degrees/s", "degps", "\u00b0/s")
_add("rad/s", 2.0 * math.pi / 60.0, "rpm", "1/min", "u/min", "rev/min", "min^-1", "min-1")
_add("rad/s", 2.0 * math.pi, "rev/s", "rps", "hz_rot")
_add("m/s", 1.0, "m/s", "mps", "m/sec")
_add("m/s", 1.0 / 3.6, "km/h", "kph", "kmh", "km/hr", "kmph")
_add("m/s", 0.44704, "mph")
_add("m/s^2", 1.0, "m/s^2", "m/s2", "m/s\u00b2", "m/s/s", "m/sec^2", "mps2")
_add("m/s^2", STANDARD_GRAVITY, "g")
_add("m/s^2", STANDARD_GRAVITY * 1e-3, "mg")
_add("Nm", 1.0, "nm", "n.m", "n*m", "newtonmeter", "newton-meter")
_add("Nm", 1e3, "knm")
_add("Nm", 10.0, "danm")
_add("Pa", 1.0, "pa")
_add("Pa", 1e2, "hpa", "mbar")
_add("Pa", 1e3, "kpa")
_add("Pa", 1e6, "mpa")
_add("Pa", 1e5, "bar")
_add("Pa", 6894.757293168, "psi")
_add("m", 1.0, "m")
_add("m", 1e-3, "mm")
_add("m", 1e-2, "cm")
_add("m", 1e3, "km")
_add("s", 1.0, "s", "sec")
_add("s", 1e-3, "ms")
_add("s", 1e-6, "us")
_add("N", 1.0, "n")
_add("N", 1e3, "kn")
_add("K", 1.0, "k")
_add("K", 1.0, "degc", "\u00b0c", "c", offset=273.15)

#: SI unit strings as used in monitor.busio.signals.CANONICAL_SIGNALS -> dimension
_SI_DIMENSION = {"-": "-", "rad": "rad", "rad/s": "rad/s", "m/s": "m/s", "m/s^2": "m/s^2",
                 "Nm": "Nm", "Pa": "Pa", "m": "m", "s": "s", "N": "N", "K": "K"}


def _key(unit: str) -> str:
    return unit.strip().lower().replace(" ", "")


def dimension_of(unit: str) -> str:
    """SI unit of the dimension of ``unit`` (e.g. 'km/h' -> 'm/s')."""
    try:
        return _UNITS[_key(unit)][0]
    except KeyError:
        raise ValueError(f"unknown unit {unit!r}; known: {', '.join(sorted(known_units()))}") from None


def known_units() -> list[str]:
    return sorted(k for k in _UNITS if k)


def conversion(source_unit: str, si_unit: str, *, wheel_radius_m: float | None = None) -> tuple[float, float]:
    """(a, b) with ``si = a * value + b`` from ``source_unit`` to ``si_unit``.

    A linear speed converts to a spin rate [rad/s] only when the wheel radius
    [m] is given (omega = v / Re). Raises ``ValueError`` for unknown units or
    mismatched dimensions.
    """
    if si_unit not in _SI_DIMENSION:
        raise ValueError(f"unknown SI unit {si_unit!r}")
    dim, factor, offset = _UNITS.get(_key(source_unit), (None, 0.0, 0.0))
    if dim is None:
        raise ValueError(f"unknown unit {source_unit!r}")
    target = _SI_DIMENSION[si_unit]
    if dim == target:
        return factor, offset
    if dim == "m/s" and target == "rad/s":
        if wheel_radius_m is None or not wheel_radius_m > 0:
            raise ValueError("a linear wheel speed needs vehicle.wheel_radius_m > 0 to become a spin rate")
        return factor / wheel_radius_m, offset / wheel_radius_m
    raise ValueError(f"unit {source_unit!r} is a {dim} quantity, cannot convert to {si_unit}")
