"""Fuzzed replay: 1,000,000 frames with corrupted payloads,
lengths, IDs, duplicates and frame times (NaN, inf, far jumps) through the
full monitor (default config and region table): 0 exceptions, 0 ACTIVATE
that the same log without the faults does not have, resident memory flat.

Log: the replay matrix's straight 30 km/h, mu 1.0 excitation recording,
repeated back to back in time up to ``--frames`` frames (each copy one
excitation); the fuzzed copy changes about ``--rate`` of the frames, each
in one way: a non-finite or absurd timestamp (NaN, +-inf, +-1e12, a jump of
up to +-100 s), one payload bit flipped (its CRC then fails), a random
length, a random ID, the frame repeated (a repeated counter), or a burst of
20 copies of a key frame. No fault keeps a valid CRC with changed values:
those are inputs, not faults.

Figures: frames, cycles and wall time per path (compiled, and frame by frame
unless --compiled-only); exceptions (cycles answered fail-safe because
something raised, frames the decoder raised on); ACTIVATE cycles of the
fuzzed run outside the clean run's ACTIVATE intervals (widened by one
period); rejected frames by reason; VmRSS at a quarter, half, three quarters
and the end of each replay.

Run: .venv/bin/python tests/bench/bench_fuzz.py [--frames 1000000] [--rate 0.05] [--compiled-only]
"""

from __future__ import annotations

import argparse
import gzip
import math
import pathlib
import random
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from monitor.config.loader import default_config_path, load_config_and_mapping  # noqa: E402
from monitor.replay.engine import replay_log  # noqa: E402
from monitor.runtime.core import build_core, load_region_lookup  # noqa: E402

BASE = ROOT / "replay" / "straight_30kmh_mu1.0_excitation.log.gz"
PERIOD = 0.01
KEY_ID = "0B0"


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return math.nan


def parse(line: str) -> tuple[float, str]:
    stamp, rest = line.split(")", 1)
    return float(stamp[1:]), rest


def write_logs(n_frames: int, rate: float, seed: int, folder: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path, dict]:
    base = [parse(x) for x in gzip.open(BASE, "rt").read().splitlines() if x.strip()]
    span = base[-1][0] - base[0][0] + 0.001
    rng = random.Random(seed)
    kinds = {k: 0 for k in ("time", "bit", "length", "id", "repeat", "burst")}
    clean, fuzzed = folder / "clean.log", folder / "fuzzed.log"
    with open(clean, "w") as fc, open(fuzzed, "w") as ff:
        n = 0
        copy = 0
        while n < n_frames:
            shift = copy * span
            for t, rest in base:
                if n >= n_frames:
                    break
                t += shift
                line = f"({t:.6f}){rest}\n"
                fc.write(line)
                n += 1
                if rng.random() >= rate:
                    ff.write(line)
                    continue
                chan, frame = rest.split()[:2]
                ident, data = frame.split("#", 1)
                kind = rng.choice(tuple(kinds))
                kinds[kind] += 1
                if kind == "time":
                    stamp = rng.choice(["nan", "inf", "-inf", "1e12", "-1e12", f"{t + rng.uniform(-100, 100):.6f}"])
                    ff.write(f"({stamp}) {chan} {frame}\n")
                elif kind == "bit" and data:
                    b = bytearray.fromhex(data)
                    b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
                    ff.write(f"({t:.6f}) {chan} {ident}#{b.hex().upper()}\n")
                elif kind == "length":
                    b = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
                    ff.write(f"({t:.6f}) {chan} {ident}#{b.hex().upper()}\n")
                elif kind == "id":
                    ff.write(f"({t:.6f}) {chan} {rng.randrange(0x800):03X}#{data}\n")
                elif kind == "repeat":
                    ff.write(line)
                    ff.write(line)
                elif kind == "burst":
                    ff.write(line)
                    for j in range(20):
                        ff.write(f"({t + 1e-5 * (j + 1):.6f}) {chan} {KEY_ID}#{data}\n")
                else:
                    ff.write(line)
            copy += 1
    return clean, fuzzed, kinds


def run(path: pathlib.Path, make_core, compiled: bool, out_dir: pathlib.Path):
    """Replay ``path``; per cycle (t, ACTIVATE?) and the RSS at quarter marks."""
    times, active = [], bytearray()
    rss = []

    def on_cycle(t, d):
        times.append(t)
        active.append(1 if d.command.name == "ACTIVATE" else 0)
        if len(times) % 20000 == 0:
            rss.append((len(times), rss_mb()))

    core = make_core()
    t0 = time.perf_counter()
    res = replay_log(path, core, period_s=PERIOD, out_dir=out_dir, plots=False, compiled=compiled, on_cycle=on_cycle)
    wall = time.perf_counter() - t0
    rss.append((len(times), rss_mb()))
    return res, core, times, active, rss, wall


def intervals(times, active):
    out, start, last = [], None, None
    for t, a in zip(times, active):
        if a and start is None:
            start = t
        if a:
            last = t
        if not a and start is not None:
            out.append((start, last))
            start = None
    if start is not None:
        out.append((start, last))
    return out


def outside(times, active, allowed) -> int:
    """ACTIVATE cycles not within an allowed interval widened by one period."""
    import bisect

    starts = [a - PERIOD - 1e-6 for a, _ in allowed]
    n = 0
    for t, a in zip(times, active):
        if not a:
            continue
        k = bisect.bisect_right(starts, t) - 1
        if k < 0 or t > allowed[k][1] + PERIOD + 1e-6:
            n += 1
    return n


def quarter_marks(rss, total):
    marks = []
    for q in (0.25, 0.5, 0.75, 1.0):
        best = min(rss, key=lambda x: abs(x[0] - q * total))
        marks.append(f"{best[1]:.0f}")
    return " / ".join(marks)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--rate", type=float, default=0.05, help="share of frames changed")
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--compiled-only", action="store_true")
    args = ap.parse_args(argv)
    cfg, mapping = load_config_and_mapping(default_config_path())
    lookup = load_region_lookup(cfg)

    def make_core():
        return build_core(cfg, mapping, lookup=lookup)

    with tempfile.TemporaryDirectory(prefix="stabmon-fuzz-") as tmp:
        tmp = pathlib.Path(tmp)
        t0 = time.perf_counter()
        clean, fuzzed, kinds = write_logs(args.frames, args.rate, args.seed, tmp)
        print(f"logs written in {time.perf_counter() - t0:.1f} s: {args.frames} clean frames; faults "
              + ", ".join(f"{k} {v}" for k, v in kinds.items()))
        res, core, times, active, rss, wall = run(clean, make_core, True, tmp / "clean")
        allowed = intervals(times, active)
        print(f"clean, compiled: {res.frames} frames, {res.cycles} cycles in {wall:.1f} s, {sum(active)} ACTIVATE "
              f"cycles in {len(allowed)} excitations; RSS {quarter_marks(rss, len(times))} MB")
        paths = [True] if args.compiled_only else [True, False]
        bad = 0
        for compiled in paths:
            name = "compiled" if compiled else "frame by frame"
            res, core, times, active, rss, wall = run(fuzzed, make_core, compiled, tmp / f"fuzzed_{compiled}")
            new = outside(times, active, allowed)
            errors = core.failures + core.feed_failures
            bad += new + errors
            rej = ", ".join(f"{k} {v}" for k, v in sorted(res.summary["rejected_frames"].items()) if v)
            print(f"fuzzed, {name}: {res.frames} frames read, {res.cycles} cycles in {wall:.1f} s; exceptions "
                  f"{errors} (cycles {core.failures}, frames {core.feed_failures}); ACTIVATE cycles {sum(active)}, "
                  f"outside the clean run's excitations {new}; key bursts {res.summary.get('key_bursts')}")
            print(f"  rejected: {rej}")
            print(f"  RSS at 1/4, 1/2, 3/4, end of the replay: {quarter_marks(rss, len(times))} MB")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
