"""Per-message supervision in the style of opendbc's CAN parser and AUTOSAR
E2E.

Each received frame is classified (:class:`FrameStatus`); a
:class:`MessageSupervisor` debounces the classifications of one message:
the message turns invalid after ``failures_to_invalid`` failed frames within
the last ``failure_window`` frames, or when no good frame came for longer
than its timeout, and is valid again only after ``good_frames_to_recover``
consecutive good frames. Unknown means unsafe: a message never received, or
invalid, or stale, yields a non-OK :class:`~monitor.busio.signals.SignalStatus`.

Times are compared only when they can be trusted: a frame whose receive
time is not finite is a failed frame (BAD_TIME), never a receive time, and a
message is fresh at ``t`` only while its last good frame lies within the
timeout on either side of ``t`` (``|t - last_good_t| <= timeout``): a frame
stamped far in the future cannot keep a message fresh, and the next frame
after it starts a recovery run.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

from monitor.busio.signals import SignalStatus

if TYPE_CHECKING:
    from monitor.busio.mapping import ResolvedMapping
    from monitor.busio.signals import SignalSnapshot


class FrameStatus(enum.Enum):
    """Classification of one received frame."""

    OK = "ok"
    OK_SOME_LOST = "ok_some_lost"  #: counter jumped by 2..max_delta: frames were lost
    REPEATED = "repeated"  #: same counter as the previous frame
    WRONG_SEQUENCE = "wrong_sequence"  #: counter jump beyond max_delta (or backwards, or out of range)
    CRC_ERROR = "crc_error"
    LENGTH_ERROR = "length_error"  #: DLC differs from the database
    DECODE_ERROR = "decode_error"  #: the database could not decode the payload
    BAD_TIME = "bad_time"  #: receive time not finite (NaN, inf): never stored as a receive time
    AUTH_FAILED = "auth_failed"  #: authenticated message whose MAC does not verify (forged or corrupt)
    FRESHNESS = "freshness"  #: authentic MAC, but a freshness value already used or outside the window (replayed, stale)

    #: members are singletons compared by identity: hash them by identity too
    #: (Enum's own hash is a Python-level hash of the name, slow in the per-frame counters)
    __hash__ = object.__hash__

    @property
    def good(self) -> bool:
        return self is FrameStatus.OK or self is FrameStatus.OK_SOME_LOST


#: why a message is invalid after a failed frame of this kind
FAILURE_REASON: dict[FrameStatus, SignalStatus] = {
    FrameStatus.REPEATED: SignalStatus.COUNTER,
    FrameStatus.WRONG_SEQUENCE: SignalStatus.COUNTER,
    FrameStatus.CRC_ERROR: SignalStatus.CRC,
    FrameStatus.LENGTH_ERROR: SignalStatus.LENGTH,
    FrameStatus.DECODE_ERROR: SignalStatus.INVALID,
    FrameStatus.BAD_TIME: SignalStatus.INVALID,
    FrameStatus.AUTH_FAILED: SignalStatus.INVALID,
    FrameStatus.FRESHNESS: SignalStatus.INVALID,
}


def classify_counter(previous: int | None, received: int, modulus: int, max_delta: int) -> FrameStatus:
    """E2E-style counter check. delta = (received - previous) mod modulus:
    1 -> OK, 2..max_delta -> OK_SOME_LOST, 0 -> REPEATED, else WRONG_SEQUENCE.
    A counter value >= modulus (15 under Profile 1) is WRONG_SEQUENCE; with no
    previous counter (first frame, after a timeout) any valid value is OK."""
    if received >= modulus or received < 0:
        return FrameStatus.WRONG_SEQUENCE
    if previous is None:
        return FrameStatus.OK
    delta = (received - previous) % modulus
    if delta == 1:
        return FrameStatus.OK
    if delta == 0:
        return FrameStatus.REPEATED
    if delta <= max_delta:
        return FrameStatus.OK_SOME_LOST
    return FrameStatus.WRONG_SEQUENCE


class MessageSupervisor:
    """Debounced validity of one message (see module docstring).

    Times are receive timestamps [s]. ``last_counter`` is the counter of the
    last accepted frame (None = resynchronise on the next frame).
    """

    __slots__ = ("timeout_s", "window_mask", "failures_to_invalid", "good_frames_to_recover",
                 "history", "valid", "reason", "good_run", "last_good_t", "last_counter", "received",
                 "timeouts")

    def __init__(self, timeout_s: float | None, failure_window: int = 8, failures_to_invalid: int = 2,
                 good_frames_to_recover: int = 3):
        self.timeout_s = timeout_s if timeout_s is not None else float("inf")
        self.window_mask = (1 << failure_window) - 1
        self.failures_to_invalid = failures_to_invalid
        self.good_frames_to_recover = good_frames_to_recover
        self.history = 0  #: bit i set = the i-th latest frame failed
        self.valid = True  #: False after invalidation until a run of good frames
        self.reason = SignalStatus.OK  #: why invalid
        self.good_run = 0
        self.last_good_t = float("nan")
        self.last_counter: int | None = None
        self.received = False  #: a good frame was ever accepted
        self.timeouts = 0

    def check_gap(self, t: float) -> None:
        """Before accepting a frame at ``t``: a gap longer than the timeout since
        the last good frame invalidates the message (the frame then starts the
        recovery run) and resynchronises the counter."""
        if self.received and abs(t - self.last_good_t) > self.timeout_s:
            self._invalidate(SignalStatus.TIMEOUT)
            self.timeouts += 1
            self.last_counter = None

    def failed(self, status: FrameStatus) -> None:
        """Record a failed frame."""
        self.history = ((self.history << 1) | 1) & self.window_mask
        self.good_run = 0
        if self.valid and self.history.bit_count() >= self.failures_to_invalid:
            self._invalidate(FAILURE_REASON[status])
        elif not self.valid and self.reason is SignalStatus.TIMEOUT:
            self.reason = FAILURE_REASON[status]

    def accepted(self, t: float) -> None:
        """Record a good frame received at ``t``."""
        self.history = (self.history << 1) & self.window_mask
        self.last_good_t = t
        self.received = True
        if not self.valid:
            self.good_run += 1
            if self.good_run >= self.good_frames_to_recover:
                self.valid = True
                self.reason = SignalStatus.OK
                self.good_run = 0

    def _invalidate(self, reason: SignalStatus) -> None:
        self.valid = False
        self.reason = reason
        self.good_run = 0

    def status(self, t: float) -> SignalStatus:
        """Message-level status at time ``t``."""
        if not self.received:
            return SignalStatus.MISSING if self.valid else self.reason
        if not self.valid:
            return self.reason
        if abs(t - self.last_good_t) > self.timeout_s:
            return SignalStatus.TIMEOUT
        return SignalStatus.OK


class ActiveFreshness:
    """The three-cycle rule while ACTIVE for signals whose
    message is slower than the monitor cycle: each such signal has a timeout
    while ACTIVE (monitor.busio.mapping.active_timeout) shorter than its
    message's own, and :meth:`apply` marks it TIMEOUT once its last frame is
    older than that. It works on the cycle's snapshot alone (receive times
    and cycle time), so the daemon and both replay paths apply it the same
    way; the caller applies it while the state machine is ACTIVE.

    ``limits``: canonical signal name -> timeout while ACTIVE [s]."""

    __slots__ = ("limits",)

    def __init__(self, limits: dict[str, float]):
        self.limits = tuple(limits.items())

    @classmethod
    def from_mapping(cls, mapping: ResolvedMapping) -> ActiveFreshness:
        """The signals of ``mapping`` (a ResolvedMapping) whose message's
        timeout while ACTIVE is shorter than its timeout; a derived signal
        takes the shortest of its inputs'."""
        def shortened(message: str) -> float | None:
            spec = mapping.messages[message]
            a, full = spec.active_timeout_s, spec.timeout_s
            return a if a is not None and (full is None or a < full) else None

        limits: dict[str, float] = {}
        for name, sspec in mapping.signals.items():
            a = shortened(sspec.message)
            if a is not None and not name.startswith("aux_"):
                limits[name] = a
        for name, d in mapping.derived.items():
            known = [a for a in (shortened(mapping.signals[i].message) for i in d.inputs) if a is not None]
            if known:
                limits[name] = min(known)
        return cls(limits)

    def apply(self, snap: SignalSnapshot) -> SignalSnapshot:
        """``snap`` with each limited signal whose last frame is older than its
        limit at ``snap.time`` marked TIMEOUT (the same object when none is)."""
        t = snap.time
        stale = None
        ok = SignalStatus.OK
        for name, limit in self.limits:
            sv = snap[name]
            if sv.status is ok and not t - sv.timestamp <= limit:
                if stale is None:
                    stale = {}
                stale[name] = type(sv)(sv.value, sv.timestamp, SignalStatus.TIMEOUT)
        if stale is None:
            return snap
        values = {n: snap[n] for n in snap}
        values.update(stale)
        return type(snap)(t, values)
