"""The root config object :class:`StabmonConfig`:
one frozen section per concern, each defined in its domain module.

=============  ==============================================
section        class
=============  ==============================================
bus            monitor.busio.config.BusConfig
database       monitor.busio.config.DatabaseConfig
mapping        monitor.busio.config.MappingConfig
vehicle        monitor.vehicle.params.VehicleParams
driveline      monitor.vehicle.params.DrivelineParams
brakes         monitor.vehicle.params.BrakeParams
tires          monitor.tires.config.TireConfig
estimators     monitor.estimation.config.EstimatorConfig
monitors       monitor.monitors.config.MonitorsConfig
activation     monitor.activation.config.ActivationConfig
table          monitor.regions.config.TableConfig
logging        LoggingConfig (below)
service        monitor.config.service.ServiceConfig
security       monitor.busio.config.SecurityConfig
=============  ==============================================

``load_config`` (monitor.config.loader) builds it from YAML; ``StabmonConfig()``
is the built-in default (paths then relative to the working directory).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monitor.activation.config import ActivationConfig
from monitor.busio.config import BusConfig, DatabaseConfig, MappingConfig, SecurityConfig
from monitor.config.schema import field
from monitor.config.service import ServiceConfig
from monitor.estimation.config import EstimatorConfig
from monitor.monitors.config import MonitorsConfig
from monitor.regions.config import TableConfig
from monitor.tires.config import TireConfig
from monitor.vehicle.params import BrakeParams, DrivelineParams, VehicleParams


@dataclass(frozen=True)
class LoggingConfig:
    """Daemon logging: one line per state change plus a
    periodic health line; JSON lines on request."""

    level: Literal["debug", "info", "warning", "error"] = field(default="info")
    json: bool = field(default=False, metadata={"doc": "structured JSON lines instead of text"})
    health_period_s: float = field(default=10.0, metadata={"gt": 0, "unit": "s", "doc": "periodic health line"})
    file: str | None = field(default=None, metadata={"doc": "log file; null = stderr; relative to the config file"})


@dataclass(frozen=True)
class StabmonConfig:
    """Everything the daemon, replay and tools need, validated and immutable.
    ``source`` is the file it was loaded from (None for built-in defaults)."""

    bus: BusConfig = field(default_factory=BusConfig)
    database: DatabaseConfig = field(default_factory=DatabaseConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    driveline: DrivelineParams = field(default_factory=DrivelineParams)
    brakes: BrakeParams = field(default_factory=BrakeParams)
    tires: TireConfig = field(default_factory=TireConfig)
    estimators: EstimatorConfig = field(default_factory=EstimatorConfig)
    monitors: MonitorsConfig = field(default_factory=MonitorsConfig)
    activation: ActivationConfig = field(default_factory=ActivationConfig)
    table: TableConfig = field(default_factory=TableConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)
    security: SecurityConfig = field(default_factory=SecurityConfig)
    source: str | None = field(default=None, init=False, compare=False, metadata={"doc": "config file this was loaded from"})
