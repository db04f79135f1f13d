"""The daemon loop (monitor.runtime.daemon) with the real decoder, pipeline
and encoder: in virtual time over a scripted bus (deterministic), and in a
thread on python-can's virtual bus against the simulated car."""

from __future__ import annotations

import io
import json
import logging
import threading
import uuid

import can
import pytest

from monitor.activation.codes import Command
from monitor.config.service import ReconnectConfig
from monitor.runtime.busio_link import BusLink, BusSettings
from monitor.runtime.daemon import Daemon
from monitor.runtime.logsetup import configure_logging
from monitor.runtime.sdnotify import SdNotifier
from monitor.sim.car import CarSetup, SimulatedCar
from monitor.sim.manoeuvres import build_manoeuvre
from tests.service_harness import BusScript, CommandDecoder, FakeClock, ScriptedBus

T0 = 1000.0
WHEEL_SPEEDS_ID = 0xB0


@pytest.fixture(scope="module")
def cmd_decoder():
    return CommandDecoder()


@pytest.fixture(scope="module")
def car_frames():
    """3 s of open-loop straight driving at 50 km/h (the car's frames), the
    key message (WheelSpeeds) on an exact 10 ms grid: every key frame comes a
    period after the previous one, so each makes its own cycle at its time
    (the key frames' jitter is test_key_frames_with_jitter_or_in_a_burst...)."""
    car = SimulatedCar(build_manoeuvre("straight", speed_kmh=50.0, duration_s=3.0), CarSetup(time_origin=T0))
    return _key_frames_on_grid(car.run())


def _key_frames_on_grid(frames):
    keys = [m for m in frames if m.arbitration_id == WHEEL_SPEEDS_ID]
    t0 = keys[0].timestamp
    for k, m in enumerate(keys):
        m.timestamp = t0 + k * 0.01
    return sorted(frames, key=lambda m: m.timestamp)


def _run_scripted(core, frames, until, *, faults=(), health_s=10.0, reconnect=ReconnectConfig(), presorted=False):
    clock = FakeClock(T0)
    script = BusScript(list(frames) if presorted else sorted(frames, key=lambda m: m.timestamp), list(faults))
    link = BusLink(BusSettings("scripted", "x", {}, "test"), reconnect,
                   factory=lambda **kw: ScriptedBus(script, clock), clock=clock, sleep=clock.sleep)
    latencies = []

    def on_cycle(out, lat):
        latencies.append(lat)
        if clock.now >= until:
            daemon.stop()

    daemon = Daemon(core, link, period_s=0.01, fallback_delay_s=0.015, health_interval_s=health_s,
                    notifier=SdNotifier({}), clock=clock, on_cycle=on_cycle)
    assert daemon.run() == 0
    return daemon, script


def _run_slow(core, frames, until, slow_window, extra_s, **daemon_kw):
    """The daemon in virtual time with cycles whose time lies in ``slow_window``
    (a pair of times) taking ``extra_s`` [s] each, so the loop falls behind the
    bus; returns (t, lag at the cycle's start, output) of every cycle."""
    clock = FakeClock(T0)
    script = BusScript(sorted(frames, key=lambda m: m.timestamp))
    link = BusLink(BusSettings("scripted", "x", {}, "test"), ReconnectConfig(),
                   factory=lambda **kw: ScriptedBus(script, clock), clock=clock, sleep=clock.sleep)
    orig = core.cycle
    cycles = []

    def slow(t, inputs_down=False, **kw):
        lag = clock.now - t
        out = orig(t, inputs_down, **kw)
        cycles.append((t, lag, out))
        if slow_window[0] <= t <= slow_window[1]:
            clock.now += extra_s
        return out

    core.cycle = slow

    def on_cycle(out, lat):
        if clock.now >= until:
            daemon.stop()

    daemon = Daemon(core, link, period_s=0.01, fallback_delay_s=0.015, health_interval_s=100.0,
                    notifier=SdNotifier({}), clock=clock, on_cycle=on_cycle, **daemon_kw)
    assert daemon.run() == 0
    return cycles


def test_one_command_per_key_frame_then_timer_on_silence(make_core, car_frames, cmd_decoder):
    core = make_core()
    daemon, script = _run_scripted(core, car_frames, until=T0 + 3.5)
    cmds = cmd_decoder.commands(script.sent)
    keys = [m.timestamp for m in car_frames if m.arbitration_id == WHEEL_SPEEDS_ID]
    t_last_key = keys[-1]
    during = [t for t, _ in cmds if t <= t_last_key + 1e-9]
    after = [t for t, _ in cmds if t > t_last_key + 1e-9]
    # while the car talks: exactly one command per key frame, sent at the key frame's time
    assert len(during) == len(keys)
    assert during == pytest.approx(keys, abs=1e-9)
    # silence: the timer takes over 1.5 periods after the last key frame, then every period
    assert after[0] == pytest.approx(t_last_key + 0.015, abs=1e-9)
    gaps = [b - a for a, b in zip(after[:-1], after[1:-1])]  # the last frame is the final INHIBIT at stop
    assert gaps == pytest.approx([0.01] * len(gaps), abs=1e-9)
    assert len(after) >= 45
    # counters continue and every frame has a good CRC; the final frame is INHIBIT
    assert CommandDecoder.counters_continuous(cmds)
    assert cmds[-1][1]["Command"] == "INHIBIT"
    # once the inputs time out, the timer cycles say INHIBIT because of the signals
    late = [d for t, d in cmds if t > t_last_key + 0.1]
    assert {d["Command"] for d in late} == {"INHIBIT"}
    assert {d["AbortReason"] for d in late[:-1]} == {"SIGNAL_TIMEOUT"}
    # diagnostics went out at their lower rate
    diag = [m for m in script.sent if m.arbitration_id == 0x3F0]
    assert 0.8 * 3.5 / 0.05 < len(diag) < 1.2 * 3.5 / 0.05


def test_a_late_loop_judges_a_missing_key_frame_at_its_deadline_not_at_its_own_delay(make_core, car_frames):
    """The loop falls 40 ms behind per cycle for a while (slow cycles: frames
    queue up) and one key frame is missing meanwhile: the timer cycle for it is
    the deadline's, on the frames up to the deadline, so the inputs are fresh
    (no SIGNAL_TIMEOUT of the loop's own making); the lag shows as latency."""
    keys = [m.timestamp for m in car_frames if m.arbitration_id == WHEEL_SPEEDS_ID]
    lost = min(keys, key=lambda t: abs(t - (T0 + 1.0)))
    frames = [m for m in car_frames if not (m.arbitration_id == WHEEL_SPEEDS_ID and m.timestamp == lost)]
    # slow cycles: 40 ms each, the loop falls behind the bus
    cycles = [(t, t + lag, out.snapshot["wheel_speed_rr"].status.value, out.decision.reason.name)
              for t, lag, out in _run_slow(make_core(), frames, T0 + 2.5, (T0 + 0.9, T0 + 1.1), 0.04)]
    prev = max(t for t in keys if t < lost)
    timer = [c for c in cycles if prev < c[0] < lost + 0.01 and c[0] not in keys]
    assert len(timer) == 1, f"one timer cycle for the missing key frame, got {timer}"
    t, now, status, reason = timer[0]
    assert t == pytest.approx(prev + 0.015, abs=1e-9), "the timer cycle is the deadline's"
    assert now - t > 0.05, "the loop really was behind when it made it"
    assert status == "ok" and reason != "SIGNAL_TIMEOUT"
    talking = [c for c in cycles if T0 + 0.5 < c[0] <= keys[-1]]
    assert all(c[2] == "ok" for c in talking), [c for c in talking if c[2] != "ok"][:3]
    # the loop caught up: every key frame made its cycle, in bus-time order
    ts = [c[0] for c in cycles]
    assert ts == sorted(ts) and {k for k in keys if k <= ts[-1] and k != lost} <= set(ts)


def test_a_loop_too_far_behind_the_bus_answers_fail_safe_until_it_keeps_up(make_core, car_frames, caplog):
    """max_lag_s: a cycle that starts more than the lag limit after it became
    due is FAULT / internal_error whatever the pipeline says (logged once per
    run of late cycles); cycles on time are the pipeline's."""
    caplog.set_level(logging.INFO)
    core = make_core()
    # slow cycles: 30 ms each, the loop falls behind by 20 ms per cycle
    cycles = [(t, lag, out.decision.state.name, out.decision.reason.name)
              for t, lag, out in _run_slow(core, car_frames, T0 + 2.8, (T0 + 0.9, T0 + 1.0), 0.03, max_lag_s=0.05)]
    late = [c for c in cycles if c[1] > 0.05 + 1e-9]
    on_time = [c for c in cycles if c[1] <= 0.05 + 1e-9 and c[0] > T0 + 0.5]
    assert len(late) >= 3, "the slow cycles put the loop more than the limit behind"
    assert all(state == "FAULT" and reason == "INTERNAL_ERROR" for _, _, state, reason in late)
    assert core.late_cycles == len(late)
    before = [c for c in on_time if c[0] < T0 + 0.9]
    assert before and not any(reason == "INTERNAL_ERROR" for *_, reason in before)
    assert cycles[-1][1] < 0.01, "the loop caught up"
    warnings = [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "late_cycle"]
    assert len(warnings) == 1, "one warning per run of late cycles"


def test_silent_bus_yields_inhibit_every_period(make_core, cmd_decoder):
    daemon, script = _run_scripted(make_core(), [], until=T0 + 1.0)
    cmds = cmd_decoder.commands(script.sent)
    times = [t for t, _ in cmds]
    assert times[0] == pytest.approx(T0 + 0.015)  # first timer deadline
    assert len(cmds) == pytest.approx(1.0 / 0.01, abs=2)
    assert {d["Command"] for _, d in cmds} == {"INHIBIT"}
    assert {d["MonitorState"] for _, d in cmds[:-1]} == {"INIT"}
    assert daemon.metrics.total_cycles + daemon.metrics.cycles == len(cmds) - 1  # + the final frame


def test_bus_outage_backs_off_feeds_stale_and_recovers(make_core, car_frames, cmd_decoder, caplog):
    caplog.set_level(logging.INFO)
    core = make_core()
    seen = []
    orig = core.cycle

    def spy(t, inputs_down=False, **kw):
        out = orig(t, inputs_down, **kw)
        seen.append((t, inputs_down, out.snapshot["yaw_rate"].status.value))
        return out

    core.cycle = spy
    fault = (T0 + 1.0, T0 + 1.8)
    daemon, script = _run_scripted(core, car_frames, until=T0 + 2.9, faults=[fault],
                                   reconnect=ReconnectConfig(initial_s=0.05, max_s=0.4, factor=2.0))
    # cycles kept running through the outage (timer), every input stale meanwhile
    down = [s for s in seen if fault[0] < s[0] < fault[1]]
    assert len(down) >= 0.7 * (fault[1] - fault[0]) / 0.01
    assert all(d and status == "timeout" for _, d, status in down)
    # reopen attempts: initial 0.05 s, doubling, capped at 0.4 s -> a handful of opens
    assert 4 <= script.opens <= 8
    # after the outage: the first cycles see stale inputs until a frame goes through, then fresh ones
    after = [s for s in seen if s[0] >= fault[1] + 0.1]
    assert after and not after[-1][1] and after[-1][2] == "ok"
    cmds = cmd_decoder.commands(script.sent)
    assert all(d["Command"] != "ACTIVATE" for _, d in cmds)
    msgs = [r.getMessage() for r in caplog.records if r.name == "stabmon.bus"]
    assert any("bus error" in m for m in msgs) and any("works again" in m for m in msgs)


def test_cycle_exception_sends_fail_safe_frame(make_core, car_frames, cmd_decoder, caplog):
    core = make_core()
    pipeline = core.pipeline

    class Broken:  # a step that raises (Pipeline.step itself never does): the core answers with fail_safe
        record_fields = pipeline.record_fields
        fail_safe = pipeline.fail_safe

        def step(self, snap):
            raise RuntimeError("estimator blew up")

    core.pipeline = Broken()
    caplog.set_level(logging.ERROR)
    daemon, script = _run_scripted(core, car_frames[:200], until=T0 + 0.3)
    cmds = cmd_decoder.commands(script.sent)
    assert cmds and all(d["Command"] == "INHIBIT" for _, d in cmds)
    assert {d["AbortReason"] for _, d in cmds[:-1]} == {"INTERNAL_ERROR"}
    assert {d["MonitorState"] for _, d in cmds[:-1]} == {"FAULT"}
    assert sum("estimator blew up" in r.getMessage() for r in caplog.records) == 1  # logged once, not per cycle


def test_decoder_exceptions_still_send_a_command_every_cycle(make_core, car_frames, cmd_decoder, caplog):
    """A decoder that raises (in snapshot or on a frame) must not end the
    loop: each cycle still sends its command, fail-safe (never ACTIVATE)."""
    core = make_core()
    dec = core.decoder
    calls = {"snap": 0, "feed": 0}
    orig_snapshot, orig_feed = dec.snapshot, dec.feed

    def snapshot(t):
        calls["snap"] += 1
        if calls["snap"] % 3 == 0:
            raise RuntimeError("snapshot blew up")
        return orig_snapshot(t)

    def feed(msg):
        calls["feed"] += 1
        if calls["feed"] % 7 == 0:
            raise ValueError("frame blew up")
        return orig_feed(msg)

    dec.snapshot, dec.feed = snapshot, feed
    caplog.set_level(logging.ERROR)
    daemon, script = _run_scripted(core, car_frames[:600], until=T0 + 1.0)
    cmds = cmd_decoder.commands(script.sent)
    assert len(cmds) >= daemon.metrics.total_cycles + daemon.metrics.cycles  # one per cycle, plus the final INHIBIT
    assert all(d["Command"] != "ACTIVATE" for _, d in cmds)
    assert any(d["AbortReason"] == "INTERNAL_ERROR" and d["MonitorState"] == "FAULT" for _, d in cmds)
    assert cmds[-1][1]["Command"] == "INHIBIT"
    assert core.feed_failures == calls["feed"] // 7 and core.rejected()["decoder_error"] == core.feed_failures
    assert sum("frame blew up" in r.getMessage() for r in caplog.records) == 1  # the first only, not per frame


def test_unknown_ids_dropped_on_arrival_and_counted(make_core, car_frames, cmd_decoder):
    """A flood of an ID the core does not use: every cycle still runs on its
    key frame, the flood never reaches the decoder, the health line counts it."""
    flood = [can.Message(timestamp=car_frames[0].timestamp + i * 4e-5, arbitration_id=0x555, data=bytes(8),
                         is_extended_id=False) for i in range(20000)]
    core = make_core()
    assert 0x555 not in core.receive_ids and core.key_ids <= core.receive_ids
    daemon, script = _run_scripted(core, car_frames + flood, until=T0 + 1.0, health_s=0.5)
    assert core.decoder.counters().unknown == 0
    assert daemon.dropped_unknown == 20000
    assert daemon.last_health.rejected.get("unknown_id", 0) > 0
    keys = sum(1 for m in car_frames if m.arbitration_id in core.key_ids and m.timestamp <= T0 + 1.0)
    assert daemon.metrics.total_cycles + daemon.metrics.cycles >= keys


def test_json_log_has_state_changes_and_health(make_core, car_frames):
    buf = io.StringIO()
    handler = configure_logging("json", logging.INFO, stream=buf)
    try:
        _run_scripted(make_core(), car_frames, until=T0 + 3.3, health_s=1.0)
    finally:
        logging.getLogger().removeHandler(handler)
    records = [json.loads(line) for line in buf.getvalue().splitlines()]
    events = [r.get("event") for r in records]
    assert "state_change" in events and "health" in events and events[-1] == "health"
    changes = [r for r in records if r.get("event") == "state_change"]
    assert changes[0]["previous_state"] is None and changes[0]["state"] == "INIT"
    assert any(r["state"] != "INIT" for r in changes)  # fresh inputs moved it on
    assert all({"t", "state", "command", "reason"} <= set(r) for r in changes)
    health = [r for r in records if r.get("event") == "health"]
    first = health[0]
    assert first["frames_per_s"] > 400 and first["cycles"] >= 95 and first["missed_deadlines"] == 0
    assert first["cycle_time_p99_ms"] >= first["cycle_time_p50_ms"] >= 0
    assert isinstance(first["rejected"], dict)


# -- real time, python-can virtual bus, daemon in a thread ----------------------------------
def test_daemon_thread_answers_the_simulated_car_and_stops_with_inhibit(make_core, cmd_decoder):
    from monitor.sim.closed_loop import BusCarRunner

    channel = f"stabmon-daemon-test-{uuid.uuid4().hex}"
    link = BusLink(BusSettings("virtual", channel, {}, "test"))
    daemon = Daemon(make_core(), link, period_s=0.01, health_interval_s=60.0, notifier=SdNotifier({}))
    link.open()
    car_bus = can.Bus(interface="virtual", channel=channel)
    spy = can.Bus(interface="virtual", channel=channel)
    th = threading.Thread(target=daemon.run, daemon=True)
    th.start()
    try:
        assert daemon.wait_running()
        car = SimulatedCar(build_manoeuvre("straight", speed_kmh=50.0, duration_s=1.5), CarSetup(), gated=True)
        runner = BusCarRunner(car, car_bus, pace="realtime")
        stats = runner.run()
    finally:
        daemon.stop()
        th.join(5.0)
        car_bus.shutdown()
    frames = []
    while (m := spy.recv(0.2)) is not None:
        frames.append(m)
    spy.shutdown()
    assert not th.is_alive() and daemon.exit_code == 0
    keys = sum(1 for m in frames if m.arbitration_id == WHEEL_SPEEDS_ID)
    cmds = cmd_decoder.commands(frames)
    assert keys == 150 and stats.commands_received >= 140
    # one command per key frame (plus timer cycles only where the car's thread was late, and the final one),
    # but at most one per period: two key frames of the car's thread within a period make one cycle, and the
    # cycle of a last key frame that came less than a period after the one before is still due when the car stops
    sched = daemon.scheduler
    assert len(cmds) >= keys - sched.key_bursts - int(sched.pending_key)
    assert cmds[-1][1]["Command"] == "INHIBIT"
    assert CommandDecoder.counters_continuous(cmds)
    assert car.verdict is not None and car.verdict is not Command.ACTIVATE


def test_sd_notify_ready_then_watchdog_pings_in_loop_time(make_core, tmp_path):
    import socket

    path = str(tmp_path / "notify.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    srv.settimeout(1.0)

    class Recording(SdNotifier):
        calls: list = []

        def notify(self, **fields):
            self.calls.append(fields)
            return super().notify(**fields)

    try:
        clock = FakeClock(T0)
        script = BusScript([])
        link = BusLink(BusSettings("scripted", "x", {}, "test"), factory=lambda **kw: ScriptedBus(script, clock),
                       clock=clock, sleep=clock.sleep)
        notifier = Recording({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})  # ping every 0.1 s

        def on_cycle(out, lat):
            if clock.now >= T0 + 1.0:
                daemon.stop()

        daemon = Daemon(make_core(), link, period_s=0.01, health_interval_s=0.5, notifier=notifier, clock=clock,
                        on_cycle=on_cycle)
        daemon.run()
        first = srv.recv(4096).decode()  # the datagram systemd reads first
    finally:
        srv.close()
    calls = Recording.calls
    assert first.startswith("READY=1\nSTATUS=monitoring scripted") and "READY" in calls[0]
    assert 9 <= sum(1 for c in calls if c == {"WATCHDOG": 1}) <= 10  # every 0.1 s of loop time over 1 s
    assert any(set(c) == {"STATUS"} for c in calls)  # health ticks update the status line
    assert calls[-1] == {"STOPPING": 1} or {"STOPPING": 1} in calls[-3:]


def _burst(frames, t_from, n, span_s):
    """``n`` copies of the first key frame at or after ``t_from`` within ``span_s`` [s] after it."""
    key = next(m for m in frames if m.arbitration_id == WHEEL_SPEEDS_ID and m.timestamp >= t_from)
    return [can.Message(timestamp=key.timestamp + span_s * (i + 1) / (n + 1), arbitration_id=WHEEL_SPEEDS_ID,
                        data=key.data, is_extended_id=False) for i in range(n)]


def test_a_key_frame_burst_gives_at_most_one_command_per_period(make_core, car_frames, cmd_decoder):
    """10,000 key frames within 10 ms (a flooding node): at most one
    decision and one command frame per period, the burst counted."""
    burst = _burst(car_frames, T0 + 1.0, 10_000, 0.01)
    core = make_core()
    daemon, script = _run_scripted(core, car_frames + burst, until=T0 + 2.0, health_s=0.5)
    cmds = [t for t, _ in cmd_decoder.commands(script.sent)][:-1]  # the last one is the final INHIBIT at stop
    gaps = [b - a for a, b in zip(cmds, cmds[1:])]
    assert min(gaps) >= 0.01 - 1e-9, "two command frames less than a period apart"
    in_burst = [t for t in cmds if burst[0].timestamp - 0.01 <= t <= burst[-1].timestamp]
    assert len(in_burst) <= 2  # the key frame before the burst and at most one for the burst's period
    assert len(cmds) <= round((cmds[-1] - cmds[0]) / 0.01) + 1
    assert daemon.scheduler.key_bursts >= 10_000 - 2
    assert sum(1 for t in cmds if T0 + 0.5 < t < T0 + 1.9) == pytest.approx(140, abs=2)


def test_key_frames_with_jitter_make_one_cycle_each_decided_at_most_their_jitter_late(make_core, cmd_decoder):
    """The simulated car's key frames come 9.8..10.2 ms apart: each makes one
    cycle, at its time or (less than a period after the previous cycle) one
    period after that cycle, never more than the jitter late."""
    car = SimulatedCar(build_manoeuvre("straight", speed_kmh=50.0, duration_s=2.0), CarSetup(time_origin=T0))
    frames = car.run()
    keys = [m.timestamp for m in frames if m.arbitration_id == WHEEL_SPEEDS_ID]
    daemon, script = _run_scripted(make_core(), frames, until=keys[-1] + 0.005)
    cmds = [t for t, _ in cmd_decoder.commands(script.sent) if t <= keys[-1] + 0.0005]
    assert len(cmds) == len(keys)
    late = [c - k for c, k in zip(cmds, keys)]
    assert min(late) >= -1e-9 and max(late) < 0.0005
    assert min(b - a for a, b in zip(cmds, cmds[1:])) >= 0.01 - 1e-9
    assert daemon.scheduler.key_bursts == 0
