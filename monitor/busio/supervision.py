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

from numba.extending import register_jitable

from monitor.busio.signals import SignalStatus
from monitor.codes import code_tuple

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


#: The rules below work on codes, a status's position in these tuples (:data:`F`, :data:`S`), and on
#: plain numbers: they are plain Python functions that :class:`MessageSupervisor` and the decoder call,
#: and numba compiles the same definitions into the replay's block path (monitor.busio.block_decoder)
#: when a compiled function calls them (``register_jitable``).
FRAME_STATUSES: tuple[FrameStatus, ...] = tuple(FrameStatus)
SIGNAL_STATUSES: tuple[SignalStatus, ...] = tuple(SignalStatus)
#: the codes by name (``F.CRC_ERROR``, ``S.TIMEOUT``); numba compiles them in as constants
F = code_tuple("FrameCodes", (s.name for s in FRAME_STATUSES))
S = code_tuple("SignalCodes", (s.name for s in SIGNAL_STATUSES))
#: FrameStatus -> its code
FRAME_CODE: dict[FrameStatus, int] = {s: i for i, s in enumerate(FRAME_STATUSES)}
#: per frame status code, the signal status code a failure of that kind invalidates with (-1: no failure)
FAILURE_CODE: tuple[int, ...] = tuple(SIGNAL_STATUSES.index(FAILURE_REASON[s]) if s in FAILURE_REASON else -1
                                      for s in FRAME_STATUSES)


@register_jitable
def bad_time(t: float) -> bool:
    """A receive time that is not finite (NaN, inf): BAD_TIME, never a receive time."""
    return t - t != 0.0


@register_jitable
def length_error(n: int, length: int, check_length: bool) -> bool:
    """LENGTH_ERROR for a payload of ``n`` bytes where the database says
    ``length``: a shorter one always, a longer one when lengths are checked
    (else the decoder reads its first ``length`` bytes)."""
    return n != length and (check_length or n < length)


@register_jitable
def stale(received: bool, t: float, last_good_t: float, timeout_s: float) -> bool:
    """The last good frame (at ``last_good_t``, one was ``received``) lies
    more than the timeout away from ``t``, on either side."""
    return received and abs(t - last_good_t) > timeout_s


@register_jitable
def counter_check(last: int, received: int, modulus: int, max_delta: int) -> tuple[int, int, int]:
    """E2E-style alive-counter check of ``received`` after ``last``, the
    counter of the last accepted frame (-1: none, the first frame or after a
    timeout). delta = (received - last) mod modulus: 1 -> OK, 2..max_delta ->
    OK_SOME_LOST, 0 -> REPEATED, else WRONG_SEQUENCE; a value outside
    0..modulus-1 (15 under Profile 1) is WRONG_SEQUENCE; with no last counter
    any valid value is OK. Returns (frame status code, the counter to keep,
    frames lost): a wrong sequence with a valid value resynchronises on it."""
    if received >= modulus or received < 0:
        return F.WRONG_SEQUENCE, last, 0
    if last < 0:
        return F.OK, received, 0
    delta = (received - last) % modulus
    if delta == 1:
        return F.OK, received, 0
    if delta == 0:
        return F.REPEATED, last, 0
    if delta <= max_delta:
        return F.OK_SOME_LOST, received, delta - 1
    return F.WRONG_SEQUENCE, received, 0


@register_jitable
def popcount(x: int) -> int:
    """Set bits of the history ``x`` (a Python int, or numba's int64 bit pattern)."""
    n = 0
    while x:
        x &= x - 1
        n += 1
    return n


@register_jitable
def after_failure(history: int, valid: bool, reason: int, window_mask: int, failures_to_invalid: int,
                  failure: int) -> tuple[int, bool, int]:
    """A failed frame of code ``failure``: it enters the failure history; a
    valid message turns invalid at ``failures_to_invalid`` failures within
    the window, with the failure's reason; an invalid message that timed out
    takes the failure's reason. Returns (history, valid, reason); the run of
    good frames starts again."""
    history = ((history << 1) | 1) & window_mask
    if valid and popcount(history) >= failures_to_invalid:
        return history, False, FAILURE_CODE[failure]
    if not valid and reason == S.TIMEOUT:
        return history, valid, FAILURE_CODE[failure]
    return history, valid, reason


@register_jitable
def after_good(history: int, valid: bool, reason: int, good_run: int, window_mask: int,
               good_frames_to_recover: int) -> tuple[int, bool, int, int]:
    """A good frame: it enters the history as no failure; an invalid message
    is valid again after ``good_frames_to_recover`` good frames in a row.
    Returns (history, valid, reason, good_run)."""
    history = (history << 1) & window_mask
    if valid:
        return history, valid, reason, good_run
    good_run += 1
    if good_run >= good_frames_to_recover:
        return history, True, S.OK, 0
    return history, valid, reason, good_run


@register_jitable
def timed_out(timeouts: int) -> tuple[bool, int, int, int, int]:
    """A gap longer than the timeout before a frame: the message is invalid
    (TIMEOUT; the frame starts the recovery run) and the counter
    resynchronises. Returns (valid, reason, good_run, last counter, timeouts)."""
    return False, S.TIMEOUT, 0, -1, timeouts + 1


@register_jitable
def message_status(received: bool, valid: bool, reason: int, t: float, last_good_t: float, timeout_s: float) -> int:
    """The message's status code at ``t``: MISSING before its first good
    frame (unless invalid already), its reason while invalid, TIMEOUT when
    stale, else OK."""
    if not received:
        return S.MISSING if valid else reason
    if not valid:
        return reason
    if stale(received, t, last_good_t, timeout_s):
        return S.TIMEOUT
    return S.OK


def classify_counter(previous: int | None, received: int, modulus: int, max_delta: int) -> FrameStatus:
    """:func:`counter_check`'s frame status, ``previous`` None for no counter."""
    return FRAME_STATUSES[counter_check(-1 if previous is None else previous, received, modulus, max_delta)[0]]


class MessageSupervisor:
    """Debounced validity of one message (see module docstring), the rules
    above applied to its state.

    Times are receive timestamps [s]. ``last_counter`` is the counter of the
    last accepted frame (-1 = resynchronise on the next frame); ``reason``
    and :meth:`status` codes are :data:`S` codes.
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
        self.reason = S.OK  #: why invalid
        self.good_run = 0
        self.last_good_t = float("nan")
        self.last_counter = -1
        self.received = False  #: a good frame was ever accepted
        self.timeouts = 0

    def check_gap(self, t: float) -> None:
        """Before accepting a frame at ``t``: :func:`timed_out` when the last
        good frame is :func:`stale` at ``t``."""
        if stale(self.received, t, self.last_good_t, self.timeout_s):
            self.valid, self.reason, self.good_run, self.last_counter, self.timeouts = timed_out(self.timeouts)

    def failed(self, status: FrameStatus) -> None:
        """Record a failed frame."""
        self.history, self.valid, self.reason = after_failure(self.history, self.valid, self.reason,
                                                              self.window_mask, self.failures_to_invalid,
                                                              FRAME_CODE[status])
        self.good_run = 0

    def accepted(self, t: float) -> None:
        """Record a good frame received at ``t``."""
        self.history, self.valid, self.reason, self.good_run = after_good(
            self.history, self.valid, self.reason, self.good_run, self.window_mask, self.good_frames_to_recover)
        self.last_good_t = t
        self.received = True

    def status(self, t: float) -> SignalStatus:
        """Message-level status at time ``t``."""
        return SIGNAL_STATUSES[message_status(self.received, self.valid, self.reason, t, self.last_good_t,
                                              self.timeout_s)]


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
