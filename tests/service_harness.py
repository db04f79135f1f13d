"""Test harness for the daemon: a CAN bus that lives in virtual time.

:class:`ScriptedBus` replays a list of frames at their timestamps against a
:class:`FakeClock`: ``recv(timeout)`` returns the next frame if it is due
within the timeout (advancing the clock to it), else advances the clock by
the timeout and returns None. Fault windows make ``recv``/``send`` raise
``can.CanOperationError`` (a fault injector: the interface went down).
The daemon, its BusLink and the scheduler all read the same fake clock, so
a daemon run is deterministic and takes no wall-clock time to speak of.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import can
import cantools

from monitor.busio.crc import e2e_p01_crc
from monitor.config.loader import default_config_path


class FakeClock:
    def __init__(self, t0: float):
        self.now = float(t0)

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += max(dt, 0.0)


@dataclass
class BusScript:
    """Frames to deliver and fault windows [(t_from, t_to)] (clock times)."""

    frames: list[can.Message]
    faults: list[tuple[float, float]] = field(default_factory=list)
    refuse_open_during_faults: bool = True
    sent: list[can.Message] = field(default_factory=list)
    opens: int = 0
    index: int = 0

    def in_fault(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.faults)


class ScriptedBus(can.BusABC):
    """A bus over a BusScript and a FakeClock (module doc)."""

    def __init__(self, script: BusScript, clock: FakeClock, **kwargs):
        self.script = script
        self.clock = clock
        script.opens += 1
        if script.refuse_open_during_faults and script.in_fault(clock.now):
            raise can.CanInitializationError("No such device (scripted)")
        super().__init__(channel="scripted")

    def recv(self, timeout=None):
        # overrides BusABC.recv, whose retry loop measures the timeout in wall-clock time
        return self._recv_internal(timeout)[0]

    def _recv_internal(self, timeout):
        s, clock = self.script, self.clock
        if s.in_fault(clock.now):
            raise can.CanOperationError("Network is down [Error Code 100] (scripted)")
        limit = clock.now + (timeout if timeout is not None else math.inf)
        # a fault starting before the next frame interrupts the wait
        fault_start = min((a for a, _ in s.faults if a > clock.now), default=math.inf)
        while s.index < len(s.frames) and s.frames[s.index].timestamp < clock.now - 1e-12 and s.in_fault(s.frames[s.index].timestamp):
            s.index += 1  # frames sent while the link was down are lost
        if s.index < len(s.frames):
            t = s.frames[s.index].timestamp
            if t != t:  # a NaN-stamped frame (hostile input) is delivered as soon as it is next
                msg = s.frames[s.index]
                s.index += 1
                return msg, False
            if t <= limit and t < fault_start:
                clock.now = max(clock.now, t)
                msg = s.frames[s.index]
                s.index += 1
                return msg, False
        if fault_start <= limit:
            clock.now = fault_start
            raise can.CanOperationError("Network is down [Error Code 100] (scripted)")
        clock.now = limit
        return None, False

    def send(self, msg, timeout=None):
        if self.script.in_fault(self.clock.now):
            raise can.CanOperationError("Network is down [Error Code 100] (scripted)")
        msg = can.Message(
            timestamp=self.clock.now, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
            data=bytes(msg.data), check=False,
        )
        self.script.sent.append(msg)


class CommandDecoder:
    """Independent reading of MonitorCommand frames: cantools against the
    default DBC plus the E2E Profile 1 CRC and counter check."""

    def __init__(self):
        from monitor.config.loader import load_config

        cfg = load_config(default_config_path(), check_database=False)
        self.db = cantools.database.load_file(cfg.database.path)
        self.msg = self.db.get_message_by_name("MonitorCommand")
        self.data_id = int(self.msg.dbc.attributes["E2EDataID"].value)

    def is_command(self, m: can.Message) -> bool:
        return m.arbitration_id == self.msg.frame_id

    def decode(self, m: can.Message) -> dict:
        data = bytes(m.data)
        assert data[0] == e2e_p01_crc(self.data_id, data, 0), "bad CRC in a command frame"
        v = self.msg.decode(data, decode_choices=True)
        return {k: str(x) if not isinstance(x, (int, float)) else x for k, x in v.items()}

    def commands(self, frames) -> list[tuple[float, dict]]:
        return [(m.timestamp, self.decode(m)) for m in frames if self.is_command(m)]

    @staticmethod
    def counters_continuous(decoded: list[tuple[float, dict]]) -> bool:
        c = [int(d["MonitorCommand_Counter"]) for _, d in decoded]
        return all((b - a) % 15 == 1 for a, b in zip(c, c[1:]))


def run_cli_with_fake_daemon(monkeypatch, argv: list[str]) -> tuple[int, dict]:
    """``stabmon ARGV`` in this process with the daemon replaced: (exit code,
    the Daemon's keyword arguments plus ``link_scale``, the BusLink's time
    scale). The command sets up the process's logging; pytest's is given back."""
    import logging

    from monitor import cli
    from monitor.runtime import daemon as daemon_module

    made: dict = {}

    class FakeDaemon:
        def __init__(self, core, link, **kwargs):
            made.update(kwargs, link_scale=link.time_scale)

        def run(self):
            return 0

        def stop(self):
            pass

    monkeypatch.setattr(daemon_module, "Daemon", FakeDaemon)
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        return cli.main(argv), made
    finally:
        for h in list(root.handlers):
            root.removeHandler(h)
        for h in handlers:
            root.addHandler(h)
        root.setLevel(level)
