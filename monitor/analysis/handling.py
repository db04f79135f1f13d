"""Handling diagram (seed 2.4.2, figs. 5.5, 5.6).

Axle characteristic: the lateral force an axle produces against its slip
angle with the excitation's longitudinal force on it, normalized. In steady
state the lateral forces split by geometry, Fyf = m ay lr / L and
Fyr = m ay lf / L, so normalizing each axle by its *static* load
(m g lr / L, m g lf / L) makes both characteristics equal ay / g at the
operating point, also when a net excitation force transfers load (with the
force-neutral b_f = 0.5 static and actual loads coincide). The small
Fxf sin(delta) term is neglected (it is second order at handling-diagram
steering angles).

Handling curve: for each ay / g up to the lower of the two axle peaks, the
slip angles that give it on the rising branches, and
alpha_r - alpha_f = delta - L / R (ISO signs; in a left turn the slip angles
are negative, so this is |alpha_f| - |alpha_r|: positive is understeer).
Where the curve's slope turns over (the rear's peak reached first) the car
shows limit oversteer.

Slip angles are magnitudes here: the characteristic is -Fy(alpha) / Fz,static
for alpha >= 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from monitor.analysis.understeer import loads_under_fx
from monitor.vehicle.axle_lateral import AxleLateral
from monitor.vehicle.params import G, VehicleParams


@dataclass(frozen=True)
class AxleCharacteristic:
    """Normalized axle characteristic: alpha [rad] (>= 0) and
    mu_y = -Fy / Fz,static [-] at axle force fx [N], load fz [N]."""

    alpha: np.ndarray
    mu_y: np.ndarray
    fx: float
    fz: float
    fz_static: float  #: the normalizing static axle load [N]
    holds_fx: np.ndarray  #: False where the axle can no longer carry fx (wheel would lock / spin)

    def _peak_index(self) -> int:
        """Index of the peak among the points where fx is still carried
        (where it no longer is the axle is past its limit anyway)."""
        held = np.flatnonzero(self.holds_fx)
        last = held[-1] if held.size and held[0] == 0 else 0
        return int(np.argmax(self.mu_y[: last + 1]))

    def peak(self) -> tuple[float, float]:
        """(alpha at the peak [rad], peak mu_y [-]) while fx is carried."""
        i = self._peak_index()
        return float(self.alpha[i]), float(self.mu_y[i])

    def alpha_for(self, level: ArrayLike) -> np.ndarray:
        """Slip angle [rad] on the rising branch giving mu_y = level (NaN above the peak)."""
        i = self._peak_index()
        a, m = self.alpha[: i + 1], self.mu_y[: i + 1]
        m = np.maximum.accumulate(m)
        level = np.asarray(level, dtype=float)
        out = np.interp(level, m, a)
        return np.where(level <= m[-1], out, np.nan)


@dataclass(frozen=True)
class HandlingCurve:
    """ay / g [-] against alpha_r - alpha_f = delta - L / R [rad]; the limit
    ay / g and which axle sets it."""

    ay_g: np.ndarray
    delta_minus_kinematic: np.ndarray
    limit_ay_g: float
    limiting_axle: str


def axle_characteristics(vehicle: VehicleParams, front: AxleLateral, rear: AxleLateral, fx_front: float, fx_rear: float,
                         mu: float, alpha_max_rad: float = np.radians(15.0), n: int = 301
                         ) -> tuple[AxleCharacteristic, AxleCharacteristic]:
    """(front, rear) characteristics with the axle forces fx_front, fx_rear
    [N] at friction mu; loads include the load transfer of the net force."""
    alpha = np.linspace(0.0, alpha_max_rad, n)
    fzf, fzr = (float(v) for v in loads_under_fx(vehicle, fx_front, fx_rear))
    fz0f, fz0r = vehicle.static_axle_loads_n()
    muf = -front.fy(alpha, fx_front, fzf, mu) / fz0f
    mur = -rear.fy(alpha, fx_rear, fzr, mu) / fz0r
    return (AxleCharacteristic(alpha, np.asarray(muf), float(fx_front), fzf, fz0f,
                               np.asarray(front.holds_fx(alpha, fx_front, fzf, mu))),
            AxleCharacteristic(alpha, np.asarray(mur), float(fx_rear), fzr, fz0r,
                               np.asarray(rear.holds_fx(alpha, fx_rear, fzr, mu))))


def handling_curve(front: AxleCharacteristic, rear: AxleCharacteristic, n: int = 200, speed_mps: float | None = None,
                   wheelbase_m: float | None = None) -> HandlingCurve:
    """The handling curve of two characteristics (module doc). With the
    speed [m/s] and wheelbase [m] given, the front requirement includes the
    longitudinal force's lateral component: Fyf cos(delta) + Fxf sin(delta)
    = m ay lr / L with delta = L ay / vx^2 + (alpha_r - alpha_f) (solved by
    fixed-point iteration); the curve then holds for that speed only."""
    pf, pr = front.peak()[1], rear.peak()[1]
    limit = min(pf, pr)
    ay = np.linspace(0.0, limit, n)
    a_r = rear.alpha_for(ay)
    x = front.alpha_for(ay) - a_r
    if speed_mps is not None:
        if wheelbase_m is None:
            raise ValueError("wheelbase_m is needed with speed_mps")
        for _ in range(6):
            delta = wheelbase_m * ay * G / speed_mps**2 + np.nan_to_num(x)
            need = (ay - front.fx * np.sin(delta) / front.fz_static) / np.cos(delta)
            x = front.alpha_for(need) - a_r
    return HandlingCurve(ay, x, float(limit), "rear" if pr < pf else "front")


@dataclass(frozen=True)
class HandlingPoints:
    """Steady states of the 5-DoF model plotted into the handling diagram:
    ay / g = vx r / g, alpha_r - alpha_f [rad] (signed), stable flag."""

    ay_g: np.ndarray
    delta_minus_kinematic: np.ndarray
    stable: np.ndarray
    converged: np.ndarray


def handling_points_5dof(model, vx: float, steer_rad: ArrayLike, torque_front_nm: float, torque_rear_nm: float,
                         mu: float) -> HandlingPoints:
    """5-DoF frozen-speed equilibria (monitor.analysis.steady_state) over
    road-wheel angles steer_rad at speed vx [m/s], as handling-diagram points."""
    from monitor.analysis.steady_state import steady_state_5dof
    from monitor.vehicle.fivedof import FiveDofInputs

    d = np.asarray(steer_rad, dtype=float)
    ss = steady_state_5dof(model, vx, FiveDofInputs(d, torque_front_nm, torque_rear_nm, mu), n=d.size)
    ev = ss.evaluation
    ay = vx * ss.r / G
    return HandlingPoints(ay, ev.alpha_r - ev.alpha_f, ss.stable, ss.converged)
