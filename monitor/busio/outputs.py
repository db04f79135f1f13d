"""The monitor's own frames:
MonitorCommand every cycle with alive counter and CRC, and the diagnostics
frames (MonitorDiagnostics, MonitorMargins and, when configured,
MonitorFriction) at a lower rate.

The enums are those of monitor.activation.codes; they mirror the value
tables of dbc/stabmon.dbc (a test checks them).
Inputs are SI; conversion to the database units (deg, km/h, ms) happens here.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import can

from monitor.activation.codes import Command, Reason, State
from monitor.busio.encoder import FrameEncoder
from monitor.busio.mapping import ResolvedMapping, resolve_mapping

if TYPE_CHECKING:
    from cantools.database.can import Signal

    from monitor.busio.secoc import Authenticator
    from monitor.config.model import StabmonConfig

__all__ = ["Command", "MonitorState", "AbortReason", "DiagnosticsValues", "MonitorCommandEncoder",
           "DiagnosticsEncoder", "OutputSender"]


# One definition of the bus enums, owned by the activation logic; the names
# here are the DBC value-table names (MonitorCommand.MonitorState/AbortReason).
MonitorState = State
AbortReason = Reason


def _as_enum(enum_cls: type[enum.IntEnum], value: Any) -> enum.IntEnum:
    """Accept the enum, an int, a name in any case, or any enum whose name matches."""
    if isinstance(value, enum_cls):
        return value
    if isinstance(value, enum.Enum):
        value = value.name
    if isinstance(value, str):
        try:
            return enum_cls[value.strip().upper()]
        except KeyError:
            raise ValueError(f"{value!r} is not a {enum_cls.__name__}; expected one of {', '.join(m.name for m in enum_cls)}") from None
    return enum_cls(int(value))


def _clamp(value: float, signal: Signal, nan_value: float | None = None) -> float:
    """Saturate to the signal's range; NaN becomes ``nan_value`` or the maximum."""
    lo = signal.minimum if signal.minimum is not None else -math.inf
    hi = signal.maximum if signal.maximum is not None else math.inf
    if value != value:
        return hi if nan_value is None else nan_value
    return min(max(value, lo), hi)


class MonitorCommandEncoder:
    """MonitorCommand frames: command, state, abort reason, stability margin
    [-], time in ACTIVE [s]; counter and CRC filled in by the FrameEncoder."""

    def __init__(self, encoder: FrameEncoder, message: str = "MonitorCommand", authenticator: Authenticator | None = None):
        self.encoder = encoder
        self.message_name = message
        #: writes freshness value and MAC into every frame (monitor.busio.secoc), None: unauthenticated
        self.authenticator = authenticator
        msg = encoder.message(message)
        self._margin = msg.get_signal_by_name("StabilityMargin")
        names = {s.name for s in msg.signals}
        self._time = msg.get_signal_by_name("ExcitationActiveTime") if "ExcitationActiveTime" in names else None

    def encode(self, command: Any, state: Any, reason: Any = AbortReason.NONE, margin: float = float("nan"),
               active_time_s: float = 0.0, *, timestamp: float = 0.0) -> can.Message:
        """A NaN margin is sent as the range minimum (unknown means unsafe)."""
        values = {
            "Command": int(_as_enum(Command, command)),
            "MonitorState": int(_as_enum(MonitorState, state)),
            "AbortReason": int(_as_enum(AbortReason, reason)),
            "StabilityMargin": _clamp(float(margin), self._margin, nan_value=self._margin.minimum),
        }
        if self._time is not None:
            values["ExcitationActiveTime"] = _clamp(float(active_time_s), self._time, nan_value=0.0)
        frame = self.encoder.encode(self.message_name, values, timestamp=timestamp)
        if self.authenticator is not None:
            frame.data = self.authenticator.sign(frame.data)
        return frame


@dataclass(frozen=True)
class DiagnosticsValues:
    """What the diagnostics frames carry, in SI units."""

    beta_rad: float = float("nan")  #: estimated side-slip angle
    alpha_r_rad: float = float("nan")  #: estimated rear slip angle
    utilization_front: float = float("nan")  #: [-]
    utilization_rear: float = float("nan")  #: [-]
    mu_used: float = float("nan")  #: [-]
    vx_mps: float = float("nan")  #: estimated longitudinal velocity [m/s]
    region_margin: float = float("nan")  #: [-], positive inside
    rear_slip_limit_rad: float = float("nan")
    decision_latency_s: float = float("nan")
    region_found: bool = False
    lookup_ok: bool = False
    rear_slip_ok: bool = False
    rear_lock_ok: bool = False
    envelope_ok: bool = False
    phase_plane_ok: bool = False
    mu_bus: float = float("nan")  #: friction from the bus (or the default) [-]
    mu_tires: float = float("nan")  #: friction the tires show, NaN while not observable [-]
    mu_tires_sigma: float = float("nan")  #: its standard deviation [-]
    mu_lower_bound: float = float("nan")  #: [-]
    friction_mismatch: bool = False
    utilization_ok: bool = False
    utilization_margin_front: float = float("nan")  #: 1 - utilization / limit [-]
    utilization_margin_rear: float = float("nan")


_DEG = 180.0 / math.pi


class DiagnosticsEncoder:
    """MonitorDiagnostics + MonitorMargins (+ MonitorFriction when ``friction``
    is given) frames from :class:`DiagnosticsValues`. NaN values are sent as
    the signal's maximum (beyond any real value), NaN utilization margins as
    the minimum (unknown means unsafe)."""

    def __init__(self, encoder: FrameEncoder, estimates: str = "MonitorDiagnostics", margins: str = "MonitorMargins",
                 friction: str | None = None):
        self.encoder = encoder
        self.estimates = estimates
        self.margins = margins
        self.friction = friction
        names = (estimates, margins) + ((friction,) if friction else ())
        self._sig = {s.name: s for name in names for s in encoder.message(name).signals}

    def _v(self, name: str, value: float) -> float:
        return _clamp(float(value), self._sig[name])

    def encode(self, d: DiagnosticsValues, *, timestamp: float = 0.0) -> list[can.Message]:
        est = {
            "EstSideslipAngle": self._v("EstSideslipAngle", d.beta_rad * _DEG),
            "EstRearSlipAngle": self._v("EstRearSlipAngle", d.alpha_r_rad * _DEG),
            "UtilizationFront": self._v("UtilizationFront", d.utilization_front),
            "UtilizationRear": self._v("UtilizationRear", d.utilization_rear),
            "FrictionUsed": self._v("FrictionUsed", d.mu_used),
        }
        mar = {
            "RegionFound": int(bool(d.region_found)),
            "LookupMonitorOk": int(bool(d.lookup_ok)),
            "RearSlipMonitorOk": int(bool(d.rear_slip_ok)),
            "RearLockMonitorOk": int(bool(d.rear_lock_ok)),
            "EnvelopeMonitorOk": int(bool(d.envelope_ok)),
            "PhasePlaneMonitorOk": int(bool(d.phase_plane_ok)),
            "EstLongitudinalVelocity": self._v("EstLongitudinalVelocity", d.vx_mps * 3.6),
            "RegionMargin": self._v("RegionMargin", d.region_margin),
            "RearSlipLimit": self._v("RearSlipLimit", d.rear_slip_limit_rad * _DEG),
            "DecisionLatency": self._v("DecisionLatency", d.decision_latency_s * 1e3),
        }
        out = [self.encoder.encode(self.estimates, est, timestamp=timestamp),
               self.encoder.encode(self.margins, mar, timestamp=timestamp)]
        if self.friction:
            sig = self._sig
            fr = {
                "FrictionMismatch": int(bool(d.friction_mismatch)),
                "TireFrictionValid": int(d.mu_tires == d.mu_tires),
                "UtilizationMonitorOk": int(bool(d.utilization_ok)),
                "FrictionTires": self._v("FrictionTires", d.mu_tires),
                "FrictionTiresSigma": self._v("FrictionTiresSigma", d.mu_tires_sigma),
                "FrictionLowerBound": self._v("FrictionLowerBound", d.mu_lower_bound),
                "FrictionBus": self._v("FrictionBus", d.mu_bus),
                "UtilizationMarginFront": _clamp(float(d.utilization_margin_front), sig["UtilizationMarginFront"],
                                                 nan_value=sig["UtilizationMarginFront"].minimum),
                "UtilizationMarginRear": _clamp(float(d.utilization_margin_rear), sig["UtilizationMarginRear"],
                                                nan_value=sig["UtilizationMarginRear"].minimum),
            }
            out.append(self.encoder.encode(self.friction, fr, timestamp=timestamp))
        return out


class OutputSender:
    """Sends MonitorCommand on every :meth:`send` call (once per cycle) and the
    diagnostics frames when ``diagnostics_period_s`` has passed."""

    def __init__(self, bus: can.BusABC | None, command: MonitorCommandEncoder,
                 diagnostics: DiagnosticsEncoder | None = None, diagnostics_period_s: float = 0.05):
        self.bus = bus
        self.command = command
        self.diagnostics = diagnostics
        self.diagnostics_period_s = diagnostics_period_s
        self._last_diag = -math.inf
        self.sent = 0
        self.send_errors = 0

    @classmethod
    def from_config(cls, cfg: StabmonConfig, bus: can.BusABC | None,
                    mapping: ResolvedMapping | None = None) -> OutputSender:
        m = mapping if mapping is not None else resolve_mapping(cfg)
        enc = FrameEncoder.from_config(cfg, m, outputs=True)
        diag = None
        if len(m.diagnostics_messages) >= 2:
            diag = DiagnosticsEncoder(enc, *m.diagnostics_messages[:3])
        auth = None
        spec = m.outputs.get(m.command_message)
        if spec is not None and spec.auth is not None:
            from monitor.busio.secoc import Authenticator

            auth = Authenticator(*spec.auth)
        return cls(bus, MonitorCommandEncoder(enc, m.command_message, auth), diag, cfg.bus.diagnostics_period_s)

    def frames(self, t: float, command: Any, state: Any, reason: Any = AbortReason.NONE,
               margin: float = float("nan"), diagnostics: DiagnosticsValues | None = None,
               active_time_s: float = 0.0) -> list[can.Message]:
        """The frames due at cycle time ``t`` [s] (command first)."""
        out = [self.command.encode(command, state, reason, margin, active_time_s, timestamp=t)]
        if self.diagnostics is not None and diagnostics is not None and \
                t - self._last_diag >= self.diagnostics_period_s - 1e-6:
            self._last_diag = t
            out.extend(self.diagnostics.encode(diagnostics, timestamp=t))
        return out

    def send(self, t: float, command: Any, state: Any, reason: Any = AbortReason.NONE,
             margin: float = float("nan"), diagnostics: DiagnosticsValues | None = None,
             active_time_s: float = 0.0) -> list[can.Message]:
        """Build and send this cycle's frames; bus errors are counted, not raised."""
        frames = self.frames(t, command, state, reason, margin, diagnostics, active_time_s)
        if self.bus is not None:
            for f in frames:
                try:
                    self.bus.send(f)
                    self.sent += 1
                except can.CanError:
                    self.send_errors += 1
        return frames
