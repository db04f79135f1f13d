"""The replay's compiled frame path (monitor.busio.block_decoder,
monitor.replay.candump_scan) against the frame-by-frame reference: the
same frames and problems from a log, the same snapshot at every cycle, the
same counters, and the same replay files."""

from __future__ import annotations

import filecmp
import gzip
import json
import math
import pathlib
import random

import can
import numpy as np
import pytest

from monitor.busio.block_decoder import TRIGGER_TIMER, BlockDecoder, unsupported_reason
from monitor.busio.decoder import SignalDecoder
from monitor.busio.frame_block import FrameBlock
from monitor.busio.scheduler import CycleScheduler, cycle_time
from monitor.busio.signals import CANONICAL_NAMES
from monitor.replay.engine import replay_log
from monitor.replay.logread import LogSource
from monitor.runtime.core import build_core, key_message_ids

REPLAY = pathlib.Path(__file__).resolve().parents[1] / "replay"
STEP_STEER = REPLAY / "step_steer_65kmh_mu1.0_excitation.log.gz"

#: lines the scanner leaves to the line parser (and some it takes), mixed into a real log
ODD_LINES = [
    "", "   ", "(1.5) vcan0 123#R", "(1.5) vcan0 123#R4", "(1.6) vcan0 20000080#0000000000000000",
    "(1.7) vcan0 123##1112233445566778899AABBCCDDEEFF00", "(1.8) vcan0 0x123#11", "(1e3) vcan0 123#11",
    "(1.9) vcan0 123#112", "(2.0) vcan0 123#112233445566778899", "garbage", "(2.1) vcan0", "(2.2)vcan0 1#",
    "(2.3) vcan0 1#11 T", "(2.4)\tvcan0\t12345678#AA", "(2.5) vcan0 123456789#AA", "\xa0", "(2.6) vcän0 123#11",
    "(99999999999999999.5) vcan0 123#11", "(.5) vcan0 123#11", "(3.) vcan0 123#11", "(-3.5) vcan0 123#11",
    "(3.5) vcan0 1_2#11", "(3.6) vcan0 3FF#", "(3.7) vcan0 7ff#aAbB", "(1700000000.1234567) vcan0 1A0#0102",
]


def _odd_log_text() -> str:
    lines = gzip.open(STEP_STEER, "rt").read().splitlines()[:3000]
    rng = random.Random(1)
    out = []
    for line in lines:
        out.append(line)
        if rng.random() < 0.05:
            out.append(rng.choice(ODD_LINES))
    return "\n".join(out)


def _assert_same_frames(path: pathlib.Path, max_frames: int = 65536) -> tuple[int, int]:
    by_line = LogSource(path)
    ref = FrameBlock.from_messages(list(by_line))
    scanned = LogSource(path)
    blocks = list(scanned.blocks(max_frames))
    assert sum(len(b) for b in blocks) == len(ref)
    off = 0
    for b in blocks:
        k = len(b)
        for name in ("t", "can_id", "extended", "kind", "length"):
            np.testing.assert_array_equal(getattr(b, name), getattr(ref, name)[off:off + k], err_msg=name)
        w = min(b.data.shape[1], ref.data.shape[1])
        np.testing.assert_array_equal(b.data[:, :w], ref.data[off:off + k, :w])
        assert not b.data[:, w:].any() and not ref.data[off:off + k, w:].any()
        off += k
    assert [str(p) for p in scanned.problems] == [str(p) for p in by_line.problems]
    assert (scanned.frames, scanned.bad_records) == (by_line.frames, by_line.bad_records)
    return len(ref), scanned.bad_records


@pytest.mark.parametrize("variant", ["lf", "no final newline", "crlf", "bare cr", "gzip", "truncated gzip",
                                     "corrupt gzip"])
def test_the_scanner_reads_a_log_as_the_line_parser_does(tmp_path, variant):
    """Every frame bit for bit (timestamps too), every problem with its line
    number, at two chunk sizes; a bare CR ends a line as in the text reader,
    and a truncated gzip stream loses only its unfinished last line."""
    text = _odd_log_text()
    raw = {"lf": text + "\n", "no final newline": text, "crlf": text.replace("\n", "\r\n"),
           "bare cr": text[:20000] + "\r" + text[20000:]}.get(variant, text + "\n").encode()
    if "gzip" in variant:
        raw = gzip.compress(raw)
        if variant == "truncated gzip":
            raw = raw[: len(raw) * 2 // 3]
        elif variant == "corrupt gzip":
            raw = bytearray(raw)
            raw[len(raw) // 2] ^= 0xFF
            raw = bytes(raw)
        path = tmp_path / "odd.log.gz"
    else:
        path = tmp_path / "odd.log"
    path.write_bytes(raw)
    frames, bad = _assert_same_frames(path)
    assert _assert_same_frames(path, max_frames=300) == (frames, bad)
    assert frames > 1000 and bad > 10  # the odd lines were there and were reported


def test_scanned_timestamps_are_the_decimals_correctly_rounded(tmp_path):
    rng = random.Random(3)
    stamps = [f"{rng.randrange(10 ** 10)}.{rng.randrange(10 ** 6):06d}" for _ in range(3000)]
    stamps += ["0.1", "0.3", "1.", "9007199254740991", "123.4567890123", "1700000000.999999"]
    path = tmp_path / "t.log"
    path.write_text("".join(f"({s}) can0 123#00\n" for s in stamps))
    (block,) = LogSource(path, max_time_jump_s=math.inf).blocks()  # times far apart: only the parsing is tested
    assert block.t.tolist() == [float(s) for s in stamps]


def _field_writer(canonical: str, qualifier: bool, raw: int):
    """(frame ID, function writing ``raw`` into the canonical signal's field,
    or its qualifier's, of a frame, with its E2E CRC made right again):
    frames that pass every check but carry an out-of-range value or a
    sender's invalid mark."""
    from monitor.busio.bitcodec import FieldLayout
    from monitor.busio.crc import e2e_p01_crc
    from monitor.config.loader import default_config_path, load_config_and_mapping

    mapping = load_config_and_mapping(default_config_path())[1]
    sspec = mapping.signals[canonical]
    spec = mapping.messages[sspec.message]
    prot = spec.protection
    lay = FieldLayout.from_signal(sspec.qualifier if qualifier else sspec.signal, spec.message.length)

    def write(data: bytearray) -> bytearray:
        le, be = lay.insert(int.from_bytes(data, "little"), int.from_bytes(data, "big"), raw)
        out = bytearray(be.to_bytes(len(data), "big") if lay.big_endian else le.to_bytes(len(data), "little"))
        out[prot.crc_byte] = e2e_p01_crc(prot.data_id, out, prot.crc_byte)
        return out

    return spec.frame_id, write


def _faulty_frames(n: int = 4000, seed: int = 5) -> list[can.Message]:
    """A real log's frames with gaps, corrupted, repeated, dropped, shortened
    and out-of-order frames, foreign IDs, the wrong ID kind, error and remote
    frames, and valid frames with a qualifier set or a value out of range."""
    rng = random.Random(seed)
    qualified_id, set_qualifier = _field_writer("yaw_rate", True, 1)
    wheel_id, wheel_at_max = _field_writer("wheel_speed_fl", False, (1 << 13) - 1)  # 256 km/h > the 250 maximum
    out: list[can.Message] = []
    for k, msg in enumerate(LogSource(STEP_STEER)):
        if len(out) >= n:
            break
        if 300 < k < 420 or 1500 < k < 1530:
            continue  # two gaps: every message times out, then recovers
        u = rng.random()
        t, ident, data = msg.timestamp, msg.arbitration_id, bytearray(msg.data)
        if ident == qualified_id and 2000 < k < 2200:
            data = set_qualifier(data)  # the sender marks yaw rate and accelerations invalid
        elif ident == wheel_id and 2600 < k < 2700:
            data = wheel_at_max(data)  # out of range
        elif u < 0.02:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)  # CRC error, or a changed value
        elif u < 0.03:
            data[-1] ^= 0x5A
        elif u < 0.05:
            out.append(msg)  # repeated counter
        elif u < 0.07:
            continue  # lost
        elif u < 0.08:
            data = data[:-1]  # too short
        elif u < 0.085:
            data = data + b"\x00"  # too long
        elif u < 0.087:
            data = data + bytes(62)  # longer than any CAN frame (a corrupt record)
        elif u < 0.09:
            t -= 0.03  # out of order
        elif u < 0.095:
            out.append(can.Message(timestamp=t, arbitration_id=0x7A5, data=b"\x01\x02", is_extended_id=False))
        elif u < 0.10:
            out.append(can.Message(timestamp=t, arbitration_id=ident, data=bytes(data), is_extended_id=True))
        elif u < 0.105:
            out.append(can.Message(timestamp=t, is_error_frame=True, check=False))
        elif u < 0.11:
            out.append(can.Message(timestamp=t, arbitration_id=ident, is_remote_frame=True, dlc=len(data),
                                   is_extended_id=False))
        out.append(can.Message(timestamp=t, arbitration_id=ident, data=bytes(data), is_extended_id=msg.is_extended_id))
    return out


def _reference_cycles(decoder, frames, keys, period_s, sched=None):
    """(t, trigger, snapshot) of every cycle, frame by frame (the replay's rule)."""
    out = []
    last = -math.inf
    for t, key in (sched or CycleScheduler(period_s, keys)).run(frames, decoder.feed):
        t = last = cycle_time(t, last)
        out.append((t, "key" if key else "timer", decoder.snapshot(t)))
    return out


def _compiled_cycles(decoder, frames, keys, period_s, capacity, sched=None):
    bd = BlockDecoder(decoder, keys, capacity=capacity)
    # several blocks, cycles cut by the capacity inside them
    blocks = (FrameBlock.from_messages(frames[lo:lo + 777]) for lo in range(0, len(frames), 777))
    sched = sched or CycleScheduler(period_s, keys)
    return [(t, "key" if key else "timer", bd.snapshot(j)) for t, key, j in bd.run(blocks, sched)]


def _same_value(a, b) -> bool:
    return a == b or (a != a and b != b)


def _assert_same_snapshots(ref, got):
    assert len(got) == len(ref)
    not_ok = 0
    for (t0, trig0, s0), (t1, trig1, s1) in zip(ref, got):
        assert (t0, trig0) == (t1, trig1)
        assert s1.time == s0.time and list(s1) == list(s0)
        for name in s0:
            a, b = s0[name], s1[name]
            assert a.status is b.status, (t0, name, a, b)
            assert _same_value(a.value, b.value) and _same_value(a.timestamp, b.timestamp), (t0, name, a, b)
            not_ok += a.status.name != "OK"
        assert [sv.status for sv in s1.canonical()] == [sv.status for sv in s0.canonical()]
        u0, u1 = s0.usable_values(), s1.usable_values()
        assert all(map(_same_value, u0, u1))
        # the list readers the pipeline uses (the compiled path's snapshots hold them as columns)
        assert s1.statuses() == s0.statuses() and all(map(_same_value, s1.timestamps(), s0.timestamps()))
        names = (*CANONICAL_NAMES, "not_a_signal")
        assert [n in s1 for n in names] == [n in s0 for n in names] and len(s1) == len(s0)
    return not_ok


@pytest.mark.parametrize("derived", [False, True])
def test_compiled_decoding_gives_every_cycle_the_reference_snapshot_under_faults(default_config, default_mapping,
                                                                               derived_request_mapping, derived):
    """Frame by frame (SignalDecoder.feed, CycleScheduler) and compiled
    (BlockDecoder, cycles cut by a capacity of 7 and blocks of 777 frames)
    give the same cycles, every snapshot the same values, times and
    statuses, and the decoders the same counters."""
    mapping = derived_request_mapping if derived else default_mapping
    keys = key_message_ids(mapping, default_config.service.key_messages)
    frames = _faulty_frames()
    ref_dec, dec = SignalDecoder(mapping), SignalDecoder(mapping)
    ref_sched, sched = CycleScheduler(0.01, keys), CycleScheduler(0.01, keys)
    ref = _reference_cycles(ref_dec, frames, keys, 0.01, ref_sched)
    got = _compiled_cycles(dec, frames, keys, 0.01, capacity=7, sched=sched)
    not_ok = _assert_same_snapshots(ref, got)
    assert dec.counters() == ref_dec.counters()
    # the scheduler is left as frame by frame leaves it (its counts go into the replay's summary;
    # popped_key only says what the last pop_deadline popped)
    state = [k for k in CycleScheduler.__slots__ if k != "popped_key"]
    assert [getattr(sched, k) for k in state] == [getattr(ref_sched, k) for k in state]
    assert ref_sched.key_bursts + ref_sched.deferred_keys > 0
    c = ref_dec.counters()
    # the faults were there: every kind of rejection, timeouts, and signals not OK in many cycles
    assert {"crc_error", "length_error", "repeated"} <= set(c.rejected) and c.timeouts > 5 and c.lost > 10
    assert c.unknown > 10 and c.ignored > 10 and not_ok > 500 and c.qualifier_invalid > 20 and c.range_violations > 5
    assert sum(trig == "timer" for _, trig, _ in ref) > 20
    if derived:
        assert {"requested_torque", "requested_bias"} <= set(got[-1][2])


def test_snapshots_asked_out_of_order_or_skipped_are_the_reference_ones(default_config, default_mapping):
    """The compiled snapshot is made from the previous cycle's and the
    fields that changed; asked in another order, or with cycles skipped
    (in a block and across calls), each is still the reference one."""
    keys = key_message_ids(default_mapping, default_config.service.key_messages)
    frames = _faulty_frames(3000, seed=13)
    ref = _reference_cycles(SignalDecoder(default_mapping), frames, keys, 0.01)
    sched = CycleScheduler(0.01, keys)
    sched.start(frames[0].timestamp)
    state = BlockDecoder.scheduler_state(sched)
    bd = BlockDecoder(SignalDecoder(default_mapping), keys, capacity=50)
    block = FrameBlock.from_messages(frames)
    plans = bd.frame_plans(block)
    rng = random.Random(2)
    got, want = [], []
    start = done = 0
    while start < len(block):
        n, start = bd.cycles(block, start, plans, state)
        order = list(range(n))
        how = rng.choice(["in order", "reversed", "shuffled", "first half", "none"])
        if how == "reversed":
            order.reverse()
        elif how == "shuffled":
            rng.shuffle(order)
        elif how == "first half":
            order = order[: n // 2]
        elif how == "none":
            order = []
        for j in order:
            got.append((float(bd.cycle_t[j]), "timer" if bd.cycle_trigger[j] == TRIGGER_TIMER else "key",
                        bd.snapshot(j)))
            want.append(ref[done + j])
        done += n
    assert done == len(ref) and len(got) > 300
    _assert_same_snapshots(want, got)
    with pytest.raises(IndexError):
        bd.snapshot(n)


def test_decoding_can_go_on_frame_by_frame_after_a_compiled_part(default_config, default_mapping):
    """store() leaves the decoder as if it had fed the frames itself: frames
    fed after it, and a second compiled part, answer as the reference."""
    keys = key_message_ids(default_mapping, default_config.service.key_messages)
    frames = _faulty_frames(3000, seed=9)
    ref_dec, dec = SignalDecoder(default_mapping), SignalDecoder(default_mapping)
    for m in frames[:1000]:
        ref_dec.feed(m)
        dec.feed(m)
    bd = BlockDecoder(dec, keys)  # takes the decoder's state
    block = FrameBlock.from_messages(frames[1000:2000])
    sched = CycleScheduler(0.01, keys)  # never started: no timer cycles
    state = BlockDecoder.scheduler_state(sched)
    n, nxt = bd.cycles(block, 0, bd.frame_plans(block), state)
    assert nxt == len(block) and n > 50
    bd.store()
    for m in frames[1000:2000]:
        ref_dec.feed(m)
    for m in frames[2000:]:
        ref_dec.feed(m)
        dec.feed(m)
    t = frames[-1].timestamp + 0.004
    assert dec.counters() == ref_dec.counters()
    for name, sv in ref_dec.snapshot(t).items():
        other = dec.snapshot(t)[name]
        assert other.status is sv.status and _same_value(other.value, sv.value), name


def test_decoders_the_compiled_path_does_not_cover_are_named(default_mapping):
    dec = SignalDecoder(default_mapping)
    assert unsupported_reason(dec) is None
    plan = next(iter(dec.plans.values()))
    plan.slow = True
    assert plan.name in unsupported_reason(dec)
    with pytest.raises(ValueError, match="multiplexed"):
        BlockDecoder(dec, ())

    class Other(SignalDecoder):
        pass

    assert "Other" in unsupported_reason(Other(default_mapping))


def _write_faulty_log(path: pathlib.Path) -> None:
    lines = []
    for m in _faulty_frames(6000, seed=11):
        if m.is_error_frame:
            lines.append(f"({m.timestamp:.6f}) vcan0 20000080#0000000000000000")
        elif m.is_remote_frame:
            lines.append(f"({m.timestamp:.6f}) vcan0 {m.arbitration_id:03X}#R")
        else:
            ident = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
            lines.append(f"({m.timestamp:.6f}) vcan0 {ident}#{bytes(m.data).hex().upper()}")
    lines.insert(2000, "not a frame")
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("log", ["step_steer_65kmh_mu1.0_excitation.log.gz", "faulty"])
def test_compiled_and_frame_by_frame_replays_write_the_same_files(default_config, default_mapping, tmp_path, log):
    from monitor.runtime.core import load_region_lookup

    lookup = load_region_lookup(default_config)
    if log == "faulty":
        path = tmp_path / "faulty.log"
        _write_faulty_log(path)
    else:
        path = REPLAY / log
    results = {}
    for compiled in (False, True):
        out = tmp_path / f"out-{compiled}"
        r = replay_log(path, build_core(default_config, default_mapping, lookup=lookup),
                       period_s=default_config.bus.command_period_s, out_dir=out, plots=False, compiled=compiled)
        summary = json.loads((out / "summary.json").read_text())
        for key in ("replay_wall_s", "replay_speed_x_realtime"):
            summary.pop(key)
        results[compiled] = (out, r, summary)
    (out0, r0, s0), (out1, r1, s1) = results[False], results[True]
    assert filecmp.cmp(out0 / "cycles.csv", out1 / "cycles.csv", shallow=False)
    assert s1 == s0
    assert (r1.frames, r1.cycles, r1.duration_s) == (r0.frames, r0.cycles, r0.duration_s)
    assert [str(p) for p in r1.problems] == [str(p) for p in r0.problems]
    if log == "faulty":
        assert r0.problems and s0["rejected_frames"].get("crc_error", 0) > 10
    else:
        assert any(tr["command"] == "ACTIVATE" for tr in s0["transitions"])


def test_the_cli_replays_frame_by_frame_on_request_with_the_same_outputs(tmp_path):
    """`stabmon replay --frame-by-frame` (the reference path, to cross-check a
    result) writes what the default compiled path writes."""
    import subprocess
    import sys

    log = REPLAY / "step_steer_65kmh_mu0.3_excitation.log.gz"
    outs = {}
    for flag in ([], ["--frame-by-frame"]):
        out = tmp_path / ("ref" if flag else "compiled")
        proc = subprocess.run([sys.executable, "-m", "monitor", "replay", str(log), "--no-plots", "--jobs", "1",
                               "--out", str(out), *flag], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        outs[bool(flag)] = out / "step_steer_65kmh_mu0.3_excitation"
    assert (outs[True] / "cycles.csv").read_bytes() == (outs[False] / "cycles.csv").read_bytes()
    a, b = (json.loads((d / "summary.json").read_text()) for d in outs.values())
    for s in (a, b):
        s.pop("replay_wall_s"), s.pop("replay_speed_x_realtime")
    assert a == b and a["verdict"]["ok"] is True


def test_a_decoder_the_compiled_path_does_not_cover_is_replayed_frame_by_frame(default_config, default_mapping,
                                                                               monkeypatch, caplog):
    import logging

    import monitor.replay.engine as replay_mod
    from monitor.runtime.core import load_region_lookup

    lookup = load_region_lookup(default_config)
    log = REPLAY / "straight_30kmh_mu1.0_excitation.log.gz"
    ref = replay_log(log, build_core(default_config, default_mapping, lookup=lookup), period_s=0.01, compiled=False)
    monkeypatch.setattr(replay_mod, "unsupported_reason", lambda decoder: "message X is multiplexed")
    monkeypatch.setattr(replay_mod, "BlockDecoder", None)  # must not be used
    with caplog.at_level(logging.INFO, logger="stabmon.replay"):
        got = replay_log(log, build_core(default_config, default_mapping, lookup=lookup), period_s=0.01)
    assert "decoded frame by frame (message X is multiplexed)" in caplog.text
    assert repr(got.table.rows) == repr(ref.table.rows) and got.cycles == ref.cycles >= 1000


@pytest.mark.parametrize("name", ["drive.asc", "drive.blf", "drive.trc"])
def test_other_formats_take_the_compiled_path_with_the_same_result(default_config, default_mapping, tmp_path, name):
    """Formats other than candump are read as python-can messages and packed
    into FrameBlocks: the same frames, and the same replay, as frame by frame."""
    from monitor.runtime.core import load_region_lookup

    frames = [m for _, m in zip(range(4000), LogSource(STEP_STEER))]
    path = tmp_path / name
    with can.Logger(str(path)) as writer:
        for m in frames:
            writer.on_message_received(m)
    blocks = list(LogSource(path).blocks(max_frames=1500))
    assert [len(b) for b in blocks] == [1500, 1500, 1000]
    ref = FrameBlock.from_messages(list(LogSource(path)))
    np.testing.assert_array_equal(np.concatenate([b.t for b in blocks]), ref.t)
    np.testing.assert_array_equal(np.concatenate([b.data for b in blocks]), ref.data)
    lookup = load_region_lookup(default_config)
    runs = [replay_log(path, build_core(default_config, default_mapping, lookup=lookup), period_s=0.01,
                       compiled=compiled) for compiled in (False, True)]
    assert runs[0].cycles > 500 and repr(runs[1].table.rows) == repr(runs[0].table.rows)
    assert runs[1].summary["rejected_frames"] == runs[0].summary["rejected_frames"]
