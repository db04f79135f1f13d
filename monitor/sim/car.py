"""The simulated car: plant, driver, powertrain, excitation controller,
sensors and CAN output stepped together, one control period at a time.

:class:`SimulatedCar` is the closed-loop core: ``step()`` advances one
control period (default 10 ms, the plant integrating at 1 kHz inside) and
returns the CAN frames the car's ECUs sent in it; ``on_frame(msg)`` hands it
a frame from the bus (the monitor's MonitorCommand). With ``gated=False``
(open loop, for recordings) the excitation runs whatever the monitor says;
with ``gated=True`` it starts only on ACTIVATE and ramps off at once on
anything else (ABORT, INHIBIT, a command older than 30 ms, a bad CRC).
No sleeps and no threads: a test steps it in lock step with the monitor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import can
import numpy as np

from monitor.busio.outputs import Command
from monitor.resources import data_path
from monitor.sim import plant_kernel as K
from monitor.sim.can_output import CarFrameSource, MonitorCommandReader
from monitor.sim.driver import Driver, DriverParams
from monitor.sim.excitation import ExcitationController, ExcitationOutput
from monitor.sim.loss_of_control import LossOfControlCriteria, LossOfControlDetector
from monitor.sim.manoeuvres import CirclePath, Manoeuvre
from monitor.sim.plant_params import G, PlantParams
from monitor.sim.plant_tires import plant_tire_models
from monitor.sim.plant_twotrack import PlantInputs, PlantRecord, TwoTrackPlant
from monitor.sim.powertrain import Powertrain
from monitor.sim.sensors import SensorModel, SensorNoise
from monitor.sim.truth import TruthRecorder
from monitor.sim.vehicle_messages import BusSample

__all__ = ["CarSetup", "SimulatedCar", "DEFAULT_DBC"]

DEFAULT_DBC = data_path("dbc")


@dataclass(frozen=True)
class CarSetup:
    """Everything about the simulated car that is not the manoeuvre."""

    plant: PlantParams = field(default_factory=PlantParams)
    driver: DriverParams = field(default_factory=DriverParams)
    noise: SensorNoise = field(default_factory=SensorNoise)
    criteria: LossOfControlCriteria = field(default_factory=LossOfControlCriteria)
    control_period_s: float = 0.01  #: driver / controller / CAN scheduling period [s]
    database: str = str(DEFAULT_DBC)  #: the car's CAN database (the default DBC's messages)
    send_ins: bool = False  #: also send the optional INS reference message
    friction_estimate: float | None = None  #: mu the friction estimator reports; None: the true road mu
    send_friction_estimate: bool = True  #: False: no FrictionEstimate frames (monitor uses its default)
    friction_quality: float = 0.8  #: reported quality [0..1]
    bus_jitter_s: float = 2e-4  #: transmission delay of a frame, uniform in [0, jitter] [s]
    channel: str = "can0"  #: channel name in the frames (candump logs)
    time_origin: float = 0.0  #: timestamp of simulation time 0 in the frames [s]
    command_timeout_s: float = 0.03  #: the excitation controller's timeout on MonitorCommand [s]
    command_message: str = "MonitorCommand"  #: the monitor's command message the car reads
    command_key: bytes | None = None  #: key of an authenticated command message (MonitorCommandSecured)

    def __post_init__(self):
        n = self.control_period_s / self.plant.step_s
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError("control_period_s must be a whole multiple of plant.step_s")


class SimulatedCar:
    """One manoeuvre on the two-track plant; see the module doc."""

    def __init__(self, manoeuvre: Manoeuvre, setup: CarSetup = CarSetup(), *, gated: bool = False, seed: int = 0,
                 tires=None):
        self.manoeuvre = manoeuvre
        self.setup = setup
        self.gated = gated
        p = setup.plant
        v = p.vehicle
        self.dt = setup.control_period_s
        self.plant = TwoTrackPlant(p, tires if tires is not None else plant_tire_models(p))
        self.powertrain = Powertrain(p)
        self.driver = Driver(manoeuvre, v, self.dt, setup.driver)
        self.excitation = ExcitationController(manoeuvre.excitation, gated, setup.command_timeout_s)
        self.rng = np.random.default_rng(seed)
        self.sensors = SensorModel(setup.noise, self.rng)
        self.frames = CarFrameSource(setup.database, self.dt, include_ins=setup.send_ins,
                                     include_friction=setup.send_friction_estimate, channel=setup.channel)
        self.command_reader = MonitorCommandReader(setup.database, setup.command_message, setup.command_key)
        self.detector = LossOfControlDetector(v, manoeuvre.mu, setup.criteria)
        self.truth = TruthRecorder()
        self.verdict: Command | None = None
        self.verdict_time = -math.inf
        self.verdicts_received = 0
        self.frames_sent = 0  #: frames produced so far
        self.commands_rejected = 0
        self.first_abort_t: float | None = None
        self.last_excitation: ExcitationOutput | None = None
        self._mu = (manoeuvre.mu,) * 4
        self.last_record: PlantRecord | None = None  #: the plant's 1 kHz record of the last control period
        self._driver_brake = 0.0
        self._start()

    # ------------------------------------------------------------------ start
    def _start(self) -> None:
        """Settle the car at the manoeuvre's initial steady state (linear
        bicycle model): speed, yaw rate v kappa, side slip, free-rolling
        wheels, load transfer and the driving torque that holds the speed."""
        man, p = self.manoeuvre, self.setup.plant
        v = p.vehicle
        speed = man.speed_mps
        kappa = man.initial_curvature
        r0 = speed * kappa
        ay0 = speed * speed * kappa
        beta0 = self.driver.steady_sideslip(speed, kappa)
        if man.path is not None:
            sw0 = self.driver.feedforward_steering(speed, kappa)
        elif man.steer is not None:
            sw0 = man.steer.angle(0.0)
        else:
            raise ValueError(f"manoeuvre {man.name!r} has neither a path nor a steering input")
        resist = 0.5 * v.air_density_kgpm3 * v.drag_coefficient_area_m2 * speed * speed + v.rolling_resistance * v.mass_kg * G
        self.powertrain.gearbox.reset(speed / v.wheel_radius_m)
        ratio = self.powertrain.gearbox.total_ratio()
        te0 = resist * v.wheel_radius_m / (ratio * p.driveline.efficiency)
        self.plant.reset(speed * math.cos(beta0), speed * math.sin(beta0), r0, sw0, ax=0.0, ay=ay0, engine_torque=te0)
        self.driver.reset(sw0, resist)
        self.detector.reset(speed * math.sin(beta0), r0)
        self._sw_prev = sw0

    # ------------------------------------------------------------- the bus
    def on_frame(self, msg: can.Message, t: float | None = None) -> None:
        """A frame from the bus; MonitorCommand frames set the verdict (time
        t [s, simulation time], default now). Frames with a bad CRC or an
        unknown ID are ignored (counted in ``commands_rejected``)."""
        verdict = self.command_reader.read(msg)
        if verdict is None:
            if msg.arbitration_id == self.command_reader.frame_id:
                self.commands_rejected += 1
            return
        self.verdict = verdict
        self.verdict_time = self.time if t is None else t
        self.verdicts_received += 1
        if verdict is Command.ABORT and self.first_abort_t is None:
            self.first_abort_t = self.verdict_time

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return self.plant.time

    @property
    def finished(self) -> bool:
        return self.time >= self.manoeuvre.duration_s - 1e-9

    # -------------------------------------------------------------- stepping
    def step(self) -> list[can.Message]:
        """Advance one control period; returns its frames in time order
        (timestamps = time_origin + simulation time + bus jitter)."""
        dt = self.dt
        t0 = self.time
        x, y, psi = self.plant.pose
        speed = self.plant.vx
        cmd = self.driver.command(t0, x, y, psi, speed)
        exc = self.excitation.update(t0, dt, self.verdict, t0 - self.verdict_time)
        self.last_excitation = exc
        carrier = float(np.mean(self.plant.state[K.S_W:K.S_W + 2]))
        act = self.powertrain.command(cmd.force_demand, exc.front_torque, exc.rear_torque, carrier, dt)
        rec = self.plant.advance(PlantInputs(cmd.steering_wheel_angle, act.engine_torque, act.total_ratio,
                                             act.brake_torque, self._mu), dt)
        self.last_record = rec
        delta_mean = 0.5 * (rec.data[-1, K.R_DELTA] + rec.data[-1, K.R_DELTA + 1])
        self.detector.update(rec.t, rec.vx, rec.vy, rec.yaw_rate, delta_mean, dt)
        self._driver_brake = act.driver_brake_torque
        frames = self._frames(t0, rec, act.gear, cmd.brake_pedal, exc)
        self.truth.append(rec.data[-1], self.detector.r_ref, exc, act.gear, self.verdict)
        self._sw_prev = cmd.steering_wheel_angle
        return frames

    def run(self, duration_s: float | None = None) -> list[can.Message]:
        """Step to the end of the manoeuvre (or ``duration_s``) and return
        every frame (open loop: nobody answers)."""
        end = self.manoeuvre.duration_s if duration_s is None else duration_s
        out: list[can.Message] = []
        while self.time < end - 1e-9:
            out.extend(self.step())
        return out

    # --------------------------------------------------------------- frames
    def _frames(self, t0: float, rec: PlantRecord, gear: int, pedal: bool, exc: ExcitationOutput) -> list[can.Message]:
        due = self.frames.due(t0, t0 + self.dt)
        if not due:
            return []
        setup = self.setup
        p = setup.plant
        v = p.vehicle
        kf = p.brake_gains_nm_per_pa()[0]
        sw_rate = (rec.data[-1, K.R_SW] - self._sw_prev) / self.dt
        mu_est = self.manoeuvre.mu if setup.friction_estimate is None else setup.friction_estimate
        out = []
        for t_frame, content in due:
            k = int(round((t_frame - t0) / p.step_s)) - 1
            row = rec.data[min(max(k, 0), len(rec) - 1)]
            sample = BusSample(wheel_radius=v.wheel_radius_m)
            group = content.needs
            if group == "wheels":
                sample.wheel_speed = tuple(self.sensors.wheel_speeds(row[K.R_W:K.R_W + 4]))
            elif group == "inertial":
                sample.yaw_rate, sample.accel_x, sample.accel_y = self.sensors.inertial(row[K.R_R], row[K.R_AX], row[K.R_AY])
            elif group == "steering":
                sample.steering_wheel_angle, sample.steering_wheel_rate = self.sensors.steering(row[K.R_SW], sw_rate)
            elif group == "engine":
                sample.engine_torque = self.sensors.engine_torque(row[K.R_TE])
                sample.engine_speed = row[K.R_ENGINE_SPEED]
                sample.gear = gear
                sample.front_axle_torque = row[K.R_TP]
            elif group == "brakes":
                sample.brake_pressure = tuple(self.sensors.brake_pressures(
                    self.powertrain.brake_pressures_pa(row[K.R_TB:K.R_TB + 4])))
            elif group == "pedal":
                master = self._driver_brake * 0.5 * self.powertrain.balance / kf
                sample.master_cylinder_pressure = master
                sample.brake_pedal = pedal
                sample.brake_pedal_travel = min(master / 100e5, 1.0)
            elif group == "excitation":
                sample.excitation_request = exc.request
                sample.excitation_active = exc.active
                sample.requested_torque = exc.requested_torque
                sample.requested_bias = exc.bias
            elif group == "friction":
                sample.friction_estimate = mu_est
                sample.friction_quality = setup.friction_quality
            elif group == "ins":
                sample.sideslip_angle, sample.lateral_velocity, sample.ground_speed = self.sensors.ins(row[K.R_VX], row[K.R_VY])
            stamp = setup.time_origin + t_frame + (self.rng.uniform(0.0, setup.bus_jitter_s) if setup.bus_jitter_s > 0 else 0.0)
            out.append(self.frames.encode(content, sample, stamp))
        out.sort(key=lambda m: m.timestamp)
        self.frames_sent += len(out)
        return out

    # -------------------------------------------------------------- outcome
    def outcome(self) -> dict:
        """The run's expected outcome from the plant's true state (JSON-able):
        stable / unstable, the loss of control's time and criterion, the
        excitation's actual start and end, the largest |beta| and yaw excess."""
        loc = self.detector.first
        exc = self.excitation
        man = self.manoeuvre
        sch = man.excitation
        return {
            "manoeuvre": man.name,
            "speed_kmh": round(man.speed_mps * 3.6, 6),
            "mu": man.mu,
            "radius_m": man.path.radius_m if isinstance(man.path, CirclePath) else None,
            "direction": (man.path.direction if isinstance(man.path, CirclePath)
                          else (int(math.copysign(1, man.steer.angle_rad)) if man.steer is not None else 0)),
            "steer_deg": math.degrees(man.steer.angle_rad) if man.steer is not None else None,
            "duration_s": man.duration_s,
            "excitation": None if sch is None else {
                "torque_nm": sch.torque_nm, "bias": sch.bias, "start_s": sch.start_s, "ramp_s": sch.ramp_s,
                "hold_s": sch.hold_s, "t_request": exc.t_request, "t_apply": exc.t_apply, "t_end": exc.t_end,
                "t_abort": exc.t_abort, "abort_cause": exc.abort_cause,
            },
            "gated": self.gated,
            "stable": loc is None,
            "loss_of_control_t": None if loc is None else loc.t,
            "loss_of_control_criterion": None if loc is None else loc.criterion,
            "max_abs_beta_deg": math.degrees(self.detector.max_abs_beta),
            "max_yaw_excess_degps": math.degrees(self.detector.max_yaw_excess),
            "first_abort_t": self.first_abort_t,
            "criteria": {"beta_max_deg": math.degrees(self.setup.criteria.beta_max),
                         "yaw_excess_max_degps": math.degrees(self.setup.criteria.yaw_excess_max),
                         "hold_s": self.setup.criteria.hold_s},
        }
