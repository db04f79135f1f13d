"""The plant's own tire set: per-wheel Magic Formula models (PAC2002
combined slip, monitor.tires) that deliberately differ from the monitor's.

By default the plant starts from the project's per-wheel Magic Formula
(:func:`monitor.tires.factory.wheel_tire_models` for the vehicle section)
and changes it: peak friction scaled by ``peak_friction_scale`` (LMUX,
LMUY), slip and cornering stiffness by ``slip_stiffness_scale`` (LKX) and
``cornering_stiffness_scale`` (LKY), and a load-degressive peak friction
(PDX2 = PDY2 = :data:`LOAD_SENSITIVITY`, per unit of relative load change
dfz = (Fz - Fz0) / Fz0), which the monitor's load-proportional model lacks:
lateral load transfer then costs axle grip, as on a real car. A ``.tir``
file replaces all of this with the file's tire on all four wheels.
"""

from __future__ import annotations

from pathlib import Path

from monitor.sim.plant_params import PlantParams
from monitor.tires.config import TireConfig
from monitor.tires.factory import wheel_tire_models
from monitor.tires.magic_formula import MagicFormula

__all__ = ["LOAD_SENSITIVITY", "plant_tire_models"]

#: dD/D per unit relative load change (PDX2 = PDY2 relative to PDX1 = PDY1)
LOAD_SENSITIVITY = -0.08


def plant_tire_models(params: PlantParams, tire_config: TireConfig | None = None,
                      config_dir: str | Path | None = None) -> tuple[MagicFormula, MagicFormula]:
    """(front wheel, rear wheel) Magic Formula models of the plant (one tire
    each, N_TIRES = 1)."""
    scaling = params.tires
    if scaling.tir_file is not None:
        path = Path(scaling.tir_file)
        if not path.is_absolute() and config_dir is not None:
            path = Path(config_dir) / path
        tire = MagicFormula.from_tir(path, n_tires=1)
        return tire, tire
    cfg = tire_config if tire_config is not None else TireConfig()
    front, rear = wheel_tire_models(cfg, params.vehicle, model="magic_formula", config_dir=config_dir)
    out = []
    for wheel_tire in (front, rear):
        if not isinstance(wheel_tire, MagicFormula):
            raise TypeError(f"plant tires must be Magic Formula models, got {type(wheel_tire).__name__}")
        out.append(wheel_tire.with_coefficients(
            LMUX=wheel_tire.coefficient("LMUX") * scaling.peak_friction_scale,
            LMUY=wheel_tire.coefficient("LMUY") * scaling.peak_friction_scale,
            LKX=wheel_tire.coefficient("LKX") * scaling.slip_stiffness_scale,
            LKY=wheel_tire.coefficient("LKY") * scaling.cornering_stiffness_scale,
            PDX2=LOAD_SENSITIVITY * wheel_tire.coefficient("PDX1"),
            PDY2=LOAD_SENSITIVITY * wheel_tire.coefficient("PDY1"),
        ))
    return out[0], out[1]
