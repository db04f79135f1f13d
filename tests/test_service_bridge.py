"""The process bridge (monitor.sim.bus_bridge): a CAN participant in a
spawned process talking on this process's python-can virtual bus."""

from __future__ import annotations

import contextlib
import logging
import time
import uuid

import can
import pytest

from monitor.sim.bus_bridge import ParticipantProcess, message_fields, message_from_fields

ECHO_OFFSET = 0x100


def echo_participant(bus, stop, n_own: int) -> None:
    """Sends ``n_own`` frames 0x10.. in one batch and a log line, then answers
    every frame it receives with the same data on ID + ECHO_OFFSET."""
    bus.send_batch([can.Message(arbitration_id=0x10 + i, data=bytes([i, 2 * i]), is_extended_id=False)
                    for i in range(n_own)])
    bus.send_log(logging.INFO, "echo participant up", {"event": "echo_up", "n": n_own})
    while not stop.is_set():
        msg = bus.recv(0.05)
        if msg is not None:
            bus.send(can.Message(arbitration_id=msg.arbitration_id + ECHO_OFFSET, data=msg.data,
                                 is_extended_id=msg.is_extended_id))


def test_fields_round_trip_keeps_id_data_and_flags():
    for msg in (can.Message(timestamp=12.5, arbitration_id=0x1ABCDEF0, data=b"\x01\x02\x03", is_extended_id=True),
                can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=0, is_extended_id=False),
                can.Message(arbitration_id=0x123, data=bytes(range(12)), is_fd=True, bitrate_switch=True,
                            is_extended_id=False)):
        back = message_from_fields(message_fields(msg))
        assert back.equals(msg, timestamp_delta=0.0, check_channel=False, check_direction=False)


def test_participant_process_frames_and_logs_cross_both_ways(caplog):
    channel = f"bridge-test-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    part = ParticipantProcess(echo_participant, (5,), channel=channel, name="echo", logger="stabmon.test_echo")
    caplog.set_level(logging.INFO, logger="stabmon.test_echo")
    part.start()
    try:
        own = []
        deadline = time.monotonic() + 30.0  # spawning imports the package
        while len(own) < 5 and time.monotonic() < deadline:
            m = bus.recv(0.1)
            if m is not None:
                own.append(m)
        assert [(m.arbitration_id, bytes(m.data)) for m in own] == [(0x10 + i, bytes([i, 2 * i])) for i in range(5)]
        # python-can stamps the frames on arrival on this process's bus
        assert all(abs(m.timestamp - time.time()) < 30.0 for m in own)
        sent = [can.Message(arbitration_id=0x200 + i, data=bytes([i] * 8), is_extended_id=False) for i in range(20)]
        for m in sent:
            bus.send(m)
        echoed = []
        deadline = time.monotonic() + 10.0
        while len(echoed) < len(sent) and time.monotonic() < deadline:
            m = bus.recv(0.1)
            if m is not None:
                echoed.append(m)
        assert [(m.arbitration_id, bytes(m.data)) for m in echoed] == [
            (m.arbitration_id + ECHO_OFFSET, bytes(m.data)) for m in sent]
        assert part.bridge.frames_in == 5 + len(sent) and part.bridge.frames_out == len(sent)
        assert part.bridge.records.get("echo_up") == 1
        assert any(r.getMessage() == "echo participant up" and r.fields == {"event": "echo_up", "n": 5}
                   for r in caplog.records)
    finally:
        code = part.stop()
        bus.shutdown()
    assert code == 0, "the participant should end on its stop event, not be terminated"


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_stopped_participant_closes_the_bridge(method):
    channel = f"bridge-test-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    part = ParticipantProcess(echo_participant, (3,), channel=channel, name="echo", start_method=method)
    part.start()
    got = [bus.recv(30.0) for _ in range(3)]
    bus.shutdown()
    assert [m.arbitration_id for m in got if m is not None] == [0x10, 0x11, 0x12]
    part.stop()
    assert part.bridge.closed.wait(2.0)
    assert part.process.exitcode == 0


def test_bridge_delivers_to_a_filtered_link_only_the_ids_it_wants():
    """A BusLink with receive_ids (python-can's receive filters) gets only
    those IDs from the bridge; an unfiltered bus on the same channel still
    gets every frame."""
    from monitor.runtime.busio_link import BusLink, BusSettings

    channel = f"bridge-test-{uuid.uuid4().hex}"
    link = BusLink(BusSettings("virtual", channel, {}, "test"))
    link.set_receive_ids(frozenset({0x11, 0x13}))
    assert link.open()
    everyone = can.Bus(interface="virtual", channel=channel)
    part = ParticipantProcess(echo_participant, (5,), channel=channel, name="echo", logger="stabmon.test_echo")
    part.start()
    try:
        got, all_ids = [], []
        deadline = time.monotonic() + 30.0
        while len(all_ids) < 5 and time.monotonic() < deadline:
            m = everyone.recv(0.1)
            if m is not None:
                all_ids.append(m.arbitration_id)
        while (m := link.recv(0.2)) is not None:
            got.append(m.arbitration_id)
        assert all_ids == [0x10, 0x11, 0x12, 0x13, 0x14]
        assert got == [0x11, 0x13]
        # the link's own sends go to the unfiltered receiver as before
        assert link.send(can.Message(arbitration_id=0x99, data=b"\x01", is_extended_id=False))
        assert everyone.recv(1.0).arbitration_id == 0x99
    finally:
        part.stop()
        link.close()
        everyone.shutdown()


def test_forward_ids_keep_other_frames_from_the_participant():
    """Frames sent by a BusLink (the daemon's sends) that the participant
    does not take do not cross the pipe."""
    from monitor.runtime.busio_link import BusLink, BusSettings

    channel = f"bridge-test-{uuid.uuid4().hex}"
    link = BusLink(BusSettings("virtual", channel, {}, "test"))
    assert link.open()
    bus = link.bus
    part = ParticipantProcess(echo_participant, (1,), channel=channel, forward_ids=(0x201,), name="echo",
                              logger="stabmon.test_echo")
    part.start()
    try:
        assert bus.recv(30.0).arbitration_id == 0x10  # the participant is up
        for i in (0x202, 0x201, 0x203):
            assert link.send(can.Message(arbitration_id=i, data=b"\x05", is_extended_id=False))
        echoes = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not echoes:
            m = bus.recv(0.1)
            if m is not None:
                echoes.append(m.arbitration_id)
        time.sleep(0.3)
        while (m := bus.recv(0.05)) is not None:
            echoes.append(m.arbitration_id)
        assert echoes == [0x201 + ECHO_OFFSET]
        assert part.bridge.frames_out == 1
    finally:
        part.stop()
        link.close()


@pytest.mark.parametrize("sender_stamps", [True, False])
def test_sender_stamps_keep_the_send_time_however_late_the_bridge_puts_the_frame(sender_stamps):
    import multiprocessing

    from monitor.sim.bus_bridge import BusBridge, PipeBus

    channel = f"bridge-test-{uuid.uuid4().hex}"
    up_rx, up_tx = multiprocessing.Pipe(duplex=False)
    down_rx, down_tx = multiprocessing.Pipe(duplex=False)
    participant = PipeBus(up_tx, down_rx, stamp_sends=sender_stamps)
    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=sender_stamps)
    receiver = can.Bus(interface="virtual", channel=channel)
    t_sent = time.time()
    participant.send_batch([can.Message(arbitration_id=0x42, data=b"\x01", is_extended_id=False, timestamp=3.0)])
    time.sleep(0.2)  # the bridge (the daemon's process) is late
    bridge = BusBridge(bus, up_rx, down_tx)
    bridge.start()
    try:
        got = receiver.recv(2.0)
        assert got is not None and got.arbitration_id == 0x42
        if sender_stamps:
            assert t_sent <= got.timestamp < t_sent + 0.1
        else:
            assert got.timestamp >= t_sent + 0.2
    finally:
        bridge.stop()
        participant.shutdown()
        for b in (bus, receiver):
            b.shutdown()


def _quiet(bridge, still_s: float = 0.2, timeout_s: float = 5.0) -> None:
    """Wait until the bridge's counts stop changing for ``still_s``."""
    deadline = time.monotonic() + timeout_s
    last, since = None, time.monotonic()
    while time.monotonic() < deadline:
        now = (bridge.frames_in, bridge.dropped_at_source)
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= still_s:
            return
        time.sleep(0.01)


@contextlib.contextmanager
def _filtered_bridge(deliver_ids=(0x10,)):
    """A PipeBus participant bridged onto a virtual bus whose receivers want
    only ``deliver_ids`` (None: every ID); yields (participant, bridge, a
    receiver, the channel) and takes it all down after."""
    import multiprocessing

    from monitor.sim.bus_bridge import BusBridge, PipeBus

    channel = f"bridge-test-{uuid.uuid4().hex}"
    up_rx, up_tx = multiprocessing.Pipe(duplex=False)
    down_rx, down_tx = multiprocessing.Pipe(duplex=False)
    participant = PipeBus(up_tx, down_rx)
    bus = can.Bus(interface="virtual", channel=channel)
    receiver = can.Bus(interface="virtual", channel=channel)
    bridge = BusBridge(bus, up_rx, down_tx, forward_ids=(), deliver_ids=deliver_ids)
    bridge.start()
    try:
        yield participant, bridge, receiver, channel
    finally:
        bridge.stop()
        participant.shutdown()
        for b in (bus, receiver):
            b.shutdown()


def _burst(participant, k: int) -> None:
    """One wanted frame (0x10, data k) and nine foreign ones (0x99)."""
    participant.send_batch([can.Message(arbitration_id=0x10, data=bytes([k]), is_extended_id=False)]
                           + [can.Message(arbitration_id=0x99, data=b"\x00", is_extended_id=False)] * 9)


def _burst_until_wanted(participant, wanted) -> None:
    """Send bursts until the participant has been told ``wanted`` (5 s at most)."""
    deadline = time.monotonic() + 5.0
    while participant.wanted != wanted and time.monotonic() < deadline:
        _burst(participant, 0)
        time.sleep(0.01)
    assert participant.wanted == wanted


def test_frames_no_receiver_wants_stay_in_the_participant_and_are_counted():
    """Receivers that want 0x10 only: once the bridge has told the
    participant, the participant sends only 0x10 across the pipe; the 0x99
    flood is counted at the source (as a kernel filter would drop it), and
    every 0x10 frame still arrives."""
    with _filtered_bridge() as (participant, bridge, receiver, _):
        _burst_until_wanted(participant, frozenset({0x10}))
        _quiet(bridge)  # what was sent so far has been handled
        in_before, src_before = bridge.frames_in, participant.dropped
        for k in range(1, 51):
            _burst(participant, k)
        participant.shutdown()  # reports what is left to report
        deadline = time.monotonic() + 5.0
        while bridge.dropped_at_source < participant.dropped and time.monotonic() < deadline:
            time.sleep(0.01)
        assert participant.dropped - src_before == 450
        assert bridge.dropped_at_source == participant.dropped  # every drop reported
        assert bridge.frames_in - in_before == 50  # only the wanted frames crossed the pipe
        got = []
        while (m := receiver.recv(0.2)) is not None:
            got.append(m)
        assert [m.data[0] for m in got if m.arbitration_id == 0x10][-50:] == list(range(1, 51))
        assert all(m.arbitration_id == 0x10 for m in got)


def test_a_bridge_without_deliver_ids_delivers_every_frame():
    with _filtered_bridge(None) as (participant, _, receiver, _):
        _burst(participant, 7)
        got = []
        while (m := receiver.recv(0.5)) is not None:
            got.append((m.arbitration_id, bytes(m.data)))
        assert got == [(0x10, b"\x07")] + [(0x99, b"\x00")] * 9 and participant.wanted is None
