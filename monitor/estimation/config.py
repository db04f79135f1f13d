"""The ``estimators`` config section."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monitor.config.schema import field


@dataclass(frozen=True)
class SpeedEstimatorConfig:
    """Wheel-speed / ax fusion (monitor.estimation.speed)."""

    sigma_ax: float = field(default=0.3, metadata={"gt": 0, "unit": "m/s^2", "doc": "accelerometer noise driving the speed prediction"})
    sigma_bias_rw: float = field(default=0.002, metadata={"min": 0, "unit": "m/s^2/sqrt(s)", "doc": "ax bias random walk"})
    sigma_wheel: float = field(default=0.08, metadata={"gt": 0, "unit": "m/s", "doc": "wheel-speed noise floor"})
    sigma_wheel_rel: float = field(default=0.004, metadata={"min": 0, "unit": "-", "doc": "rolling-radius uncertainty"})
    slip_uncertainty: float = field(default=0.5, metadata={"min": 0, "unit": "-", "doc": "relative error of the linear slip correction"})
    utilization_linear: float = field(default=0.4, metadata={"min": 0, "lt": 1, "unit": "-", "doc": "|Fx|/(mu Fz) up to which wheel slip counts as linear"})
    saturation_sigma_rel: float = field(default=0.5, metadata={"min": 0, "unit": "-", "doc": "extra relative wheel-speed noise at full utilization"})
    sigma_ground: float = field(default=0.05, metadata={"gt": 0, "unit": "m/s", "doc": "ground-speed signal noise"})
    gate_sigmas: float = field(default=5.0, metadata={"gt": 0, "unit": "-", "doc": "wheel measurements further from the prediction (in standard deviations) are rejected"})
    accel_mismatch_mps2: float = field(default=2.0, metadata={"gt": 0, "unit": "m/s^2", "doc": "|w' Re - vx'| that marks an axle as slipping"})
    slip_hold_s: float = field(default=0.5, metadata={"min": 0, "unit": "s", "doc": "how long a slipping axle stays distrusted"})


@dataclass(frozen=True)
class SideslipObserverConfig:
    """Side-slip EKF (monitor.estimation.sideslip)."""

    sigma_vy: float = field(default=0.2, metadata={"gt": 0, "unit": "m/s/sqrt(s)", "doc": "vy process noise"})
    sigma_bias_rw: float = field(default=0.003, metadata={"min": 0, "unit": "m/s^2/sqrt(s)", "doc": "ay bias random walk"})
    sigma_ay: float = field(default=0.3, metadata={"gt": 0, "unit": "m/s^2", "doc": "ay noise plus model error in the linear tire range"})
    utilization_linear: float = field(default=0.5, metadata={"gt": 0, "lt": 1, "unit": "-", "doc": "below: model fully trusted"})
    utilization_saturated: float = field(default=0.85, metadata={"gt": 0, "max": 1.5, "unit": "-", "doc": "at and above: kinematic integration"})
    min_weight: float = field(default=0.03, metadata={"gt": 0, "max": 1, "unit": "-", "doc": "smallest model weight (bounds the drift of long saturation)"})
    min_speed_kmh: float = field(default=10.8, metadata={"gt": 0, "unit": "km/h", "doc": "below: vy held at 0"})

    def validate(self) -> None:
        if not self.utilization_saturated > self.utilization_linear:
            raise ValueError("utilization_saturated must be greater than utilization_linear")


@dataclass(frozen=True)
class FrictionEstimatorConfig:
    """Friction from the tires' force-slip data (monitor.estimation.friction)."""

    mu_min: float = field(default=0.05, metadata={"gt": 0, "unit": "-", "doc": "lowest friction the estimate can take"})
    mu_max: float = field(default=1.5, metadata={"gt": 0, "max": 3, "unit": "-", "doc": "highest; a force beyond the model's at mu_max gives no estimate"})
    sigma_fx_n: float = field(default=150.0, metadata={"gt": 0, "unit": "N", "doc": "axle Fx estimation error, absolute part"})
    sigma_fy_n: float = field(default=250.0, metadata={"gt": 0, "unit": "N", "doc": "axle Fy estimation error, absolute part"})
    sigma_force_rel: float = field(default=0.05, metadata={"min": 0, "lt": 1, "unit": "-", "doc": "force estimation error relative to the force (torque and brake-gain errors)"})
    sigma_stiffness_rel: float = field(default=0.10, metadata={"min": 0, "lt": 1, "unit": "-", "doc": "tire model's slip and cornering stiffness error, relative (the road's tire against the model); acts as a slip error proportional to the slip"})
    sigma_slip: float = field(default=0.003, metadata={"gt": 0, "unit": "-", "doc": "slip-ratio error (wheel speeds and the speed estimate)"})
    sigma_slip_angle_deg: float = field(default=0.6, metadata={"gt": 0, "unit": "deg", "doc": "slip-angle error (side-slip estimate)"})
    sigma_max: float = field(default=0.1, metadata={"gt": 0, "unit": "-", "doc": "the estimate is published when its sigma is at most this"})
    sigma_cycle_max: float = field(default=0.5, metadata={"gt": 0, "unit": "-", "doc": "a cycle's estimate enters the filter when its sigma is at most this"})
    tau_s: float = field(default=0.15, metadata={"gt": 0, "unit": "s", "doc": "forgetting time constant of the filtered estimate"})
    min_cycles: float = field(default=2.5, metadata={"gt": 0, "unit": "cycles", "doc": "(forgetting-weighted) cycles with an estimate needed to publish one"})
    peak_margin: float = field(default=0.10, metadata={"min": 0, "unit": "-", "doc": "the road's tire may peak this much (relative) above the model: lower-bound margin"})
    bound_fx_n: float = field(default=200.0, metadata={"min": 0, "unit": "N", "doc": "lower bound: largest absolute axle Fx estimation error"})
    bound_fy_n: float = field(default=300.0, metadata={"min": 0, "unit": "N", "doc": "lower bound: largest absolute axle Fy estimation error"})
    bound_force_rel: float = field(default=0.10, metadata={"min": 0, "lt": 1, "unit": "-", "doc": "lower bound: largest relative force estimation error"})
    bound_fz_rel: float = field(default=0.05, metadata={"min": 0, "lt": 1, "unit": "-", "doc": "lower bound: largest relative axle-load error"})
    force_min_ratio: float = field(default=0.03, metadata={"min": 0, "unit": "-", "doc": "channels with |F| / Fz below this are not evaluated"})
    rolling_slip_max: float = field(default=0.3, metadata={"gt": 0, "max": 1, "unit": "-", "doc": "|s| above: the axle slides, its Fx from torques is not a transmitted force"})
    min_speed_kmh: float = field(default=10.8, metadata={"gt": 0, "unit": "km/h", "doc": "below: no estimate"})
    steady_steering_rate_degps: float = field(default=30.0, metadata={"gt": 0, "unit": "deg/s", "doc": "steering-wheel rate above which the lateral channels are not used (their force estimates lag the slip angles)"})
    steering_hold_s: float = field(default=0.3, metadata={"min": 0, "unit": "s", "doc": "... nor for this long after"})
    slide_hold_s: float = field(default=0.2, metadata={"min": 0, "unit": "s", "doc": "an axle's Fx is not used while one of its wheels slides (|s| above rolling_slip_max), neither its Fx nor its Fy for this long after (the force estimates, from filtered wheel and yaw accelerations and ay, trail the wheel's recovery)"})
    load_transfer_front_share: float = field(default=0.62, metadata={"gt": 0, "lt": 1, "unit": "-", "doc": "the front axle's share of the lateral load transfer m h ay (the roll-stiffness distribution): the wheel loads of the two-axle slip fit and of the rear channel, Fz / 2 -+ share h |Fy| / t with Fy the body's lateral force"})
    slip_fit: bool = field(default=True, metadata={"doc": "the two-axle slip fit (0.03-0.1 ms per cycle: it learns its slip offset also while the car rolls freely); false: the per-cycle channels alone"})
    fit_tau_s: float = field(default=2.0, metadata={"gt": 0, "unit": "s", "doc": "forgetting time constant of the two-axle slip fit"})
    fit_grid_points: int = field(default=32, metadata={"min": 8, "max": 200, "unit": "-", "doc": "friction values of the two-axle slip fit, geometric from mu_min to mu_max"})
    sigma_slip_difference: float = field(default=0.0008, metadata={"gt": 0, "unit": "-", "doc": "two-axle slip fit: smallest error of one cycle's front-minus-rear slip ratio (wheel-speed noise); the fit's residuals raise it"})
    fit_offset_sigma: float = field(default=0.01, metadata={"gt": 0, "unit": "-", "doc": "two-axle slip fit: prior standard deviation of the constant slip-difference offset (the axles' rolling radii)"})
    speed_error_cycles: float = field(default=20.0, metadata={"min": 1, "unit": "cycles", "doc": "two-axle slip fit: cycles over which the speed estimate's error stays correlated; the rear slip's own residuals (the common error) count once per this many"})
    fit_model_sigma_rel: float = field(default=0.08, metadata={"min": 0, "lt": 1, "unit": "-", "doc": "two-axle slip fit: smallest standard deviation relative to its mu, for the road's tire against the configured model (peak, load sensitivity, shape)"})
    mismatch_sigmas: float = field(default=2.0, metadata={"min": 0, "unit": "-", "doc": "tires show less friction when estimate + this many sigma is below the bus value"})
    believe_sigmas: float = field(default=0.0, metadata={"min": 0, "unit": "-", "doc": "on a mismatch the monitor believes the tires' estimate plus this many sigma (never below the lower bound, never above the bus value); 0: the estimate itself, the safe side: the estimate may lie below the road's mu, the band's upper end above it"})
    mismatch_hold_s: float = field(default=1.0, metadata={"min": 0, "unit": "s", "doc": "a mismatch keeps the lower friction this long after it was last seen"})

    def validate(self) -> None:
        if not self.mu_max > self.mu_min:
            raise ValueError("mu_max must be greater than mu_min")


@dataclass(frozen=True)
class EstimatorConfig:
    wheel_accel_cutoff_hz: float = field(default=8.0, metadata={"gt": 0, "unit": "Hz", "doc": "filtered derivative of wheel speeds"})
    yaw_accel_cutoff_hz: float = field(default=5.0, metadata={"gt": 0, "unit": "Hz", "doc": "filtered derivative of yaw rate (ay gets the same filter)"})
    steering_rate_cutoff_hz: float = field(default=5.0, metadata={"gt": 0, "unit": "Hz", "doc": "derived steering-wheel rate when no rate signal is usable"})
    propulsion_source: Literal["engine", "front_axle_torque"] = field(default="engine", metadata={"doc": "engine torque through the driveline, or a reported e-axle torque"})
    gear_tolerance: float = field(default=0.15, metadata={"gt": 0, "max": 0.5, "unit": "-", "doc": "relative ratio error accepted when inferring the gear"})
    gear_hold_s: float = field(default=1.0, metadata={"min": 0, "unit": "s", "doc": "how long the last gear is held while no ratio matches (shifts)"})
    axle_motor_inertia_kgm2: float = field(default=0.0, metadata={"min": 0, "unit": "kg m^2", "doc": "e-axle rotor inertia reflected to the wheels"})
    sideslip_source: Literal["auto", "measured", "observer"] = field(default="auto", metadata={"doc": "auto: measured when mapped, else observer"})
    rolling_resistance: float | None = field(default=None, metadata={"min": 0, "max": 0.1, "unit": "-", "doc": "tires' rolling resistance coefficient f_rr taken off the torque balance's axle Fx (f_rr Fz: a moment, not a slip force); null: vehicle.rolling_resistance"})
    friction_quality_min: float = field(default=0.0, metadata={"min": 0, "max": 1, "unit": "-", "doc": "friction estimates of lower quality are replaced by the default mu"})
    speed: SpeedEstimatorConfig = field(default_factory=SpeedEstimatorConfig)
    sideslip: SideslipObserverConfig = field(default_factory=SideslipObserverConfig)
    friction: FrictionEstimatorConfig = field(default_factory=FrictionEstimatorConfig)
