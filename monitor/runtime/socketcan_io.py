"""Lean send and receive on python-can's SocketCAN bus, for the daemon's cycle.

python-can's ``SocketcanBus.send`` polls the socket with ``select`` before
every write and builds two log records; its ``recv`` calls ``select`` before
every read. On the daemon's path (a few frames per 10 ms cycle, and every
frame of a flood) that is one system call and a few Python calls per frame
more than needed, which matters on a slow target (under QEMU software
emulation a ``select`` costs about a millisecond).

:func:`socketcan_sender` and :func:`socketcan_receiver` give the same
semantics with one system call in the common case:

* send: ``send(frame, MSG_DONTWAIT)``; a full transmit queue raises
  ``can.CanOperationError("Transmit buffer full")`` as python-can does with
  its default timeout 0; any OSError (link down, ENETDOWN, ENXIO) raises
  ``can.CanOperationError`` with its errno;
* receive: a non-blocking ``recvmsg`` first, ``select`` only when nothing is
  queued; the frame, its kernel receive time (``SO_TIMESTAMPNS``, which
  python-can enables on its socket) and its flags become a ``can.Message``
  with the fields python-can's own ``capture_message`` gives.

Both return None for any other bus (the caller keeps python-can's methods).
The socket stays python-can's: filters, ``receive_own_messages`` and FD mode
are what the bus was opened with (kernel filters apply before the socket,
so no software filtering is skipped).
"""

from __future__ import annotations

import errno
import os
import select
import socket
import struct
from collections.abc import Callable

import can

__all__ = ["socketcan_sender", "socketcan_receiver", "KernelFilter", "is_socketcan"]

CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_MTU = 16  #: sizeof(struct can_frame)
CANFD_MTU = 72  #: sizeof(struct canfd_frame)
CANFD_BRS = 0x01
CANFD_ESI = 0x02
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)

#: struct can_frame / canfd_frame head: can_id, len, flags (FD), res0, len8_dlc
_HEAD = struct.Struct("=IBBBB")
_TIMESPEC = struct.Struct("@ll")
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
_OVFL = struct.Struct("=I")
#: ancillary data: the receive time and the socket's drop counter
_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size) + socket.CMSG_SPACE(_OVFL.size)
_FULL = (errno.EAGAIN, errno.EWOULDBLOCK, errno.ENOBUFS)


def _socket_of(bus: can.BusABC) -> socket.socket | None:
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # pragma: no cover - python-can always ships it on Linux
        return None
    if not isinstance(bus, SocketcanBus) or getattr(bus, "channel", "") == "":
        return None  # channel "" (any interface) needs per-frame addressing: python-can's path
    sock = getattr(bus, "socket", None)
    return sock if isinstance(sock, socket.socket) else None


def socketcan_sender(bus: can.BusABC) -> Callable[[can.Message], None] | None:
    """A ``send(msg)`` for a python-can SocketCAN bus (module docstring), or None."""
    sock = _socket_of(bus)
    if sock is None:
        return None
    head = _HEAD.pack
    dontwait = socket.MSG_DONTWAIT
    send_raw = sock.send
    fallback = bus.send

    def send(msg: can.Message) -> None:
        if msg.is_fd or msg.is_error_frame:
            fallback(msg)  # FD layout and error frames: python-can's own builder
            return
        can_id = msg.arbitration_id
        if msg.is_extended_id:
            can_id |= CAN_EFF_FLAG
        if msg.is_remote_frame:
            can_id |= CAN_RTR_FLAG
        data = bytes(msg.data)
        length = msg.dlc if msg.is_remote_frame else len(data)
        # len, flags 0 (classic), res0, len8_dlc = the DLC (as python-can writes it)
        frame = head(can_id, length, 0, 0, msg.dlc) + data + bytes(8 - len(data))
        try:
            sent = send_raw(frame, dontwait)
        except OSError as exc:
            if exc.errno in _FULL:
                raise can.CanOperationError("Transmit buffer full", exc.errno) from exc
            raise can.CanOperationError(f"Failed to transmit: {exc.strerror}", exc.errno) from exc
        if sent != CAN_MTU:
            raise can.CanOperationError(f"Failed to transmit: {sent} of {CAN_MTU} bytes written")

    return send


class _Receiver:
    """``recv(timeout)`` with :attr:`overflows`: frames the kernel dropped
    because this socket's receive queue was full (``SO_RXQ_OVFL``; 0 where
    the kernel does not report it), since the receiver was made."""

    __slots__ = ("recv", "overflows", "__weakref__")

    def __call__(self, timeout: float | None) -> can.Message | None:
        return self.recv(timeout)


def socketcan_receiver(bus: can.BusABC) -> _Receiver | None:
    """A ``recv(timeout)`` for a python-can SocketCAN bus (module docstring), or
    None; its ``overflows`` counts the frames lost to a full receive queue."""
    sock = _socket_of(bus)
    if sock is None:
        return None
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
    except OSError:
        pass  # no drop counter: overflows stay 0
    receiver = _Receiver()
    receiver.overflows = 0
    base: list[int | None] = [None]
    unpack_ovfl = _OVFL.unpack_from
    recvmsg = sock.recvmsg
    dontwait = socket.MSG_DONTWAIT
    dontroute = socket.MSG_DONTROUTE
    sol_socket = socket.SOL_SOCKET
    unpack_head = _HEAD.unpack_from
    unpack_ts = _TIMESPEC.unpack_from
    Message = can.Message
    channel = bus.channel
    wait = select.select
    readers = [sock]

    def receive(flags: int):
        try:
            return recvmsg(CANFD_MTU, _ANC_SIZE, flags)
        except BlockingIOError:
            return None
        except OSError as exc:
            raise can.CanOperationError(f"Error receiving: {exc.strerror}", exc.errno) from exc

    def recv(timeout: float | None) -> can.Message | None:
        got = receive(dontwait)
        if got is None:
            try:
                ready = wait(readers, [], [], timeout)[0]
            except OSError as exc:
                raise can.CanOperationError(f"Failed to receive: {exc.strerror}", exc.errno) from exc
            if not ready:
                return None
            got = receive(dontwait)
            if got is None:
                return None
        cf, ancillary, msg_flags, _addr = got
        can_id, length, fd_flags, _res0, len8_dlc = unpack_head(cf)
        timestamp = 0.0
        for level, kind, payload in ancillary:
            if level == sol_socket:
                if kind == SO_TIMESTAMPNS:
                    sec, nsec = unpack_ts(payload)
                    timestamp = sec + nsec * 1e-9
                elif kind == SO_RXQ_OVFL:  # the socket's cumulative drop count
                    (dropped,) = unpack_ovfl(payload)
                    if base[0] is None:
                        base[0] = dropped
                    receiver.overflows = (dropped - base[0]) & 0xFFFFFFFF
        extended = bool(can_id & CAN_EFF_FLAG)
        is_fd = len(cf) == CANFD_MTU
        dlc = length
        if not is_fd and length == 8 and 8 < len8_dlc <= 15:
            dlc = len8_dlc  # raw DLC 9..15 of an 8-byte classic frame
        return Message(
            timestamp=timestamp,
            channel=channel,
            arbitration_id=can_id & (0x1FFFFFFF if extended else 0x7FF),
            is_extended_id=extended,
            is_remote_frame=bool(can_id & CAN_RTR_FLAG),
            is_error_frame=bool(can_id & CAN_ERR_FLAG),
            is_fd=is_fd,
            is_rx=not (msg_flags & dontroute),
            bitrate_switch=bool(fd_flags & CANFD_BRS) if is_fd else False,
            error_state_indicator=bool(fd_flags & CANFD_ESI) if is_fd else False,
            dlc=dlc,
            data=cf[8 : 8 + length],
            check=False,
        )

    receiver.recv = recv
    return receiver


class KernelFilter:
    """The kernel's receive filter (``CAN_RAW_FILTER``) on a python-can SocketCAN
    bus: only frames of ``ids`` reach the socket, so unrelated traffic (a
    flood) costs this process nothing and cannot push the wanted frames out
    of the socket's receive queue.

    :attr:`dropped` is how many frames on the link were not delivered since
    the filter was set, from the interface's statistics
    (``/sys/class/net/<channel>/statistics/rx_packets``) less the frames this
    link received, and, on a virtual link (vcan, vxcan: no device behind it,
    where every local send is counted as received), less the frames it sent.
    less the frames lost to a full receive queue (counted apart, see
    :attr:`_Receiver.overflows`), as of the last :meth:`sample` (taken when
    the receive queue is empty). ``received_sent`` gives the link's
    (received, sent, overflows) counts. 0 while the statistics cannot be
    read."""

    def __init__(self, bus: can.BusABC, ids: frozenset[int], received_sent: Callable[[], tuple[int, int, int]],
                 sysfs_net: str = "/sys/class/net"):
        self.channel = str(bus.channel)
        filters = [{"can_id": i, "can_mask": 0x1FFFFFFF if i > 0x7FF else 0x7FF, "extended": i > 0x7FF}
                   for i in sorted(ids)]
        bus.set_filters(filters)
        self._counts = received_sent
        stats = f"{sysfs_net}/{self.channel}"
        self._rx_path = f"{stats}/statistics/rx_packets"
        self._virtual = not os.path.exists(f"{stats}/device")
        self._base = self._snapshot()
        self._last = 0

    def _snapshot(self) -> tuple[int, int, int] | None:
        try:
            with open(self._rx_path) as f:
                rx = int(f.read())
        except (OSError, ValueError):
            return None
        received, sent, overflows = self._counts()
        return rx, received, sent, overflows

    def sample(self) -> None:
        """Update :attr:`dropped` from the statistics. Call it when the
        socket's receive queue was just found empty (a receive timed out):
        frames still queued would otherwise count as kept away."""
        now = self._snapshot()
        if now is None or self._base is None:
            return
        rx, received, sent, overflows = (a - b for a, b in zip(now, self._base))
        self._last = max(self._last, rx - received - overflows - (sent if self._virtual else 0))

    @property
    def dropped(self) -> int:
        """Frames kept away since the filter was set, as of the last :meth:`sample`."""
        return self._last


def is_socketcan(bus: can.BusABC) -> bool:
    """True for python-can's SocketCAN bus bound to one interface."""
    return _socket_of(bus) is not None
