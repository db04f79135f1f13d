"""The three region figures: their data and that the commands write PNGs
(monitor.plots.portrait / regions / sensitivity)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.cli import main
from monitor.plots.portrait import portrait_data, solver_from_config
from monitor.plots.regions import regions_varying
from monitor.plots.sensitivity import sensitivity_data
from monitor.regions.lookup import RegionLookup
from monitor.regions.table import load_table

DEG = math.pi / 180


@pytest.fixture(scope="module")
def lookup():
    return RegionLookup(load_table("config/regions_default.npz"))


def test_portrait_trajectories_agree_with_the_shaded_region():
    solver, _ = solver_from_config(None)
    data = portrait_data(solver, np.array([0.5, 55 / 3.6, 0.0, 400.0, 0.5]), n_beta=9, n_r=9, record_every=10)
    region = data["region"]
    b0 = data["beta"][:, 0]
    r0 = data["r"][:, 0]
    inside = region.contains_many(b0, r0)
    assert inside.sum() >= 10 and (~inside).sum() >= 10
    # a start inside the conservative region converges (the trajectories are at grid nodes)
    assert np.all(data["stable"][inside])
    # stable trajectories end at the equilibrium
    be, re_ = data["equilibrium"]
    last = np.array([np.flatnonzero(np.isfinite(b))[-1] for b in data["beta"]])
    k = np.flatnonzero(data["stable"])
    assert np.all(np.abs(data["beta"][k, last[k]] - be) < 1 * DEG)
    assert np.all(np.abs(data["r"][k, last[k]] - re_) < 3 * DEG)


def test_regions_grow_with_mu_in_the_overlay(lookup):
    items = regions_varying(lookup, {"mu": 0.5, "speed": 50 / 3.6, "steer": 0.0, "torque": 400.0, "bias": 0.5}, "mu")
    # physical area: each region is on the query's own state grid (mu times the stored one)
    areas = [r.area_fraction() * r.grid.beta_scale_rad * r.grid.r_scale_radps for _, r, _ in items]
    assert np.all(np.diff(areas) > 0)


def test_sensitivity_has_every_input(lookup):
    data = sensitivity_data(lookup, {"mu": 0.5, "speed": 50 / 3.6, "steer": 0.0, "torque": 400.0, "bias": 0.5})
    assert set(data) == {"mu", "speed", "steer", "torque", "bias"}
    values, at_base, mean = data["speed"]
    assert values.size == lookup.table.axes["vx_mps"].size
    # faster, smaller regions on average, from 30 km/h up (below it the regions reach the state
    # grid's edge: yaw rates beyond 60 mu deg/s, so the stored area stops growing)
    fast = values >= 30 / 3.6 - 1e-9
    assert mean[fast][-1] < 0.7 * mean[fast][0] and (np.diff(mean[fast]) < 0).mean() >= 0.8
    values, at_base, mean = data["torque"]  # not a table axis: the regions at the base point
    assert values[0] == 0.0 and at_base[-1] < at_base[0]


def test_plot_commands_write_pngs(tmp_path, capsys):
    assert main(["plot", "regions", "--vary", "torque", "--out", str(tmp_path), "--csv"]) == 0
    assert main(["plot", "sensitivity", "--out", str(tmp_path)]) == 0
    assert main(["plot", "portrait", "--mu", "1.0", "--speed", "80", "--density", "4", "--out", str(tmp_path)]) == 0
    for name in ("regions_torque.png", "sensitivity.png", "portrait.png"):
        assert (tmp_path / name).stat().st_size > 10000, name
    rows = (tmp_path / "regions_torque.csv").read_text().splitlines()
    assert len(rows) == 8 and rows[0].startswith("torque [Nm]")
    assert main(["plot", "regions", "--table", str(tmp_path / "missing.npz"), "--out", str(tmp_path)]) == 2
    assert "not found" in capsys.readouterr().err
