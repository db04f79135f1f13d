"""Many logs replayed on a Dask distributed cluster (`stabmon replay
--scheduler ADDRESS`): one task per log, outputs as with ``--jobs``.

Each task gets the log's path, its output folder and expected outcome, and
the config file's path; the worker loads the config, the databases and the
region table itself (once per worker process, kept for the next tasks) and
runs :func:`monitor.replay.engine.replay_log` exactly as a local replay does,
writing the log's outputs into its folder. So the logs, the config with
everything it references, and the output folder must be reachable under the
same paths on every worker (a shared file system; a LocalCluster on one
machine always is). The result comes back without its per-cycle table; the
results are logged and returned in the order of the logs.

Needs dask[distributed] (the ``dist`` extra).
"""

from __future__ import annotations

import logging
import os
import pathlib
import threading
from collections.abc import Iterable

from monitor.errors import StabmonError

log = logging.getLogger("stabmon.replay")

__all__ = ["replay_logs_on_cluster"]

#: per worker process: config path -> (mtime, cfg, mapping, lookup)
_LOADED: dict[str, tuple] = {}
_LOADED_LOCK = threading.Lock()


def _loaded(config: str):
    """(cfg, mapping, lookup) of the config file, loaded once per process and
    again when the file changes."""
    from monitor.config.loader import load_config_and_mapping
    from monitor.runtime.core import load_region_lookup

    mtime = os.stat(config).st_mtime_ns
    with _LOADED_LOCK:
        hit = _LOADED.get(config)
        if hit is None or hit[0] != mtime:
            cfg, mapping = load_config_and_mapping(config)
            hit = (mtime, cfg, mapping, load_region_lookup(cfg))
            _LOADED[config] = hit
    return hit[1:]


def replay_task(path: str, out_dir: str | None, expected: dict | None, config: str, options: dict):
    """One log on a worker (module doc); the ReplayResult without its table.
    Its outputs are written in the worker's process (no writer process: the
    cluster fills its CPUs with tasks)."""
    from monitor.replay.engine import replay_log
    from monitor.runtime.core import build_core

    cfg, mapping, lookup = _loaded(config)
    period = cfg.bus.command_period_s
    res = replay_log(path, build_core(cfg, mapping, lookup=lookup), period_s=period,
                     fallback_delay_s=cfg.service.fallback_delay_periods * period,
                     out_dir=pathlib.Path(out_dir) if out_dir is not None else None, expected=expected,
                     plot_context={"lookup": lookup}, keep_columns=False, writer_process=False, **options)
    res.table = None
    return res


def replay_logs_on_cluster(paths: Iterable[str | pathlib.Path], scheduler, *, config: str | os.PathLike,
                           out_root: pathlib.Path | None, plots: bool = True, compiled: bool = True,
                           parquet: bool = False) -> list:
    """Replay each log as one task on the Dask scheduler at ``scheduler``
    (an address, or a distributed.Client); the ReplayResults in the order of
    ``paths``. ``config``: the config file every worker loads."""
    from monitor.dask_client import dask_client
    from monitor.replay.engine import _log_result, output_folder
    from monitor.replay.verdict import expected_path_for, load_expected

    config = str(pathlib.Path(config).resolve())
    jobs = []
    taken: set[str] = set()
    for p in paths:
        p = pathlib.Path(p).resolve()
        out_dir = output_folder(out_root.resolve(), p, taken) if out_root is not None else None
        expected_file = expected_path_for(p)
        expected = load_expected(expected_file) if expected_file is not None else None
        jobs.append((p, out_dir, expected))
    options = {"plots": plots, "compiled": compiled, "parquet": parquet}
    with dask_client(scheduler) as client:
        from distributed import as_completed

        workers = len(client.scheduler_info().get("workers", {}))
        log.info("replaying %d logs on the Dask scheduler %s (%d workers)", len(jobs), client.scheduler.address,
                 workers, extra={"fields": {"event": "replay_dask", "logs": len(jobs), "workers": workers}})
        futures = [client.submit(replay_task, str(p), str(d) if d is not None else None, e, config, options,
                                 pure=False, key=f"stabmon-replay-{i}-{p.name}") for i, (p, d, e) in enumerate(jobs)]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list = [None] * len(jobs)
        try:
            for fut in as_completed(futures):
                results[index[fut.key]] = fut.result()
                fut.release()
        except StabmonError:
            raise
        except Exception as exc:  # a worker lost, or a task that raised: name the log
            missing = [str(jobs[i][0]) for i, r in enumerate(results) if r is None]
            raise StabmonError(f"a replay task on the Dask cluster failed ({type(exc).__name__}: {exc}); "
                               f"logs not replayed: {', '.join(missing)}") from None
    for (p, out_dir, _), res in zip(jobs, results):
        _log_result(p, out_dir, res)
    return results
