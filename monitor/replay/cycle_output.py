"""A replay's per-cycle rows streamed to its outputs as they are made, so
that memory does not grow with the log's length:

* ``cycles.csv``: every ``block`` rows (1024: about 5 MB of row tuples) are
  formatted (:func:`write_csv_rows`, per row, so the bytes do not depend on
  the block size) and appended;
* ``cycles.parquet`` (optional, pyarrow): the same rows and columns as
  Parquet row groups of :data:`PARQUET_ROW_GROUP` rows: the times (``t``,
  ``time``) as float64, every other number as float32 (7 significant
  digits, relative error at most 6e-8; NaN where the CSV cell is empty),
  text columns as dictionary-encoded strings; zstd-compressed, numbers with
  the byte-stream-split encoding. float32 because the estimates' noise
  makes the low mantissa bytes of a float64 incompressible: a float64 file
  is about 3.4x smaller than the CSV, a float32 file about 5.7x;
* the reduced column set the summary and the figures read
  (:data:`SUMMARY_COLUMNS` + :data:`PLOT_COLUMNS`): each kept column is
  appended per block to a binary file in a temporary folder (``t`` float64,
  other numbers float32, text as 8-bit codes of the column's values), read
  back one column at a time by :class:`ColumnStore`.

With two or more CPUs the replay hands its rows to a writer process
(:class:`ChildCycleStream`, :func:`open_stream`): formatting a row for the
CSV, Parquet and the kept columns costs about 40 us, a third of a cycle's
work, and the writer does it while the replay computes the next block; the
replay pays the rows' serialization (pickle, about 6 us a row) and the
writer's interpreter, numpy and (with Parquet) pyarrow: 30-70 MB. The files
are the same bytes either way.

Parquet (Apache Arrow's columnar file) rather than ASAM MDF4: pyarrow is one
binary wheel, writes a file row group by row group (so memory stays bounded)
and every data tool reads it (pandas, polars, DuckDB, Spark, MATLAB);
its dictionary encoding stores the status and enum columns in a few bits a
row. MDF4 would suit automotive measurement viewers, but the cycle record is
a table of estimates and decisions, not a sampled bus measurement.
"""

from __future__ import annotations

import math
import operator
import os
import pathlib
import pickle
import queue
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator, Sequence
from typing import IO, Any

import numpy as np

__all__ = ["SUMMARY_COLUMNS", "PLOT_COLUMNS", "CycleStream", "ChildCycleStream", "ColumnStore", "open_stream",
           "parquet_available"]

#: columns build_summary reads
SUMMARY_COLUMNS = ("t", "command", "state", "reason", "excitation_active", "excitation_active_status",
                   "excitation_request", "excitation_request_status", "lookup_stable", "rear_slip_tripped")
#: columns the replay figures read (monitor.replay.plots); a figure asking for
#: another recorded column gets a KeyError naming this tuple
PLOT_COLUMNS = ("vx_mps", "steering_wheel_angle", "steering_wheel_angle_rad", "lookup_torque_nm",
                "requested_torque", "front_net_torque_nm", "brake_torque_rear_nm", "beta_rad", "sideslip_angle",
                "yaw_rate_radps", "rear_slip_alpha_rad", "rear_slip_limit_rad", "lookup_margin", "rear_slip_margin",
                "wheel_speed_fl", "wheel_speed_fr", "wheel_speed_rl",
                "wheel_speed_rr", "mu", "lookup_bias_front", "mu_believed", "mu_tires", "mu_tires_sigma",
                "mu_lower_bound", "friction_mismatch", "utilization_front_believed", "utilization_rear_believed")

#: rows per Parquet row group (blocks are gathered until this many). The writer holds a group's
#: columns until it is written (about 6 MB at 8192 rows) and every written group's metadata
#: until the file's footer (about 0.2 MB a group of these 180 columns, whatever their statistics:
#: 7 MB for an hour of cycles); halving the groups doubles the second and makes the file 2 % larger
PARQUET_ROW_GROUP = 8192
#: Parquet columns kept as float64 (times); every other number is float32
PARQUET_FLOAT64 = ("t", "time")
#: a kept text column may have at most this many distinct values
_MAX_CODES = 255


# --- the CSV rules (cycles.csv, CycleTable.write_csv) -----------------------
def write_csv_rows(f: IO[str], columns: Sequence[str], rows: list[tuple]) -> None:
    """``rows`` as CSV lines (RFC 4180) to ``f``: each column formatted by
    its first row's type (floats with 9 significant digits, the absolute
    ``time`` with microseconds, integers as such), NaN as an empty cell,
    text cells with a comma, quote or line break quoted; a cell of another
    type than its column's first value formatted on its own. The bytes do
    not depend on how the rows are split into calls."""
    if not rows:
        return
    kinds = _kinds(rows)
    fmt = ",".join(
        "%s" if k == "s" else ("%d" if k == "i" else ("%.6f" if c == "time" else "%.9g"))
        for k, c in zip(kinds, columns)
    ) + "\n"
    quote = _quoting([j for j, k in enumerate(kinds) if k == "s"], rows)
    fmt = _blank_nan_columns(fmt, rows)
    chunk: list[str] = []
    for row in rows:
        quoted = row
        if quote:
            cells = list(row)
            for j, table in quote:
                cells[j] = table.get(cells[j], cells[j])
            quoted = tuple(cells)
        try:
            chunk.append(fmt % quoted)
        except (TypeError, ValueError):  # a cell of another type than its column's first value
            chunk.append(",".join(_cell(v) for v in row) + "\n")  # _cell quotes the text itself
        if len(chunk) >= 4096:
            f.write(_blank_nan("".join(chunk)))
            chunk.clear()
    if chunk:
        f.write(_blank_nan("".join(chunk)))


def _quoting(text_columns: list[int], rows: list[tuple]) -> list[tuple[int, dict]]:
    """(column, {value: quoted value}) for the text columns holding a
    comma, quote or line break in any value of ``rows``."""
    out = []
    for j in text_columns:
        values = set(map(operator.itemgetter(j), rows))
        special = {v: '"' + str(v).replace('"', '""') + '"' for v in values
                   if isinstance(v, str) and any(c in v for c in ',"\n\r')}
        if special:
            out.append((j, special))
    return out


def _kinds(rows: list[tuple]) -> list[str]:
    """Per column "i" (integers), "f" (floats) or "s" (text) by the first
    row; a column whose first value is an int and that holds floats later is "f"."""
    kinds = []
    for v in rows[0]:
        if isinstance(v, bool) or isinstance(v, (int, np.integer)):
            kinds.append("i")
        elif isinstance(v, (float, np.floating)):
            kinds.append("f")
        else:
            kinds.append("s")
    for j, k in enumerate(kinds):
        if k == "i" and not all(issubclass(t, (int, np.integer))
                                for t in set(map(type, map(operator.itemgetter(j), rows)))):
            kinds[j] = "f"
    return kinds


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "" if v != v else format(v, ".9g")
    v = str(v)
    return '"' + v.replace('"', '""') + '"' if any(c in v for c in ',"\n\r') else v


def _blank_nan(text: str) -> str:
    """Empty the cells that hold exactly "nan" (two passes catch neighbours)."""
    if ",nan" not in text:  # nothing to empty (the usual case: see _blank_nan_columns)
        return text
    return text.replace(",nan,", ",,").replace(",nan,", ",,").replace(",nan\n", ",\n")


def _blank_nan_columns(fmt: str, rows: list[tuple]) -> str:
    """``fmt`` (a CSV line format of %-specs) with the number columns after
    the first that hold NaN in every row of ``rows`` formatted as empty
    cells (``%.0s``): what :func:`_blank_nan` makes of their "nan", without
    the text passes (a log's unmapped signals)."""
    if not rows:
        return fmt
    specs = fmt[:-1].split(",")  # no spec holds a comma
    first = rows[0]
    changed = False
    for j in range(1, min(len(specs), len(first))):
        v = first[j]
        if specs[j] in ("%.9g", "%.6f") and v.__class__ is float and v != v:
            try:
                if all(map(math.isnan, map(operator.itemgetter(j), rows))):
                    specs[j] = "%.0s"
                    changed = True
            except (TypeError, ValueError, IndexError):  # a cell that is no number, or a short row: formatted as is
                pass
    return ",".join(specs) + "\n" if changed else fmt


def parquet_available() -> bool:
    """Whether pyarrow is installed: found, not imported (the replay's
    writer process imports it; this process need not hold it)."""
    import importlib.util

    return importlib.util.find_spec("pyarrow") is not None


class ColumnStore:
    """The kept columns of a streamed replay, read back from their files one
    at a time (the interface of CycleTable the summary and figures use)."""

    def __init__(self, columns: tuple[str, ...], folder: pathlib.Path, n: int, kinds: dict[str, str],
                 codes: dict[str, list]):
        self.columns = columns
        self._folder = folder
        self._n = n
        self._kinds = kinds  # name -> "t" (float64) | "f" (float32) | "s" (codes)
        self._codes = codes  # text column -> its values in code order
        self._held: dict[str, np.ndarray] | None = None  # every kept column, after hold()

    def __len__(self) -> int:
        return self._n

    def _read(self, name: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Rows start..stop-1 (default all) of a kept column as stored."""
        if name not in self._kinds:
            raise KeyError(f"column {name!r} is not kept for the summary and the figures; "
                           f"add it to monitor.replay.cycle_output.PLOT_COLUMNS")
        stop = self._n if stop is None else min(int(stop), self._n)
        start = min(max(0, int(start)), stop)
        if self._held is not None:
            return self._held[name][start:stop]
        dtype = np.dtype({"t": np.float64, "f": np.float32, "s": np.uint8}[self._kinds[name]])
        arr = np.fromfile(self._folder / f"{name}.bin", dtype=dtype, count=stop - start, offset=start * dtype.itemsize)
        if arr.size != stop - start:
            raise RuntimeError(f"kept column {name} holds {arr.size} values for rows {start}..{stop - 1} "
                               f"of {self._n} cycles")
        return arr

    def hold(self) -> ColumnStore:
        """Read every kept column into memory (so the store outlives its files)."""
        if self._held is None:
            self._held = {name: self._read(name) for name in self._kinds}
        return self

    def numeric(self, name: str) -> np.ndarray:
        """A column as float64 (NaN where not a number; NaN for a name not recorded)."""
        return self.numeric_range(name, 0, self._n)

    def strings(self, name: str) -> np.ndarray:
        return self.strings_range(name, 0, self._n)

    def numeric_range(self, name: str, start: int, stop: int) -> np.ndarray:
        """Rows start..stop-1 of :meth:`numeric`, read alone."""
        if name not in self.columns:
            return np.full(len(range(start, min(stop, self._n))), np.nan)
        arr = self._read(name, start, stop)
        if self._kinds[name] == "s":
            values = np.array([v if isinstance(v, (int, float)) and not isinstance(v, bool) else np.nan
                               for v in self._codes[name]] or [np.nan], dtype=float)
            return values[arr]
        return arr.astype(np.float64)

    def strings_range(self, name: str, start: int, stop: int) -> np.ndarray:
        """Rows start..stop-1 of :meth:`strings`, read alone."""
        if name not in self.columns:
            return np.full(len(range(start, min(stop, self._n))), "nan", dtype=object)
        arr = self._read(name, start, stop)
        if self._kinds[name] != "s":
            return arr.astype(np.float64).astype(str).astype(object)
        return np.array(self._codes[name] or [""], dtype=object)[arr]

    def column(self, name: str) -> list:
        return self.strings(name).tolist() if self._kinds.get(name) == "s" else self.numeric(name).tolist()


class _RowStream:
    """What both streams share: :attr:`rows` to append to, flushed every
    :attr:`block` rows; the output files' paths in ``out_dir`` (made)."""

    def __init__(self, columns: Sequence[str], out_dir: pathlib.Path, parquet: bool, block: int):
        self.columns = tuple(columns)
        self.block = int(block)
        self.rows: list[tuple] = []
        self.n = 0
        out_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = out_dir / "cycles.csv"
        self.parquet_path = out_dir / "cycles.parquet" if parquet else None


class CycleStream(_RowStream):
    """Streams rows (tuples in ``columns`` order) to ``out_dir``'s outputs
    (module doc). Append rows to :attr:`rows` and call :meth:`flush` when it
    holds :attr:`block` rows or more; :meth:`finish` writes the rest and
    returns the :class:`ColumnStore`; :meth:`close` removes the temporary
    files (after the figures)."""

    def __init__(self, columns: Sequence[str], out_dir: pathlib.Path, *, parquet: bool = False,
                 block: int = 1024, keep: Sequence[str] = SUMMARY_COLUMNS + PLOT_COLUMNS):
        super().__init__(columns, out_dir, parquet, block)
        self._csv = open(self.csv_path, "w", encoding="utf-8", newline="")
        self._csv.write(",".join(self.columns) + "\n")
        self._tmp = pathlib.Path(tempfile.mkdtemp(prefix=".cycles-", dir=out_dir))
        self._keep = [(j, name) for j, name in enumerate(self.columns) if name in set(keep)]
        self._pick = operator.itemgetter(*(j for j, _ in self._keep)) if self._keep else None
        self._kinds: dict[str, str] = {}
        self._codes: dict[str, dict] = {}
        self._files: dict[str, Any] = {}
        self._pq_writer: Any = None  # pyarrow.parquet.ParquetWriter once the first block came (pyarrow is optional)
        self._pq_schema: Any = None
        self._pq_pending: list = []  # blocks (pyarrow tables) of the next row group
        self._pq_rows = 0

    # --- per block ------------------------------------------------------------
    def flush(self) -> None:
        """Hand the rows so far to the outputs and empty :attr:`rows`."""
        rows = self.rows
        if not rows:
            return
        if self.parquet_path is not None:
            cols = list(zip(*rows))  # the block by column
            self._keep_block([cols[j] for j, _ in self._keep])
            self._parquet_block(cols)
            del cols
        elif self._pick is not None:  # only the kept columns: a fifth of the cells
            pick = self._pick
            self._keep_block(list(zip(*map(pick, rows))) if len(self._keep) > 1 else [tuple(map(pick, rows))])
        self._csv_block(rows)
        self.n += len(rows)
        rows.clear()

    def _keep_block(self, cols: list[tuple]) -> None:
        """Append each kept column (``cols``: their cells, in :attr:`_keep` order) to its file."""
        for (_, name), col in zip(self._keep, cols):
            kind = self._kinds.get(name)
            if kind is None:
                kind = "t" if name == "t" else ("s" if str in set(map(type, col)) else "f")
                self._kinds[name] = kind
                self._files[name] = open(self._tmp / f"{name}.bin", "wb")
                self._codes[name] = {}
            if kind == "s":
                table = self._codes[name]
                for v in set(col) - table.keys():
                    if len(table) >= _MAX_CODES:
                        raise ValueError(f"kept text column {name} has more than {_MAX_CODES} distinct values")
                    table[v] = len(table)
                arr = np.fromiter(map(table.__getitem__, col), dtype=np.uint8, count=len(col))
            else:
                try:
                    arr = np.asarray(col, dtype=np.float64 if kind == "t" else np.float32)
                except (TypeError, ValueError):
                    arr = np.array([v if isinstance(v, (int, float)) else np.nan for v in col],
                                   dtype=np.float64 if kind == "t" else np.float32)
            arr.tofile(self._files[name])

    def _csv_block(self, rows: list[tuple]) -> None:
        write_csv_rows(self._csv, self.columns, rows)

    def _parquet_block(self, cols: list[tuple]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if self._pq_schema is None:
            fields = []
            for name, col in zip(self.columns, cols):
                if str in set(map(type, col)):
                    fields.append(pa.field(name, pa.string()))
                else:
                    fields.append(pa.field(name, pa.float64() if name in PARQUET_FLOAT64 else pa.float32()))
            self._pq_schema = pa.schema(fields)
            self._pq_writer = pq.ParquetWriter(self.parquet_path, self._pq_schema, compression="zstd",
                                               use_dictionary=[f.name for f in fields if f.type == pa.string()],
                                               use_byte_stream_split=[f.name for f in fields
                                                                      if f.type != pa.string()])
        arrays = []
        for f, col in zip(self._pq_schema, cols):
            if f.type == pa.string():
                try:
                    arrays.append(pa.array(col, type=pa.string()))
                except (TypeError, pa.ArrowException):  # a number in a text column: no value
                    arrays.append(pa.array([v if isinstance(v, str) else None for v in col], type=pa.string()))
            else:
                dtype = np.float64 if f.type == pa.float64() else np.float32
                try:
                    arr = np.asarray(col, dtype=np.float64)
                except (TypeError, ValueError):  # text in a number column: NaN
                    arr = np.array([v if isinstance(v, (int, float)) else np.nan for v in col], dtype=np.float64)
                arrays.append(pa.array(arr.astype(dtype, copy=False)))
        self._pq_pending.append(pa.Table.from_arrays(arrays, schema=self._pq_schema))
        self._pq_rows += len(cols[0]) if cols else 0
        if self._pq_rows >= PARQUET_ROW_GROUP:
            self._parquet_write()

    def _parquet_write(self) -> None:
        """The pending blocks as one row group."""
        if self._pq_pending:
            import pyarrow as pa

            self._pq_writer.write_table(pa.concat_tables(self._pq_pending), row_group_size=self._pq_rows)
            self._pq_pending, self._pq_rows = [], 0

    # --- end ------------------------------------------------------------------
    def finish(self) -> ColumnStore:
        """Write the remaining rows, close the files; the kept columns."""
        self.flush()
        self._csv.close()
        if self._pq_writer is not None:
            self._parquet_write()
            self._pq_writer.close()
            self._pq_writer = None
        elif self.parquet_path is not None:  # no row at all: an empty file with the column names
            import pyarrow as pa
            import pyarrow.parquet as pq

            pq.write_table(pa.table({c: pa.array([], pa.float64()) for c in self.columns}), self.parquet_path)
        for f in self._files.values():
            f.close()
        for _, name in self._keep:  # a kept column of a replay without cycles
            if name not in self._kinds:
                self._kinds[name] = "t" if name == "t" else "f"
                (self._tmp / f"{name}.bin").write_bytes(b"")
        codes = {name: list(table) for name, table in self._codes.items()}
        return ColumnStore(self.columns, self._tmp, self.n, dict(self._kinds), codes)

    def close(self) -> None:
        """Remove the temporary folder."""
        for f in self._files.values():
            f.close()
        if not self._csv.closed:
            self._csv.close()
        if self._pq_writer is not None:
            self._pq_writer.close()
            self._pq_writer = None
        shutil.rmtree(self._tmp, ignore_errors=True)


def open_stream(columns: Sequence[str], out_dir: pathlib.Path, *, parquet: bool = False, block: int = 1024,
                keep: Sequence[str] = SUMMARY_COLUMNS + PLOT_COLUMNS,
                process: bool | None = None) -> CycleStream | ChildCycleStream:
    """The replay's row stream: in a writer process (:class:`ChildCycleStream`)
    when ``process`` is True, or None and this process may run on two CPUs or
    more; else in this process (:class:`CycleStream`)."""
    if process is None:
        process = len(os.sched_getaffinity(0)) > 1 if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1) > 1
    cls = ChildCycleStream if process else CycleStream
    return cls(columns, out_dir, parquet=parquet, block=block, keep=keep)


# The writer process's pipe protocol: each message an 8-byte little-endian
# length and a pickle; the first message is the stream's arguments, then
# blocks of rows, then a length of 0. The writer answers once on its stdout:
# ("ok", folder, rows, kinds, codes) or ("error", exception). (Not marshal,
# although it is twice as fast: it writes a numpy scalar as its buffer's bytes.)
_LEN = struct.Struct("<Q")


def _send(pipe: IO[bytes], obj: Any) -> None:
    payload = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    pipe.write(_LEN.pack(len(payload)))
    pipe.write(payload)


def _widen_pipe(pipe: IO[bytes]) -> None:
    """Let ``pipe`` hold a block of rows (about 1 MB) on Linux: F_SETPIPE_SZ,
    up to /proc/sys/fs/pipe-max-size (1 MiB by default). Elsewhere, or above
    that limit, the pipe keeps its size, and the writer's read-ahead thread
    empties it as it fills."""
    if sys.platform != "linux":
        return
    import fcntl

    try:
        fcntl.fcntl(pipe.fileno(), fcntl.F_SETPIPE_SZ, 1 << 20)
    except OSError:  # an administrator's pipe-max-size below 1 MiB
        pass


def _read_message(pipe: IO[bytes]) -> bytes | None:
    """The next message's pickled bytes; None at the end of the rows; EOFError when the sender is gone."""
    head = pipe.read(_LEN.size)
    if len(head) < _LEN.size:
        raise EOFError("the replay closed the pipe before the end of the rows")
    (n,) = _LEN.unpack(head)
    if n == 0:
        return None
    data = pipe.read(n)
    if len(data) < n:
        raise EOFError("the replay closed the pipe in the middle of a block")
    return data


def _read_ahead(pipe: IO[bytes], depth: int = 4) -> Iterator[Any]:
    """The messages of ``pipe`` until the end of the rows, read by a thread
    up to ``depth`` messages ahead: the replay's write of a block returns
    while this process still formats the one before (a pipe holds 64 KiB, a
    block about 1 MB). EOFError when the sender is gone."""
    q: queue.Queue[bytes | None | EOFError] = queue.Queue(maxsize=depth)

    def read() -> None:
        try:
            while (data := _read_message(pipe)) is not None:
                q.put(data)
            q.put(None)
        except EOFError as exc:
            q.put(exc)

    threading.Thread(target=read, name="stabmon-rows-reader", daemon=True).start()
    while (item := q.get()) is not None:
        if isinstance(item, EOFError):
            raise item
        yield pickle.loads(item)


class ChildCycleStream(_RowStream):
    """:class:`CycleStream` run by a writer process: the same interface and
    the same files. :meth:`flush` sends the rows and returns while the writer
    formats them; an error in the writer is raised here, at the next
    :meth:`flush` or at :meth:`finish`."""

    def __init__(self, columns: Sequence[str], out_dir: pathlib.Path, *, parquet: bool = False,
                 block: int = 1024, keep: Sequence[str] = SUMMARY_COLUMNS + PLOT_COLUMNS):
        super().__init__(columns, out_dir, parquet, block)
        self._tmp: pathlib.Path | None = None
        root = str(pathlib.Path(__file__).resolve().parents[2])  # the folder holding the monitor package
        code = f"import sys; sys.path.insert(0, {root!r}); from monitor.replay.cycle_output import _writer; _writer()"
        env = dict(os.environ)
        # pyarrow's allocator the C library's: it returns a row group's memory once written (mimalloc keeps it)
        env.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
        self._stderr = tempfile.TemporaryFile()  # what the writer prints when it fails (a file: never a full pipe)
        self._proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, stderr=self._stderr)
        assert self._proc.stdin is not None
        self._stdin: IO[bytes] = self._proc.stdin
        _widen_pipe(self._stdin)
        self._write((self.columns, str(out_dir), parquet, self.block, tuple(keep)))

    @property
    def returncode(self) -> int | None:
        """The writer's exit code (0: it answered), None while it runs."""
        return self._proc.returncode

    def _write(self, obj: Any) -> None:
        try:
            _send(self._stdin, obj)
        except BrokenPipeError:
            self._raise_answer()

    def flush(self) -> None:
        """Send the rows so far to the writer and empty :attr:`rows`."""
        if self.rows:
            self._write(self.rows)
            self.n += len(self.rows)
            self.rows.clear()

    def finish(self) -> ColumnStore:
        """Send the remaining rows, wait for the writer; the kept columns."""
        self.flush()
        try:
            self._stdin.write(_LEN.pack(0))
            self._stdin.close()
        except BrokenPipeError:
            pass
        _, folder, n, kinds, codes = self._answer()
        self._tmp = pathlib.Path(folder)
        return ColumnStore(self.columns, self._tmp, n, kinds, codes)

    def _answer(self) -> tuple:
        """The writer's answer (waits for it to exit); raises its error."""
        assert self._proc.stdout is not None
        out = self._proc.stdout.read()
        self._proc.wait()
        self._stderr.seek(0)
        err = self._stderr.read()
        try:
            answer = pickle.loads(out) if out else None
        except Exception:  # noqa: BLE001 - a writer that died mid-answer: its stderr says why
            answer = None
        if not isinstance(answer, tuple) or not answer or answer[0] not in ("ok", "error"):
            text = err.decode("utf-8", "replace").strip().splitlines()
            raise RuntimeError(f"the cycles writer for {self.csv_path} exited with code {self._proc.returncode}"
                               + (f": {text[-1]}" if text else ""))
        if answer[0] == "error":
            raise answer[1]
        return answer

    def _raise_answer(self) -> None:
        self._answer()
        raise RuntimeError(f"the cycles writer for {self.csv_path} stopped reading")

    def close(self) -> None:
        """Stop the writer if it still runs (a replay that failed) and remove the temporary folder."""
        if self._proc.poll() is None:
            try:
                self._stdin.close()  # without the end of the rows: the writer removes its files and exits
            except BrokenPipeError:
                pass
            try:
                self._proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        if self._proc.stdout is not None:
            self._proc.stdout.close()
        self._stderr.close()
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)


def _writer() -> None:
    """The writer process of :class:`ChildCycleStream`: a CycleStream fed from stdin."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the replay's: it closes the pipe, and this ends
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    stream = None
    try:
        messages = _read_ahead(stdin)
        columns, out_dir, parquet, block, keep = next(messages)
        stream = CycleStream(columns, pathlib.Path(out_dir), parquet=parquet, block=block, keep=keep)
        for rows in messages:
            stream.rows.extend(rows)
            stream.flush()
        store = stream.finish()
        answer: tuple = ("ok", str(store._folder), store._n, store._kinds, store._codes)
    except EOFError:  # the replay stopped (failed or was killed): nothing to answer
        if stream is not None:
            stream.close()
        sys.exit(1)
    except Exception as exc:  # noqa: BLE001 - sent to the replay, which raises it
        if stream is not None:
            stream.close()
        try:
            pickle.dumps(exc)
        except Exception:  # noqa: BLE001 - an exception that does not pickle: its text
            exc = RuntimeError(f"{type(exc).__name__}: {exc}")
        answer = ("error", exc)
    stdout.write(pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL))
    stdout.flush()
