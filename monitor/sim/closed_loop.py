"""Closed loop: the simulated car (:class:`~monitor.sim.car.SimulatedCar`
with ``gated=True``) against a stability monitor.

- :class:`LockstepLoop`: car and monitor in one process, no bus, no sleeps:
  each control period the car's frames go to a monitor callable and the
  frames it returns (its MonitorCommand) go back to the car before the next
  period. This is what tests use alongside the monitor pipeline.
- :class:`BusCarRunner`: the car on a python-can bus against a monitor
  running elsewhere (the daemon): ``pace="realtime"`` sends every frame at
  its wall-clock time (or, with ``batch_s``, the frames due close together
  as one burst; with ``listen``, receiving while it waits); ``pace="lockstep"`` sends a period's frames as fast as
  possible and waits (up to ``reply_timeout_s``) for the monitor's command
  before the next period, so a run takes as long as the daemon needs.
  With a ``time_scale`` (:class:`monitor.timescale.TimeScale`) its clock,
  sleeps and receive timeouts are logical: each 10 ms period lasts k x 10 ms
  of wall time.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Literal

import can

from monitor.sim.car import SimulatedCar
from monitor.timescale import TimeScale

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
    late_periods: int = 0  #: realtime periods with a frame (group) sent more than a period behind the wall clock
    max_late_s: float = 0.0  #: the most a frame (group) went out behind its wall-clock time [s]
    send_errors: int = 0
    wall_s: float = 0.0
    log: list[can.Message] = field(default_factory=list)


class BusCarRunner:
    """The simulated car on a python-can bus (see module doc)."""

    def __init__(self, car: SimulatedCar, bus: can.BusABC, *, pace: Literal["realtime", "lockstep"] = "realtime",
                 reply_timeout_s: float = 0.05, record: bool = False, batch_s: float = 0.0, listen: bool = False,
                 time_scale: TimeScale | None = None):
        if pace not in ("realtime", "lockstep"):
            raise ValueError(f"pace must be 'realtime' or 'lockstep', got {pace!r}")
        if not batch_s >= 0:
            raise ValueError(f"batch_s must be >= 0 s, got {batch_s!r}")
        self.car = car
        self.bus = bus
        self.pace = pace
        self.reply_timeout_s = reply_timeout_s
        self.record = record
        self.batch_s = float(batch_s)
        self.listen = listen
        self.stats = RunnerStats()
        self._wall0: float | None = None
        #: the clock every wait reads (logical under a time scale, else the wall clock)
        scale = time_scale
        self._now = scale.monotonic if scale is not None else time.monotonic
        self._sleep = scale.sleep if scale is not None else time.sleep
        self._wall_s = scale.wall_s if scale is not None else float
        send_batch = getattr(bus, "send_batch", None)
        self._send_batch = send_batch if callable(send_batch) else None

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
        """Step the car one period and send its frames; returns them.

        In real time each frame goes out at its wall-clock time, or with
        ``batch_s`` > 0 the frames due within ``batch_s`` of the first of a
        group go out together at its time (one wake-up, and on a bus with
        ``send_batch`` one write, per group instead of per frame: fewer
        chances to be scheduled late on a loaded host). With ``listen`` the
        waits are spent receiving (the monitor's commands reach the car as
        they arrive) instead of sleeping."""
        frames = self.car.step()
        if self.pace == "realtime":
            origin = self.car.setup.time_origin
            if self._wall0 is None:
                self._wall0 = self._now() - (frames[0].timestamp - origin if frames else 0.0)
            behind = False
            i, n = 0, len(frames)
            while i < n:
                j = i + 1
                if self.batch_s > 0:
                    while j < n and frames[j].timestamp - frames[i].timestamp < self.batch_s:
                        j += 1
                due = self._wall0 + (frames[i].timestamp - origin)
                wait = due - self._now()
                if wait > 0:
                    self._wait(due, wait)
                else:
                    if wait < -self.car.dt:
                        behind = True
                    if -wait > self.stats.max_late_s:
                        self.stats.max_late_s = -wait
                if j - i > 1 and self._send_batch is not None:
                    self._send_many(frames[i:j])
                else:
                    for msg in frames[i:j]:
                        self._send(msg)
                i = j
            self.stats.late_periods += behind
        else:
            for msg in frames:
                self._send(msg)
        self.stats.periods += 1
        return frames

    def _wait(self, due: float, wait: float) -> None:
        """Until monotonic time ``due`` (``wait`` s from now): asleep, or with
        ``listen`` receiving frames for the car."""
        if not self.listen:
            self._sleep(wait)
            return
        while wait > 0:
            msg = self.bus.recv(timeout=self._wall_s(wait))
            if msg is not None:
                self._deliver(msg)
            wait = due - self._now()

    def _send_many(self, msgs: list[can.Message]) -> None:
        send_batch = self._send_batch
        assert send_batch is not None  # the caller's condition
        try:
            send_batch(msgs)
            self.stats.frames_sent += len(msgs)
        except can.CanError as exc:
            self.stats.send_errors += len(msgs)
            log.warning("send failed for %d frames from 0x%X: %s", len(msgs), msgs[0].arbitration_id, exc)
        if self.record:
            self.stats.log.extend(msgs)

    def _deliver(self, msg: can.Message) -> bool:
        """Hand a received frame to the car; True when it was a command."""
        before = self.car.verdicts_received
        self.car.on_frame(msg)
        if self.car.verdicts_received > before:
            self.stats.commands_received += 1
            if self.record:
                self.stats.log.append(msg)
            return True
        return False

    def collect(self, timeout_s: float = 0.0) -> int:
        """Hand every frame waiting on the bus to the car (a MonitorCommand
        sets its verdict); with ``timeout_s`` > 0 wait that long for the first
        command. Returns the number of commands received."""
        got = 0
        deadline = self._now() + timeout_s
        while True:
            remaining = deadline - self._now()
            msg = self.bus.recv(timeout=self._wall_s(max(remaining, 0.0)) if got == 0 and timeout_s > 0 else 0.0)
            if msg is None:
                break
            got += self._deliver(msg)
        return got

    def run(self, duration_s: float | None = None) -> RunnerStats:
        """Run to the end of the manoeuvre (or ``duration_s`` [s])."""
        end = self.car.manoeuvre.duration_s if duration_s is None else duration_s
        t_start = time.monotonic()  # stats.wall_s: wall time, whatever the scale
        while self.car.time < end - 1e-9:
            self.send_period()
            if self.pace == "lockstep":
                if self.collect(self.reply_timeout_s) == 0:
                    self.stats.missed_replies += 1
            else:
                self.collect(0.0)
        self.stats.wall_s = time.monotonic() - t_start
        return self.stats
