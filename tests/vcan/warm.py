"""Compile stabmon's numba functions on the host for the QEMU guest.

Under QEMU's software emulation LLVM compiles numba functions about a
hundred times slower than on the host, so a guest that finds no usable cache
spends minutes before the daemon's first cycle. numba keys its on-disk cache
on the CPU (name and features); the guest's emulated CPU differs from the
host's. Both therefore compile for numba's portable ``generic`` CPU
(``NUMBA_CPU_NAME=generic``, which also empties the feature list) into the
guest's persistent cache directory (:func:`tests.vcan.guest.state_dir`), and
the host fills that cache before each boot by running, natively, the work the
guest's processes do: a replay of a recorded drive (decoder, estimators,
region lookup, monitors) and a short simulation (the plant). A warm cache
makes this a few seconds of loading.

Command line: ``python -m tests.vcan.warm [CACHE_DIR]``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: numba settings shared by the host warm-up and the guest's processes
GUEST_NUMBA_ENV = {"NUMBA_CPU_NAME": "generic"}

#: the recorded drive replayed for the warm-up (any log of the matrix does)
WARM_LOG = ROOT / "replay" / "step_steer_65kmh_mu0.3_excitation.log.gz"


@dataclass(frozen=True)
class WarmResult:
    """What one warm-up did."""

    seconds: float  #: wall time, s
    files_before: int  #: cache files (.nbi/.nbc) before
    files_after: int  #: and after
    ok: bool
    output: str  #: the commands' output when one failed, else ""


def numba_env(cache_dir: Path) -> dict[str, str]:
    """Environment variables that make a process use the guest's numba cache."""
    return {**GUEST_NUMBA_ENV, "NUMBA_CACHE_DIR": str(cache_dir)}


def _count(cache_dir: Path) -> int:
    return sum(1 for p in cache_dir.rglob("*") if p.suffix in (".nbi", ".nbc"))


def warm_cache(cache_dir: Path, timeout_s: float = 900.0) -> WarmResult:
    """Run the warm-up commands on the host with the guest's numba settings
    (module docstring). Never raises for a failing command: the guest then
    compiles what is missing itself, only slower."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    before = _count(cache_dir)
    env = {**os.environ, **numba_env(cache_dir), "PYTHONPATH": str(ROOT)}
    started = time.monotonic()
    outputs = []
    ok = True
    with tempfile.TemporaryDirectory(prefix="stabmon-warm-") as tmp:
        commands = [
            [sys.executable, "-m", "monitor", "replay", str(WARM_LOG), "--out", tmp, "--no-plots"],
            [sys.executable, "-m", "monitor", "simulate", "step-steer", "--duration", "1.5",
             "--log", str(Path(tmp) / "warm.log")],
        ]
        for argv in commands:
            left = timeout_s - (time.monotonic() - started)
            try:
                proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True,
                                      timeout=max(left, 1.0), stdin=subprocess.DEVNULL)
            except subprocess.TimeoutExpired:
                ok = False
                outputs.append(f"$ {' '.join(argv)}\ntimed out")
                break
            if proc.returncode != 0:
                ok = False
                outputs.append(f"$ {' '.join(argv)}\nexit {proc.returncode}\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    return WarmResult(time.monotonic() - started, before, _count(cache_dir), ok, "\n".join(outputs))


def main(argv: list[str] | None = None) -> int:
    from tests.vcan import guest

    args = sys.argv[1:] if argv is None else argv
    cache_dir = Path(args[0]) if args else guest.state_dir() / "numba"
    result = warm_cache(cache_dir)
    print(f"numba cache {cache_dir}: {result.files_before} -> {result.files_after} files in {result.seconds:.1f} s")
    if not result.ok:
        print(result.output, file=sys.stderr)
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
