"""Flood measurement: ``cangen -g 0`` offered load against what a python-can reader receives.

``cangen CH -g 0 -I ID -L 8 -D i -i`` sends frames of one fixed ID as fast as
it can; with ``-D i`` the 8-byte payload is a little-endian frame counter, so
the reader knows exactly how many flood frames were sent between the first
and the last one it received (``span``) and how many of those it lost. The
kernel's interface counter ``tx_packets`` gives what was offered on the link.
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can

from tests.vcan.canutils import Process, link_counters

#: default flood ID: 11-bit, far from the default DBC's sensor IDs; tests pick one unused by the DBC
DEFAULT_FLOOD_ID = 0x7A5


class Flood(Process):
    """``cangen`` flooding ``channel`` with ``can_id`` frames, ``gap_ms`` apart (0 = as fast as possible)."""

    def __init__(self, output: Path, channel: str = "vcan0", can_id: int = DEFAULT_FLOOD_ID, gap_ms: float = 0) -> None:
        self.can_id = can_id
        argv = ["cangen", channel, "-g", f"{gap_ms:g}", "-I", f"{can_id:03X}", "-L", "8", "-D", "i", "-i"]
        super().__init__(argv, output, stop_signal=signal.SIGTERM)


@dataclass
class BusReader:
    """A python-can socketcan reader thread counting flood frames and keeping all other frames.

    ``others`` holds ``(t, can_id, data)`` of every non-flood frame (t = the
    kernel's receive timestamp, s). Flood frames are checked for order with
    their payload counter.
    """

    channel: str = "vcan0"
    flood_id: int = DEFAULT_FLOOD_ID
    received: int = 0
    first_counter: int | None = None
    last_counter: int | None = None
    out_of_order: int = 0
    others: list[tuple[float, int, bytes]] = field(default_factory=list)
    last_rx: float = 0.0

    def __post_init__(self) -> None:
        self._stop = threading.Event()
        self._bus = can.Bus(interface="socketcan", channel=self.channel, receive_own_messages=False)
        self._thread = threading.Thread(target=self._loop, name="vcan-bus-reader", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        recv = self._bus.recv
        flood_id = self.flood_id
        while not self._stop.is_set():
            msg = recv(0.2)
            if msg is None:
                continue
            self.last_rx = time.monotonic()
            if msg.arbitration_id == flood_id and not msg.is_extended_id and msg.dlc == 8:
                value = int.from_bytes(msg.data, "little")
                if self.last_counter is not None and value <= self.last_counter:
                    self.out_of_order += 1
                if self.first_counter is None:
                    self.first_counter = value
                self.last_counter = value
                self.received += 1
            else:
                self.others.append((msg.timestamp, msg.arbitration_id, bytes(msg.data)))

    @property
    def span(self) -> int:
        """Flood frames sent from the first to the last one received (inclusive)."""
        if self.first_counter is None or self.last_counter is None:
            return 0
        return self.last_counter - self.first_counter + 1

    def drain(self, quiet_s: float = 1.0, timeout_s: float = 60.0) -> None:
        """Wait until nothing was received for ``quiet_s`` (the socket queue is empty)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and time.monotonic() - self.last_rx < quiet_s:
            time.sleep(0.1)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self._bus.shutdown()

    def __enter__(self) -> BusReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class FloodMeasurement:
    """One flood window's figures."""

    duration_s: float  #: cangen's running time, s
    offered: int  #: frames transmitted on the link in the window (kernel tx_packets delta)
    span: int  #: flood frames between the first and last the reader received (payload counter)
    received: int  #: flood frames the python-can reader received
    out_of_order: int  #: flood frames whose counter did not increase (0 on a correct stack)
    other_frames: int  #: non-flood frames the reader received in the window

    @property
    def offered_per_s(self) -> float:
        return self.offered / self.duration_s

    @property
    def received_per_s(self) -> float:
        return self.received / self.duration_s

    @property
    def lost(self) -> int:
        """Flood frames sent within the span that the reader did not get (socket queue overflow)."""
        return self.span - self.received

    def properties(self, prefix: str = "flood_") -> list[tuple[str, float]]:
        """``record_property`` pairs for the report."""
        return [
            (prefix + "duration_s", round(self.duration_s, 2)),
            (prefix + "offered_per_s", round(self.offered_per_s)),
            (prefix + "received_per_s", round(self.received_per_s)),
            (prefix + "lost_fraction", round(self.lost / self.span, 3) if self.span else None),
        ]


def measure_flood(
    workdir: Path, duration_s: float = 5.0, channel: str = "vcan0", can_id: int = DEFAULT_FLOOD_ID,
    reader: BusReader | None = None,
) -> FloodMeasurement:
    """Run ``cangen -g 0`` for ``duration_s`` while a python-can reader counts; return the figures.

    Uses ``reader`` if given (it keeps running), else opens its own.
    """
    own = reader is None
    reader = reader or BusReader(channel=channel, flood_id=can_id)
    try:
        received0, others0 = reader.received, len(reader.others)
        before = link_counters(channel)
        with Flood(workdir / "cangen.out", channel=channel, can_id=can_id) as flood:
            time.sleep(duration_s)
            if not flood.running():
                raise RuntimeError(f"cangen exited early ({flood.proc.returncode}): {flood.text()}")
            code = flood.stop()
            duration = time.monotonic() - flood.started
        after = link_counters(channel)
        if code not in (0, -signal.SIGTERM, 128 + signal.SIGTERM):
            raise RuntimeError(f"cangen ended with exit code {code}: {flood.text()}")
        reader.drain()
        return FloodMeasurement(
            duration_s=duration,
            offered=after["tx_packets"] - before["tx_packets"],
            span=reader.span,
            received=reader.received - received0,
            out_of_order=reader.out_of_order,
            other_frames=len(reader.others) - others0,
        )
    finally:
        if own:
            reader.close()
