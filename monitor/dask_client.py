"""The Dask client the builder and the replay hand their work to
(``--scheduler ADDRESS``; dask[distributed] is the optional extra ``dist``)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from monitor.errors import StabmonError


@contextlib.contextmanager
def dask_client(scheduler: Any, error: type[StabmonError] = StabmonError) -> Iterator[Any]:
    """A distributed.Client for a scheduler address, closed on exit; a Client
    passed in is used as it is and left open. ``error`` is raised (no
    traceback worth showing) when the extra is missing or the scheduler
    cannot be reached."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - optional dependency
        raise error("--scheduler needs dask[distributed] (pip install 'stabmon[dist]')") from None
    if isinstance(scheduler, Client):
        yield scheduler
        return
    try:
        client = Client(scheduler, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise error(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None
    try:
        yield client
    finally:
        client.close()
