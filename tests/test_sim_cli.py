"""`stabmon simulate`: files written, outcome JSON, clear errors."""

from __future__ import annotations

import json
import math
import uuid

import can
import pytest

from monitor.cli import main


def test_simulate_writes_log_truth_and_outcome(tmp_path, capsys):
    log = tmp_path / "cr.log"
    truth = tmp_path / "cr.csv"
    rc = main(["simulate", "constant-radius", "--speed", "30", "--mu", "0.3", "--torque", "1200", "--bias", "0.3",
               "--duration", "6", "--log", str(log), "--truth", str(truth)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "LOSS OF CONTROL" in out
    outcome = json.loads((tmp_path / "cr.outcome.json").read_text())
    assert outcome["stable"] is False and 4.0 < outcome["loss_of_control_t"] < 5.5
    assert outcome["excitation"]["torque_nm"] == 1200.0 and outcome["frames"] > 3000
    lines = log.read_text().splitlines()
    assert len(lines) == outcome["frames"] and lines[0].startswith("(0.001") and " can0 0B0#" in lines[0]
    header = truth.read_text().splitlines()[0].split(",")
    assert header[:3] == ["t_s", "x_m", "y_m"] and "beta_rad" in header


def test_simulate_other_log_formats(tmp_path):
    path = tmp_path / "s.asc"
    assert main(["simulate", "straight", "--duration", "0.5", "--log", str(path), "--outcome", str(tmp_path / "o.json")]) == 0
    frames = list(can.LogReader(str(path)))
    assert len(frames) == json.loads((tmp_path / "o.json").read_text())["frames"]


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "straight", "--mu", "3"], "--mu"),
    (["simulate", "straight", "--bias", "-0.1"], "--bias"),
    (["simulate", "constant-radius", "--radius", "0"], "--radius"),
    (["simulate", "straight", "--friction-estimate", "wet"], "--friction-estimate"),
])
def test_simulate_bad_arguments_exit_2_with_a_message(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_simulate_bad_plant_file_names_file_and_key(tmp_path, capsys):
    bad = tmp_path / "plant.yaml"
    bad.write_text("vehicle:\n  mass_kg: -5\n")
    assert main(["simulate", "straight", "--plant", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "mass_kg" in err


def test_simulate_closed_loop_on_a_virtual_bus_without_monitor(capsys):
    channel = f"stabmon-sim-{uuid.uuid4().hex}"
    rc = main(["simulate", "straight", "--duration", "0.2", "--torque", "300", "--start", "0.05", "--closed-loop",
               "--interface", "virtual", "--channel", channel, "--pace", "lockstep", "--reply-timeout", "0.001"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "20 periods" in out and "20 missed replies" in out and "never applied" in out


def test_step_steer_default_angle_follows_the_configured_car(tmp_path):
    """The default step-steer angle (0.4 mu g by the linear bicycle model)
    uses the simulated car's steering ratio, wheelbase and understeer
    gradient, not the default car's."""
    from monitor.config.schema import build
    from monitor.sim.plant_params import PlantParams

    plant = tmp_path / "plant.yaml"
    plant.write_text("vehicle:\n  steering_ratio: 20.0\n  lf_m: 1.3\n  lr_m: 1.6\n")
    out = tmp_path / "o.json"
    assert main(["simulate", "step-steer", "--duration", "0.2", "--mu", "0.5", "--plant", str(plant),
                 "--outcome", str(out)]) == 0
    v = build(PlantParams, {"vehicle": {"steering_ratio": 20.0, "lf_m": 1.3, "lr_m": 1.6}}).vehicle
    speed = 65 / 3.6
    ay = 0.4 * 0.5 * 9.81
    want = v.steering_ratio * (v.wheelbase_m + v.understeer_gradient() * speed**2) * ay / speed**2
    assert json.loads(out.read_text())["steer_deg"] == pytest.approx(math.degrees(want), rel=1e-9)


def test_plant_tir_file_is_relative_to_the_plant_file(tmp_path, monkeypatch):
    """Like every path in a YAML file, tires.tir_file of --plant resolves
    against the file's folder, not the working directory."""
    import shutil
    from pathlib import Path

    cfg_dir = tmp_path / "car"
    cfg_dir.mkdir()
    shutil.copy(Path(__file__).parent / "data" / "pac2002_test.tir", cfg_dir / "tyre.tir")
    (cfg_dir / "plant.yaml").write_text("tires:\n  tir_file: tyre.tir\n")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "o.json"
    with pytest.warns(UserWarning):  # the .tir reader names the coefficients it ignores
        rc = main(["simulate", "straight", "--duration", "0.2", "--plant", str(cfg_dir / "plant.yaml"),
                   "--outcome", str(out)])
    assert rc == 0 and json.loads(out.read_text())["stable"]
