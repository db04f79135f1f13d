"""The ``table`` config section: the stability-region grid and the
phase-portrait classification settings (design 03-stability-regions.md,
grid 07-defaults.md)."""

from __future__ import annotations

from dataclasses import dataclass

from monitor.config.schema import field


@dataclass(frozen=True)
class RegionGrid:
    """Input grid of the region table (replaces seed tables 5.1, 5.2).
    Units are those of the key names; converted to SI by the builder."""

    mu: tuple[float, ...] = field(default=(0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0), metadata={"gt": 0, "increasing": True, "min_len": 2})
    speed_kmh: tuple[float, ...] = field(default=(20, 30, 40, 50, 60, 70, 80, 100, 120), metadata={"gt": 0, "increasing": True, "min_len": 2})
    steer_deg: tuple[float, ...] = field(default=(0, 10, 20, 30, 45, 60, 90), metadata={"min": 0, "increasing": True, "min_len": 2, "doc": "steering-wheel angle >= 0; negative by symmetry"})
    torque_nm: tuple[float, ...] = field(default=(0, 200, 400, 600, 800, 1000, 1200), metadata={"min": 0, "increasing": True, "min_len": 2, "doc": "excitation torque T"})
    bias_front: tuple[float, ...] = field(default=(0.3, 0.4, 0.5, 0.6, 0.7), metadata={"min": 0, "max": 1, "increasing": True, "min_len": 2})
    beta0_deg: tuple[float, float] = field(default=(-20.0, 20.0), metadata={"doc": "initial side-slip range"})
    r0_degps: tuple[float, float] = field(default=(-60.0, 60.0), metadata={"doc": "initial yaw-rate range"})
    beta0_step_deg: float = field(default=1.0, metadata={"gt": 0, "unit": "deg"})
    r0_step_degps: float = field(default=3.0, metadata={"gt": 0, "unit": "deg/s"})


@dataclass(frozen=True)
class ClassificationSettings:
    """When a phase-portrait trajectory counts as stable (03 section 3.2)."""

    horizon_s: float = field(default=3.0, metadata={"gt": 0, "unit": "s"})
    beta_tol_deg: float = field(default=1.0, metadata={"gt": 0, "unit": "deg", "doc": "final distance to the equilibrium"})
    r_tol_degps: float = field(default=3.0, metadata={"gt": 0, "unit": "deg/s"})
    beta_bound_deg: float = field(default=30.0, metadata={"gt": 0, "unit": "deg", "doc": "leaving this is unstable"})
    r_bound_radps: float = field(default=2.0, metadata={"gt": 0, "unit": "rad/s"})
    rear_lock_max_s: float = field(default=0.5, metadata={"min": 0, "unit": "s", "doc": "rear wheel locked longer is unstable"})
    speed_floor_kmh: float = field(default=5.0, metadata={"min": 0, "unit": "km/h"})


@dataclass(frozen=True)
class TableConfig:
    path: str = field(default="config/regions_default.npz", metadata={"doc": "region table file; relative to the config file"})
    allow_hash_mismatch: bool = field(default=False, metadata={"doc": "load a table built for other vehicle parameters (unsafe)"})
    grid: RegionGrid = field(default_factory=RegionGrid)
    classification: ClassificationSettings = field(default_factory=ClassificationSettings)
