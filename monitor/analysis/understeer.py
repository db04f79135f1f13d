"""Understeer gradient, characteristic and critical speed, and the effect of
axle longitudinal force on them through the effective cornering stiffness
(seed chapter 4, figs. 4.6, 4.9, 4.10).

Linear 2-DoF model (SI; K_us in rad per m/s^2):

    K_us = (m / L) (lr / Cf - lf / Cr)
    yaw-rate gain r / delta = vx / (L + K_us vx^2)
    characteristic speed sqrt(L / K_us) (K_us > 0),
    critical speed sqrt(-L / K_us) (K_us < 0; above it the model is unstable).

Under a longitudinal force Fx an axle's effective cornering stiffness is
dFy/dalpha at alpha = 0 with Fx held (:mod:`monitor.vehicle.axle_lateral`):

* friction circle: C_eff = C sqrt(1 - (Fx / (mu Fz))^2);
* brush (parabolic pressure, stiffnesses Cx, Cy, the anisotropic brush of
  monitor.tires.brush; seed 2.3-2.11): with q = w Re / v, sigma_x the
  wheel-speed slip and lam = Cx |sigma_x| / (3 mu Fz),
  C_eff = (Cy (1 - lam)^2 + mu Fz lam^2 (3 - 2 lam) / |sigma_x|) / q for
  lam < 1, and mu Fz / |q sigma_x| (full sliding) beyond; the slip for a
  given Fx inverts Fx = mu Fz (1 - (1 - lam)^3) sign(sigma_x) in closed form
  (seed fig. 4.9);
* any tire model numerically (TireAxle).

Stiffnesses are proportional to load (C = C0 Fz / Fz0, as the tire factory
builds them); axle loads follow the longitudinal load transfer of the net
force, ax = (Fxf + Fxr) / m, as in the 5-DoF model. The lateral force
distribution in steady state is set by geometry (Fyf / Fyr = lr / lf), so
K_us keeps the geometric lf, lr with the effective stiffnesses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from monitor.vehicle.axle_lateral import AxleLateral, FrictionCircleAxle, TireAxle
from monitor.vehicle.equations import axle_loads
from monitor.vehicle.params import G, VehicleParams


# ------------------------------------------------------------ linear model
def understeer_gradient(vehicle: VehicleParams, cf: ArrayLike | None = None, cr: ArrayLike | None = None) -> np.ndarray:
    """K_us = (m / L) (lr / Cf - lf / Cr) [rad/(m/s^2)]; Cf, Cr [N/rad]
    default to the vehicle's axle cornering stiffnesses."""
    cf = vehicle.cornering_stiffness_front_npr if cf is None else np.asarray(cf, dtype=float)
    cr = vehicle.cornering_stiffness_rear_npr if cr is None else np.asarray(cr, dtype=float)
    with np.errstate(divide="ignore"):
        return np.asarray(vehicle.mass_kg / vehicle.wheelbase_m * (vehicle.lr_m / cf - vehicle.lf_m / cr))


def characteristic_speed(k_us: ArrayLike, wheelbase_m: float) -> np.ndarray:
    """sqrt(L / K_us) [m/s] where K_us > 0 (understeer), NaN elsewhere."""
    k = np.asarray(k_us, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(k > 0, np.sqrt(wheelbase_m / k), np.nan)


def critical_speed(k_us: ArrayLike, wheelbase_m: float) -> np.ndarray:
    """sqrt(-L / K_us) [m/s] where K_us < 0 (oversteer), NaN elsewhere."""
    k = np.asarray(k_us, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(k < 0, np.sqrt(-wheelbase_m / k), np.nan)


def yaw_rate_gain(vehicle: VehicleParams, vx: ArrayLike, k_us: ArrayLike | None = None) -> np.ndarray:
    """Steady-state r / delta = vx / (L + K_us vx^2) [1/s] of the linear model."""
    k = understeer_gradient(vehicle) if k_us is None else np.asarray(k_us, dtype=float)
    vx = np.asarray(vx, dtype=float)
    return vx / (vehicle.wheelbase_m + k * vx * vx)


def linear_state_matrix(vehicle: VehicleParams, vx: ArrayLike, cf: ArrayLike | None = None,
                        cr: ArrayLike | None = None) -> np.ndarray:
    """A (..., 2, 2) of the linear 2-DoF model in (vy, r):
    [[-(Cf+Cr)/(m vx), -(lf Cf - lr Cr)/(m vx) - vx],
     [-(lf Cf - lr Cr)/(Iz vx), -(lf^2 Cf + lr^2 Cr)/(Iz vx)]]."""
    v = vehicle
    cf = v.cornering_stiffness_front_npr if cf is None else np.asarray(cf, dtype=float)
    cr = v.cornering_stiffness_rear_npr if cr is None else np.asarray(cr, dtype=float)
    vx, cf, cr = np.broadcast_arrays(np.asarray(vx, dtype=float), cf, cr)
    m, iz, a, b = v.mass_kg, v.yaw_inertia_kgm2, v.lf_m, v.lr_m
    out = np.empty(vx.shape + (2, 2))
    out[..., 0, 0] = -(cf + cr) / (m * vx)
    out[..., 0, 1] = -(a * cf - b * cr) / (m * vx) - vx
    out[..., 1, 0] = -(a * cf - b * cr) / (iz * vx)
    out[..., 1, 1] = -(a * a * cf + b * b * cr) / (iz * vx)
    return out


# ---------------------------------------------- cornering stiffness under Fx
def friction_circle_cornering_stiffness(fx: ArrayLike, fz: ArrayLike, mu: ArrayLike, stiffness: ArrayLike) -> np.ndarray:
    """C sqrt(1 - (Fx / (mu Fz))^2) [N/rad], 0 beyond the friction limit."""
    fx, fz, mu, c = (np.asarray(a, dtype=float) for a in (fx, fz, mu, stiffness))
    u = fx / (mu * fz)
    return c * np.sqrt(np.clip(1.0 - u * u, 0.0, 1.0))


def brush_slip_for_fx(fx: ArrayLike, fz: ArrayLike, mu: ArrayLike, slip_stiffness: ArrayLike) -> np.ndarray:
    """Slip ratio s [-] (seed eq. 2.1) of the pure-slip brush for the force
    fx [N] (inverse brush, seed fig. 4.9): lam = 1 - (1 - |Fx| / mu Fz)^(1/3),
    sigma_x = sign(Fx) 3 mu Fz lam / Cx, s = sigma_x (traction) or
    sigma_x / (1 - sigma_x) (braking). |Fx| >= mu Fz gives the slip where the
    whole patch slides (lam = 1)."""
    fx, fz, mu, cx = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (fx, fz, mu, slip_stiffness)))
    u = np.clip(np.abs(fx) / (mu * fz), 0.0, 1.0)
    lam = 1.0 - np.cbrt(1.0 - u)
    sigma = np.sign(fx) * 3.0 * mu * fz * lam / cx
    return np.where(sigma >= 0, sigma, sigma / (1.0 - sigma))


def brush_wheel_slip(s: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(sigma_x, q) for slip ratio s: q = w Re / v, sigma_x = (q - 1) / q."""
    sc = np.clip(np.asarray(s, dtype=float), -1.0, 1.0 - 1e-12)
    q = np.where(sc >= 0, 1.0 / (1.0 - sc), 1.0 + sc)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.where(q > 0, (q - 1.0) / q, -np.inf)
    return sigma, q


def brush_cornering_stiffness(s: ArrayLike, fz: ArrayLike, mu: ArrayLike, slip_stiffness: ArrayLike,
                              cornering_stiffness: ArrayLike) -> np.ndarray:
    """Effective cornering stiffness [N/rad] of the brush at slip ratio s
    (closed form of the module doc; seed fig. 4.6)."""
    s, fz, mu, cx, cy = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (s, fz, mu, slip_stiffness, cornering_stiffness)))
    sigma, q = brush_wheel_slip(s)
    mufz = mu * fz
    abs_sigma = np.abs(sigma)
    lam = cx * abs_sigma / (3.0 * mufz)
    with np.errstate(divide="ignore", invalid="ignore"):
        sliding_part = np.where(abs_sigma > 0, mufz * lam * lam * (3.0 - 2.0 * lam) / abs_sigma, 0.0)
        partial = (cy * (1.0 - lam) ** 2 + sliding_part) / q
        full = np.where(q * abs_sigma > 0, mufz / (q * abs_sigma), np.inf)
    return np.where(lam < 1.0, partial, full)


# --------------------------------------------------- K_us under axle forces
def loads_under_fx(vehicle: VehicleParams, fx_front: ArrayLike, fx_rear: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Axle loads [N] with the load transfer of ax = (Fxf + Fxr) / m."""
    v = vehicle
    fxf, fxr = np.broadcast_arrays(np.asarray(fx_front, dtype=float), np.asarray(fx_rear, dtype=float))
    fz0f, fz0r = v.static_axle_loads_n()
    return axle_loads((fxf + fxr) / v.mass_kg, v.mass_kg, v.lf_m, v.lr_m, v.cog_height_m, G, 0.05 * fz0f, 0.05 * fz0r)


def effective_cornering_stiffness(vehicle: VehicleParams, fx_front: ArrayLike, fx_rear: ArrayLike, mu: ArrayLike,
                                  method: str | tuple[AxleLateral, AxleLateral] = "brush") -> tuple[np.ndarray, np.ndarray]:
    """(Cf_eff, Cr_eff) [N/rad] under the axle forces [N] at friction mu.
    method: "brush" or "friction_circle" (closed forms with the vehicle's
    stiffnesses, proportional to load) or a (front, rear) AxleLateral pair."""
    v = vehicle
    fxf, fxr, mu = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (fx_front, fx_rear, mu)))
    fzf, fzr = loads_under_fx(v, fxf, fxr)
    fz0f, fz0r = v.static_axle_loads_n()
    cyf = v.cornering_stiffness_front_npr * fzf / fz0f
    cyr = v.cornering_stiffness_rear_npr * fzr / fz0r
    if method == "friction_circle":
        return (friction_circle_cornering_stiffness(fxf, fzf, mu, cyf),
                friction_circle_cornering_stiffness(fxr, fzr, mu, cyr))
    if method == "brush":
        cxf = v.slip_stiffness_front_n * fzf / fz0f
        cxr = v.slip_stiffness_rear_n * fzr / fz0r
        sf = brush_slip_for_fx(fxf, fzf, mu, cxf)
        sr = brush_slip_for_fx(fxr, fzr, mu, cxr)
        return brush_cornering_stiffness(sf, fzf, mu, cxf, cyf), brush_cornering_stiffness(sr, fzr, mu, cxr, cyr)
    if isinstance(method, tuple):
        front, rear = method
        return front.cornering_stiffness(fxf, fzf, mu), rear.cornering_stiffness(fxr, fzr, mu)
    raise ValueError(f"unknown method {method!r}; expected 'brush', 'friction_circle' or (front, rear) AxleLateral")


def understeer_under_fx(vehicle: VehicleParams, fx_front: ArrayLike, fx_rear: ArrayLike, mu: ArrayLike,
                        method: str | tuple[AxleLateral, AxleLateral] = "brush") -> np.ndarray:
    """K_us [rad/(m/s^2)] with the effective cornering stiffnesses under the
    axle forces (module doc). An axle at its friction limit has C_eff = 0:
    K_us = -inf (rear) or +inf (front)."""
    cf, cr = effective_cornering_stiffness(vehicle, fx_front, fx_rear, mu, method)
    return understeer_gradient(vehicle, cf, cr)


@dataclass(frozen=True)
class KusSweep:
    """K_us against rear-axle Fx at one mu (seed fig. 4.10), SI units.

    fx_rear [N] (<= 0: braking), fx_front [N] (the excitation's front force),
    k_us [rad/(m/s^2)]; fx_oversteer: the rear Fx where K_us crosses 0;
    fx_critical: where the critical speed falls to test_speed_mps (K_us =
    -L / v^2). NaN when not reached within the sweep."""

    mu: float
    fx_rear: np.ndarray
    fx_front: np.ndarray
    k_us: np.ndarray
    test_speed_mps: float
    fx_oversteer: float
    fx_critical: float


def sweep_understeer_rear_fx(vehicle: VehicleParams, mu: float, test_speed_mps: float, *, front: str = "neutral",
                             method: str | tuple[AxleLateral, AxleLateral] = "brush", n: int = 400,
                             fx_min_fraction: float = 0.999) -> KusSweep:
    """K_us over rear braking forces from 0 to fx_min_fraction of the rear
    axle's friction limit mu Fzr. front: "neutral" (front force = -rear, the
    force-neutral excitation b_f = 0.5) or "zero" (rear braking alone, with
    its load transfer). The two marked forces are found by bisection on the
    monotone K_us(Fx) curve."""
    if front not in ("neutral", "zero"):
        raise ValueError(f"front must be 'neutral' or 'zero', got {front!r}")
    _, fzr0 = vehicle.static_axle_loads_n()
    L = vehicle.wheelbase_m

    def kus(fxr):
        fxr = np.asarray(fxr, dtype=float)
        fxf = -fxr if front == "neutral" else np.zeros_like(fxr)
        return understeer_under_fx(vehicle, fxf, fxr, mu, method)

    # the rear limit shrinks with the load transfer of rear-only braking; find it
    limit = mu * fzr0
    if front == "zero":
        for _ in range(60):  # fixed point: |Fx| = mu Fzr(Fx)
            limit = float(mu * loads_under_fx(vehicle, 0.0, -limit)[1])
    fx = -np.linspace(0.0, fx_min_fraction * float(limit), n)
    k = kus(fx)

    def crossing(target: float) -> float:
        above = k > target
        if not above[0] or above[-1]:
            return float("nan")
        i = int(np.argmin(above))  # first index at or below the target
        lo, hi = fx[i - 1], fx[i]  # K(lo) > target >= K(hi); fx decreasing
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if kus(mid) > target:
                lo = mid
            else:
                hi = mid
        return float(0.5 * (lo + hi))

    fxf = -fx if front == "neutral" else np.zeros_like(fx)
    return KusSweep(float(mu), fx, fxf, k, float(test_speed_mps), crossing(0.0),
                    crossing(-L / test_speed_mps**2))


def tire_axles(front_tire, rear_tire) -> tuple[TireAxle, TireAxle]:
    """(front, rear) TireAxle pair for the ``method`` argument."""
    return TireAxle(front_tire), TireAxle(rear_tire)


def friction_circle_axles(vehicle: VehicleParams) -> tuple[FrictionCircleAxle, FrictionCircleAxle]:
    """The friction-circle axle models of the vehicle (stiffness at the static loads)."""
    fzf, fzr = vehicle.static_axle_loads_n()
    return (FrictionCircleAxle(vehicle.cornering_stiffness_front_npr, fzf),
            FrictionCircleAxle(vehicle.cornering_stiffness_rear_npr, fzr))
