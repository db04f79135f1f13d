"""Service building blocks: sd_notify datagrams, JSON logs, the cycle rule,
health figures and the self-healing bus link (no pipeline needed)."""

from __future__ import annotations

import io
import json
import logging
import math
import os
import socket

import can
import pytest

from monitor.busio.scheduler import CycleScheduler
from monitor.config.service import ReconnectConfig
from monitor.runtime.busio_link import BusLink, BusSettings, resolve_bus_settings
from monitor.runtime.logsetup import configure_logging
from monitor.runtime.metrics import HealthMetrics
from monitor.runtime.sdnotify import SdNotifier


# -- sd_notify ----------------------------------------------------------------------
def _listener(tmp_path):
    path = str(tmp_path / "notify.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    srv.settimeout(1.0)
    return srv, path


def test_sdnotify_sends_ready_and_watchdog_datagrams(tmp_path):
    srv, path = _listener(tmp_path)
    try:
        n = SdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "4000000"})
        assert n.enabled and n.watchdog_period_s == pytest.approx(2.0)
        assert n.ready("monitoring vcan0")
        assert srv.recv(4096).decode().split("\n") == ["READY=1", "STATUS=monitoring vcan0"]
        assert n.watchdog()
        assert srv.recv(4096) == b"WATCHDOG=1"
        n.close()
    finally:
        srv.close()


def test_sdnotify_abstract_socket_and_absent_environment():
    name = f"stabmon-test-{os.getpid()}"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(b"\0" + name.encode())
    srv.settimeout(1.0)
    try:
        n = SdNotifier({"NOTIFY_SOCKET": "@" + name})
        assert n.stopping()
        assert srv.recv(100) == b"STOPPING=1"
        assert n.watchdog_period_s is None  # no WATCHDOG_USEC: no pings expected
    finally:
        srv.close()
    quiet = SdNotifier({})
    assert not quiet.enabled and not quiet.ready() and quiet.watchdog_period_s is None


def test_sdnotify_never_blocks_on_a_full_queue(tmp_path):
    srv, path = _listener(tmp_path)
    try:
        n = SdNotifier({"NOTIFY_SOCKET": path})
        sent = [n.watchdog() for _ in range(500)]  # nobody reads: the queue fills up
        assert sent[0] and not sent[-1]  # later ones are dropped, the call returns at once
    finally:
        srv.close()


def test_sdnotify_watchdog_for_another_pid_is_ignored(tmp_path):
    n = SdNotifier({"NOTIFY_SOCKET": str(tmp_path / "x"), "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": str(os.getpid() + 1)})
    assert n.watchdog_period_s is None


# -- logging ------------------------------------------------------------------------
def test_json_log_lines_parse_and_carry_fields():
    buf = io.StringIO()
    handler = configure_logging("json", logging.INFO, stream=buf)
    try:
        logging.getLogger("stabmon.test").info(
            "state %s", "ACTIVE", extra={"fields": {"event": "state_change", "margin": float("nan"), "n": 3}}
        )
        logging.getLogger("stabmon.test").debug("hidden")
    finally:
        logging.getLogger().removeHandler(handler)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1
    rec = json.loads(lines[0])
    assert rec["msg"] == "state ACTIVE" and rec["level"] == "info" and rec["event"] == "state_change"
    assert rec["margin"] is None and rec["n"] == 3 and rec["logger"] == "stabmon.test"


# -- cycle rule ---------------------------------------------------------------------
def test_key_frames_make_cycles_and_timer_takes_over_when_silent():
    s = CycleScheduler(period_s=0.01, key_ids={0xB0})
    s.start(0.0)
    assert s.is_key(0xB0) and not s.is_key(0xB1)
    assert s.key_frame(0.010)
    assert not s.timer_due(0.0249)  # 1.5 periods of grace after the last key frame
    assert s.timer_due(0.025)
    assert s.pop_deadline() == pytest.approx(0.025)
    assert s.timer_due(0.035) and s.pop_deadline() == pytest.approx(0.035)  # then every period
    assert s.key_frame(0.0401)  # the key frame is back: timer re-synchronises to it
    assert s.next_deadline == pytest.approx(0.0551)


def test_timer_only_without_key_ids_and_catch_up():
    s = CycleScheduler(period_s=0.01)
    s.start(1.0)
    assert s.next_deadline == pytest.approx(1.01)
    assert s.timeout(1.004, cap=1.0) == pytest.approx(0.006)
    assert s.skip_to(1.0555) == 4  # deadlines 1.01..1.04 dropped, 1.05 remains
    assert s.pop_deadline() == pytest.approx(1.05)
    with pytest.raises(ValueError):
        CycleScheduler(period_s=0.0)


# -- health -------------------------------------------------------------------------
def test_health_report_percentiles_rejects_and_missed():
    m = HealthMetrics(period_s=0.01)
    m.start(0.0)
    for i in range(100):
        m.frame()
        m.cycle(latency_s=(i + 1) * 1e-4, by_timer=(i % 10 == 0))
    m.cycle(latency_s=0.02, by_timer=False)  # later than a period: missed
    rep = m.report(2.0, {"crc": 5, "unknown_id": 7}, bus_up=True)
    assert rep.frames_per_s == pytest.approx(50.0)
    assert rep.cycles == 101 and rep.timer_cycles == 10 and rep.missed_deadlines == 1
    assert rep.cycle_time_p50_s == pytest.approx(51e-4)
    assert rep.cycle_time_max_s == pytest.approx(0.02)
    assert rep.rejected == {"crc": 5, "unknown_id": 7}
    rep2 = m.report(3.0, {"crc": 6, "unknown_id": 7}, bus_up=False)
    assert rep2.rejected == {"crc": 1, "unknown_id": 0} and rep2.cycles == 0
    assert math.isnan(rep2.cycle_time_p99_s) and rep2.total_cycles == 101
    json.dumps(rep.as_fields())
    assert "DOWN" in rep2.text()


# -- bus settings -------------------------------------------------------------------
def test_bus_settings_precedence():
    none = lambda: {}  # noqa: E731 - python-can finds nothing
    flags = resolve_bus_settings("socketcan", "vcan1", 500000, {"interface": "virtual"}, python_can_config=none)
    assert (flags.interface, flags.channel, flags.options, flags.source) == ("socketcan", "vcan1", {"bitrate": 500000}, "command line")
    cfg = resolve_bus_settings(config_bus={"interface": "virtual", "channel": "x", "bitrate": 250000}, python_can_config=none)
    assert (cfg.interface, cfg.channel, cfg.options["bitrate"], cfg.source) == ("virtual", "x", 250000, "config file")
    env = resolve_bus_settings(config_bus={"interface": None}, python_can_config=lambda: {"interface": "socketcan", "channel": "can0"})
    assert (env.interface, env.channel, env.source) == ("socketcan", "can0", "python-can configuration")
    vcan = resolve_bus_settings(python_can_config=none, has_vcan0=lambda: True)
    assert (vcan.interface, vcan.channel, vcan.demo) == ("socketcan", "vcan0", False)
    demo = resolve_bus_settings(python_can_config=none, has_vcan0=lambda: False)
    assert demo.interface == "virtual" and demo.demo


def test_python_can_environment_is_honoured(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    got = resolve_bus_settings(has_vcan0=lambda: False)
    assert (got.interface, got.channel, got.source) == ("virtual", "from-env", "python-can configuration")


# -- bus link with a fault injector ---------------------------------------------------
class FlakyBus(can.BusABC):
    """A virtual bus that raises can.CanOperationError while ``faults.down``."""

    def __init__(self, channel, faults, **kwargs):
        self._inner = can.Bus(interface="virtual", channel=channel)
        self.faults = faults
        super().__init__(channel=channel)

    def _recv_internal(self, timeout):
        if self.faults["down"]:
            raise can.CanOperationError("Network is down [Error Code 100]")
        return self._inner.recv(timeout), False

    def send(self, msg, timeout=None):
        if self.faults["down"]:
            raise can.CanOperationError("Network is down [Error Code 100]")
        self._inner.send(msg, timeout)

    def shutdown(self):
        self._inner.shutdown()
        super().shutdown()


def test_bus_link_backs_off_exponentially_and_recovers(caplog):
    faults = {"down": False, "opens": 0, "refuse_open": False}
    now = [0.0]

    def factory(interface, channel, **kw):
        faults["opens"] += 1
        if faults["refuse_open"]:
            raise can.CanInitializationError("No such device")
        return FlakyBus(channel, faults)

    link = BusLink(
        BusSettings("virtual", "flaky-link-test", {}, "test"),
        ReconnectConfig(initial_s=0.1, max_s=0.4, factor=2.0),
        factory=factory,
        clock=lambda: now[0],
        sleep=lambda s: now.__setitem__(0, now[0] + s),
    )
    peer = can.Bus(interface="virtual", channel="flaky-link-test")
    try:
        assert link.open() and link.up
        assert link.send(can.Message(arbitration_id=1, data=b"\1", is_extended_id=False))
        assert peer.recv(1.0).arbitration_id == 1
        caplog.set_level(logging.INFO, logger="stabmon.bus")
        faults["down"] = True
        assert not link.send(can.Message(arbitration_id=1, is_extended_id=False))
        assert not link.up and link.in_outage and link.retry_at == pytest.approx(0.1)
        faults["refuse_open"] = True
        delays = []
        for _ in range(4):  # recv while down sleeps until the retry, then reopens and fails again
            link.recv(10.0)
            delays.append(round(link.retry_at - now[0], 6))
        assert delays == [0.2, 0.4, 0.4, 0.4]  # doubled, capped at max_s
        faults["refuse_open"] = False
        faults["down"] = False
        assert link.recv(10.0) is None  # sleeps until the retry time, reopens
        assert link.up and link.in_outage  # open, but nothing went through yet
        peer.send(can.Message(arbitration_id=2, data=b"\2", is_extended_id=False))
        got = link.recv(1.0)
        assert got is not None and got.arbitration_id == 2
        assert link.up and not link.in_outage and link.outages == 1
        assert any("works again" in r.getMessage() for r in caplog.records)
    finally:
        link.close()
        peer.shutdown()


def test_demo_runs_follow_each_other_without_a_speed_drop_that_reads_as_wheel_lock(default_config):
    """The demo car jumps from one manoeuvre's speed to the next without a
    pause: a drop beyond the rear-lock slip would make the monitor hold the
    next run's excitation off for wheel lock (it did, 65 -> 50 km/h)."""
    from monitor.sim.demo import DEMO_PROGRAMME

    lock = default_config.activation.rear_lock_slip  # negative, e.g. -0.15
    speeds = [run.speed_kmh for run in DEMO_PROGRAMME]
    for before, after in zip(speeds, speeds[1:] + speeds[:1]):  # the programme loops
        assert (after - before) / before > lock, (before, after)
