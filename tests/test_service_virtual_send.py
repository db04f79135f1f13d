"""BusLink sends with python-can's own send: on the virtual bus every other
participant gets the frame, and a send on a closed bus drops the link."""

from __future__ import annotations

import uuid

import can

from monitor.runtime.busio_link import BusLink, BusSettings


def _frame():
    return can.Message(arbitration_id=0x80, data=bytes(range(8)), is_extended_id=False, timestamp=5.0)


def test_closed_bus_fails_and_link_reports_it():
    ch = f"vs-{uuid.uuid4().hex}"
    peer = can.Bus(interface="virtual", channel=ch)
    try:
        link = BusLink(BusSettings("virtual", ch, {}, "test"))
        assert link.open()
        assert link.send(_frame())
        got = peer.recv(0.1)
        assert got is not None and got.arbitration_id == 0x80 and bytes(got.data) == bytes(range(8))
        link.bus.shutdown()
        assert link.send(_frame()) is False  # a failed send drops the link
        assert not link.up and link.errors == 1
    finally:
        peer.shutdown()


def test_other_buses_use_their_own_send_and_get_the_receive_filters():
    class Plain(can.BusABC):
        def __init__(self, **kw):
            super().__init__(channel="plain", **kw)
            self.sent = []

        def send(self, msg, timeout=None):
            self.sent.append(msg)

        def _recv_internal(self, timeout):
            return None, False

    made = []
    link = BusLink(BusSettings("plain", "x", {}, "test"),
                   factory=lambda **kw: made.append(kw) or Plain(can_filters=kw.get("can_filters")))
    link.set_receive_ids(frozenset({0x80, 0x18DAF110}))
    assert link.open() and link.send(_frame())
    bus = link.bus
    assert bus.sent and bus.sent[0].arbitration_id == 0x80
    assert made[0]["can_filters"] == [{"can_id": 0x80, "can_mask": 0x7FF, "extended": False},
                                      {"can_id": 0x18DAF110, "can_mask": 0x1FFFFFFF, "extended": True}]
    assert bus.filters == made[0]["can_filters"]
    link.set_receive_ids(frozenset({0x81}))  # a change reaches the open bus
    assert bus.filters == [{"can_id": 0x81, "can_mask": 0x7FF, "extended": False}]
    link.close()
