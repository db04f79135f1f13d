"""Authenticated frames in the style of AUTOSAR SecOC (beyond E2E, which
detects corruption but not a sender): a freshness value and a truncated
AES-128 CMAC in the frame.

A secured message carries two byte-aligned little-endian signals named
``<Message>_Freshness`` (32 bits: a counter the sender increments by one per
frame) and ``<Message>_MAC`` (32 bits, the last field of the payload):

    MAC = truncate_32(AES-128-CMAC(key, data_id [2 bytes, big endian] || payload before the MAC))

so the MAC covers the data ID, every signal and the freshness value. The
receiver (:meth:`Authenticator.verify`) accepts a frame only when its MAC
verifies (else AUTH_FAILED: forged or corrupt) and its freshness value is
newer than the last accepted one by at most ``window`` (else FRESHNESS: a
replayed or stale frame); the first authentic frame synchronises the
receiver. The sender (:meth:`Authenticator.sign`) writes the next freshness
value and the MAC into a payload. The key comes from a file named in the
config (``security.key_file``: 32 hexadecimal digits), never from the
repository.
"""

from __future__ import annotations

import hmac
import pathlib

from cantools.database.can import Message
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from monitor.busio.supervision import FrameStatus
from monitor.errors import ConfigError

__all__ = ["Authenticator", "SecuredLayout", "load_key", "secured_layout", "FRESHNESS_SUFFIX", "MAC_SUFFIX"]

FRESHNESS_SUFFIX = "_Freshness"
MAC_SUFFIX = "_MAC"
MAC_BYTES = 4  #: truncated MAC length (32 bits)
FRESHNESS_BYTES = 4
_FRESHNESS_MODULUS = 1 << (8 * FRESHNESS_BYTES)


def load_key(path: str | pathlib.Path) -> bytes:
    """The 128-bit key in ``path`` (32 hexadecimal digits, whitespace ignored)."""
    try:
        text = pathlib.Path(path).read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: security.key_file cannot be read ({exc}); expected 32 hexadecimal digits") from None
    try:
        key = bytes.fromhex("".join(text.split()))
    except ValueError:
        key = b""
    if len(key) != 16:
        raise ConfigError(f"{path}: security.key_file: expected a 128-bit key as 32 hexadecimal digits")
    return key


class SecuredLayout:
    """Where a secured message keeps its freshness value and MAC (byte indices)."""

    __slots__ = ("freshness_byte", "mac_byte", "length")

    def __init__(self, freshness_byte: int, mac_byte: int, length: int):
        self.freshness_byte = freshness_byte
        self.mac_byte = mac_byte
        self.length = length


def secured_layout(message: Message) -> tuple[SecuredLayout | None, str]:
    """(layout, "") of a cantools message with the two secured signals, else
    (None, what is wrong)."""
    names = {s.name: s for s in message.signals}
    fv, mac = names.get(message.name + FRESHNESS_SUFFIX), names.get(message.name + MAC_SUFFIX)
    if fv is None or mac is None:
        return None, f"message {message.name} has no signals {message.name}{FRESHNESS_SUFFIX} and {message.name}{MAC_SUFFIX}"
    for s, n in ((fv, FRESHNESS_BYTES), (mac, MAC_BYTES)):
        if s.length != 8 * n or s.start % 8 or s.byte_order != "little_endian":
            return None, f"signal {s.name} must be {8 * n} bits, little endian, on a byte boundary"
    if mac.start // 8 + MAC_BYTES != message.length or fv.start // 8 + FRESHNESS_BYTES > mac.start // 8:
        return None, f"in {message.name} the MAC must be the last {MAC_BYTES} bytes, after the freshness value"
    return SecuredLayout(fv.start // 8, mac.start // 8, message.length), ""


class Authenticator:
    """Sign or verify one secured message (module doc). ``window``: how far
    a freshness value may run ahead of the last accepted one (lost frames)."""

    __slots__ = ("key", "data_id", "layout", "window", "last_freshness", "next_freshness", "verified",
                 "auth_failed", "replayed", "_prefix")

    def __init__(self, key: bytes, data_id: int, layout: SecuredLayout, window: int = 16):
        if len(key) != 16:
            raise ValueError("AES-128 needs a 16-byte key")
        self.key = bytes(key)
        self.data_id = int(data_id)
        self.layout = layout
        self.window = int(window)
        self.last_freshness: int | None = None  #: receiver: the last accepted freshness value
        self.next_freshness = 1  #: sender: the value the next signed frame carries
        self.verified = self.auth_failed = self.replayed = 0
        self._prefix = self.data_id.to_bytes(2, "big")

    def mac(self, payload: bytes | bytearray) -> bytes:
        """The truncated MAC of ``payload`` (its bytes before the MAC field)."""
        c = CMAC(algorithms.AES(self.key))
        c.update(self._prefix)
        c.update(bytes(payload[:self.layout.mac_byte]))
        return c.finalize()[:MAC_BYTES]

    def sign(self, payload: bytes | bytearray) -> bytearray:
        """``payload`` with the next freshness value and its MAC written in."""
        out = bytearray(payload)
        fb, mb = self.layout.freshness_byte, self.layout.mac_byte
        out[fb:fb + FRESHNESS_BYTES] = self.next_freshness.to_bytes(FRESHNESS_BYTES, "little")
        self.next_freshness = (self.next_freshness + 1) % _FRESHNESS_MODULUS
        out[mb:mb + MAC_BYTES] = self.mac(out)
        return out

    def verify(self, data: bytes | bytearray) -> FrameStatus:
        """OK (counted, the freshness value accepted), AUTH_FAILED or FRESHNESS."""
        lay = self.layout
        if len(data) != lay.length:
            self.auth_failed += 1
            return FrameStatus.AUTH_FAILED
        mb = lay.mac_byte
        c = CMAC(algorithms.AES(self.key))
        c.update(self._prefix)
        c.update(bytes(data[:mb]))
        if not hmac.compare_digest(c.finalize()[:MAC_BYTES], bytes(data[mb:mb + MAC_BYTES])):  # constant time
            self.auth_failed += 1
            return FrameStatus.AUTH_FAILED
        fb = lay.freshness_byte
        fv = int.from_bytes(data[fb:fb + FRESHNESS_BYTES], "little")
        last = self.last_freshness
        if last is not None:
            ahead = (fv - last) % _FRESHNESS_MODULUS
            if ahead == 0 or ahead > self.window:
                self.replayed += 1
                return FrameStatus.FRESHNESS
        self.last_freshness = fv
        self.verified += 1
        return FrameStatus.OK
