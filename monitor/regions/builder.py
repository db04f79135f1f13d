"""Offline builder of the region table.

Work units: one per grid point of the first three input axes (mu, vx and
the steering axis: delta_sw or u_y), holding all its conditions of the last
two (T or u_r, and b_f), so the integrator gets big batches and the units are
small enough to balance 2..N workers. Before the units, the frozen-speed
equilibria of all their conditions are found in batches of EQUILIBRIA_BATCH
(find_equilibria_of: Newton's method is vectorized, and on a unit's 60
conditions numpy's work per call would set its cost). On utilization axes
every grid node is simulated at its physical inputs
(monitor.regions.axes.physical_rows). Every
condition's result depends only on that condition (trajectories never
interact, see :mod:`monitor.regions.portrait`), so results are identical for
any number of workers, either executor, and any resume history.

Executors: in-process (workers = 1), a local process pool (default: all
cores), or an existing Dask distributed scheduler (``scheduler`` address).

Resume: completed units are appended to a partial-results file (JSON lines,
first line a header with the build fingerprint: parameter hash, settings,
builder version); ``resume=True`` reads it, drops a torn last line, refuses a
file of another build (TableError), and computes only the missing units.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import json
import multiprocessing
import os
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from monitor.config.schema import to_dict
from monitor.errors import TableError
from monitor.regions import BUILDER_VERSION
from monitor.regions.axes import AXES_BY_KIND, normalization_for, physical_rows
from monitor.regions.config import TableConfig
from monitor.regions.params import hash_params_document, model_params_document
from monitor.regions.progress import ProgressBar
from monitor.regions.region import StateGrid
from monitor.regions.table import RegionTable

if TYPE_CHECKING:
    from monitor.regions.portrait import ConditionEquilibria, ConditionSolver


@dataclass(frozen=True)
class BuildContext:
    """Everything a worker needs (picklable): the model parameters and the
    table settings. config_dir resolves relative .tir paths."""

    vehicle: object
    driveline: object
    tires: object
    table: TableConfig
    config_dir: str | None = None

    def params_document(self) -> dict:
        return model_params_document(self.vehicle, self.driveline, self.tires, self.config_dir)

    def settings_document(self) -> dict:
        return {
            "grid": to_dict(self.table.grid),
            "classification": to_dict(self.table.classification),
            "builder": to_dict(self.table.builder),
        }

    def fingerprint(self) -> str:
        doc = {
            "params_hash": hash_params_document(self.params_document()),
            "settings": self.settings_document(),
            "builder_version": BUILDER_VERSION,
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


@dataclass(frozen=True)
class WorkUnit:
    """One (mu, vx, steer) grid point: ``index`` its position in unit order,
    ``flat`` the flat indices (into the input grid) of its conditions and
    ``inputs`` their (mu, vx [m/s], steer [rad], T [Nm], b_f) rows;
    ``equilibria`` their equilibria when found beforehand (find_equilibria_of)."""

    index: int
    flat: np.ndarray
    inputs: np.ndarray
    equilibria: ConditionEquilibria | None = None


@dataclass
class UnitResult:
    """Per condition of a unit: region masks (n, n_beta, n_r), status codes,
    stable equilibrium (n, 2) [rad, rad/s] and trajectories simulated."""

    index: int
    flat: np.ndarray
    masks: np.ndarray
    status: np.ndarray
    equilibrium: np.ndarray
    n_simulated: np.ndarray

    def to_json(self) -> str:
        packed = np.packbits(self.masks.reshape(-1))
        body = {
            "unit": int(self.index),
            "flat": self.flat.tolist(),
            "status": self.status.astype(int).tolist(),
            "eq": [[None if not np.isfinite(v) else float(v) for v in row] for row in self.equilibrium],
            "n_sim": self.n_simulated.astype(int).tolist(),
            "masks": base64.b64encode(packed.tobytes()).decode(),
        }
        text = json.dumps(body, sort_keys=True, separators=(",", ":"))
        return json.dumps({"crc": zlib.crc32(text.encode()), "body": body}, sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, line: str, state_shape: tuple[int, int]) -> UnitResult:
        rec = json.loads(line)
        body = rec["body"]
        text = json.dumps(body, sort_keys=True, separators=(",", ":"))
        if zlib.crc32(text.encode()) != rec["crc"]:
            raise ValueError("CRC mismatch")
        flat = np.asarray(body["flat"], np.int64)
        n = flat.size
        bits = np.frombuffer(base64.b64decode(body["masks"]), np.uint8)
        masks = np.unpackbits(bits, count=n * state_shape[0] * state_shape[1]).astype(bool).reshape(n, *state_shape)
        eq = np.array([[np.nan if v is None else v for v in row] for row in body["eq"]], float).reshape(n, 2)
        return cls(int(body["unit"]), flat, masks, np.asarray(body["status"], np.int8), eq, np.asarray(body["n_sim"], np.int32))


def input_grid(table_cfg: TableConfig) -> tuple[dict[str, np.ndarray], tuple[int, ...]]:
    """The grid's input axes in SI (table order) and the input shape."""
    axes = table_cfg.grid.input_axes_si()
    return axes, tuple(axes[n].size for n in AXES_BY_KIND[table_cfg.grid.axes])


def state_grid(table_cfg: TableConfig) -> StateGrid:
    beta, r = table_cfg.grid.state_axes_si()
    return StateGrid(beta, r)


def make_units(table_cfg: TableConfig, vehicle=None) -> list[WorkUnit]:
    """Work units in a fixed order (module docstring); their ``inputs`` are
    the physical rows (mu, vx, steer_wheel, T, b_f) of the grid nodes
    (utilization axes converted with ``vehicle``'s normalization)."""
    kind = table_cfg.grid.axes
    axes, shape = input_grid(table_cfg)
    flat = np.arange(int(np.prod(shape))).reshape(shape[0] * shape[1] * shape[2], shape[3] * shape[4])
    mesh = np.meshgrid(*(axes[n] for n in AXES_BY_KIND[kind]), indexing="ij")
    rows = np.stack([m.reshape(-1) for m in mesh], axis=1)
    if kind == "utilization":
        if vehicle is None:
            raise ValueError("utilization axes need the vehicle parameters")
        rows = physical_rows(kind, normalization_for(vehicle), rows)
    return [WorkUnit(i, f, rows[f]) for i, f in enumerate(flat)]


# ----------------------------------------------------------------- workers
_SOLVER_CACHE: dict[str, ConditionSolver] = {}
#: conditions per batch of the equilibrium solve (find_equilibria_of): large enough that numpy's work per
#: call no longer dominates, small enough to spread over the workers
EQUILIBRIA_BATCH = 2048


def _solver(ctx: BuildContext) -> ConditionSolver:
    """The condition solver of ``ctx`` (model, compiled kernels), built once per process."""
    from monitor.regions.portrait import ConditionSolver

    key = ctx.fingerprint()
    solver = _SOLVER_CACHE.get(key)
    if solver is None:
        solver = ConditionSolver.from_context(ctx)
        _SOLVER_CACHE.clear()
        _SOLVER_CACHE[key] = solver
    return solver


def solve_unit(ctx: BuildContext, unit: WorkUnit) -> UnitResult:
    """Classify every condition of a unit (runs in a worker)."""
    res = _solver(ctx).solve(unit.inputs, equilibria=unit.equilibria)
    return UnitResult(unit.index, unit.flat, res.masks, res.status, res.equilibrium, res.n_simulated)


def equilibria_batch(ctx: BuildContext, rows: np.ndarray) -> ConditionEquilibria:
    """ConditionSolver.condition_equilibria of condition rows (runs in a worker)."""
    return _solver(ctx).condition_equilibria(rows)


def find_equilibria_of(ctx: BuildContext, units: list[WorkUnit], workers: int = 1, scheduler=None) -> list[WorkUnit]:
    """The units with their conditions' equilibria found beforehand, in
    batches of EQUILIBRIA_BATCH conditions over the same executor as the
    units (a condition's equilibria do not depend on the batch it is in, so
    the regions are the same as when each unit finds its own)."""
    if not units:
        return units
    rows = np.concatenate([u.inputs for u in units])
    bounds = list(range(0, rows.shape[0], EQUILIBRIA_BATCH)) + [rows.shape[0]]
    chunks = [rows[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    if scheduler is not None:
        from monitor.dask_client import dask_client

        with dask_client(scheduler, TableError) as client:
            ctx_future = client.scatter(ctx, broadcast=True)
            parts = client.gather([client.submit(equilibria_batch, ctx_future, c, pure=False) for c in chunks])
    elif workers <= 1 or len(chunks) == 1:
        parts = [equilibria_batch(ctx, c) for c in chunks]
    else:
        mp = multiprocessing.get_context("spawn")
        with mp.Pool(processes=min(workers, len(chunks)), initializer=_init_worker, initargs=(ctx,)) as pool:
            parts = pool.map(_equilibria_in_worker, chunks, chunksize=1)
    from monitor.regions.portrait import ConditionEquilibria

    whole = ConditionEquilibria.concatenate(parts)
    out, k0 = [], 0
    for u in units:
        n = u.inputs.shape[0]
        out.append(dataclasses.replace(u, equilibria=whole.take(np.arange(k0, k0 + n))))
        k0 += n
    return out


_WORKER_CTX: list[BuildContext] = []


def _init_worker(ctx: BuildContext) -> None:
    _WORKER_CTX[:] = [ctx]
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def _solve_in_worker(unit: WorkUnit) -> UnitResult:
    return solve_unit(_WORKER_CTX[0], unit)


def _equilibria_in_worker(rows: np.ndarray) -> ConditionEquilibria:
    return equilibria_batch(_WORKER_CTX[0], rows)


def _run_local(ctx: BuildContext, units: list[WorkUnit], workers: int) -> Iterator[UnitResult]:
    if workers <= 1:
        for u in units:
            yield solve_unit(ctx, u)
        return
    mp = multiprocessing.get_context("spawn")
    pool = mp.Pool(processes=workers, initializer=_init_worker, initargs=(ctx,))
    try:
        yield from pool.imap_unordered(_solve_in_worker, units, chunksize=1)
        pool.close()
    except BaseException:
        pool.terminate()  # interrupted (Ctrl-C, SIGTERM, error): stop the workers now
        raise
    finally:
        pool.join()


def _run_dask(ctx: BuildContext, units: list[WorkUnit], scheduler) -> Iterator[UnitResult]:
    from monitor.dask_client import dask_client

    with dask_client(scheduler, TableError) as client:
        from distributed import as_completed

        ctx_future = client.scatter(ctx, broadcast=True)
        tag = ctx.fingerprint()[:12]
        futures = [client.submit(solve_unit, ctx_future, u, key=f"stabmon-unit-{tag}-{u.index}", pure=False) for u in units]
        for fut in as_completed(futures):
            yield fut.result()
            fut.release()


# ------------------------------------------------------------- partial file
class PartialResults:
    """Append-only JSON-lines file of finished units (module docstring)."""

    def __init__(self, path: str | os.PathLike, fingerprint: str, state_shape: tuple[int, int], resume: bool):
        self.path = Path(path)
        self.fingerprint = fingerprint
        self.records: list[UnitResult] = []
        header = json.dumps({"kind": "stabmon-partial-table", "fingerprint": fingerprint})
        if resume and self.path.exists():
            lines = self.path.read_text().split("\n")
            try:
                head = json.loads(lines[0])
            except (ValueError, IndexError):
                raise TableError(f"{self.path}: not a partial-results file of stabmon build-table") from None
            if head.get("kind") != "stabmon-partial-table":
                raise TableError(f"{self.path}: not a partial-results file of stabmon build-table")
            if head.get("fingerprint") != fingerprint:
                raise TableError(
                    f"{self.path}: partial results of another build (different parameters, grid, settings or builder "
                    "version); delete it or build without --resume"
                )
            for line in lines[1:]:
                if not line.strip():
                    continue
                try:
                    self.records.append(UnitResult.from_json(line, state_shape))
                except (ValueError, KeyError, TypeError):
                    continue  # torn or damaged line: that unit is recomputed
            # rewrite clean (drops a torn tail so appends start on a fresh line)
            tmp = self.path.with_name(self.path.name + ".tmp")
            tmp.write_text("\n".join([header] + [r.to_json() for r in self.records]) + "\n")
            os.replace(tmp, self.path)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text(header + "\n")
        self._fh = open(self.path, "a")

    def append(self, res: UnitResult) -> None:
        self._fh.write(res.to_json() + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


# ------------------------------------------------------------------ builder
@dataclass
class BuildReport:
    table: RegionTable
    units_total: int
    units_resumed: int
    seconds: float
    trajectories: int = field(default=0)


def build_table(
    ctx: BuildContext,
    *,
    workers: int | None = None,
    scheduler=None,
    partial_path: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool = True,
    on_unit: Callable[[UnitResult], None] | None = None,
) -> BuildReport:
    """Build the table of ``ctx`` (module docstring). workers: local processes
    (default all cores; 1 = in this process); scheduler: a Dask scheduler
    address (or Client) instead of local processes."""
    import time

    t0 = time.monotonic()
    axes, shape = input_grid(ctx.table)
    grid = state_grid(ctx.table)
    units = make_units(ctx.table, ctx.vehicle)
    n_cond = int(np.prod(shape))
    masks = np.zeros((n_cond, *grid.shape), bool)
    status = np.zeros(n_cond, np.int8)
    equilibrium = np.full((n_cond, 2), np.nan)
    n_sim = np.zeros(n_cond, np.int32)
    have = np.zeros(len(units), bool)

    def store(res: UnitResult) -> None:
        masks[res.flat] = res.masks
        status[res.flat] = res.status
        equilibrium[res.flat] = res.equilibrium
        n_sim[res.flat] = res.n_simulated
        have[res.index] = True

    partial = None
    if partial_path is not None:
        partial = PartialResults(partial_path, ctx.fingerprint(), grid.shape, resume)
        for rec in partial.records:
            if 0 <= rec.index < len(units) and np.array_equal(rec.flat, units[rec.index].flat):
                store(rec)
    resumed = int(have.sum())
    todo = [u for u in units if not have[u.index]]
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    bar = ProgressBar(n_cond, already=sum(u.flat.size for u in units if have[u.index]), enabled=progress)
    try:
        todo = find_equilibria_of(ctx, todo, n_workers, scheduler)  # (the bar's clock runs through it)
        if scheduler is not None:
            stream = _run_dask(ctx, todo, scheduler)
        else:
            stream = _run_local(ctx, todo, n_workers)
        for res in stream:
            store(res)
            if partial is not None:
                partial.append(res)
            if on_unit is not None:
                on_unit(res)
            bar.update(res.flat.size)
    finally:
        bar.close()
        if partial is not None:
            partial.close()
    table = RegionTable(
        axes=axes,
        grid=grid,
        masks=masks.reshape(*shape, *grid.shape),
        status=status.reshape(shape),
        equilibrium=equilibrium.reshape(*shape, 2),
        n_simulated=n_sim.reshape(shape),
        params=ctx.params_document(),
        params_hash=hash_params_document(ctx.params_document()),
        settings=ctx.settings_document(),
        builder_version=BUILDER_VERSION,
        kind=ctx.table.grid.axes,
        normalization=normalization_for(ctx.vehicle) if ctx.table.grid.axes == "utilization" else None,
        state_scaling=ctx.table.grid.state_scaling,
        state_reference_speed_mps=ctx.table.grid.state_reference_speed_kmh / 3.6,
        state_speed_floor_mps=ctx.table.grid.state_speed_floor_kmh / 3.6,
    )
    table.validate("built table")
    return BuildReport(table, len(units), resumed, time.monotonic() - t0, int(n_sim.sum()))
