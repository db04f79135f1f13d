"""Ground-truth recording of a simulated run: the plant's true state and
the excitation at every control period, kept as arrays and written as CSV
(header names each column with its unit)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from monitor.busio.outputs import Command
from monitor.sim import plant_kernel as K
from monitor.sim.excitation import ExcitationOutput

__all__ = ["TruthRecorder", "TRUTH_COLUMNS"]

_W = ("fl", "fr", "rl", "rr")

#: (column name with unit, source): source is a record column index, or a name computed here
TRUTH_COLUMNS: tuple[tuple[str, int | str], ...] = (
    ("t_s", K.R_T), ("x_m", K.R_X), ("y_m", K.R_Y), ("psi_rad", K.R_PSI),
    ("vx_mps", K.R_VX), ("vy_mps", K.R_VY), ("beta_rad", "beta"), ("yaw_rate_radps", K.R_R),
    ("yaw_rate_ref_radps", "r_ref"), ("ax_mps2", K.R_AX), ("ay_mps2", K.R_AY),
    ("steering_wheel_angle_rad", K.R_SW), ("delta_fl_rad", K.R_DELTA), ("delta_fr_rad", K.R_DELTA + 1),
    *((f"wheel_speed_{w}_radps", K.R_W + i) for i, w in enumerate(_W)),
    *((f"slip_ratio_{w}", K.R_S + i) for i, w in enumerate(_W)),
    *((f"slip_angle_{w}_rad", K.R_ALPHA + i) for i, w in enumerate(_W)),
    *((f"fz_{w}_n", K.R_FZ + i) for i, w in enumerate(_W)),
    *((f"fx_{w}_n", K.R_FX + i) for i, w in enumerate(_W)),
    *((f"fy_{w}_n", K.R_FY + i) for i, w in enumerate(_W)),
    *((f"brake_torque_{w}_nm", K.R_TB + i) for i, w in enumerate(_W)),
    ("engine_torque_nm", K.R_TE), ("front_axle_torque_nm", K.R_TP), ("engine_speed_radps", K.R_ENGINE_SPEED),
    ("gear", "gear"), ("excitation_request", "request"), ("excitation_active", "active"),
    ("excitation_torque_nm", "applied"), ("excitation_bias", "bias"), ("monitor_command", "verdict"),
)


class TruthRecorder:
    """Appends one row per control period; ``array()`` gives them all."""

    def __init__(self):
        self._rows: list[np.ndarray] = []
        self._array: np.ndarray | None = None

    def append(self, row: np.ndarray, r_ref: float, exc: ExcitationOutput, gear: int,
               verdict: Command | None) -> None:
        extra = {
            "beta": math.atan2(row[K.R_VY], row[K.R_VX]), "r_ref": r_ref, "gear": gear,
            "request": float(exc.request), "active": float(exc.active), "applied": exc.applied_torque,
            "bias": exc.bias, "verdict": -1.0 if verdict is None else float(verdict),
        }
        self._rows.append(np.array([row[src] if isinstance(src, int) else extra[src] for _, src in TRUTH_COLUMNS]))
        self._array = None

    def __len__(self) -> int:
        return len(self._rows)

    def array(self) -> np.ndarray:
        """(n, len(TRUTH_COLUMNS)) array of all rows."""
        if not self._rows:
            return np.empty((0, len(TRUTH_COLUMNS)))
        if self._array is None:
            self._array = np.vstack(self._rows)
        return self._array

    def column(self, name: str) -> np.ndarray:
        """One column by its name in :data:`TRUTH_COLUMNS` (e.g. ``"beta_rad"``)."""
        names = [n for n, _ in TRUTH_COLUMNS]
        return self.array()[:, names.index(name)]

    def write_csv(self, path: str | Path) -> None:
        """CSV with a header row; monitor_command is -1 before any command,
        else 0 INHIBIT, 1 ACTIVATE, 2 ABORT."""
        data = self.array()
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([n for n, _ in TRUTH_COLUMNS])
            for r in data:
                w.writerow([f"{x:.6g}" for x in r])
