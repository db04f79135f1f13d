"""The kernel's CAN stack on a real vcan0: python-can socketcan, can-utils, flood figures.

These need no daemon; they check the tools the daemon tests build on. They run
directly where vcan0 exists, else all in one QEMU guest boot (tests/vcan).
"""

from __future__ import annotations

import subprocess
import time

import can
import pytest

from tests.vcan.canutils import Frame, Process, Recorder, cansend, format_candump_line, link_counters, missing_tools
from tests.vcan.flood import BusReader, measure_flood

pytest_plugins = ["tests.vcan.pytest_plugin"]
pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"


def _bus(**kwargs) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=CHANNEL, **kwargs)


def _needs(*tools: str) -> None:
    missing = missing_tools(tools)
    if missing:
        pytest.skip(f"can-utils programs missing: {', '.join(missing)} (apt-get install can-utils)")


def test_python_can_socketcan_sends_and_receives_on_vcan0():
    """Frames sent by one python-can bus arrive unchanged and in order at another; kernel filters apply."""
    sent = [
        can.Message(arbitration_id=0x080, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE12, data=b"\x01\x02\x03", is_extended_id=True),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
    ]
    with _bus() as tx, _bus() as rx, _bus(can_filters=[{"can_id": 0x080, "can_mask": 0x7FF, "extended": False}]) as only_080:
        for msg in sent:
            tx.send(msg)
        got = [rx.recv(timeout=10) for _ in sent]
        filtered = [only_080.recv(timeout=10)]
        assert only_080.recv(timeout=0.5) is None, "the kernel filter let a non-0x080 frame through"
        assert tx.recv(timeout=0.5) is None, "receive_own_messages=False but the sender saw its own frame"
    assert all(m is not None for m in got), f"frames lost: {got}"
    for want, have in zip(sent, got):
        assert have.arbitration_id == want.arbitration_id
        assert have.is_extended_id == want.is_extended_id
        assert have.is_remote_frame == want.is_remote_frame
        assert have.dlc == want.dlc
        if not want.is_remote_frame:
            assert bytes(have.data) == bytes(want.data)
        assert have.channel == CHANNEL
    stamps = [m.timestamp for m in got]
    assert stamps == sorted(stamps), "kernel receive timestamps not monotonic"
    assert abs(stamps[0] - time.time()) < 60, "socketcan timestamps are not wall-clock seconds"
    assert filtered[0] is not None and filtered[0].arbitration_id == 0x080


def test_candump_log_records_what_cansend_sends(tmp_path):
    """``candump -L`` writes every ``cansend`` frame (standard, extended, empty, RTR) in order."""
    _needs("candump", "cansend")
    frames = [
        (0x080, b"\x11\x22\x33\x44\x55\x66\x77\x88", False),
        (0x1F334455, b"\xde\xad\xbe\xef", True),
        (0x3F0, b"", False),
    ]
    with Recorder(tmp_path / "rec.log", CHANNEL) as recorder:
        recorder.wait_ready()
        before = len(recorder.frames())
        for can_id, data, _ in frames:
            cansend(CHANNEL, can_id, data)
        subprocess.run(["cansend", CHANNEL, "123#R"], check=True, timeout=30)
        deadline = time.monotonic() + 20
        while len(recorder.frames()) < before + 4 and time.monotonic() < deadline:
            time.sleep(0.1)
        code = recorder.stop()
    assert code == 0, recorder.text()
    recorded = recorder.frames()  # without the readiness probes
    assert [(f.can_id, f.data, f.extended) for f in recorded[:3]] == frames
    assert recorded[3].can_id == 0x123 and recorded[3].remote
    assert len(recorded) == 4
    assert all(f.channel == CHANNEL for f in recorded)
    assert [f.t for f in recorded] == sorted(f.t for f in recorded)
    # the log is in the format canplayer and cantools read back
    lines = (tmp_path / "rec.log").read_text().splitlines()
    assert format_candump_line(recorded[0]) in lines


def test_canplayer_replays_a_log_no_faster_than_recorded(tmp_path):
    """``canplayer`` keeps the log's timing (never early) and maps the log's channel onto vcan0."""
    _needs("candump", "canplayer", "cansend")
    period = 0.05
    n = 20
    log = tmp_path / "play.log"
    log.write_text(
        "\n".join(format_candump_line(Frame(1000.0 + i * period, "can7", 0x1B0, bytes([i, 0xA5]), False)) for i in range(n))
        + "\n"
    )
    with Recorder(tmp_path / "rec.log", CHANNEL) as recorder:
        recorder.wait_ready()
        with Process(["canplayer", "-I", str(log), f"{CHANNEL}=can7"], tmp_path / "canplayer.out") as player:
            code = player.wait(60)
        assert code == 0, player.text()
        deadline = time.monotonic() + 20
        while len([f for f in recorder.frames() if f.can_id == 0x1B0]) < n and time.monotonic() < deadline:
            time.sleep(0.1)
        recorder.stop()
    played = [f for f in recorder.frames() if f.can_id == 0x1B0]
    assert [f.data for f in played] == [bytes([i, 0xA5]) for i in range(n)]
    span = played[-1].t - played[0].t
    # canplayer sleeps until each frame's time: the replay can be late, never early
    assert span >= (n - 1) * period * 0.98, f"replayed {n} frames in {span:.3f} s, log spans {(n - 1) * period:.3f} s"


def test_cangen_flood_offered_against_python_can_reader(tmp_path, record_property):
    """Measure ``cangen -g 0`` frames/s offered on vcan0 against what one python-can reader receives."""
    _needs("cangen")
    with BusReader(channel=CHANNEL) as reader:
        result = measure_flood(tmp_path, duration_s=5.0, channel=CHANNEL, reader=reader)
    for name, value in result.properties():
        record_property(name, value)
    record_property("flood_offered", result.offered)
    record_property("flood_received", result.received)
    assert result.offered > 0, "cangen offered nothing"
    assert result.received > 0, "the python-can reader received no flood frame"
    assert result.out_of_order == 0, "the kernel delivered flood frames out of order or twice"
    # the payload counter cannot run ahead of what the kernel transmitted
    assert result.span <= result.offered
    assert result.received <= result.span
    assert result.other_frames == 0, "frames other than the flood appeared on an otherwise idle vcan0"
    counters = link_counters(CHANNEL)
    assert counters["tx_packets"] >= result.offered
