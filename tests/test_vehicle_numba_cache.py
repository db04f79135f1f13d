"""numba's on-disk cache across files (monitor.numba_cache): an edit to a
compiled function reaches every cached function that calls it from another
file (the tire kernels from the vehicle integrator and the simulator's
plant, the slip helpers from the tire kernels)."""

from __future__ import annotations

import importlib
import os
import pkgutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

import monitor
from monitor.numba_cache import GUARDED

ROOT = Path(monitor.__file__).resolve().parents[1]
#: packages of the physics whose compiled functions call each other across files
PACKAGES = ("monitor.tires", "monitor.vehicle", "monitor.sim", "monitor.analysis")


def _modules():
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        for info in pkgutil.iter_modules(pkg.__path__):
            yield importlib.import_module(f"{pkg_name}.{info.name}")


def _cross_file_callees(dispatcher, seen=None) -> set[str]:
    """Source files (other than the dispatcher's own) of the compiled
    functions it calls, transitively."""
    seen = set() if seen is None else seen
    own = str(Path(dispatcher.py_func.__code__.co_filename).resolve())
    out = set()
    g = dispatcher.py_func.__globals__
    for name in dispatcher.py_func.__code__.co_names:
        callee = g.get(name)
        if not isinstance(callee, CPUDispatcher) or callee in seen:
            continue
        seen.add(callee)
        file = str(Path(callee.py_func.__code__.co_filename).resolve())
        if file != own:
            out.add(file)
        out |= _cross_file_callees(callee, seen) - {own}
    return out


def test_every_cached_cross_file_call_is_guarded():
    missing = []
    for mod in _modules():
        for name, obj in vars(mod).items():
            if not isinstance(obj, CPUDispatcher) or not obj._cache.__class__.__name__ == "FunctionCache":
                continue
            own = str(Path(obj.py_func.__code__.co_filename).resolve())
            if own != str(Path(mod.__file__).resolve()):
                continue  # imported from elsewhere, checked there
            need = _cross_file_callees(obj)
            have = set(GUARDED.get(own, ()))
            if need - have:
                missing.append(f"{mod.__name__}.{name}: {sorted(Path(p).name for p in need - have)}")
    assert not missing, "cached functions whose cross-file callees do not invalidate their cache: " + "; ".join(missing)


def _write(path: Path, text: str) -> None:
    path.write_text(textwrap.dedent(text))
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 2_000_000_000))  # a clearly newer mtime


def _run(pkg_dir: Path) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([str(pkg_dir), str(ROOT)])
    code = "import numpy as np, caller; print(caller.g(1.0), float(caller.gg(np.array([1.0]))[0]), caller.DROPPED)"
    out = subprocess.run([sys.executable, "-c", code],
                         capture_output=True, text=True, env=env, timeout=120, cwd=pkg_dir)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


@pytest.mark.parametrize("guarded", [False, True])
def test_an_edited_callee_reaches_the_cached_caller(tmp_path, guarded):
    """Without the guard numba serves the caller's stale machine code after
    the callee's file changed (the defect); with it the caller and its
    gufunc recompile (kernel and wrapper together: a wrapper left over from
    the old kernel crashes the process), and an unchanged dependency keeps
    the cache."""
    _write(tmp_path / "callee.py", """
        from numba import njit

        @njit(cache=True)
        def f(x):
            return x + 1.0
    """)
    guard = ("from monitor.numba_cache import drop_stale_cache\nDROPPED = drop_stale_cache(__file__, [callee])"
             if guarded else "DROPPED = None")
    _write(tmp_path / "caller.py", textwrap.dedent("""
        from numba import guvectorize, njit
        import callee
        from callee import f
    """) + guard + textwrap.dedent("""

        @njit(cache=True)
        def g(x):
            return 2.0 * f(x)

        @guvectorize(["void(float64, float64[:])"], "()->()", cache=True)
        def gg(x, out):  # a gufunc: its kernel and its wrapper (guf-) are cached apart
            out[0] = g(x)
    """))
    assert _run(tmp_path)[:2] == ["4.0", "4.0"]
    text = (tmp_path / "callee.py").read_text().replace("x + 1.0", "x + 10.0")
    _write(tmp_path / "callee.py", text)
    value, gufunc_value, dropped = _run(tmp_path)
    if guarded:
        assert (value, gufunc_value, dropped) == ("22.0", "22.0", "True")
        assert _run(tmp_path) == ["22.0", "22.0", "False"]  # unchanged since: the cache is kept
    else:
        assert (value, gufunc_value) == ("4.0", "4.0")  # numba alone: stale
