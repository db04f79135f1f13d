"""What the daemon adds to python-can's SocketCAN bus: the receive filter
list for its IDs and the count of frames the kernel's filter kept away
(monitor.runtime.socketcan_io), on a socket pair (no CAN support needed; the
real vcan0 path runs in the vcan tests)."""

from __future__ import annotations

import socket

import pytest
from can.interfaces.socketcan import SocketcanBus


class _FakeSocketcanBus(SocketcanBus):
    """A SocketcanBus whose socket is one end of a datagram socket pair."""

    def __init__(self, sock: socket.socket, channel: str = "vcan0", **kw):  # noqa: D107 - no super(): no CAN here
        self.socket = sock
        self.channel = channel
        self.applied = kw.get("can_filters")

    def set_filters(self, filters=None):
        self.applied = filters

    def shutdown(self):
        self.socket.close()


@pytest.fixture
def pair():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    yield a, b
    a.close()
    b.close()


def _sysfs(tmp_path, rx: int, device: bool):
    net = tmp_path / "net"
    (net / "vcan0" / "statistics").mkdir(parents=True, exist_ok=True)
    (net / "vcan0" / "statistics" / "rx_packets").write_text(f"{rx}\n")
    if device:
        (net / "vcan0" / "device").mkdir(exist_ok=True)
    return net


def test_receive_filters_pass_exactly_the_wanted_ids():
    from monitor.runtime.socketcan_io import receive_filters

    assert receive_filters(frozenset({0x0B0, 0x080, 0x18DAF110})) == [
        {"can_id": 0x080, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x0B0, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x18DAF110, "can_mask": 0x1FFFFFFF, "extended": True},
    ]


@pytest.mark.parametrize("device", [False, True], ids=["vcan", "hardware"])
def test_kernel_filter_counts_the_frames_it_kept_away(pair, tmp_path, device):
    """rx_packets grows by everything on the link; minus what the link received
    and (vcan, which counts every local send as received) what it sent."""
    from monitor.runtime.socketcan_io import KernelFilter

    counts = {"rx": 0, "sent": 0}
    net = _sysfs(tmp_path, 1000, device)
    flt = KernelFilter(_FakeSocketcanBus(pair[0]), lambda: (counts["rx"], counts["sent"]), sysfs_net=str(net))
    flt.sample()
    assert flt.dropped == 0
    # 500 car frames received, 100 command frames sent, 20,000 flood frames filtered
    counts.update(rx=500, sent=100)
    (net / "vcan0" / "statistics" / "rx_packets").write_text(f"{1000 + 500 + 20000 + (100 if not device else 0)}\n")
    assert flt.dropped == 0, "counted only when sampled (with the receive queue empty)"
    flt.sample()
    assert flt.dropped == 20000
    (net / "vcan0" / "statistics" / "rx_packets").unlink()  # interface gone: the last figure stays
    flt.sample()
    assert flt.dropped == 20000


def test_a_link_on_socketcan_sets_the_kernel_filter_and_reports_it(pair, monkeypatch):
    from monitor.config.service import ReconnectConfig
    from monitor.runtime import busio_link

    buses = []
    link = busio_link.BusLink(busio_link.BusSettings("socketcan", "vcan0", {}, "test"), ReconnectConfig(),
                              factory=lambda **kw: buses.append(_FakeSocketcanBus(pair[0], **kw)) or buses[-1])
    link.set_receive_ids(frozenset({0x0B0}))
    assert link.open()  # python-can gets the filters as it opens the bus
    assert buses[0].applied == [{"can_id": 0x0B0, "can_mask": 0x7FF, "extended": False}]
    link.set_receive_ids(frozenset({0x0B0, 0x080}))  # and a change through set_filters
    assert buses[0].applied == [{"can_id": 0x080, "can_mask": 0x7FF, "extended": False},
                                {"can_id": 0x0B0, "can_mask": 0x7FF, "extended": False}]
    assert link.filtered >= 0
    link.close()
