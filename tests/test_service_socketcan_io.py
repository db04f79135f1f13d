"""The daemon's lean SocketCAN send/receive (monitor.runtime.socketcan_io)
against python-can's own frame builder and parser, on a socket pair that
carries struct can_frame datagrams with kernel receive timestamps (no CAN
support needed; the real vcan0 path runs in the vcan tests)."""

from __future__ import annotations

import socket
import time

import can
import pytest
from can.interfaces.socketcan import SocketcanBus
from can.interfaces.socketcan.socketcan import build_can_frame, capture_message

from monitor.runtime.socketcan_io import SO_TIMESTAMPNS, socketcan_receiver, socketcan_sender


class _FakeSocketcanBus(SocketcanBus):
    """A SocketcanBus whose socket is one end of a datagram socket pair."""

    def __init__(self, sock: socket.socket, channel: str = "vcan0"):  # noqa: D107 - no super(): no CAN here
        self.socket = sock
        self.channel = channel
        self.sent_by_python_can: list[can.Message] = []

    def send(self, msg, timeout=None):
        self.sent_by_python_can.append(msg)

    def shutdown(self):
        self.socket.close()


@pytest.fixture
def pair():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for s in (a, b):
        s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    yield a, b
    a.close()
    b.close()


FRAMES = [
    can.Message(arbitration_id=0x0B0, data=bytes([9, 0xE0, 0x81, 0x40, 0x50, 0x08, 0x02, 0x41]), is_extended_id=False),
    can.Message(arbitration_id=0x080, data=b"\x01\x02\x03", is_extended_id=False),
    can.Message(arbitration_id=0x18DAF110, data=b"\xAA" * 8, is_extended_id=True),
    can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
    can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
]


@pytest.mark.parametrize("msg", FRAMES, ids=lambda m: f"{m.arbitration_id:X}")
def test_sent_bytes_equal_python_can_s_frame(pair, msg):
    a, b = pair
    send = socketcan_sender(_FakeSocketcanBus(a))
    send(msg)
    assert b.recv(100) == build_can_frame(msg)


@pytest.mark.parametrize("msg", FRAMES, ids=lambda m: f"{m.arbitration_id:X}")
def test_received_message_equals_python_can_s_capture(pair, msg):
    a, b = pair
    recv = socketcan_receiver(_FakeSocketcanBus(b))
    a.send(build_can_frame(msg))
    a.send(build_can_frame(msg))
    ours = recv(1.0)
    theirs = capture_message(b)
    theirs.channel = "vcan0"  # python-can's bus fills in its channel
    for field in ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "is_fd", "is_rx",
                  "bitrate_switch", "error_state_indicator", "dlc", "channel"):
        assert getattr(ours, field) == getattr(theirs, field), field
    assert bytes(ours.data) == bytes(theirs.data)
    assert abs(ours.timestamp - time.time()) < 5.0 and abs(ours.timestamp - theirs.timestamp) < 1.0


def test_receive_waits_for_the_timeout_and_then_returns_none(pair):
    _, b = pair
    recv = socketcan_receiver(_FakeSocketcanBus(b))
    t0 = time.monotonic()
    assert recv(0.05) is None
    assert time.monotonic() - t0 >= 0.04
    assert recv(0) is None


def test_a_frame_sent_while_waiting_is_received(pair):
    import threading

    a, b = pair
    recv = socketcan_receiver(_FakeSocketcanBus(b))
    threading.Timer(0.05, lambda: a.send(build_can_frame(FRAMES[0]))).start()
    msg = recv(2.0)
    assert msg is not None and msg.arbitration_id == 0x0B0


def test_errors_become_can_operation_errors(pair):
    a, b = pair
    send = socketcan_sender(_FakeSocketcanBus(a))
    recv = socketcan_receiver(_FakeSocketcanBus(b))
    b.close()
    with pytest.raises(can.CanOperationError):
        send(FRAMES[0])
    a.close()
    with pytest.raises(can.CanOperationError):
        recv(0.01)


def test_a_full_transmit_queue_is_reported_like_python_can(pair):
    a, _ = pair
    a.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1)
    send = socketcan_sender(_FakeSocketcanBus(a))
    with pytest.raises(can.CanOperationError, match="Transmit buffer full"):
        for _ in range(100000):
            send(FRAMES[0])


def test_fd_frames_go_through_python_can_and_other_buses_get_none(pair):
    a, _ = pair
    bus = _FakeSocketcanBus(a)
    send = socketcan_sender(bus)
    fd = can.Message(arbitration_id=0x100, data=bytes(12), is_fd=True, is_extended_id=False)
    send(fd)
    assert bus.sent_by_python_can == [fd]
    virtual = can.Bus(interface="virtual", channel="socketcan-io-test")
    try:
        assert socketcan_sender(virtual) is None and socketcan_receiver(virtual) is None
    finally:
        virtual.shutdown()
    assert socketcan_sender(_FakeSocketcanBus(a, channel="")) is None  # any-interface socket: python-can's path


# --- the kernel receive filter and its count of frames not delivered ----------


class _FilterBus(_FakeSocketcanBus):
    def __init__(self, sock, channel="vcan0"):
        super().__init__(sock, channel)
        self.applied = None

    def set_filters(self, filters=None):
        self.applied = filters


def _sysfs(tmp_path, rx: int, device: bool):
    net = tmp_path / "net"
    (net / "vcan0" / "statistics").mkdir(parents=True, exist_ok=True)
    (net / "vcan0" / "statistics" / "rx_packets").write_text(f"{rx}\n")
    if device:
        (net / "vcan0" / "device").mkdir(exist_ok=True)
    return net


def test_kernel_filter_passes_exactly_the_wanted_ids(pair, tmp_path):
    from monitor.runtime.socketcan_io import KernelFilter

    bus = _FilterBus(pair[0])
    KernelFilter(bus, frozenset({0x0B0, 0x080, 0x18DAF110}), lambda: (0, 0, 0), sysfs_net=str(_sysfs(tmp_path, 0, False)))
    assert bus.applied == [
        {"can_id": 0x080, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x0B0, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x18DAF110, "can_mask": 0x1FFFFFFF, "extended": True},
    ]


@pytest.mark.parametrize("device", [False, True], ids=["vcan", "hardware"])
def test_kernel_filter_counts_the_frames_it_kept_away(pair, tmp_path, device):
    """rx_packets grows by everything on the link; minus what the link received
    and (vcan, which counts every local send as received) what it sent."""
    from monitor.runtime.socketcan_io import KernelFilter

    counts = {"rx": 0, "sent": 0, "ovfl": 0}
    net = _sysfs(tmp_path, 1000, device)
    flt = KernelFilter(_FilterBus(pair[0]), frozenset({0x0B0}), lambda: (counts["rx"], counts["sent"], counts["ovfl"]),
                       sysfs_net=str(net))
    flt.sample()
    assert flt.dropped == 0
    # 500 car frames received, 7 lost to a full queue, 100 command frames sent, 20,000 flood frames filtered
    counts.update(rx=500, sent=100, ovfl=7)
    (net / "vcan0" / "statistics" / "rx_packets").write_text(f"{1000 + 507 + 20000 + (100 if not device else 0)}\n")
    assert flt.dropped == 0, "counted only when sampled (with the receive queue empty)"
    flt.sample()
    assert flt.dropped == 20000
    (net / "vcan0" / "statistics" / "rx_packets").unlink()  # interface gone: the last figure stays
    flt.sample()
    assert flt.dropped == 20000


def test_a_link_on_socketcan_sets_the_kernel_filter_and_reports_it(pair, monkeypatch):
    from monitor.config.service import ReconnectConfig
    from monitor.runtime import busio_link

    bus = _FilterBus(pair[0])
    link = busio_link.BusLink(busio_link.BusSettings("socketcan", "vcan0", {}, "test"), ReconnectConfig(),
                              factory=lambda **kw: bus)
    assert link.open()
    link.set_receive_ids(frozenset({0x0B0}))
    assert bus.applied == [{"can_id": 0x0B0, "can_mask": 0x7FF, "extended": False}]
    assert link.filtered >= 0
    link.close()


class _OverflowSocket(socket.socket):
    """A datagram socket whose recvmsg adds a SO_RXQ_OVFL drop counter, as the
    kernel does on a CAN socket with the option set (AF_UNIX reports none)."""

    drops = 0

    def recvmsg(self, bufsize, ancbufsize=0, flags=0):
        from monitor.runtime.socketcan_io import SO_RXQ_OVFL

        data, anc, msg_flags, addr = super().recvmsg(bufsize, ancbufsize, flags)
        return data, [*anc, (socket.SOL_SOCKET, SO_RXQ_OVFL, type(self).drops.to_bytes(4, "little"))], msg_flags, addr


def test_receive_queue_overflows_are_counted_from_the_first_frame_on():
    a, b0 = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    b = _OverflowSocket(fileno=b0.detach())
    b.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    try:
        recv = socketcan_receiver(_FakeSocketcanBus(b))
        assert recv.overflows == 0
        _OverflowSocket.drops = 40  # drops before this receiver existed are not its own
        a.send(build_can_frame(FRAMES[0]))
        assert recv(1.0) is not None and recv.overflows == 0
        _OverflowSocket.drops = 52
        a.send(build_can_frame(FRAMES[0]))
        assert recv(1.0) is not None and recv.overflows == 12
    finally:
        a.close()
        b.close()
