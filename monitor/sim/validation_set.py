"""The validation set of the decision layer: randomized excitations on the
simulator's two-track plant, each run open loop and closed loop, labelled by
the plant's own truth (``stabmon validate``, monitor.sim.validation).

A case is drawn from a seeded generator (:func:`make_case`: case ``i`` of
seed ``s`` is the same whatever the count, so a short set is the start of a
long one):

* manoeuvre: straight ahead, constant radius or step steer, turns to either
  side; road friction mu 0.2-1.0 on all four wheels, speed 20-100 km/h; in a
  turn a steady lateral acceleration of 10-50 % of mu g, lowered where the
  steering-wheel angle would pass :data:`MAX_STEER_DEG` or the yaw rate
  :data:`MAX_YAW_RATE_DEGPS` (so the request is one the monitor may grant);
* excitation: front bias b_f 0.3-0.7 and a torque T set by the rear brake
  torque's share of the rear axle's static friction capacity,
  rho = (1 - b_f) T / (mu Fz_r Re), log-uniform over :data:`RHO_RANGE`
  (from harmless to several times the torque that locks the rear wheels),
  T at most :data:`MAX_TORQUE_NM` and each axle's share at most
  :data:`MAX_AXLE_TORQUE_NM` (the request signals' ranges); requested
  ``request_lead_s`` before the planned start, ramp 0.3-0.5 s, hold
  0.8-1.5 s;
* friction estimate on the bus: the true mu, or mu + 0.05, or mu - 0.05;
* the plant: the simulator's car with mass, yaw inertia, centre of gravity
  (position and height) and tire peak friction and stiffnesses perturbed by
  a few to about 10 % (:data:`PLANT_SPREAD`), seeded; the monitor keeps its
  own configuration.

Each case runs twice on the same plant, road and sensor-noise seed:

* open loop: the excitation controller ignores the monitor (applies at the
  planned start); ``<name>.open.log.gz``;
* closed loop: the controller obeys the monitor (applies on ACTIVATE, ramps
  off on anything else, withdraws the request when no ACTIVATE came within
  ``wait_s``), with the project's monitor core in the loop at the daemon's
  cycle rule; ``<name>.closed.log.gz`` holds the car's frames and the
  monitor's commands.

Beside each log, ``<name>.<loop>.expected.json`` (the format of the replay
matrix, monitor.sim.replay_set) holds the plant's truth: ``stable`` /
``loss_of_control_t`` (monitor.sim.loss_of_control), ``rear_lock`` /
``rear_lock_t`` (a rear wheel's true slip ratio at or below
:data:`LOCK_SLIP` for :data:`LOCK_HOLD_S`), the excitation's actual request,
start, abort and end, all in seconds since the log's first frame.
"""

from __future__ import annotations

import json
import math
import pathlib
from dataclasses import asdict, dataclass, replace

import numpy as np

from monitor.sim.replay_set import TIME_ORIGIN, shift_time
from monitor.vehicle.params import G

__all__ = [
    "ValidationCase", "PlantPerturbation", "make_case", "make_cases", "run_case", "rear_lock_onset",
    "log_name", "LOOPS", "LOCK_SLIP", "LOCK_HOLD_S",
]

LOOPS = ("open", "closed")

#: true rear slip ratio at or below which a rear wheel counts as locked: far
#: past the peak of the force-slip curve, where braking under a constant
#: torque runs on to a standstill wheel [-]
LOCK_SLIP = -0.3
#: the slip must stay there this long [s]
LOCK_HOLD_S = 0.05

MU_RANGE = (0.2, 1.0)
SPEED_RANGE_KMH = (20.0, 100.0)
AY_FRACTION_RANGE = (0.1, 0.5)  #: steady lateral acceleration / (mu g) in a turn
BIAS_RANGE = (0.3, 0.7)
RHO_RANGE = (0.1, 3.0)  #: (1 - b_f) T / (mu Fz_r Re), log-uniform
MAX_TORQUE_NM = 3000.0  #: the range of the request's RequestedTorque signal
MAX_AXLE_TORQUE_NM = 2000.0  #: the range of its RequestedFrontTorque / RequestedRearTorque signals
FRICTION_OFFSETS = (0.0, 0.0, 0.05, -0.05)  #: drawn uniformly: half right, a quarter each off
MAX_STEER_DEG = 80.0
MAX_YAW_RATE_DEGPS = 35.0
STEP_TIME_S = 1.5  #: step steer: time of the steering step [s]
START_S = 2.5  #: planned excitation start, straight and constant radius [s]
STEP_START_S = 3.0  #: planned excitation start after the step [s]
WAIT_S = 0.5  #: closed loop: the request is withdrawn without ACTIVATE within this [s]
TAIL_S = 2.0  #: simulated after the planned end [s]

#: relative half-width of the plant's parameter spread (uniform +-)
PLANT_SPREAD = {"mass": 0.10, "yaw_inertia": 0.10, "cog_x": 0.05, "cog_height": 0.10, "peak_friction": 0.05,
                "slip_stiffness": 0.10, "cornering_stiffness": 0.10}


@dataclass(frozen=True)
class PlantPerturbation:
    """Multipliers on the simulator's default plant (1 = unchanged):
    mass, yaw inertia, CoG-to-front-axle distance lf (wheelbase kept), CoG
    height, and the tire scalings (peak friction, slip and cornering
    stiffness) on top of the plant's own."""

    mass: float = 1.0
    yaw_inertia: float = 1.0
    cog_x: float = 1.0
    cog_height: float = 1.0
    peak_friction: float = 1.0
    slip_stiffness: float = 1.0
    cornering_stiffness: float = 1.0

    def apply(self, base=None):
        """The perturbed :class:`~monitor.sim.plant_params.PlantParams`."""
        from monitor.sim.plant_params import PlantParams

        p = PlantParams() if base is None else base
        v = p.vehicle
        wheelbase = v.wheelbase_m
        lf = v.lf_m * self.cog_x
        vehicle = replace(v, mass_kg=v.mass_kg * self.mass, yaw_inertia_kgm2=v.yaw_inertia_kgm2 * self.yaw_inertia,
                          lf_m=lf, lr_m=wheelbase - lf, cog_height_m=v.cog_height_m * self.cog_height)
        t = p.tires
        tires = replace(t, peak_friction_scale=t.peak_friction_scale * self.peak_friction,
                        slip_stiffness_scale=t.slip_stiffness_scale * self.slip_stiffness,
                        cornering_stiffness_scale=t.cornering_stiffness_scale * self.cornering_stiffness)
        return replace(p, vehicle=vehicle, tires=tires)


@dataclass(frozen=True)
class ValidationCase:
    """One randomized excitation (units in the names)."""

    name: str
    index: int
    manoeuvre: str  #: straight | constant-radius | step-steer
    direction: int  #: +1 left, -1 right (straight: +1)
    speed_kmh: float
    mu: float
    friction_estimate: float
    ay_fraction: float  #: steady lateral acceleration / (mu g); 0 straight
    radius_m: float | None
    steer_deg: float | None
    torque_nm: float
    bias: float
    rho: float  #: (1 - b_f) T / (mu Fz_r Re) of the monitor's nominal car
    start_s: float
    ramp_s: float
    hold_s: float
    duration_s: float
    plant: PlantPerturbation
    seed: int  #: sensor noise and bus jitter

    def schedule(self):
        from monitor.sim.manoeuvres import ExcitationSchedule

        return ExcitationSchedule(torque_nm=self.torque_nm, bias=self.bias, start_s=self.start_s, ramp_s=self.ramp_s,
                                  hold_s=self.hold_s, wait_s=WAIT_S)

    def manoeuvre_obj(self):
        from monitor.sim.manoeuvres import build_manoeuvre

        kw = {}
        if self.manoeuvre == "step-steer":
            kw = {"steer_deg": self.steer_deg, "start_s": STEP_TIME_S}
        return build_manoeuvre(self.manoeuvre, speed_kmh=self.speed_kmh, mu=self.mu, radius_m=self.radius_m,
                               direction=self.direction, duration_s=self.duration_s, excitation=self.schedule(), **kw)


def _round(x: float, step: float) -> float:
    return round(round(x / step) * step, 6)


def make_case(seed: int, index: int) -> ValidationCase:
    """Case ``index`` of the set with ``seed`` (module doc)."""
    from monitor.vehicle.params import VehicleParams

    rng = np.random.default_rng([int(seed), int(index)])
    nominal = VehicleParams()  # the monitor's default car: the excitation is planned for it
    kind = ("straight", "constant-radius", "step-steer")[int(rng.integers(3))]
    direction = 1 if kind == "straight" else int(rng.choice((1, -1)))
    mu = _round(rng.uniform(*MU_RANGE), 0.01)
    speed = _round(rng.uniform(*SPEED_RANGE_KMH), 0.5)
    fe = _round(mu + FRICTION_OFFSETS[int(rng.integers(len(FRICTION_OFFSETS)))], 0.01)
    ay_frac = 0.0 if kind == "straight" else _round(rng.uniform(*AY_FRACTION_RANGE), 0.01)
    v = speed / 3.6
    radius = steer = None
    if kind != "straight":
        # steady state of the linear bicycle model: steering-wheel angle
        # sr (L / R + K_us ay) = sr ay (L / v^2 + K_us), yaw rate ay / v
        sr, wb, kus = nominal.steering_ratio, nominal.wheelbase_m, nominal.understeer_gradient()
        ay = ay_frac * mu * G
        ay = min(ay, math.radians(MAX_STEER_DEG) / (sr * (wb / (v * v) + kus)), math.radians(MAX_YAW_RATE_DEGPS) * v)
        ay_frac = math.floor(ay / (mu * G) * 1000.0) / 1000.0  # rounded down: the limits hold
        ay = ay_frac * mu * G
        if kind == "constant-radius":
            radius = _round(v * v / ay, 0.1)
        else:
            steer = _round(math.degrees(sr * ay * (wb / (v * v) + kus)), 0.1)
    bias = _round(rng.uniform(*BIAS_RANGE), 0.01)
    rho = float(np.exp(rng.uniform(math.log(RHO_RANGE[0]), math.log(RHO_RANGE[1]))))
    _, fz_rear = nominal.static_axle_loads_n()
    # the request must be encodable: T and both axle torques within their signals' ranges
    # (a clipped axle torque would contradict T and b_f, which the plausibility check rejects)
    t_max = min(MAX_TORQUE_NM, math.floor(MAX_AXLE_TORQUE_NM / max(bias, 1.0 - bias) / 10.0) * 10.0)
    torque = min(_round(max(rho * mu * fz_rear * nominal.wheel_radius_m / (1.0 - bias), 10.0), 10.0), t_max)
    rho = round((1.0 - bias) * torque / (mu * fz_rear * nominal.wheel_radius_m), 4)
    ramp = _round(rng.uniform(0.3, 0.5), 0.05)
    hold = _round(rng.uniform(0.8, 1.5), 0.05)
    start = STEP_START_S if kind == "step-steer" else START_S
    duration = _round(start + 2 * ramp + hold + WAIT_S + TAIL_S, 0.01)
    plant = PlantPerturbation(**{k: round(float(rng.uniform(1 - w, 1 + w)), 4) for k, w in PLANT_SPREAD.items()})
    side = {1: "left", -1: "right"}[direction] if kind != "straight" else ""
    name = (f"v{seed}_{index:04d}_{kind.replace('-', '_')}{'_' + side if side else ''}_mu{mu:.2f}_{speed:g}kmh"
            f"_T{torque:.0f}_b{bias:.2f}")
    return ValidationCase(name=name, index=index, manoeuvre=kind, direction=direction, speed_kmh=speed, mu=mu,
                          friction_estimate=fe, ay_fraction=ay_frac, radius_m=radius, steer_deg=steer,
                          torque_nm=torque, bias=bias, rho=rho, start_s=start, ramp_s=ramp, hold_s=hold,
                          duration_s=duration, plant=plant, seed=int(seed) * 100_000 + int(index))


def make_cases(count: int, seed: int = 0) -> list[ValidationCase]:
    """Cases 0 .. count - 1 of the set with ``seed``."""
    return [make_case(seed, i) for i in range(int(count))]


def rear_lock_onset(t: np.ndarray, slip_rear: np.ndarray, lock_slip: float = LOCK_SLIP,
                    hold_s: float = LOCK_HOLD_S) -> float | None:
    """Onset time [s] of the first rear wheel lock: the first run of samples
    (times ``t`` [s]) with a rear slip ratio (``slip_rear``: one column per
    rear wheel) at or below ``lock_slip`` lasting at least ``hold_s``; None
    if there is none."""
    s = np.asarray(slip_rear, dtype=float)
    locked = np.any(s.reshape(len(t), -1) <= lock_slip, axis=1)
    if not locked.any():
        return None
    d = np.diff(np.concatenate(([0], locked.view(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    ok = t[ends] - t[starts] >= hold_s - 1e-9
    return float(t[starts[ok][0]]) if ok.any() else None


def log_name(case_name: str, loop: str) -> str:
    return f"{case_name}.{loop}.log.gz"


class CoreInTheLoop:
    """A monitor core as :class:`~monitor.sim.closed_loop.LockstepLoop`'s
    monitor: the cycle rule of the daemon and the replay
    (monitor.busio.scheduler.CycleScheduler.run, as the replay's frame
    path runs it) on the frames' timestamps; each cycle's frames
    (MonitorCommand first) go back to the car. The tests check that a
    replay of the recorded loop makes the same commands."""

    def __init__(self, core, period_s: float, fallback_delay_s: float | None):
        from monitor.busio.scheduler import CycleScheduler

        self.core = core
        self.sched = CycleScheduler(period_s, core.key_ids, fallback_delay_s)

    def __call__(self, frames):
        out: list = []
        for t, _ in self.sched.run(frames, self.core.feed):
            out.extend(self.core.cycle(t).frames)  # the core never steps back in time
        return out


def _expected(case: ValidationCase, loop: str, car, frames, log: pathlib.Path) -> dict:
    """The expected-outcome record of one simulated run (module doc)."""
    out = car.outcome()
    offset = frames[0].timestamp - TIME_ORIGIN  # simulation time of the log's first frame
    t = car.truth.column("t_s")
    slip = np.column_stack([car.truth.column("slip_ratio_rl"), car.truth.column("slip_ratio_rr")])
    lock_t = rear_lock_onset(t, slip)
    e = out["excitation"]
    rec = {
        "name": f"{case.name}.{loop}",
        "case": case.name,
        "loop": loop,
        "log": log.name,
        "time_base": "seconds since the log's first frame",
        "stable": bool(out["stable"]),
        "loss_of_control_t": shift_time(out.get("loss_of_control_t"), offset),
        "loss_of_control_criterion": out.get("loss_of_control_criterion"),
        "rear_lock": lock_t is not None,
        "rear_lock_t": shift_time(lock_t, offset),
        "rear_lock_criterion": {"slip_ratio_max": LOCK_SLIP, "hold_s": LOCK_HOLD_S},
        "min_rear_slip_ratio": round(float(slip.min()), 4),
        "max_abs_beta_deg": round(out["max_abs_beta_deg"], 3),
        "manoeuvre": case.manoeuvre,
        "speed_kmh": case.speed_kmh,
        "mu": case.mu,
        "friction_estimate": case.friction_estimate,
        "duration_s": case.duration_s,
        "excitation": {
            "torque_nm": e["torque_nm"], "bias": e["bias"], "ramp_s": e["ramp_s"], "hold_s": e["hold_s"],
            "planned_duration_s": round(2 * e["ramp_s"] + e["hold_s"], 6),
            "planned_start_t": shift_time(e["start_s"], offset),
            "t_request": shift_time(e.get("t_request"), offset), "t_apply": shift_time(e.get("t_apply"), offset),
            "t_abort": shift_time(e.get("t_abort"), offset), "t_end": shift_time(e.get("t_end"), offset),
            "abort_cause": e.get("abort_cause"),
        },
        "frames": len(frames),
        "first_frame_sim_t": round(offset, 6),
        "generator": "stabmon validate",
        "settings": asdict(case),
    }
    return json.loads(json.dumps(rec, allow_nan=False))


def run_case(case: ValidationCase, out_dir: pathlib.Path, make_core, *, period_s: float,
             fallback_delay_s: float | None) -> dict[str, tuple[pathlib.Path, dict]]:
    """Simulate ``case`` open loop and closed loop (``make_core()``: a fresh
    monitor core for the closed loop); write both logs and their expected
    outcomes into ``out_dir``; return ``{loop: (log path, expected)}``."""
    from monitor.sim.can_output import write_candump_gz
    from monitor.sim.car import CarSetup, SimulatedCar
    from monitor.sim.closed_loop import LockstepLoop

    setup = CarSetup(plant=case.plant.apply(), time_origin=TIME_ORIGIN, friction_estimate=case.friction_estimate)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = {}
    for loop in LOOPS:
        car = SimulatedCar(case.manoeuvre_obj(), setup, gated=(loop == "closed"), seed=case.seed)
        if loop == "open":
            frames = car.run()
        else:
            lockstep = LockstepLoop(car, CoreInTheLoop(make_core(), period_s, fallback_delay_s), record=True)
            lockstep.run()
            frames = sorted(lockstep.frames, key=lambda m: m.timestamp)
        log = out_dir / log_name(case.name, loop)
        write_candump_gz(frames, log, compresslevel=1)
        exp = _expected(case, loop, car, frames, log)
        log.with_name(f"{case.name}.{loop}.expected.json").write_text(json.dumps(exp, indent=2) + "\n",
                                                                      encoding="utf-8")
        result[loop] = (log, exp)
    return result
