"""The simulator's two-track (four-wheel) vehicle plant.

A planar body (vx, vy, r, X, Y, psi) on four wheels with their own spin
dynamics, Magic Formula combined slip per wheel, quasi-static lateral and
longitudinal load transfer (roll-stiffness split), an open front
differential with the engine inertia behind it, first-order actuator lags
for engine and brake torques, rolling resistance and aerodynamic drag. The
physics and the integration scheme are in :mod:`monitor.sim.plant_kernel`;
this class owns the state, packs the parameters and exposes named views.

Wheel order: fl, fr, rl, rr. Units SI (ISO 8855 axes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monitor.sim import plant_kernel as K
from monitor.sim.plant_params import G, PlantParams
from monitor.tires.magic_formula import MagicFormula

__all__ = ["PlantInputs", "TwoTrackPlant", "PlantRecord", "WHEELS"]

WHEELS = ("fl", "fr", "rl", "rr")


@dataclass(frozen=True)
class PlantInputs:
    """Actuator commands, held over one :meth:`TwoTrackPlant.advance` call.

    - ``steering_wheel_angle`` [rad, + left] reached at the end of the block
      (linear from the previous block's value);
    - ``engine_torque`` [Nm] command (the plant lags it by the drive lag);
    - ``total_ratio`` [-] i_gear i_final of the engaged gear (0 = neutral);
    - ``brake_torque`` [Nm] per wheel commands, >= 0 (lagged by the brake lag);
    - ``mu`` [-] road friction under each wheel.
    """

    steering_wheel_angle: float
    engine_torque: float
    total_ratio: float
    brake_torque: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    mu: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


class PlantRecord:
    """Rows recorded by the kernel, one per internal step (columns
    ``plant_kernel.R_*``), with named accessors. ``data`` is (n, N_RECORD)."""

    __slots__ = ("data",)

    def __init__(self, data: np.ndarray):
        self.data = data

    def __len__(self) -> int:
        return self.data.shape[0]

    t = property(lambda self: self.data[:, K.R_T], doc="time [s]")
    x = property(lambda self: self.data[:, K.R_X], doc="position X [m]")
    y = property(lambda self: self.data[:, K.R_Y], doc="position Y [m]")
    psi = property(lambda self: self.data[:, K.R_PSI], doc="yaw angle [rad]")
    vx = property(lambda self: self.data[:, K.R_VX], doc="longitudinal velocity [m/s]")
    vy = property(lambda self: self.data[:, K.R_VY], doc="lateral velocity [m/s]")
    yaw_rate = property(lambda self: self.data[:, K.R_R], doc="yaw rate [rad/s]")
    wheel_speed = property(lambda self: self.data[:, K.R_W:K.R_W + 4], doc="wheel spin rates [rad/s]")
    steering_wheel_angle = property(lambda self: self.data[:, K.R_SW], doc="steering-wheel angle [rad]")
    road_wheel_angle = property(lambda self: self.data[:, K.R_DELTA:K.R_DELTA + 4], doc="road-wheel angles [rad]")
    fz = property(lambda self: self.data[:, K.R_FZ:K.R_FZ + 4], doc="wheel loads [N]")
    fx = property(lambda self: self.data[:, K.R_FX:K.R_FX + 4], doc="wheel-frame longitudinal forces [N]")
    fy = property(lambda self: self.data[:, K.R_FY:K.R_FY + 4], doc="wheel-frame lateral forces [N]")
    slip_ratio = property(lambda self: self.data[:, K.R_S:K.R_S + 4], doc="slip ratios [-]")
    slip_angle = property(lambda self: self.data[:, K.R_ALPHA:K.R_ALPHA + 4], doc="slip angles [rad]")
    ax = property(lambda self: self.data[:, K.R_AX], doc="body longitudinal acceleration [m/s^2]")
    ay = property(lambda self: self.data[:, K.R_AY], doc="body lateral acceleration [m/s^2]")
    engine_torque = property(lambda self: self.data[:, K.R_TE], doc="engine torque [Nm]")
    front_axle_torque = property(lambda self: self.data[:, K.R_TP], doc="front-axle propulsion torque [Nm]")
    brake_torque = property(lambda self: self.data[:, K.R_TB:K.R_TB + 4], doc="brake torques [Nm]")
    yaw_acceleration = property(lambda self: self.data[:, K.R_RDOT], doc="yaw acceleration [rad/s^2]")
    engine_speed = property(lambda self: self.data[:, K.R_ENGINE_SPEED], doc="engine speed [rad/s]")

    @property
    def beta(self) -> np.ndarray:
        """Side-slip angle atan2(vy, vx) [rad]."""
        return np.arctan2(self.vy, self.vx)


class TwoTrackPlant:
    """Four-wheel vehicle plant stepped in blocks of internal steps.

    ``tires`` are the (front wheel, rear wheel) Magic Formula models (one
    tire each, N_TIRES 1), e.g. from
    :func:`monitor.sim.plant_tires.plant_tire_models`; the integrator calls
    their compiled kernel per wheel.
    """

    def __init__(self, params: PlantParams, tires: tuple[MagicFormula, MagicFormula]):
        front, rear = tires
        if not (isinstance(front, MagicFormula) and isinstance(rear, MagicFormula)):
            raise TypeError("the plant's tires must be per-wheel MagicFormula models")
        self.params = params
        self.tires = (front, rear)
        self._coef = np.ascontiguousarray(
            np.stack([front.kernel_params(), front.kernel_params(), rear.kernel_params(), rear.kernel_params()]),
            dtype=np.float64)
        self._par = self._pack(params)
        self.state = np.zeros(K.N_STATE)
        self._sw_prev = 0.0
        self._t0 = 0.0
        self._steps = 0

    # ------------------------------------------------------------------ setup
    @staticmethod
    def _pack(p: PlantParams) -> np.ndarray:
        v, d = p.vehicle, p.driveline
        par = np.zeros(K.N_PARAM)
        par[K.P_M] = v.mass_kg
        par[K.P_IZ] = v.yaw_inertia_kgm2
        par[K.P_LF] = v.lf_m
        par[K.P_LR] = v.lr_m
        par[K.P_H] = v.cog_height_m
        par[K.P_TF] = v.track_front_m
        par[K.P_TR] = v.track_rear_m
        par[K.P_RE] = v.wheel_radius_m
        par[K.P_JW] = v.wheel_inertia_kgm2
        par[K.P_SR] = v.steering_ratio
        par[K.P_JE] = d.engine_inertia_kgm2
        par[K.P_ETA] = d.efficiency
        par[K.P_TAU_D] = p.powertrain.drive_lag_s
        par[K.P_TAU_B] = p.powertrain.brake_lag_s
        par[K.P_TAU_LT] = p.load_transfer_lag_s
        par[K.P_PHI_F] = p.roll_stiffness_front_fraction
        par[K.P_CDA] = v.drag_coefficient_area_m2
        par[K.P_RHO] = v.air_density_kgpm3
        par[K.P_FRR] = v.rolling_resistance
        par[K.P_ACK] = p.ackermann_fraction
        par[K.P_VSTAND] = p.standstill_speed_mps
        par[K.P_G] = G
        return par

    def reset(self, vx: float, vy: float = 0.0, yaw_rate: float = 0.0, steering_wheel_angle: float = 0.0,
              ax: float = 0.0, ay: float | None = None, engine_torque: float = 0.0,
              brake_torque: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0), t: float = 0.0) -> None:
        """Start at the origin heading +x with body velocities vx, vy [m/s],
        yaw rate [rad/s], wheels free rolling (w = v_long / Re at each
        wheel centre), load transfer settled at (ax, ay) [m/s^2] (ay defaults
        to vx r) and actuators settled at the given torques [Nm]."""
        p = self.params
        s = np.zeros(K.N_STATE)
        s[K.S_VX], s[K.S_VY], s[K.S_R] = vx, vy, yaw_rate
        s[K.S_AXF] = ax
        s[K.S_AYF] = vx * yaw_rate if ay is None else ay
        s[K.S_TE] = engine_torque
        s[K.S_TB:K.S_TB + 4] = brake_torque
        s[K.S_T] = t
        d = self.road_wheel_angles(steering_wheel_angle)
        for i, (xi, yi) in enumerate(self.wheel_positions()):
            vxi, vyi = vx - yaw_rate * yi, vy + yaw_rate * xi
            s[K.S_W + i] = (vxi * math.cos(d[i]) + vyi * math.sin(d[i])) / p.vehicle.wheel_radius_m
        self.state = s
        self._sw_prev = steering_wheel_angle
        self._t0 = t
        self._steps = 0

    def wheel_positions(self) -> tuple[tuple[float, float], ...]:
        """(x_i, y_i) [m] of fl, fr, rl, rr in body axes."""
        v = self.params.vehicle
        return ((v.lf_m, v.track_front_m / 2), (v.lf_m, -v.track_front_m / 2),
                (-v.lr_m, v.track_rear_m / 2), (-v.lr_m, -v.track_rear_m / 2))

    def road_wheel_angles(self, steering_wheel_angle: float) -> tuple[float, float, float, float]:
        """Road-wheel angles [rad] for a steering-wheel angle [rad] (the
        kernel's parallel/Ackermann mix)."""
        v = self.params.vehicle
        out = np.zeros(4)
        K.road_wheel_angles(steering_wheel_angle, v.steering_ratio, v.wheelbase_m, v.track_front_m,
                            self.params.ackermann_fraction, out)
        fl, fr, rl, rr = out.tolist()
        return fl, fr, rl, rr

    # ------------------------------------------------------------- stepping
    def advance(self, inputs: PlantInputs, duration_s: float) -> PlantRecord:
        """Integrate ``duration_s`` [s] (a whole number of internal steps)
        with ``inputs`` held (the steering-wheel angle moves linearly from the
        previous block's value); returns one record row per internal step."""
        dt = self.params.step_s
        n = int(round(duration_s / dt))
        if n < 1 or abs(n * dt - duration_s) > 1e-9:
            raise ValueError(f"duration {duration_s} s is not a whole number of {dt} s steps")
        inp = np.empty(K.N_INPUT)
        inp[K.I_SW0] = self._sw_prev
        inp[K.I_SW1] = inputs.steering_wheel_angle
        inp[K.I_TE_CMD] = inputs.engine_torque
        inp[K.I_RATIO] = inputs.total_ratio
        inp[K.I_TB_CMD:K.I_TB_CMD + 4] = inputs.brake_torque
        inp[K.I_MU:K.I_MU + 4] = inputs.mu
        rec = np.empty((n, K.N_RECORD))
        K.advance(self.state, n, dt, inp, self._par, self._coef, rec)
        self._steps += n
        self.state[K.S_T] = self._t0 + self._steps * dt  # no drift from summing dt
        self._sw_prev = inputs.steering_wheel_angle
        return PlantRecord(rec)

    # ---------------------------------------------------------------- views
    @property
    def time(self) -> float:
        return float(self.state[K.S_T])

    @property
    def vx(self) -> float:
        return float(self.state[K.S_VX])

    @property
    def vy(self) -> float:
        return float(self.state[K.S_VY])

    @property
    def yaw_rate(self) -> float:
        return float(self.state[K.S_R])

    @property
    def beta(self) -> float:
        """Side-slip angle [rad]."""
        return math.atan2(self.state[K.S_VY], self.state[K.S_VX])

    @property
    def pose(self) -> tuple[float, float, float]:
        """(X [m], Y [m], psi [rad])."""
        return float(self.state[K.S_X]), float(self.state[K.S_Y]), float(self.state[K.S_PSI])

    @property
    def wheel_speeds(self) -> np.ndarray:
        """Wheel spin rates fl, fr, rl, rr [rad/s] (copy)."""
        return self.state[K.S_W:K.S_W + 4].copy()
