"""Log replay: the daemon's decoder and pipeline over recorded CAN logs.

Cycles follow the daemon's rule (monitor.busio.scheduler) on the log's own
timestamps: a key frame makes a cycle at its time, silence lets the timer
make cycles every period. As fast as the machine goes, or paced in real time
onto a bus (``pace=BusLink``), frame by frame at the recorded intervals.

In a recording the excitation happened whatever the monitor said; the
commands in the output are those the monitor would have sent.

Per log, in ``<out>/<log name>/``:

* ``cycles.csv``: one row per cycle: ``t`` (s since the log's first frame),
  ``trigger`` (key / timer), then the pipeline's record (every input with
  its status, every estimate, the four monitors' values and flags, command,
  state, reason, margin), in the order of ``Pipeline.record_fields``;
* ``summary.json``: log, frames, cycles, duration_s, rejected_frames by
  reason, transitions, excitations (monitor.replay.summary) and the
  problems met reading the log; with ``<name>.expected.json`` beside the
  log also the expectation and the verdict (monitor.replay.verdict);
* plots (monitor.replay.plots) unless ``plots=False``.
"""

from __future__ import annotations

import gc
import itertools
import json
import logging
import math
import operator
import os
import pathlib
import re
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any, overload

import can
import numpy as np

from monitor.busio.block_decoder import BlockDecoder, unsupported_reason
from monitor.busio.frame_block import FrameBlock
from monitor.busio.scheduler import CycleScheduler
from monitor.errors import StabmonError
from monitor.replay import summary as summ
from monitor.replay.cycle_output import write_csv_rows
from monitor.replay.logread import LogProblem, LogSource
from monitor.replay.verdict import describe, expected_path_for, judge, load_expected

if TYPE_CHECKING:
    from monitor.replay.cycle_output import ColumnStore

log = logging.getLogger("stabmon.replay")

__all__ = ["ReplayResult", "CycleTable", "replay_log", "replay_logs", "output_folder"]

_NAN = float("nan")


@dataclass
class CycleTable:
    """Per-cycle rows of one replay: ``columns`` names, ``rows`` tuples."""

    columns: tuple[str, ...]
    rows: list[tuple] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.rows)

    def column(self, name: str) -> list:
        return list(map(operator.itemgetter(self.columns.index(name)), self.rows))

    def numeric(self, name: str) -> np.ndarray:
        """A column as float64 (NaN where not a number); kept until rows are
        added, since the summary and each figure ask for the same columns
        (about 25 ms each for a 10-minute log). Do not modify the array."""
        cache = self.__dict__.setdefault("_numeric", {})
        hit = cache.get(name)
        if hit is not None and hit[0] == len(self.rows):
            return hit[1]
        if name not in self.columns:
            arr = np.full(len(self.rows), np.nan)
        else:
            col = self.column(name)
            try:
                arr = np.asarray(col, dtype=float)
            except (TypeError, ValueError):
                arr = np.array([v if isinstance(v, (int, float)) else np.nan for v in col], dtype=float)
        arr.flags.writeable = False
        cache[name] = (len(self.rows), arr)
        return arr

    def strings(self, name: str) -> np.ndarray:
        return np.asarray(self.column(name), dtype=object)

    def numeric_range(self, name: str, start: int, stop: int) -> np.ndarray:
        """Rows start..stop-1 of :meth:`numeric`."""
        return self.numeric(name)[start:stop]

    def strings_range(self, name: str, start: int, stop: int) -> np.ndarray:
        """Rows start..stop-1 of :meth:`strings`."""
        if name not in self.columns:
            return np.full(len(self.rows[start:stop]), "nan", dtype=object)
        j = self.columns.index(name)
        return np.array([row[j] for row in self.rows[start:stop]], dtype=object)

    def write_csv(self, path: pathlib.Path) -> None:
        """Write as CSV (cycle_output.write_csv_rows: RFC 4180, floats with 9
        significant digits, the absolute ``time`` with microseconds, NaN as an
        empty cell, text cells with commas or quotes quoted)."""
        with open(path, "w", encoding="utf-8", newline="") as f:
            f.write(",".join(self.columns) + "\n")
            write_csv_rows(f, self.columns, self.rows)


@dataclass
class ReplayResult:
    """What one log's replay produced."""

    log: str
    out_dir: pathlib.Path | None
    frames: int
    cycles: int
    duration_s: float
    wall_s: float
    summary: dict
    problems: list[LogProblem]
    table: CycleTable | ColumnStore | None  #: None for a log replayed in a worker process (replay_logs with jobs > 1)

    @property
    def speed_x_realtime(self) -> float:
        return self.duration_s / self.wall_s if self.wall_s > 0 else math.inf


def output_folder(out_root: pathlib.Path, log_path: pathlib.Path, taken: set[str]) -> pathlib.Path:
    """``<out>/<log name without format/compression suffixes>``, made unique."""
    name = log_path.name
    name = re.sub(r"(\.(log|asc|blf|trc|csv|db|mf4))?(\.gz)?$", "", name, flags=re.IGNORECASE) or "log"
    base, i = name, 2
    while name in taken:
        name = f"{base}-{i}"
        i += 1
    taken.add(name)
    return out_root / name


def replay_log(
    path: str | pathlib.Path,
    core: Any,
    *,
    period_s: float,
    fallback_delay_s: float | None = None,
    out_dir: pathlib.Path | None = None,
    plots: bool = True,
    pace: Any = None,
    send_commands: bool = False,
    plot_context: dict | None = None,
    on_cycle: Callable[[float, Any], None] | None = None,
    expected: dict | None = None,
    compiled: bool = True,
    parquet: bool = False,
    keep_columns: bool = True,
    writer_process: bool | None = None,
) -> ReplayResult:
    """Replay one log through ``core`` (a fresh monitor.runtime.core.MonitorCore).

    ``pace``: a BusLink to play the log onto in real time (None: as fast as
    possible); with ``send_commands`` the replay's own command frames go to
    that bus too. ``out_dir`` None writes nothing (tests, benchmarks).
    ``compiled``: as fast as possible, the frames are decoded and the cycles
    found in compiled code (monitor.busio.block_decoder) where the decoder
    allows; False takes the frame-by-frame path (the reference, the same
    results). With ``out_dir`` the rows stream to the outputs as they are
    made (monitor.replay.cycle_output; ``parquet`` adds cycles.parquet) and
    the result's table holds the kept columns (cycle_output.SUMMARY_COLUMNS
    and PLOT_COLUMNS, in memory; None with ``keep_columns`` False); without,
    the result's table holds every row. ``writer_process``: the rows are
    written by a second process (cycle_output.open_stream; None: when this
    process may use two CPUs)."""
    path = pathlib.Path(path)
    source = LogSource(path)
    sched = CycleScheduler(period_s, core.key_ids, fallback_delay_s)
    key_ids = sched.key_ids
    pipeline = core.pipeline
    fields = tuple(dict.fromkeys(getattr(pipeline, "record_fields", ())))  # a record holds each key once
    columns = ("t", "trigger") + fields
    stream = None
    memory: CycleTable | None = None  # every row, when they do not stream to the outputs
    flush_at: float
    if out_dir is not None:
        from monitor.replay.cycle_output import open_stream

        stream = open_stream(columns, out_dir, parquet=parquet, process=writer_process)
        rows = stream.rows
        flush_at = stream.block
    else:
        memory = CycleTable(columns)
        rows = memory.rows
        flush_at = math.inf
    decide = core.decide
    feed = core.feed
    first_t: float | None = None  # the first frame's time: the rows' t counts from it
    last_t = 0.0
    frames = 0
    timer_cycles = 0
    wall0 = time.perf_counter()

    n_fields = len(fields)
    checked_fields: list = [fields]  # field tuples found equal to ``fields`` (compared once each)

    def same_fields(f) -> bool:
        if f is checked_fields[-1]:
            return True
        if f == fields:
            checked_fields.append(f)
            return True
        return False

    def cycle(t: float, trigger: str, snapshot: Callable[[], Any] | None = None) -> None:
        """One cycle due at t (the core moves it past the previous cycle's
        time: the decision's time); ``snapshot`` (compiled path): its snapshot."""
        assert first_t is not None  # cycles come after the first frame
        if send_commands and pace is not None:
            out = core.cycle(t)
            for f in out.frames:
                pace.send(f)
            d = out.decision
        else:
            d = decide(t, False, snapshot)[1]
        t = d.time
        vals = getattr(d, "values", None)  # the pipeline's record values, in record_fields order
        rec = getattr(d, "record", None) if vals is None else None
        if vals is not None and len(vals) == n_fields and same_fields(getattr(d, "fields", None)):
            rows.append((t - first_t, trigger, *vals))
        elif rec is not None and len(rec) == len(fields):
            rows.append((t - first_t, trigger, *rec.values()))
        else:
            rec = getattr(d, "record", None)
            vals = dict.fromkeys(fields, _NAN)
            if rec:
                vals.update({k: v for k, v in rec.items() if k in vals})
            vals.update(command=d.command.name, state=d.state.name, reason=d.reason.name)
            rows.append((t - first_t, trigger, *(vals[k] for k in fields)) if fields else (t - first_t, trigger))
        if len(rows) >= flush_at and stream is not None:
            stream.flush()
        if on_cycle is not None:
            on_cycle(t, d)

    # The rows are tuples of floats and strings, and nothing in a cycle makes
    # reference cycles: a running cyclic GC would visit every value of every row
    # held (about 0.3 s per 10-minute log kept in memory) for nothing. It is off
    # while the rows are made and written, and on again (as it was) before the plots.
    gc_enabled = gc.isenabled()
    gc.disable()
    block_decoder = None
    if compiled and pace is None and not send_commands:
        why = unsupported_reason(core.decoder)
        if why is None:
            block_decoder = BlockDecoder(core.decoder, key_ids)
        else:
            log.info("%s: decoded frame by frame (%s)", path, why,
                     extra={"fields": {"event": "replay_frame_by_frame", "log": str(path), "why": why}})
    try:
        if block_decoder is not None:
            def counted(blocks: Iterable[FrameBlock]) -> Iterator[FrameBlock]:
                nonlocal first_t, frames, last_t
                for block in blocks:
                    if first_t is None:
                        first_t = float(block.t[0])
                    yield block
                    frames += len(block)
                    last_t = float(block.t[-1])

            snapshot = block_decoder.snapshot
            for t, key, j in block_decoder.run(counted(source.blocks()), sched):
                cycle(t, "key" if key else "timer", partial(snapshot, j))
                timer_cycles += not key
        else:
            def fed(msg: can.Message) -> None:
                nonlocal first_t, frames, last_t
                if first_t is None:
                    first_t = msg.timestamp
                feed(msg)
                frames += 1
                last_t = msg.timestamp

            for t, key in sched.run(source if pace is None else _paced(source, pace), fed):
                cycle(t, "key" if key else "timer")
                timer_cycles += not key
        kept = stream.finish() if stream is not None else None  # the kept columns (cycle_output.ColumnStore)
        table = kept if kept is not None else memory
        assert table is not None
        wall = time.perf_counter() - wall0

        duration = (last_t - first_t) if first_t is not None else 0.0
        summary = build_summary(path, table, frames, duration, core, source.problems, timer_cycles, wall)
        if source.bad_times:
            rej = summary["rejected_frames"]
            rej["bad_time"] = rej.get("bad_time", 0) + source.bad_times
            summary["rejected_frames"] = dict(sorted(rej.items()))
        summary["warnings"] = log_warnings(source, frames)
        # key frames beyond one per period (decoded, but without a cycle of their own: the rate limit)
        summary["key_bursts"] = sched.key_bursts
        if expected is not None:
            summary["expected"] = {k: expected.get(k) for k in ("stable", "loss_of_control_t",
                                                                 "loss_of_control_criterion", "manoeuvre", "speed_kmh",
                                                                 "mu", "friction_estimate")}
            summary["verdict"] = judge(summary, expected)
        result = ReplayResult(str(path), out_dir, frames, len(table), duration, wall, summary,
                              list(source.problems), memory)
        if kept is not None and keep_columns:
            result.table = kept.hold()
        if out_dir is not None:
            (out_dir / "summary.json").write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n",
                                                  encoding="utf-8")
        if gc_enabled:
            gc.enable()
        if out_dir is not None and plots and len(table):
            from monitor.replay import plots as replay_plots

            replay_plots.plot_replay(table, summary, out_dir, **(plot_context or {}))
    finally:
        if stream is not None:
            stream.close()
        if gc_enabled:
            gc.enable()
    return result


def _paced(frames: Iterable[can.Message], link: Any) -> Iterator[can.Message]:
    """``frames``, each sent onto ``link`` (a BusLink) at its recorded
    interval from the first one, in real time."""
    it = iter(frames)
    first = next(it, None)
    if first is None:
        return
    t0, wall0 = first.timestamp, time.perf_counter()
    for msg in itertools.chain((first,), it):
        wait = wall0 + (msg.timestamp - t0) - time.perf_counter()
        if wait > 1e-4:
            time.sleep(wait)
        link.send(msg)
        yield msg


def log_warnings(source: LogSource, frames: int) -> list[str]:
    """What a replay should warn about although it ran: no frames at all,
    frame times that go backwards."""
    out = []
    if frames == 0:
        out.append(f"{source.name}: no frames replayed (empty log, or no readable frame)")
    if source.steps_back:
        out.append(f"{source.name}: {source.steps_back} frame(s) stamped before the frame preceding them, the first "
                   f"at {source.first_step_back}; cycles never step back, so those frames count as received at the "
                   "next cycle")
    return out


def json_safe(obj: Any) -> Any:
    """``obj`` with every float that is not finite replaced by None (JSON has no NaN or inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.floating):
        return json_safe(float(obj))
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


class _LowerCase(Sequence[str]):
    """``values`` (reasons) lower-cased where read: the summary reads a few
    of them (at transitions and aborts), so none is made for the others."""

    def __init__(self, values: np.ndarray):
        self._values = values

    def __len__(self) -> int:
        return len(self._values)

    @overload
    def __getitem__(self, i: int) -> str: ...

    @overload
    def __getitem__(self, i: slice) -> list[str]: ...

    def __getitem__(self, i: int | slice) -> str | list[str]:
        if isinstance(i, slice):
            return [str(v).lower() for v in self._values[i]]
        return str(self._values[i]).lower()


#: rows the summary reads at a time (its memory does not grow with the log's length)
SUMMARY_CHUNK = 1 << 16


def _excitation_signal(table: CycleTable | ColumnStore, chunk: int) -> str | None:
    """The signal that tells when the excitation was applied: the first of
    excitation_active, excitation_request with a status other than
    not_mapped or missing in some cycle; None when neither."""
    for name in ("excitation_active", "excitation_request"):
        if f"{name}_status" not in table.columns:
            continue
        for a in range(0, len(table), chunk):
            status = table.strings_range(f"{name}_status", a, a + chunk)
            if np.any((status != "not_mapped") & (status != "missing")):
                return name
    return None


def build_summary(
    path: pathlib.Path,
    table: CycleTable | ColumnStore,
    frames: int,
    duration: float,
    core: Any,
    problems: Sequence[LogProblem],
    timer_cycles: int,
    wall_s: float,
    chunk: int = SUMMARY_CHUNK,
) -> dict:
    """summary.json of one replay (module doc). The rows are read ``chunk``
    at a time: the transitions, the aborts and the runs of applied
    excitation over all of them, then each excitation's own rows for its
    first ABORT and flags (monitor.replay.summary)."""
    n = len(table)
    signal = _excitation_signal(table, chunk)
    trans: list[dict] = []
    runs: list[summ.Run] = []
    aborts = 0
    previous = None
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        t = table.numeric_range("t", a, b)
        cmd = table.strings_range("command", a, b)
        st = table.strings_range("state", a, b)
        trans += summ.transitions(t, cmd, st, _LowerCase(table.strings_range("reason", a, b)), previous)
        previous = (cmd[-1], st[-1])
        aborts += int(np.count_nonzero(cmd == "ABORT"))
        if signal is not None:
            runs = summ.add_runs(runs, np.nan_to_num(table.numeric_range(signal, a, b), nan=0.0) >= 0.5, t, a)
    exc = []
    for a, b, _, _ in summ.merged_windows(runs):
        exc.append(summ.window_entry(table.numeric_range("t", a, b + 1),
                                     table.strings_range("command", a, b + 1) == "ABORT",
                                     _LowerCase(table.strings_range("reason", a, b + 1)),
                                     table.numeric_range("lookup_stable", a, b + 1) == 0,
                                     table.numeric_range("rear_slip_tripped", a, b + 1) == 1))
    rejected = core.rejected()
    return {
        "log": str(path),
        "frames": frames,
        "cycles": n,
        "duration_s": round(duration, 6),
        "rejected_frames": {k: int(v) for k, v in sorted(rejected.items())},
        "transitions": trans,
        "excitations": exc,
        "excitation_signal": signal if signal is not None else "none",
        "timer_cycles": timer_cycles,
        "aborts": aborts,
        "first_abort_t": next((e["t"] for e in trans if e["command"] == "ABORT"), None),
        "unreadable": [{"where": p.where, "what": p.what, "fatal": p.fatal} for p in problems],
        "replay_wall_s": round(wall_s, 3),
        "replay_speed_x_realtime": round(duration / wall_s, 1) if wall_s > 0 else None,
    }


def replay_logs(
    paths: Iterable[str | pathlib.Path],
    make_core: Callable[[], Any],
    *,
    period_s: float,
    fallback_delay_s: float | None,
    out_root: pathlib.Path | None,
    plots: bool = True,
    pace: Any = None,
    send_commands: bool = False,
    plot_context: dict | None = None,
    jobs: int = 1,
    compiled: bool = True,
    parquet: bool = False,
    writer_process: bool | None = None,
) -> list[ReplayResult]:
    """Replay each log with a fresh core; logs a one-line result per log, in
    the order of ``paths``.

    ``jobs`` > 1: up to that many logs at once, each in a forked worker
    process (POSIX, not with ``pace``, and only where no other thread of
    this process runs, since a fork copies no thread); each worker writes its
    log's outputs and sends back the result without its per-cycle table
    (``table`` None). Otherwise one after the other in this process (with
    ``out_root``, also without tables: the rows went to the files).
    ``compiled``, ``writer_process``: as in :func:`replay_log` (no writer
    processes beside more than one worker)."""
    jobs_list = []
    taken: set[str] = set()
    for p in paths:
        p = pathlib.Path(p)
        out_dir = output_folder(out_root, p, taken) if out_root is not None else None
        expected_file = expected_path_for(p)
        expected = load_expected(expected_file) if expected_file is not None else None
        jobs_list.append((p, out_dir, expected))
    # keep_columns False: a fleet's results must not hold every log's columns
    kwargs = dict(period_s=period_s, fallback_delay_s=fallback_delay_s, plots=plots, pace=pace,
                  send_commands=send_commands, plot_context=plot_context, compiled=compiled, parquet=parquet,
                  keep_columns=False, writer_process=writer_process)
    n_workers = min(int(jobs), len(jobs_list))
    if n_workers > 1 and (pace is not None or not hasattr(os, "fork") or threading.active_count() != 1):
        n_workers = 1
    if n_workers > 1:
        import multiprocessing

        kwargs["writer_process"] = False  # the workers fill the CPUs already

        global _WORKER_JOB
        _WORKER_JOB = (make_core, kwargs)  # inherited by the forked workers
        log.info("replaying %d logs in %d worker processes", len(jobs_list), n_workers,
                 extra={"fields": {"event": "replay_workers", "logs": len(jobs_list), "workers": n_workers}})
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures.process import BrokenProcessPool

        results = []
        try:  # the executor forks all its workers before it starts its own thread
            with ProcessPoolExecutor(n_workers, mp_context=multiprocessing.get_context("fork")) as pool:
                for (p, out_dir, _), res in zip(jobs_list, pool.map(_replay_in_worker, jobs_list)):
                    _log_result(p, out_dir, res)
                    results.append(res)
        except BrokenProcessPool as exc:
            done = ", ".join(r.log for r in results) or "none"
            raise StabmonError(f"a replay worker process ended abruptly (killed, or out of memory?) while replaying "
                               f"{jobs_list[len(results)][0]} or a later log ({exc}); logs finished: {done}; "
                               f"--jobs 1 replays one log after the other in this process") from None
        finally:
            _WORKER_JOB = None
        return results
    results = []
    for p, out_dir, expected in jobs_list:
        res = replay_log(p, make_core(), out_dir=out_dir, expected=expected, **kwargs)
        _log_result(p, out_dir, res)
        results.append(res)
    return results


#: (make_core, replay_log keyword arguments) of the replay_logs call that forks workers
_WORKER_JOB: tuple | None = None


def _replay_in_worker(job: tuple) -> ReplayResult:
    """One log in a worker process of :func:`replay_logs`; the result without its table."""
    assert _WORKER_JOB is not None  # set before the workers fork
    make_core, kwargs = _WORKER_JOB
    p, out_dir, expected = job
    res = replay_log(p, make_core(), out_dir=out_dir, expected=expected, **kwargs)
    res.table = None
    return res


def _log_result(p: pathlib.Path, out_dir: pathlib.Path | None, res: ReplayResult) -> None:
    """The one-line result of a replayed log, its verdict and its problems."""
    s = res.summary
    aborts = [e for e in s["transitions"] if e["command"] == "ABORT"]
    log.info(
        "%s: %d frames, %d cycles, %.1f s of log in %.2f s (%.0fx real time), %d excitation(s), %d abort(s)%s",
        p, res.frames, res.cycles, res.duration_s, res.wall_s, res.speed_x_realtime, len(s["excitations"]),
        len(aborts), f" -> {out_dir}" if out_dir is not None else "",
        extra={"fields": {"event": "replayed", "log": str(p), "frames": res.frames, "cycles": res.cycles,
                          "excitations": len(s["excitations"]), "aborts": len(aborts)}},
    )
    if "verdict" in s:
        v = s["verdict"]
        log.log(logging.INFO if v["ok"] else logging.WARNING, "%s: %s", p.name, describe(v),
                extra={"fields": {"event": "verdict", "log": str(p), **v}})
    for prob in res.problems:
        log.error("%s", prob, extra={"fields": {"event": "log_error", "log": str(p), "where": prob.where}})
    for text in s.get("warnings", ()):
        log.warning("%s", text, extra={"fields": {"event": "log_warning", "log": str(p)}})
