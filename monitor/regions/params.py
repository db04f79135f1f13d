"""The model parameters a region table depends on, and their hash.

The document holds the ``vehicle``, ``driveline`` and ``tires`` config
sections as plain values: everything the region model depends on
(monitor.regions.portrait: the 5-DoF model with the axle tire models and the
front-axle inertia of the wheels plus the engine reflected through the gear
for the speed). Tire property files (.tir) enter by the SHA-256 of their
content, not by their path, so moving a file keeps the hash and editing it
changes it. The hash is SHA-256 over the canonical JSON (sorted keys, no
whitespace, floats by ``repr``) of the document.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from monitor.config.schema import to_dict
from monitor.errors import ConfigError


def model_params_document(vehicle, driveline, tires, base_dir: str | os.PathLike | None = None) -> dict:
    """Plain (JSON-ready) description of the model a table is built for.

    vehicle: VehicleParams, driveline: DrivelineParams, tires: TireConfig;
    base_dir resolves relative .tir paths (the config file's directory)."""
    tire_doc = to_dict(tires)
    tir_hashes = {}
    for axle in ("front", "rear"):
        key = f"tir_file_{axle}"
        name = tire_doc.pop(key, None)
        if name:
            p = Path(name)
            if not p.is_absolute() and base_dir is not None:
                p = Path(base_dir) / p
            try:
                tir_hashes[axle] = hashlib.sha256(p.read_bytes()).hexdigest()
            except OSError as exc:
                raise ConfigError(f"tires.{key}: cannot read tire property file {p}: {exc.strerror}") from None
    tire_doc["tir_sha256"] = tir_hashes
    return {"vehicle": to_dict(vehicle), "driveline": to_dict(driveline), "tires": tire_doc}


def hash_params_document(doc: dict) -> str:
    """SHA-256 hex digest of the canonical JSON of a parameter document."""
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def model_params_hash(vehicle, driveline, tires, base_dir: str | os.PathLike | None = None) -> str:
    """Hash of :func:`model_params_document` (compare with a table's ``params_hash``)."""
    return hash_params_document(model_params_document(vehicle, driveline, tires, base_dir))
