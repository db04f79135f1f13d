"""The stability-region table file.

One ``.npz`` file (numpy zip, no pickled objects) holding

* the input axes in SI units, in the order of the table's axis kind
  (:mod:`monitor.regions.axes`): ``excitation`` (mu [-], vx [m/s],
  steering-wheel angle >= 0 [rad], excitation torque T [Nm], front bias b_f
  [-]) or ``utilization`` (mu, vx, lateral utilization u_y [-], rear
  utilization u_r [-], b_f), and the initial-state grid (beta [rad],
  r [rad/s]);
* the regions, one boolean (beta0, r0) grid per input combination, bit-packed
  (``numpy.packbits``) with their shape; only delta_sw >= 0 is stored, the
  negative half is the point reflection;
* per condition: a status code (:data:`STATUS_SIMULATED`,
  :data:`STATUS_NO_STABLE_EQUILIBRIUM`), the stable equilibrium (beta_eq [rad],
  r_eq [rad/s], NaN where none) and the number of trajectories simulated;
* ``node_distance`` (format version 2): every region's signed node distance
  field as the run-time lookup uses it (int16 fixed point,
  :func:`monitor.regions.region.node_signed_distance_fixed`), computed once
  when the table is written so that a daemon does not spend seconds (minutes
  on an emulated CPU) recomputing it at every start; checked on load against
  the regions (inside nodes >= 0, outside nodes < 0). Version 1 files, without
  it, are still read: the lookup then computes the field itself;
* ``meta_json``: the vehicle/driveline/tire parameters the table was built
  from and their SHA-256 (:func:`monitor.regions.params.model_params_hash`),
  the grid, classification and builder settings, the builder version, and
  (format version 3) the axis kind with its normalization constants and the
  state scaling (``state_scaling``: how a condition's initial-state grid is
  the stored one scaled with its mu and speed, :data:`STATE_SCALINGS`, with
  ``state_reference_speed_mps`` and ``state_speed_floor_mps`` for ``mu_speed``; ``none``, and absent in
  older files, when the stored grid holds at every condition). Format
  version 4 has the utilization axes with front utilization (u_f) as the
  fifth axis and load transfer in u_r and u_f (:mod:`monitor.regions.axes`);
  a version 3 file on utilization axes (front bias as the fifth axis) must
  be rebuilt;
* ``content_sha256``: SHA-256 over every other entry, so truncation or any
  edit is detected on load.

:func:`load_table` validates all of it and raises :class:`TableError` with the
file name and what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

import monitor.numba_cache  # noqa: F401  (process-safe on-disk cache before anything compiles)
from monitor.errors import TableError
from monitor.regions.axes import AXES_BY_KIND, KINDS, NORMALIZATION_KEYS
from monitor.regions.region import Region, StateGrid

log = logging.getLogger(__name__)

FORMAT_NAME = "stabmon-region-table"
FORMAT_VERSION = 4
#: versions load_table reads (1: without the stored node distances; 1 and 2:
#: excitation axes only; 3: excitation axes, its utilization axes are not read)
READABLE_VERSIONS = (1, 2, 3, 4)
#: state scalings (monitor.regions.config.RegionGrid.state_scaling) as the exponents
#: (a, p) of :func:`state_scale`
STATE_SCALINGS = {"none": (0, 0), "mu": (1, 0), "mu_speed": (1, 1)}


@numba.njit(cache=True, nogil=True)
def state_scale(a, p, v_ref, v_floor, mu, vx):  # pragma: no cover - compiled
    """(k_beta, k_r) = (mu^a, mu^a (v_ref / max(vx, v_floor))^p): a condition
    at friction mu and speed vx [m/s] has the stored initial-state grid times
    these, and a state (beta, r) there is (beta / k_beta, r / k_r) on the
    stored grid (scalars or arrays; the one rule of the builder, the table
    and the lookup)."""
    kb = mu ** a
    return kb, kb * (v_ref / np.maximum(vx, v_floor)) ** p

#: the excitation kind's axis order (names of the SI input axes)
INPUT_AXES = AXES_BY_KIND["excitation"]

#: the region was classified by simulating initial states
STATUS_SIMULATED = 0
#: no stable equilibrium exists at these inputs: the region is empty
STATUS_NO_STABLE_EQUILIBRIUM = 1
STATUS_NAMES = {STATUS_SIMULATED: "simulated", STATUS_NO_STABLE_EQUILIBRIUM: "no stable equilibrium"}

_STATE_KEYS = (
    "state_beta_rad",
    "state_r_radps",
    "regions_packed",
    "regions_shape",
    "status",
    "equilibrium",
    "n_simulated",
)
_HEADER_KEYS = ("format", "format_version", "meta_json", "content_sha256")


def _array_keys(fmt_version: int, kind: str) -> tuple[str, ...]:
    """Array entries of a file (the content hash covers exactly these)."""
    keys = (*(f"axis_{n}" for n in AXES_BY_KIND[kind]), *_STATE_KEYS)
    return keys if fmt_version < 2 else (*keys, "node_distance")


@dataclass(frozen=True, eq=False)
class RegionTable:
    """Regions over the input grid (module docstring). ``masks`` has shape
    (*input_shape, n_beta, n_r); ``status``, ``n_simulated`` the input shape;
    ``equilibrium`` (*input_shape, 2). ``node_distance``: the regions'
    int16 node distance fields (same shape as ``masks``), None until
    :meth:`node_distance_fixed` computes them (tables read from version 1
    files, tables made in memory). ``masks`` None with ``node_distance``
    given (load_table): the regions are the distance fields' signs (inside
    nodes >= 0), made on the first read of ``masks``, so that a lookup,
    which reads the distances only, does not hold them twice."""

    axes: dict[str, np.ndarray]
    grid: StateGrid
    masks: np.ndarray  #: None to the constructor: the signs of node_distance (class doc)
    status: np.ndarray
    equilibrium: np.ndarray
    n_simulated: np.ndarray
    params: dict
    params_hash: str
    settings: dict
    builder_version: str
    node_distance: np.ndarray | None = None
    kind: str = "excitation"  #: axis kind (monitor.regions.axes)
    normalization: dict | None = None  #: the utilization axes' constants (None for excitation axes)
    state_scaling: str = "none"  #: how a condition's state grid follows mu and speed (:data:`STATE_SCALINGS`)
    state_reference_speed_mps: float = 0.0  #: v_ref of state scaling mu_speed [m/s]
    state_speed_floor_mps: float = 0.0  #: below this speed r scales as at it (state scaling mu_speed) [m/s]

    def __post_init__(self) -> None:
        if self.masks is None:
            if self.node_distance is None:
                raise ValueError("RegionTable: masks None needs the node distance fields")
            object.__delattr__(self, "masks")  # read through __getattr__

    def __getattr__(self, name: str):
        # reached only for attributes not set: ``masks`` of a table holding the distance fields alone
        d = object.__getattribute__(self, "__dict__")
        if name != "masks" or (d.get("node_distance") is None and "_fields" not in d):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        masks = self.node_distance_fixed() >= 0
        object.__setattr__(self, "masks", masks)
        return masks

    @property
    def masks_held(self) -> bool:
        """False while ``masks`` has not been made from the distance fields (class doc)."""
        return "masks" in self.__dict__

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Names of the input axes in table order."""
        return AXES_BY_KIND[self.kind]

    def node_distance_fixed(self) -> np.ndarray:
        """The regions' node distance fields, int16 fixed point
        (:func:`~monitor.regions.region.node_signed_distance_fixed`, in units of
        1/SD_SCALE of the normalized state grid), computed on first use when
        the table does not hold them; after :meth:`distance_fields` expanded
        from those (a new array each call)."""
        if self.node_distance is None:
            packed = self.__dict__.get("_fields")
            if packed is not None:
                rows, fields = packed
                return fields[rows]
            from monitor.regions.region import node_signed_distance_fixed

            object.__setattr__(self, "node_distance", node_signed_distance_fixed(self.masks, self.grid))
        assert self.node_distance is not None
        return self.node_distance

    def distance_fields(self) -> tuple[np.ndarray, np.ndarray]:
        """The node distance fields with the all-outside one stored once:
        (rows, fields), ``rows`` int32 of the input shape indexing ``fields``
        int16 (n, n_beta, n_r), so that fields[rows[index]] is
        node_distance_fixed()[index]. Every condition without a region has
        the same field (each node FAR_OUTSIDE away), a third of the default
        table's conditions: the region lookup holds this form. The first call
        makes it and lets go of the full array (:meth:`node_distance_fixed`
        expands it again, for figures and saving)."""
        packed = self.__dict__.get("_fields")
        if packed is None:
            from monitor.regions.region import FAR_OUTSIDE, SD_SCALE

            full = self.node_distance_fixed()
            nb, nr = self.grid.shape
            flat = full.reshape(-1, nb * nr)
            far = np.int16(-round(FAR_OUTSIDE * SD_SCALE))  # the fixed-point distance of a node far outside
            outside = np.empty(flat.shape[0], bool)
            for k in range(0, flat.shape[0], 1024):  # a thousand conditions at a time (memory)
                outside[k:k + 1024] = (flat[k:k + 1024] == far).all(axis=1)
            keep = np.flatnonzero(~outside)
            rows = np.zeros(flat.shape[0], np.int32)  # field 0: the all-outside one
            rows[keep] = np.arange(1, keep.size + 1, dtype=np.int32)
            fields = np.empty((keep.size + 1, nb, nr), np.int16)
            fields[0] = far
            np.take(full.reshape(-1, nb, nr), keep, axis=0, out=fields[1:], mode="clip")  # no temporary copy
            packed = (rows.reshape(self.input_shape), fields)
            object.__setattr__(self, "_fields", packed)
            object.__setattr__(self, "node_distance", None)
        return packed

    @property
    def input_shape(self) -> tuple[int, ...]:
        return tuple(self.axes[n].size for n in self.axis_names)

    def state_factors(self, mu, vx):
        """(k_beta, k_r) of conditions or queries at (mu, vx) (:func:`state_scale`)."""
        a, p = STATE_SCALINGS[self.state_scaling]
        return state_scale(a, p, self.state_reference_speed_mps, self.state_speed_floor_mps, mu, vx)

    def state_grid_at(self, mu: float, vx: float) -> StateGrid:
        """The initial-state grid of conditions at friction mu and speed vx
        [m/s] (physical units): ``grid`` scaled by :meth:`state_factors`."""
        kb, kr = self.state_factors(float(mu), float(vx))
        g = self.grid
        return StateGrid(g.beta_rad * kb, g.r_radps * kr, g.beta_scale_rad * kb, g.r_scale_radps * kr)

    def region(self, index: tuple[int, ...]) -> Region:
        """The stored region at a full input index (steer >= 0), on that
        condition's own state grid (physical units)."""
        index = tuple(index)
        return Region(self.state_grid_at(float(self.axes["mu"][index[0]]), float(self.axes["vx_mps"][index[1]])),
                      self.masks[index])

    def physical_area_fraction(self) -> np.ndarray:
        """Conservative region area of every condition over the area of the
        stored state grid [-]: :meth:`area_fraction` times k_beta k_r of the
        condition (its own grid is the stored one scaled by them)."""
        area = self.area_fraction()
        mu = np.asarray(self.axes["mu"], float).reshape(-1, 1)
        vx = np.asarray(self.axes["vx_mps"], float).reshape(1, -1)
        kb, kr = self.state_factors(mu * np.ones_like(vx), vx * np.ones_like(mu))
        return area * (kb * kr).reshape(*(kb * kr).shape, *([1] * (area.ndim - 2)))

    def area_fraction(self) -> np.ndarray:
        """Conservative region area / grid area for every condition [-]."""
        m = self.masks
        cells = m[..., :-1, :-1] & m[..., 1:, :-1] & m[..., :-1, 1:] & m[..., 1:, 1:]
        return cells.mean(axis=(-2, -1))

    def validate(self, source: str = "table") -> None:
        """Consistency of shapes, dtypes, axes, status (raises TableError)."""
        if self.kind not in KINDS:
            raise TableError(f"{source}: unknown axis kind {self.kind!r} (expected one of {', '.join(KINDS)})")
        if self.state_scaling not in STATE_SCALINGS:
            raise TableError(f"{source}: unknown state scaling {self.state_scaling!r} "
                             f"(expected one of {', '.join(STATE_SCALINGS)})")
        missing = [n for n in self.axis_names if n not in self.axes]
        if missing:
            raise TableError(f"{source}: {self.kind} axes missing: {', '.join(missing)}")
        shp = self.input_shape
        for n in self.axis_names:
            ax = self.axes[n]
            if ax.ndim != 1 or ax.size < 1 or not np.all(np.isfinite(ax)) or np.any(np.diff(ax) <= 0):
                raise TableError(f"{source}: axis {n} must be a strictly increasing finite list of >= 1 values")
        first = self.axis_names[2]
        if self.axes[first][0] < 0:
            raise TableError(f"{source}: axis {first} must be >= 0 (negative steering is the point reflection)")
        if self.kind == "utilization":
            norm = self.normalization or {}
            bad = [k for k in NORMALIZATION_KEYS if not (isinstance(norm.get(k), (int, float)) and np.isfinite(norm[k])
                                                         and norm[k] >= 0)]
            if bad or not (norm["steering_ratio"] > 0 and norm["wheelbase_m"] > 0 and norm["rear_capacity_nm_per_mu"] > 0
                           and norm["g_mps2"] > 0):
                raise TableError(f"{source}: utilization axes need positive normalization constants "
                                 f"{', '.join(NORMALIZATION_KEYS)}")
            if self.axes["rear_utilization"][0] < 0 or self.axes["front_utilization"][0] < 0:
                raise TableError(f"{source}: rear_utilization and front_utilization must be >= 0")
        if self.state_scaling == "mu_speed" and not (np.isfinite(self.state_reference_speed_mps)
                                                      and self.state_reference_speed_mps > 0):
            raise TableError(f"{source}: state scaling mu_speed needs a positive state_reference_speed_mps")
        held = self.masks_held
        shape = (*shp, *self.grid.shape)
        if held and (self.masks.shape != shape or self.masks.dtype != bool):
            raise TableError(f"{source}: regions have shape {self.masks.shape}, expected {shape}")
        if self.status.shape != shp or self.n_simulated.shape != shp or self.equilibrium.shape != (*shp, 2):
            raise TableError(f"{source}: per-condition arrays do not match the input grid {shp}")
        if not np.isin(self.status, list(STATUS_NAMES)).all():
            raise TableError(f"{source}: unknown status codes {sorted(set(np.unique(self.status)) - set(STATUS_NAMES))}")
        empty_status = self.status == STATUS_NO_STABLE_EQUILIBRIUM
        if held and self.masks[empty_status].any():
            raise TableError(f"{source}: a condition without stable equilibrium has a non-empty region")
        if self.node_distance is not None or "_fields" in self.__dict__:
            sd = self.node_distance_fixed()
            if sd.shape != shape or sd.dtype != np.int16:
                raise TableError(
                    f"{source}: node distances have shape {sd.shape} and type {sd.dtype}, "
                    f"expected {shape} int16"
                )
            if held and not np.array_equal(sd >= 0, self.masks):
                raise TableError(f"{source}: node distances disagree with the regions (sign differs from membership)")
        if not held:  # the regions are the distances' signs; a thousand conditions at a time (memory)
            rows = self.node_distance_fixed().reshape(-1, self.grid.beta_rad.size * self.grid.r_radps.size)
            idx = np.flatnonzero(empty_status.reshape(-1))
            if any(bool((rows[idx[k:k + 1024]] >= 0).any()) for k in range(0, idx.size, 1024)):
                raise TableError(f"{source}: a condition without stable equilibrium has a non-empty region")


def _canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _kind_of(fmt_version: int, meta_json: str) -> str:
    """The axis kind a file declares (versions before 3: excitation); ValueError when unreadable."""
    if fmt_version < 3:
        return "excitation"
    meta = json.loads(meta_json)
    if not isinstance(meta, dict):
        raise ValueError("meta_json is not an object")
    return str(meta.get("axis_kind", "excitation"))


def _content_hash(arrays: dict[str, np.ndarray], fmt: str, fmt_version: int, meta_json: str) -> str:
    keys = _array_keys(fmt_version, _kind_of(fmt_version, meta_json))
    h = hashlib.sha256()
    h.update(f"{fmt}\0{fmt_version}\0".encode())
    for key in keys:
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.data)  # the array's bytes through its buffer (tobytes() would copy them)
    h.update(meta_json.encode())
    return h.hexdigest()


def save_table(table: RegionTable, path: str | os.PathLike) -> None:
    """Write the table (compressed npz, written to a temporary file first and
    renamed, so an interrupted save never leaves a half file under ``path``)."""
    table.node_distance_fixed()
    table.validate(str(path))
    arrays: dict[str, np.ndarray] = {f"axis_{n}": np.asarray(table.axes[n], np.float64) for n in table.axis_names}
    arrays["state_beta_rad"] = table.grid.beta_rad.astype(np.float64)
    arrays["state_r_radps"] = table.grid.r_radps.astype(np.float64)
    arrays["regions_packed"] = np.packbits(table.masks.reshape(-1))
    arrays["regions_shape"] = np.asarray(table.masks.shape, np.int64)
    arrays["status"] = table.status.astype(np.int8)
    arrays["equilibrium"] = table.equilibrium.astype(np.float64)
    arrays["n_simulated"] = table.n_simulated.astype(np.int32)
    arrays["node_distance"] = table.node_distance_fixed()
    meta = {
        "params": table.params,
        "params_hash": table.params_hash,
        "settings": table.settings,
        "builder_version": table.builder_version,
        "state_scales": [table.grid.beta_scale_rad, table.grid.r_scale_radps],
        "axis_kind": table.kind,
        "normalization": table.normalization,
        "state_scaling": table.state_scaling,
        "state_reference_speed_mps": table.state_reference_speed_mps,
        "state_speed_floor_mps": table.state_speed_floor_mps,
    }
    meta_json = _canonical_json(meta)
    digest = _content_hash(arrays, FORMAT_NAME, FORMAT_VERSION, meta_json)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    payload: dict[str, np.ndarray] = {
        "format": np.array(FORMAT_NAME),
        "format_version": np.array(FORMAT_VERSION, np.int64),
        "meta_json": np.array(meta_json),
        "content_sha256": np.array(digest),
        **arrays,
    }
    np.savez_compressed(tmp, **payload)  # type: ignore[arg-type]  # numpy's stub types **kwds as its keyword flags
    os.replace(tmp, path)


def _check_signs(src: str, node_distance: np.ndarray, packed: np.ndarray, chunk: int = 1 << 22) -> None:
    """TableError unless the flat distance fields are >= 0 exactly at the
    regions' bits (``packed``, numpy.packbits order), compared a chunk of
    ``chunk`` (a multiple of 8) nodes at a time."""
    n = node_distance.size
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        bits = np.unpackbits(packed[a // 8:(b + 7) // 8], count=b - a).view(bool)
        if not np.array_equal(node_distance[a:b] >= 0, bits):
            raise TableError(f"{src}: node distances disagree with the regions (sign differs from membership)")


def load_table(
    path: str | os.PathLike,
    *,
    expected_params_hash: str | None = None,
    allow_hash_mismatch: bool = False,
) -> RegionTable:
    """Read and validate a table file.

    Raises TableError when the file is missing, not a table, truncated,
    tampered (content hash), internally inconsistent, or built for other
    parameters than ``expected_params_hash`` (unless ``allow_hash_mismatch``,
    which only logs a warning)."""
    src = str(path)
    if not Path(path).is_file():
        raise TableError(f"{src}: region table file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _HEADER_KEYS if k not in z.files]
            if missing:
                raise TableError(f"{src}: not a complete region table (missing {', '.join(missing)})")
            raw = {k: z[k] for k in z.files}
    except TableError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, zipfile.LargeZipFile) as exc:
        raise TableError(f"{src}: cannot read the region table (truncated or not an npz file: {exc})") from None
    except Exception as exc:  # zlib errors and the like from a corrupted member
        raise TableError(f"{src}: cannot read the region table (corrupted: {type(exc).__name__}: {exc})") from None

    try:
        fmt = str(raw["format"][()])
        fmt_version = int(raw["format_version"][()])
        meta_json = str(raw["meta_json"][()])
        digest = str(raw["content_sha256"][()])
    except (TypeError, ValueError) as exc:
        raise TableError(f"{src}: malformed header entries ({exc})") from None
    if fmt != FORMAT_NAME:
        raise TableError(f"{src}: format is {fmt!r}, expected {FORMAT_NAME!r}")
    if fmt_version not in READABLE_VERSIONS:
        raise TableError(
            f"{src}: format version {fmt_version}, this stabmon reads versions "
            f"{', '.join(map(str, READABLE_VERSIONS))}; rebuild the table"
        )
    try:
        kind = _kind_of(fmt_version, meta_json)
    except ValueError as exc:
        raise TableError(f"{src}: malformed meta_json ({exc})") from None
    if kind not in KINDS:
        raise TableError(f"{src}: unknown axis kind {kind!r} (expected one of {', '.join(KINDS)})")
    if kind == "utilization" and fmt_version < 4:
        raise TableError(f"{src}: format version {fmt_version} utilization axes (front bias as the fifth axis) "
                         "are not read; rebuild the table with `stabmon build-table`")
    keys = _array_keys(fmt_version, kind)
    missing = [k for k in keys if k not in raw]
    if missing:
        raise TableError(f"{src}: not a complete region table (missing {', '.join(missing)})")
    if _content_hash(raw, fmt, fmt_version, meta_json) != digest:
        raise TableError(f"{src}: content hash mismatch: the file is corrupted or was modified after it was built")
    try:
        meta = json.loads(meta_json)
        params = meta["params"]
        params_hash = str(meta["params_hash"])
        settings = meta["settings"]
        builder_version = str(meta["builder_version"])
        beta_scale, r_scale = (float(v) for v in meta["state_scales"])
        normalization = meta.get("normalization") if kind == "utilization" else None
        state_scaling = str(meta.get("state_scaling", "none"))
        v_ref = float(meta.get("state_reference_speed_mps", 0.0))
        v_floor = float(meta.get("state_speed_floor_mps", 0.0))
    except (ValueError, KeyError, TypeError) as exc:
        raise TableError(f"{src}: malformed meta_json ({exc})") from None

    from monitor.regions.params import hash_params_document

    if hash_params_document(params) != params_hash:
        raise TableError(f"{src}: the stored parameter hash does not match the stored parameters")
    if expected_params_hash is not None and expected_params_hash != params_hash:
        msg = (
            f"{src}: table was built for other vehicle/tire parameters "
            f"(table hash {params_hash[:12]}, active config {expected_params_hash[:12]}); "
            "rebuild it with `stabmon build-table` or set table.allow_hash_mismatch: true (unsafe)"
        )
        if not allow_hash_mismatch:
            raise TableError(msg)
        log.warning("%s -- loading anyway because allow_hash_mismatch is set", msg)

    try:
        shape = tuple(int(v) for v in raw["regions_shape"])
        n_bits = int(np.prod(shape))
        packed = raw["regions_packed"]
        if packed.dtype != np.uint8 or packed.ndim != 1 or packed.size != (n_bits + 7) // 8:
            raise TableError(f"{src}: packed regions hold {packed.size} bytes, shape {shape} needs {(n_bits + 7) // 8}")
        node_distance = np.asarray(raw["node_distance"]) if fmt_version >= 2 else None
        if node_distance is None or node_distance.shape != shape or node_distance.dtype != np.int16:
            masks = np.unpackbits(packed, count=n_bits).view(bool).reshape(shape)
        else:  # only the distances are kept; their signs must be the stored regions
            masks = None
            _check_signs(src, node_distance.reshape(-1), packed)
        grid = StateGrid(raw["state_beta_rad"], raw["state_r_radps"], beta_scale, r_scale)
    except ValueError as exc:
        raise TableError(f"{src}: malformed region arrays ({exc})") from None
    table = RegionTable(
        axes={n: np.asarray(raw[f"axis_{n}"], np.float64) for n in AXES_BY_KIND[kind]},
        grid=grid,
        masks=masks,  # type: ignore[arg-type]  # None: the distances' signs (RegionTable doc)
        status=np.asarray(raw["status"]),
        equilibrium=np.asarray(raw["equilibrium"], np.float64),
        n_simulated=np.asarray(raw["n_simulated"]),
        params=params,
        params_hash=params_hash,
        settings=settings,
        builder_version=builder_version,
        node_distance=node_distance,
        kind=kind,
        normalization=normalization,
        state_scaling=state_scaling,
        state_reference_speed_mps=v_ref,
        state_speed_floor_mps=v_floor,
    )
    table.validate(src)
    if fmt_version < FORMAT_VERSION:
        log.info("%s: format version %d table; its node distances are computed at load "
                 "(`stabmon build-table --upgrade FILE` stores them)", src, fmt_version)
    return table
