"""The ``monitors`` config section."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monitor.config.schema import field
from monitor.monitors.plausibility import PlausibilityConfig


@dataclass(frozen=True)
class RearSlipMonitorConfig:
    """Rear-axle side-slip limit monitor."""

    limit_mode: Literal["tire_peak", "constant"] = field(default="tire_peak", metadata={"doc": "limit from the rear tire's peak, or a constant"})
    limit_constant_deg: float = field(default=4.0, metadata={"gt": 0, "unit": "deg"})
    safety_factor: float = field(default=0.8, metadata={"gt": 0, "max": 1.5, "unit": "-", "doc": "times the peak-force slip angle"})
    hysteresis_deg: float = field(default=0.5, metadata={"min": 0, "unit": "deg"})


@dataclass(frozen=True)
class EnvelopeMonitorConfig:
    """Stable handling envelope (Beal & Gerdes 2013), comparison only by default."""

    gates: bool = field(default=False, metadata={"doc": "let this monitor abort"})
    yaw_limit: Literal["mu_g", "rear_force"] = field(default="mu_g", metadata={"doc": "r_max = mu g / vx or the rear-force form"})


@dataclass(frozen=True)
class BetaPhasePlaneMonitorConfig:
    """beta / beta-dot phase plane |B1 beta_dot + B2 beta| <= 1 (Inagaki 1995)."""

    gates: bool = field(default=False)
    b1_s: float = field(default=2.49, metadata={"gt": 0, "unit": "s", "doc": "dry-road value"})
    b2: float = field(default=9.55, metadata={"gt": 0, "unit": "1/rad"})
    mu_points: tuple[float, ...] = field(default=(), metadata={"gt": 0, "increasing": True, "doc": "optional mu grid for per-mu coefficients (linear interpolation, clamped); empty: b1_s, b2 for every mu"})
    b1_s_points: tuple[float, ...] = field(default=(), metadata={"gt": 0, "unit": "s", "doc": "B1 at each mu_points value"})
    b2_points: tuple[float, ...] = field(default=(), metadata={"gt": 0, "unit": "1/rad", "doc": "B2 at each mu_points value"})

    def validate(self) -> None:
        n = len(self.mu_points)
        if len(self.b1_s_points) != n or len(self.b2_points) != n:
            raise ValueError("mu_points, b1_s_points and b2_points must have the same length")


@dataclass(frozen=True)
class UtilizationMonitorConfig:
    """Rear-axle combined utilization with the believed friction."""

    gates: bool = field(default=True, metadata={"doc": "let this monitor abort (reason utilization_limit)"})
    limit: float = field(default=1.0, metadata={"gt": 0, "max": 1.5, "unit": "-", "doc": "rear utilization sqrt(Fx^2+Fy^2)/(mu Fz) above this ... (1: the axle transmits mu Fz, 0.91 of the Magic Formula's peak of 1.10 mu Fz)"})
    time_s: float = field(default=0.1, metadata={"min": 0, "unit": "s", "doc": "... for this long aborts"})


@dataclass(frozen=True)
class MonitorsConfig:
    rear_slip: RearSlipMonitorConfig = field(default_factory=RearSlipMonitorConfig)
    plausibility: PlausibilityConfig = field(default_factory=PlausibilityConfig)
    utilization: UtilizationMonitorConfig = field(default_factory=UtilizationMonitorConfig)
    envelope: EnvelopeMonitorConfig = field(default_factory=EnvelopeMonitorConfig)
    beta_phase_plane: BetaPhasePlaneMonitorConfig = field(default_factory=BetaPhasePlaneMonitorConfig)
