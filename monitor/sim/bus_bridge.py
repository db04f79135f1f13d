"""A CAN participant in another process, bridged onto an in-process bus.

python-can's ``virtual`` bus lives inside one Python process, so whatever
else talks on it (the demo's simulated car, a benchmark's traffic) would
run as a thread of the daemon's process and share its GIL: a CPU-bound car
step (numba plant, pure-Python frame encoding) holds the GIL for up to the
switch interval (5 ms) while the daemon's cycle waits, and the car's own
frames go out late enough to trip the 30 ms signal supervision.

Here the participant runs in a process of its own and sees a
:class:`PipeBus` (a ``can.BusABC`` over two ``multiprocessing`` pipes);
in the daemon's process a :class:`BusBridge` moves the frames between the
pipes and the real (virtual) bus with two light threads that spend their
time blocked in ``recv`` (GIL released). Only the frame fields cross the
pipe, as tuples, in batches (one pipe message per burst).

The bridge also forwards ``logging`` records of the participant (a tuple
``("log", level, text, fields)``), so its log lines appear in the daemon's
log.

Receive filters at the source: ``deliver_ids`` (None: all) are the IDs the
bus's receivers want from the participant (the daemon's: ``core.receive_ids``);
the bridge tells the participant (``("wanted", ids)``), which does not send
the other frames across the pipe and reports how many it dropped
(``("dropped", n)``, :attr:`BusBridge.dropped_at_source`). This is what a
kernel's receive filters do on socketcan: a flood of foreign IDs costs the
daemon's process nothing. Frames that cross go onto the bus with python-can's
``send`` (its virtual bus stamps them on arrival, or keeps the participant's
send time with ``preserve_timestamps``).
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection as mpc
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, cast

import can

log = logging.getLogger("stabmon.bridge")

__all__ = ["PipeBus", "BusBridge", "ParticipantProcess", "message_fields", "message_from_fields"]

#: how often the participant reads the bridge's "wanted" updates, and the
#: bridge looks for a change of the receivers' filters [s]
_WANTED_CHECK_S = 0.05
#: how often the participant reports the frames it dropped [s]
_DROP_REPORT_S = 0.1

#: (timestamp [s], arbitration_id, is_extended_id, is_remote_frame, is_fd, bitrate_switch, data)
Fields = tuple


def message_fields(msg: can.Message) -> Fields:
    """The fields of ``msg`` that cross the pipe."""
    return (msg.timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_fd,
            msg.bitrate_switch, bytes(msg.data))


def message_from_fields(f: Fields, channel: Any = None) -> can.Message:
    """Rebuild a frame from :func:`message_fields` (``check`` skipped: the
    fields come from a valid message)."""
    return can.Message(timestamp=f[0], arbitration_id=f[1], is_extended_id=f[2], is_remote_frame=f[3], is_fd=f[4],
                       bitrate_switch=f[5], data=f[6], dlc=len(f[6]) if not f[3] else 0, channel=channel)


class PipeBus(can.BusABC):
    """The participant's side: a bus whose ``send`` writes to ``tx`` and
    whose ``recv`` reads from ``rx`` (pipes of a :class:`BusBridge`).
    :meth:`send_batch` sends several frames as one pipe message."""

    def __init__(self, tx: mpc.Connection, rx: mpc.Connection, channel: str = "bridge", *, stamp_sends: bool = False,
                 **kwargs):
        self._tx = tx
        self._rx = rx
        self._stamp = stamp_sends
        self._pending: list[can.Message] = []
        self.wanted: frozenset[int] | None = None  #: IDs some receiver wants (None: all), from the bridge
        self.dropped = 0  #: frames not sent because no receiver wanted them
        self._unreported = 0
        self._next_check = 0.0
        self._next_report = 0.0
        self.channel_info = f"pipe bridge {channel}"
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_batch((msg,))

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """Send ``msgs`` as one pipe message, less those no receiver wants."""
        if not msgs:
            return
        t = time.time()
        if t >= self._next_check:
            self._read_control(t)
        wanted = self.wanted
        try:
            if wanted is None:
                self._tx.send([self._fields(m, t) for m in msgs])
            else:
                batch = [self._fields(m, t) for m in msgs if m.arbitration_id in wanted]
                n = len(msgs) - len(batch)
                if n:
                    self.dropped += n
                    self._unreported += n
                if batch:
                    self._tx.send(batch)
            if self._unreported and t >= self._next_report:
                self._tx.send(("dropped", self._unreported))
                self._unreported = 0
                self._next_report = t + _DROP_REPORT_S
        except (OSError, EOFError) as exc:
            raise can.CanOperationError(f"bridge closed: {exc}") from exc

    def _read_control(self, now: float) -> None:
        """Take what the bridge sent so far without blocking: "wanted"
        updates are applied, frames kept for :meth:`recv`."""
        self._next_check = now + _WANTED_CHECK_S
        try:
            while self._rx.poll(0):
                self._take(self._rx.recv())
        except (OSError, EOFError):
            pass  # a closed bridge: the next send or recv says so

    def _take(self, item) -> None:
        if isinstance(item, tuple):  # ("wanted", frozenset | None)
            if len(item) == 2 and item[0] == "wanted":
                self.wanted = item[1]
            return
        frames = [message_from_fields(f, self.channel_info) for f in item]
        frames.reverse()
        self._pending[:0] = frames  # older frames (the end of the list) go first

    def _fields(self, msg: can.Message, t: float) -> Fields:
        f = message_fields(msg)
        return (t,) + f[1:] if self._stamp else f

    def send_log(self, level: int, text: str, fields: dict | None = None) -> None:
        """A log line for the bridge's process to emit."""
        try:
            self._tx.send(("log", level, text, fields or {}))
        except (OSError, EOFError):
            pass

    def _recv_internal(self, timeout: float | None):
        if not self._pending:
            try:
                if not self._rx.poll(timeout):
                    return None, False
                self._take(self._rx.recv())
            except (OSError, EOFError) as exc:
                raise can.CanOperationError(f"bridge closed: {exc}") from exc
            if not self._pending:  # a control message: BusABC.recv waits on for the rest of the timeout
                return None, False
        return self._pending.pop(), False

    def shutdown(self) -> None:
        if self._unreported:
            try:
                self._tx.send(("dropped", self._unreported))
                self._unreported = 0
            except (OSError, EOFError):
                pass
        for c in (self._tx, self._rx):
            try:
                c.close()
            except OSError:
                pass
        super().shutdown()


class BusBridge:
    """The daemon process's side: frames from the participant's pipe go onto
    ``bus`` (python-can stamps them there, as a real arrival), frames on
    ``bus`` whose ID is in ``forward_ids`` (all when None) go to the
    participant, which sends only frames of ``deliver_ids`` (all when None;
    module doc). Call :meth:`start`; :meth:`stop` ends both threads."""

    def __init__(self, bus: can.BusABC, from_participant: mpc.Connection, to_participant: mpc.Connection,
                 forward_ids: Iterable[int] | None = None, name: str = "bridge", logger: str = "stabmon.bridge",
                 deliver_ids: Iterable[int] | None = None):
        self.bus = bus
        self.log = logging.getLogger(logger)
        self._rx = from_participant
        self._tx = to_participant
        self.forward_ids = None if forward_ids is None else frozenset(forward_ids)
        self.deliver_ids = None if deliver_ids is None else frozenset(deliver_ids)
        self.name = name
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.frames_in = 0  #: frames put on the bus
        self.frames_out = 0  #: frames handed to the participant
        self.closed = threading.Event()  #: set when the participant's pipe ended
        self.records: dict[str, int] = {}  #: the participant's log records by their "event" field
        self.last_error: str | None = None  #: the last ERROR-level record's text
        self.last_fields: dict[str, dict] = {}  #: the fields of the participant's last record per "event"
        self._tx_lock = threading.Lock()  #: both threads write to the participant's pipe
        self.dropped_at_source = 0  #: frames the participant did not send (not in deliver_ids)

    def start(self) -> None:
        if self.deliver_ids is not None:
            try:
                self._tx.send(("wanted", self.deliver_ids))
            except (OSError, EOFError):
                pass
        for target, what in ((self._inbound, "in"), (self._outbound, "out")):
            th = threading.Thread(target=target, name=f"{self.name}-{what}", daemon=True)
            th.start()
            self._threads.append(th)

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout)

    def _inbound(self) -> None:
        rx, send, make = self._rx, self.bus.send, message_from_fields
        try:
            while not self._stop.is_set():
                if not rx.poll(_WANTED_CHECK_S):
                    continue
                item = rx.recv()
                if isinstance(item, tuple) and item and item[0] == "dropped":
                    self.dropped_at_source += int(item[1])
                    continue
                if isinstance(item, tuple):  # ("log", level, text, fields)
                    _, level, text, fields = item
                    ev = fields.get("event", "")
                    self.records[ev] = self.records.get(ev, 0) + 1
                    self.last_fields[ev] = fields
                    if level >= logging.ERROR:
                        self.last_error = text
                    self.log.log(level, text, extra={"fields": fields})
                    continue
                for f in item:
                    send(make(f))
                self.frames_in += len(item)
        except (EOFError, OSError):
            pass
        except can.CanError as exc:
            log.warning("bridge %s: cannot put frames on the bus: %s", self.name, exc)
        finally:
            self.closed.set()

    def _outbound(self) -> None:
        recv, tx, ids = self.bus.recv, self._tx, self.forward_ids
        try:
            while not self._stop.is_set() and not self.closed.is_set():
                msg = recv(0.05)
                if msg is None or (ids is not None and msg.arbitration_id not in ids):
                    continue
                with self._tx_lock:
                    tx.send([message_fields(msg)])
                self.frames_out += 1
        except (EOFError, OSError, can.CanError):
            pass


class ParticipantProcess:
    """Runs ``target(bus, stop_event, *args)`` in a process of its own with a
    :class:`PipeBus`, bridged onto the in-process bus ``channel`` of
    interface ``interface`` (default python-can ``virtual``).

    ``start_method``: "fork" where the OS has it (the child starts at once
    with everything already imported; start it before other threads of this
    process hold locks, e.g. before the daemon's loop), else "spawn" (the
    child imports the package again: seconds on a loaded host); ``target``
    must be a module-level function either way. ``sender_stamps``: frames
    keep the wall-clock time the participant sent them at (as a kernel
    stamps a frame on arrival, however late the receiving process reads
    it), instead of the time the bridge thread of this process put them on
    the bus, which a stall of this process (the daemon's) would delay and
    turn into a false gap between frames (python-can's
    ``preserve_timestamps``); virtual bus only. ``deliver_ids``: the IDs
    the bus's receivers want from the participant (BusBridge)."""

    def __init__(self, target: Callable[..., Any], args: tuple = (), *, channel: str, interface: str = "virtual",
                 forward_ids: Iterable[int] | None = None, name: str = "participant", logger: str = "stabmon.bridge",
                 start_method: str | None = None, sender_stamps: bool = False,
                 deliver_ids: Iterable[int] | None = None):
        self.target = target
        self.logger = logger
        self.args = args
        self.channel = channel
        self.interface = interface
        self.forward_ids = forward_ids
        self.deliver_ids = deliver_ids
        self.sender_stamps = sender_stamps
        self.name = name
        if start_method is None:
            start_method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        # every start method's context has the Process and Pipe of the default one
        self._ctx = cast(multiprocessing.context.DefaultContext, multiprocessing.get_context(start_method))
        self.stop_event = self._ctx.Event()
        self.process: multiprocessing.process.BaseProcess | None = None
        self.bridge: BusBridge | None = None
        self._bus: can.BusABC | None = None

    def start(self) -> None:
        up_rx, up_tx = self._ctx.Pipe(duplex=False)  # participant -> bridge
        down_rx, down_tx = self._ctx.Pipe(duplex=False)  # bridge -> participant
        options: dict[str, Any] = {"preserve_timestamps": True} if self.sender_stamps and self.interface == "virtual" else {}
        self._bus = can.Bus(interface=self.interface, channel=self.channel, **options)
        self.process = self._ctx.Process(target=_participant_main, name=self.name, daemon=True,
                                         args=(self.target, up_tx, down_rx, self.stop_event, self.args,
                                               self.sender_stamps))
        self.process.start()
        up_tx.close()  # the child holds its ends; EOF reaches us when it exits
        down_rx.close()
        self.bridge = BusBridge(self._bus, up_rx, down_tx, self.forward_ids, name=self.name, logger=self.logger,
                                deliver_ids=self.deliver_ids)
        self.bridge.start()

    def stop(self, timeout: float = 3.0) -> int | None:
        """Ask the participant to end, wait for it (terminate after
        ``timeout`` [s]), stop the bridge; returns the exit code."""
        self.stop_event.set()
        code = None
        if self.process is not None:
            self.process.join(timeout)
            if self.process.is_alive():
                self.process.terminate()
                self.process.join(1.0)
            code = self.process.exitcode
        if self.bridge is not None:
            self.bridge.stop()
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None
        return code

    def join(self, timeout: float | None = None) -> None:
        if self.process is not None:
            self.process.join(timeout)


def _participant_main(target, tx, rx, stop_event, args, stamp_sends: bool = False) -> None:
    import signal

    # Ctrl-C goes to the whole process group: the daemon's process decides
    # when the participant ends (stop_event), not the terminal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    bus = PipeBus(tx, rx, stamp_sends=stamp_sends)
    try:
        target(bus, stop_event, *args)
    finally:
        bus.shutdown()
