"""Synthetic region tables for the region tests (disks whose radius is drawn
at random per condition, one condition without stable equilibrium)."""

from __future__ import annotations

import numpy as np

from monitor.regions.params import hash_params_document
from monitor.regions.region import StateGrid
from monitor.regions.table import INPUT_AXES, STATUS_NO_STABLE_EQUILIBRIUM, RegionTable


def small_table(seed: int = 0, state_scaling: str = "none") -> RegionTable:
    """Excitation axes; with state scaling mu_speed the reference speed is 15 m/s."""
    axes = {
        "mu": np.array([0.3, 0.6, 1.0]),
        "vx_mps": np.array([10.0, 20.0]),
        "steer_wheel_rad": np.deg2rad([0.0, 30.0]),
        "torque_nm": np.array([0.0, 600.0]),
        "bias_front": np.array([0.3, 0.7]),
    }
    grid = StateGrid(np.deg2rad(np.linspace(-20, 20, 21)), np.deg2rad(np.linspace(-60, 60, 21)))
    shape = tuple(axes[n].size for n in INPUT_AXES)
    rng = np.random.default_rng(seed)
    B, R = grid.mesh()
    rho = np.hypot(B / grid.beta_scale_rad, R / grid.r_scale_radps)
    radius = rng.uniform(0.2, 1.0, shape)
    masks = rho <= radius[..., None, None]
    status = np.zeros(shape, np.int8)
    status[0, 1, 1, 1, 0] = STATUS_NO_STABLE_EQUILIBRIUM
    masks[0, 1, 1, 1, 0] = False
    eq = np.zeros((*shape, 2))
    eq[0, 1, 1, 1, 0] = np.nan
    doc = {"vehicle": {"mass_kg": 1850.0}}
    return RegionTable(axes, grid, masks, status, eq, np.full(shape, 7, np.int32), doc, hash_params_document(doc),
                       {"classification": {"horizon_s": 3.0}}, "test", state_scaling=state_scaling,
                       state_reference_speed_mps=15.0 if state_scaling == "mu_speed" else 0.0)
