"""Closed loop: the simulated car and the daemon in one process. The
unstable run of the matrix (low friction, stale dry-road friction estimate,
strong rear braking in a 55 km/h corner) spins open loop; in closed loop the
monitor aborts the excitation and the car stays stable.

Twice: in virtual time (the daemon's own loop against the car as its bus
peer: deterministic), and in real time on python-can's virtual bus (daemon
thread + the simulator's BusCarRunner thread)."""

from __future__ import annotations

import collections
import threading
import uuid

import can

from monitor.runtime.busio_link import BusLink, BusSettings
from monitor.runtime.core import build_core
from monitor.runtime.daemon import Daemon
from monitor.runtime.sdnotify import SdNotifier
from monitor.sim.car import CarSetup, SimulatedCar
from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre
from monitor.sim.replay_set import MATRIX
from tests.service_harness import CommandDecoder, FakeClock

T0 = 5000.0
STABILITY_REASONS = {"OUTSIDE_REGION", "REAR_SLIP_LIMIT", "REAR_WHEEL_LOCK", "FRICTION_MISMATCH", "UTILIZATION_LIMIT"}
CASE = next(c for c in MATRIX if c.name == "constant_radius_55kmh_mu0.3_excitation")


def _manoeuvre(duration_s=None):
    exc = ExcitationSchedule(torque_nm=CASE.torque_nm, bias=CASE.bias, start_s=4.0, ramp_s=CASE.ramp_s, hold_s=CASE.hold_s)
    return build_manoeuvre(CASE.manoeuvre, speed_kmh=CASE.speed_kmh, mu=CASE.mu, excitation=exc, duration_s=duration_s)


def _setup(**kw):
    return CarSetup(friction_estimate=CASE.friction_estimate, **kw)


class CarAsBus(can.BusABC):
    """The simulated car as the daemon's bus peer in virtual time: recv()
    steps the car when its frames are used up and advances the clock to
    each frame; send() hands the daemon's frames to the car."""

    def __init__(self, car: SimulatedCar, clock: FakeClock, **kwargs):
        self.car = car
        self.clock = clock
        self.pending: collections.deque = collections.deque()
        self.commands = []
        super().__init__(channel="car")

    def recv(self, timeout=None):
        limit = self.clock.now + (timeout or 0.0)
        while not self.pending and not self.car.finished:
            self.pending.extend(self.car.step())
        if self.pending and self.pending[0].timestamp <= limit:
            m = self.pending.popleft()
            self.clock.now = max(self.clock.now, m.timestamp)
            return m
        self.clock.now = limit
        return None

    def _recv_internal(self, timeout):
        return self.recv(timeout), False

    def send(self, msg, timeout=None):
        self.car.on_frame(msg, t=self.clock.now - T0)
        if msg.arbitration_id == self.car.command_reader.frame_id:
            self.commands.append((self.clock.now - T0, msg))


def test_open_loop_spins_closed_loop_stays_stable_virtual_time(default_config, default_mapping, default_lookup):
    open_car = SimulatedCar(_manoeuvre(), _setup(time_origin=T0), gated=False)
    open_car.run()
    open_out = open_car.outcome()
    assert not open_out["stable"], "the case must spin open loop"
    t_loc = open_out["loss_of_control_t"]

    car = SimulatedCar(_manoeuvre(), _setup(time_origin=T0), gated=True)
    clock = FakeClock(T0)
    bus = CarAsBus(car, clock)
    link = BusLink(BusSettings("car", "sim", {}, "test"), factory=lambda **kw: bus, clock=clock, sleep=clock.sleep)
    core = build_core(default_config, default_mapping, lookup=default_lookup)
    decisions = []

    def on_cycle(out, lat):
        decisions.append((out.t - T0, out.decision.command.name, out.decision.reason.name))
        if car.finished:
            daemon.stop()

    daemon = Daemon(core, link, period_s=0.01, fallback_delay_s=0.015, notifier=SdNotifier({}), clock=clock,
                    on_cycle=on_cycle)
    assert daemon.run() == 0
    out = car.outcome()
    assert out["stable"], f"closed loop lost control: {out}"
    exc = out["excitation"]
    assert exc["t_apply"] is not None, "the monitor never let the excitation start"
    first_abort = next(d for d in decisions if d[1] == "ABORT")
    assert first_abort[2] in STABILITY_REASONS
    assert exc["t_abort"] is not None and exc["t_abort"] <= t_loc
    assert first_abort[0] < t_loc
    # while the car applied torque the monitor had said ACTIVATE (or had just stopped saying it)
    activates = [d for d in decisions if d[1] == "ACTIVATE"]
    assert activates and activates[0][0] <= exc["t_apply"] + 1e-9


def test_closed_loop_on_the_virtual_bus_in_real_time(default_config, default_mapping, default_lookup):
    from monitor.sim.closed_loop import BusCarRunner

    channel = f"stabmon-cl-{uuid.uuid4().hex}"
    link = BusLink(BusSettings("virtual", channel, {}, "test"))
    link.open()
    daemon = Daemon(build_core(default_config, default_mapping, lookup=default_lookup), link, period_s=0.01,
                    health_interval_s=60.0, notifier=SdNotifier({}))
    th = threading.Thread(target=daemon.run, daemon=True)
    th.start()
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        assert daemon.wait_running()
        car = SimulatedCar(_manoeuvre(duration_s=6.5), _setup(), gated=True)
        stats = BusCarRunner(car, bus, pace="realtime", record=True).run()
    finally:
        daemon.stop()
        th.join(5.0)
        bus.shutdown()
    out = car.outcome()
    assert stats.commands_received > 500
    assert out["excitation"]["t_apply"] is not None, "never ACTIVATEd"
    assert car.first_abort_t is not None, "the monitor never aborted"
    assert out["stable"], f"closed loop lost control: {out}"
    dec = CommandDecoder()
    aborts = [d for _, d in dec.commands(stats.log) if d["Command"] == "ABORT"]
    # under a heavily loaded machine a late car thread can make the inputs time out first
    # (an ABORT for signal_timeout, also safe); the virtual-time test pins the stability reason
    assert aborts and aborts[0]["AbortReason"] in STABILITY_REASONS | {"SIGNAL_TIMEOUT"}
    print("real-time closed loop: first ABORT", aborts[0]["AbortReason"], "at", car.first_abort_t)
