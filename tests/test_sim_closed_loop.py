"""The excitation controller's gating and the closed-loop runners
(monitor.sim.excitation, monitor.sim.closed_loop), with a scripted monitor
standing in for the real pipeline."""

from __future__ import annotations

import cantools
import numpy as np
import pytest

from monitor.busio.encoder import FrameEncoder
from monitor.busio.outputs import Command, MonitorCommandEncoder
from monitor.sim.car import DEFAULT_DBC, CarSetup, SimulatedCar
from monitor.sim.closed_loop import BusCarRunner, LockstepLoop
from monitor.sim.excitation import ExcitationController, ExcitationPhase
from monitor.sim.manoeuvres import ExcitationSchedule, constant_radius, straight_ahead
from monitor.sim.sensors import SensorNoise

DB = cantools.database.load_file(str(DEFAULT_DBC))
REQ_ID = DB.get_message_by_name("ExcitationRequest").frame_id
SPIN = ExcitationSchedule(torque_nm=1200.0, bias=0.3, start_s=4.0, ramp_s=0.5, hold_s=2.0, abort_ramp_s=0.1)
QUIET = CarSetup(noise=SensorNoise.none(), bus_jitter_s=0.0)


# ------------------------------------------------------------ the controller
def test_trapezoid_levels():
    s = ExcitationSchedule(torque_nm=1000.0, bias=0.4, start_s=1.0, ramp_s=0.5, hold_s=1.0)
    assert [s.level(t) for t in (0.0, 0.25, 0.5, 1.0, 1.5, 1.75, 2.0, 3.0)] == [0.0, 0.5, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0]
    assert s.front_torque_nm == pytest.approx(400.0) and s.rear_torque_nm == pytest.approx(-600.0)
    with pytest.raises(ValueError):
        ExcitationSchedule(torque_nm=100.0, bias=1.5)


def _drive(ctrl, verdicts, dt=0.01):
    """Run the controller over a list of (verdict, age) per period."""
    out = []
    for k, (verdict, age) in enumerate(verdicts):
        out.append(ctrl.update(k * dt, dt, verdict, age))
    return out


def test_open_loop_applies_at_the_request_time_whatever_the_monitor_says():
    s = ExcitationSchedule(torque_nm=500.0, bias=0.5, start_s=0.1, ramp_s=0.1, hold_s=0.2)
    out = _drive(ExcitationController(s, gated=False), [(Command.ABORT, 0.0)] * 60)
    levels = np.array([o.applied_torque for o in out])
    assert np.all(levels[:10] == 0) and levels[10] > 0
    assert levels.max() == pytest.approx(500.0)
    assert levels[-1] == 0 and out[-1].phase is ExcitationPhase.DONE
    assert all(o.request for o in out[:40]) and not out[-1].request  # requested 0.1 s ahead


def test_gated_waits_for_activate_and_ramps_off_on_abort():
    s = ExcitationSchedule(torque_nm=600.0, bias=0.5, start_s=0.0, ramp_s=0.1, hold_s=1.0, abort_ramp_s=0.05)
    ctrl = ExcitationController(s, gated=True)
    verdicts = [(Command.INHIBIT, 0.0)] * 5 + [(Command.ACTIVATE, 0.0)] * 20 + [(Command.ABORT, 0.0)] * 20
    out = _drive(ctrl, verdicts)
    levels = np.array([o.applied_torque for o in out])
    assert np.all(levels[:5] == 0) and all(o.request and not o.active for o in out[:5])
    assert levels[24] == pytest.approx(600.0)
    # ABORT at period 25: 600 Nm off in 0.05 s = 5 periods
    assert levels[25] == pytest.approx(600.0 - 120.0)
    assert np.all(levels[30:] == 0) and ctrl.t_abort == pytest.approx(0.25)
    assert not out[25].request and ctrl.abort_cause == "ABORT"
    assert ctrl.phase is ExcitationPhase.DONE  # never again in this run


def test_gated_stale_activate_counts_as_no_permission():
    s = ExcitationSchedule(torque_nm=600.0, bias=0.5, start_s=0.0, ramp_s=0.1, hold_s=1.0)
    ctrl = ExcitationController(s, gated=True, command_timeout_s=0.03)
    ages = [0.0] * 10 + [0.01, 0.02, 0.03, 0.04]
    out = _drive(ctrl, [(Command.ACTIVATE, a) for a in ages])
    assert out[12].phase is ExcitationPhase.APPLYING
    assert out[13].phase in (ExcitationPhase.ABORTING, ExcitationPhase.DONE)
    assert ctrl.abort_cause == "monitor command timed out"


def test_gated_withdraws_the_request_without_activate():
    s = ExcitationSchedule(torque_nm=600.0, bias=0.5, start_s=0.0, wait_s=0.2)
    out = _drive(ExcitationController(s, gated=True), [(None, float("inf"))] * 40)
    assert all(o.applied_torque == 0 for o in out)
    assert out[19].request and not out[21].request and out[-1].phase is ExcitationPhase.DONE


# ------------------------------------------------------------- closed loop
class ScriptedMonitor:
    """Stands in for the monitor: INHIBIT until the car requests, then
    ACTIVATE, and ABORT from ``abort_at`` [s] on (None: never)."""

    def __init__(self, abort_at: float | None, clock=None):
        self.abort_at = abort_at
        self.clock = clock  # None: the frames' timestamps (a real bus restamps them)
        self.encoder = MonitorCommandEncoder(FrameEncoder(DB))
        self.requested = False
        self.t = 0.0

    def __call__(self, frames):
        for msg in frames:
            self.t = msg.timestamp if self.clock is None else self.clock()
            if msg.arbitration_id == REQ_ID:
                self.requested = bool(DB.decode_message(REQ_ID, msg.data, decode_choices=False)["ExcitationRequested"])
        if self.abort_at is not None and self.t >= self.abort_at:
            command = Command.ABORT
        else:
            command = Command.ACTIVATE if self.requested else Command.INHIBIT
        return [self.encoder.encode(command, "ACTIVE" if command is Command.ACTIVATE else "ARMED", timestamp=self.t)]


def test_open_loop_spin_is_prevented_by_an_early_abort_in_closed_loop():
    man = constant_radius(30.0, 0.3, excitation=SPIN)
    open_loop = SimulatedCar(man, QUIET)
    open_loop.run()
    assert not open_loop.outcome()["stable"]

    loop = LockstepLoop(SimulatedCar(man, QUIET, gated=True), ScriptedMonitor(abort_at=4.2), record=True)
    car = loop.run()
    out = car.outcome()
    assert out["stable"], out
    # requested 0.1 s before the planned start; applied the period after the first ACTIVATE
    assert out["excitation"]["t_request"] == pytest.approx(3.9)
    assert out["excitation"]["t_apply"] == pytest.approx(3.91, abs=1e-6)
    assert out["excitation"]["t_abort"] == pytest.approx(4.21, abs=0.011)
    assert car.first_abort_t == pytest.approx(4.2, abs=0.011)
    applied = car.truth.column("excitation_torque_nm")
    t = car.truth.column("t_s")
    assert np.all(applied[t > 4.35] == 0.0)
    cmd_ids = [m.arbitration_id for m in loop.frames]
    assert cmd_ids.count(0x080) == len(car.truth)  # one command per period was recorded


def test_closed_loop_without_abort_spins_like_open_loop():
    man = constant_radius(30.0, 0.3, excitation=SPIN)
    car = LockstepLoop(SimulatedCar(man, QUIET, gated=True), ScriptedMonitor(abort_at=None)).run()
    assert not car.outcome()["stable"]


def test_bus_runner_in_lockstep_on_a_virtual_bus(bus_pair):
    car_bus, monitor_bus = bus_pair
    man = straight_ahead(40.0, 1.0, ExcitationSchedule(torque_nm=400.0, bias=0.5, start_s=0.2, ramp_s=0.1, hold_s=0.2),
                         duration_s=1.0)
    car = SimulatedCar(man, QUIET, gated=True)
    runner = BusCarRunner(car, car_bus, pace="lockstep", reply_timeout_s=0.5, record=True)
    monitor = ScriptedMonitor(abort_at=0.45, clock=lambda: car.time)
    while not car.finished:
        sent = runner.send_period()
        received = []
        while True:
            msg = monitor_bus.recv(timeout=0.0)
            if msg is None:
                break
            received.append(msg)
        assert [m.arbitration_id for m in received] == [m.arbitration_id for m in sent]
        for answer in monitor(received):
            monitor_bus.send(answer)
        assert runner.collect(timeout_s=0.5) == 1
    assert runner.stats.periods == 100 and runner.stats.commands_received == 100
    out = car.outcome()
    assert out["excitation"]["t_apply"] is not None and out["excitation"]["t_abort"] == pytest.approx(0.46, abs=0.011)
    assert len(runner.stats.log) == runner.stats.frames_sent + 100


def test_bus_runner_counts_missed_replies_when_no_monitor_answers(bus_pair):
    car_bus, _ = bus_pair
    man = straight_ahead(40.0, 1.0, ExcitationSchedule(torque_nm=400.0, start_s=0.05, wait_s=0.1), duration_s=0.3)
    car = SimulatedCar(man, QUIET, gated=True)
    stats = BusCarRunner(car, car_bus, pace="lockstep", reply_timeout_s=0.001).run()
    assert stats.periods == 30 and stats.missed_replies == 30
    assert car.outcome()["excitation"]["t_apply"] is None  # never applied without ACTIVATE
    assert car.outcome()["excitation"]["abort_cause"] == "no ACTIVATE within the wait time"


def test_bus_runner_rejects_unknown_pace(bus_pair):
    with pytest.raises(ValueError):
        BusCarRunner(SimulatedCar(straight_ahead(), QUIET), bus_pair[0], pace="fast")


class _BatchRecorder:
    """Wraps a bus: records each send/send_batch call (wall time, IDs)."""

    def __init__(self, bus):
        import time as _time

        self._bus = bus
        self._time = _time
        self.calls: list[tuple[float, list[int]]] = []

    def send(self, msg, timeout=None):
        self.calls.append((self._time.monotonic(), [msg.arbitration_id]))
        self._bus.send(msg)

    def send_batch(self, msgs):
        self.calls.append((self._time.monotonic(), [m.arbitration_id for m in msgs]))
        for m in msgs:
            self._bus.send(m)

    def recv(self, timeout=None):
        return self._bus.recv(timeout)


def test_bus_runner_realtime_batches_a_period_and_listens_while_waiting(bus_pair):
    """batch_s = one period: one write per period, in real time; listen: the
    monitor's commands reach the car during the waits (ACTIVATE applied, the
    ABORT at 0.45 s ends the excitation about then), no collect() needed."""
    import threading
    import time

    car_bus, monitor_bus = bus_pair
    man = straight_ahead(40.0, 1.0, ExcitationSchedule(torque_nm=400.0, bias=0.5, start_s=0.2, ramp_s=0.1, hold_s=0.2),
                         duration_s=0.8)
    car = SimulatedCar(man, QUIET, gated=True)
    bus = _BatchRecorder(car_bus)
    runner = BusCarRunner(car, bus, pace="realtime", batch_s=car.dt, listen=True)
    t_start = time.monotonic()
    monitor = ScriptedMonitor(abort_at=0.45, clock=lambda: time.monotonic() - t_start)
    stop = threading.Event()

    def answer():
        while not stop.is_set():
            msg = monitor_bus.recv(0.01)
            if msg is not None and msg.arbitration_id == 0xB0:  # one command per period, on the key frame
                monitor_bus.send(monitor([msg])[0])
            elif msg is not None:
                monitor([msg])

    th = threading.Thread(target=answer, daemon=True)
    th.start()
    try:
        while not car.finished:
            runner.send_period()
    finally:
        stop.set()
        th.join(2.0)
    wall = time.monotonic() - t_start
    assert runner.stats.periods == 80 and wall >= 0.75  # paced, not as fast as possible
    assert len(bus.calls) == 80 and all(len(ids) > 1 for _, ids in bus.calls)  # one burst per period
    assert sum(len(ids) for _, ids in bus.calls) == runner.stats.frames_sent
    gaps = np.diff([t for t, _ in bus.calls])
    assert np.median(gaps) == pytest.approx(car.dt, abs=0.003)
    assert runner.stats.commands_received >= 60  # received while waiting, not by collect()
    out = car.outcome()
    assert out["excitation"]["t_apply"] is not None and out["excitation"]["t_abort"] is not None


def test_bus_runner_realtime_default_sends_frame_by_frame(bus_pair):
    car_bus, _ = bus_pair
    car = SimulatedCar(straight_ahead(40.0, 1.0, None, duration_s=0.1), QUIET)
    bus = _BatchRecorder(car_bus)
    runner = BusCarRunner(car, bus, pace="realtime")
    while not car.finished:
        runner.send_period()
    assert all(len(ids) == 1 for _, ids in bus.calls) and len(bus.calls) == runner.stats.frames_sent
    with pytest.raises(ValueError):
        BusCarRunner(car, bus, batch_s=-1.0)
