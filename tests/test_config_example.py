"""The example mapping for a database other than our own (opendbc's
hyundai_2015_ccan.dbc) passes check-config and decodes that car's frames."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from monitor.cli import main
from monitor.config.loader import default_config_path, load_config_and_mapping

EXAMPLE = default_config_path().parent / "examples" / "hyundai_2015_ccan.yaml"


def _opendbc_file() -> Path | None:
    spec = importlib.util.find_spec("opendbc")
    if spec is None or not spec.submodule_search_locations:
        return None
    p = Path(list(spec.submodule_search_locations)[0]) / "dbc" / "hyundai_2015_ccan.dbc"
    return p if p.exists() else None


pytestmark = pytest.mark.skipif(
    _opendbc_file() is None,
    reason="opendbc's DBC files are absent (pip install opendbc, part of the test extra)",
)


def test_example_passes_check_config_but_for_its_table(capsys):
    """Databases, mapping and tires of the example are valid; its region
    table is not shipped (it is built for the real car's parameters), which
    check-config reports as the one problem, naming the file."""
    assert main(["check-config", str(EXAMPLE)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "regions_hyundai_2015.npz: region table file not found" in lines[0], lines
    cfg, mapping = load_config_and_mapping(EXAMPLE)
    assert any(f.endswith("hyundai_2015_ccan.dbc") for f in mapping.database.files)


def test_example_decodes_hyundai_frames():
    from monitor.busio.decoder import SignalDecoder
    from monitor.busio.encoder import FrameEncoder
    from monitor.busio.signals import SignalStatus

    cfg, mapping = load_config_and_mapping(EXAMPLE)
    enc = FrameEncoder.from_config(cfg, mapping)
    dec = SignalDecoder(mapping)
    t = 5.0
    frames = [
        enc.encode("WHL_SPD11", {"WHL_SPD_FL": 50.0, "WHL_SPD_FR": 50.0, "WHL_SPD_RL": 50.0, "WHL_SPD_RR": 50.0}, timestamp=t),
        enc.encode("ESP12", {"YAW_RATE": 10.0, "LAT_ACCEL": 2.0, "CYL_PRES": 12.5}, timestamp=t),
        enc.encode("SAS11", {"SAS_Angle": -15.0}, timestamp=t),
        enc.encode("EMS11", {"N": 2400.0, "TQI_ACOR": 50.0}, timestamp=t),
        enc.encode("EMS12", {"MUL_CODE": 3, "TQ_STND": 250.0}, timestamp=t),  # multiplexed variant 3
        enc.encode("ExcitationRequest", {"ExcitationRequested": 1, "RequestedFrontTorque": 300, "RequestedRearTorque": -300}, timestamp=t),
    ]
    assert frames[-1].arbitration_id == 0x0C0
    for f in frames:
        assert dec.feed(f) is not None
    snap = dec.snapshot(t)
    assert snap["wheel_speed_fl"].value == pytest.approx(50.0 / 3.6 / 0.31)  # km/h -> rad/s with this car's Re
    assert snap["yaw_rate"].value == pytest.approx(math.radians(10.0))
    assert snap["brake_pressure_master"].value == pytest.approx(12.5e5)
    assert snap["steering_wheel_angle"].value == pytest.approx(math.radians(-15.0))
    assert snap["engine_speed"].value == pytest.approx(2400.0 * 2 * math.pi / 60)
    assert snap["engine_torque"].value == pytest.approx(0.5 * 250.0, rel=0.01)  # TQI_ACOR % x TQ_STND
    assert snap["requested_torque"].value == pytest.approx(600.0)
    assert snap["requested_bias"].value == pytest.approx(0.5)
    assert all(snap[n].status is SignalStatus.OK for n in
               ("wheel_speed_fl", "yaw_rate", "steering_wheel_angle", "engine_torque", "requested_torque"))
    assert "aux_standard_torque" not in snap  # aux signals stay internal
