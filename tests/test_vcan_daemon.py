"""The daemon (`stabmon run`) as users run it, on a real kernel's vcan0 with can-utils.

1. canplayer plays a replay/ log in real time, candump -L records, cantools decode reads
   the recording against dbc/: ABORT (with a stability reason) for an unstable run, none
   for a stable one;
2. the closed-loop simulator and the daemon as two processes over vcan0;
3. a ``cangen -g 0`` flood of an unrelated ID while the daemon runs;
4. ``ip link set vcan0 down`` / ``up`` during a run;
5. SIGTERM: the last command frame is INHIBIT and the exit code 0.

Each test skips with the precise reason while what it needs (the ``run`` or
``simulate`` command, a replay log with its expected outcome) does not exist.
They run directly where vcan0 exists, else all in one QEMU guest boot (tests/vcan).
"""

from __future__ import annotations

import bisect
import json
import os
import time

import pytest

from tests.vcan.canutils import Frame, Process, Recorder, link_counters, missing_tools, set_link
from tests.vcan.daemon import (
    START_TIMEOUT_S,
    CommandWatch,
    DaemonProcess,
    MonitorDatabase,
    ReplayCase,
    cantools_decode,
    command_help,
    command_missing,
    monitor_database,
    pick_case,
    read_log_frames,
    stabmon_argv,
    wait_for,
    write_player_log,
)
from tests.vcan.flood import Flood

pytest_plugins = ["tests.vcan.pytest_plugin"]
#: opt-in (``-m vcan_daemon``): under QEMU software emulation (TCG; KVM hangs here)
#: the guest runs Python about 18x slower than the host, so the daemon and the
#: simulator hold their 10 ms cycle only on a quiet host and these tests then fail
#: on timing, not on logic; on a host with vcan0 or a KVM guest they are meant to
#: run. See README "Tests on a real kernel's vcan0".
pytestmark = [pytest.mark.vcan, pytest.mark.vcan_daemon]

CHANNEL = "vcan0"
RUN_OPTIONS = ("--interface", "--channel", "--log-format", "--rt-priority")
SIMULATE_OPTIONS = ("--closed-loop", "--interface", "--channel")
#: abort reasons that mean the daemon did not get the inputs right, not that the car was unstable
INPUT_REASONS = {"NONE", "SIGNAL_TIMEOUT", "SIGNAL_INVALID", "INTERNAL_ERROR", ""}


# --- requirements (skip with the reason) -------------------------------------------


@pytest.fixture
def mdb() -> MonitorDatabase:
    db = monitor_database()
    if isinstance(db, str):
        pytest.skip(db)
    return db


def _require_daemon() -> None:
    reason = command_missing("run", RUN_OPTIONS)
    if reason:
        pytest.skip(reason)


def _require_tools(*names: str) -> None:
    missing = missing_tools(names)
    if missing:
        pytest.skip(f"can-utils programs missing: {', '.join(missing)} (apt-get install can-utils)")


def _case(stable: bool) -> ReplayCase:
    case = pick_case(stable=stable, excited=True)
    if isinstance(case, str):
        pytest.skip(case)
    return case


@pytest.fixture
def daemons(tmp_path):
    """Start daemons with ``daemons()``; any still running at teardown get SIGTERM (then SIGKILL)."""
    started: list[DaemonProcess] = []

    def start(name: str = "daemon", extra=()) -> DaemonProcess:
        daemon = DaemonProcess(tmp_path / f"{name}.out", CHANNEL, extra)
        started.append(daemon)
        return daemon

    yield start
    for daemon in started:
        daemon.stop()


def _period_s(mdb: MonitorDatabase) -> float:
    cycle_ms = mdb.command_message.cycle_time
    return cycle_ms / 1000.0 if cycle_ms else 0.01


def _wait_first_command(recorder: Recorder, mdb: MonitorDatabase, daemon: DaemonProcess) -> float:
    """Bus time of the daemon's first command frame (it needs a while to start under emulation)."""
    watch = CommandWatch(recorder, mdb)
    commands = wait_for(watch.commands, START_TIMEOUT_S, "the daemon's first command frame", daemon)
    return commands[0].t


def _play(play_log, tmp_path, name: str = "canplayer") -> Process:
    return Process(["canplayer", "-I", str(play_log), f"{CHANNEL}=can0"], tmp_path / f"{name}.out")


def _replayed(recorder: Recorder, mdb: MonitorDatabase) -> list[Frame]:
    return [f for f in recorder.frames() if f.can_id not in mdb.monitor_ids]


def _assert_complete(replayed: list[Frame], played: list[Frame], what: str = "log") -> None:
    assert [(f.can_id, f.data) for f in replayed] == [(f.can_id, f.data) for f in played], (
        f"the recording holds {len(replayed)} of the {len(played)} frames of the {what}, or not in order"
    )


def _log_time_at(t_bus: float, replayed: list[Frame], played: list[Frame]) -> float | None:
    """Log time (s since its first frame) of the last replayed frame on the bus at or before ``t_bus``."""
    index = bisect.bisect_right([f.t for f in replayed], t_bus) - 1
    return played[index].t if index >= 0 else None


# --- 1. replayed log, candump, cantools decode --------------------------------------------


def test_replayed_logs_abort_the_unstable_run_and_not_the_stable_one(tmp_path, mdb, daemons, record_property):
    """One daemon (started once: slow under emulation) hears a stable, then an unstable replay log."""
    _require_daemon()
    _require_tools("candump", "canplayer", "cansend")
    cases = {"stable": _case(stable=True), "unstable": _case(stable=False)}
    played = {}
    for name, case in cases.items():
        played[name] = write_player_log(read_log_frames(case.log), tmp_path / f"{name}.log", mdb.monitor_ids)
        record_property(f"{name}_log", case.log.name)
    windows = {}
    with Recorder(tmp_path / "rec.log", CHANNEL) as recorder:
        recorder.wait_ready()
        daemon = daemons()
        _wait_first_command(recorder, mdb, daemon)
        for name in cases:
            time.sleep(2.0)  # inputs time out between the drives
            t_start = time.time()
            with _play(tmp_path / f"{name}.log", tmp_path, f"canplayer-{name}") as player:
                code = player.wait(played[name][-1].t + 120)
            assert code == 0, f"canplayer ({name}): {player.text()}"
            windows[name] = (t_start, time.time())
        time.sleep(0.5)
        exit_code = daemon.stop()
        recorder.stop()
    assert exit_code == 0, daemon.text()[-3000:]
    assert recorder.dropped() == 0, f"candump lost {recorder.dropped()} frames; the recording is incomplete"

    decoded = cantools_decode(recorder.path, mdb.path)  # the recording as a user would read it
    commands = [
        (float(values["__t__"]), values[mdb.command_signal], values.get(mdb.reason_signal or "", ""))
        for name, values in decoded
        if name == mdb.command_message.name
    ]
    assert len(commands) == len(mdb.commands(recorder.frames())), "cantools decode skipped command frames"
    replayed_all = _replayed(recorder, mdb)
    for name, case in cases.items():
        t0, t1 = windows[name]
        replayed = [f for f in replayed_all if t0 <= f.t <= t1]
        _assert_complete(replayed, played[name], name)
        t_first, t_last = replayed[0].t, replayed[-1].t
        during = [c for c in commands if t_first <= c[0] <= t_last]
        expected_cycles = (t_last - t_first) / _period_s(mdb)
        record_property(f"{name}_command_frames_per_cycle", round(len(during) / expected_cycles, 3))
        assert len(during) >= 0.5 * expected_cycles, f"{len(during)} command frames in {t_last - t_first:.1f} s of {name} replay"
        aborts = [c for c in during if c[1] == "ABORT"]
        activates = [c for c in during if c[1] == "ACTIVATE"]
        record_property(f"{name}_activate_frames", len(activates))
        if case.stable:
            assert not aborts, (
                f"ABORT in the stable run {case.log.name}: first after log time "
                f"{_log_time_at(aborts[0][0], replayed, played[name])} s, reason {aborts[0][2]}\n{daemon.summary()}"
            )
            # "no ABORT" proves something only if the excitation was permitted
            assert activates, f"no ACTIVATE in the stable run {case.log.name}\n{daemon.summary()}"
            continue
        assert aborts, f"no ABORT while replaying the unstable run {case.log.name}\n{daemon.summary()}"
        t_abort, _, reason = aborts[0]
        t_log = _log_time_at(t_abort, replayed, played[name])
        record_property("first_abort_log_t_s", t_log)
        record_property("first_abort_reason", reason)
        record_property("loss_of_control_t_s", case.loss_of_control_t)
        assert reason not in INPUT_REASONS, f"ABORT for reason {reason!r}: the inputs, not the car's stability"
        if case.loss_of_control_t is not None:
            assert t_log is not None and t_log <= case.loss_of_control_t, (
                f"first ABORT after log time {t_log} s; the car lost control at {case.loss_of_control_t} s"
            )


# --- 2. closed loop: simulator and daemon as two processes -----------------------------------


def _signal_with_choice(message, label: str) -> str | None:
    for sig in message.signals:
        if label in {str(v).upper() for v in (sig.choices or {}).values()}:
            return sig.name
    return None


def test_closed_loop_simulator_against_daemon_over_vcan0(tmp_path, mdb, daemons, record_property):
    _require_daemon()
    reason = command_missing("simulate", SIMULATE_OPTIONS)
    if reason:
        pytest.skip(reason)
    _require_tools("candump", "cansend")
    case = _case(stable=False)  # the manoeuvre that is unstable open loop
    data = case.data
    manoeuvre = str(data.get("manoeuvre", "")).replace("_", "-")
    help_text = command_help("simulate")[1]
    if not manoeuvre or manoeuvre not in help_text:
        pytest.skip(f"{case.expected_file.name} names manoeuvre {manoeuvre!r}, which `stabmon simulate --help` does not list")
    # the same run as the open-loop log, now with the excitation gated by the daemon
    excitation = data.get("excitation") or {}
    direction = data.get("direction")
    args = ["simulate", manoeuvre, "--closed-loop", "--interface", "socketcan", "--channel", CHANNEL]
    if isinstance(data.get("simulate_args"), list):  # the log's own simulator arguments
        args = ["simulate", *map(str, data["simulate_args"]), "--closed-loop", "--interface", "socketcan", "--channel", CHANNEL]
        direction = None
    for option, value in (
        ("--speed", data.get("speed_kmh")), ("--mu", data.get("mu")), ("--radius", data.get("radius_m")),
        ("--steer-deg", data.get("steer_deg")), ("--duration", data.get("duration_s")),
        ("--torque", excitation.get("torque_nm")), ("--bias", excitation.get("bias")),
        ("--start", excitation.get("start_s")), ("--ramp", excitation.get("ramp_s")), ("--hold", excitation.get("hold_s")),
    ):  # fmt: skip
        if value is not None and option in help_text and option not in args:
            args += [option, f"{float(value):g}"]
    if direction in (1, -1) and "--direction" in help_text:
        args += ["--direction", "left" if direction == 1 else "right"]
    outcome_file = tmp_path / "closed_loop.outcome.json"
    if "--outcome" in help_text:
        args += ["--outcome", str(outcome_file)]
    record_property("simulate_args", " ".join(args[1:]))
    request_msg = mdb.message_named(r"^ExcitationRequest$") or mdb.message_named("Excitation")
    assert request_msg is not None, f"{mdb.path.name} has no excitation request message"
    requested_sig = _signal_with_choice(request_msg, "REQUEST")
    applying_sig = _signal_with_choice(request_msg, "APPLYING")
    assert requested_sig and applying_sig, f"{request_msg.name} lacks REQUEST / APPLYING choices"

    with Recorder(tmp_path / "rec.log", CHANNEL, only_ids=[mdb.command_message.frame_id, request_msg.frame_id]) as recorder:
        recorder.wait_ready()
        daemon = daemons()
        _wait_first_command(recorder, mdb, daemon)
        duration = float(data.get("duration_s") or 30.0)
        with Process(stabmon_argv(*args), tmp_path / "simulate.out", cwd=None) as sim:
            sim_code = sim.wait(duration * 3 + START_TIMEOUT_S)
        time.sleep(0.5)
        exit_code = daemon.stop()
        recorder.stop()
    assert sim_code == 0, f"simulator: exit {sim_code}\n{sim.text()[-3000:]}"
    assert exit_code == 0, daemon.text()[-3000:]
    assert recorder.dropped() == 0

    commands = mdb.commands(recorder.frames())
    requests = []
    for f in recorder.frames():
        if f.can_id == request_msg.frame_id:
            values = request_msg.decode(f.data, decode_choices=True)
            requests.append((f.t, str(values[requested_sig]), str(values[applying_sig])))
    t_request = next((t for t, req, _ in requests if req == "REQUEST"), None)
    assert t_request is not None, "the simulator never requested an excitation"
    t_activate = next((c.t for c in commands if c.command == "ACTIVATE" and c.t >= t_request), None)
    assert t_activate is not None, f"the daemon never answered the request with ACTIVATE\n{daemon.summary()}"
    applying = [t for t, _, act in requests if act == "APPLYING"]
    assert applying and applying[0] >= t_activate, "the simulator applied the excitation before ACTIVATE"
    # applied only while the monitor says ACTIVATE, plus the ramp-off after it stops saying so
    ramp_allowance = float(excitation.get("ramp_s") or 0.5) + 0.5
    times = [c.t for c in commands]
    for t in applying:
        index = bisect.bisect_right(times, t) - 1
        if commands[index].command == "ACTIVATE":
            continue
        last_activate = max(c.t for c in commands[: index + 1] if c.command == "ACTIVATE")
        stopped = next(c.t for c in commands if c.t > last_activate)
        assert t - stopped <= ramp_allowance, f"still APPLYING {t - stopped:.2f} s after the monitor stopped ACTIVATE"
    aborts = [c for c in commands if c.command == "ABORT"]
    record_property("aborts", len(aborts))
    if aborts:
        record_property("first_abort_reason", aborts[0].reason)
    if "--outcome" in help_text:
        assert outcome_file.exists(), f"the simulator wrote no {outcome_file.name}:\n{sim.text()[-2000:]}"
        outcome = json.loads(outcome_file.read_text())
        record_property("closed_loop_stable", outcome.get("stable"))
        record_property("open_loop_loss_of_control_t_s", case.loss_of_control_t)
        assert outcome.get("stable") is True, (
            f"{manoeuvre} lost control in closed loop too (at {outcome.get('loss_of_control_t')} s, "
            f"{outcome.get('loss_of_control_criterion')}); open loop at {case.loss_of_control_t} s"
        )


# --- 3. flood of unrelated frames -------------------------------------------------------


def test_cangen_flood_while_daemon_runs(tmp_path, mdb, daemons, record_property):
    _require_daemon()
    _require_tools("candump", "cansend", "cangen")
    flood_id = mdb.free_id()
    period = _period_s(mdb)
    quiet_s, flood_s = 3.0, 10.0
    with Recorder(tmp_path / "rec.log", CHANNEL, exclude_id=flood_id) as recorder:
        recorder.wait_ready()
        daemon = daemons()
        _wait_first_command(recorder, mdb, daemon)
        time.sleep(quiet_s)
        t0 = time.time()
        before = link_counters(CHANNEL)
        with Flood(tmp_path / "cangen.out", CHANNEL, can_id=flood_id) as flood:
            time.sleep(flood_s)
            assert flood.running(), f"cangen exited: {flood.text()}"
            flood.stop()
        t1 = time.time()
        after = link_counters(CHANNEL)
        time.sleep(quiet_s)
        assert daemon.running(), f"the daemon died under the flood:\n{daemon.text()[-3000:]}"
        exit_code = daemon.stop()
        recorder.stop()
    assert exit_code == 0, daemon.text()[-3000:]
    assert recorder.dropped() == 0
    frames = recorder.frames()
    commands = mdb.commands(frames)
    during = [c for c in commands if t0 <= c.t <= t1]
    quiet = [c for c in commands if t0 - quiet_s <= c.t < t0]
    other = [f for f in frames if t0 <= f.t <= t1]
    offered = (after["tx_packets"] - before["tx_packets"]) - len(other)
    gaps = [b.t - a.t for a, b in zip(during, during[1:])]
    rejected = daemon.rejected_total()
    health = daemon.events("health")
    rates = [h.get("frames_per_s", 0) for h in health]
    record_property("flood_offered_per_s", round(offered / (t1 - t0)))
    record_property("daemon_frames_per_s_max", max(rates, default=None))
    record_property("daemon_rejected", rejected)
    record_property("command_frames_per_s_flood", round(len(during) / (t1 - t0), 1))
    record_property("command_frames_per_s_quiet", round(len(quiet) / quiet_s, 1))
    record_property("command_max_gap_s", round(max(gaps), 4) if gaps else None)
    assert offered > 0
    assert quiet, "no command frames before the flood"
    # the command frame keeps coming every cycle: same rate as before the flood, within 10 %
    assert len(during) / (t1 - t0) >= 0.9 * len(quiet) / quiet_s, f"command frames thinned out under the flood\n{daemon.summary()}"
    assert len(during) / (t1 - t0) >= 0.5 / period, f"fewer than half the cycles sent a command during the flood\n{daemon.summary()}"
    assert sum(rejected.values()) > 0, f"the daemon counted no rejected frame; health lines: {health[-2:]}"
    assert daemon.events("health"), "no health line"


# --- 4. link down and up during a run ------------------------------------------------------


def test_link_down_and_up_during_run(tmp_path, mdb, daemons, record_property):
    _require_daemon()
    _require_tools("candump", "canplayer", "cansend")
    if os.geteuid() != 0:
        pytest.skip("`ip link set vcan0 down` needs root (CAP_NET_ADMIN)")
    case = _case(stable=True)
    record_property("log", case.log.name)
    played = write_player_log(read_log_frames(case.log), tmp_path / "play.log", mdb.monitor_ids)
    daemon = daemons()
    # first play: the decisions on fresh inputs
    with Recorder(tmp_path / "before.log", CHANNEL) as before:
        before.wait_ready()
        _wait_first_command(before, mdb, daemon)
        with _play(tmp_path / "play.log", tmp_path, "canplayer1") as player:
            assert player.wait(played[-1].t + 120) == 0, player.text()
        time.sleep(0.3)
    activated_before = any(c.command == "ACTIVATE" for c in mdb.commands(before.frames()))
    t_down = time.time()
    set_link(CHANNEL, up=False)
    try:
        time.sleep(3.0)
        assert daemon.running(), f"the daemon died when vcan0 went down:\n{daemon.text()[-3000:]}"
    finally:
        set_link(CHANNEL, up=True)
    t_up = time.time()
    with Recorder(tmp_path / "after.log", CHANNEL) as after:
        after.wait_ready()
        watch = CommandWatch(after, mdb)
        resumed = wait_for(lambda: [c for c in watch.commands() if c.t > t_up], 60.0,
                           "command frames after vcan0 came back", daemon)  # fmt: skip
        record_property("commands_resumed_after_s", round(resumed[0].t - t_up, 2))
        time.sleep(1.0)
        t_inputs = time.time()
        with _play(tmp_path / "play.log", tmp_path, "canplayer2") as player:
            assert player.wait(played[-1].t + 120) == 0, player.text()
        time.sleep(0.3)
        exit_code = daemon.stop()
    assert exit_code == 0, daemon.text()[-3000:]
    commands = mdb.commands(after.frames())
    replayed = [f for f in after.frames() if f.can_id not in mdb.monitor_ids]
    t_fresh = replayed[0].t if replayed else t_inputs
    stale = [c for c in commands if c.t < t_fresh]
    assert stale, "no command frame between vcan0 coming back and fresh inputs"
    assert all(c.command != "ACTIVATE" for c in stale), "ACTIVATE before the inputs were fresh again"
    assert all(c.command == "INHIBIT" for c in stale if c.t > t_up), {c.command for c in stale}
    # the daemon said something about the outage while it lasted
    records = [r for r in daemon.events() if t_down <= float(r.get("ts", 0)) <= t_up + 10]
    reported = [r for r in records if r.get("level") in ("warning", "error")]
    assert reported, f"no warning/error log line about the outage; log lines then: {records[:5]}"
    record_property("outage_reports", len(reported))
    if activated_before:
        assert any(c.command == "ACTIVATE" for c in commands if c.t >= t_fresh), (
            "ACTIVATE on this log before the outage, never again after it with fresh inputs"
        )


# --- 5. SIGTERM ------------------------------------------------------------------------------


def _sigterm_and_check(daemon: DaemonProcess, recorder: Recorder, mdb: MonitorDatabase) -> list:
    exit_code = daemon.stop()  # SIGTERM to its PID
    time.sleep(0.5)
    recorder.stop()
    assert exit_code == 0, f"exit code {exit_code} after SIGTERM:\n{daemon.text()[-3000:]}"
    commands = mdb.commands(recorder.frames())
    assert commands, "no command frame recorded"
    assert commands[-1].command == "INHIBIT", f"last command frame on the bus: {commands[-1]}"
    return commands


def test_sigterm_last_command_frame_inhibit_exit_0(tmp_path, mdb, daemons, record_property):
    """SIGTERM during an excitation (ACTIVATE) when a stable excitation log exists, else while idle."""
    _require_daemon()
    _require_tools("candump", "cansend")
    case = pick_case(stable=True)
    if isinstance(case, ReplayCase) and missing_tools(["canplayer"]):
        case = "canplayer missing"
    with Recorder(tmp_path / "rec.log", CHANNEL, only_ids=[mdb.command_message.frame_id]) as recorder:
        recorder.wait_ready()
        daemon = daemons()
        _wait_first_command(recorder, mdb, daemon)
        if isinstance(case, ReplayCase):
            played = write_player_log(read_log_frames(case.log), tmp_path / "play.log", mdb.monitor_ids)
            watch = CommandWatch(recorder, mdb)
            with _play(tmp_path / "play.log", tmp_path) as player:
                wait_for(lambda: watch.commands() and watch.commands()[-1].command == "ACTIVATE",
                         played[-1].t + 60, f"ACTIVATE while replaying {case.log.name}", daemon)  # fmt: skip
                record_property("sigterm_while", f"ACTIVATE ({case.log.name})")
                commands = _sigterm_and_check(daemon, recorder, mdb)
                player.stop()
            assert commands[-2].command == "ACTIVATE", f"the frame before the last: {commands[-2]}"
        else:
            time.sleep(1.0)
            record_property("sigterm_while", f"idle ({case})")
            _sigterm_and_check(daemon, recorder, mdb)
