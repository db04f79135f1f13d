"""Replay rows streamed to the outputs (monitor.replay.cycle_output): the
streamed cycles.csv is byte for byte the CSV of the whole table, whatever the
block size and whether a writer process or this one writes it; the kept columns
read back as the table's; cycles.parquet holds the same rows; a replay with
--no-plots imports no matplotlib."""

from __future__ import annotations

import csv
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from monitor.replay.cycle_output import (
    PARQUET_ROW_GROUP,
    PLOT_COLUMNS,
    SUMMARY_COLUMNS,
    ChildCycleStream,
    CycleStream,
    open_stream,
)
from monitor.replay.engine import CycleTable

ROOT = pathlib.Path(__file__).resolve().parents[1]
REPLAY = ROOT / "replay"
NAN = float("nan")


def tricky_rows(n: int = 9001) -> tuple[tuple[str, ...], list[tuple]]:
    """NaN cells, text with commas/quotes/line breaks, an int column holding
    a float later, text in a float column (the per-cell path), enum-like text,
    numpy scalars among the floats (rows a writer process gets pickled)."""
    cols = ("t", "trigger", "time", "x", "n", "cell", "state", "lookup_stable")
    rows = []
    for k in range(n):
        cell = "" if k % 3 else f"((1, {k % 7}), (2, 3))"
        state = 'say "hi"\nnow' if k == 7000 else ("IDLE" if k % 5 else "ACTIVE")
        x = NAN if k % 11 == 0 else 0.1 * k - 3.0
        nn = k % 4 if k != 8000 else 2.5
        if k == 4500:
            x = "text in a float column"
        if k in (123, 5000):
            x = np.float64(x)
        rows.append((0.01 * k, "key" if k % 2 else "timer", 1.7e9 + 0.01 * k, x, nn, cell, state, k % 2))
    return cols, rows


@pytest.fixture(params=[CycleStream, ChildCycleStream], ids=["this process", "writer process"])
def writer(request):
    return request.param


def stream(cols, rows, out: pathlib.Path, block: int, parquet: bool = False, keep=None, writer=CycleStream):
    s = writer(cols, out, parquet=parquet, block=block, **({} if keep is None else {"keep": keep}))
    for r in rows:
        s.rows.append(r)
        if len(s.rows) >= s.block:
            s.flush()
    return s, s.finish()


@pytest.mark.parametrize("block", [1000, 4096, 20000])
def test_streamed_csv_is_the_bytes_of_the_whole_table(tmp_path, block, writer):
    cols, rows = tricky_rows()
    CycleTable(cols, rows).write_csv(tmp_path / "whole.csv")
    s, store = stream(cols, rows, tmp_path / "out", block, writer=writer)
    assert (tmp_path / "out" / "cycles.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert len(store) == len(rows)
    s.close()
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["cycles.csv"]  # temporary files removed
    back = list(csv.reader((tmp_path / "whole.csv").open(newline="")))
    assert back[1 + 7000][6] == 'say "hi"\nnow' and back[1][3] == ""


def test_kept_columns_read_back_as_the_table(tmp_path, writer):
    cols, rows = tricky_rows(3000)
    table = CycleTable(cols, rows)
    s, store = stream(cols, rows, tmp_path / "out", 700, keep=("t", "x", "state", "lookup_stable"), writer=writer)
    np.testing.assert_array_equal(store.numeric("t"), table.numeric("t"))  # float64: exact
    np.testing.assert_allclose(store.numeric("x"), table.numeric("x").astype(np.float32), rtol=0, equal_nan=True)
    assert store.strings("state").tolist() == table.strings("state").tolist()
    assert store.column("state") == table.column("state")
    np.testing.assert_array_equal(store.numeric("lookup_stable"), table.numeric("lookup_stable"))
    assert np.isnan(store.numeric("not_recorded")).all() and len(store.numeric("not_recorded")) == 3000
    with pytest.raises(KeyError, match="PLOT_COLUMNS"):
        store.numeric("n")  # recorded but not kept
    s.close()


@pytest.mark.parametrize("parquet", [False, True])
def test_one_kept_column(tmp_path, parquet, writer):
    """A single kept column (its cells picked alone, not as a tuple per row)."""
    if parquet:
        pytest.importorskip("pyarrow")
    cols, rows = tricky_rows(2500)
    s, store = stream(cols, rows, tmp_path / "out", 700, parquet=parquet, keep=("t",), writer=writer)
    np.testing.assert_array_equal(store.numeric("t"), CycleTable(cols, rows).numeric("t"))
    s.close()


def test_parquet_holds_the_rows_of_the_csv(tmp_path, writer):
    pq = pytest.importorskip("pyarrow.parquet")
    cols, rows = tricky_rows(20000)
    s, _ = stream(cols, rows, tmp_path / "out", 1200, parquet=True, writer=writer)
    s.close()
    table = pq.read_table(tmp_path / "out" / "cycles.parquet")
    assert table.column_names == list(cols) and table.num_rows == len(rows)
    meta = pq.ParquetFile(tmp_path / "out" / "cycles.parquet").metadata
    groups = [meta.row_group(k).num_rows for k in range(meta.num_row_groups)]
    # blocks of 1200 rows gathered to at least PARQUET_ROW_GROUP rows a group; the rest in the last
    assert sum(groups) == len(rows) and all(PARQUET_ROW_GROUP <= g < PARQUET_ROW_GROUP + 1200 for g in groups[:-1])
    assert 0 < groups[-1] < PARQUET_ROW_GROUP + 1200 and len(groups) == -(-len(rows) // (-(-PARQUET_ROW_GROUP // 1200) * 1200))
    back = list(csv.reader((tmp_path / "out" / "cycles.csv").open(newline="")))[1:]
    for j, name in enumerate(cols):
        got = table.column(name).to_pylist()
        text = [r[j] for r in back]
        if isinstance(rows[0][j], str):
            assert got == text, name
            continue
        want = np.array([float(v) if v not in ("", "text in a float column") else NAN for v in text])
        got = np.array([NAN if v is None else v for v in got], dtype=float)
        tol = 5e-9 if name in ("t", "time") else 1.2e-7  # CSV 9 digits; float32 beyond the times
        np.testing.assert_allclose(got, want, rtol=tol, atol=0, equal_nan=True, err_msg=name)


def test_writer_process_error_is_raised_in_the_replay(tmp_path):
    """An error in the writer process (here: a kept text column with more
    distinct values than its 8-bit codes hold) is raised by the replay's
    stream, with its type and text; the writer is gone and its temporary
    folder removed."""
    cols = ("t", "state")
    rows = [(0.01 * k, f"S{k}") for k in range(600)]
    s = ChildCycleStream(cols, tmp_path / "out", block=100, keep=cols)
    with pytest.raises(ValueError, match="more than 255 distinct values"):
        for r in rows:
            s.rows.append(r)
            if len(s.rows) >= s.block:
                s.flush()
        s.finish()
    s.close()
    assert s.returncode == 0  # the writer answered with its error and exited
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["cycles.csv"]


def test_writer_process_left_midway_cleans_up(tmp_path):
    """A replay that fails between blocks closes its stream without
    finishing: the writer sees the pipe end without the end of the rows,
    removes its temporary folder and exits; the rows written so far stay in
    cycles.csv."""
    cols, rows = tricky_rows(3000)
    s = ChildCycleStream(cols, tmp_path / "out", block=1000)
    s.rows.extend(rows[:1000])
    s.flush()
    s.close()
    assert s.returncode == 1
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["cycles.csv"]
    assert len((tmp_path / "out" / "cycles.csv").read_text().splitlines()) <= 1 + 1000


def test_writer_process_killed_is_an_error_naming_the_file(tmp_path):
    """A writer that dies without answering (killed, out of memory): the
    replay gets an error naming its cycles.csv, not a hang or a bare EOF."""
    import signal

    cols, rows = tricky_rows(2000)
    s = ChildCycleStream(cols, tmp_path / "out", block=1000)
    s.rows.extend(rows[:1000])
    s.flush()
    s._proc.send_signal(signal.SIGKILL)
    s._proc.wait()
    s.rows.extend(rows[1000:])
    with pytest.raises(RuntimeError, match=r"cycles writer for .*cycles\.csv (exited|stopped)"):
        s.flush()
        s.finish()
    s.close()


def test_read_ahead_gives_the_messages_in_order_and_an_eof_midway():
    """The writer's read-ahead thread: every message in order up to the end
    of the rows, more messages than it holds ahead; a sender gone in the
    middle of a block is an EOFError, not a short block."""
    import io

    from monitor.replay.cycle_output import _read_ahead, _send

    buf = io.BytesIO()
    blocks = [[(k, "row", float(i)) for i in range(k)] for k in range(12)]
    for b in blocks:
        _send(buf, b)
    buf.write(b"\0" * 8)  # the end of the rows
    assert list(_read_ahead(io.BytesIO(buf.getvalue()), depth=2)) == blocks
    cut = io.BytesIO(buf.getvalue()[:-30])  # the last block cut short, no end marker
    got = _read_ahead(cut, depth=2)
    with pytest.raises(EOFError, match="in the middle of a block"):
        for _ in got:
            pass


@pytest.mark.skipif(sys.platform != "linux", reason="F_SETPIPE_SZ is Linux's")
def test_writer_pipe_holds_a_block(tmp_path):
    """On Linux the pipe to the writer holds a whole block of rows (1 MiB at
    the default pipe-max-size), so the replay's write of a block returns
    while the writer formats the one before."""
    import fcntl

    cols, rows = tricky_rows(10)
    s = ChildCycleStream(cols, tmp_path / "out")
    limit = int(pathlib.Path("/proc/sys/fs/pipe-max-size").read_text())
    size = fcntl.fcntl(s._stdin.fileno(), fcntl.F_GETPIPE_SZ)
    if limit >= 1 << 20:
        assert size == 1 << 20
    else:  # a lower limit set by the administrator: the pipe keeps a size of its own
        assert size >= 4096
    s.rows.extend(rows)
    s.finish()
    s.close()


def test_open_stream_uses_a_writer_process_with_two_cpus(tmp_path, monkeypatch):
    cols, rows = tricky_rows(10)
    for cpus, want in ((1, CycleStream), (2, ChildCycleStream)):
        monkeypatch.setattr("os.sched_getaffinity", lambda pid, n=cpus: set(range(n)))
        s = open_stream(cols, tmp_path / f"out{cpus}")
        assert type(s) is want
        s.finish()
        s.close()
    assert type(open_stream(cols, tmp_path / "out3", process=False)) is CycleStream


def test_replay_streams_the_same_outputs_as_the_whole_table(tmp_path):
    """A replay log through the CLI (with --parquet): cycles.csv and
    summary.json are those of the replay held in memory."""
    pytest.importorskip("pyarrow")
    from monitor.cli import main
    from monitor.config.loader import default_config_path, load_config_and_mapping
    from monitor.replay.engine import replay_log
    from monitor.runtime.core import build_core, load_region_lookup

    log = REPLAY / "step_steer_65kmh_mu0.3_excitation.log.gz"
    assert main(["replay", str(log), "--out", str(tmp_path), "--no-plots", "--parquet", "--jobs", "1"]) == 0
    out = tmp_path / "step_steer_65kmh_mu0.3_excitation"
    cfg, mapping = load_config_and_mapping(default_config_path())
    ref = replay_log(log, build_core(cfg, mapping, lookup=load_region_lookup(cfg)), period_s=cfg.bus.command_period_s,
                     fallback_delay_s=cfg.service.fallback_delay_periods * cfg.bus.command_period_s)
    ref.table.write_csv(tmp_path / "ref.csv")
    assert (out / "cycles.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()
    got = json.loads((out / "summary.json").read_text())
    for key in ("frames", "cycles", "transitions", "excitations", "aborts", "first_abort_t", "timer_cycles"):
        assert got[key] == json.loads(json.dumps(ref.summary[key])), key
    assert (out / "cycles.parquet").stat().st_size < (out / "cycles.csv").stat().st_size / 2
    assert sorted(p.name for p in out.iterdir()) == ["cycles.csv", "cycles.parquet", "summary.json"]


def test_kept_columns_cover_what_the_summary_and_figures_read():
    """Every column name the summary and the figures ask for is kept (a name
    read but not kept would be a KeyError at the end of a replay)."""
    import re

    src = (ROOT / "monitor" / "replay" / "plots.py").read_text()
    src += (ROOT / "monitor" / "replay" / "engine.py").read_text().split("def build_summary")[1].split("\ndef ")[0]
    src += (ROOT / "monitor" / "replay" / "engine.py").read_text().split("def _excitation_signal")[1].split("\ndef ")[0]
    asked = set(re.findall(r'(?:\bnum|\bc|numeric|strings|numeric_range|strings_range|column|\.text|\.at|\.window|'
                           r'\.nanargmin|\.any_finite|\.nanmax)\("([a-z0-9_]+)"', src))
    asked |= set(re.findall(r'_(?:line|step)\(\w+, data, "([a-z0-9_]+)"', src))
    assert {"t", "command", "state", "reason", "lookup_stable", "rear_slip_tripped", "vx_mps", "mu_tires_sigma",
            "lookup_margin", "mu", "beta_rad"} <= asked  # the search finds them
    asked |= {f"wheel_speed_{w}" for w in ("fl", "fr", "rl", "rr")}
    asked |= {f"{n}_status" for n in ("excitation_active", "excitation_request")}
    missing = asked - set(SUMMARY_COLUMNS) - set(PLOT_COLUMNS)
    assert not missing, missing


def test_replay_without_plots_imports_no_matplotlib(tmp_path):
    """Start-up without work it does not need: no figures library, no
    columnar or cluster library unasked, no scipy.optimize (numba's own BLAS
    check loads scipy.linalg)."""
    code = ("import sys; from monitor.cli import main; "
            f"rc = main(['replay', {str(REPLAY / 'straight_30kmh_mu1.0_control.log.gz')!r}, '--out', {str(tmp_path)!r}, "
            "'--no-plots', '--jobs', '1']); "
            "print(rc, sorted(m for m in ('matplotlib', 'pyarrow', 'dask', 'distributed', 'scipy.optimize') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines()[-1] == "0 []"
