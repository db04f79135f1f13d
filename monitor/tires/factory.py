"""Tire models for the configured vehicle: per axle (bicycle models, the
monitor, the analysis) and per wheel (four-wheel simulation).

Stiffness and load (all config-built models): the slip and cornering
stiffness are proportional to the vertical load, C(Fz) = C0 Fz / Fz0, with C0
the vehicle section's axle stiffness (cornering_stiffness_*, slip_stiffness_*)
and Fz0 the static axle load (VehicleParams.static_axle_loads_n()). So an axle
model's zero-slip stiffness equals the configured one at the static load, the
normalized curves F/Fz do not depend on Fz, and a wheel carrying half the axle
load has half the axle stiffness (wheel models: stiffness C0 / 2 at Fz0 / 2).
Road friction mu scales the friction (peak) of every model, never the
stiffness.

A ``.tir`` file (Magic Formula only) describes one tire: its wheel model is
the file, its axle model two of them (N_TIRES = 2), with the file's own load
laws and stiffnesses (a warning says when those differ from the vehicle
section by more than 10 % at the static load).
"""

from __future__ import annotations

import warnings
from pathlib import Path

from monitor.tires.base import TireModel
from monitor.tires.config import MagicFormulaConfig, MagicFormulaShape, TireConfig
from monitor.tires.linear import LinearTire
from monitor.tires.magic_formula import MagicFormula
from monitor.vehicle.params import VehicleParams

#: every model name the factory builds (TireConfig.model values)
MODEL_NAMES: tuple[str, ...] = ("linear", "brush", "dugoff", "modified_dugoff", "magic_formula")


class StiffnessMismatchWarning(UserWarning):
    """A .tir tire's stiffness differs from the vehicle section's."""


def _combined(cfg: MagicFormulaConfig) -> dict[str, float]:
    c = cfg.combined
    return {
        name.upper(): getattr(c, name) for name in ("rbx1", "rbx2", "rcx1", "rex1", "rhx1", "rby1", "rby2", "rby3", "rcy1", "rey1", "rhy1")
    }


def _magic_formula(cfg: MagicFormulaConfig, shape: MagicFormulaShape | None, cx: float, cy: float, fz0: float) -> MagicFormula:
    if shape is not None:
        return MagicFormula.from_shape(
            b_x=shape.b_x, c_x=shape.c_x, d_x=shape.d_x, e_x=shape.e_x,
            b_y=shape.b_y, c_y=shape.c_y, d_y=shape.d_y, e_y=shape.e_y,
            nominal_load_n=fz0, combined=_combined(cfg), source="config shape",
        )
    return MagicFormula.from_targets(
        slip_stiffness_n=cx, cornering_stiffness_npr=cy, nominal_load_n=fz0,
        peak_mu_x=cfg.peak_mu_x, locked_mu_x=cfg.locked_mu_x, peak_mu_y=cfg.peak_mu_y, sliding_mu_y=cfg.sliding_mu_y,
        e_x=cfg.e_x, e_y=cfg.e_y, combined=_combined(cfg),
    )


def _resolve(path: str, config_dir: str | Path | None) -> Path:
    p = Path(path)
    if not p.is_absolute() and config_dir is not None:
        p = Path(config_dir) / p
    return p


def _build(name: str, tire_cfg: TireConfig, shape: MagicFormulaShape | None, cx: float, cy: float, fz0: float) -> TireModel:
    """One model with stiffnesses cx [N], cy [N/rad] at load fz0 [N]."""
    if name == "linear":
        return LinearTire.from_stiffness(cx, cy, fz0)
    if name == "magic_formula":
        return _magic_formula(tire_cfg.magic_formula, shape, cx, cy, fz0)
    if name == "brush":
        from monitor.tires.brush import BrushTire

        return BrushTire.from_stiffness(cx, cy, fz0)
    if name == "dugoff":
        from monitor.tires.dugoff import DugoffTire

        return DugoffTire.from_stiffness(cx, cy, fz0)
    if name == "modified_dugoff":
        from monitor.tires.dugoff import ModifiedDugoffTire

        md = tire_cfg.modified_dugoff
        return ModifiedDugoffTire.from_stiffness(cx, cy, fz0, md.mu_x_max, md.mu_x_min, md.mu_y_max, md.mu_y_min)
    raise ValueError(f"unknown tire model {name!r}; expected one of {', '.join(MODEL_NAMES)}")


def _tir_models(tire_cfg: TireConfig, vehicle: VehicleParams, n_tires: int, config_dir) -> tuple[TireModel, TireModel] | None:
    files = (tire_cfg.tir_file_front, tire_cfg.tir_file_rear)
    if all(f is None for f in files):
        return None
    loads = vehicle.static_axle_loads_n()
    stiff = ((vehicle.slip_stiffness_front_n, vehicle.cornering_stiffness_front_npr),
             (vehicle.slip_stiffness_rear_n, vehicle.cornering_stiffness_rear_npr))
    out = []
    for axle, (path, fz0, (cx, cy)) in enumerate(zip(files, loads, stiff)):
        label = ("front", "rear")[axle]
        share = n_tires / 2
        fz, want_x, want_y = fz0 * share, cx * share, cy * share
        if path is None:
            out.append(_build("magic_formula", tire_cfg, getattr(tire_cfg.magic_formula, label), want_x, want_y, fz))
            continue
        model = MagicFormula.from_tir(_resolve(path, config_dir), n_tires=n_tires)
        got_x = float(model.slip_stiffness(fz))
        got_y = float(model.cornering_stiffness(fz))
        if abs(got_x / want_x - 1) > 0.1 or abs(got_y / want_y - 1) > 0.1:
            warnings.warn(
                f"{path}: {label} stiffness at the static load {fz:.0f} N is Cx {got_x:.0f} N, Cy {got_y:.0f} N/rad; "
                f"the vehicle section says {want_x:.0f} N, {want_y:.0f} N/rad",
                StiffnessMismatchWarning,
                stacklevel=3,
            )
        out.append(model)
    return out[0], out[1]


def _vehicle_models(name: str, tire_cfg: TireConfig, vehicle: VehicleParams, n_tires: int,
                    config_dir) -> tuple[TireModel, TireModel]:
    """(front, rear) models of ``n_tires`` wheels of an axle (2: the axle, 1:
    one wheel): stiffness and load n_tires / 2 of the axle's (module doc)."""
    if name == "magic_formula":
        from_tir = _tir_models(tire_cfg, vehicle, n_tires, config_dir)
        if from_tir is not None:
            return from_tir
    share = n_tires / 2
    fzf, fzr = vehicle.static_axle_loads_n()
    mf = tire_cfg.magic_formula
    front = _build(name, tire_cfg, mf.front, vehicle.slip_stiffness_front_n * share,
                   vehicle.cornering_stiffness_front_npr * share, fzf * share)
    rear = _build(name, tire_cfg, mf.rear, vehicle.slip_stiffness_rear_n * share,
                  vehicle.cornering_stiffness_rear_npr * share, fzr * share)
    return front, rear


def axle_tire_models(tire_cfg: TireConfig, vehicle: VehicleParams, *, model: str | None = None,
                     config_dir: str | Path | None = None) -> tuple[TireModel, TireModel]:
    """(front, rear) axle models of ``model`` (default tire_cfg.model): forces
    for the axle load; zero-slip stiffnesses equal the vehicle section's at the
    static axle loads (module doc). ``.tir`` paths resolve against config_dir."""
    return _vehicle_models(model or tire_cfg.model, tire_cfg, vehicle, 2, config_dir)


def wheel_tire_models(tire_cfg: TireConfig, vehicle: VehicleParams, *, model: str | None = None,
                      config_dir: str | Path | None = None) -> tuple[TireModel, TireModel]:
    """(front wheel, rear wheel) models for a four-wheel simulation: stiffness
    half the axle's at half the static axle load (module doc); with a ``.tir``
    file the file's tire itself."""
    return _vehicle_models(model or tire_cfg.model, tire_cfg, vehicle, 1, config_dir)
