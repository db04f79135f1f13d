"""The monitor daemon's loop.

One thread does everything, so no lock or thread hand-over sits between a
frame and its decision:

* ``bus.recv`` with a timeout that ends at the next timer deadline;
* every frame is decoded as it arrives (``core.feed``);
* a key frame makes a cycle at once, at most one per period (a key frame
  less than a period after the last cycle has its cycle one period after
  that one; a burst's extra key frames are counted as ``key_burst`` in the
  health line); without key frames the timer makes the cycles
  (monitor.busio.scheduler), so a silent or dead bus still yields
  INHIBIT/ABORT on time;
* each cycle sends the MonitorCommand first, then the diagnostics when due
  (their values and encoding never delay the command);
* frames of IDs the core does not use are dropped on arrival (counted as
  unknown IDs; on the virtual bus the bridge does not even queue them);
* a cycle that starts more than ``max_lag_s`` after it became due (the
  service's ``max_lag_periods``) is answered fail-safe, never ACTIVATE;
* before a timer cycle the frames already waiting are read: a key frame
  that came by the deadline, and was only read late, makes its cycle instead;
  when frames stamped after the deadline are waiting (the loop is behind the
  bus), the timer cycle is the deadline's, judged on the frames up to it, so a
  late loop sends late decisions (reported as such) but never mistakes its
  own delay for stale inputs; only with nothing waiting is the cycle "now";
* the GIL switch interval is short while the loop runs, so another thread
  of the process (a bus bridge, a notifier) holds the woken loop up for at
  most ``switch_interval_s``;
* one log line per change of state or command, with its reason; a health
  line every ``health_interval_s``; sd_notify READY=1 at start and
  WATCHDOG=1 at half the watchdog interval;
* while the bus is down the core sees every input as stale, so the state
  machine can never ACTIVATE before fresh frames arrive again;
* a frame whose timestamp is not finite (NaN, inf) is dropped and counted
  (``bad_time`` in the health line); one whose finite timestamp lies more
  than a second from the local clock (a hardware clock with another epoch,
  or an absurd stamp) is restamped with the local time on receipt;
* :meth:`Daemon.stop` (from a signal handler or another thread) ends the loop;
  the last frame sent is an INHIBIT command.

The core (:class:`monitor.runtime.core.MonitorCore`) holds the decoder, the
pipeline and the frame encoder; the daemon adds only timing and I/O.
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import can

from monitor.busio.scheduler import CycleScheduler
from monitor.runtime.busio_link import BusLink
from monitor.runtime.metrics import HealthMetrics, HealthReport
from monitor.runtime.sdnotify import SdNotifier

if TYPE_CHECKING:
    from monitor.runtime.core import CycleOutput

log = logging.getLogger("stabmon.daemon")

__all__ = ["Daemon", "CoreProtocol"]

#: frames whose timestamp differs from the local clock by more than this [s]
#: come from a hardware clock with another epoch; they are restamped on receipt
_CLOCK_MISMATCH_S = 1.0
#: longest single blocking receive [s] (bounds the reaction to stop())
_MAX_WAIT_S = 0.05
#: most waiting frames handled before a timer cycle (bounds its delay under a flood)
_MAX_CATCH_UP = 256
#: GIL switch interval while the loop runs [s] (Python's default is 5 ms)
SWITCH_INTERVAL_S = 0.0002
#: what :meth:`Daemon._catch_up` found
_KEY, _HELD, _LIMIT, _EMPTY = "key", "held", "limit", "empty"


class CoreProtocol(Protocol):
    """What the daemon needs from the monitor core."""

    key_ids: frozenset[int]
    latency_s: float  #: the previous cycle's decision latency [s], sent in the diagnostics

    @property
    def receive_ids(self) -> frozenset[int]:
        """The arbitration IDs the core uses."""

    def feed(self, msg: can.Message) -> None: ...

    def cycle(self, t: float, inputs_down: bool = False, diagnostics: bool = True, late_s: float = 0.0) -> CycleOutput: ...

    def diagnostics_frames(self, out: CycleOutput) -> list[can.Message]: ...

    def final_frames(self, t: float) -> list[can.Message]: ...

    def rejected(self) -> dict[str, int]: ...


def _name(x: Any) -> str:
    return getattr(x, "name", str(x))


class Daemon:
    """Runs the monitor on one bus until :meth:`stop`.

    ``core``: decoder + pipeline + encoder; ``link``: the (self-reopening)
    bus; ``period_s``: cycle period [s]; ``fallback_delay_s``: silence after
    a cycle before the timer makes cycles [s]; ``health_interval_s``: period
    of the health line [s]; ``clock``: wall-clock time in the epoch of the
    frames' timestamps (``time.time`` for socketcan and virtual buses).
    ``on_cycle(output, latency_s)`` is called after each cycle (tests,
    benchmarks). ``max_lag_s``: a cycle that starts more than this after it
    became due is answered fail-safe (ABORT when active, else INHIBIT;
    FAULT, internal_error), whatever the pipeline decided: a loop that fell
    behind the bus would otherwise permit an excitation on what the car did
    a while ago. ``switch_interval_s``: the interpreter's GIL switch
    interval while :meth:`run` runs (restored after; None leaves it): how
    long the woken loop may wait for another thread of this process.
    ``receive_filter``: frames of IDs the core does not use
    (``core.receive_ids``) are the link's python-can receive filters (on
    SocketCAN the kernel's); those that still arrive are dropped, counted
    as unknown IDs in the health line."""

    def __init__(
        self,
        core: CoreProtocol,
        link: BusLink,
        *,
        period_s: float = 0.01,
        fallback_delay_s: float | None = None,
        health_interval_s: float = 10.0,
        notifier: SdNotifier | None = None,
        clock: Callable[[], float] = time.time,
        on_cycle: Callable[[Any, float], None] | None = None,
        switch_interval_s: float | None = SWITCH_INTERVAL_S,
        receive_filter: bool = True,
        max_lag_s: float = math.inf,
    ):
        self.core = core
        self.link = link
        self.period_s = float(period_s)
        self.scheduler = CycleScheduler(self.period_s, core.key_ids, fallback_delay_s)
        self.health_interval_s = float(health_interval_s)
        self.notifier = notifier if notifier is not None else SdNotifier()
        self.clock = clock
        self.on_cycle = on_cycle
        self.switch_interval_s = switch_interval_s
        self.max_lag_s = float(max_lag_s)
        self._held: can.Message | None = None  #: a frame read ahead by _catch_up, handled next
        #: IDs handed to the core (None: all); others are counted as unknown and dropped at once
        self.receive_ids: frozenset[int] | None = core.receive_ids if receive_filter else None
        self.dropped_unknown = 0  #: frames of other IDs dropped by the loop
        self.bad_time = 0  #: frames dropped because their timestamp is not finite
        self.metrics = HealthMetrics(period_s=self.period_s)
        self._stop = threading.Event()
        self._running = threading.Event()
        self._last_state: tuple[str, str] | None = None
        self.last_health: HealthReport | None = None
        self._link_errors_seen = 0
        self.exit_code: int | None = None

    # -- control ------------------------------------------------------------
    def stop(self) -> None:
        """Ask the loop to end (safe from signal handlers and other threads)."""
        self._stop.set()

    def wait_running(self, timeout: float = 5.0) -> bool:
        """Block until the loop has started (tests and the demo)."""
        return self._running.wait(timeout)

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # -- the loop -----------------------------------------------------------
    def run(self) -> int:
        """The daemon's main loop; returns the exit code (0 after stop())."""
        clock = self.clock
        link = self.link
        sched = self.scheduler
        metrics = self.metrics
        if hasattr(link, "set_receive_ids"):
            link.set_receive_ids(self.receive_ids)
        if not link.up:
            link.open()
        # everything built so far (decoder plans, region table, pipeline) lives
        # as long as the process: keep it out of the cyclic GC's full passes,
        # which would otherwise stall a cycle now and then (latency p99)
        gc.collect()
        gc.freeze()
        # a woken loop waits for the GIL while another thread of this process
        # (a bridge, a notifier, a test's sender) holds it: at most one switch
        # interval (5 ms by default, longer than the whole cycle budget)
        old_switch = sys.getswitchinterval()
        if self.switch_interval_s:
            sys.setswitchinterval(self.switch_interval_s)
        now = clock()
        sched.start(now)
        metrics.start(now)
        next_health = now + self.health_interval_s
        wd_period = self.notifier.watchdog_period_s
        next_watchdog = now + wd_period if wd_period else math.inf
        self.notifier.ready(f"monitoring {link.settings.interface} {link.settings.channel}")
        self._running.set()
        handle = self._handle
        admit = self._admit
        try:
            while not self._stop.is_set():
                now = clock()
                if sched.timer_due(now):
                    held = self._held
                    if held is None or held.timestamp > sched.next_deadline:
                        # frames already waiting were stamped before the loop got
                        # to them: a key frame among them that came by the deadline
                        # makes its cycle; only a key frame that really did not
                        # come makes the timer cycle
                        caught = _HELD if held is not None else self._catch_up(sched.next_deadline)
                        if caught is _KEY:
                            continue
                        if caught is _EMPTY:
                            # nothing waiting: the bus was silent up to now; a loop
                            # blocked past several deadlines makes one cycle, now
                            now = clock()
                            dropped = sched.skip_to(now)
                            if dropped:
                                metrics.skipped_deadlines(dropped)
                            deadline = sched.pop_deadline()
                            self._cycle(now, deadline, by_timer=not sched.popped_key)
                        else:
                            # frames stamped after the deadline wait: the bus was read
                            # up to the deadline, so this is the deadline's cycle (a
                            # late loop is late, its inputs are not stale)
                            deadline = sched.pop_deadline()
                            self._cycle(deadline, deadline, by_timer=not sched.popped_key)
                        continue
                    # the frame held back came by this deadline: it goes first
                if now >= next_health:
                    self._health(now)
                    next_health = now + self.health_interval_s
                if now >= next_watchdog:
                    self.notifier.watchdog()
                    next_watchdog = now + (wd_period or math.inf)
                msg = self._held
                if msg is not None:
                    self._held = None
                else:
                    msg = link.recv(sched.timeout(now, _MAX_WAIT_S))
                    if msg is None:
                        continue
                    if not admit(msg):
                        continue
                handle(msg)
        finally:
            try:
                self._shutdown()
            finally:
                sys.setswitchinterval(old_switch)
        self.exit_code = 0
        return 0

    def _admit(self, msg: can.Message) -> bool:
        """False for frames not for the core: error frames (counted as bus
        errors), IDs the core does not use (counted as unknown); restamps
        frames whose clock has another epoch."""
        if msg.is_error_frame:
            self.metrics.bus_errors += 1
            return False
        ids = self.receive_ids
        if ids is not None and msg.arbitration_id not in ids:
            self.dropped_unknown += 1
            self.metrics.frames += 1
            return False
        ts = msg.timestamp
        if ts - ts != 0.0:  # NaN or inf: no receive time to trust, never restamped into one
            self.bad_time += 1
            self.metrics.frames += 1
            return False
        now = self.clock()
        if abs(ts - now) > _CLOCK_MISMATCH_S:
            msg.timestamp = now
        return True

    def _handle(self, msg: can.Message) -> bool:
        """Feed one frame; a key frame makes a cycle (True)."""
        self.core.feed(msg)
        self.metrics.frames += 1
        sched = self.scheduler
        if sched.is_key_frame(msg):
            # at most one cycle per period: a key frame less than a period after the last
            # cycle makes no cycle now; its cycle is the scheduler's next deadline
            t_cycle = msg.timestamp
            if sched.key_frame(t_cycle):
                self._cycle(t_cycle, t_cycle, by_timer=False)
                return True
        return False

    def _catch_up(self, deadline: float) -> str:
        """Before a timer cycle: handle the frames already waiting that were
        stamped by ``deadline`` (without blocking). Returns ``_KEY`` when a key
        frame among them made the cycle, ``_HELD`` when the first frame stamped
        after the deadline was held back (handled after the timer cycle),
        ``_LIMIT`` when more than ``_MAX_CATCH_UP`` frames were waiting, and
        ``_EMPTY`` when the queue ran dry."""
        link = self.link
        for _ in range(_MAX_CATCH_UP):
            msg = link.recv(0.0)
            if msg is None:
                return _EMPTY
            if not self._admit(msg):
                continue
            if msg.timestamp > deadline:
                self._held = msg
                return _HELD
            if self._handle(msg):
                return _KEY
        return _LIMIT

    def _cycle(self, t: float, due: float, by_timer: bool) -> None:
        """One decision at time ``t`` [s] for a cycle that became due at ``due``:
        the command frame first, the diagnostics (when due) after it."""
        core = self.core
        link = self.link
        late = self.clock() - due - self.max_lag_s  # > 0: the loop is too far behind the bus to judge the present
        out = core.cycle(t, inputs_down=link.in_outage or not link.up, diagnostics=False,
                         late_s=late if late > 0.0 else 0.0)
        frames = out.frames
        if not link.send(frames[0]):
            self.metrics.send_errors += 1
        latency = self.clock() - due
        self.metrics.cycle(latency, by_timer)
        core.latency_s = latency  # reported in this cycle's diagnostics frames
        diag = core.diagnostics_frames(out) if link.up else ()
        for frame in diag:
            if not link.send(frame):
                self.metrics.send_errors += 1
                break
            frames.append(frame)
        self._log_change(t, out)
        if self.on_cycle is not None:
            self.on_cycle(out, latency)

    def _log_change(self, t: float, out: Any) -> None:
        d = out.decision
        key = (_name(d.state), _name(d.command))
        if key == self._last_state:
            return
        before = self._last_state
        self._last_state = key
        reason = getattr(d.reason, "label", _name(d.reason).lower())
        was = f"{before[0]}/{before[1]}" if before else "start"
        log.info("state %s -> %s, command %s, reason %s", was, key[0], key[1], reason,
                 extra={"fields": {"event": "state_change", "t": round(t, 6), "state": key[0], "command": key[1],
                                   "reason": reason, "previous_state": before[0] if before else None,
                                   "margin": d.margin}})

    def _health(self, now: float) -> None:
        state = self._last_state[0] if self._last_state else ""
        self.metrics.bus_errors += self.link.errors - self._link_errors_seen  # failures of open/recv/send
        self._link_errors_seen = self.link.errors
        rejected = self.core.rejected()
        unknown = self.dropped_unknown + getattr(self.link, "filtered", 0)
        if unknown:
            rejected["unknown_id"] = rejected.get("unknown_id", 0) + unknown
        if self.bad_time:
            rejected["bad_time"] = rejected.get("bad_time", 0) + self.bad_time
        if self.scheduler.key_bursts:  # key frames beyond one per period: decoded, but no cycle of their own
            rejected["key_burst"] = self.scheduler.key_bursts
        rep = self.metrics.report(now, rejected, bus_up=self.link.up and not self.link.in_outage, state=state)
        self.last_health = rep
        log.info(rep.text(), extra={"fields": rep.as_fields()})
        self.notifier.status(f"{state or 'starting'}; {rep.frames_per_s:.0f} frames/s; p99 {rep.cycle_time_p99_s * 1e3:.2f} ms")

    def _shutdown(self) -> None:
        """Send the final INHIBIT, report, close the bus."""
        self.notifier.stopping()
        now = self.clock()
        sent = True
        for frame in self.core.final_frames(now):
            sent = self.link.send(frame) and sent
        if sent:
            log.info("stopped; final command INHIBIT sent", extra={"fields": {"event": "stopped", "final_command": "INHIBIT"}})
        else:
            log.warning("stopped; the final INHIBIT could not be sent (bus down)",
                        extra={"fields": {"event": "stopped", "final_command": None}})
        self._health(now)
        self.link.close()
        self.notifier.close()
        gc.unfreeze()  # an embedding process (tests, the demo) collects as usual again
        self._running.clear()
