"""Replay (monitor.replay.engine): virtual-time cycles, cycles.csv and
summary.json contents, formats, corrupt logs, and agreement with the daemon."""

from __future__ import annotations

import csv
import gzip
import json
import pathlib

import can
import numpy as np
import pytest

from monitor.replay import summary as summ
from monitor.replay.engine import replay_log
from monitor.sim.can_output import write_candump
from monitor.sim.car import CarSetup, SimulatedCar
from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre

T0 = 1700000000.0
WHEEL_SPEEDS_ID = 0xB0
SUMMARY_KEYS = {"log", "frames", "cycles", "duration_s", "rejected_frames", "transitions", "excitations"}
EXCITATION_KEYS = {"t_start", "t_end", "first_abort_t", "first_abort_reason", "lookup_first_unstable_t", "rear_slip_first_trip_t"}


@pytest.fixture(scope="module")
def excited_run():
    """4 s straight at 40 km/h with an excitation requested at 1 s (open loop)."""
    exc = ExcitationSchedule(torque_nm=400.0, bias=0.5, start_s=1.0, ramp_s=0.3, hold_s=1.0)
    car = SimulatedCar(build_manoeuvre("straight", speed_kmh=40.0, duration_s=4.0, excitation=exc), CarSetup(time_origin=T0))
    frames = car.run()
    return frames, car.outcome()


def _write_log(path, frames):
    if str(path).endswith(".log.gz"):
        plain = path.with_suffix("")
        write_candump(frames, plain)
        path.write_bytes(gzip.compress(plain.read_bytes()))
        plain.unlink()
    elif str(path).endswith(".log"):
        write_candump(frames, path)
    else:
        with can.Logger(str(path)) as w:
            for m in frames:
                w.on_message_received(m)


def test_replay_writes_cycles_csv_and_summary_with_the_issue_fields(tmp_path, make_core, excited_run):
    frames, outcome = excited_run
    log_path = tmp_path / "straight40.log.gz"
    _write_log(log_path, frames)
    res = replay_log(log_path, make_core(), period_s=0.01, out_dir=tmp_path / "out", plots=True)
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["log"] == str(log_path)
    assert summary["frames"] == len(frames)
    keys = sum(1 for m in frames if m.arbitration_id == WHEEL_SPEEDS_ID)
    assert summary["cycles"] == keys + summary["timer_cycles"] and summary["timer_cycles"] == 0
    assert summary["duration_s"] == pytest.approx(frames[-1].timestamp - frames[0].timestamp, abs=2e-6)
    assert isinstance(summary["rejected_frames"], dict) and summary["rejected_frames"]["unknown_id"] == 0
    # the first transition is the first cycle; every entry has the four fields
    tr = summary["transitions"]
    assert tr[0]["t"] == pytest.approx(
        next(m.timestamp for m in frames if m.arbitration_id == WHEEL_SPEEDS_ID) - frames[0].timestamp, abs=2e-6
    )
    assert all(set(e) == {"t", "command", "state", "reason"} for e in tr)
    # one excitation, from the controller's "applying" flag; times since the log's first frame
    (exc,) = summary["excitations"]
    assert set(exc) == EXCITATION_KEYS
    assert summary["excitation_signal"] == "excitation_active"
    t_apply = outcome["excitation"]["t_apply"] - (frames[0].timestamp - T0)
    assert exc["t_start"] == pytest.approx(t_apply, abs=0.03)
    assert exc["t_end"] - exc["t_start"] == pytest.approx(0.3 + 1.0 + 0.3, abs=0.06)
    # never permitted (no table), so aborted as unpermitted from the first applied cycle on
    assert exc["first_abort_reason"] == "unpermitted_excitation"
    assert t_apply - 0.01 <= exc["first_abort_t"] <= t_apply + 0.05
    # cycles.csv: header = t, trigger, the pipeline's record; one row per cycle
    with open(out / "cycles.csv", newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert header[:2] == ["t", "trigger"] and {"command", "state", "reason", "lookup_stable", "rear_slip_tripped",
                                                "beta_rad", "rear_slip_alpha_rad", "margin", "mu_tires",
                                                "mu_tires_sigma", "mu_lower_bound", "mu_believed",
                                                "friction_mismatch", "utilization_rear_believed",
                                                "utilization_tripped"} <= set(header)
    assert len(body) == summary["cycles"] == res.cycles
    assert all(len(r) == len(header) for r in body)
    col = {name: i for i, name in enumerate(header)}
    t_csv = np.array([float(r[col["t"]]) for r in body])
    assert np.all(np.diff(t_csv) > 0) and t_csv[0] == pytest.approx(tr[0]["t"], abs=1e-6)
    assert {r[col["trigger"]] for r in body} == {"key"}
    # the speed estimate in the CSV is the car's speed (SI: m/s)
    vx = np.array([float(r[col["vx_mps"]]) for r in body if r[col["vx_mps"]]])
    assert np.median(vx) == pytest.approx(40 / 3.6, rel=0.03)
    for name in ("monitors.png", "beta_r_plane.png", "monitor_comparison.png", "friction.png"):
        assert (out / name).stat().st_size > 10_000


def test_silence_in_a_log_makes_timer_cycles_in_log_time(make_core, excited_run, tmp_path):
    frames, _ = excited_run
    t_cut = frames[0].timestamp + 1.5
    gapped = [m for m in frames if not (t_cut <= m.timestamp < t_cut + 0.5)]
    p = tmp_path / "gap.log"
    _write_log(p, gapped)
    res = replay_log(p, make_core(), period_s=0.01)
    t = res.table.numeric("t")
    trig = res.table.strings("trigger")
    timer_t = t[trig == "timer"]
    assert 45 <= len(timer_t) <= 52 and res.summary["timer_cycles"] == len(timer_t)
    assert np.allclose(np.diff(timer_t), 0.01, atol=1e-6)
    last_key_before = t[(trig == "key") & (t < timer_t[0])][-1]
    assert timer_t[0] - last_key_before == pytest.approx(0.015, abs=1e-6)
    # the monitor saw the silence: the inputs timed out during the gap
    reasons = set(res.table.strings("reason")[trig == "timer"][10:])
    assert reasons == {"SIGNAL_TIMEOUT"}


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".trc", ".csv"])
def test_every_format_gives_the_same_decisions(make_core, excited_run, tmp_path, suffix):
    frames, _ = excited_run
    ref_path = tmp_path / "ref.log"
    _write_log(ref_path, frames[:1500])
    other = tmp_path / f"same{suffix}"
    _write_log(other, frames[:1500])
    a = replay_log(ref_path, make_core(), period_s=0.01)
    b = replay_log(other, make_core(), period_s=0.01)
    assert b.cycles == a.cycles
    for name in ("command", "state", "reason"):
        assert list(b.table.strings(name)) == list(a.table.strings(name))
    assert np.allclose(b.table.numeric("t"), a.table.numeric("t"), atol=2e-5)
    assert np.allclose(b.table.numeric("vx_mps"), a.table.numeric("vx_mps"), atol=1e-3, equal_nan=True)


def test_corrupt_line_is_reported_and_the_rest_replayed(make_core, excited_run, tmp_path):
    frames, _ = excited_run
    p = tmp_path / "bad.log"
    _write_log(p, frames)
    lines = p.read_text().splitlines()
    lines[500] = "(1700000001.0) can0 0B0#NOTHEX"
    p.write_text("\n".join(lines) + "\n")
    res = replay_log(p, make_core(), period_s=0.01, out_dir=tmp_path / "o", plots=False)
    assert res.frames == len(frames) - 1
    (prob,) = res.problems
    assert prob.where == "line 501" and str(p) in str(prob)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["unreadable"] == [{"where": "line 501", "what": prob.what, "fatal": False}]


def test_replay_and_daemon_decide_the_same(make_core, excited_run, tmp_path):
    """The daemon (virtual time, scripted bus) and the replay of the same
    frames produce the same command/state/reason sequence."""
    from monitor.runtime.busio_link import BusLink, BusSettings
    from monitor.runtime.daemon import Daemon
    from monitor.runtime.sdnotify import SdNotifier
    from tests.service_harness import BusScript, FakeClock, ScriptedBus

    frames, _ = excited_run
    p = tmp_path / "same.log"
    _write_log(p, frames)
    logged = list(can.LogReader(str(p)))  # the daemon gets the log's (rounded) timestamps too
    rep = replay_log(p, make_core(), period_s=0.01)

    clock = FakeClock(logged[0].timestamp)
    script = BusScript(logged)
    link = BusLink(BusSettings("scripted", "x", {}, "test"), factory=lambda **kw: ScriptedBus(script, clock),
                   clock=clock, sleep=clock.sleep)
    decided = []
    end = logged[-1].timestamp

    def on_cycle(out, lat):
        decided.append((out.t, out.decision.command.name, out.decision.state.name, out.decision.reason.name))
        if clock.now >= end:
            daemon.stop()

    daemon = Daemon(make_core(), link, period_s=0.01, fallback_delay_s=0.015, notifier=SdNotifier({}),
                    clock=clock, on_cycle=on_cycle)
    daemon.run()
    n = rep.cycles
    t0 = logged[0].timestamp
    assert len(decided) >= n
    assert [d[1:] for d in decided[:n]] == list(zip(rep.table.strings("command"), rep.table.strings("state"),
                                                   rep.table.strings("reason")))
    assert np.allclose([d[0] - t0 for d in decided[:n]], rep.table.numeric("t"), atol=1e-6)


# -- summary functions -----------------------------------------------------------------
def test_transitions_and_excitations_from_arrays():
    t = np.arange(12) * 0.01
    cmd = ["INHIBIT"] * 3 + ["ACTIVATE"] * 4 + ["ABORT"] * 2 + ["INHIBIT"] * 3
    st = ["STANDBY", "ARMED", "ARMED"] + ["ACTIVE"] * 4 + ["ABORTED"] * 5
    rsn = ["none"] * 7 + ["outside_region"] * 5
    tr = summ.transitions(t, cmd, st, rsn)
    assert [(e["t"], e["command"], e["state"]) for e in tr] == [
        (0.0, "INHIBIT", "STANDBY"), (0.01, "INHIBIT", "ARMED"), (0.03, "ACTIVATE", "ACTIVE"),
        (0.07, "ABORT", "ABORTED"), (0.09, "INHIBIT", "ABORTED")]
    active = np.zeros(12, bool)
    active[3:9] = True
    active[10] = True  # 20 ms after the first run ends: merged with min_gap 25 ms, separate with 1 ms
    lookup_unstable = np.zeros(12, bool)
    lookup_unstable[6:] = True
    rear = np.zeros(12, bool)
    rear[8] = True
    ex = summ.excitations(t, active, np.asarray(cmd, object) == "ABORT", rsn, lookup_unstable, rear, min_gap_s=0.025)
    assert len(ex) == 1
    e = ex[0]
    assert (e["t_start"], e["t_end"], e["first_abort_t"], e["first_abort_reason"]) == (0.03, 0.1, 0.07, "outside_region")
    assert (e["lookup_first_unstable_t"], e["rear_slip_first_trip_t"]) == (0.06, 0.08)
    two = summ.excitations(t, active, np.zeros(12, bool), rsn, np.zeros(12, bool), np.zeros(12, bool), min_gap_s=0.001)
    assert [(x["t_start"], x["t_end"]) for x in two] == [(0.03, 0.08), (0.1, 0.1)]
    assert all(x["first_abort_t"] is None and x["lookup_first_unstable_t"] is None for x in two)
    assert summ.excitations(t, np.zeros(12, bool), np.zeros(12, bool), rsn, lookup_unstable, rear) == []


def test_summary_read_in_parts_is_the_summary_of_the_whole(tmp_path):
    """build_summary reads the rows a part at a time (memory flat in the
    log's length): for any part size, from a table in memory and from the
    streamed kept columns, the summary equals the summary functions over the
    whole arrays, with excitations, transitions and aborts across the parts'
    borders."""
    from monitor.replay.cycle_output import CycleStream
    from monitor.replay.engine import CycleTable, build_summary

    rng = np.random.default_rng(3)
    n = 5000
    t = np.round(np.arange(n) * 0.01 + 0.003, 6)
    cmd = np.array(["INHIBIT", "ACTIVATE", "ABORT"], dtype=object)[np.cumsum(rng.random(n) < 0.02) % 3]
    st = np.where(cmd == "ACTIVATE", "ACTIVE", np.where(cmd == "ABORT", "ABORTED", "STANDBY")).astype(object)
    rsn = np.where(cmd == "ABORT", "Outside_Region", "none").astype(object)
    active = (np.sin(np.arange(n) / 37.0) > 0.6) & (rng.random(n) > 0.02)  # runs with one-cycle gaps (merged)
    lookup_stable = (rng.random(n) > 0.05).astype(float)
    rear = (rng.random(n) < 0.01).astype(float)
    cols = ("t", "trigger", "command", "state", "reason", "excitation_active", "excitation_active_status",
            "excitation_request", "excitation_request_status", "lookup_stable", "rear_slip_tripped")
    rows = [(float(t[i]), "key", cmd[i], st[i], rsn[i], float(active[i]), "ok", 0.0, "not_mapped",
             lookup_stable[i], rear[i]) for i in range(n)]
    low = [r.lower() for r in rsn]
    want_tr = summ.transitions(t, cmd, st, low)
    want_ex = summ.excitations(t, active, cmd == "ABORT", low, lookup_stable == 0, rear == 1)
    assert len(want_ex) > 5 and len(want_tr) > 20  # borders are crossed

    class Core:
        @staticmethod
        def rejected() -> dict:
            return {}

    s = CycleStream(cols, tmp_path / "out", block=333)
    s.rows.extend(rows)
    s.flush()
    stored = s.finish()
    for table in (CycleTable(cols, rows), stored):
        for chunk in (1, 7, 256, 10**9):
            got = build_summary(tmp_path, table, n, float(t[-1]), Core(), [], 0, 1.0, chunk=chunk)
            assert got["transitions"] == want_tr, (type(table).__name__, chunk)
            assert got["excitations"] == want_ex, (type(table).__name__, chunk)
            assert got["aborts"] == int(np.count_nonzero(cmd == "ABORT"))
            assert got["excitation_signal"] == "excitation_active"
    s.close()


def test_realtime_replay_paces_the_log_onto_a_bus(make_core, excited_run, tmp_path):
    import time
    import uuid

    from monitor.runtime.busio_link import BusLink, BusSettings

    frames, _ = excited_run
    part = [m for m in frames if m.timestamp - frames[0].timestamp < 1.0]
    p = tmp_path / "part.log"
    _write_log(p, part)
    channel = f"stabmon-rt-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel)
    link = BusLink(BusSettings("virtual", channel, {}, "test"))
    link.open()
    try:
        t = time.perf_counter()
        res = replay_log(p, make_core(), period_s=0.01, pace=link, send_commands=True)
        wall = time.perf_counter() - t
        got = []
        while (m := listener.recv(0.1)) is not None:
            got.append(m)
    finally:
        link.close()
        listener.shutdown()
    assert wall >= 0.95 * (part[-1].timestamp - part[0].timestamp)  # not faster than recorded
    monitor_ids = {0x80, 0x3F0, 0x3F1, 0x3F2}  # MonitorCommand, MonitorDiagnostics, MonitorMargins, MonitorFriction
    played = [m for m in got if m.arbitration_id not in monitor_ids]
    commands = [m for m in got if m.arbitration_id == 0x80]
    assert [(m.arbitration_id, bytes(m.data)) for m in played] == [(m.arbitration_id, bytes(m.data)) for m in part]
    assert len(commands) == res.cycles  # --send-commands: the replay's own command frame per cycle
    gaps = np.diff([m.timestamp for m in played])
    rec_gaps = np.diff([m.timestamp for m in part])
    assert np.median(np.abs(gaps - rec_gaps)) < 2e-3  # the recorded spacing, give or take the scheduler


def test_cycles_csv_reads_back_with_the_csv_module(tmp_path):
    """write_csv's rules, read back by the csv module: NaN blanking, quoting
    of text cells with commas/quotes/line breaks, an int column holding a
    float later, a cell of another type (the per-cell path)."""
    from monitor.replay.engine import CycleTable
    from tests.test_replay_stream import tricky_rows

    cols, rows = tricky_rows()
    table = CycleTable(cols, rows)
    one = tmp_path / "one.csv"
    table.write_csv(one)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.csv"]
    back = list(csv.reader(one.open(newline="")))
    assert back[0] == list(cols) and len(back) == len(rows) + 1
    assert back[1 + 7000][6] == 'say "hi"\nnow' and back[1][5] == "((1, 0), (2, 3))" and back[1][3] == ""


def test_cycles_csv_empties_exactly_the_nan_cells(tmp_path):
    """NaN cells are empty whether their column is NaN in every row (an
    unmapped signal), in some rows or next to another NaN; a NaN in the
    first column and a quoted text ending in "nan" stay as they are, a
    text cell "nan" is empty."""
    from monitor.replay.engine import CycleTable

    nan = float("nan")
    cols = ("t", "unmapped", "x", "also_unmapped", "time", "note", "last")
    rows = [(0.0, nan, 1.5, nan, nan, "a,nan", nan),
            (nan, nan, nan, nan, 1.7e9, "nan", -0.0),
            (0.02, nan, nan, nan, nan, "ok", nan)]
    p = tmp_path / "c.csv"
    CycleTable(cols, rows).write_csv(p)
    assert p.read_text().splitlines() == [
        ",".join(cols),
        '0,,1.5,,,"a,nan",',
        "nan,,,,1700000000.000000,,-0",
        "0.02,,,,,ok,",
    ]


def test_logs_replayed_in_worker_processes_give_the_same_outputs_in_order(excited_run, tmp_path):
    """`stabmon replay --jobs 2` forks workers (in a fresh process: the test
    session runs other threads, and replay_logs forks only without them): the
    same summaries (but the replay's own timing) and byte-identical
    cycles.csv as `--jobs 1`, the logs reported in their order; a truncated
    log's problem comes back from its worker too (exit 2 either way)."""
    import os
    import subprocess
    import sys

    if not hasattr(os, "fork"):
        pytest.skip("no os.fork on this platform: replay_logs runs the logs one after the other")
    frames, _ = excited_run
    logs = []
    for k, n in enumerate((len(frames), len(frames) // 2, len(frames) // 3)):
        p = tmp_path / f"drive{k}.log"
        _write_log(p, frames[:n])
        logs.append(p)
    text = logs[2].read_text().splitlines()
    logs[2].write_text("\n".join(text[:-1]) + "\n" + text[-1][: len(text[-1]) // 2])  # a truncated last line
    runs = {}
    for jobs in ("1", "2"):
        proc = subprocess.run([sys.executable, "-m", "monitor", "replay", *map(str, logs), "--no-plots",
                               "--out", str(tmp_path / f"jobs{jobs}"), "--jobs", jobs],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 2, proc.stderr  # the truncated log
        assert "drive2.log: line" in proc.stderr and "Traceback" not in proc.stderr + proc.stdout
        runs[jobs] = proc.stderr + proc.stdout
    assert "in 2 worker processes" in runs["2"] and "worker processes" not in runs["1"]
    for out in (runs["1"], runs["2"]):  # one result line per log, in the order named
        order = [out.find(f"drive{k}.log: ") for k in range(3)]
        assert -1 not in order and order == sorted(order), out
    for k in range(3):
        a, b = tmp_path / "jobs1" / f"drive{k}", tmp_path / "jobs2" / f"drive{k}"
        assert (a / "cycles.csv").read_bytes() == (b / "cycles.csv").read_bytes()
        sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
        for key in ("replay_wall_s", "replay_speed_x_realtime"):
            sa.pop(key, None), sb.pop(key, None)
        assert sa == sb
        assert sa["cycles"] > 0


def test_a_replay_worker_that_dies_is_a_clear_error_not_a_hang(tmp_path):
    """A worker killed mid-replay (out of memory, say): replay_logs raises a
    StabmonError naming the logs, instead of waiting for it forever (in a
    fresh process, where replay_logs forks)."""
    import os
    import subprocess
    import sys

    if not hasattr(os, "fork"):
        pytest.skip("no os.fork on this platform")
    root = pathlib.Path(__file__).resolve().parents[1]
    logs = [str(root / "replay" / "straight_30kmh_mu1.0_control.log.gz"),
            str(root / "replay" / "straight_30kmh_mu0.3_control.log.gz")]
    script = f"""
import os, signal, sys
from monitor.errors import StabmonError
from monitor.replay.engine import replay_logs
parent = os.getpid()
def make_core():
    if os.getpid() != parent:
        os.kill(os.getpid(), signal.SIGKILL)
    raise AssertionError("make_core ran in the parent: no workers")
try:
    replay_logs({logs!r}, make_core, period_s=0.01, fallback_delay_s=0.015, out_root=None, plots=False, jobs=2)
except StabmonError as exc:
    print("error:", exc)
    sys.exit(0)
sys.exit(1)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=root)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "worker process ended abruptly" in proc.stdout and "straight_30kmh_mu1.0_control" in proc.stdout
    assert "--jobs 1" in proc.stdout


def test_numeric_columns_are_kept_until_rows_are_added():
    from monitor.replay.engine import CycleTable

    table = CycleTable(("t", "x", "state"), [(0.0, 1, "INIT"), (0.01, float("nan"), "ARMED")])
    x = table.numeric("x")
    assert np.array_equal(x, [1.0, np.nan], equal_nan=True) and table.numeric("x") is x
    with pytest.raises(ValueError):
        x[0] = 5.0  # shared by every caller: read-only
    assert np.isnan(table.numeric("state")).all() and np.isnan(table.numeric("absent")).all()
    table.rows.append((0.02, 3, "ACTIVE"))
    assert table.numeric("x").tolist()[2] == 3.0 and len(table.numeric("absent")) == 3
