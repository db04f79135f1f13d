"""Reader for TNO/Adams tire property files (``.tir``: PAC2002, MF-Tyre 5.x, read as PAC2002).

Layout: ``[SECTION]`` headers, ``KEY = value`` lines (numbers, or strings in
single quotes), comments from ``$`` or ``!`` to the end of the line, and in
table sections rows of numbers: after a ``{column names}`` line in any
section, and also without that line in :data:`TABLE_SECTIONS` (MF-Tyre 5.x
files write ``[SHAPE]`` rows without a header). Read for the force model:

* [UNITS] - must be SI (meter, newton, radian(s), second, kg) if present;
* [MODEL] - PROPERTY_FILE_FORMAT / FITTYP, TYRESIDE (kept as metadata).
  FITTYP 5 (MF-Tyre 5.0), 6 (MF-Tyre 5.1/5.2, PAC2002) and no FITTYP are
  read with the PAC2002 force equations: at zero camber and without turn
  slip their pure- and combined-slip force equations are PAC2002's
  (Pacejka, *Tire and Vehicle Dynamics*, 4.3.2). FITTYP 61/62 (MF 6.x) are
  read the same way with a warning (their pressure terms are ignored). Any
  other FITTYP, and the formats with other force equations
  (:data:`OTHER_FORMATS`: PAC89, PAC94, PAC-TIME, PAC MC, Fiala, ...) are a
  :class:`~monitor.errors.TireFileError` naming the key;
* [DIMENSION] - UNLOADED_RADIUS, WIDTH, ... (metadata);
* [VERTICAL] FNOMIN - nominal load Fz0 [N] (required);
* [SCALING_COEFFICIENTS] - LFZO (or LFZ0), LCX, LMUX, LEX, LKX, LHX, LVX,
  LCY, LMUY, LEY, LKY, LHY, LVY, LXAL, LYKA, LVYKA (missing ones are 1);
* [LONGITUDINAL_COEFFICIENTS] - PCX1, PDX1, PDX2, PEX1..PEX4, PKX1..PKX3,
  PHX1, PHX2, PVX1, PVX2 and combined RBX1, RBX2, RCX1, REX1, REX2, RHX1;
* [LATERAL_COEFFICIENTS] - PCY1, PDY1, PDY2, PEY1..PEY3, PKY1, PKY2, PHY1,
  PHY2, PVY1, PVY2 and combined RBY1..RBY3, RCY1, REY1, REY2, RHY1, RHY2,
  RVY1, RVY2, RVY4..RVY6 (missing ones are 0).

Required: FNOMIN, PCX1, PDX1, PKX1, PCY1, PDY1, PKY1, PKY2; PKY1 must be
negative (ISO / TYDEX sign: lateral force opposes the slip angle). The
lateral peak may have either sign: PAC2002 files write PDY1 > 0 (then
By = Ky / (Cy Dy) < 0), MF-Tyre 5.x files often PDY1 < 0 (Dy < 0, By > 0).
Dy sin(Cy atan(By a - Ey (By a - atan(By a)))) is the same for (Dy, By) and
(-Dy, -By), and the kappa-induced side force DVyk = muy Fz (RVY1 + RVY2 dfz)
... keeps its value when muy and RVY1, RVY2 change sign together; so a file
with PDY1 < 0 is read with PDY1, PDY2, RVY1, RVY2 negated (the PAC2002 sign,
exactly the same forces; ``TireProperties.model["LATERAL_SIGN"]`` notes it). The model
is evaluated at zero camber without turn slip and computes no moments, so
camber terms (PDX3, PDY3, PEY4, PHY3, PKY3, PVY3, PVY4, RVY3, ...), turn-slip,
pressure (MF 6.1) and all moment coefficients (sections
ALIGNING/OVERTURNING/ROLLING/TURNSLIP_COEFFICIENTS, moment scalings) are
ignored: :func:`read_tir` names every ignored coefficient in one
:class:`TireFileWarning` and in ``TireProperties.ignored``. A malformed line
raises :class:`~monitor.errors.TireFileError` naming the file and line.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from monitor.errors import TireFileError
from monitor.tires.magic_formula_kernel import PARAM_NAMES

SCALING = "SCALING_COEFFICIENTS"
LONGITUDINAL = "LONGITUDINAL_COEFFICIENTS"
LATERAL = "LATERAL_COEFFICIENTS"

#: the coefficients the force model reads, per section
USED: dict[str, frozenset[str]] = {
    SCALING: frozenset(n for n in PARAM_NAMES if n.startswith("L")),
    LONGITUDINAL: frozenset(n for n in PARAM_NAMES if n[0] in "PR" and n[2] == "X"),
    LATERAL: frozenset(n for n in PARAM_NAMES if n[0] in "PR" and n[2] == "Y"),
}
REQUIRED: dict[str, tuple[str, ...]] = {
    "VERTICAL": ("FNOMIN",),
    LONGITUDINAL: ("PCX1", "PDX1", "PKX1"),
    LATERAL: ("PCY1", "PDY1", "PKY1", "PKY2"),
}
#: sections whose values must all be numbers
NUMERIC_SECTIONS = frozenset({SCALING, LONGITUDINAL, LATERAL, "VERTICAL", "DIMENSION", "ALIGNING_COEFFICIENTS",
                              "OVERTURNING_COEFFICIENTS", "ROLLING_COEFFICIENTS", "TURNSLIP_COEFFICIENTS"})
#: coefficient sections the model does not use at all (moments, turn slip)
IGNORED_SECTIONS = ("ALIGNING_COEFFICIENTS", "OVERTURNING_COEFFICIENTS", "ROLLING_COEFFICIENTS", "TURNSLIP_COEFFICIENTS")
#: accepted spellings of SI units in [UNITS]
SI_UNITS = {
    "LENGTH": {"meter", "metre", "m"},
    "FORCE": {"newton", "n"},
    "ANGLE": {"radian", "radians", "rad"},
    "MASS": {"kg", "kilogram"},
    "TIME": {"second", "sec", "s"},
}
#: FITTYP / PROPERTY_FILE_FORMAT values of later Magic Formula versions, read as PAC2002
NEWER_FORMATS = {"61", "62", "MF_61", "MF_62", "MF61", "MF62"}
#: FITTYP values read with the PAC2002 force equations (5: MF-Tyre 5.0, 6: MF-Tyre 5.1/5.2 and PAC2002)
FITTYPS = {"5", "6", "61", "62"}
#: PROPERTY_FILE_FORMAT values whose force equations are not PAC2002's
OTHER_FORMATS = {"PAC89", "PAC94", "PAC_TIME", "PACTIME", "PAC-TIME", "PAC_MC", "PACMC", "PAC-MC", "MC_TYRE",
                 "MCTYRE", "FIALA", "UA", "UATIRE", "5.2.1", "FTIRE", "CDTIRE", "TMEASY", "TMSIMPLE"}
#: sections whose rows of numbers may come without a {column names} header line
TABLE_SECTIONS = frozenset({"SHAPE", "DEFLECTION_LOAD_CURVE", "LOADED_RADIUS_CURVE"})
#: coefficients that change sign with the lateral peak (module doc: PDY1 < 0)
LATERAL_SIGN_KEYS = ("PDY1", "PDY2", "RVY1", "RVY2")

_SECTION = re.compile(r"^\[([A-Za-z0-9_]+)\]$")
_ASSIGN = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*)$")
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eEdD][+-]?\d+)?$")


class TireFileWarning(UserWarning):
    """Something in a .tir file the model does not use (named in the message)."""


@dataclass(frozen=True)
class TireProperties:
    """What a .tir file holds for the force model. ``coefficients`` uses the
    kernel's names (:data:`~monitor.tires.magic_formula_kernel.PARAM_NAMES`:
    FNOMIN, L..., P..., R...; KY_MODE = 0, the PAC2002 cornering-stiffness
    law); ``ignored`` names the coefficients present but unused."""

    path: str
    coefficients: dict[str, float]
    ignored: tuple[str, ...]
    model: dict[str, str | float] = field(default_factory=dict)
    dimension: dict[str, float] = field(default_factory=dict)

    @property
    def nominal_load_n(self) -> float:
        """FNOMIN [N]."""
        return self.coefficients["FNOMIN"]

    @property
    def unloaded_radius_m(self) -> float | None:
        """[DIMENSION] UNLOADED_RADIUS [m], if given."""
        value = self.dimension.get("UNLOADED_RADIUS")
        return None if value is None else float(value)


def _strip_comment(line: str) -> str:
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch in "$!":
            return line[:i]
    return line


def _value(raw: str, where: str, numeric: bool) -> str | float:
    raw = raw.strip()
    if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
        if numeric:
            raise TireFileError(f"{where}: expected a number, got {raw}")
        return raw[1:-1]
    if _NUMBER.match(raw):
        return float(raw.replace("d", "e").replace("D", "e"))
    if numeric or not raw or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.\-]*", raw):
        raise TireFileError(f"{where}: expected a number or a quoted string, got {raw!r}")
    return raw


def parse_tir(path: str | Path) -> dict[str, dict[str, str | float]]:
    """All ``KEY = value`` pairs of a .tir file by section (upper-case names);
    table rows are checked but not returned. TireFileError on a malformed line
    (message: ``file:line: what was expected``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise TireFileError(f"{path}: cannot read tire property file ({exc.strerror or exc})") from None
    sections: dict[str, dict[str, str | float]] = {}
    section: str | None = None
    in_table = False
    for lineno, raw_line in enumerate(text.splitlines(), start=1):
        where = f"{path}:{lineno}"
        line = _strip_comment(raw_line).strip()
        if not line:
            continue
        m = _SECTION.match(line)
        if m:
            section = m.group(1).upper()
            if section in sections:
                raise TireFileError(f"{where}: section [{section}] appears twice")
            sections[section] = {}
            in_table = False
            continue
        if line.startswith("["):
            raise TireFileError(f"{where}: malformed section header {line!r}; expected [NAME]")
        if section is None:
            raise TireFileError(f"{where}: {line!r} before the first [SECTION]")
        if line.startswith("{") and line.endswith("}"):
            in_table = True
            continue
        m = _ASSIGN.match(line)
        if m:
            key = m.group(1).upper()
            if key in sections[section]:
                raise TireFileError(f"{where}: {key} given twice in [{section}]")
            sections[section][key] = _value(m.group(2), f"{where}: {key}", section in NUMERIC_SECTIONS)
            in_table = False
            continue
        if (in_table or (section in TABLE_SECTIONS and not sections[section])) and all(
                _NUMBER.match(tok) for tok in line.split()):
            continue
        raise TireFileError(
            f"{where}: malformed line {raw_line.strip()!r}; expected '[SECTION]', 'KEY = value' or a table row"
        )
    return sections


def _fittyp(value) -> str | None:
    """FITTYP as a plain integer string ("6" for 6, 6.0 or '6'), None if absent."""
    if value is None:
        return None
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value).strip()


def read_tir(path: str | Path) -> TireProperties:
    """The force-model content of a PAC2002 or MF-Tyre 5.x .tir file (module doc); warns
    once (TireFileWarning) naming every ignored coefficient."""
    path = Path(path)
    sections = parse_tir(path)
    units = sections.get("UNITS", {})
    for key, allowed in SI_UNITS.items():
        if key in units and str(units[key]).lower() not in allowed:
            raise TireFileError(f"{path}: [UNITS] {key} = {units[key]!r}; expected SI ({' or '.join(sorted(allowed))})")
    for sec, keys in REQUIRED.items():
        for key in keys:
            if key not in sections.get(sec, {}):
                raise TireFileError(f"{path}: missing {key} in [{sec}]")

    coefficients: dict[str, float] = {"KY_MODE": 0.0, "FNOMIN": float(sections["VERTICAL"]["FNOMIN"])}
    ignored: list[str] = []
    scaling = dict(sections.get(SCALING, {}))
    if "LFZ0" in scaling and "LFZO" not in scaling:
        scaling["LFZO"] = scaling.pop("LFZ0")
    for sec, values in ((SCALING, scaling), (LONGITUDINAL, sections[LONGITUDINAL]), (LATERAL, sections[LATERAL])):
        for key, value in values.items():
            if key in USED[sec]:
                coefficients[key] = float(value)
            else:
                ignored.append(key)
    for sec in IGNORED_SECTIONS:
        ignored.extend(sections.get(sec, {}))

    model = dict(sections.get("MODEL", {}))
    fittyp = _fittyp(model.get("FITTYP"))
    if fittyp is not None and fittyp not in FITTYPS:
        raise TireFileError(
            f"{path}: [MODEL] FITTYP = {model['FITTYP']}: not supported; this reader takes FITTYP 5 (MF-Tyre 5.0), "
            f"6 (MF-Tyre 5.1/5.2, PAC2002), 61 or 62 (MF 6.x, read as PAC2002)"
        )
    file_format = str(model.get("PROPERTY_FILE_FORMAT", "")).upper().replace(" ", "")
    if file_format in OTHER_FORMATS:
        raise TireFileError(
            f"{path}: [MODEL] PROPERTY_FILE_FORMAT = {model['PROPERTY_FILE_FORMAT']!r}: not supported (its force "
            f"equations are not PAC2002's); expected a PAC2002, MF-Tyre 5.x or MF 6.x file"
        )
    if not coefficients["FNOMIN"] > 0:
        raise TireFileError(f"{path}: [VERTICAL] FNOMIN must be > 0, got {coefficients['FNOMIN']}")
    for key in ("PCX1", "PCY1", "PDX1", "LFZO"):
        if key in coefficients and not coefficients[key] > 0:
            raise TireFileError(f"{path}: {key} must be > 0, got {coefficients[key]}")
    if not coefficients["PKY1"] < 0:
        raise TireFileError(
            f"{path}: PKY1 = {coefficients['PKY1']}; expected < 0 (ISO/TYDEX sign convention: lateral force opposes slip angle)"
        )
    if coefficients["PDY1"] == 0:
        raise TireFileError(f"{path}: PDY1 must be non-zero (the lateral peak friction)")
    if coefficients["PKY2"] == 0:
        raise TireFileError(f"{path}: PKY2 must be non-zero")
    if coefficients["PDY1"] < 0:  # MF-Tyre 5.x sign of the lateral peak (module doc): the same forces
        for key in LATERAL_SIGN_KEYS:
            if key in coefficients:
                coefficients[key] = -coefficients[key]
        model["LATERAL_SIGN"] = "PDY1 < 0 in the file: PDY1, PDY2, RVY1, RVY2 read negated (same forces)"

    notes = []
    fmt = {file_format, fittyp or ""}
    if fmt & NEWER_FORMATS:
        notes.append("file is a later Magic Formula version (MF 6.x), read with the PAC2002 equations")
    if ignored:
        notes.append(
            "ignored (zero camber, no turn slip, no moments): " + ", ".join(ignored)
        )
    if notes:
        warnings.warn(f"{path}: " + "; ".join(notes), TireFileWarning, stacklevel=2)
    dimension = {k: float(v) for k, v in sections.get("DIMENSION", {}).items()}
    return TireProperties(str(path), coefficients, tuple(ignored), model, dimension)
