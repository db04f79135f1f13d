"""The ``service`` config section: cycle timing, output rates, health
reporting and bus reconnection of the daemon and the replay (design
06-service.md 6.2, 04-monitor.md: one cycle per key message or timer)."""

from __future__ import annotations

from dataclasses import dataclass

from monitor.config.schema import field


@dataclass(frozen=True)
class CycleConfig:
    """When a monitor cycle runs (monitor.service.scheduler)."""

    period_s: float = field(default=0.01, metadata={"gt": 0, "max": 1.0, "unit": "s", "doc": "nominal cycle period (timer fallback)"})
    key_messages: tuple[str, ...] = field(
        default=(),
        metadata={"doc": "database message name(s) whose arrival completes a cycle; empty: the message of the mapped wheel_speed_rr"},
    )
    fallback_delay_periods: float = field(
        default=1.5, metadata={"min": 1.0, "max": 10.0, "unit": "periods", "doc": "silence after a cycle before the timer makes cycles"}
    )


@dataclass(frozen=True)
class ReconnectConfig:
    """Exponential backoff when the bus fails or vanishes."""

    initial_s: float = field(default=0.1, metadata={"gt": 0, "unit": "s", "doc": "first retry delay"})
    max_s: float = field(default=5.0, metadata={"gt": 0, "unit": "s", "doc": "longest retry delay"})
    factor: float = field(default=2.0, metadata={"min": 1.0, "unit": "-", "doc": "delay growth per failed attempt"})

    def validate(self) -> None:
        if self.max_s < self.initial_s:
            raise ValueError("max_s must be at least initial_s")


@dataclass(frozen=True)
class ServiceConfig:
    cycle: CycleConfig = field(default_factory=CycleConfig)
    diagnostics_period_s: float | None = field(
        default=None, metadata={"gt": 0, "unit": "s", "doc": "diagnostics frame period; null: the database's cycle time of the message (else 0.1 s)"}
    )
    health_interval_s: float = field(default=10.0, metadata={"gt": 0, "unit": "s", "doc": "period of the health log line"})
    reconnect: ReconnectConfig = field(default_factory=ReconnectConfig)
