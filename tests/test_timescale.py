"""The stretched clock ($STABMON_TIME_SCALE, monitor.timescale): the daemon and the car at k > 1
decide on the same logical times as at k = 1, and only the wall clock is longer."""

from __future__ import annotations

import math

import can
import pytest

from monitor.config.service import ReconnectConfig
from monitor.errors import ConfigError
from monitor.runtime.busio_link import BusLink, BusSettings
from monitor.runtime.daemon import Daemon
from monitor.runtime.sdnotify import SdNotifier
from monitor.sim.car import CarSetup, SimulatedCar
from monitor.sim.closed_loop import BusCarRunner
from monitor.sim.manoeuvres import build_manoeuvre
from monitor.timescale import ENV, TimeScale
from tests.service_harness import BusScript, CommandDecoder, FakeClock, ScriptedBus, run_cli_with_fake_daemon

T0 = 1000.0
WHEEL_SPEEDS_ID = 0xB0


@pytest.mark.parametrize("text, k", [(None, 1.0), ("", 1.0), ("1", 1.0), ("4", 4.0), (" 2.5 ", 2.5), ("1000", 1000.0)])
def test_scale_from_the_environment(text, k):
    env = {} if text is None else {ENV: text}
    assert TimeScale.from_env(env).k == k
    assert TimeScale.from_env(env).real_time is (k == 1.0)


@pytest.mark.parametrize("text", ["fast", "0.5", "0", "-3", "nan", "inf", "1001"])
def test_a_bad_scale_is_one_clear_error_naming_the_variable(text):
    with pytest.raises(ConfigError, match=r"\$STABMON_TIME_SCALE.*1\.\.1000.*" + text.replace(".", r"\.")):
        TimeScale.from_env({ENV: text})


def test_logical_time_is_wall_time_over_k():
    wall = FakeClock(4000.0)
    scale = TimeScale(4.0, wall_time=wall, wall_monotonic=wall, wall_sleep=wall.sleep)
    assert scale.time() == 1000.0 and scale.monotonic() == 1000.0
    scale.sleep(0.25)  # a quarter of a logical second is a whole wall second
    assert wall.now == 4001.0 and scale.time() == 1000.25
    assert scale.stamp(4002.0) == 1000.5
    assert scale.wall_s(0.01) == pytest.approx(0.04) and scale.logical_s(0.04) == pytest.approx(0.01)


@pytest.fixture(scope="module")
def car_frames():
    """2 s of the car's frames (straight, 50 km/h), times in logical seconds from T0."""
    car = SimulatedCar(build_manoeuvre("straight", speed_kmh=50.0, duration_s=2.0), CarSetup(time_origin=T0))
    return car.run()


def _wall_frames(frames, k):
    """The car's frames as a kernel would stamp them on a wall clock k times slower."""
    return [can.Message(timestamp=m.timestamp * k, arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id,
                        data=bytes(m.data), check=False) for m in frames]


def _run(core, frames, k, until, faults):
    """The daemon at time scale k on a scripted bus in (virtual) wall time; the frames and the
    fault windows are given in logical time and stretched by k. Returns the frames it sent
    with their logical send times, and the reconnect attempts."""
    wall = FakeClock(T0 * k)
    scale = TimeScale(k, wall_time=wall, wall_monotonic=wall, wall_sleep=wall.sleep)
    script = BusScript(_wall_frames(frames, k), [(a * k, b * k) for a, b in faults])
    link = BusLink(BusSettings("scripted", "x", {}, "test"), ReconnectConfig(),
                   factory=lambda **kw: ScriptedBus(script, wall), time_scale=scale)

    def on_cycle(out, lat):
        if scale.time() >= until:
            daemon.stop()

    daemon = Daemon(core, link, period_s=0.01, fallback_delay_s=0.015, health_interval_s=0.5,
                    notifier=SdNotifier({}), clock=scale.time, on_cycle=on_cycle, max_lag_s=0.03)
    assert daemon.run() == 0
    sent = [can.Message(timestamp=scale.stamp(m.timestamp), arbitration_id=m.arbitration_id,
                        data=bytes(m.data), check=False) for m in script.sent]
    return sent, script.opens, daemon


def test_the_daemon_at_k_4_decides_what_it_decides_at_k_1_at_the_same_logical_times(make_core, car_frames):
    """Same frames, a silence (timer cycles) and a link outage with reconnects: the commands, their
    reasons, their counters and their logical times are identical at k = 1 and k = 4 (4 x a
    float is exact), while the run took 4 times the wall time."""
    decoder = CommandDecoder()
    silence_from = T0 + 1.2
    frames = [m for m in car_frames if not silence_from <= m.timestamp < silence_from + 0.3]
    faults = [(T0 + 1.6, T0 + 1.75)]
    runs = {k: _run(make_core(), frames, k, T0 + 2.4, faults) for k in (1.0, 4.0)}
    one, four = ([(t, d["Command"], d["AbortReason"], d["MonitorCommand_Counter"]) for t, d in decoder.commands(s)]
                 for s, _, _ in (runs[1.0], runs[4.0]))
    assert len(one) > 200
    assert four == one
    # the run covered key cycles, timer cycles in the silence, the outage and reconnects
    reasons = {r for _, _, r, _ in one}
    assert "SIGNAL_TIMEOUT" in reasons
    assert runs[4.0][1] == runs[1.0][1] > 1  # the same reopen attempts (the backoff is logical)
    assert runs[4.0][2].core.late_cycles == runs[1.0][2].core.late_cycles == 0  # no lag: only the wall clock is longer
    diag_one = [m.timestamp for m in runs[1.0][0] if m.arbitration_id == 0x3F0]
    diag_four = [m.timestamp for m in runs[4.0][0] if m.arbitration_id == 0x3F0]
    assert diag_four == diag_one and len(diag_one) > 20


def test_the_lag_guard_counts_logical_periods(make_core, car_frames):
    """A loop that is 60 ms of wall time late: at k = 1 that is past the 3-period (30 ms) guard,
    at k = 4 it is 15 logical ms and within it."""
    late = {}
    for k in (1.0, 4.0):
        wall = FakeClock(T0 * k)
        scale = TimeScale(k, wall_time=wall, wall_monotonic=wall, wall_sleep=wall.sleep)
        script = BusScript(_wall_frames(car_frames, k))
        link = BusLink(BusSettings("scripted", "x", {}, "test"), ReconnectConfig(),
                       factory=lambda **kw: ScriptedBus(script, wall), time_scale=scale)
        core = make_core()
        orig = core.cycle

        def slow(t, inputs_down=False, _orig=orig, _wall=wall, _t=scale, **kw):
            if T0 + 1.0 <= t <= T0 + 1.05:
                _wall.now += 0.06  # the loop stalls 60 ms of wall time in these cycles
            return _orig(t, inputs_down, **kw)

        core.cycle = slow

        def on_cycle(out, lat, _s=scale):
            if _s.time() >= T0 + 1.5:
                daemon.stop()

        daemon = Daemon(core, link, period_s=0.01, fallback_delay_s=0.015, health_interval_s=100.0,
                        notifier=SdNotifier({}), clock=scale.time, on_cycle=on_cycle, max_lag_s=0.03)
        daemon.run()
        late[k] = core.late_cycles
    assert late[1.0] > 0
    assert late[4.0] == 0


class _LoopbackBus(can.BusABC):
    """Records what the car sends with the wall time it was sent at; never receives."""

    def __init__(self, wall):
        self.wall = wall
        self.sent: list[float] = []
        super().__init__(channel="loopback")

    def send(self, msg, timeout=None):
        self.sent.append(self.wall.now)

    def _recv_internal(self, timeout):
        self.wall.sleep(timeout or 0.0)
        return None, False


@pytest.mark.parametrize("k", [1.0, 2.5])
def test_the_car_on_a_bus_steps_every_k_times_its_period_of_wall_time(k):
    wall = FakeClock(50.0)
    scale = TimeScale(k, wall_time=wall, wall_monotonic=wall, wall_sleep=wall.sleep)
    car = SimulatedCar(build_manoeuvre("straight", speed_kmh=50.0, duration_s=0.5), CarSetup(time_origin=scale.time()))
    bus = _LoopbackBus(wall)
    runner = BusCarRunner(car, bus, pace="realtime", time_scale=scale)
    runner.run()
    bus.shutdown()
    span = bus.sent[-1] - bus.sent[0]
    assert car.time == pytest.approx(0.5)
    # the car's frames span its 0.5 s (less a period) of simulated time, stretched by k on the wall
    assert span == pytest.approx(k * (0.5 - car.dt), abs=k * car.dt)
    assert runner.stats.late_periods == 0 and not math.isnan(span)


def _run_cli(monkeypatch, argv, k_text):
    """`stabmon run ARGV` with $STABMON_TIME_SCALE = k_text and the daemon replaced."""
    from monitor.runtime import busio_link

    monkeypatch.setattr(busio_link, "vcan0_present", lambda: False)
    monkeypatch.setenv(ENV, k_text)
    return run_cli_with_fake_daemon(monkeypatch, ["run", *argv])


def test_stabmon_run_reads_the_scale_once_for_its_link_and_its_clock(monkeypatch, capsys):
    code, made = _run_cli(monkeypatch, ["--interface", "virtual", "--channel", "test-timescale"], "3")
    assert code == 0
    assert made["link_scale"] == TimeScale(3.0)
    assert made["clock"].__self__ == TimeScale(3.0)  # the daemon reads the link's stretched clock
    assert made["max_lag_s"] == pytest.approx(0.03)  # the limits stay logical: 3 periods
    code, made = _run_cli(monkeypatch, ["--interface", "virtual", "--channel", "test-timescale"], "1")
    assert code == 0 and made["link_scale"] is None
    import time

    assert made["clock"] is time.time  # real time: the wall clock itself


def test_stabmon_run_refuses_a_bad_scale_and_the_demo_under_a_scale(monkeypatch, capsys):
    code, _ = _run_cli(monkeypatch, ["--interface", "virtual", "--channel", "test-timescale"], "0.1")
    assert code == 2
    err = capsys.readouterr().err
    assert "$STABMON_TIME_SCALE" in err and "0.1" in err and "Traceback" not in err
    code, made = _run_cli(monkeypatch, ["--demo"], "2")
    assert code == 2 and not made
    assert "demo runs in real time only" in capsys.readouterr().err
