"""BusLink's send on python-can's virtual bus delivers what VirtualBus.send
delivers (without deep copies), and fails as it does on a closed bus."""

from __future__ import annotations

import uuid

import can
import pytest

from monitor.runtime.busio_link import BusLink, BusSettings, virtual_sender

FIELDS = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "is_fd", "bitrate_switch",
          "error_state_indicator", "dlc", "channel", "is_rx")


def _frames():
    return [
        can.Message(arbitration_id=0x80, data=bytes(range(8)), is_extended_id=False, timestamp=5.0),
        can.Message(arbitration_id=0x1ABCDE, data=b"\x01\x02", is_extended_id=True),
        can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
        can.Message(arbitration_id=0x7F0, data=bytes(range(64)), is_fd=True, bitrate_switch=True, is_extended_id=False),
    ]


@pytest.mark.parametrize("own, preserve", [(False, False), (True, False), (False, True)])
def test_same_delivery_as_virtual_bus_send(own, preserve):
    ch = f"vs-{uuid.uuid4().hex}"
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=own, preserve_timestamps=preserve)
    rx1 = can.Bus(interface="virtual", channel=ch)
    rx2 = can.Bus(interface="virtual", channel=ch)
    try:
        fast = virtual_sender(tx)
        assert fast is not None
        for m in _frames():
            tx.send(m)
            fast(m)
            for bus in ([rx1, rx2] + ([tx] if own else [])):
                a, b = bus.recv(0.1), bus.recv(0.1)
                assert a is not None and b is not None
                assert [getattr(a, f) for f in FIELDS] == [getattr(b, f) for f in FIELDS]
                assert bytes(a.data) == bytes(b.data) == (b"" if m.is_remote_frame else bytes(m.data))
                assert (b.timestamp == m.timestamp) if preserve else abs(b.timestamp - a.timestamp) < 1.0
                assert b.data is not m.data
            assert rx1.recv(0) is None
        # each receiver gets a message of its own
        fast(_frames()[0])
        a, b = rx1.recv(0.1), rx2.recv(0.1)
        assert a is not b and a.data is not b.data
    finally:
        for bus in (tx, rx1, rx2):
            bus.shutdown()


def test_closed_bus_fails_like_virtual_bus_and_link_reports_it():
    ch = f"vs-{uuid.uuid4().hex}"
    peer = can.Bus(interface="virtual", channel=ch)
    try:
        link = BusLink(BusSettings("virtual", ch, {}, "test"))
        assert link.open()
        fast = virtual_sender(link.bus)
        assert link.send(_frames()[0]) and peer.recv(0.1) is not None
        link.bus.shutdown()
        with pytest.raises(can.CanOperationError):
            fast(_frames()[0])
        assert link.send(_frames()[0]) is False  # a failed send drops the link
        assert not link.up and link.errors == 1
    finally:
        peer.shutdown()


def test_other_buses_use_their_own_send():
    class Plain(can.BusABC):
        def __init__(self):
            super().__init__(channel="plain")
            self.sent = []

        def send(self, msg, timeout=None):
            self.sent.append(msg)

        def _recv_internal(self, timeout):
            return None, False

    bus = Plain()
    assert virtual_sender(bus) is None
    link = BusLink(BusSettings("plain", "x", {}, "test"), factory=lambda **kw: bus)
    assert link.open() and link.send(_frames()[0])
    assert bus.sent and bus.sent[0].arbitration_id == 0x80
    link.close()
