"""Keep numba's on-disk cache honest across files.

numba's cache (``@njit(cache=True)``) keys a compiled function on its own
source file only (modification time and size). A function that calls a
compiled function of another file has that callee compiled into it, but the
cache does not notice when the other file changes: the next process loads
the old machine code, and an edit to, say, a tire kernel silently does not
reach the vehicle integrator or the simulator's plant that call it.

:func:`drop_stale_cache` closes the gap: a module calls it once at import,
naming the source files its compiled functions call into (transitively); it
hashes them, and when the hash differs from the one stamped beside the
module's cache it deletes that module's cache files, so numba recompiles on
the first call. The cache directory is numba's own (``__pycache__`` next to
the file, or under ``NUMBA_CACHE_DIR``). On a read-only install nothing is
deleted and numba keeps compiling in memory as it would anyway.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from types import ModuleType
from typing import Iterable

__all__ = ["drop_stale_cache", "GUARDED"]

#: source file of each guarded module -> the dependency files it declared
GUARDED: dict[str, tuple[str, ...]] = {}


def _source(dep: ModuleType | str | Path) -> Path:
    return Path(dep.__file__ if isinstance(dep, ModuleType) else dep).resolve()


def dependency_digest(dependencies: Iterable[ModuleType | str | Path]) -> str:
    """sha256 over the names and contents of the dependency files."""
    digest = hashlib.sha256()
    for path in sorted({_source(d) for d in dependencies}):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def drop_stale_cache(dispatcher, dependencies: Iterable[ModuleType | str | Path]) -> bool:
    """Invalidate the on-disk cache of the module defining ``dispatcher`` (a
    ``cache=True`` numba function of that module) when any of
    ``dependencies`` (modules or source paths whose compiled functions the
    module calls) changed since the cache was written. Returns True when
    cache files were deleted. Call it at import, before the first call."""
    deps = tuple(dependencies)
    module_file = Path(dispatcher.py_func.__code__.co_filename).resolve()
    GUARDED[str(module_file)] = tuple(str(_source(d)) for d in deps)
    cache = getattr(dispatcher, "_cache", None)
    cache_dir = getattr(cache, "cache_path", None)
    if cache_dir is None:
        return False
    cache_dir = Path(cache_dir)
    stem = module_file.stem
    stamp = cache_dir / f"{stem}.dependencies.sha256"
    digest = dependency_digest(deps)
    dropped = False
    try:
        if stamp.exists() and stamp.read_text() == digest:
            return False
        for f in cache_dir.glob(f"{stem}.*.nb[ci]"):
            f.unlink(missing_ok=True)
            dropped = True
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass  # read-only install: numba compiles in memory
    return dropped
