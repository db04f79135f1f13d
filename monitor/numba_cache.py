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
module's cache it deletes all of that module's cache files, so numba
recompiles on the first call. The call must come before the module's first decorator
(gufuncs compile at decoration). All means also numba's library caches (the
``guf-`` wrappers of gufuncs): a wrapper left behind while its kernel is
recompiled does not match it and crashes the process. The cache directory is numba's own (``__pycache__`` next to
the file, or under ``NUMBA_CACHE_DIR``). On a read-only install nothing is
deleted and numba keeps compiling in memory as it would anyway.

:func:`install_cache_lock` (done on import of this module) closes a second
gap: numba's cache is not safe between processes. Two processes that compile
new signatures of one function at the same time both read the index, both
number their entry 1, and the last index written can name the other's machine
code: a later process then calls code compiled for other argument types and
crashes (a segmentation fault, e.g. in a tire gufunc, when a test run and a
daemon compile on a fresh checkout at the same time). The lock makes
each index-and-data save exclusive (and a load shared) per cached function,
with ``flock`` on ``<index>.lock`` beside numba's files.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import os
import re
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType

__all__ = ["drop_stale_cache", "install_cache_lock", "GUARDED"]

#: source file of each guarded module -> the dependency files it declared
GUARDED: dict[str, tuple[str, ...]] = {}

#: part of every stamp: a change of what this guard deletes re-drops once
_GUARD_VERSION = b"drop_stale_cache 3: module and library (guf-) caches, before the first decorator"


def _source(dep: ModuleType | str | Path) -> Path:
    if isinstance(dep, ModuleType):
        if dep.__file__ is None:
            raise ValueError(f"module {dep.__name__} has no source file")
        dep = dep.__file__
    return Path(dep).resolve()


def dependency_digest(dependencies: Iterable[ModuleType | str | Path]) -> str:
    """sha256 over the names and contents of the dependency files."""
    digest = hashlib.sha256(_GUARD_VERSION)
    for path in sorted({_source(d) for d in dependencies}):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def module_cache_files(cache_dir: Path, stem: str) -> list[Path]:
    """Every numba cache file (index .nbi, data .nbc) of the module ``stem``
    in ``cache_dir``: ``stem.<function>-<line>...`` and the library caches
    ``<prefix>-stem.<function>...`` (e.g. gufunc wrappers, ``guf-``)."""
    pattern = re.compile(rf"^(?:[A-Za-z0-9_]+-)?{re.escape(stem)}\..+\.nb[ci]$")
    try:
        return [f for f in cache_dir.iterdir() if pattern.match(f.name)]
    except OSError:
        return []


def cache_dir_of(module_file: str | Path) -> Path:
    """The directory numba caches ``module_file``'s functions in: under
    NUMBA_CACHE_DIR when set (numba's own sub-path for the file's folder),
    else ``__pycache__`` next to the file."""
    from numba.core import config
    from numba.core.caching import _CacheLocator

    module_file = str(Path(module_file).resolve())
    cache_dir = getattr(config, "CACHE_DIR", "")  # numba sets its config attributes at import time
    if cache_dir:
        return Path(cache_dir) / _CacheLocator.get_suitable_cache_subpath(module_file)
    return Path(module_file).parent / "__pycache__"


def drop_stale_cache(module_file: str | Path, dependencies: Iterable[ModuleType | str | Path]) -> bool:
    """Invalidate the on-disk numba cache of ``module_file`` (pass the
    module's ``__file__``) when any of ``dependencies`` (modules or source
    paths whose compiled functions the module calls) changed since the cache
    was written. Returns True when cache files were deleted.

    Call it at the top of the module, before its first decorator: a gufunc
    with explicit signatures is compiled (or loaded from the cache) when it
    is decorated, and a guard that runs after it would leave this process
    with the stale code."""
    deps = tuple(dependencies)
    module_file = Path(module_file).resolve()
    GUARDED[str(module_file)] = tuple(str(_source(d)) for d in deps)
    cache_dir = cache_dir_of(module_file)
    stem = module_file.stem
    stamp = cache_dir / f"{stem}.dependencies.sha256"
    digest = dependency_digest(deps)
    dropped = False
    try:
        if stamp.exists() and stamp.read_text() == digest:
            return False
        for f in module_cache_files(cache_dir, stem):
            f.unlink(missing_ok=True)
            dropped = True
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass  # read-only install: numba compiles in memory
    return dropped


def _under_flock(method, exclusive: bool):
    """``method(self, ...)`` of numba's IndexDataCacheFile run while holding
    ``flock`` on ``self._index_path + '.lock'`` (no lock where the cache
    directory is not writable: numba then saves nothing anyway)."""

    @functools.wraps(method)
    def locked(self, *args, **kwargs):
        try:
            os.makedirs(os.path.dirname(self._index_path), exist_ok=True)
            fd = os.open(self._index_path + ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        except OSError:
            return method(self, *args, **kwargs)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            return method(self, *args, **kwargs)
        finally:
            os.close(fd)  # releases the lock

    locked.stabmon_cache_lock = True  # type: ignore[attr-defined]  # the marker _install checks
    return locked


def install_cache_lock() -> bool:
    """Make numba's on-disk cache process-safe (module docstring); idempotent.
    Returns False when this numba has no IndexDataCacheFile of the expected
    shape (then nothing is changed)."""
    from numba.core import caching

    cls = getattr(caching, "IndexDataCacheFile", None)
    if cls is None or not all(callable(getattr(cls, name, None)) for name in ("save", "load")):
        return False
    if getattr(cls.save, "stabmon_cache_lock", False):
        return True
    cls.save = _under_flock(cls.save, exclusive=True)
    cls.load = _under_flock(cls.load, exclusive=False)
    return True


install_cache_lock()
