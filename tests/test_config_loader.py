"""Config loading and validation: the default loads; every kind of mistake
gives one paragraph naming file, line, key path and expectation."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from monitor.cli import main
from monitor.config.loader import default_config_path, load_config
from monitor.config.model import StabmonConfig
from monitor.errors import ConfigError, DatabaseError

DEFAULT = default_config_path()
ROOT = DEFAULT.parents[1]


def variant(tmp_path: Path, old: str, new: str, name: str = "cfg.yaml") -> Path:
    """config/default.yaml with one text replacement, written next to a copy of
    the dbc/ folder so the relative database path still resolves."""
    text = DEFAULT.read_text()
    assert old in text, old
    (tmp_path / "config").mkdir(exist_ok=True)
    (tmp_path / "dbc").mkdir(exist_ok=True)
    (tmp_path / "dbc" / "stabmon.dbc").write_bytes((ROOT / "dbc" / "stabmon.dbc").read_bytes())
    out = tmp_path / "config" / name
    out.write_text(text.replace(old, new, 1))
    return out


def line_of(path: Path, needle: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if needle in line)


def test_default_config_loads_with_design_defaults():
    cfg = load_config(DEFAULT)
    assert isinstance(cfg, StabmonConfig)
    assert cfg.vehicle.mass_kg == 1850.0 and cfg.vehicle.wheel_radius_m == 0.32
    assert cfg.driveline.gear_ratios[0] == 5.25 and cfg.brakes.gain_rear_nm_per_bar == 12.0
    assert cfg.activation.default_friction == 0.3 and cfg.mapping.defaults.timeout_periods == 3.0
    assert cfg.mapping.messages["WheelSpeeds"].data_id == 0x10B0
    # relative paths are resolved against the config file
    assert cfg.database.path == str((ROOT / "dbc" / "stabmon.dbc").resolve())
    assert cfg.table.path == str((ROOT / "config" / "regions_default.npz").resolve())
    assert cfg.source == str(DEFAULT.resolve())


def test_config_is_immutable():
    cfg = load_config(DEFAULT)
    with pytest.raises(AttributeError):
        cfg.vehicle.mass_kg = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        cfg.mapping.signals["yaw_rate"] = None  # type: ignore[index]


def test_unknown_key(tmp_path):
    p = variant(tmp_path, "  mass_kg: 1850.0", "  mass_kg: 1850.0\n  mass_lbs: 4000")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}:{line_of(p, 'mass_lbs')}: vehicle.mass_lbs: unknown key; expected one of:")
    assert "mass_kg" in msg and "\n" not in msg


#: (old text, new text, error, message pattern): one mistake in config/default.yaml each
MISTAKES = {
    "wrong_type": ("  bitrate: 500000 ", "  bitrate: fast ", ConfigError,
                   r"cfg.yaml:\d+: bus.bitrate: expected an integer, got 'fast'"),
    "out_of_range": ("  efficiency: 0.90", "  efficiency: 1.3", ConfigError,
                     r"driveline.efficiency: expected a value <= 1, got 1.3"),
    "cross_field_validation_names_the_section": (
        "  speed_max_kmh: 120.0", "  speed_max_kmh: 10.0", ConfigError,
        r"activation: speed_max_kmh must be greater than speed_min_kmh"),
    "not_a_canonical_name": ("    yaw_rate:", "    yawrate:", ConfigError,
                             r"mapping.signals.yawrate: not a canonical signal name"),
    "data_id_must_match_database": (
        "data_id: 0x10B1}", "data_id: 0x10B9}", ConfigError,
        r"mapping.messages.YawRateAccel.data_id \(line \d+\): 0x10B9 differs from the database's E2EDataID 0x10B1"),
    "unconvertible_unit": ("signal: EngineSpeed, unit: rpm}", "signal: EngineSpeed, unit: bar}", ConfigError,
                           r"mapping.signals.engine_speed.unit.*'bar' is a Pa quantity, cannot convert to rad/s"),
    "protection_needs_its_signals": ("counter_signal: WheelSpeeds_Counter, ", "", ConfigError,
                                     r"mapping.messages.WheelSpeeds: protection 'e2e_p01' needs counter_signal"),
    "yaml_syntax_error_has_line": ("  channel: null", "  channel: [vcan0", ConfigError, r"cfg.yaml:\d+:\d+: invalid YAML"),
    "duplicate_key": ("  lf_m: 1.15", "  lf_m: 1.15\n  lf_m: 1.2", ConfigError, r"duplicate key 'lf_m'"),
    "missing_database_file": ("path: ../dbc/stabmon.dbc", "path: ../dbc/nothere.dbc", DatabaseError,
                              r"nothere.dbc: no such CAN database file"),
}


@pytest.mark.parametrize("mistake", list(MISTAKES))
def test_one_mistake_one_message(tmp_path, mistake):
    old, new, error, pattern = MISTAKES[mistake]
    p = variant(tmp_path, old, new)
    with pytest.raises(error, match=pattern):
        load_config(p)


def test_missing_signal_and_message_are_all_named(tmp_path):
    text_old = "signal: YawRate,"
    p = variant(tmp_path, text_old, "signal: YawRte,")
    p.write_text(p.read_text().replace("message: FrictionEstimate, signal: RoadFriction,",
                                       "message: FrictionEstim, signal: RoadFriction,"))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert "2 problems" in msg and "\n" not in msg
    assert (
        f"mapping.signals.yaw_rate.signal (line {line_of(p, 'YawRte')}): "
        "signal 'YawRte' not in message YawRateAccel (did you mean 'YawRate'?)"
        in msg
    )
    assert "message 'FrictionEstim'" in msg and "did you mean 'FrictionEstimate'?" in msg


def test_required_signal_unmapped(tmp_path):
    text = DEFAULT.read_text()
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("accel_y:"))
    p = variant(tmp_path, line + "\n", "")
    with pytest.raises(ConfigError, match=r"mapping.signals.accel_y \(line \d+\): required canonical signal is not mapped"):
        load_config(p)


def test_broken_database_file(tmp_path):
    p = variant(tmp_path, "path: ../dbc/stabmon.dbc", "path: ../dbc/broken.dbc")
    (tmp_path / "dbc" / "broken.dbc").write_text("BO_ this is not a dbc\n")
    with pytest.raises(DatabaseError, match=r"broken.dbc: cannot load CAN database"):
        load_config(p)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "none.yaml")


def test_empty_file_means_defaults_but_paths_relative_to_it(tmp_path):
    (tmp_path / "config").mkdir()
    p = tmp_path / "config" / "empty.yaml"
    p.write_text("# nothing\n")
    cfg = load_config(p, check_database=False)
    assert cfg.database.path == str((tmp_path / "dbc" / "stabmon.dbc").resolve())


# --- the CLI: exit codes and one paragraph without traceback ------------------------


def test_check_config_cli_ok(capsys):
    assert main(["check-config", str(DEFAULT)]) == 0
    assert ": ok:" in capsys.readouterr().out


def test_check_config_cli_errors_exit_2(tmp_path, capsys):
    p = variant(tmp_path, "  mass_kg: 1850.0", "  mass_kg: 1850.0\n  mass_lbs: 4000")
    assert main(["check-config", str(p)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1 and "vehicle.mass_lbs: unknown key" in err


def test_check_config_subprocess_no_traceback(tmp_path):
    """As a user runs it: `python -m monitor check-config FILE`."""
    p = variant(tmp_path, "signal: YawRate,", "signal: YawRte,")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    bad = subprocess.run([sys.executable, "-m", "monitor", "check-config", str(p)], capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr and "YawRte" in bad.stderr
    good = subprocess.run(
        [sys.executable, "-m", "monitor", "check-config", str(DEFAULT)], capture_output=True, text=True, env=env, timeout=120
    )
    assert good.returncode == 0, good.stderr


def test_default_config_states_every_vehicle_driveline_and_brake_key():
    """config/default.yaml is the default car written out:
    every key of the vehicle, driveline and brakes sections appears in it
    (a user tunes what they can see) with the value the code defaults to."""
    import dataclasses

    import yaml

    from monitor.vehicle.params import BrakeParams, DrivelineParams, VehicleParams

    data = yaml.safe_load(DEFAULT.read_text())
    for section, cls in (("vehicle", VehicleParams), ("driveline", DrivelineParams), ("brakes", BrakeParams)):
        written = data[section]
        for f in dataclasses.fields(cls):
            assert f.name in written, f"{section}.{f.name} missing from {DEFAULT.name}"
            value = written[f.name]
            assert (tuple(value) if isinstance(value, list) else value) == f.default, f"{section}.{f.name}"


def test_stabmon_help_lists_every_command(capsys):
    from monitor.cli import COMMANDS

    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert f"    {name} " in out or f"    {name}\n" in out, name


@pytest.mark.timeout(30)
def test_an_alias_bomb_is_refused_quickly_with_a_clear_error(tmp_path):
    import time

    levels = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi"):
        levels.append(f"{name}: &{name} [" + ", ".join([f"*{prev}"] * 9) + "]")
    path = tmp_path / "bomb.yaml"
    path.write_text("\n".join(levels) + "\n")
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"bomb\.yaml: invalid YAML: its aliases expand to 4\.9e\+08 nodes"):
        load_config(path)
    assert time.perf_counter() - t0 < 5.0


def test_a_few_aliases_are_still_fine(tmp_path):
    from monitor.config.loader import parse_yaml

    data, _ = parse_yaml("a: &x {k: 1}\nb: *x\nc: [*x, *x]\n", "f.yaml")
    assert data == {"a": {"k": 1}, "b": {"k": 1}, "c": [{"k": 1}, {"k": 1}]}
