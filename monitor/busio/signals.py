"""Canonical signals: the names, SI units and per-cycle snapshot that the bus
edge hands to the pipeline.

The decoder (monitor.busio.decoder) turns CAN frames into
:class:`SignalValue` records; :class:`SignalSnapshot` is the pipeline's view
of every canonical signal at one cycle time: value in SI units, receive
timestamp and a status that says whether it is usable now and why not.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator, Mapping
from dataclasses import dataclass


class SignalStatus(enum.Enum):
    """Why a canonical signal is or is not usable at this cycle."""

    OK = "ok"
    NOT_MAPPED = "not_mapped"  #: the config maps no message/signal to it
    MISSING = "missing"  #: mapped, but no frame received yet
    TIMEOUT = "timeout"  #: last good frame older than the message timeout
    COUNTER = "counter"  #: alive-counter failures (repeated / wrong sequence)
    CRC = "crc"  #: checksum failures
    LENGTH = "length"  #: DLC/length does not match the database
    RANGE = "range"  #: decoded value outside the signal's range
    INVALID = "invalid"  #: marked invalid by the sender (quality/invalid value)

    #: members are singletons compared by identity: hash them by identity too
    #: (Enum's own hash is a Python-level hash of the name, slow in per-frame dicts and sets)
    __hash__ = object.__hash__


#: canonical name -> (SI unit, required, description). "required" marks the
#: signals every cycle needs; groups with alternatives (engine vs. e-axle
#: torque, per-wheel vs. per-axle brake pressure) are checked by the pipeline.
CANONICAL_SIGNALS: dict[str, tuple[str, bool, str]] = {
    "wheel_speed_fl": ("rad/s", True, "front-left wheel spin rate"),
    "wheel_speed_fr": ("rad/s", True, "front-right wheel spin rate"),
    "wheel_speed_rl": ("rad/s", True, "rear-left wheel spin rate"),
    "wheel_speed_rr": ("rad/s", True, "rear-right wheel spin rate"),
    "yaw_rate": ("rad/s", True, "yaw rate, positive turning left (ISO 8855)"),
    "accel_x": ("m/s^2", True, "longitudinal acceleration, positive forward"),
    "accel_y": ("m/s^2", True, "lateral acceleration, positive left"),
    "steering_wheel_angle": ("rad", True, "steering-wheel angle, positive left"),
    "steering_wheel_rate": ("rad/s", False, "steering-wheel rate (derived if absent)"),
    "engine_torque": ("Nm", False, "engine output torque"),
    "engine_speed": ("rad/s", False, "engine speed"),
    "gear": ("-", False, "engaged gear, 1..n (0 neutral)"),
    "front_axle_torque": ("Nm", False, "front-axle (e-axle / wheel) propulsion torque"),
    "brake_pressure_fl": ("Pa", False, "front-left brake pressure"),
    "brake_pressure_fr": ("Pa", False, "front-right brake pressure"),
    "brake_pressure_rl": ("Pa", False, "rear-left brake pressure"),
    "brake_pressure_rr": ("Pa", False, "rear-right brake pressure"),
    "brake_pressure_front": ("Pa", False, "front-axle brake pressure"),
    "brake_pressure_rear": ("Pa", False, "rear-axle brake pressure"),
    "brake_pressure_master": ("Pa", False, "master-cylinder pressure"),
    "friction_estimate": ("-", False, "road friction estimate mu"),
    "friction_quality": ("-", False, "friction estimate quality 0..1"),
    "excitation_request": ("-", False, "1 when the friction estimator requests an excitation"),
    "requested_torque": ("Nm", False, "requested excitation torque T"),
    "requested_bias": ("-", False, "requested front bias b_f"),
    "requested_front_torque": ("Nm", False, "requested front-axle excitation torque"),
    "requested_rear_torque": ("Nm", False, "requested rear-axle excitation torque (braking negative)"),
    "excitation_active": ("-", False, "1 while the excitation controller applies torque"),
    "esc_active": ("-", False, "ESC intervention"),
    "abs_active": ("-", False, "ABS intervention"),
    "tcs_active": ("-", False, "traction control intervention"),
    "brake_pedal": ("-", False, "driver brake pedal pressed"),
    "sideslip_angle": ("rad", False, "measured vehicle side-slip angle beta"),
    "lateral_velocity": ("m/s", False, "measured lateral velocity at the CoG"),
    "ground_speed": ("m/s", False, "measured longitudinal ground speed (GNSS/INS)"),
}

_OK = SignalStatus.OK

REQUIRED_SIGNALS: tuple[str, ...] = tuple(n for n, (_, req, _) in CANONICAL_SIGNALS.items() if req)
#: the canonical names in order, and each one's index in it
CANONICAL_NAMES: tuple[str, ...] = tuple(CANONICAL_SIGNALS)
CANONICAL_INDEX: dict[str, int] = {n: i for i, n in enumerate(CANONICAL_NAMES)}
_NAN = float("nan")


@dataclass(slots=True)
class SignalValue:
    """One canonical signal as the pipeline sees it at a cycle."""

    value: float  #: SI units of CANONICAL_SIGNALS; NaN when never received
    timestamp: float  #: receive time of the frame it came from [s]; NaN if none
    status: SignalStatus

    @property
    def ok(self) -> bool:
        return self.status is SignalStatus.OK


class SignalSnapshot(Mapping[str, SignalValue]):
    """Every canonical signal at cycle time ``time`` [s]. Unknown or unmapped
    names read as NOT_MAPPED with a NaN value, never a KeyError.

    Held either as a dict of SignalValues (the constructor) or as columns in
    canonical order (:meth:`_columns`, the compiled replay path); each form
    gives the other's views when asked, so readers see one snapshot."""

    __slots__ = ("time", "_values", "_canonical", "_usable", "_raw", "_times", "_statuses", "_carried")

    _UNMAPPED = SignalValue(float("nan"), float("nan"), SignalStatus.NOT_MAPPED)

    def __init__(self, time: float, values: Mapping[str, SignalValue]):
        self.time = float(time)
        self._values: dict[str, SignalValue] | None = dict(values)
        self._canonical: list[SignalValue] | None = None
        self._usable: list[float] | None = None
        self._raw: list[float] | None = None
        self._times: list[float] | None = None
        self._statuses: list[SignalStatus] | None = None
        self._carried: dict[str, int] | None = None

    @classmethod
    def _own(cls, time: float, values: dict[str, SignalValue],
             canonical: list[SignalValue] | None = None) -> SignalSnapshot:
        """A snapshot that takes ``values`` (a dict no one else changes) without
        copying it; ``canonical``, when given, is :meth:`canonical` of it."""
        snap = cls.__new__(cls)
        snap.time = float(time)
        snap._values = values
        snap._canonical = canonical
        snap._usable = snap._raw = snap._times = snap._statuses = snap._carried = None
        return snap

    @classmethod
    def _columns(cls, time: float, carried: dict[str, int], raw: list[float], times: list[float],
                 statuses: list[SignalStatus], usable: list[float]) -> SignalSnapshot:
        """A snapshot from lists in canonical order that no one else changes:
        each signal's value, receive time and status, and :meth:`usable_values`;
        ``carried``: the canonical names it carries (the others hold NaN, NaN,
        NOT_MAPPED), in the order they iterate, each with its canonical index."""
        snap = cls.__new__(cls)
        snap.time = float(time)
        snap._values = snap._canonical = None
        snap._carried, snap._raw, snap._times, snap._statuses, snap._usable = carried, raw, times, statuses, usable
        return snap

    def _dict(self) -> dict[str, SignalValue]:
        d = self._values
        if d is None:
            carried, c = self._carried, self.canonical()
            assert carried is not None  # the column form
            d = self._values = {n: c[i] for n, i in carried.items()}
        return d

    def canonical(self) -> list[SignalValue]:
        """The SignalValue of every canonical signal in CANONICAL_SIGNALS order
        (NOT_MAPPED for those the snapshot does not carry). Do not modify."""
        c = self._canonical
        if c is None:
            if self._values is not None:
                get = self._values.get
                c = [get(n, _UNMAPPED) for n in CANONICAL_NAMES]
            else:
                assert self._raw is not None and self._times is not None and self._statuses is not None
                c = list(map(SignalValue, self._raw, self._times, self._statuses))
            self._canonical = c
        return c

    def usable_values(self) -> list[float]:
        """Per canonical signal in CANONICAL_SIGNALS order: its SI value when
        OK, else NaN (:meth:`value` of each). Do not modify."""
        u = self._usable
        if u is None:
            nan = _NAN
            u = self._usable = [sv.value if sv.status is _OK else nan for sv in self.canonical()]
        return u

    def statuses(self) -> list[SignalStatus]:
        """Per canonical signal in CANONICAL_SIGNALS order: its status. Do not modify."""
        s = self._statuses
        if s is None:
            s = self._statuses = [sv.status for sv in self.canonical()]
        return s

    def timestamps(self) -> list[float]:
        """Per canonical signal in CANONICAL_SIGNALS order: its receive time [s]
        (NaN if none). Do not modify."""
        t = self._times
        if t is None:
            t = self._times = [sv.timestamp for sv in self.canonical()]
        return t

    def __getitem__(self, name: str) -> SignalValue:
        if self._values is not None:
            return self._values.get(name, _UNMAPPED)
        assert self._carried is not None and self._raw is not None and self._times is not None
        i = self._carried.get(name)
        if i is None:
            return _UNMAPPED
        c = self._canonical
        if c is not None:
            return c[i]
        return SignalValue(self._raw[i], self._times[i], self._statuses[i])  # type: ignore[index]

    def __contains__(self, name: object) -> bool:
        """True for the names this snapshot carries (mapped or derived)."""
        return name in (self._values if self._values is not None else self._carried)  # type: ignore[operator]

    def __iter__(self) -> Iterator[str]:
        return iter(self._dict())

    def __len__(self) -> int:
        return len(self._values) if self._values is not None else len(self._carried or ())

    def ok(self, name: str) -> bool:
        """True when the signal is mapped, fresh and valid."""
        return self[name].status is SignalStatus.OK

    def value(self, name: str, default: float = float("nan")) -> float:
        """The signal's SI value if it is OK, else ``default``."""
        v = self[name]
        return v.value if v.status is _OK else default

    def problems(self, names: tuple[str, ...] = REQUIRED_SIGNALS) -> dict[str, SignalStatus]:
        """The named signals that are not OK, with their status."""
        return {n: self[n].status for n in names if self[n].status is not SignalStatus.OK}


_UNMAPPED = SignalSnapshot._UNMAPPED
