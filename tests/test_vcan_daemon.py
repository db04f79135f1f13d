"""The daemon (`stabmon run`) as users run it, on a real kernel's vcan0 with can-utils.

1. canplayer plays a replay/ log, candump -L records, cantools decode reads the recording
   against dbc/: ABORT (with a stability reason, before the car lost control) for an
   unstable run, none (and ACTIVATE) for a stable one;
2. the closed-loop simulator and the daemon as two processes over vcan (vcan1);
3. a ``cangen -g 0`` flood of an unrelated ID while the daemon runs;
4. ``ip link set vcan0 down`` / ``up`` during a run;
5. SIGTERM: the last command frame is INHIBIT and the exit code 0.

The daemons start together once (a start is the slow part under emulation): one on vcan0
serves tests 1, 3, 4 and 5 in this order, as one long-running daemon would (test 5 ends it);
the closed loop has its own on vcan1, one that has heard no other drive (the estimators carry
what they learnt from one drive into the next); a third on vcan2 runs at another time scale.

They run on a stretched clock, time scale k (``$STABMON_TIME_SCALE``,
monitor.timescale): the daemon and the simulator read it, the replayed logs are
stretched by k, and every time the tests wait or judge is logical (wall / k). On a
host with vcan0 k = 1; in the QEMU guest (tests/vcan, one boot for all) k comes from
the guest's measured speed (tests.vcan.speed). Two more tests show why and that it
holds: at k = 1 the guest falls behind and the daemon's lag guard fires (opt-in,
``STABMON_VCAN_REAL_TIME=1``: it depends on the host's speed); at 1.5 k the unstable run
passes the same logical timing assertions as at k.

Each test skips with the precise reason while what it needs (the ``run`` or
``simulate`` command, a replay log with its expected outcome) does not exist.
"""

from __future__ import annotations

import bisect
import json
import os
from collections.abc import Callable
from dataclasses import dataclass

import pytest

from monitor.timescale import TimeScale
from tests.vcan import environment
from tests.vcan.canutils import Frame, Process, Recorder, link_counters, missing_tools, set_link
from tests.vcan.daemon import (
    PLAYER_PRIORITY,
    START_TIMEOUT_S,
    CommandWatch,
    DaemonProcess,
    LateFrame,
    MonitorDatabase,
    ReplayCase,
    Unexcused,
    Unfaithful,
    cantools_decode,
    command_help,
    command_missing,
    judged_attempts,
    late_frames,
    monitor_database,
    pick_case,
    read_log_frames,
    stabmon_argv,
    supervision_timeouts,
    wait_for,
    write_player_log,
)
from tests.vcan.flood import Flood

pytest_plugins = ["tests.vcan.pytest_plugin"]
pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
RUN_OPTIONS = ("--interface", "--channel", "--log-format", "--rt-priority", "--health-interval")
SIMULATE_OPTIONS = ("--closed-loop", "--interface", "--channel")
#: abort reasons that mean the daemon did not get the inputs right, not that the car was unstable
INPUT_REASONS = {"NONE", "SIGNAL_TIMEOUT", "SIGNAL_INVALID", "INTERNAL_ERROR", ""}
#: logical seconds between the daemon's health lines (the flood test reads them)
HEALTH_INTERVAL_S = 1.0
#: logical seconds of an unstable log played after the car lost control
AFTER_LOSS_S = 0.5
#: logical seconds of a stable log played after its excitation ended
AFTER_EXCITATION_S = 1.0
#: drives of a log at most, while the bus does not carry them faithfully (:func:`_judged_drive`)
ATTEMPTS = 3


# --- requirements (skip with the reason) -------------------------------------------


@pytest.fixture(scope="module")
def mdb() -> MonitorDatabase:
    db = monitor_database()
    if isinstance(db, str):
        pytest.skip(db)
    return db


@pytest.fixture(scope="module")
def scale() -> TimeScale:
    """The run's clock: k from $STABMON_TIME_SCALE (set in the guest by tests.vcan.speed; 1 on a host)."""
    return TimeScale.from_env()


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


def _played_until(case: ReplayCase) -> float | None:
    """Log time [s] after which a replay may stop: a while after the loss of control, or after the excitation."""
    if case.loss_of_control_t is not None:
        return case.loss_of_control_t + AFTER_LOSS_S
    t_end = (case.data.get("excitation") or {}).get("t_end")
    return float(t_end) + AFTER_EXCITATION_S if t_end is not None else None


#: the daemons of the module and their buses: ``main`` serves tests 1 and 3-5; ``closed_loop`` (test 2)
#: has heard no other drive before the simulator's (a monitor's estimators carry what they learnt
#: from one drive into the next); ``other_k`` runs at 1.5 k for the last test
FLEET = {"main": "vcan0", "closed_loop": "vcan1", "other_k": "vcan2"}


class Fleet:
    """The module's daemons, started together (a start is the slow part under emulation; in
    parallel they take little longer than one), each running once its first state line is logged."""

    def __init__(self, out, scale: TimeScale) -> None:
        self.scales = {"main": scale, "closed_loop": scale, "other_k": TimeScale(1.5 * scale.k)}
        self.missing = {name: environment.host_vcan(channel) for name, channel in FLEET.items()}
        self.procs: dict[str, DaemonProcess] = {}
        for name, channel in FLEET.items():
            if self.missing[name] is None:
                self.procs[name] = DaemonProcess(out / f"{name}.out", channel, ("--health-interval", f"{HEALTH_INTERVAL_S:g}"),
                                                 time_scale=self.scales[name].k)
        try:
            for name, proc in self.procs.items():
                wait_for(lambda p=proc: p.events("state_change"), START_TIMEOUT_S, f"the {name} daemon's first state line", proc)
        except BaseException:
            self.stop()
            raise

    def get(self, name: str) -> tuple[DaemonProcess, str, TimeScale]:
        """(daemon, its channel, its time scale); skips when its channel cannot be made here."""
        if self.missing[name] is not None:
            pytest.skip(f"the {name} daemon needs {FLEET[name]}: {self.missing[name]}")
        return self.procs[name], FLEET[name], self.scales[name]

    def stop(self) -> None:
        for proc in self.procs.values():
            proc.stop()


@pytest.fixture(scope="module")
def fleet(tmp_path_factory, mdb, scale):
    _require_daemon()
    _require_tools("candump", "cansend")
    fleet = Fleet(tmp_path_factory.mktemp("daemons"), scale)
    try:
        yield fleet
    finally:
        fleet.stop()


@pytest.fixture(scope="module")
def daemon(fleet):
    """The main daemon on vcan0 (tests 1, 3-5; test 5 ends it)."""
    return fleet.get("main")[0]


def _period_s(mdb: MonitorDatabase) -> float:
    cycle_ms = mdb.command_message.cycle_time
    return cycle_ms / 1000.0 if cycle_ms else 0.01


def _play(play_log, tmp_path, name: str = "canplayer", channel: str = CHANNEL) -> Process:
    """canplayer at PLAYER_PRIORITY (above the daemon's: it stands for the car) where permitted."""
    return Process(["canplayer", "-I", str(play_log), f"{channel}=can0"], tmp_path / f"{name}.out", rt_priority=PLAYER_PRIORITY)


def _player_log(case: ReplayCase, path, mdb: MonitorDatabase, scale: TimeScale) -> list[Frame]:
    """The case's log as canplayer input, stretched by k, cut after :func:`_played_until`."""
    return write_player_log(read_log_frames(case.log), path, mdb.monitor_ids, stretch=scale.k, until_s=_played_until(case))


def _play_through(path, played: list[Frame], scale: TimeScale, tmp_path, name: str, channel: str = CHANNEL) -> None:
    """Play a player log to its end (k times its logical length of wall time, plus start allowance)."""
    with _play(path, tmp_path, name, channel) as player:
        code = player.wait(scale.wall_s(played[-1].t) + 120)
    assert code == 0, f"canplayer ({name}): {player.text()}"


@dataclass
class Drive:
    """One replay of a log onto a bus with its recording (times logical)."""

    played: list[Frame]  #: the log as played
    replayed: list[Frame]  #: the same frames as recorded on the bus
    recorder: Recorder
    t0: float  #: canplayer started
    t1: float  #: canplayer ended
    late: list[LateFrame]  #: frames the bus carried later than their timeout allows
    late_cycles: list[dict]  #: the daemon's reports of cycles that started too late

    def faithful(self) -> bool:
        return not self.late and not self.late_cycles

    def describe(self) -> str:
        first = f"; the first at {self.late[0].t - self.t0:.2f} s: {self.late[0].describe()}" if self.late else ""
        return f"{len(self.late)} late frames, {len(self.late_cycles)} late daemon cycles{first}"


def _drive(tmp_path, tag: str, case: ReplayCase, mdb: MonitorDatabase, scale: TimeScale, daemon: DaemonProcess,
           channel: str = CHANNEL) -> Drive:
    """Play ``case`` once onto ``channel`` while candump records it; a silent half second before
    (the inputs time out between drives) and after."""
    played = _player_log(case, tmp_path / f"{tag}.log", mdb, scale)
    with Recorder(tmp_path / f"{tag}-rec.log", channel, time_scale=scale) as recorder:
        recorder.wait_ready()
        scale.sleep(0.5)
        t0 = scale.time()
        _play_through(tmp_path / f"{tag}.log", played, scale, tmp_path, f"canplayer-{tag}", channel)
        t1 = scale.time()
        scale.sleep(0.5)
        recorder.stop()
    assert daemon.running(), daemon.text()[-3000:]
    assert recorder.dropped() == 0, f"candump lost {recorder.dropped()} frames; the recording is incomplete"
    replayed = [f for f in _replayed(recorder, mdb) if t0 <= f.t <= t1]
    _assert_complete(replayed, played, tag)
    late = late_frames(played, replayed, supervision_timeouts())
    return Drive(played, replayed, recorder, t0, t1, late, _events_between(daemon, scale, t0, t1, "late_cycle"))


def _judged_drive(tmp_path, name: str, case: ReplayCase, mdb: MonitorDatabase, scale: TimeScale,
                  daemon: DaemonProcess, record_property, judge: Callable[[Drive], None],
                  channel: str = CHANNEL) -> Drive:
    """Drive ``case`` and ``judge`` it (raises AssertionError); a drive judged wrong is played
    again, up to ATTEMPTS drives, only when the bus did not carry it faithfully (a frame later
    than its message's timeout allows, or a daemon cycle that started late) and the error is
    not one that no bus fault excuses (Unexcused).

    Under emulation a busy host can stall the guest for longer than k times a timeout. On
    such a bus SIGNAL_TIMEOUT, or the lag guard's fail-safe, is the daemon's right answer,
    and the drive says nothing about its decisions on the car's motion. A wrong judgement of
    a faithful drive fails at once; so do ATTEMPTS unfaithful ones, naming the late frames."""
    try:
        drive, discarded = judged_attempts(
            lambda n: _drive(tmp_path, f"{name}-{n}", case, mdb, scale, daemon, channel), judge, ATTEMPTS)
    except Unfaithful as exc:
        pytest.fail(f"the bus did not carry {case.log.name} faithfully at k = {scale.k:g} in {ATTEMPTS} attempts "
                    f"(a slow or busy host; a larger $STABMON_TIME_SCALE gives more margin):\n{exc}")
    record_property(f"{name}_attempts", len(discarded) + 1)
    if discarded:
        record_property(f"{name}_discarded", " | ".join(discarded))
    return drive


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


def _events_between(daemon: DaemonProcess, scale: TimeScale, t0: float, t1: float, name: str | None = None) -> list[dict]:
    """The daemon's JSON log records (event ``name``) stamped within logical times [t0, t1]."""
    return [r for r in daemon.events(name) if t0 <= scale.stamp(float(r.get("ts", 0))) <= t1]


# --- 1. replayed log, candump, cantools decode --------------------------------------------


def _judge_unstable(case, played, replayed, commands, mdb, daemon, record_property, prefix=""):
    """The assertions on an unstable run (times logical): command frames in at least half the
    cycles, an ABORT for a stability reason, the first one no later than the loss of control.
    Returns the log time of the first ABORT."""
    t_first, t_last = replayed[0].t, replayed[-1].t
    during = [c for c in commands if t_first <= c[0] <= t_last]
    expected_cycles = (t_last - t_first) / _period_s(mdb)
    record_property(f"{prefix}unstable_command_frames_per_cycle", round(len(during) / expected_cycles, 3))
    assert len(during) >= 0.5 * expected_cycles, f"{len(during)} command frames in {t_last - t_first:.1f} s of unstable replay"
    aborts = [c for c in during if c[1] == "ABORT"]
    if not aborts:  # whatever the bus did: late inputs while ACTIVE are an ABORT too
        raise Unexcused(f"no ABORT while replaying the unstable run {case.log.name}\n{daemon.summary()}")
    t_abort, _, reason = aborts[0]
    t_log = _log_time_at(t_abort, replayed, played)
    record_property(f"{prefix}first_abort_log_t_s", t_log)
    record_property(f"{prefix}first_abort_reason", reason)
    record_property("loss_of_control_t_s", case.loss_of_control_t)
    assert reason not in INPUT_REASONS, f"ABORT for reason {reason!r}: the inputs, not the car's stability\n{daemon.summary()}"
    if case.loss_of_control_t is not None and not (t_log is not None and t_log <= case.loss_of_control_t):
        raise Unexcused(f"first ABORT after log time {t_log} s; the car lost control at {case.loss_of_control_t} s")
    return t_log


def _user_commands(drive: Drive, mdb: MonitorDatabase, scale: TimeScale, tmp_path, tag: str) -> list[tuple]:
    """The drive's command frames as a user reads them (``candump vcan0,<id>:7FF`` + cantools
    decode): (logical time, command, reason)."""
    command_id = f"{mdb.command_message.frame_id:03X}#"
    commands_log = tmp_path / f"{tag}-commands.log"
    commands_log.write_text("".join(line + "\n" for line in drive.recorder.raw().splitlines() if f" {command_id}" in line))
    commands = [
        (scale.stamp(float(values["__t__"])), values[mdb.command_signal], values.get(mdb.reason_signal or "", ""))
        for message, values in cantools_decode(commands_log, mdb.path)
        if message == mdb.command_message.name
    ]
    assert len(commands) == len(mdb.commands(drive.recorder.frames())), "cantools decode skipped command frames"
    return commands


def _judge_stable(case, played, replayed, commands, mdb, daemon, record_property) -> None:
    """The assertions on a stable excitation run: command frames in at least half the cycles,
    no ABORT, and ACTIVATE (no ABORT proves something only if the excitation was permitted)."""
    t_first, t_last = replayed[0].t, replayed[-1].t
    during = [c for c in commands if t_first <= c[0] <= t_last]
    expected_cycles = (t_last - t_first) / _period_s(mdb)
    record_property("stable_command_frames_per_cycle", round(len(during) / expected_cycles, 3))
    assert len(during) >= 0.5 * expected_cycles, f"{len(during)} command frames in {t_last - t_first:.1f} s of stable replay"
    aborts = [c for c in during if c[1] == "ABORT"]
    activates = [c for c in during if c[1] == "ACTIVATE"]
    record_property("stable_activate_frames", len(activates))
    assert not aborts, (
        f"ABORT in the stable run {case.log.name}: first after log time "
        f"{_log_time_at(aborts[0][0], replayed, played)} s, reason {aborts[0][2]}\n{daemon.summary()}"
    )
    assert activates, f"no ACTIVATE in the stable run {case.log.name}\n{daemon.summary()}"


def test_replayed_logs_abort_the_unstable_run_and_not_the_stable_one(tmp_path, mdb, daemon, scale, record_property):
    """The daemon hears a stable, then an unstable replay log (each played k times slower)."""
    _require_tools("candump", "canplayer", "cansend")
    record_property("time_scale_k", scale.k)
    for name, stable in (("stable", True), ("unstable", False)):
        case = _case(stable=stable)
        record_property(f"{name}_log", case.log.name)
        judge_run = _judge_stable if stable else _judge_unstable

        def judge(drive: Drive, case=case, judge_run=judge_run) -> None:
            commands = _user_commands(drive, mdb, scale, tmp_path, drive.recorder.path.stem)
            judge_run(case, drive.played, drive.replayed, commands, mdb, daemon, record_property)

        _judged_drive(tmp_path, name, case, mdb, scale, daemon, record_property, judge)


# --- 2. closed loop: simulator and daemon as two processes -----------------------------------


def _signal_with_choice(message, label: str) -> str | None:
    for sig in message.signals:
        if label in {str(v).upper() for v in (sig.choices or {}).values()}:
            return sig.name
    return None


def test_closed_loop_simulator_against_daemon_over_vcan0(tmp_path, mdb, fleet, record_property):
    """The simulator against a daemon that heard no drive before (on vcan1, as vcan0 in production)."""
    daemon, channel, scale = fleet.get("closed_loop")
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
    args = ["simulate", manoeuvre, "--closed-loop", "--interface", "socketcan", "--channel", channel]
    if isinstance(data.get("simulate_args"), list):  # the log's own simulator arguments
        args = ["simulate", *map(str, data["simulate_args"]), "--closed-loop", "--interface", "socketcan", "--channel", channel]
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

    only = [mdb.command_message.frame_id, request_msg.frame_id]
    with Recorder(tmp_path / "rec.log", channel, only_ids=only, time_scale=scale) as recorder:
        recorder.wait_ready()
        duration = float(data.get("duration_s") or 30.0)
        # the simulator inherits $STABMON_TIME_SCALE: its 10 ms period lasts k x 10 ms
        with Process(stabmon_argv(*args), tmp_path / "simulate.out", cwd=None) as sim:
            sim_code = sim.wait(scale.wall_s(duration) * 3 + START_TIMEOUT_S)
        scale.sleep(0.5)
        recorder.stop()
    assert sim_code == 0, f"simulator: exit {sim_code}\n{sim.text()[-3000:]}"
    assert daemon.running(), daemon.text()[-3000:]
    assert recorder.dropped() == 0
    record_property("simulator", sim.text().strip().splitlines()[-1] if sim.text().strip() else "")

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
    assert daemon.stop() == 0, daemon.text()[-3000:]


# --- 3. flood of unrelated frames -------------------------------------------------------


def test_cangen_flood_while_daemon_runs(tmp_path, mdb, daemon, scale, record_property):
    _require_tools("candump", "cansend", "cangen")
    flood_id = mdb.free_id()
    period = _period_s(mdb)
    quiet_s, flood_s = 2.0, 3.0  # logical
    with Recorder(tmp_path / "rec.log", CHANNEL, exclude_id=flood_id, time_scale=scale) as recorder:
        recorder.wait_ready()
        scale.sleep(quiet_s)
        t0 = scale.time()
        before = link_counters(CHANNEL)
        with Flood(tmp_path / "cangen.out", CHANNEL, can_id=flood_id) as flood:  # as fast as the kernel takes them
            scale.sleep(flood_s)
            assert flood.running(), f"cangen exited: {flood.text()}"
            flood.stop()
        t1 = scale.time()
        after = link_counters(CHANNEL)
        scale.sleep(HEALTH_INTERVAL_S * 1.5)  # the health line that covers the flood's end
        assert daemon.running(), f"the daemon died under the flood:\n{daemon.text()[-3000:]}"
        recorder.stop()
    assert recorder.dropped() == 0
    frames = recorder.frames()
    commands = mdb.commands(frames)
    during = [c for c in commands if t0 <= c.t <= t1]
    quiet = [c for c in commands if t0 - quiet_s <= c.t < t0]
    other = [f for f in frames if t0 <= f.t <= t1]
    offered = (after["tx_packets"] - before["tx_packets"]) - len(other)
    gaps = [b.t - a.t for a, b in zip(during, during[1:])]
    # the health lines whose interval lies within the flood (each covers the interval before it)
    health = _events_between(daemon, scale, t0 + HEALTH_INTERVAL_S, t1 + HEALTH_INTERVAL_S, "health")
    rejected: dict[str, int] = {}
    for record in health:
        for why, count in (record.get("rejected") or {}).items():
            rejected[why] = rejected.get(why, 0) + int(count)
    rates = [h.get("frames_per_s", 0) for h in health]
    record_property("flood_offered_per_logical_s", round(offered / (t1 - t0)))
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
    assert health, "no health line during the flood"
    assert sum(rejected.values()) > 0, f"the daemon counted no rejected frame during the flood; health lines: {health[-2:]}"


# --- 4. link down and up during a run ------------------------------------------------------


def test_link_down_and_up_during_run(tmp_path, mdb, daemon, scale, record_property):
    _require_tools("candump", "canplayer", "cansend")
    if os.geteuid() != 0:
        pytest.skip("`ip link set vcan0 down` needs root (CAP_NET_ADMIN)")
    case = _case(stable=True)
    record_property("log", case.log.name)
    # the daemon runs on a silent bus (its inputs timed out) when the link goes down
    t_down = scale.time()
    set_link(CHANNEL, up=False)
    try:
        scale.sleep(1.5)
        assert daemon.running(), f"the daemon died when vcan0 went down:\n{daemon.text()[-3000:]}"
    finally:
        set_link(CHANNEL, up=True)
    t_up = scale.time()
    with Recorder(tmp_path / "after.log", CHANNEL, time_scale=scale) as after:
        after.wait_ready()
        watch = CommandWatch(after, mdb)
        resumed = wait_for(lambda: [c for c in watch.commands() if c.t > t_up], scale.wall_s(10.0) + 60.0,
                           "command frames after vcan0 came back", daemon)  # fmt: skip
        record_property("commands_resumed_after_s", round(resumed[0].t - t_up, 2))
        scale.sleep(1.0)
        after.stop()
    assert daemon.running(), daemon.text()[-3000:]
    stale = mdb.commands(after.frames())  # link up again, no inputs yet
    assert stale, "no command frame between vcan0 coming back and fresh inputs"
    assert all(c.command == "INHIBIT" for c in stale if c.t > t_up), {c.command for c in stale}
    # the daemon said something about the outage while it lasted
    records = _events_between(daemon, scale, t_down, t_up + 10.0)
    reported = [r for r in records if r.get("level") in ("warning", "error")]
    assert reported, f"no warning/error log line about the outage; log lines then: {records[:5]}"
    record_property("outage_reports", len(reported))
    # the stable excitation run is permitted (test 1): so again after the outage, on fresh inputs
    def judge(drive: Drive) -> None:
        commands = mdb.commands(drive.recorder.frames())
        t_fresh = drive.replayed[0].t
        if any(c.command == "ACTIVATE" for c in commands if c.t < t_fresh):
            raise Unexcused("ACTIVATE before the inputs were fresh again")
        assert any(c.command == "ACTIVATE" for c in commands if c.t >= t_fresh), (
            f"no ACTIVATE on the stable excitation run {case.log.name} after the outage\n{daemon.summary()}"
        )

    _judged_drive(tmp_path, "after-outage", case, mdb, scale, daemon, record_property, judge)


# --- 5. SIGTERM ------------------------------------------------------------------------------


def _sigterm_and_check(daemon: DaemonProcess, recorder: Recorder, mdb: MonitorDatabase, scale: TimeScale) -> list:
    exit_code = daemon.stop()  # SIGTERM to its PID
    scale.sleep(0.5)
    recorder.stop()
    assert exit_code == 0, f"exit code {exit_code} after SIGTERM:\n{daemon.text()[-3000:]}"
    commands = mdb.commands(recorder.frames())
    assert commands, "no command frame recorded"
    assert commands[-1].command == "INHIBIT", f"last command frame on the bus: {commands[-1]}"
    return commands


def test_sigterm_last_command_frame_inhibit_exit_0(tmp_path, mdb, daemon, scale, record_property):
    """SIGTERM during an excitation (ACTIVATE) when a stable excitation log exists, else while idle;
    it ends the module's daemon."""
    case = pick_case(stable=True)
    if isinstance(case, ReplayCase) and missing_tools(["canplayer"]):
        case = "canplayer missing"
    with Recorder(tmp_path / "rec.log", CHANNEL, only_ids=[mdb.command_message.frame_id], time_scale=scale) as recorder:
        recorder.wait_ready()
        if isinstance(case, ReplayCase):
            played = _player_log(case, tmp_path / "play.log", mdb, scale)
            watch = CommandWatch(recorder, mdb)
            with _play(tmp_path / "play.log", tmp_path) as player:
                wait_for(lambda: watch.commands() and watch.commands()[-1].command == "ACTIVATE",
                         scale.wall_s(played[-1].t) + 60, f"ACTIVATE while replaying {case.log.name}", daemon)  # fmt: skip
                record_property("sigterm_while", f"ACTIVATE ({case.log.name})")
                commands = _sigterm_and_check(daemon, recorder, mdb, scale)
                player.stop()
            assert commands[-2].command == "ACTIVATE", f"the frame before the last: {commands[-2]}"
        else:
            scale.sleep(1.0)
            record_property("sigterm_while", f"idle ({case})")
            _sigterm_and_check(daemon, recorder, mdb, scale)


# --- why the time scale, and that it holds ---------------------------------------------------


def _late_cycles_at_real_time(tmp_path, mdb, daemon, record_property) -> list[dict]:
    """Play the unstable case at k = 1 on vcan0; the daemon's late-cycle reports while it played."""
    real_time = TimeScale(1.0)
    case = _case(stable=False)
    played = _player_log(case, tmp_path / "k1-unstable.log", mdb, real_time)
    real_time.sleep(0.5)
    t0 = real_time.time()
    _play_through(tmp_path / "k1-unstable.log", played, real_time, tmp_path, "canplayer-k1")
    late = _events_between(daemon, real_time, t0, real_time.time(), "late_cycle")
    record_property("k1_late_cycle_reports", len(late))
    return late


def test_at_real_time_the_emulated_guest_falls_behind_and_the_lag_guard_fires(tmp_path, mdb, fleet, record_property):
    """The reason for the time scale: in the guest at k = 1 the daemon cannot keep its 10 ms cycle
    while a log is replayed, and its lag guard answers late cycles fail-safe.

    Opt-in (``STABMON_VCAN_REAL_TIME=1``): how far an emulated guest falls behind at k = 1
    depends on the host's speed (on a loaded 2-core host the guard fired once or twice in a
    5 s replay, 8-16 ms past its limit), so on a fast, quiet host it may keep up and this
    would fail for a reason that says nothing about the daemon."""
    if environment.detect().mode is not environment.Mode.GUEST:
        pytest.skip("on a host with vcan0 the tests run at k = 1: there is no slower clock to compare with")
    if os.environ.get("STABMON_VCAN_REAL_TIME") != "1":
        pytest.skip("opt-in: STABMON_VCAN_REAL_TIME=1 (the guest's lag at k = 1 depends on the host's speed)")
    fleet.get("main")[0].stop()  # vcan0 to itself (test 5 has ended the main daemon already)
    daemon = DaemonProcess(tmp_path / "real-time.out", CHANNEL, ("--health-interval", f"{HEALTH_INTERVAL_S:g}"), time_scale=1.0)
    with daemon:
        wait_for(lambda: daemon.events("state_change"), START_TIMEOUT_S, "the k = 1 daemon's first state line", daemon)
        late = _late_cycles_at_real_time(tmp_path, mdb, daemon, record_property)
        record_property("k1_first_late_ms", late[0].get("late_ms") if late else None)
        assert late, f"at k = 1 the guest kept up: no late cycle while the log played\n{daemon.summary()}"
        assert daemon.stop() == 0


def test_the_logical_timing_holds_at_another_time_scale(tmp_path, mdb, fleet, record_property):
    """The unstable run at 1.5 k (on vcan2, a daemon that heard no drive before): the same assertions as at k."""
    daemon, channel, other = fleet.get("other_k")
    record_property("time_scale_k", other.k)
    case = _case(stable=False)

    def judge(drive: Drive) -> None:
        commands = [(c.t, c.command, c.reason) for c in mdb.commands(drive.recorder.frames())]
        _judge_unstable(case, drive.played, drive.replayed, commands, mdb, daemon, record_property, "k2_")
        assert not drive.late_cycles, f"late cycles at k = {other.k:g} while the log played\n{daemon.summary()}"

    _judged_drive(tmp_path, "k2-unstable", case, mdb, other, daemon, record_property, judge, channel)
    assert daemon.stop() == 0
