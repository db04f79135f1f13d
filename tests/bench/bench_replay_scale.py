"""Replay at fleet scale: whole-process time and memory of `stabmon replay`
for a 10- and a 60-minute log in one run (goals: peak memory under
400 MB and flat in the log's length, whole process >= 100x real time, the
columnar file >= 5x smaller than cycles.csv with the same values).

Logs: the 10-minute log of bench_replay.py (the simulated car on a 55 km/h
circle with the default DBC's traffic, cached in .cache/bench/), and a
60-minute log made of six copies of it, each shifted by the length of the
ones before (the same traffic, continuous time).

Each replay is a separate process, as a user runs it: `stabmon replay LOG
--out DIR --jobs 1` with `--no-plots --parquet` (with two CPUs the rows are
written by a writer process: cycle_output.ChildCycleStream), the same with
`--one-process` (the same-run comparison for the writer process), then with
the figures. A replay of the log's first second, run first, fills numba's
on-disk cache (so every figure below is a warm start) and measures the
start-up alone: imports, config, region table, the pipeline and its
compiled kernels loaded from the cache. Every line ends with the 1-minute
load average when it was taken. Each replay runs twice: once for its time,
with only the processes' VmHWM sampled (cheap), and once for its memory,
sampled every 0.1 s over the replay's processes (run_measured): the summed
PSS, printed as its peak and its value at a quarter, half and three
quarters of the run, its anonymous part's peak (the file-backed rest, mostly
the shared libraries' pages, varies from run to run with what the page
cache holds), and the sum of the processes' VmHWM over both runs, an upper
bound; the memory run's own time is printed too (reading the PSS costs the
replay CPU). Baseline in the same run: python-can's
LogReader plus cantools decoding every frame of the 10-minute log, also as a
whole process. Then cycles.parquet is read back and compared with cycles.csv
cell by cell (times to the CSV's 9 digits, the other numbers to float32
precision, text equal).

Run: .venv/bin/python tests/bench/bench_replay_scale.py [--minutes 10 60] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]

#: the replays run this checkout's package, whatever is installed
STABMON = [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT)!r}); from monitor.cli import main; "
           "sys.exit(main(sys.argv[1:]))"]


def make_log(minutes: int) -> pathlib.Path:
    """bench_replay.make_log in a process of its own: this process stays
    small (its pages would count in its children's kernel peak, and shared
    libraries it maps would lower their PSS)."""
    code = (f"import sys; sys.path[:0] = [{str(ROOT)!r}, {str(ROOT / 'tests' / 'bench')!r}]; "
            f"from bench_replay import make_log; print(make_log({minutes}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return pathlib.Path(out.strip().splitlines()[-1])


def long_log(base: pathlib.Path, copies: int) -> pathlib.Path:
    """``copies`` copies of the candump log ``base`` back to back in time."""
    out = base.with_name(f"{base.stem}_x{copies}.log")
    if out.exists():
        return out
    lines = base.read_text().splitlines()
    t0 = float(lines[0].split(")")[0][1:])
    t1 = float(lines[-1].split(")")[0][1:])
    span = t1 - t0 + (t1 - t0) / max(1, len(lines) - 1)  # one mean frame gap between copies
    tmp = out.with_suffix(".tmp")
    with open(tmp, "w") as f:
        for k in range(copies):
            shift = k * span
            for line in lines:
                ts, rest = line.split(")", 1)
                f.write(f"({float(ts[1:]) + shift:.6f}){rest}\n")
    tmp.replace(out)
    return out


def log_duration(path: pathlib.Path) -> float:
    with open(path) as f:
        first = f.readline()
    with open(path, "rb") as f:
        f.seek(-200, os.SEEK_END)
        last = f.read().decode().strip().splitlines()[-1]
    return float(last.split(")")[0][1:]) - float(first.split(")")[0][1:])


def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants (the replay and its writer process)."""
    pids, todo = [], [pid]
    while todo:
        p = todo.pop()
        pids.append(p)
        try:
            for task in os.listdir(f"/proc/{p}/task"):
                todo += [int(c) for c in open(f"/proc/{p}/task/{task}/children").read().split()]
        except OSError:  # gone meanwhile
            pass
    return pids


def _kb(path: str, *keys: str) -> list[int]:
    """The values [kB] of ``keys`` in /proc file ``path``, read once (0 for a missing key)."""
    got = dict.fromkeys(keys, 0)
    with open(path) as f:
        for line in f:
            key = line.split(":", 1)[0] + ":"
            if key in got:
                got[key] = int(line.split()[1])
    return [got[k] for k in keys]


def run_measured(cmd: list[str], cwd: pathlib.Path, pss: bool = True) -> dict:
    """Run ``cmd``; its wall time and memory, sampled every 0.1 s over the
    process tree: the sum of each process's VmHWM (the kernel's resident
    high-water mark, shared library pages counted in each process: an upper
    bound), and with ``pss`` the summed PSS (shared pages split among the
    processes mapping them: the memory the replay costs) and its peak. Not
    wait4's ru_maxrss: it counts this process's pages copied by the fork
    before the exec.

    Reading smaps_rollup walks the process's page tables under its memory
    map lock: about 6 ms of CPU for a 350 MB replay, 10 times a second per
    process, taken from the two cores the replay uses. Times come from runs
    with ``pss=False`` (VmHWM from /proc/PID/status costs 0.03 ms)."""
    samples: list[tuple[float, int]] = []  # (time [s], summed PSS [kB])
    anon: list[int] = []  # summed anonymous PSS [kB] (heap, arrays; without the mapped libraries' pages)
    hwm: dict[int, int] = {}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            total = total_anon = 0
            for p in _tree(proc.pid):
                try:
                    if pss:
                        kb, kb_anon = _kb(f"/proc/{p}/smaps_rollup", "Pss:", "Pss_Anon:")
                        total += kb
                        total_anon += kb_anon
                    hwm[p] = max(hwm.get(p, 0), _kb(f"/proc/{p}/status", "VmHWM:")[0])
                except OSError:  # gone meanwhile
                    pass
            if total:
                samples.append((time.perf_counter() - t0, total))
                anon.append(total_anon)
            done.wait(0.1)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    assert proc.stdout is not None
    out = proc.stdout.read()
    proc.wait()
    wall = time.perf_counter() - t0
    done.set()
    th.join()
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{out[-3000:]}")
    return {"wall": wall, "peak_mb": max((kb for _, kb in samples), default=0) / 1024,
            "anon_mb": max(anon, default=0) / 1024, "hwm_mb": sum(hwm.values()) / 1024, "processes": len(hwm),
            "samples": samples, "out": out}


def at(samples: list[tuple[float, int]], frac: float) -> float:
    if not samples:
        return float("nan")
    t_end = samples[-1][0]
    return next(kb for t, kb in samples if t >= frac * t_end) / 1024


BASELINE = """
import sys, can, cantools
db = cantools.database.load_file(sys.argv[2])
n = 0
for m in can.LogReader(sys.argv[1]):
    try:
        db.decode_message(m.arbitration_id, m.data)
        n += 1
    except KeyError:
        pass
print(n)
"""


def compare_parquet(csv_path: pathlib.Path, pq_path: pathlib.Path) -> str:
    import numpy as np
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    got = pq.read_table(pq_path)
    names = got.column_names
    want = pcsv.read_csv(csv_path, convert_options=pcsv.ConvertOptions(
        column_types={n: (pa.string() if got.schema.field(n).type == pa.string() else pa.float64()) for n in names},
        strings_can_be_null=False, null_values=[""]))
    assert want.column_names == names and want.num_rows == got.num_rows
    worst = 0.0
    for n in names:
        g, w = got.column(n), want.column(n)
        if got.schema.field(n).type == pa.string():
            if g.to_pylist() != [v or "" for v in w.to_pylist()]:
                raise SystemExit(f"parquet column {n} differs from the CSV")
            continue
        gv = g.to_numpy(zero_copy_only=False).astype(float)
        wv = w.to_numpy(zero_copy_only=False).astype(float)
        if not np.array_equal(np.isnan(gv), np.isnan(wv)):
            raise SystemExit(f"parquet column {n}: NaN cells differ from the CSV's empty cells")
        inf = np.isinf(wv)
        if not np.array_equal(gv[inf], wv[inf]):
            raise SystemExit(f"parquet column {n}: infinite cells differ from the CSV")
        ok = ~np.isnan(wv) & ~inf
        rel = np.abs(gv[ok] - wv[ok]) / np.maximum(np.abs(wv[ok]), 1e-300)
        tol = 5e-9 if n in ("t", "time") else 1.2e-7
        if rel.size and rel.max() > tol:
            raise SystemExit(f"parquet column {n}: relative difference {rel.max():.2e} from the CSV (> {tol})")
        worst = max(worst, float(rel.max()) if rel.size else 0.0)
    return f"{got.num_rows} rows x {len(names)} columns equal (largest relative difference {worst:.1e})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=int, nargs="+", default=[10, 60], help="log lengths (multiples of 10)")
    ap.add_argument("--keep", metavar="DIR", help="keep the outputs in DIR")
    args = ap.parse_args()
    base = make_log(10)
    work = pathlib.Path(args.keep) if args.keep else pathlib.Path(tempfile.mkdtemp(prefix="stabmon-scale-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 shared cores)")
    try:
        d10 = log_duration(base)
        tiny = work / "first_second.log"
        with open(base) as f, open(tiny, "w") as g:
            t_first = None
            for line in f:
                t = float(line.split(")")[0][1:])
                t_first = t if t_first is None else t_first
                if t - t_first > 1.0:
                    break
                g.write(line)
        for label, extra in (("--no-plots", ["--no-plots"]), ("--no-plots --parquet", ["--no-plots", "--parquet"])):
            cold = run_measured([*STABMON, "replay", str(tiny), "--out", str(work / "tiny"), "--jobs", "1", *extra], work)
            r = run_measured([*STABMON, "replay", str(tiny), "--out", str(work / "tiny"), "--jobs", "1", *extra], work)
            print(f"start-up, 1 s log {label:<22s} {r['wall']:5.2f} s, peak PSS {r['peak_mb']:4.0f} MB, VmHWM "
                  f"{r['hwm_mb']:.0f} MB (warm cache; the run before it {cold['wall']:.2f} s); "
                  f"load {os.getloadavg()[0]:.1f}")
        b = run_measured([sys.executable, "-c", BASELINE, str(base), str(ROOT / "dbc" / "stabmon.dbc")], work, pss=False)
        print(f"baseline, whole process: python-can LogReader + cantools decode of every frame, 10 min: "
              f"{b['wall']:.2f} s ({d10 / b['wall']:.0f}x real time), VmHWM {b['hwm_mb']:.0f} MB; "
              f"load {os.getloadavg()[0]:.1f}")
        results = []
        for minutes in args.minutes:
            log = base if minutes == 10 else long_log(base, minutes // 10)
            dur = log_duration(log)
            for label, extra in (("--no-plots --parquet", ["--no-plots", "--parquet"]),
                                 ("  the same, --one-process", ["--no-plots", "--parquet", "--one-process"]),
                                 ("with figures", [])):
                out = work / f"out{minutes}{len(extra)}"
                cmd = [*STABMON, "replay", str(log), "--out", str(out), "--jobs", "1", *extra]
                shutil.rmtree(out, ignore_errors=True)
                timed = run_measured(cmd, work, pss=False)
                shutil.rmtree(out, ignore_errors=True)
                r = run_measured(cmd, work)
                r["sampled_wall"], r["wall"] = r["wall"], timed["wall"]
                r["hwm_mb"] = max(r["hwm_mb"], timed["hwm_mb"])
                folder = next(out.iterdir())
                csv_mb = (folder / "cycles.csv").stat().st_size / 1e6
                pq_note = ""
                if (folder / "cycles.parquet").exists():
                    pq_mb = (folder / "cycles.parquet").stat().st_size / 1e6
                    pq_note = f"; cycles.parquet {pq_mb:.1f} MB ({csv_mb / pq_mb:.1f}x smaller)"
                print(f"{minutes:3d} min {label:<26s} {r['wall']:7.2f} s  {dur / r['wall']:6.1f}x real time  "
                      f"peak PSS {r['peak_mb']:5.0f} MB (at 1/4, 1/2, 3/4: {at(r['samples'], .25):.0f}, "
                      f"{at(r['samples'], .5):.0f}, {at(r['samples'], .75):.0f} MB; anonymous {r['anon_mb']:.0f} MB; "
                      f"VmHWM {r['hwm_mb']:.0f} MB in "
                      f"{r['processes']} process(es); that run {r['sampled_wall']:.2f} s); cycles.csv {csv_mb:.0f} MB"
                      f"{pq_note}; load {os.getloadavg()[0]:.1f}")
                results.append((minutes, label, r, dur, folder))
        for minutes, _label, _r, _dur, folder in results:
            if (folder / "cycles.parquet").exists():
                print(f"{minutes} min parquet vs csv: {compare_parquet(folder / 'cycles.csv', folder / 'cycles.parquet')}")
                break
        peaks = {(m, lab): r["peak_mb"] for m, lab, r, _, _ in results}
        anons = {(m, lab): r["anon_mb"] for m, lab, r, _, _ in results}
        speeds = {(m, lab): d / r["wall"] for m, lab, r, d, _ in results}
        if len(args.minutes) > 1:
            lo, hi = min(args.minutes), max(args.minutes)
            for lab in ("--no-plots --parquet", "  the same, --one-process", "with figures"):
                print(f"memory growth {lo} -> {hi} min ({lab}): peak PSS {peaks[(hi, lab)] - peaks[(lo, lab)]:+.0f} MB, "
                      f"its anonymous part {anons[(hi, lab)] - anons[(lo, lab)]:+.0f} MB")
        print(f"result: peak PSS max {max(peaks.values()):.0f} MB (goal < 400 MB), whole process "
              f"{min(speeds.values()):.0f}-{max(speeds.values()):.0f}x real time (goal >= 100x; "
              f"{args.minutes[-1]} min --no-plots --parquet {speeds[(args.minutes[-1], '--no-plots --parquet')]:.0f}x, "
              f"--one-process {speeds[(args.minutes[-1], '  the same, --one-process')]:.0f}x); "
              f"load average after: {os.getloadavg()[0]:.2f}")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
