"""Closed loop: the simulated car (:class:`~monitor.sim.car.SimulatedCar`
with ``gated=True``) against a stability monitor.

- :class:`LockstepLoop`: car and monitor in one process, no bus, no sleeps:
  each control period the car's frames go to a monitor callable and the
  frames it returns (its MonitorCommand) go back to the car before the next
  period. This is what tests use alongside the monitor pipeline.
- :class:`BusCarRunner`: the car on a python-can bus against a monitor
  running elsewhere (the daemon): ``pace="realtime"`` sends every frame at
  its wall-clock time; ``pace="lockstep"`` sends a period's frames as fast as
  possible and waits (up to ``reply_timeout_s``) for the monitor's command
  before the next period, so a run takes as long as the daemon needs.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Literal

import can

from monitor.sim.car import SimulatedCar

__all__ = ["LockstepLoop", "BusCarRunner", "RunnerStats"]

log = logging.getLogger(__name__)

Monitor = Callable[[list[can.Message]], Iterable[can.Message]]


class LockstepLoop:
    """One process, one thread: ``step()`` runs one control period of the
    car, feeds its frames to ``monitor`` and the monitor's answers back to
    the car. ``frames`` keeps every frame of both sides in time order when
    ``record`` is set (e.g. to write a closed-loop candump log)."""

    def __init__(self, car: SimulatedCar, monitor: Monitor, *, record: bool = False):
        self.car = car
        self.monitor = monitor
        self.record = record
        self.frames: list[can.Message] = []

    def step(self) -> tuple[list[can.Message], list[can.Message]]:
        """(car frames, monitor frames) of one control period."""
        sent = self.car.step()
        answers = list(self.monitor(sent))
        for msg in answers:
            self.car.on_frame(msg)
        if self.record:
            self.frames.extend(sent)
            self.frames.extend(answers)
        return sent, answers

    def run(self, duration_s: float | None = None) -> SimulatedCar:
        """Step to the end of the manoeuvre (or ``duration_s`` [s])."""
        end = self.car.manoeuvre.duration_s if duration_s is None else duration_s
        while self.car.time < end - 1e-9:
            self.step()
        return self.car


@dataclass
class RunnerStats:
    """What a :class:`BusCarRunner` run did."""

    periods: int = 0
    frames_sent: int = 0
    commands_received: int = 0
    missed_replies: int = 0  #: lockstep periods without a command within the timeout
    late_periods: int = 0  #: realtime periods that started behind the wall clock
    send_errors: int = 0
    wall_s: float = 0.0
    log: list[can.Message] = field(default_factory=list)


class BusCarRunner:
    """The simulated car on a python-can bus (see module doc)."""

    def __init__(self, car: SimulatedCar, bus: can.BusABC, *, pace: Literal["realtime", "lockstep"] = "realtime",
                 reply_timeout_s: float = 0.05, record: bool = False):
        if pace not in ("realtime", "lockstep"):
            raise ValueError(f"pace must be 'realtime' or 'lockstep', got {pace!r}")
        self.car = car
        self.bus = bus
        self.pace = pace
        self.reply_timeout_s = reply_timeout_s
        self.record = record
        self.stats = RunnerStats()
        self._wall0: float | None = None

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
            self.stats.frames_sent += 1
        except can.CanError as exc:
            self.stats.send_errors += 1
            log.warning("send failed for 0x%X: %s", msg.arbitration_id, exc)
        if self.record:
            self.stats.log.append(msg)

    def send_period(self) -> list[can.Message]:
        """Step the car one period and send its frames (in real time: each at
        its wall-clock time); returns them."""
        frames = self.car.step()
        if self.pace == "realtime":
            if self._wall0 is None:
                self._wall0 = time.monotonic() - (frames[0].timestamp - self.car.setup.time_origin if frames else 0.0)
            behind = False
            for msg in frames:
                due = self._wall0 + (msg.timestamp - self.car.setup.time_origin)
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                elif wait < -self.car.dt:
                    behind = True
                self._send(msg)
            self.stats.late_periods += behind
        else:
            for msg in frames:
                self._send(msg)
        self.stats.periods += 1
        return frames

    def collect(self, timeout_s: float = 0.0) -> int:
        """Hand every frame waiting on the bus to the car (a MonitorCommand
        sets its verdict); with ``timeout_s`` > 0 wait that long for the first
        command. Returns the number of commands received."""
        got = 0
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            msg = self.bus.recv(timeout=max(remaining, 0.0) if got == 0 and timeout_s > 0 else 0.0)
            if msg is None:
                break
            before = self.car.verdicts_received
            self.car.on_frame(msg)
            if self.car.verdicts_received > before:
                got += 1
                self.stats.commands_received += 1
                if self.record:
                    self.stats.log.append(msg)
        return got

    def run(self, duration_s: float | None = None) -> RunnerStats:
        """Run to the end of the manoeuvre (or ``duration_s`` [s])."""
        end = self.car.manoeuvre.duration_s if duration_s is None else duration_s
        t_start = time.monotonic()
        while self.car.time < end - 1e-9:
            self.send_period()
            if self.pace == "lockstep":
                if self.collect(self.reply_timeout_s) == 0:
                    self.stats.missed_replies += 1
            else:
                self.collect(0.0)
        self.stats.wall_s = time.monotonic() - t_start
        return self.stats
