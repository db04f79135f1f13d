"""The ``bus``, ``database`` and ``mapping`` config sections: where the CAN
frames come from, which databases describe them, and how canonical signals
(monitor.busio.signals) are tied to database messages and signals with unit
conversion, sign, timeout and protection.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from monitor.busio.signals import CANONICAL_SIGNALS
from monitor.config.schema import field

ProtectionKind = Literal["none", "counter", "e2e_p01"]

#: functions a derived canonical signal can be computed with (monitor.busio.derived)
DerivedFunction = Literal["excitation_torque", "excitation_front_bias", "sum", "difference", "mean", "product", "max", "min"]

#: prefix of auxiliary mapped signals: inputs of derived signals only, never
#: handed to the pipeline under their own name
AUX_PREFIX = "aux_"


@dataclass(frozen=True)
class BusConfig:
    """python-can bus and the monitor's output timing."""

    interface: str | None = field(default=None, metadata={"doc": "python-can interface (socketcan, virtual, pcan, ...); null = python-can config/env"})
    channel: str | None = field(default=None, metadata={"doc": "python-can channel (vcan0, can0, ...); null = python-can config/env"})
    bitrate: int = field(default=500000, metadata={"gt": 0, "max": 8_000_000, "unit": "bit/s"})
    fd: bool = field(default=False, metadata={"doc": "CAN FD (the default database is classic CAN)"})
    receive_own_messages: bool = field(default=False)
    options: dict[str, Any] = field(default_factory=dict, metadata={"doc": "extra keyword arguments for can.Bus"})
    command_period_s: float = field(default=0.01, metadata={"gt": 0, "max": 1.0, "unit": "s", "doc": "monitor cycle and MonitorCommand period"})
    diagnostics_period_s: float = field(default=0.05, metadata={"gt": 0, "max": 10.0, "unit": "s", "doc": "diagnostics frames period"})

    def validate(self) -> None:
        if self.diagnostics_period_s < self.command_period_s:
            raise ValueError("diagnostics_period_s must be at least command_period_s")


@dataclass(frozen=True)
class DatabaseConfig:
    """CAN databases (any format cantools reads: DBC, KCD, SYM, ARXML)."""

    path: str = field(default="../dbc/stabmon.dbc", metadata={"doc": "input database; relative to the config file"})
    extra_paths: tuple[str, ...] = field(default=(), metadata={"doc": "further input databases (e.g. the excitation request on a production car's bus)"})
    output_path: str | None = field(default=None, metadata={"doc": "database defining the monitor's output messages; null = path"})
    strict: bool = field(default=True, metadata={"doc": "cantools strict loading (overlapping signals are errors)"})
    command_message: str = field(default="MonitorCommand", metadata={"doc": "output message sent every cycle"})
    diagnostics_messages: tuple[str, ...] = field(default=("MonitorDiagnostics", "MonitorMargins"), metadata={"doc": "output messages sent at diagnostics_period_s: estimates, margins and (optional) friction (MonitorFriction in dbc/stabmon.dbc)"})


@dataclass(frozen=True)
class SupervisionDefaults:
    """Per-message supervision settings used where a message does not set its own
    (opendbc-style: timeout, counter, CRC, length, range, debouncing)."""

    timeout_periods: float = field(default=3.0, metadata={"gt": 1.0, "max": 100.0, "unit": "periods", "doc": "message timeout in cycle times"})
    max_counter_delta: int = field(default=2, metadata={"min": 1, "max": 14, "doc": "counter jump 2..this is OK_SOME_LOST; larger is WRONG_SEQUENCE"})
    failure_window: int = field(default=8, metadata={"min": 1, "max": 64, "unit": "frames", "doc": "frames looked at for debouncing"})
    failures_to_invalid: int = field(default=2, metadata={"min": 1, "max": 64, "unit": "frames", "doc": "failed frames within the window that invalidate the message"})
    good_frames_to_recover: int = field(default=3, metadata={"min": 1, "max": 100, "unit": "frames", "doc": "consecutive good frames to become valid again"})
    check_length: bool = field(default=True, metadata={"doc": "DLC must equal the database length"})
    check_range: bool = field(default=True, metadata={"doc": "values outside the database min/max are RANGE"})

    def validate(self) -> None:
        if self.failures_to_invalid > self.failure_window:
            raise ValueError("failures_to_invalid must not exceed failure_window")


@dataclass(frozen=True)
class MessageConfig:
    """Protection and supervision of one database message. Unset (null) values
    take the database's attributes (GenMsgCycleTime, E2EDataID) or the
    mapping defaults."""

    protection: ProtectionKind | None = field(default=None, metadata={"doc": "none | counter (alive counter only) | e2e_p01 (AUTOSAR E2E Profile 1: CRC8 0x1D + data ID + counter); null = what the database attributes declare (E2EProfile), else none"})
    counter_signal: str | None = field(default=None, metadata={"doc": "alive-counter signal"})
    crc_signal: str | None = field(default=None, metadata={"doc": "CRC signal (8 bits, byte aligned)"})
    data_id: int | None = field(default=None, metadata={"min": 0, "max": 0xFFFF, "doc": "E2E data ID; null = the database attribute E2EDataID"})
    counter_modulus: int | None = field(default=None, metadata={"min": 2, "max": 256, "doc": "counter wraps at this value; null = 15 for e2e_p01, 2^bits otherwise"})
    frame_id: int | None = field(default=None, metadata={"min": 0, "max": 0x1FFFFFFF, "doc": "CAN ID to use instead of the database's (e.g. the stabmon messages on a car whose bus already uses their IDs)"})
    period_s: float | None = field(default=None, metadata={"gt": 0, "unit": "s", "doc": "cycle time; null = database GenMsgCycleTime"})
    timeout_s: float | None = field(default=None, metadata={"gt": 0, "unit": "s", "doc": "timeout; null = timeout_periods x period"})
    timeout_periods: float | None = field(default=None, metadata={"gt": 1.0, "unit": "periods"})
    active_timeout_s: float | None = field(default=None, metadata={"gt": 0, "unit": "s", "doc": "timeout while ACTIVE; null = the shorter of timeout_s and period_s + 2 monitor cycles, so the loss of this message aborts within 3 cycles of its first missing frame"})
    long_timeout_reason: str | None = field(default=None, metadata={"doc": "why losing this message during ACTIVE may take longer than 3 cycles to abort, or need not abort (the message does not gate a running excitation); with it the timeout while ACTIVE is timeout_s (check-config lists it)"})
    max_counter_delta: int | None = field(default=None, metadata={"min": 1, "max": 255})
    failure_window: int | None = field(default=None, metadata={"min": 1, "max": 64})
    failures_to_invalid: int | None = field(default=None, metadata={"min": 1, "max": 64})
    good_frames_to_recover: int | None = field(default=None, metadata={"min": 1, "max": 100})
    check_length: bool | None = field(default=None)
    check_range: bool | None = field(default=None)

    def validate(self) -> None:
        if self.protection is None and (self.counter_signal or self.crc_signal or self.data_id is not None):
            raise ValueError("counter_signal/crc_signal/data_id need protection: counter or e2e_p01")
        if self.protection == "none" and (self.counter_signal or self.crc_signal):
            raise ValueError("protection 'none' takes no counter_signal/crc_signal")
        if self.protection in ("counter", "e2e_p01") and not self.counter_signal:
            raise ValueError(f"protection {self.protection!r} needs counter_signal")
        if self.protection == "e2e_p01" and not self.crc_signal:
            raise ValueError("protection 'e2e_p01' needs crc_signal")
        if self.protection == "counter" and self.crc_signal:
            raise ValueError("protection 'counter' takes no crc_signal (use e2e_p01)")
        if self.active_timeout_s is not None and self.long_timeout_reason is not None:
            raise ValueError("active_timeout_s and long_timeout_reason exclude each other (the reason keeps timeout_s)")
        if self.long_timeout_reason is not None and not self.long_timeout_reason.strip():
            raise ValueError("long_timeout_reason: expected a sentence saying why a longer timeout is safe")


@dataclass(frozen=True)
class QualifierConfig:
    """A validity signal of the same message sent by the sensor itself."""

    signal: str = field(metadata={"doc": "qualifier signal of the same message"})
    ok_values: tuple[int, ...] = field(default=(0,), metadata={"min_len": 1, "doc": "raw values meaning valid"})


@dataclass(frozen=True)
class SignalMappingConfig:
    """One canonical signal <- one database signal.
    SI value = sign * convert(unit -> SI)(scale * physical + offset)."""

    message: str = field(metadata={"doc": "database message name"})
    signal: str = field(metadata={"doc": "signal name in that message"})
    unit: str | None = field(default=None, metadata={"doc": "physical unit on the bus; null = the database's unit"})
    sign: Literal[1, -1] = field(default=1, metadata={"doc": "-1 flips the database's sign convention to ISO 8855"})
    scale: float = field(default=1.0, metadata={"doc": "extra factor applied to the physical value before the unit conversion"})
    offset: float = field(default=0.0, metadata={"doc": "extra offset (bus unit) applied after scale"})
    minimum: float | None = field(default=None, metadata={"doc": "range check lower bound in bus units; null = database minimum"})
    maximum: float | None = field(default=None, metadata={"doc": "range check upper bound in bus units; null = database maximum"})
    qualifier: QualifierConfig | None = field(default=None)

    def validate(self) -> None:
        if self.scale == 0:
            raise ValueError("scale must not be 0")
        if self.minimum is not None and self.maximum is not None and self.maximum < self.minimum:
            raise ValueError("maximum must not be below minimum")


@dataclass(frozen=True)
class DerivedSignalConfig:
    """A canonical signal computed from mapped ones (monitor.busio.derived)."""

    function: DerivedFunction = field(metadata={"doc": "excitation_torque: T = front - rear; excitation_front_bias: b_f = front / (front - rear); sum, difference (a - b), mean, product, max, min"})
    inputs: tuple[str, ...] = field(metadata={"min_len": 1, "doc": "names of mapped signals (canonical or aux_*)"})

    def validate(self) -> None:
        two = ("excitation_torque", "excitation_front_bias", "difference")
        if self.function in two and len(self.inputs) != 2:
            raise ValueError(f"function {self.function!r} takes exactly 2 inputs")
        if len(set(self.inputs)) != len(self.inputs):
            raise ValueError("inputs must be distinct")


@dataclass(frozen=True)
class SecurityConfig:
    """Authenticated frames (monitor.busio.secoc): a freshness value and a
    truncated AES-128 CMAC on the excitation request (verified) and on the
    command message (produced). Off until a key file is named."""

    key_file: str | None = field(default=None, metadata={"doc": "file with the 128-bit key (32 hexadecimal digits), relative to the config file; null = no authentication. Keep it out of the repository"})
    authenticated_messages: tuple[str, ...] = field(default=(), metadata={"doc": "input messages whose frames must verify (each with <name>_Freshness and <name>_MAC signals); a frame that does not is rejected (auth_failed / freshness)"})
    sign_command: bool = field(default=True, metadata={"doc": "write freshness and MAC into the command message (it must have the two signals) when a key is set"})
    freshness_window: int = field(default=16, metadata={"min": 1, "max": 1 << 20, "doc": "a received freshness value may run ahead of the last accepted one by at most this (lost frames); older or equal ones are replays"})

    def validate(self) -> None:
        if self.key_file is None and self.authenticated_messages:
            raise ValueError("authenticated_messages need key_file")


@dataclass(frozen=True)
class MappingConfig:
    """Canonical signals <- database."""

    defaults: SupervisionDefaults = field(default_factory=SupervisionDefaults)
    messages: dict[str, MessageConfig] = field(default_factory=dict, metadata={"doc": "protection/supervision per database message name"})
    signals: dict[str, SignalMappingConfig] = field(default_factory=dict, metadata={"doc": "canonical (or aux_*) name -> message/signal"})
    derived: dict[str, DerivedSignalConfig] = field(default_factory=dict, metadata={"doc": "canonical name -> function of mapped signals"})

    def validate(self) -> None:
        known = ", ".join(CANONICAL_SIGNALS)
        for name in self.signals:
            if name not in CANONICAL_SIGNALS and not name.startswith(AUX_PREFIX):
                raise ValueError(f"signals.{name}: not a canonical signal name (nor {AUX_PREFIX}*); expected one of: {known}")
        for name, spec in self.derived.items():
            if name not in CANONICAL_SIGNALS:
                raise ValueError(f"derived.{name}: not a canonical signal name; expected one of: {known}")
            if name in self.signals:
                raise ValueError(f"derived.{name}: also mapped directly under signals; keep one")
            for src in spec.inputs:
                if src not in self.signals:
                    raise ValueError(f"derived.{name}.inputs: {src!r} is not mapped under signals")
