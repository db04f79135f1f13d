"""The ``table`` config section: the stability-region grid and the
phase-portrait classification settings."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from monitor.config.schema import field


@dataclass(frozen=True)
class RegionGrid:
    """Input grid of the region table (replaces seed tables 5.1, 5.2).
    Units are those of the key names; converted to SI by the builder.

    ``axes`` picks the input axes (monitor.regions.axes): ``utilization``
    (mu, speed, lateral_utilization, rear_utilization, front_utilization;
    the default) or ``excitation`` (mu, speed, steer_deg, torque_nm,
    bias_front). The keys of the other kind are not used.

    ``state_scaling`` scales the initial-state grid of each condition:

    * ``mu``: beta and r with its mu. The phase portrait of the model is
      self-similar in mu (with the Magic Formula's peak D = mu Fz and its
      stiffness BCD independent of mu, the force at slip s on friction mu is
      mu times the force at s / mu on friction 1, so beta, r, the slips and
      the forces all scale with mu at a given speed and utilization), and a
      state (beta, r) on friction mu is compared in the coordinates
      (beta / mu, r / mu) with every bounding condition.
    * ``mu_speed`` (the default): beta with mu, r with mu g / vx, the yaw
      rate at which the tires' whole friction turns the car (ay = vx r =
      mu g). A condition at speed vx has r0 nodes mu v_ref / vx times the
      stored ones (v_ref: ``state_reference_speed_kmh``), and a state is
      compared in (beta / mu, r vx / (mu v_ref)). At a given lateral
      utilization the steady state, r = u_y mu g / vx, then sits at the same
      stored yaw rate at every speed, so the corners at neighbouring speeds
      and steering utilizations hold their regions in the same place; and
      each speed's grid spans the same share of its friction-limited yaw
      rates (a fixed grid cuts the regions at low speed, where they reach
      far in r, and resolves them coarsely at high speed). Below
      ``state_speed_floor_kmh`` r scales as at that speed: there the stable
      region is a band of the rear slip angle, alpha_r = beta - lr r / vx
      below saturation, whose width in r shrinks with vx while mu g / vx
      grows, so further scaling would leave the band a few r-cells wide.
    * ``none``: the same grid at every condition."""

    axes: Literal["utilization", "excitation"] = field(default="utilization", metadata={"doc": "input axes of the table: shares of the friction capacity, or steering angle and torque"})
    mu: tuple[float, ...] = field(default=(0.2, 0.45, 1.0), metadata={"gt": 0, "increasing": True, "min_len": 1, "doc": "with state scaling mu the regions at neighbouring values nearly coincide, so few values suffice"})
    speed_kmh: tuple[float, ...] = field(default=(15, 20, 25, 30, 37.5, 45, 52.5, 60, 70, 80, 100, 120), metadata={"gt": 0, "increasing": True, "min_len": 1, "doc": "from below the activation window (from 18 km/h), so an excitation that brakes the car below it stays inside the table; fine up to 80 km/h, where the stable region in r narrows with speed and a speed cell crosses the end of the stable equilibrium most often"})
    steer_deg: tuple[float, ...] = field(default=(0, 10, 20, 30, 45, 60, 90), metadata={"min": 0, "increasing": True, "min_len": 1, "doc": "steering-wheel angle >= 0; negative by symmetry"})
    torque_nm: tuple[float, ...] = field(default=(0, 200, 400, 600, 800, 1000, 1200), metadata={"min": 0, "increasing": True, "min_len": 1, "doc": "excitation torque T"})
    lateral_utilization: tuple[float, ...] = field(default=(0.0, 0.1, 0.2, 0.3, 0.35, 0.4, 0.5, 0.6, 0.7, 0.8), metadata={"min": 0, "increasing": True, "min_len": 1, "doc": "linear steady-state lateral acceleration / (mu g) (utilization axes)"})
    rear_utilization: tuple[float, ...] = field(default=(0.0, 0.25, 0.35, 0.45, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0), metadata={"min": 0, "increasing": True, "min_len": 1, "doc": "(1 - b_f) T / (mu Fz_r Re) at the rear load the excitation leaves (utilization axes); fine where the stable equilibrium ends (0.5-1 of the rear capacity, by the lateral utilization)"})
    front_utilization: tuple[float, ...] = field(default=(0.0, 0.15, 0.3, 0.6, 0.95), metadata={"min": 0, "increasing": True, "min_len": 1, "doc": "b_f T / (mu Fz_f Re) at the front load the excitation leaves (utilization axes); beyond 1 the front wheels spin; coarse above 0.3"})
    bias_front: tuple[float, ...] = field(default=(0.3, 0.5, 0.7), metadata={"min": 0, "lt": 1, "increasing": True, "min_len": 1, "doc": "front bias b_f (excitation axes)"})
    state_scaling: Literal["mu_speed", "mu", "none"] = field(default="mu_speed", metadata={"doc": "how a condition's initial-state grid follows its mu and speed (class doc); the beta0/r0 ranges and steps below are the grid at mu = 1 (and, with mu_speed, at state_reference_speed_kmh)"})
    state_reference_speed_kmh: float = field(default=60.0, metadata={"gt": 0, "unit": "km/h", "doc": "with state scaling mu_speed: the speed at which the r0 grid is as given"})
    state_speed_floor_kmh: float = field(default=30.0, metadata={"min": 0, "unit": "km/h", "doc": "with state scaling mu_speed: below this speed r scales as at it (class doc)"})
    beta0_deg: tuple[float, float] = field(default=(-20.0, 20.0), metadata={"doc": "initial side-slip range"})
    r0_degps: tuple[float, float] = field(default=(-60.0, 60.0), metadata={"doc": "initial yaw-rate range"})
    beta0_step_deg: float = field(default=1.0, metadata={"gt": 0, "unit": "deg"})
    r0_step_degps: float = field(default=3.0, metadata={"gt": 0, "unit": "deg/s"})

    def validate(self) -> None:
        for name, (lo, hi), step in (
            ("beta0_deg", self.beta0_deg, self.beta0_step_deg),
            ("r0_degps", self.r0_degps, self.r0_step_degps),
        ):
            if not lo < hi:
                raise ValueError(f"{name}: lower end must be below the upper end")
            if abs(lo + hi) > 1e-9 * (hi - lo):
                raise ValueError(f"{name}: range must be symmetric about 0 (the -steer half is the point reflection)")
            n = (hi - lo) / step
            if abs(n - round(n)) > 1e-6 or round(n) < 2:
                raise ValueError(f"{name}: the step must divide the range into at least 2 intervals")

    def state_axes_si(self) -> tuple[np.ndarray, np.ndarray]:
        """The stored initial-state grid (beta0 [rad], r0 [rad/s]), symmetric
        about 0: a condition's own with state scaling none, else the grid at
        mu = 1 (and at the reference speed) that ``state_scaling`` scales."""
        nb = int(round((self.beta0_deg[1] - self.beta0_deg[0]) / self.beta0_step_deg)) + 1
        nr = int(round((self.r0_degps[1] - self.r0_degps[0]) / self.r0_step_degps)) + 1
        return (np.deg2rad(np.linspace(self.beta0_deg[0], self.beta0_deg[1], nb)),
                np.deg2rad(np.linspace(self.r0_degps[0], self.r0_degps[1], nr)))

    def input_axes_si(self) -> dict[str, np.ndarray]:
        """Input grid in SI, table axis order: mu [-], vx [m/s], then
        steering-wheel angle [rad] and excitation torque T [Nm]
        (``excitation``) or lateral and rear utilization [-]
        (``utilization``), then front bias b_f [-] (``excitation``) or
        front utilization [-] (``utilization``)."""
        axes = {"mu": np.asarray(self.mu, float), "vx_mps": np.asarray(self.speed_kmh, float) / 3.6}
        if self.axes == "excitation":
            axes["steer_wheel_rad"] = np.deg2rad(np.asarray(self.steer_deg, float))
            axes["torque_nm"] = np.asarray(self.torque_nm, float)
        else:
            axes["lateral_utilization"] = np.asarray(self.lateral_utilization, float)
            axes["rear_utilization"] = np.asarray(self.rear_utilization, float)
            axes["front_utilization"] = np.asarray(self.front_utilization, float)
            return axes
        axes["bias_front"] = np.asarray(self.bias_front, float)
        return axes


@dataclass(frozen=True)
class ClassificationSettings:
    """When a phase-portrait trajectory counts as stable."""

    horizon_s: float = field(default=3.0, metadata={"gt": 0, "unit": "s"})
    beta_tol_deg: float = field(default=1.0, metadata={"gt": 0, "unit": "deg", "doc": "final distance to the equilibrium"})
    r_tol_degps: float = field(default=3.0, metadata={"gt": 0, "unit": "deg/s"})
    rear_slip_tol: float = field(default=0.01, metadata={"gt": 0, "unit": "-", "doc": "final distance of the rear slip ratio to the equilibrium's, per unit of mu (slips scale with mu): a trajectory whose rear wheel still slides towards its peak is not settled"})
    beta_bound_deg: float = field(default=30.0, metadata={"gt": 0, "unit": "deg", "doc": "leaving this is unstable"})
    r_bound_radps: float = field(default=2.0, metadata={"gt": 0, "unit": "rad/s"})
    rear_lock_max_s: float = field(default=0.5, metadata={"min": 0, "unit": "s", "doc": "rear wheel locked longer is unstable"})
    speed_floor_kmh: float = field(default=5.0, metadata={"min": 0, "unit": "km/h"})
    beta_rate_tol_degps: float = field(default=2.0, metadata={"gt": 0, "unit": "deg/s", "doc": "|beta'| at the end must be below this"})
    r_rate_tol_degps2: float = field(default=6.0, metadata={"gt": 0, "unit": "deg/s^2", "doc": "|r'| at the end must be below this"})
    rear_lock_slip: float = field(default=-0.9, metadata={"min": -1, "lt": 0, "unit": "-", "doc": "rear slip ratio below this counts as locked"})
    settle_hold_s: float = field(default=0.3, metadata={"gt": 0, "unit": "s", "doc": "settled this long (tolerances halved) stops a trajectory early as stable"})

    def validate(self) -> None:
        if self.settle_hold_s >= self.horizon_s:
            raise ValueError("settle_hold_s must be shorter than horizon_s")


@dataclass(frozen=True)
class BuilderSettings:
    """Numerics of the region builder; they change the table, so the table
    file records them beside the classification settings."""

    dt_s: float = field(default=5e-3, metadata={"gt": 0, "max": 0.02, "unit": "s", "doc": "integration step"})
    coarse_stride: int = field(default=4, metadata={"min": 1, "max": 64, "unit": "nodes", "doc": "initial-state grid stride of the first (coarse) pass; 1 = brute force"})


@dataclass(frozen=True)
class TableConfig:
    path: str = field(default="config/regions_default.npz", metadata={"doc": "region table file; relative to the config file"})
    allow_hash_mismatch: bool = field(default=False, metadata={"doc": "load a table built for other vehicle parameters (unsafe)"})
    grid: RegionGrid = field(default_factory=RegionGrid)
    classification: ClassificationSettings = field(default_factory=ClassificationSettings)
    builder: BuilderSettings = field(default_factory=BuilderSettings)
