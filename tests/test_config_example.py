"""The example configs under config/examples pass check-config as shipped
(databases, mapping, tires and a region table built for the example's
vehicle); the mapping for a database other than our own (opendbc's
hyundai_2015_ccan.dbc) decodes that car's frames."""

from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest

from monitor.cli import main
from monitor.config.loader import default_config_path, load_config, load_config_and_mapping

EXAMPLES_DIR = default_config_path().parent / "examples"
EXAMPLES = sorted(EXAMPLES_DIR.glob("*.yaml"))
EXAMPLE = EXAMPLES_DIR / "hyundai_2015_ccan.yaml"


def _opendbc_file() -> Path | None:
    spec = importlib.util.find_spec("opendbc")
    if spec is None or not spec.submodule_search_locations:
        return None
    p = Path(list(spec.submodule_search_locations)[0]) / "dbc" / "hyundai_2015_ccan.dbc"
    return p if p.exists() else None


needs_opendbc = pytest.mark.skipif(
    _opendbc_file() is None,
    reason="opendbc's DBC files are absent (pip install opendbc, part of the test extra)",
)


def _missing_packages(example: Path) -> list[str]:
    """Packages named by the example's ``pkg:`` database paths that are not installed."""
    names = re.findall(r"pkg:([A-Za-z0-9_]+)/", example.read_text(encoding="utf-8"))
    return [n for n in names if importlib.util.find_spec(n) is None]


def test_examples_are_shipped():
    assert EXAMPLE in EXAMPLES


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.name)
def test_every_example_passes_check_config(example, capsys):
    """Exit 0 with the example as shipped: nothing missing, its region table
    readable, intact and built for the example's own vehicle, driveline and
    tires (check-config names every problem on stderr otherwise)."""
    missing = _missing_packages(example)
    if missing:
        pytest.skip(f"{example.name} needs {', '.join(missing)} (part of the test extra)")
    rc = main(["check-config", str(example)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert captured.err == "" and "built for this vehicle" in captured.out


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.name)
def test_every_example_table_is_built_on_its_config_grid(example):
    """The shipped table is the one build-table makes from the example: the
    grid of the example's table section (not a reduced one), in the file the
    example names, beside it."""
    from monitor.regions.table import load_table

    cfg = load_config(example, check_database=False)
    path = Path(cfg.table.path)
    assert path.parent.resolve() == EXAMPLES_DIR.resolve() and path.is_file()
    table = load_table(path)  # content hash checked; the parameters are check-config's test above
    g = cfg.table.grid
    assert table.kind == g.axes and table.state_scaling == g.state_scaling
    assert np.allclose(table.axes["mu"], g.mu)
    assert np.allclose(table.axes["vx_mps"] * 3.6, g.speed_kmh)
    assert np.allclose(table.axes["lateral_utilization"], g.lateral_utilization)
    assert np.allclose(table.axes["rear_utilization"], g.rear_utilization)
    assert np.allclose(table.axes["front_utilization"], g.front_utilization)
    assert table.state_speed_floor_mps == pytest.approx(g.state_speed_floor_kmh / 3.6)
    assert table.grid.shape == (round((g.beta0_deg[1] - g.beta0_deg[0]) / g.beta0_step_deg) + 1,
                                round((g.r0_degps[1] - g.r0_degps[0]) / g.r0_step_degps) + 1)


@needs_opendbc
def test_example_check_config_names_a_missing_table(tmp_path, capsys):
    """The example with its table moved away: exit 2, the table file named."""
    cfg_text = EXAMPLE.read_text(encoding="utf-8").replace("../../dbc/", f"{EXAMPLES_DIR.parent.parent}/dbc/")
    copy = tmp_path / EXAMPLE.name
    copy.write_text(cfg_text, encoding="utf-8")
    assert main(["check-config", str(copy)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "regions_hyundai_2015.npz: region table file not found" in lines[0], lines
    cfg, mapping = load_config_and_mapping(EXAMPLE)
    assert any(f.endswith("hyundai_2015_ccan.dbc") for f in mapping.database.files)


@needs_opendbc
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
