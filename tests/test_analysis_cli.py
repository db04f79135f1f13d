"""`stabmon analyze` and `stabmon plot understeer|handling` end to end."""

from __future__ import annotations

import csv
import json
import math

import pytest

from monitor.cli import main


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_analyze_steady_state_json_matches_the_solver(capsys):
    from monitor.analysis.steady_state import steady_state_5dof
    from monitor.config.model import StabmonConfig
    from monitor.tires.factory import axle_tire_models
    from monitor.vehicle.driveline import front_axle_inertia_for_speed
    from monitor.vehicle.fivedof import FiveDofInputs, FiveDofModel

    code, out, _ = run_cli(capsys, "analyze", "steady-state", "--speed", "55", "--steer-deg", "20", "--torque", "800",
                           "--bias", "0.5", "--mu", "0.5", "--json")
    assert code == 0
    rep = json.loads(out)
    f = rep["five_dof"]
    assert f["converged"] and f["stable"] and rep["two_dof"]["stable"]
    cfg = StabmonConfig()
    gear, jf = front_axle_inertia_for_speed(cfg.vehicle, cfg.driveline, 55 / 3.6)
    assert rep["inputs"]["gear"] == gear
    model = FiveDofModel(cfg.vehicle, *axle_tire_models(cfg.tires, cfg.vehicle), front_inertia_kgm2=jf)
    ss = steady_state_5dof(model, 55 / 3.6, FiveDofInputs(math.radians(20) / cfg.vehicle.steering_ratio, 400.0, -400.0, 0.5))
    assert f["beta_deg"] == pytest.approx(math.degrees(ss.beta[0]), rel=1e-6)
    assert f["yaw_rate_degps"] == pytest.approx(math.degrees(ss.r[0]), rel=1e-6)
    assert f["front"]["fx_n"] == pytest.approx(400.0 / cfg.vehicle.wheel_radius_m, rel=1e-6)
    assert f["rear"]["slip_ratio"] < 0 < f["front"]["slip_ratio"]
    assert 0 < f["rear"]["utilization"] < 1
    assert all(re < 0 for re, _ in f["eigenvalues_frozen_speed"])
    # the 2-DoF answer with the same axle forces is close
    assert rep["two_dof"]["yaw_rate_degps"] == pytest.approx(f["yaw_rate_degps"], rel=0.01)


def test_analyze_steady_state_text_and_mirror(capsys):
    code, out, _ = run_cli(capsys, "analyze", "steady-state", "--speed", "70", "--steer-deg", "-30", "--torque", "400",
                           "--mu", "0.8")
    assert code == 0
    assert "5-DoF equilibrium (frozen speed): STABLE" in out and "eigenvalues" in out
    code, out_json, _ = run_cli(capsys, "analyze", "steady-state", "--speed", "70", "--steer-deg", "-30", "--torque",
                                "400", "--mu", "0.8", "--json")
    left = json.loads(out_json)["five_dof"]
    _, out_json, _ = run_cli(capsys, "analyze", "steady-state", "--speed", "70", "--steer-deg", "30", "--torque",
                             "400", "--mu", "0.8", "--json")
    right = json.loads(out_json)["five_dof"]
    assert left["yaw_rate_degps"] == pytest.approx(-right["yaw_rate_degps"], rel=1e-6)
    assert left["beta_deg"] == pytest.approx(-right["beta_deg"], rel=1e-6)


def test_analyze_without_equilibrium_and_bad_input(capsys):
    code, out, _ = run_cli(capsys, "analyze", "steady-state", "--speed", "55", "--steer-deg", "20", "--torque", "3000",
                           "--mu", "0.5")
    assert code == 0 and "NO EQUILIBRIUM FOUND" in out and "cannot carry" in out
    for bad in (["--bias", "1.5"], ["--torque", "-10"], ["--mu", "0"], ["--gear", "12"]):
        code, _, err = run_cli(capsys, "analyze", "steady-state", "--speed", "50", *bad)
        assert code == 2 and "analyze steady-state" in err and "Traceback" not in err


def test_analyze_understeer(capsys):
    code, out, _ = run_cli(capsys, "analyze", "understeer", "--mu", "0.3", "--json")
    assert code == 0
    rep = json.loads(out)
    assert -2100 < rep["fx_rear_oversteer_n"] < -1900  # brush, force neutral, mu 0.3
    assert rep["fx_rear_critical_n"] < rep["fx_rear_oversteer_n"]


def test_plot_understeer_writes_figures_and_csv(tmp_path, capsys):
    readme = tmp_path / "small.png"
    code, out, _ = run_cli(capsys, "plot", "understeer", "--out", str(tmp_path), "--csv", "--readme-figure", str(readme))
    assert code == 0
    for name in ("understeer_cornering_stiffness.png", "understeer_kus.png", "understeer_kus.csv",
                 "understeer_kus_marks.csv", "understeer_cornering_stiffness.csv"):
        assert (tmp_path / name).stat().st_size > 200, name
    assert readme.stat().st_size < 120_000
    with (tmp_path / "understeer_kus_marks.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    by = {(float(r["mu [-]"]), r["front [-]"]): float(r["Fx_rear at K_us = 0 [N]"]) for r in rows}
    assert abs(by[(0.3, "neutral")]) < abs(by[(0.5, "neutral")]) < abs(by[(1.0, "neutral")])


def test_plot_handling_writes_figures_and_csv(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "plot", "handling", "--out", str(tmp_path), "--csv", "--torques", "0", "800",
                           "--no-points")
    assert code == 0
    for name in ("handling_torque.png", "handling_axles.png", "handling_torque.csv", "handling_axles.csv"):
        assert (tmp_path / name).stat().st_size > 1000, name
    with (tmp_path / "handling_torque.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["quantity"].startswith("handling curve")]
    limits = {}
    for r in rows:
        limits[r["case"]] = max(limits.get(r["case"], 0.0), float(r["y"]))
    assert limits["T = 800 Nm"] < limits["T = 0 Nm"]
    code, _, err = run_cli(capsys, "plot", "handling", "--out", str(tmp_path), "--mu", "-1")
    assert code == 2 and "plot handling" in err
