"""Helpers for the daemon tests on vcan0: the stabmon CLI, its JSON log, the DBC, the replay logs.

The daemon is started as a separate process, exactly as a user runs it::

    python -m monitor run --interface socketcan --channel vcan0 --log-format json

and stopped with SIGTERM to its own PID. Its command frames are decoded with
the project's database (dbc/), found by the choices of its command signal
(INHIBIT/ACTIVATE/ABORT), not by hard-coded bit positions.
"""

from __future__ import annotations

import functools
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, TypeVar

import cantools

from monitor.timescale import ENV as TIME_SCALE_ENV
from tests.vcan.canutils import Frame, Process, format_candump_line

REPO = Path(__file__).resolve().parents[2]
DBC_DIR = REPO / "dbc"
REPLAY_DIR = REPO / "replay"
COMMANDS = ("INHIBIT", "ACTIVATE", "ABORT")
#: seconds the daemon may take to start under emulation before its first command frame
#: (about 3 min under TCG: the region lookup computes its signed distances at start)
START_TIMEOUT_S = 600.0
#: the daemon's SCHED_FIFO priority in the tests, that of config/systemd/stabmon.service
RT_PRIORITY = 50
#: SCHED_FIFO priority of canplayer, which stands for the car's ECUs: above the daemon's, so
#: that the daemons' cycles on the guest's few CPUs do not delay the frames the car sends
PLAYER_PRIORITY = RT_PRIORITY + 10


def stabmon_argv(*args: str) -> list[str]:
    """``stabmon ARGS`` through this interpreter (the venv's, seen through 9p in the guest)."""
    return [sys.executable, "-m", "monitor", *args]


@functools.cache
def command_help(command: str) -> tuple[int, str]:
    """Exit code and output of ``stabmon COMMAND --help``."""
    proc = subprocess.run(stabmon_argv(command, "--help"), capture_output=True, text=True, timeout=300, cwd=REPO)
    return proc.returncode, proc.stdout + proc.stderr


def command_missing(command: str, options: Sequence[str] = ()) -> str | None:
    """None when ``stabmon COMMAND`` exists and its --help names every option, else the reason."""
    code, text = command_help(command)
    if code != 0:
        last = text.strip().splitlines()[-1] if text.strip() else "no output"
        return f"`stabmon {command}` is not implemented yet (`stabmon {command} --help` exits {code}: {last})"
    absent = [opt for opt in options if opt not in text]
    if absent:
        return f"`stabmon {command} --help` does not offer {', '.join(absent)}"
    return None


# --- the database's monitor output --------------------------------------------


@dataclass(frozen=True)
class CommandFrame:
    """One decoded MonitorCommand frame."""

    t: float  #: bus timestamp, s
    command: str
    state: str
    reason: str
    counter: int | None


@dataclass(frozen=True)
class MonitorDatabase:
    """The project's DBC and the names the tests need from it."""

    path: Path
    db: cantools.database.Database
    command_message: cantools.database.Message
    command_signal: str
    state_signal: str | None
    reason_signal: str | None
    counter_signal: str | None
    monitor_ids: frozenset[int]  #: every message the monitor sends (never replayed onto the bus)

    def decode_command(self, t: float, data: bytes) -> CommandFrame:
        values = self.command_message.decode(data, decode_choices=True, scaling=True)
        return CommandFrame(
            t=t,
            command=str(values[self.command_signal]),
            state=str(values.get(self.state_signal, "")),
            reason=str(values.get(self.reason_signal, "")),
            counter=int(values[self.counter_signal]) if self.counter_signal else None,
        )

    def commands(self, frames: Sequence[Frame]) -> list[CommandFrame]:
        cid = self.command_message.frame_id
        return [self.decode_command(f.t, f.data) for f in frames if f.can_id == cid and not f.remote]

    def message_named(self, pattern: str) -> cantools.database.Message | None:
        for msg in self.db.messages:
            if re.search(pattern, msg.name, re.IGNORECASE):
                return msg
        return None

    def free_id(self, preferred: int = 0x7A5) -> int:
        """An 11-bit ID no message of the database uses (for unrelated flood traffic)."""
        used = {m.frame_id for m in self.db.messages}
        for candidate in [preferred, *range(0x7FD, 0x600, -1)]:
            if candidate not in used:
                return candidate
        raise LookupError("no free 11-bit ID")


class CommandWatch:
    """The command frames of a :class:`~tests.vcan.canutils.Recorder`, decoded incrementally (cheap to poll)."""

    def __init__(self, recorder, mdb: MonitorDatabase) -> None:
        self.recorder = recorder
        self.mdb = mdb
        self._seen = 0
        self._commands: list[CommandFrame] = []

    def commands(self) -> list[CommandFrame]:
        frames = self.recorder.frames()
        self._commands.extend(self.mdb.commands(frames[self._seen :]))
        self._seen = len(frames)
        return self._commands


def _choice_names(signal_) -> set[str]:
    return {str(v).upper() for v in (signal_.choices or {}).values()}


@functools.cache
def monitor_database() -> MonitorDatabase | str:
    """The DBC with the monitor's command message, or why it is not there yet."""
    candidates = sorted(DBC_DIR.glob("*.dbc")) if DBC_DIR.is_dir() else []
    if not candidates:
        return f"no DBC in {DBC_DIR}"
    for path in candidates:
        db = cantools.database.load_file(str(path))
        for msg in db.messages:
            signals = {s.name: s for s in msg.signals}
            command = [n for n, s in signals.items() if set(COMMANDS) <= _choice_names(s)]
            if not command:
                continue
            state = [n for n, s in signals.items() if {"ARMED", "ACTIVE"} <= _choice_names(s)]
            reason = [n for n, s in signals.items() if "NONE" in _choice_names(s) and n not in command + state]
            counter = [n for n in signals if n.lower().endswith("counter")]
            senders = set(msg.senders or [])
            monitor_ids = frozenset(m.frame_id for m in db.messages if senders and set(m.senders or []) == senders)
            return MonitorDatabase(
                path=path,
                db=db,
                command_message=msg,
                command_signal=command[0],
                state_signal=state[0] if state else None,
                reason_signal=reason[0] if reason else None,
                counter_signal=counter[0] if counter else None,
                monitor_ids=monitor_ids | {msg.frame_id},
            )
    return f"no message with an INHIBIT/ACTIVATE/ABORT command signal in {', '.join(p.name for p in candidates)}"


def cantools_decode(recording: Path, dbc: Path) -> list[tuple[str, dict[str, str]]]:
    """``cantools decode --single-line DBC < recording``: (message name, {signal: value text}) per decoded line."""
    with open(recording, "rb") as stdin:
        proc = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", str(dbc)],
            stdin=stdin, capture_output=True, text=True, timeout=600, check=True,
        )  # fmt: skip
    decoded = []
    for line in proc.stdout.splitlines():
        match = re.search(r" :: (\w+)\((.*)\)\s*$", line)
        if not match:
            continue
        values = dict(re.findall(r"(\w+): ([^,]*)", match[2]))
        stamp = re.match(r"\((\d+\.\d+)\)", line)
        values["__t__"] = stamp[1] if stamp else ""
        decoded.append((match[1], values))
    return decoded


# --- the daemon process -----------------------------------------------------------


class DaemonProcess(Process):
    """``stabmon run --interface socketcan --channel CH --log-format json`` as a child process."""

    def __init__(self, output: Path, channel: str = "vcan0", extra: Sequence[str] = (),
                 time_scale: float | None = None) -> None:
        # scheduled as config/systemd/stabmon.service runs it: SCHED_FIFO 50 (the command line's
        # --rt-priority); where that is not permitted the daemon warns and runs as usual
        argv = stabmon_argv("run", "--interface", "socketcan", "--channel", channel, "--log-format", "json",
                            "--rt-priority", str(RT_PRIORITY), *extra)
        # time_scale: this daemon's k ($STABMON_TIME_SCALE), else the one this process has
        env = None if time_scale is None else {**os.environ, TIME_SCALE_ENV: f"{time_scale:g}"}
        super().__init__(argv, output, stop_signal=signal.SIGTERM, grace_s=60.0, cwd=REPO, env=env)

    def events(self, name: str | None = None) -> list[dict]:
        """The JSON log records (``event`` == ``name`` if given)."""
        out = []
        for line in self.text().splitlines():
            line = line.strip()
            if not line.startswith("{"):
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            if name is None or record.get("event") == name:
                out.append(record)
        return out

    def summary(self, changes: int = 25) -> str:
        """Compact account for failure messages: state changes, warnings/errors, the last health line."""
        lines = []
        for r in self.events():
            if r.get("event") == "state_change" or r.get("level") in ("warning", "error"):
                lines.append(f"  {r.get('ts', 0):.3f} {r.get('level')}: {r.get('msg')}")
        health = self.events("health")
        if len(lines) > changes:
            lines = lines[: changes // 2] + [f"  ... {len(lines) - changes} more ..."] + lines[-changes // 2 :]
        if health:
            lines.append(f"  last health: {health[-1].get('msg')}")
        return "daemon log:\n" + "\n".join(lines)

    def rejected_total(self) -> dict[str, int]:
        """Rejected frames by reason, summed over every health line."""
        total: dict[str, int] = {}
        for record in self.events("health"):
            for reason, count in (record.get("rejected") or {}).items():
                total[reason] = total.get(reason, 0) + int(count)
        return total


# --- how faithfully the bus carried a replayed log ------------------------------


@functools.cache
def supervision_timeouts() -> dict[int, float]:
    """Frame ID -> the daemon's timeout while ACTIVE [s] (the shorter one; the three-cycle rule,
    monitor.busio.mapping.active_timeout) for every input message of the default config,
    the one the tests' daemons run with."""
    from monitor.config.loader import default_config_path, load_config_and_mapping

    _, mapping = load_config_and_mapping(default_config_path())
    out = {}
    for spec in mapping.messages.values():
        timeout = spec.active_timeout_s if spec.active_timeout_s is not None else spec.timeout_s
        if timeout is not None:
            out[spec.frame_id] = timeout
    return out


@dataclass(frozen=True)
class LateFrame:
    """A frame that reached the bus longer after the previous one of its ID than the daemon's
    timeout allows, although the log had it in time: the player fell behind, not the car."""

    can_id: int
    t: float  #: when it was on the bus, logical s
    gap_s: float  #: since the previous frame of its ID on the bus, logical s
    log_gap_s: float  #: the same gap in the log, s
    timeout_s: float

    def describe(self) -> str:
        return (f"0x{self.can_id:03X} {self.gap_s * 1e3:.0f} ms after the previous one on the bus "
                f"({self.log_gap_s * 1e3:.0f} ms in the log, timeout {self.timeout_s * 1e3:.0f} ms)")


def late_frames(played: Sequence[Frame], replayed: Sequence[Frame], timeouts: dict[int, float]) -> list[LateFrame]:
    """The frames of ``replayed`` (the recording of ``played``: the same frames in the same order,
    times logical) that broke their message's timeout on the bus while the log kept it."""
    last_log: dict[int, float] = {}
    last_bus: dict[int, float] = {}
    late = []
    for logged, bus in zip(played, replayed, strict=True):
        can_id = logged.can_id
        timeout = timeouts.get(can_id)
        if timeout is not None and can_id in last_bus:
            gap, log_gap = bus.t - last_bus[can_id], logged.t - last_log[can_id]
            if gap > timeout >= log_gap:
                late.append(LateFrame(can_id, bus.t, gap, log_gap, timeout))
        last_log[can_id], last_bus[can_id] = logged.t, bus.t
    return late


class Unfaithful(AssertionError):
    """Every attempt of a drive was judged wrong on a bus that did not carry it faithfully."""

    def __init__(self, accounts: list[str]) -> None:
        super().__init__("\n".join(accounts))
        self.accounts = accounts


class Unexcused(AssertionError):
    """A wrong judgement that no fault of the bus excuses (a missing or late ABORT of an unstable
    run, ACTIVATE on stale inputs): :func:`judged_attempts` raises it at once."""


class Attempt(Protocol):
    """One drive as :func:`judged_attempts` sees it (tests/test_vcan_daemon.py ``Drive``)."""

    def faithful(self) -> bool: ...
    def describe(self) -> str: ...


A = TypeVar("A", bound=Attempt)


def judged_attempts(play: Callable[[int], A], judge: Callable[[A], None], attempts: int) -> tuple[A, list[str]]:
    """``play(n)`` (n = 1, 2, ...) until ``judge`` passes on one: (that attempt, the accounts of
    those discarded). An attempt judged wrong (AssertionError) is discarded only when it was
    not ``faithful()`` and the error is not :class:`Unexcused`; any other error is raised as it
    is. Raises :class:`Unfaithful` after ``attempts`` discarded ones."""
    accounts = []
    for n in range(1, attempts + 1):
        result = play(n)
        try:
            judge(result)
        except AssertionError as exc:
            if result.faithful() or isinstance(exc, Unexcused):
                raise
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            accounts.append(f"attempt {n}: {result.describe()}; judged: {first}")
            continue
        return result, accounts
    raise Unfaithful(accounts)


def _account(proc: Process) -> str:
    return proc.summary() if isinstance(proc, DaemonProcess) else proc.text()[-4000:]


def wait_for(predicate, timeout_s: float, what: str, alive: Process | None = None, poll_s: float = 0.25):
    """Poll ``predicate()`` until truthy (returned); fail with ``what`` on timeout or if ``alive`` exits."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        if alive is not None and not alive.running():
            raise AssertionError(f"{what}: {alive.argv[2:4]} exited with {alive.proc.returncode}:\n{_account(alive)}")
        time.sleep(poll_s)
    tail = f"; {alive.argv[2:4]} so far:\n{_account(alive)}" if alive is not None else ""
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}{tail}")


# --- replay logs and their expected outcomes ------------------------------------------


LOG_SUFFIXES = (".log", ".log.gz", ".asc", ".asc.gz", ".blf", ".csv", ".trc", ".mf4")


@dataclass(frozen=True)
class ReplayCase:
    """A replay/ log and the outcome the simulator's true state says it must give."""

    log: Path
    stable: bool
    loss_of_control_t: float | None  #: s since the log's first frame (unstable runs)
    excited: bool  #: the run has an excitation
    expected_file: Path
    data: dict  #: the whole expectation record (manoeuvre, speed_kmh, mu, excitation, ...)


def _expected_for(log: Path) -> Path | None:
    base = log.name
    for suffix in LOG_SUFFIXES:
        if base.endswith(suffix):
            base = base[: -len(suffix)]
            break
    for name in (f"{base}.expected.json", f"{base}.json", f"{base}.outcome.json", f"{log.name}.json"):
        if (log.parent / name).exists():
            return log.parent / name
    return None


@functools.cache
def replay_cases() -> tuple[list[ReplayCase], str]:
    """The replay logs with readable expectations, and a note on what was not usable."""
    if not REPLAY_DIR.is_dir():
        return [], f"no {REPLAY_DIR}"
    logs = sorted(p for p in REPLAY_DIR.iterdir() if p.name.endswith(LOG_SUFFIXES))
    cases, problems = [], []
    for log in logs:
        expected = _expected_for(log)
        if expected is None:
            problems.append(f"{log.name}: no <name>.expected.json / <name>.json beside it")
            continue
        try:
            data = json.loads(expected.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            problems.append(f"{expected.name}: {exc}")
            continue
        data = data.get("expected", data) if isinstance(data, dict) else data
        if not isinstance(data, dict) or not isinstance(data.get("stable"), bool):
            problems.append(f"{expected.name}: no boolean 'stable'")
            continue
        cases.append(
            ReplayCase(
                log=log,
                stable=data["stable"],
                loss_of_control_t=data.get("loss_of_control_t"),
                excited=bool(data.get("excitation")),
                expected_file=expected,
                data=data,
            )
        )
    note = f"{len(logs)} logs in {REPLAY_DIR}" + (f"; unusable: {'; '.join(problems)}" if problems else "")
    return cases, note


def pick_case(stable: bool, excited: bool = True) -> ReplayCase | str:
    """The shortest replay case with that outcome (an excitation run by default), or why none."""
    cases, note = replay_cases()
    fitting = [c for c in cases if c.stable == stable and c.excited == excited]
    if not fitting:
        return f"no {'stable' if stable else 'unstable'} {'excitation' if excited else 'control'} run among the replay logs ({note})"
    return min(fitting, key=lambda c: c.log.stat().st_size)


def read_log_frames(path: Path) -> list[Frame]:
    """Every data frame of a replay log (the project's own reader, any python-can format, gzip),
    times in s since its first frame."""
    from monitor.replay.logread import LogSource

    source = LogSource(path)
    frames = [
        Frame(msg.timestamp, str(msg.channel or "can0"), msg.arbitration_id, bytes(msg.data),
              msg.is_extended_id, msg.is_remote_frame)
        for msg in source
        if not msg.is_error_frame
    ]  # fmt: skip
    if source.problems:
        raise ValueError(f"{path}: unreadable parts: {'; '.join(map(str, source.problems))}")
    if not frames:
        raise ValueError(f"{path}: no frames")
    t0 = frames[0].t
    return [Frame(f.t - t0, f.channel, f.can_id, f.data, f.extended, f.remote) for f in frames]


def write_player_log(frames: Sequence[Frame], path: Path, drop_ids: frozenset[int] = frozenset(),
                     stretch: float = 1.0, until_s: float | None = None) -> list[Frame]:
    """A candump -L file for ``canplayer ... vcan0=can0`` with the car's frames (monitor outputs dropped),
    its times stretched by ``stretch`` (the time scale k: canplayer then plays it k times slower),
    cut after log time ``until_s`` [s] if given.

    Returns the frames written (their ``t`` = s since the log's first frame, not stretched).
    """
    kept = [f for f in frames if f.can_id not in drop_ids and (until_s is None or f.t <= until_s)]
    with open(path, "w") as handle:
        for frame in kept:
            stamp = 1000.0 + frame.t * stretch
            handle.write(format_candump_line(Frame(stamp, "can0", frame.can_id, frame.data, frame.extended, frame.remote), "can0") + "\n")
    return kept
