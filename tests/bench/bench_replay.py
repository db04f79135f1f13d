"""Replay speed of a 10-minute log at the default database's traffic, in
multiples of real time (goal: >= 100x; mission: a 10-minute log in
under 6 s).

The log: the simulated car (monitor.sim) driving a constant-radius circle
at 55 km/h for 10 minutes with the default DBC's frames (about 560 frames/s),
cached in .cache/bench/. Figures per stage, each measured in this run:

* baseline: python-can's LogReader alone over the same file;
* parse: this project's log reader alone, frame by frame (python-can
  messages) and as FrameBlocks (the compiled scanner);
* parse + decode: SignalDecoder.feed for every frame, and the compiled
  BlockDecoder with the snapshot of every cycle made;
* parse + decode + pipeline (the replay without outputs), frame by frame
  (replay_log(compiled=False), the reference) and compiled (the default);
* full replay: + cycles.csv and summary.json (by the writer process with two
  CPUs: monitor.replay.cycle_output.ChildCycleStream), and the same written
  in this process (the files compared byte for byte);
* full replay with plots.

The CPU column counts this process and its children (the writer process). On a loaded machine use --repeat N (each stage's
fastest of N runs).

Run: .venv/bin/python tests/bench/bench_replay.py [--minutes M] [--no-plots] [--repeat N]
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import shutil
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402

from monitor.config.loader import default_config_path, load_config_and_mapping  # noqa: E402
from monitor.replay.logread import LogSource  # noqa: E402


def make_log(minutes: float) -> pathlib.Path:
    from monitor.sim.can_output import write_candump
    from monitor.sim.car import CarSetup, SimulatedCar
    from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre

    cache = ROOT / ".cache" / "bench"
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"cr55_{minutes:g}min.log"
    if path.exists():
        return path
    t = time.perf_counter()
    exc = ExcitationSchedule(torque_nm=600.0, bias=0.5, start_s=30.0)
    man = build_manoeuvre("constant-radius", speed_kmh=55.0, mu=1.0, excitation=exc, duration_s=minutes * 60.0)
    car = SimulatedCar(man, CarSetup(time_origin=1.7e9))
    frames = car.run()
    write_candump(frames, path)
    print(f"generated {path.name}: {len(frames)} frames in {time.perf_counter() - t:.1f} s")
    return path


REPEAT = 1


def timed(label: str, fn, duration_s: float, baseline: float | None = None) -> float:
    """Run ``fn`` REPEAT times; print and return the shortest wall time, with
    the CPU time (this process and its children, e.g. the CSV writer) of that run."""
    best = cpu = math.inf
    for _ in range(REPEAT):
        t0, t = os.times(), time.perf_counter()
        fn()
        wall = time.perf_counter() - t
        t1 = os.times()
        if wall < best:
            best = wall
            cpu = (t1.user - t0.user) + (t1.system - t0.system) + (t1.children_user - t0.children_user) \
                + (t1.children_system - t0.children_system)
    ratio = f", {best / baseline:5.2f} x baseline" if baseline else ""
    print(f"{label:<44s} {best:7.2f} s  {duration_s / best:7.1f} x real time{ratio}  (cpu {cpu:.2f} s; "
          f"load {os.getloadavg()[0]:.1f})")
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--repeat", type=int, default=1, help="run each stage N times, report the fastest (loaded machines)")
    args = ap.parse_args()
    global REPEAT
    REPEAT = max(1, args.repeat)

    path = make_log(args.minutes)
    cfg, mapping = load_config_and_mapping(default_config_path())
    from monitor.busio.decoder import SignalDecoder
    from monitor.replay.engine import replay_log
    from monitor.runtime.core import build_core, load_region_lookup

    try:
        lookup = load_region_lookup(cfg)
        table_note = f"region table {cfg.table.path}"
    except Exception as exc:  # noqa: BLE001 - the benchmark still runs without a table
        lookup = None
        table_note = f"NO region table ({exc}); the lookup monitor finds no region"
    first = last = None
    n = 0
    for m in LogSource(path):
        first = m.timestamp if first is None else first
        last = m.timestamp
        n += 1
    duration = last - first
    print(f"log {path.name}: {n} frames, {duration:.0f} s of traffic ({n / duration:.0f} frames/s); {table_note}")
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 shared cores)")

    base = timed("baseline: python-can LogReader", lambda: sum(1 for _ in can.LogReader(str(path))), duration)
    timed("parse (monitor.replay.logread)", lambda: sum(1 for _ in LogSource(path)), duration, base)

    def parse_decode():
        dec = SignalDecoder(mapping)
        for m in LogSource(path):
            dec.feed(m)

    timed("parse + decode", parse_decode, duration, base)
    timed("parse as FrameBlocks (compiled)", lambda: sum(len(b) for b in LogSource(path).blocks()), duration, base)

    def parse_decode_compiled():
        from monitor.busio.block_decoder import BlockDecoder
        from monitor.busio.scheduler import CycleScheduler
        from monitor.runtime.core import key_message_ids

        keys = key_message_ids(mapping, cfg.service.key_messages)
        bd = BlockDecoder(SignalDecoder(mapping), keys)
        sched = CycleScheduler(cfg.bus.command_period_s, keys, cfg.service.fallback_delay_periods * cfg.bus.command_period_s)
        for _, _, j in bd.run(LogSource(path).blocks(), sched):
            bd.snapshot(j)

    timed("parse + decode + snapshots (compiled)", parse_decode_compiled, duration, base)

    def core():
        return build_core(cfg, mapping, lookup=lookup) if lookup is not None else _core_without_table(cfg, mapping)

    timed("parse + decode + pipeline, frame by frame",
          lambda: replay_log(path, core(), period_s=cfg.bus.command_period_s, compiled=False), duration, base)
    timed("parse + decode + pipeline (no outputs)",
          lambda: replay_log(path, core(), period_s=cfg.bus.command_period_s), duration, base)
    out = pathlib.Path(tempfile.mkdtemp(prefix="stabmon-bench-"))
    try:
        wall = timed("full replay: + cycles.csv + summary.json",
                     lambda: replay_log(path, core(), period_s=cfg.bus.command_period_s, out_dir=out / "a", plots=False),
                     duration, base)
        size = (out / "a" / "cycles.csv").stat().st_size / 1e6
        print(f"  cycles.csv {size:.0f} MB")
        timed("  the same, written in this process",
              lambda: replay_log(path, core(), period_s=cfg.bus.command_period_s, out_dir=out / "c", plots=False,
                                 writer_process=False),
              duration, base)
        if (out / "c" / "cycles.csv").read_bytes() != (out / "a" / "cycles.csv").read_bytes():
            raise SystemExit("cycles.csv of the writer process differs from the one written in this process")
        with_plots = None
        if not args.no_plots:
            with_plots = timed("full replay with plots",
                         lambda: replay_log(path, core(), period_s=cfg.bus.command_period_s, out_dir=out / "b",
                                            plots=True, plot_context={"lookup": lookup}),
                         duration, base)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    goal = 100.0
    plots_note = f"; with the figures {duration / with_plots:.1f} x" if with_plots else ""
    print(f"result: {duration / wall:.1f} x real time for the full replay, cycles.csv and summary.json (goal "
          f"{goal:.0f} x; {'met' if duration / wall >= goal else 'NOT met'}){plots_note}; "
          f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


def _core_without_table(cfg, mapping):
    from monitor.busio.decoder import SignalDecoder
    from monitor.busio.outputs import OutputSender
    from monitor.pipeline import Pipeline
    from monitor.runtime.core import MonitorCore, diagnostics_from_decision, key_message_ids

    return MonitorCore(SignalDecoder(mapping), Pipeline.from_config(cfg, None), OutputSender.from_config(cfg, None, mapping),
                       key_message_ids(mapping, cfg.service.key_messages), diagnostics_from_decision)


if __name__ == "__main__":
    sys.exit(main())
