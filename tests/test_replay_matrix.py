"""The thesis matrix in replay/: `stabmon replay replay/*` reproduces the
expected outcomes (no ABORT in stable runs, ABORT before the loss of control
in unstable ones), and which monitor flags first is reported, not assumed."""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from monitor.replay.verdict import expected_path_for
from monitor.sim.replay_set import MATRIX, generate_case

ROOT = pathlib.Path(__file__).resolve().parents[1]
REPLAY = ROOT / "replay"
#: abort reasons that mean the inputs were bad, not that the car was unstable
INPUT_REASONS = {"signal_timeout", "signal_invalid", "internal_error", "none"}
#: reasons of the monitor judging friction, utilization or the region (not the wheel-lock rule)
JUDGED_REASONS = {"friction_mismatch", "utilization_limit", "outside_region", "no_region", "rear_slip_limit"}


def test_replay_folder_holds_the_matrix_with_expected_outcomes():
    logs = sorted(REPLAY.glob("*.log.gz"))
    assert sorted(p.name for p in logs) == sorted(f"{c.name}.log.gz" for c in MATRIX)
    total = sum(p.stat().st_size for p in REPLAY.iterdir())
    assert total < 5e6  # "a few MB"
    kinds = {(c.manoeuvre, c.speed_kmh) for c in MATRIX}
    assert kinds == {("straight", 30.0), ("constant-radius", 30.0), ("constant-radius", 55.0), ("step-steer", 65.0)}
    for log in logs:
        exp = json.loads(expected_path_for(log).read_text())
        assert isinstance(exp["stable"], bool)
        assert (exp["loss_of_control_t"] is None) == exp["stable"]
        assert (exp["excitation"] is None) == log.name.endswith("_control.log.gz")
    # the matrix has both outcomes among the excitation runs; the controls are all stable
    excited = [json.loads(expected_path_for(p).read_text()) for p in logs if "_excitation" in p.name]
    assert any(e["stable"] for e in excited) and any(not e["stable"] for e in excited)
    assert all(json.loads(expected_path_for(p).read_text())["stable"] for p in logs if "_control" in p.name)


def test_generator_reproduces_an_expected_outcome(tmp_path):
    case = next(c for c in MATRIX if c.name == "constant_radius_55kmh_mu0.3_excitation")
    _, fresh = generate_case(case, tmp_path)
    stored = json.loads((REPLAY / f"{case.name}.expected.json").read_text())
    assert fresh["stable"] == stored["stable"] is False
    assert fresh["loss_of_control_t"] == pytest.approx(stored["loss_of_control_t"], abs=0.05)
    assert fresh["frames"] == stored["frames"]


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """`stabmon replay replay/* --no-plots` once for the module."""
    out = tmp_path_factory.mktemp("matrix")
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    paths = sorted(str(p) for p in REPLAY.iterdir())
    proc = subprocess.run([sys.executable, "-m", "monitor", "replay", *paths, "--out", str(out), "--no-plots"],
                          capture_output=True, text=True, timeout=900, cwd=ROOT, env=env)
    summaries = {json.loads(p.read_text())["log"].split("/")[-1]: json.loads(p.read_text())
                 for p in out.glob("*/summary.json")}
    return proc, summaries, out


def test_stabmon_replay_reproduces_the_expected_outcomes(replayed, record_property):
    proc, summaries, _ = replayed
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(summaries) == len(MATRIX)
    report = []
    for name, s in sorted(summaries.items()):
        exp = json.loads(expected_path_for(REPLAY / name).read_text())
        v = s["verdict"]
        aborts = [e for e in s["transitions"] if e["command"] == "ABORT"]
        if exp["stable"]:
            assert not aborts, f"{name}: ABORT in a stable run: {aborts[0]}"
        else:
            assert aborts, f"{name}: no ABORT in an unstable run"
            assert aborts[0]["t"] <= exp["loss_of_control_t"], f"{name}: ABORT at {aborts[0]['t']} after the loss of control"
            assert aborts[0]["reason"] not in INPUT_REASONS, f"{name}: aborted for {aborts[0]['reason']}"
            # the monitor had let the excitation start (ACTIVATE), then stopped it
            assert any(e["command"] == "ACTIVATE" for e in s["transitions"] if e["t"] < aborts[0]["t"])
            if exp["friction_estimate"] > exp["mu"]:
                # a too-high friction estimate: judged (friction, utilization, region), >= 0.3 s ahead
                assert aborts[0]["reason"] in JUDGED_REASONS, f"{name}: first ABORT {aborts[0]['reason']}"
                assert aborts[0]["t"] <= exp["loss_of_control_t"] - 0.3, f"{name}: ABORT at {aborts[0]['t']}"
        assert v["ok"]
        if exp["excitation"] is not None:
            report.append((name, v["first_monitor_to_flag"], v["lookup_first_unstable_t"], v["rear_slip_first_trip_t"],
                           v["first_abort_reason"], v["abort_lead_s"]))
    # reported, not assumed: does the lookup monitor flag before the rear-slip monitor?
    lines = [f"{n}: first={m} lookup={lk} rear_slip={rs} abort={r} lead={lead}" for n, m, lk, rs, r, lead in report]
    record_property("monitor_order", "; ".join(lines))
    print("\n".join(lines))


def test_stable_excitation_runs_were_activated(replayed):
    """A stable excitation run is only informative if the monitor let it run."""
    _, summaries, _ = replayed
    for name, s in summaries.items():
        if "_excitation" in name and s["verdict"]["expected_stable"]:
            assert any(e["command"] == "ACTIVATE" for e in s["transitions"]), f"{name}: never ACTIVATE"


def test_cycles_csv_of_a_real_run_parses(replayed):
    """With the region table the record holds text with commas (the grid
    cell); the CSV quotes it, every row has every column."""
    import csv

    _, summaries, out = replayed
    path = out / "constant_radius_55kmh_mu0.3_excitation" / "cycles.csv"
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert len(body) == summaries["constant_radius_55kmh_mu0.3_excitation.log.gz"]["cycles"]
    assert all(len(r) == len(header) for r in body)
    cells = [r[header.index("lookup_cell")] for r in body]
    assert any(c.startswith("((") and "," in c for c in cells)
    assert {r[header.index("command")] for r in body} >= {"INHIBIT", "ACTIVATE", "ABORT"}


def _drive_after_drive(names: list[str], gap_s: float, path: pathlib.Path) -> list[tuple[str, float, float, dict]]:
    """One log of the matrix's runs one after another (each cut 1 s after its excitation ends, or 0.5 s
    after its loss of control), ``gap_s`` of silence between them; returns (name, start [s since the
    log's first frame], length played [s], expected) per run."""
    import gzip

    from monitor.replay.logread import LogSource

    lines, t0, runs = [], 0.0, []
    for name in names:
        exp = json.loads((REPLAY / f"{name}.expected.json").read_text())
        until = exp["loss_of_control_t"] + 0.5 if exp["loss_of_control_t"] is not None else exp["excitation"]["t_end"] + 1.0
        msgs = [m for m in LogSource(REPLAY / f"{name}.log.gz") if not m.is_error_frame]
        first = msgs[0].timestamp
        runs.append((name, t0, until, exp))
        for m in msgs:
            if m.timestamp - first <= until:
                lines.append(f"({t0 + m.timestamp - first:.6f}) can0 {m.arbitration_id:03X}#{bytes(m.data).hex().upper()}")
        t0 += until + gap_s
    with gzip.open(path, "wt") as fh:
        fh.write("\n".join(lines) + "\n")
    return runs


def test_drive_after_drive_each_is_judged_on_its_own_state(tmp_path, replayed):
    """A daemon hears drive after drive with 3 s of silence between (every input times out): each
    unstable excitation run (the rear locks, the car spins) followed by a stable one, then the other
    stable ones. What the estimators integrated in one drive must not carry into the next: every
    stable run is permitted and not aborted, every unstable one aborted before its loss of control for
    a reason of the car's, and the speed and side-slip estimates follow the same log replayed alone
    (speed within 0.15 m/s from 0.2 s into the drive, side-slip within 0.2 deg from 1 s). The
    accelerometer biases it learnt it keeps, and each of the matrix's runs was simulated with sensors
    of its own: hence the speed's tolerance (a bias 0.05 m/s^2 apart, integrated while both axles
    slip)."""
    import csv

    # each unstable run followed by a stable one; the straight run after the step steer's spin (the
    # daemon-over-vcan tests hear these two in this order)
    order = ["constant_radius_30kmh_mu0.3_excitation", "constant_radius_30kmh_mu1.0_excitation",
             "constant_radius_55kmh_mu0.3_excitation", "constant_radius_55kmh_mu1.0_excitation",
             "step_steer_65kmh_mu0.3_excitation", "straight_30kmh_mu0.3_excitation",
             "step_steer_65kmh_mu1.0_excitation", "straight_30kmh_mu1.0_excitation"]
    assert sorted(order) == sorted(c.name for c in MATRIX if c.name.endswith("_excitation"))
    log = tmp_path / "drives.log.gz"
    runs = _drive_after_drive(order, 3.0, log)
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    proc = subprocess.run([sys.executable, "-m", "monitor", "replay", str(log), "--out", str(out), "--no-plots"],
                          capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    transitions = json.loads(next(out.glob("*/summary.json")).read_text())["transitions"]
    rows = list(csv.DictReader(open(next(out.glob("*/cycles.csv")))))
    t_rows = np.array([float(r["t"]) for r in rows])
    _, _, alone_out = replayed
    ends = [start for _, start, _, _ in runs[1:]] + [math.inf]
    for (name, start, played, exp), end in zip(runs, ends):
        here = [e for e in transitions if start <= e["t"] < end]
        if exp["stable"]:
            assert any(e["command"] == "ACTIVATE" for e in here), f"{name} after {order[:order.index(name)]}: {here}"
            assert not any(e["command"] == "ABORT" for e in here), f"{name}: {here}"
        else:
            aborts = [e for e in here if e["command"] == "ABORT"]
            assert aborts and aborts[0]["reason"] not in INPUT_REASONS, f"{name}: {here}"
            assert aborts[0]["t"] - start <= exp["loss_of_control_t"], f"{name}: {aborts[0]}"
        own = list(csv.DictReader(open(alone_out / name / "cycles.csv")))
        t_own = np.array([float(r["t"]) for r in own])
        for col, t_from, tol in (("vx_mps", 0.2, 0.15), ("beta_rad", 1.0, math.radians(0.2))):
            k = np.flatnonzero((t_rows >= start + t_from) & (t_rows <= start + played))
            j = np.clip(np.searchsorted(t_own, t_rows[k] - start - 1e-4), 0, len(own) - 1)
            mine = np.array([float(rows[i][col] or "nan") for i in k])
            theirs = np.array([float(own[i][col] or "nan") for i in j])
            both = np.isfinite(mine) & np.isfinite(theirs)
            assert both.sum() > 0.8 * k.size, (name, col)
            assert np.max(np.abs(mine[both] - theirs[both])) < tol, (name, col, np.max(np.abs(mine[both] - theirs[both])))
