"""Bus-side helpers for the vcan tests: can-utils processes, candump -L logs, link counters.

Every process here is started by this module and ended through its own PID
(:class:`Process`), never by name.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

CAN_UTILS = ("candump", "cansend", "cangen", "canplayer")


def missing_tools(names: Sequence[str] = CAN_UTILS) -> list[str]:
    """Names of the given programs not found on PATH."""
    return [name for name in names if shutil.which(name) is None]


def set_fifo(pid: int, priority: int) -> str | None:
    """Schedule ``pid`` SCHED_FIFO at ``priority``; None when done, else why not (no root, no RT)."""
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} not set: {exc}"
    return None


class Process:
    """A child process with its output in a file; stopped by signal to its own PID.

    Use as a context manager: leaving it stops the process (``stop_signal``,
    then SIGKILL after ``grace_s``) if it still runs.
    """

    def __init__(
        self,
        argv: Sequence[str],
        output: Path,
        *,
        stdout_only: Path | None = None,
        stop_signal: int = signal.SIGINT,
        grace_s: float = 10.0,
        cwd: Path | None = None,
        env: dict[str, str] | None = None,
        rt_priority: int | None = None,
    ) -> None:
        self.argv = list(argv)
        self.output = output
        self.stdout_path = stdout_only
        self.stop_signal = stop_signal
        self.grace_s = grace_s
        self._out = open(output, "wb")
        self._stdout = open(stdout_only, "wb") if stdout_only else None
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=self._stdout or self._out,
            stderr=self._out,
            cwd=cwd,
            env=env,
        )
        #: why ``rt_priority`` could not be set (None: set, or not asked for)
        self.rt_error: str | None = None
        if rt_priority is not None:
            self.rt_error = set_fifo(self.proc.pid, rt_priority)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def running(self) -> bool:
        return self.proc.poll() is None

    def signal(self, signum: int) -> None:
        if self.running():
            self.proc.send_signal(signum)

    def wait(self, timeout_s: float) -> int | None:
        """Exit code, or None if still running after ``timeout_s``."""
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, signum: int | None = None, timeout_s: float | None = None) -> int:
        """Send ``signum`` (default ``stop_signal``) and wait; SIGKILL if it does not exit. Exit code."""
        if self.running():
            self.signal(self.stop_signal if signum is None else signum)
            if self.wait(self.grace_s if timeout_s is None else timeout_s) is None:
                self.proc.kill()
                self.proc.wait()
        self._close()
        return self.proc.returncode

    def _close(self) -> None:
        for handle in (self._out, self._stdout):
            if handle is not None and not handle.closed:
                handle.close()

    def text(self) -> str:
        """What the process wrote to ``output`` so far."""
        if not self._out.closed:
            self._out.flush()
        return self.output.read_text(errors="replace")

    def __enter__(self) -> Process:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


# --- candump -L log format --------------------------------------------------

_LOG_LINE = re.compile(r"^\((?P<t>\d+\.\d+)\)\s+(?P<channel>\S+)\s+(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<rest>\S*)")


@dataclass(frozen=True)
class Frame:
    """One classic CAN frame of a candump -L log."""

    t: float  #: timestamp, s (epoch of the recording host)
    channel: str
    can_id: int
    data: bytes
    extended: bool
    remote: bool = False


def parse_candump_log(text: str) -> list[Frame]:
    """Frames of a ``candump -L`` / ``-l`` log (CAN FD ``##`` lines are read as their payload)."""
    frames = []
    for line in text.splitlines():
        match = _LOG_LINE.match(line.strip())
        if not match:
            continue
        rest = match["rest"]
        remote = rest.upper().startswith("R")
        if rest.startswith("#"):  # CAN FD: ##<flags><data>
            rest = rest[2:]
        payload = b"" if remote else bytes.fromhex(rest)
        frames.append(
            Frame(
                t=float(match["t"]),
                channel=match["channel"],
                can_id=int(match["id"], 16),
                data=payload,
                extended=len(match["id"]) == 8,
                remote=remote,
            )
        )
    return frames


def format_candump_line(frame: Frame, channel: str | None = None) -> str:
    """One ``candump -L`` line (what canplayer and ``cantools decode`` read)."""
    ident = f"{frame.can_id:08X}" if frame.extended else f"{frame.can_id:03X}"
    payload = "R" if frame.remote else frame.data.hex().upper()
    return f"({frame.t:.6f}) {channel or frame.channel} {ident}#{payload}"


#: ID of the frames :meth:`Recorder.wait_ready` sends to see that candump records
PROBE_ID = 0x7FE


class Recorder(Process):
    """``candump -L -d -D CHANNEL[,filters]`` writing to ``path``; stopped with SIGINT (candump exits 0).

    ``only_ids``: record just these 11-bit IDs (plus the readiness probe);
    ``exclude_id``: record everything but this ID. Kernel-side filters, so a
    flood of other IDs cannot overflow the recorder's socket. ``-D`` keeps
    candump running when the link goes down; ``-d`` reports socket drops
    (:meth:`dropped`). ``time_scale`` (:class:`monitor.timescale.TimeScale`):
    :meth:`frames` gives the kernel's receive stamps as logical time.
    """

    def __init__(
        self,
        path: Path,
        channel: str = "vcan0",
        only_ids: Sequence[int] | None = None,
        exclude_id: int | None = None,
        time_scale=None,
    ) -> None:
        self.path = path
        self.time_scale = time_scale if time_scale is not None and not time_scale.real_time else None
        spec = channel
        if only_ids is not None:
            spec += "".join(f",{i:03X}:7FF" for i in (*only_ids, PROBE_ID))
        elif exclude_id is not None:
            spec += f",{exclude_id:03X}~7FF"
        super().__init__(
            ["candump", "-L", "-d", "-D", "-r", str(4 << 20), spec],
            path.with_suffix(path.suffix + ".stderr"),
            stdout_only=path,
            stop_signal=signal.SIGINT,
        )
        self.channel = channel
        self._offset = 0
        self._drops = 0
        self._all: list[Frame] = []
        self._data: list[Frame] = []

    def raw(self) -> str:
        if self._stdout is not None and not self._stdout.closed:
            self._stdout.flush()
        return self.path.read_text(errors="replace")

    def frames(self, include_probes: bool = False) -> list[Frame]:
        """Every frame recorded so far, in order (parsed incrementally: cheap to poll)."""
        if self._stdout is not None and not self._stdout.closed:
            self._stdout.flush()
        with open(self.path, "rb") as handle:
            handle.seek(self._offset)
            chunk = handle.read()
        end = chunk.rfind(b"\n") + 1  # complete lines only
        if end:
            self._offset += end
            text = chunk[:end].decode(errors="replace")
            self._drops = max([self._drops, *(int(m) for m in re.findall(r"total drops (\d+)", text))])
            new = parse_candump_log(text)
            if self.time_scale is not None:
                new = [dataclasses.replace(f, t=self.time_scale.stamp(f.t)) for f in new]
            self._all.extend(new)
            self._data.extend(f for f in new if f.can_id != PROBE_ID)
        return list(self._all) if include_probes else list(self._data)

    def dropped(self) -> int:
        """Frames the kernel dropped on candump's socket (its DROPCOUNT lines; 0 = complete recording)."""
        self.frames()
        return self._drops

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Send probe frames with ``cansend`` until the recording shows one (candump has no ready signal)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.running():
                raise RuntimeError(f"candump exited with {self.proc.returncode}: {self.text()}")
            cansend(self.channel, PROBE_ID, b"\x00")
            time.sleep(0.2)
            if any(f.can_id == PROBE_ID for f in self.frames(include_probes=True)):
                return
        raise TimeoutError(f"candump on {self.channel} recorded no probe frame in {timeout_s} s")


def cansend(channel: str, can_id: int, data: bytes) -> None:
    """Send one classic frame with can-utils ``cansend``."""
    ident = f"{can_id:08X}" if can_id > 0x7FF else f"{can_id:03X}"
    subprocess.run(["cansend", channel, f"{ident}#{data.hex().upper()}"], check=True, timeout=30)


# --- link state and counters --------------------------------------------------


def link_counters(channel: str = "vcan0") -> dict[str, int]:
    """The kernel's interface statistics (tx_packets, rx_packets, rx_dropped, ...)."""
    base = Path(f"/sys/class/net/{channel}/statistics")
    return {p.name: int(p.read_text()) for p in base.iterdir()}


def set_link(channel: str, up: bool) -> None:
    """``ip link set CHANNEL up|down`` (needs CAP_NET_ADMIN)."""
    subprocess.run(["ip", "link", "set", channel, "up" if up else "down"], check=True, capture_output=True, timeout=30)
