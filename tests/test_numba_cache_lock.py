"""numba's on-disk cache made process-safe (monitor.numba_cache.install_cache_lock):
a cache save waits for another process's lock on the same function, and
processes compiling different signatures of one function at the same time
leave a cache from which every signature loads its own machine code."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import monitor.numba_cache as numba_cache

ROOT = Path(numba_cache.__file__).resolve().parents[1]

KERNEL = '''
import monitor.numba_cache
from numba import njit

@njit(cache=True)
def scaled(x):
    return x * 3 + 1
'''


def _env(cache: Path) -> dict[str, str]:
    return {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": f"{ROOT}{os.pathsep}{cache.parent / 'src'}"}


def _write_kernel(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir(exist_ok=True)
    (src / "lockkernel.py").write_text(KERNEL)


def test_the_lock_is_installed_on_numba_s_cache_file_class():
    from numba.core.caching import IndexDataCacheFile

    assert numba_cache.install_cache_lock()
    assert getattr(IndexDataCacheFile.save, "stabmon_cache_lock", False)
    assert getattr(IndexDataCacheFile.load, "stabmon_cache_lock", False)
    assert numba_cache.install_cache_lock()  # idempotent: not wrapped twice
    assert not getattr(IndexDataCacheFile.save.__wrapped__, "stabmon_cache_lock", False)


def test_a_save_waits_while_another_process_holds_the_lock(tmp_path):
    _write_kernel(tmp_path)
    cache = tmp_path / "cache"
    # first compile: creates the cache directory and the lock file
    run = [sys.executable, "-c", "import lockkernel; print(lockkernel.scaled(2))"]
    assert subprocess.run(run, env=_env(cache), capture_output=True, text=True, check=True).stdout.strip() == "7"
    locks = list(cache.rglob("lockkernel.scaled-*.nbi.lock"))
    assert len(locks) == 1, sorted(p.name for p in cache.rglob("*"))
    index = Path(str(locks[0])[: -len(".lock")])
    mtime = index.stat().st_mtime_ns
    fd = os.open(locks[0], os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        # a new signature (float) must be saved: the process blocks on the lock
        proc = subprocess.Popen([sys.executable, "-c", "import lockkernel; print(lockkernel.scaled(2.5))"],
                                env=_env(cache), stdout=subprocess.PIPE, text=True)
        time.sleep(3.0)
        assert proc.poll() is None, "the save did not wait for the lock"
        assert index.stat().st_mtime_ns == mtime, "the index was written while the lock was held"
    finally:
        os.close(fd)
    out, _ = proc.communicate(timeout=60)
    assert out.strip() == "8.5" and proc.returncode == 0
    assert index.stat().st_mtime_ns != mtime


def test_concurrent_compiles_of_different_signatures_leave_a_consistent_cache(tmp_path):
    _write_kernel(tmp_path)
    cache = tmp_path / "cache"
    code = textwrap.dedent('''
        import sys, numpy as np, lockkernel
        arg = {"int": 2, "float": 2.5, "f32": np.float32(2.5), "arr": np.arange(3.0), "i32arr": np.arange(3, dtype=np.int32)}[sys.argv[1]]
        r = np.asarray(lockkernel.scaled(arg))
        print(r.dtype.kind, r.tolist())
    ''')
    kinds = ["int", "float", "f32", "arr", "i32arr"] * 2
    procs = [subprocess.Popen([sys.executable, "-c", code, k], env=_env(cache), stdout=subprocess.PIPE, text=True) for k in kinds]
    for p in procs:
        p.communicate(timeout=120)
        assert p.returncode == 0
    # every signature now comes from the cache; each must be its own machine code
    expected = {"int": "i 7", "float": "f 8.5", "f32": "f 8.5", "arr": "f [1.0, 4.0, 7.0]", "i32arr": "i [1, 4, 7]"}
    for kind, want in expected.items():
        out = subprocess.run([sys.executable, "-c", code, kind], env=_env(cache), capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        assert out.stdout.strip() == want, (kind, out.stdout)
