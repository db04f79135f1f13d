"""The ``tires`` config section: which tire model the monitor and the
analysis use, and its parameters (design 02-models.md 2.2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monitor.config.schema import field

TireModelName = Literal["linear", "brush", "dugoff", "modified_dugoff", "magic_formula"]


@dataclass(frozen=True)
class ModifiedDugoffParams:
    """Friction decay with slip, seed Table 2.1 values at road mu = 1; scaled
    by the road mu at run time (seed 2.18-2.23)."""

    mu_x_max: float = field(default=1.215, metadata={"gt": 0, "unit": "-"})
    mu_x_min: float = field(default=0.8, metadata={"min": 0, "unit": "-"})
    mu_y_max: float = field(default=1.265, metadata={"gt": 0, "unit": "-"})
    mu_y_min: float = field(default=0.13, metadata={"min": 0, "unit": "-"})


@dataclass(frozen=True)
class TireConfig:
    """Tire model choice and parameters. Axle stiffnesses come from the
    ``vehicle`` section (cornering_stiffness_*, slip_stiffness_*)."""

    model: TireModelName = field(default="magic_formula", metadata={"doc": "model used by the monitor and analysis"})
    modified_dugoff: ModifiedDugoffParams = field(default_factory=ModifiedDugoffParams)
    tir_file_front: str | None = field(default=None, metadata={"doc": "TNO/Adams .tir file for the front axle (Magic Formula); relative to the config file"})
    tir_file_rear: str | None = field(default=None, metadata={"doc": "TNO/Adams .tir file for the rear axle (Magic Formula); relative to the config file"})
