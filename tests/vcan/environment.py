"""Where the vcan tests run: inside the guest, on this host, through QEMU, or nowhere (with why).

Decided once per process (:func:`detect`):

- ``GUEST``: ``$STABMON_VCAN_GUEST`` is set, i.e. this is the QEMU guest's
  command, and vcan0 exists; tests run directly.
- ``HOST``: this host's kernel has a usable vcan0 (present, or created now with
  ``ip link add dev vcan0 type vcan`` when allowed) and ``$STABMON_VCAN_FORCE_QEMU``
  is not set; tests run directly.
- ``QEMU``: ``qemu-system-x86_64`` is installed and the guest image is cached or
  can be prepared; the pytest plugin runs the tests in one guest boot.
- ``UNAVAILABLE``: none of these; tests are skipped with ``reason``.
"""

from __future__ import annotations

import enum
import functools
import os
import socket
import subprocess
from dataclasses import dataclass
from pathlib import Path

from tests.vcan import guest, image

CHANNEL = "vcan0"
ARPHRD_CAN = 280


class Mode(enum.Enum):
    GUEST = "guest"
    HOST = "host"
    QEMU = "qemu"
    UNAVAILABLE = "unavailable"


@dataclass(frozen=True)
class Availability:
    mode: Mode
    reason: str  #: how the mode was chosen (the skip reason for UNAVAILABLE)

    @property
    def direct(self) -> bool:
        """True when tests run in this process on a real vcan0."""
        return self.mode in (Mode.GUEST, Mode.HOST)


def _is_can_link(channel: str) -> bool:
    try:
        return int(Path(f"/sys/class/net/{channel}/type").read_text()) == ARPHRD_CAN
    except (OSError, ValueError):
        return False


def _link_up(channel: str) -> bool:
    try:
        flags = int(Path(f"/sys/class/net/{channel}/flags").read_text(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & 0x1)  # IFF_UP


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=False)


def _bindable(channel: str) -> str | None:
    """None if a raw CAN socket binds to ``channel``, else the error."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind((channel,))
    except OSError as exc:
        return f"cannot bind a CAN_RAW socket to {channel}: {exc}"
    return None


def host_vcan(channel: str = CHANNEL) -> str | None:
    """None when ``channel`` is a usable vcan on this kernel (created/brought up if needed), else why not."""
    if not _is_can_link(channel):
        if os.geteuid() != 0:
            return f"no {channel} on this host and not root to create it"
        try:
            made = _ip("link", "add", "dev", channel, "type", "vcan")
        except FileNotFoundError:
            return "no `ip` command (apt-get install iproute2)"
        if made.returncode != 0:
            return f"this host's kernel cannot make {channel} (ip link add dev {channel} type vcan: {made.stderr.strip()})"
    if not _link_up(channel):
        up = _ip("link", "set", channel, "up")
        if up.returncode != 0:
            return f"{channel} is down and `ip link set {channel} up` failed: {up.stderr.strip()}"
    return _bindable(channel)


@functools.lru_cache(maxsize=1)
def detect() -> Availability:
    if os.environ.get(guest.GUEST_ENV):
        problem = host_vcan()
        if problem:
            return Availability(Mode.UNAVAILABLE, f"inside the vcan guest but {problem}")
        return Availability(Mode.GUEST, f"inside the QEMU guest, real {CHANNEL}")
    host_problem = "skipped: $STABMON_VCAN_FORCE_QEMU is set"
    if not os.environ.get("STABMON_VCAN_FORCE_QEMU"):
        host_problem = host_vcan()
        if host_problem is None:
            return Availability(Mode.HOST, f"this host's {CHANNEL}")
    qemu_problem = guest.qemu_available()
    if qemu_problem is None:
        if image.cached_image() is not None:
            return Availability(Mode.QEMU, f"QEMU guest (host: {host_problem})")
        try:
            image.prepare()
        except image.ImageError as exc:
            qemu_problem = f"guest image cannot be prepared: {exc}"
        else:
            return Availability(Mode.QEMU, f"QEMU guest (host: {host_problem})")
    return Availability(
        Mode.UNAVAILABLE,
        f"needs a real {CHANNEL}: host: {host_problem}; QEMU: {qemu_problem} "
        "(bash .ci/run installs qemu-system-x86 busybox-static can-utils and the kernel)",
    )
