"""The ``tires`` config section: which tire model the monitor and the
analysis use, and its parameters."""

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
class MagicFormulaShape:
    """Explicit Magic Formula B, C, D, E for one axle at road mu = 1 (D per
    unit load: d = D / Fz). The stiffnesses are then K = B C d Fz and need
    not equal the vehicle section's values."""

    b_x: float = field(metadata={"gt": 0, "unit": "-", "doc": "longitudinal stiffness factor B_x"})
    c_x: float = field(metadata={"gt": 0, "unit": "-", "doc": "longitudinal shape factor C_x"})
    d_x: float = field(metadata={"gt": 0, "unit": "-", "doc": "longitudinal peak D_x / Fz"})
    e_x: float = field(metadata={"max": 1, "unit": "-", "doc": "longitudinal curvature E_x"})
    b_y: float = field(metadata={"gt": 0, "unit": "1/rad", "doc": "lateral stiffness factor B_y"})
    c_y: float = field(metadata={"gt": 0, "unit": "-", "doc": "lateral shape factor C_y"})
    d_y: float = field(metadata={"gt": 0, "unit": "-", "doc": "lateral peak D_y / Fz"})
    e_y: float = field(metadata={"max": 1, "unit": "-", "doc": "lateral curvature E_y"})


@dataclass(frozen=True)
class MagicFormulaCombined:
    """Pacejka 2002 combined-slip weighting coefficients."""

    rbx1: float = field(default=25.0, metadata={"min": 0, "unit": "1/rad", "doc": "G_x_alpha stiffness"})
    rbx2: float = field(default=15.0, metadata={"unit": "-", "doc": "G_x_alpha stiffness decay with kappa"})
    rcx1: float = field(default=1.0, metadata={"min": 0, "unit": "-", "doc": "G_x_alpha shape"})
    rex1: float = field(default=0.0, metadata={"max": 1, "unit": "-", "doc": "G_x_alpha curvature"})
    rhx1: float = field(default=0.0, metadata={"unit": "rad", "doc": "G_x_alpha horizontal shift"})
    rby1: float = field(default=16.0, metadata={"min": 0, "unit": "-", "doc": "G_y_kappa stiffness"})
    rby2: float = field(default=6.0, metadata={"unit": "1/rad", "doc": "G_y_kappa stiffness decay with alpha"})
    rby3: float = field(default=0.0, metadata={"unit": "rad", "doc": "G_y_kappa alpha shift"})
    rcy1: float = field(default=1.0, metadata={"min": 0, "unit": "-", "doc": "G_y_kappa shape"})
    rey1: float = field(default=0.0, metadata={"max": 1, "unit": "-", "doc": "G_y_kappa curvature"})
    rhy1: float = field(default=0.0, metadata={"unit": "-", "doc": "G_y_kappa horizontal shift"})


@dataclass(frozen=True)
class MagicFormulaConfig:
    """Magic Formula parameters when no .tir file is given. By default each
    axle's curve is built from the targets below (at road mu = 1) and the
    vehicle section's stiffnesses at the static axle load: D = peak mu Fz, C
    solved so the curve passes through the sliding value, B = K / (C D).
    ``front``/``rear`` give explicit B, C, D, E instead. Stiffness scales in
    proportion to load (normalized curves load independent)."""

    peak_mu_x: float = field(default=1.08, metadata={"gt": 0, "unit": "-", "doc": "peak Dx / Fz"})
    locked_mu_x: float = field(default=0.71, metadata={"gt": 0, "unit": "-", "doc": "|Fx(s = -1)| / Fz, pure slip"})
    peak_mu_y: float = field(default=1.10, metadata={"gt": 0, "unit": "-", "doc": "peak Dy / Fz"})
    sliding_mu_y: float = field(default=0.11, metadata={"gt": 0, "unit": "-", "doc": "|Fy(alpha = 90 deg)| / Fz, pure slip"})
    e_x: float = field(default=0.0, metadata={"max": 1, "unit": "-", "doc": "longitudinal curvature E_x"})
    e_y: float = field(default=0.0, metadata={"max": 1, "unit": "-", "doc": "lateral curvature E_y"})
    combined: MagicFormulaCombined = field(default_factory=MagicFormulaCombined)
    front: MagicFormulaShape | None = field(default=None, metadata={"doc": "explicit B, C, D, E of the front axle"})
    rear: MagicFormulaShape | None = field(default=None, metadata={"doc": "explicit B, C, D, E of the rear axle"})

    def validate(self) -> None:
        if not self.locked_mu_x < self.peak_mu_x:
            raise ValueError("locked_mu_x must be below peak_mu_x")
        if not self.sliding_mu_y < self.peak_mu_y:
            raise ValueError("sliding_mu_y must be below peak_mu_y")


@dataclass(frozen=True)
class TireConfig:
    """Tire model choice and parameters. Axle stiffnesses come from the
    ``vehicle`` section (cornering_stiffness_*, slip_stiffness_*)."""

    model: TireModelName = field(default="magic_formula", metadata={"doc": "model used by the monitor and analysis"})
    modified_dugoff: ModifiedDugoffParams = field(default_factory=ModifiedDugoffParams)
    magic_formula: MagicFormulaConfig = field(default_factory=MagicFormulaConfig)
    tir_file_front: str | None = field(default=None, metadata={"doc": "TNO/Adams .tir file for the front axle (Magic Formula); relative to the config file"})
    tir_file_rear: str | None = field(default=None, metadata={"doc": "TNO/Adams .tir file for the rear axle (Magic Formula); relative to the config file"})
