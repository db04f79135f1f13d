"""Log reading for replay: every python-can format, gzip, and corrupt or
truncated files reported by file and line/record."""

from __future__ import annotations

import gzip

import can
import pytest

from monitor.errors import LogError
from monitor.replay.logread import LogSource, log_format


def _frames(n=50):
    out = []
    for i in range(n):
        out.append(
            can.Message(
                timestamp=1000.0 + i * 0.01,
                arbitration_id=0xB0 + (i % 3),
                is_extended_id=False,
                data=bytes([(i + k) % 256 for k in range(8)]),
                channel="vcan0",
            )
        )
    return out


def _write(path, frames):
    with can.Logger(str(path)) as w:
        for m in frames:
            w.on_message_received(m)


@pytest.mark.parametrize("name", ["run.log", "run.asc", "run.blf", "run.csv", "run.trc", "run.log.gz", "run.asc.gz", "run.blf.gz"])
def test_every_format_reads_back_ids_payloads_and_timestamps(tmp_path, name):
    frames = _frames()
    path = tmp_path / name
    if name.endswith(".blf.gz"):  # python-can cannot write gzip BLF; compress a written one
        _write(tmp_path / "plain.blf", frames)
        path.write_bytes(gzip.compress((tmp_path / "plain.blf").read_bytes()))
    else:
        _write(path, frames)
    src = LogSource(path)
    got = list(src)
    assert not src.problems
    assert len(got) == len(frames) == src.frames
    assert [m.arbitration_id for m in got] == [m.arbitration_id for m in frames]
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in frames]
    # relative timing survives every format (asc/trc store offsets from a start time)
    dts = [b.timestamp - a.timestamp for a, b in zip(got, got[1:])]
    assert dts == pytest.approx([0.01] * (len(frames) - 1), abs=2e-6)


def test_candump_parser_agrees_with_python_can_reader(tmp_path):
    path = tmp_path / "x.log"
    path.write_text(
        "(1.000000) vcan0 0B0#0102\n"
        "(1.010000) can1 12345678#FF T\n"
        "(1.020000) vcan0 123#R\n"
        "(1.030000) vcan0 123##1AABB\n"
        "\n"
        "(1.040000) vcan0 1F0#\n"
    )
    ours = list(LogSource(path))
    ref = list(can.CanutilsLogReader(str(path)))
    assert len(ours) == len(ref) == 5
    for a, b in zip(ours, ref):
        assert a.equals(b, timestamp_delta=1e-9, check_channel=True, check_direction=False), (a, b)


def test_corrupt_candump_line_is_named_and_the_rest_replays(tmp_path):
    lines = [f"({1.0 + i * 0.01:.6f}) vcan0 0B0#{i:02X}" for i in range(10)]
    lines[4] = "(1.040000) vcan0 0B0#ZZ"  # not hex
    lines[7] = "garbage here"
    path = tmp_path / "bad.log"
    path.write_text("\n".join(lines) + "\n")
    src = LogSource(path)
    got = list(src)
    assert len(got) == 8
    assert [str(p.where) for p in src.problems] == ["line 5", "line 8"]
    assert all(str(path) in str(p) and not p.fatal for p in src.problems)


def test_truncated_gzip_names_file_and_line_and_keeps_the_part_before(tmp_path):
    path = tmp_path / "cut.log.gz"
    text = "".join(f"({1.0 + i * 0.001:.6f}) vcan0 0B0#{i % 256:02X}{(i * 7) % 256:02X}\n" for i in range(20000))
    raw = gzip.compress(text.encode())
    path.write_bytes(raw[: len(raw) // 2])
    src = LogSource(path)
    got = list(src)
    assert 0 < len(got) < 20000
    (problem,) = src.problems
    assert problem.fatal and str(path) in str(problem)
    assert problem.where == f"line {len(got) + 1}" or problem.where == f"line {len(got) + 2}"
    # the frames read are exactly the file's first lines
    assert got[-1].timestamp == pytest.approx(1.0 + (len(got) - 1) * 0.001)


def test_corrupt_asc_line_stops_with_its_line_number(tmp_path):
    path = tmp_path / "run.asc"
    _write(path, _frames(10))
    text = path.read_text().splitlines()
    idx = next(i for i, line in enumerate(text) if line.strip().startswith("0.0") and "Rx" in line) + 3
    text[idx] = text[idx].split("Rx")[0] + "Rx   d 8 zz yy"
    path.write_text("\n".join(text) + "\n")
    src = LogSource(path)
    got = list(src)
    first = next(i for i, line in enumerate(text) if line.strip().startswith("0.0") and "Rx" in line)
    assert len(got) == idx - first  # the frames before the bad line
    (problem,) = src.problems
    assert problem.where == f"line {idx + 1}" and problem.fatal and "run.asc" in str(problem)


def test_truncated_blf_names_the_record(tmp_path):
    path = tmp_path / "run.blf"
    _write(path, _frames(2000))
    raw = path.read_bytes()
    path.write_bytes(raw[: int(len(raw) * 0.6)])
    src = LogSource(path)
    got = list(src)
    assert len(got) < 2000
    for p in src.problems:
        assert p.where.startswith("record ")


def test_bad_names_and_missing_files():
    with pytest.raises(LogError, match="no file suffix"):
        log_format("noext")
    with pytest.raises(LogError, match="run.log.gz"):
        log_format("x.gz")
    with pytest.raises(LogError, match="unknown log format"):
        LogSource("drive.pcap")
    with pytest.raises(LogError, match="no such log file"):
        LogSource("/nonexistent/drive.log")
