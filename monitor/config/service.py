"""The ``service`` config section: which message completes a cycle and how
the daemon reconnects to a failed bus (or by timer)."""

from __future__ import annotations

from dataclasses import dataclass

from monitor.config.schema import field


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
    """What the daemon and the replay need beyond the ``bus`` section (cycle
    period ``bus.command_period_s``, diagnostics ``bus.diagnostics_period_s``)
    and the ``logging`` section (``health_period_s``)."""

    key_messages: tuple[str, ...] = field(
        default=(),
        metadata={"doc": "database message name(s) whose arrival completes a cycle; empty: the message carrying wheel_speed_rr"},
    )
    fallback_delay_periods: float = field(
        default=1.5, metadata={"min": 1.0, "max": 10.0, "unit": "periods", "doc": "silence after a cycle before the timer makes the cycles"}
    )
    max_lag_periods: float = field(
        default=3.0,
        metadata={"min": 1.0, "max": 100.0, "unit": "periods",
                  "doc": "a cycle decided later than this after it became due is answered fail-safe (never ACTIVATE): "
                         "a monitor that fell behind the bus judges the past; applied on buses that stamp frames "
                         "with the local clock (socketcan, virtual)"},
    )
    reconnect: ReconnectConfig = field(default_factory=ReconnectConfig)
