"""Side-slip observer (04-monitor.md 4.1 and its practical note).

A two-state extended Kalman filter over x = (vy [m/s], b_ay [m/s^2], the
lateral accelerometer bias) that blends the two designs the note names:

    predict (kinematics)   vy' = (ay_meas - b_ay) - vx r
    correct (tire model)   ay_meas = ay_model(vy) + b_ay + noise,
        ay_model = (Fyf cos(delta) + Fxf sin(delta) + Fyr) / m,
        Fy_axle = tire.forces(s_axle, alpha_axle(vy), Fz_axle, mu)[1],
        alpha_f = atan((vy + lf r) / vx) - delta, alpha_r = atan((vy - lr r) / vx)
        (02-models.md 2.1), s_axle the slip that gives the estimated Fx.

The measurement Jacobian is H = (d ay_model / d vy, 1). In the linear tire
range H is large and mu-independent: the model pins vy and the bias becomes
observable. As the tires saturate, H shrinks by itself and, because the
model then depends on the uncertain mu, the measurement noise is inflated by
a linearity weight w (1 while the largest axle utilization is below
``utilization_linear``, falling to ``min_weight`` at
``utilization_saturated``): the estimate becomes kinematic integration,
anchored at the model-based value from before the saturation. The bias is
learnt only while w = 1 (normal driving). mu for the model is never below the
friction the axles demonstrably use (1.05 x the largest utilization times
mu), so a conservative default mu does not make the model contradict the
measured forces.

Below ``min_speed_mps`` the side-slip is not defined by the tires; the
observer holds vy = 0 there.
"""

from __future__ import annotations

import math

from monitor.estimation.tire_eval import ScalarTire
from monitor.tires.base import TireModel
from monitor.vehicle.params import VehicleParams

_NAN = math.nan


class SideslipObserver:
    """Model-based / kinematic side-slip estimate beta [rad] (module doc)."""

    __slots__ = (
        "m", "lf", "lr", "front", "rear", "sigma_vy", "sigma_bias_rw", "sigma_ay",
        "utilization_linear", "utilization_saturated", "min_weight", "min_speed_mps", "dv",
        "vy_mps", "ay_bias_mps2", "p11", "p12", "p22", "beta_rad", "beta_dot_radps",
        "weight", "ay_model_mps2", "ay_slope_1ps", "mu_model", "slip_front", "slip_rear",
        "alpha_front_rad", "alpha_rear_rad", "valid", "_init",
    )

    def __init__(
        self,
        vehicle: VehicleParams,
        front_tire: TireModel,
        rear_tire: TireModel,
        sigma_vy: float = 0.2,
        sigma_bias_rw: float = 0.003,
        sigma_ay: float = 0.3,
        utilization_linear: float = 0.5,
        utilization_saturated: float = 0.85,
        min_weight: float = 0.03,
        min_speed_mps: float = 3.0,
    ):
        if not utilization_saturated > utilization_linear:
            raise ValueError("utilization_saturated must exceed utilization_linear")
        self.m = vehicle.mass_kg
        self.lf, self.lr = vehicle.lf_m, vehicle.lr_m
        self.front = ScalarTire(front_tire)
        self.rear = ScalarTire(rear_tire)
        self.sigma_vy = sigma_vy  #: vy process noise [m/s per sqrt(s)]
        self.sigma_bias_rw = sigma_bias_rw  #: ay bias random walk [m/s^2 per sqrt(s)]
        self.sigma_ay = sigma_ay  #: ay noise + model error in the linear range [m/s^2]
        self.utilization_linear = utilization_linear
        self.utilization_saturated = utilization_saturated
        self.min_weight = min_weight
        self.min_speed_mps = min_speed_mps
        self.dv = 0.01  #: vy step of the numeric Jacobian [m/s]
        self.vy_mps = 0.0
        self.ay_bias_mps2 = 0.0
        self.p11, self.p12, self.p22 = 1.0, 0.0, 0.2**2
        self.beta_rad = _NAN
        self.beta_dot_radps = _NAN
        self.weight = _NAN
        self.ay_model_mps2 = _NAN
        self.ay_slope_1ps = _NAN
        self.mu_model = _NAN
        self.slip_front = self.slip_rear = 0.0
        self.alpha_front_rad = self.alpha_rear_rad = _NAN
        self.valid = False
        self._init = False

    def reset(self) -> None:
        self._init = False
        self.valid = False
        self.vy_mps = 0.0

    def linearity_weight(self, eta_front: float, eta_rear: float) -> float:
        """w in [min_weight, 1] from the larger axle utilization (NaN -> min_weight)."""
        eta = max(eta_front, eta_rear)
        if not eta == eta:
            return self.min_weight
        w = (self.utilization_saturated - eta) / (self.utilization_saturated - self.utilization_linear)
        return max(self.min_weight, min(1.0, w))

    def model_ay(self, vy: float, vx: float, r: float, delta: float, fxf: float, fzf: float,
                 fzr: float, mu: float) -> float:
        """ay_model(vy) [m/s^2] at the current slips (module doc)."""
        af = math.atan((vy + self.lf * r) / vx) - delta
        ar = math.atan((vy - self.lr * r) / vx)
        fyf = self.front.forces(self.slip_front, af, fzf, mu)[1]
        fyr = self.rear.forces(self.slip_rear, ar, fzr, mu)[1]
        return (fyf * math.cos(delta) + fxf * math.sin(delta) + fyr) / self.m

    def update(
        self,
        dt: float,
        vx_mps: float,
        yaw_rate_radps: float,
        ay_mps2: float,
        ax_mps2: float,
        delta_rad: float,
        fxf_n: float, fxr_n: float, fzf_n: float, fzr_n: float,
        mu: float,
        eta_front: float, eta_rear: float,
    ) -> float:
        """One cycle; returns beta [rad] (NaN when invalid)."""
        vx, r, ay, delta = vx_mps, yaw_rate_radps, ay_mps2, delta_rad
        if not (math.isfinite(vx) and r == r and ay == ay and delta == delta and mu == mu and mu > 0.0):
            self.valid = False
            self.beta_rad = self.beta_dot_radps = _NAN
            return _NAN
        if vx < self.min_speed_mps:
            self.vy_mps = 0.0
            self.p11, self.p12 = 1.0, 0.0
            self.beta_rad = 0.0
            self.beta_dot_radps = 0.0
            self.weight = _NAN
            self._init = True
            self.valid = True
            return 0.0
        if not self._init or dt > 0.5:
            self.vy_mps = 0.0
            self.p11, self.p12 = 1.0, 0.0
            self._init = True
        b = self.ay_bias_mps2
        vy_dot_kin = ay - b - vx * r
        if dt > 0.0:
            # predict: vy += dt (ay - b - vx r); F = [[1, -dt], [0, 1]]
            self.vy_mps += dt * vy_dot_kin
            p11, p12, p22 = self.p11, self.p12, self.p22
            self.p11 = p11 - 2.0 * dt * p12 + dt * dt * p22 + self.sigma_vy**2 * dt
            self.p12 = p12 - dt * p22
            self.p22 = p22 + self.sigma_bias_rw**2 * dt
        # model correction
        eta_max = max(eta_front, eta_rear)
        mu_m = mu * max(1.0, 1.05 * eta_max) if eta_max == eta_max else mu
        self.mu_model = mu_m
        fxf = fxf_n if fxf_n == fxf_n else 0.0
        fxr = fxr_n if fxr_n == fxr_n else 0.0
        vy = self.vy_mps
        af = math.atan((vy + self.lf * r) / vx) - delta
        ar = math.atan((vy - self.lr * r) / vx)
        self.alpha_front_rad, self.alpha_rear_rad = af, ar
        if fzf_n > 0.0 and fzr_n > 0.0:
            self.slip_front = self.front.slip_for_fx(fxf, fzf_n, mu_m, af, self.slip_front)
            self.slip_rear = self.rear.slip_for_fx(fxr, fzr_n, mu_m, ar, self.slip_rear)
            # model_ay at vy (slip angles af, ar above) and at vy + dv, inlined
            ff, fr = self.front.forces, self.rear.forces
            s_f, s_r, m, dv = self.slip_front, self.slip_rear, self.m, self.dv
            cd, fx_sd = math.cos(delta), fxf * math.sin(delta)
            h0 = (ff(s_f, af, fzf_n, mu_m)[1] * cd + fx_sd + fr(s_r, ar, fzr_n, mu_m)[1]) / m
            vy1 = vy + dv
            af1 = math.atan((vy1 + self.lf * r) / vx) - delta
            ar1 = math.atan((vy1 - self.lr * r) / vx)
            h1 = (ff(s_f, af1, fzf_n, mu_m)[1] * cd + fx_sd + fr(s_r, ar1, fzr_n, mu_m)[1]) / m
            g = (h1 - h0) / dv
            w = self.linearity_weight(eta_front / max(1.0, 1.05 * eta_max), eta_rear / max(1.0, 1.05 * eta_max)) \
                if eta_max == eta_max else self.min_weight
            self.weight, self.ay_model_mps2, self.ay_slope_1ps = w, h0, g
            rn = (self.sigma_ay / w) ** 2
            p11, p12, p22 = self.p11, self.p12, self.p22
            a1 = g * p11 + p12
            a2 = g * p12 + p22
            s = g * a1 + a2 + rn
            innov = ay - (h0 + b)
            k1 = a1 / s
            if w >= 1.0:
                k2 = a2 / s
                self.ay_bias_mps2 = b + k2 * innov
                self.p22 = p22 - k2 * a2
            self.vy_mps = vy + k1 * innov
            self.p11 = p11 - k1 * a1
            self.p12 = p12 - k1 * a2
        else:
            self.weight = self.ay_model_mps2 = self.ay_slope_1ps = _NAN
        vy = self.vy_mps
        self.beta_rad = math.atan2(vy, vx)
        vx_dot = ax_mps2 + r * vy if ax_mps2 == ax_mps2 else 0.0
        self.beta_dot_radps = (vx * vy_dot_kin - vy * vx_dot) / (vx * vx + vy * vy)
        self.valid = math.isfinite(self.beta_rad) and math.isfinite(self.beta_dot_radps)
        return self.beta_rad
