"""`stabmon run` / `stabmon replay` as a user runs them: exit codes and one
clear message for bad input, the systemd unit, and (with the shipped region
table) the demo and a replay end to end."""

from __future__ import annotations

import configparser
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "config" / "default.yaml"


def stabmon(*args, timeout=120, env=None):
    e = dict(os.environ)
    for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "NOTIFY_SOCKET", "WATCHDOG_USEC"):
        e.pop(k, None)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "monitor", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env=e)


def _one_clear_error(proc, *needles):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    err = [line for line in proc.stderr.splitlines() if "error" in line]
    assert err, proc.stderr
    for n in needles:
        assert n in proc.stderr, proc.stderr


def test_run_with_unreadable_config_exits_2_with_one_message(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((DEFAULT.read_text()).replace("activation:\n", "activation:\n  no_such_key: 1\n", 1))
    _one_clear_error(stabmon("run", "--config", str(bad)), "bad.yaml", "no_such_key")
    _one_clear_error(stabmon("run", "--config", str(tmp_path / "missing.yaml")), "missing.yaml")


def test_run_with_missing_or_corrupt_table_exits_2(tmp_path):
    text = DEFAULT.read_text()
    base = str(DEFAULT.parent)
    cfg = tmp_path / "cfg.yaml"
    # paths in the config are relative to it: point the database back at the repository's
    cfg.write_text(text.replace("path: ../dbc/stabmon.dbc", f"path: {base}/../dbc/stabmon.dbc")
                   .replace("path: regions_default.npz", f"path: {tmp_path}/nope.npz"))
    _one_clear_error(stabmon("run", "--config", str(cfg)), "nope.npz")
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 not really a zip")
    cfg.write_text(cfg.read_text().replace(f"{tmp_path}/nope.npz", f"{tmp_path}/broken.npz"))
    _one_clear_error(stabmon("run", "--config", str(cfg)), "broken.npz")


def test_replay_of_a_missing_log_exits_2():
    _one_clear_error(stabmon("replay", "/nonexistent/drive.log", "--no-plots"), "/nonexistent/drive.log")


def test_replay_with_no_worker_processes_exits_2_naming_the_option():
    log = str(ROOT / "replay" / "straight_30kmh_mu1.0_control.log.gz")
    _one_clear_error(stabmon("replay", log, "--no-plots", "--jobs", "0"), "--jobs", ">= 1")


def test_help_texts_name_the_options():
    run = stabmon("run", "--help")
    assert run.returncode == 0
    for opt in ("--config", "--interface", "--channel", "--bitrate", "--log-format", "--health-interval"):
        assert opt in run.stdout
    rep = stabmon("replay", "--help")
    assert rep.returncode == 0
    for opt in ("--config", "--out", "--realtime", "--interface", "--channel", "--no-plots"):
        assert opt in rep.stdout


def test_systemd_unit_is_type_notify_with_watchdog_and_a_valid_command():
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str
    unit.read(ROOT / "config" / "systemd" / "stabmon.service")
    svc = unit["Service"]
    assert svc["Type"] == "notify" and svc["WatchdogSec"].rstrip("s").isdigit()
    assert svc["KillSignal"] == "SIGTERM" and svc["RestartPreventExitStatus"] == "2"
    argv = svc["ExecStart"].split()
    assert argv[0].endswith("/stabmon") and argv[1] == "run"
    help_text = stabmon("run", "--help").stdout
    assert all(a in help_text for a in argv[2:] if a.startswith("--"))


def test_demo_shows_the_daemon_and_the_simulated_car_with_state_changes():
    """What `make run` shows on a fresh machine (here forced with --demo, so a
    host with vcan0 runs the same demo): the simulated car drives, the
    monitor answers its excitation request, state changes are logged, and
    SIGTERM-like stop (--duration) ends with INHIBIT and exit 0."""
    proc = stabmon("run", "--demo", "--duration", "9", "--log-format", "json", "--health-interval", "4", timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    import json

    records = [json.loads(line) for line in proc.stderr.splitlines() if line.startswith("{")]
    events = [r.get("event") for r in records]
    assert "start" in events and "demo_run" in events and "health" in events
    changes = [r for r in records if r.get("event") == "state_change"]
    states = {r["state"] for r in changes}
    assert "INIT" in states and states & {"ARMED", "STANDBY", "ACTIVE"}, states
    assert any(r["command"] == "ACTIVATE" for r in changes), "the demo car's excitation request was never answered"
    stop = next(r for r in records if r.get("event") == "stopped")
    assert stop["final_command"] == "INHIBIT"
    health = [r for r in records if r.get("event") == "health"]
    assert health[0]["frames_per_s"] > 300 and health[0]["cycles"] > 200


def test_replay_of_a_corrupt_log_names_file_and_line_and_replays_the_rest(tmp_path):
    import gzip
    import json

    src = ROOT / "replay" / "straight_30kmh_mu1.0_control.log.gz"
    lines = gzip.decompress(src.read_bytes()).decode().splitlines()
    lines[1000] = "(garbage"
    bad = tmp_path / "corrupt.log"
    bad.write_text("\n".join(lines[:3000]) + "\n")
    proc = stabmon("replay", str(bad), "--out", str(tmp_path / "out"), "--no-plots", timeout=300)
    _one_clear_error(proc, str(bad), "line 1001")
    summary = json.loads((tmp_path / "out" / "corrupt" / "summary.json").read_text())
    assert summary["frames"] == 2999 and summary["cycles"] > 400
    assert summary["unreadable"][0]["where"] == "line 1001"


def test_sigterm_stops_the_daemon_with_inhibit_and_exit_0():
    import json
    import signal
    import time

    e = {k: v for k, v in os.environ.items() if not k.startswith(("CAN_", "NOTIFY_", "WATCHDOG_"))}
    proc = subprocess.Popen([sys.executable, "-m", "monitor", "run", "--demo", "--no-demo-car", "--log-format", "json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=e)
    try:
        seen = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # wait until it runs (its first state change)
            line = proc.stderr.readline()
            if not line:
                break
            seen.append(line)
            if '"event":"state_change"' in line:
                break
        assert any('"event":"state_change"' in s for s in seen), "".join(seen)
        proc.send_signal(signal.SIGTERM)
        _, rest = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, rest[-2000:]
    records = [json.loads(s) for s in (seen + rest.splitlines()) if s.startswith("{")]
    assert any(r.get("event") == "signal" and r.get("signal") == "SIGTERM" for r in records)
    stopped = [r for r in records if r.get("event") == "stopped"]
    assert stopped and stopped[0]["final_command"] == "INHIBIT"


def test_rt_priority_out_of_range_is_a_config_error_naming_the_flag():
    from monitor.cli.run import request_realtime_priority
    from monitor.errors import ConfigError

    with pytest.raises(ConfigError, match="--rt-priority"):
        request_realtime_priority(150)


@pytest.mark.parametrize("interface, guarded", [("socketcan", True), ("virtual", True), ("pcan", False)])
def test_the_lag_guard_is_on_only_where_frames_carry_local_clock_stamps(monkeypatch, interface, guarded):
    """service.max_lag_periods reaches the daemon for socketcan and the virtual
    bus; an interface stamping with its own (hardware) clock gets no guard."""
    import math

    from tests.service_harness import run_cli_with_fake_daemon

    code, made = run_cli_with_fake_daemon(monkeypatch, ["run", "--interface", interface, "--channel", "test-lag-guard"])
    assert code == 0
    period = 0.01
    if guarded:
        assert made["max_lag_s"] == pytest.approx(3.0 * period)
    else:
        assert math.isinf(made["max_lag_s"])


def test_output_reader_that_goes_away_ends_without_a_traceback():
    """`stabmon check-config | head`: the reader closes the pipe before the
    report is written; the command stops quietly (exit 1), no traceback."""
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written
    e = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "monitor", "check-config", str(DEFAULT)], stdout=w,
                          stderr=subprocess.PIPE, text=True, timeout=300, cwd=ROOT, env=e)
    os.close(w)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, proc.stderr
