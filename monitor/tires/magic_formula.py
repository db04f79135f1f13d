"""Magic Formula tire model (Pacejka 2002, pure and combined slip; seed 2.2.5).

The physics is :func:`monitor.tires.magic_formula_kernel.mf_forces`; this
module holds the parameter sets and how they are made:

* :meth:`MagicFormula.from_coefficients` - any PAC2002 coefficient mapping;
* :meth:`MagicFormula.from_tir` - a TNO/Adams ``.tir`` property file;
* :meth:`MagicFormula.from_shape` - B, C, D, E per direction (config);
* :meth:`MagicFormula.from_targets` - the project defaults: peak friction,
  friction at lock / at 90 deg and the stiffnesses at a nominal load; C is
  solved so the curve passes exactly through the sliding value.

Load dependence of the shape-based sets (``from_shape``/``from_targets``):
B, C, E are load independent and D = mu_peak mu Fz, so both stiffnesses
K = B C D are proportional to Fz and the normalized curve F/Fz(slip) does not
depend on the load (KY_MODE = 1 of the kernel). ``.tir`` sets follow the
file's PAC2002 load laws. Road friction mu scales D (LMUX, LMUY), not K.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from monitor.tires.base import KernelTireModel
from monitor.tires.magic_formula_kernel import (
    INDEX,
    N_PARAMS,
    PARAM_NAMES,
    default_params,
    mf_forces,
    mf_forces_gufunc,
)

#: combined-slip coefficient names settable through the config / from_shape
COMBINED_NAMES = ("RBX1", "RBX2", "RCX1", "REX1", "RHX1", "RBY1", "RBY2", "RBY3", "RCY1", "REY1", "RHY1")


def bracketed_root(f: Callable[[float], float], lo: float, hi: float) -> float:
    """The root of ``f`` in [lo, hi] (``f(lo)`` and ``f(hi)`` of opposite
    signs, or one of them zero) by bisection down to two adjacent floats; the
    one with the smaller ``|f|``. About 60 evaluations: for the few shape
    factors of a config, without loading a numerical library at start-up."""
    f_lo, f_hi = f(lo), f(hi)
    if f_lo == 0.0:
        return lo
    if f_hi == 0.0:
        return hi
    if (f_lo < 0.0) == (f_hi < 0.0) or not (math.isfinite(f_lo) and math.isfinite(f_hi)):
        raise ValueError(f"no sign change of the function between {lo!r} ({f_lo!r}) and {hi!r} ({f_hi!r})")
    while True:
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            return lo if abs(f_lo) <= abs(f_hi) else hi
        f_mid = f(mid)
        if f_mid == 0.0:
            return mid
        if (f_mid < 0.0) == (f_lo < 0.0):
            lo, f_lo = mid, f_mid
        else:
            hi, f_hi = mid, f_mid


def shape_factor_for_sliding(stiffness_per_load: float, peak_mu: float, sliding_mu: float, e: float, slip_end: float) -> float:
    """Shape factor C [-] such that the pure-slip curve with peak D = peak_mu Fz
    and stiffness K = stiffness_per_load Fz (so B = K / (C D)) and curvature E
    passes through sliding_mu Fz at slip ``slip_end`` (1 for kappa = -1,
    pi/2 rad for 90 deg): solves peak_mu sin(C atan(phi(B x))) = sliding_mu on
    the branch past the peak (C atan(phi) in (pi/2, pi))."""
    if not 0.0 < sliding_mu < peak_mu:
        raise ValueError(f"sliding friction {sliding_mu} must be in (0, peak {peak_mu})")

    def phase(c: float) -> float:
        bx = stiffness_per_load / (c * peak_mu) * slip_end
        return c * math.atan(bx - e * (bx - math.atan(bx)))

    def residual(c: float) -> float:
        return peak_mu * math.sin(phase(c)) - sliding_mu

    lo = 1.0 + 1e-9
    if phase(lo) >= math.pi / 2:
        # even C = 1 peaks before slip_end; start just past the peak
        lo = bracketed_root(lambda c: phase(c) - math.pi / 2, 1e-6, lo)
    hi = lo
    while phase(hi) < math.pi:
        hi += 0.05
        if hi > 10:
            raise ValueError("no shape factor reaches the sliding value (stiffness too low for the peak)")
    hi = bracketed_root(lambda c: phase(c) - math.pi, lo, hi)
    if phase(lo) >= math.pi / 2 and residual(lo) < 0:
        raise ValueError("sliding value above what the stiffness allows")
    return bracketed_root(residual, lo, hi * (1 - 1e-12))


@dataclass(frozen=True, eq=False)
class MagicFormula(KernelTireModel):
    """PAC2002 Magic Formula with combined slip (zero camber). ``params`` is
    the kernel vector in :data:`~monitor.tires.magic_formula_kernel.PARAM_NAMES`
    layout; ``ignored`` names the coefficients of the source (a ``.tir``) that
    the model does not use; ``source`` says where the set came from."""

    params: tuple[float, ...]
    source: str = "coefficients"
    ignored: tuple[str, ...] = ()
    name = "magic_formula"

    kernel = staticmethod(mf_forces)
    gufunc = staticmethod(mf_forces_gufunc)

    def __post_init__(self) -> None:
        if len(self.params) != N_PARAMS:
            raise ValueError(f"Magic Formula needs {N_PARAMS} parameters, got {len(self.params)}")
        p = self.coefficient
        for key in ("FNOMIN", "PCX1", "PCY1", "N_TIRES"):
            if not p(key) > 0:
                raise ValueError(f"Magic Formula {key} must be > 0, got {p(key)}")
        if p("KY_MODE") == 0 and not p("PKY2") != 0:
            raise ValueError("Magic Formula PKY2 must be non-zero")

    def kernel_params(self) -> np.ndarray:
        return np.array(self.params, dtype=np.float64)

    def coefficient(self, name: str) -> float:
        """One coefficient of the set by its PAC2002 name (e.g. ``"PDX1"``)."""
        return self.params[INDEX[name]]

    @property
    def n_tires(self) -> int:
        """Number of identical tires lumped into this model (axle: 2)."""
        return int(self.coefficient("N_TIRES"))

    @property
    def nominal_load_n(self) -> float:
        """Nominal load Fz0' = FNOMIN LFZO of ALL lumped tires [N]."""
        return self.coefficient("FNOMIN") * self.coefficient("LFZO") * self.coefficient("N_TIRES")

    def with_tires(self, n_tires: int) -> MagicFormula:
        """The same tire lumped n_tires times: forces n F_tire(Fz / n)."""
        p = list(self.params)
        p[INDEX["N_TIRES"]] = float(n_tires)
        return MagicFormula(tuple(p), source=self.source, ignored=self.ignored)

    def with_coefficients(self, **changes: float) -> MagicFormula:
        """A copy with some coefficients replaced (PAC2002 names)."""
        p = list(self.params)
        for key, value in changes.items():
            p[INDEX[key]] = float(value)
        return MagicFormula(tuple(p), source=self.source, ignored=self.ignored)

    # --- constructors -----------------------------------------------------
    @classmethod
    def from_coefficients(cls, coefficients: Mapping[str, float], *, source: str = "coefficients",
                          ignored: tuple[str, ...] = ()) -> MagicFormula:
        """From a mapping of PAC2002 names (any subset of PARAM_NAMES; scaling
        factors default to 1, all other coefficients to 0)."""
        unknown = sorted(set(coefficients) - set(PARAM_NAMES))
        if unknown:
            raise KeyError(f"unknown Magic Formula coefficients: {', '.join(unknown)}")
        p = default_params()
        for key, value in coefficients.items():
            p[INDEX[key]] = float(value)
        return cls(tuple(float(v) for v in p), source=source, ignored=ignored)

    @classmethod
    def from_shape(cls, *, b_x: float, c_x: float, d_x: float, e_x: float, b_y: float, c_y: float, d_y: float,
                   e_y: float, nominal_load_n: float, combined: Mapping[str, float] | None = None,
                   source: str = "shape") -> MagicFormula:
        """From B, C, D, E per direction at road mu = 1, with D given per unit
        load (peak friction coefficient d = D / Fz): Fx0 = d Fz mu
        sin(C atan(B' k - E (B' k - atan(B' k)))), B' = B / mu (stiffness kept);
        lateral force opposes alpha. Stiffnesses K = B C d Fz (proportional to
        load). ``combined``: RBX1.. coefficients (COMBINED_NAMES)."""
        coeffs = {
            "FNOMIN": nominal_load_n, "KY_MODE": 1.0,
            "PCX1": c_x, "PDX1": d_x, "PEX1": e_x, "PKX1": b_x * c_x * d_x,
            "PCY1": c_y, "PDY1": d_y, "PEY1": e_y, "PKY1": -b_y * c_y * d_y,
        }
        coeffs.update({k.upper(): v for k, v in (combined or {}).items()})
        return cls.from_coefficients(coeffs, source=source)

    @classmethod
    def from_targets(cls, *, slip_stiffness_n: float, cornering_stiffness_npr: float, nominal_load_n: float,
                     peak_mu_x: float, locked_mu_x: float, peak_mu_y: float, sliding_mu_y: float,
                     e_x: float = 0.0, e_y: float = 0.0, combined: Mapping[str, float] | None = None) -> MagicFormula:
        """From the design targets at road mu = 1:
        slip stiffness Cx [N] and cornering stiffness Cy [N/rad] at the nominal
        load [N], peak Dx/Fz, |Fx(s = -1)|/Fz, peak Dy/Fz, |Fy(90 deg)|/Fz,
        curvatures E. C_x, C_y are solved by :func:`shape_factor_for_sliding`
        so the curves pass exactly through the sliding values."""
        kx = slip_stiffness_n / nominal_load_n
        ky = cornering_stiffness_npr / nominal_load_n
        c_x = shape_factor_for_sliding(kx, peak_mu_x, locked_mu_x, e_x, 1.0)
        c_y = shape_factor_for_sliding(ky, peak_mu_y, sliding_mu_y, e_y, math.pi / 2)
        return cls.from_shape(
            b_x=kx / (c_x * peak_mu_x), c_x=c_x, d_x=peak_mu_x, e_x=e_x,
            b_y=ky / (c_y * peak_mu_y), c_y=c_y, d_y=peak_mu_y, e_y=e_y,
            nominal_load_n=nominal_load_n, combined=combined, source="targets",
        )

    @classmethod
    def from_tir(cls, path: str | Path, n_tires: int = 1) -> MagicFormula:
        """From a TNO/Adams PAC2002 ``.tir`` file (one tire; ``n_tires`` = 2
        gives an axle). Raises TireFileError for a malformed file; warns
        (TireFileWarning) naming the coefficients it ignores."""
        from monitor.tires.tir import read_tir

        tire = read_tir(path)
        coeffs = dict(tire.coefficients)
        coeffs["N_TIRES"] = float(n_tires)
        return cls.from_coefficients(coeffs, source=str(path), ignored=tire.ignored)
