"""systemd service notification (sd_notify protocol) without libsystemd.

The protocol is one AF_UNIX datagram per notification, sent to the socket
named in ``$NOTIFY_SOCKET`` (a path, or an abstract-namespace name written
with a leading ``@``), holding newline-separated ``KEY=VALUE`` assignments
such as ``READY=1``, ``WATCHDOG=1``, ``STOPPING=1`` and ``STATUS=...``.
When the variable is unset (not started by systemd with ``Type=notify``),
every call is a no-op. The socket is non-blocking: a notification that finds
the receiver's queue full is dropped, never waited for.

The watchdog interval comes from ``$WATCHDOG_USEC`` [microseconds]; when
``$WATCHDOG_PID`` is set it must name this process. systemd's advice is to
ping at half the interval or faster (:attr:`SdNotifier.watchdog_period_s`).
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger(__name__)

__all__ = ["SdNotifier"]


class SdNotifier:
    """Sends sd_notify datagrams; silent when not under systemd.

    ``environ`` defaults to :data:`os.environ` (tests pass their own)."""

    def __init__(self, environ: Mapping[str, str] | None = None):
        env = os.environ if environ is None else environ
        self._address = self._socket_address(env.get("NOTIFY_SOCKET", ""))
        self._sock: socket.socket | None = None
        self.watchdog_usec = self._watchdog_usec(env)
        self._failed = False

    @staticmethod
    def _socket_address(value: str) -> str | bytes | None:
        if not value:
            return None
        if value.startswith("@"):
            return b"\0" + value[1:].encode()  # abstract namespace
        if value.startswith("/"):
            return value
        log.warning("NOTIFY_SOCKET=%r is neither a path nor an abstract name; ignoring it", value)
        return None

    @staticmethod
    def _watchdog_usec(env: Mapping[str, str]) -> int | None:
        raw = env.get("WATCHDOG_USEC", "")
        if not raw:
            return None
        pid = env.get("WATCHDOG_PID", "")
        if pid and pid.isdigit() and int(pid) != os.getpid():
            return None  # the watchdog is meant for another process
        try:
            usec = int(raw)
        except ValueError:
            log.warning("WATCHDOG_USEC=%r is not an integer; watchdog disabled", raw)
            return None
        return usec if usec > 0 else None

    @property
    def enabled(self) -> bool:
        """True when ``$NOTIFY_SOCKET`` names a socket."""
        return self._address is not None

    @property
    def watchdog_period_s(self) -> float | None:
        """How often to send ``WATCHDOG=1`` [s]: half of ``WATCHDOG_USEC``,
        or None when systemd expects no watchdog pings."""
        if self.watchdog_usec is None or not self.enabled:
            return None
        return self.watchdog_usec / 2e6

    def notify(self, **fields: object) -> bool:
        """Send one datagram of ``KEY=VALUE`` lines; returns True if sent.

        Example: ``notify(READY=1, STATUS="monitoring vcan0")``."""
        if self._address is None or not fields:
            return False
        payload = "\n".join(f"{k}={v}" for k, v in fields.items()).encode()
        try:
            if self._sock is None:
                # non-blocking: a full receive queue (systemd busy, at most
                # net.unix.max_dgram_qlen datagrams) must never stall the loop
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC | socket.SOCK_NONBLOCK)
            self._sock.sendto(payload, self._address)
        except OSError as exc:
            if not self._failed:  # say it once; the service keeps running
                log.warning("sd_notify to %r failed: %s", self._address, exc)
                self._failed = True
            return False
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify(READY=1, **({"STATUS": status} if status else {}))

    def watchdog(self) -> bool:
        return self.notify(WATCHDOG=1)

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)

    def stopping(self) -> bool:
        return self.notify(STOPPING=1)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
