"""Stability-region lookup monitor (seed 6.1.6-6.1.8).

The monitor asks a region lookup (implemented in monitor.regions) whether the
state (beta, r) lies inside the conservative stable region for the inputs
(mu, vx, delta_sw, T, b_f), and by what margin. The excitation T and b_f come
from the estimated axle torques once the excitation runs, or from the request
before it starts (:func:`excitation_from_axle_torques`,
:func:`excitation_from_request`).

Fail-safe: unknown inputs (NaN), no lookup configured, or inputs outside the
table all mean "not stable".
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

_NAN = math.nan


@runtime_checkable
class LookupResultLike(Protocol):
    """What a region query answers (monitor.regions.LookupResult)."""

    @property
    def inside(self) -> bool:
        """(beta, r) inside the conservative region."""

    @property
    def margin(self) -> float:
        """Signed normalized distance to the boundary, > 0 inside."""

    @property
    def cell(self) -> tuple[tuple[int, int], ...] | None:
        """Grid cell used; None when the inputs are outside the table."""

    @property
    def reason(self) -> str:
        """Explanation, e.g. why no region was found."""

    @property
    def input_side(self) -> bool:
        """Not inside because of the inputs' cell: no region for the inputs, or
        a corner of their cell without a stable equilibrium."""


class RegionLookupLike(Protocol):
    """The region lookup the monitor needs (monitor.regions.RegionLookup)."""

    def query(
        self,
        mu: float,
        vx_mps: float,
        steer_wheel_rad: float,
        torque_nm: float,
        bias_front: float,
        beta_rad: float,
        r_radps: float,
    ) -> LookupResultLike: ...


def excitation_from_axle_torques(front_net_nm: float, rear_brake_nm: float) -> tuple[float, float]:
    """(T [Nm], b_f [-]) of a running excitation from the estimated axle torques
    (T = |front added| + |rear added|, front +b_f T, rear
    -(1 - b_f) T): the front net torque the excitation adds (the pipeline
    passes it net of the driver's torque before the excitation) counts when
    positive, the rear brake torque as the rear's part. b_f = 0.5 when T = 0."""
    if not (front_net_nm == front_net_nm and rear_brake_nm == rear_brake_nm):
        return _NAN, _NAN
    tf = front_net_nm if front_net_nm > 0.0 else 0.0
    tr = rear_brake_nm if rear_brake_nm > 0.0 else 0.0
    t = tf + tr
    return t, (tf / t if t > 0.0 else 0.5)


def excitation_from_request(
    torque_nm: float, bias: float, front_nm: float = _NAN, rear_nm: float = _NAN
) -> tuple[float, float]:
    """(T [Nm], b_f [-]) from the request: requested_torque and requested_bias,
    or (when those are not usable) derived from requested front / rear axle
    torques (rear braking given negative or as a magnitude)."""
    if torque_nm == torque_nm and bias == bias:
        return torque_nm, bias
    if front_nm == front_nm and rear_nm == rear_nm:
        tf, tr = abs(front_nm), abs(rear_nm)
        t = tf + tr
        return t, (tf / t if t > 0.0 else 0.5)
    return _NAN, _NAN


class LookupMonitor:
    """Per-cycle region lookup: ``stable``, ``margin``, ``cell``, ``in_table``
    and ``input_side``: the answer is "not stable" because of the inputs'
    cell (no region for them, or a corner of their cell without a stable
    equilibrium), not because the state lies outside an existing region."""

    __slots__ = ("lookup", "stable", "margin", "cell", "in_table", "input_side", "reason", "torque_nm",
                 "bias_front")

    def __init__(self, lookup: RegionLookupLike | None):
        self.lookup = lookup
        self.stable = False
        self.margin = _NAN
        self.cell: tuple[tuple[int, int], ...] | None = None
        self.in_table = False
        self.input_side = False
        self.reason = "no_lookup"
        self.torque_nm = _NAN
        self.bias_front = _NAN

    def update(self, mu: float, vx_mps: float, steer_wheel_rad: float, torque_nm: float,
               bias_front: float, beta_rad: float, r_radps: float) -> bool:
        """Query the region; returns ``stable``. Any non-finite input, a
        missing lookup or a non-finite answer gives stable = False."""
        self.torque_nm, self.bias_front = torque_nm, bias_front
        self.cell = None
        self.in_table = False
        self.input_side = False
        self.stable = False
        self.margin = _NAN
        if self.lookup is None:
            self.reason = "no_lookup"
            return False
        isf = math.isfinite
        if not (isf(mu) and isf(vx_mps) and isf(steer_wheel_rad) and isf(torque_nm) and isf(bias_front)
                and isf(beta_rad) and isf(r_radps)):
            self.reason = "input_unknown"
            return False
        res = self.lookup.query(mu, vx_mps, steer_wheel_rad, torque_nm, bias_front, beta_rad, r_radps)
        margin = float(res.margin)
        self.cell = res.cell
        self.in_table = res.cell is not None
        self.reason = str(res.reason)
        self.margin = margin
        self.stable = bool(res.inside) and self.in_table and math.isfinite(margin)
        self.input_side = bool(res.input_side)
        return self.stable
