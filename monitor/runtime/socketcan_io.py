"""What python-can's SocketCAN bus does not report: the frames its kernel
receive filter keeps away from the daemon.

The receive filter itself is python-can's (``can_filters`` when the bus is
opened, ``set_filters`` when the wanted IDs change; :func:`receive_filters`
makes the list): on SocketCAN it is the kernel's ``CAN_RAW_FILTER``, so
unrelated traffic (a flood) costs this process nothing and cannot push the
wanted frames out of the socket's receive queue. Send and receive are
python-can's own.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeGuard

import can

if TYPE_CHECKING:
    from can.interfaces.socketcan import SocketcanBus
    from can.typechecking import CanFilter

__all__ = ["KernelFilter", "is_socketcan", "receive_filters"]


def receive_filters(ids: frozenset[int]) -> list[CanFilter]:
    """python-can ``can_filters`` passing exactly the arbitration IDs ``ids``
    (11-bit IDs as standard frames, larger ones as extended frames)."""
    return [{"can_id": i, "can_mask": 0x1FFFFFFF if i > 0x7FF else 0x7FF, "extended": i > 0x7FF}
            for i in sorted(ids)]


def is_socketcan(bus: can.BusABC) -> TypeGuard[SocketcanBus]:
    """True for python-can's SocketCAN bus bound to one interface."""
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # pragma: no cover - python-can always ships it on Linux
        return False
    return isinstance(bus, SocketcanBus) and getattr(bus, "channel", "") != ""


class KernelFilter:
    """The frames the kernel's receive filter on ``bus`` (a python-can
    SocketCAN bus) kept away since this object was made.

    :attr:`dropped` is how many frames on the link were not delivered: the
    interface's statistics (``/sys/class/net/<channel>/statistics/rx_packets``)
    less the frames this link received and, on a virtual link (vcan, vxcan:
    no device behind it, where every local send is counted as received),
    less the frames it sent, as of the last :meth:`sample` (taken when the
    receive queue is empty). ``received_sent`` gives the link's (received,
    sent) counts. 0 while the statistics cannot be read; frames the socket's
    full receive queue lost count as kept away (python-can does not report
    them)."""

    def __init__(self, bus: SocketcanBus, received_sent: Callable[[], tuple[int, int]],
                 sysfs_net: str = "/sys/class/net"):
        self.channel = str(bus.channel)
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
        received, sent = self._counts()
        return rx, received, sent

    def sample(self) -> None:
        """Update :attr:`dropped` from the statistics. Call it when the
        socket's receive queue was just found empty (a receive timed out):
        frames still queued would otherwise count as kept away."""
        now = self._snapshot()
        if now is None or self._base is None:
            return
        rx, received, sent = (a - b for a, b in zip(now, self._base))
        self._last = max(self._last, rx - received - (sent if self._virtual else 0))

    @property
    def dropped(self) -> int:
        """Frames kept away since the filter was set, as of the last :meth:`sample`."""
        return self._last
