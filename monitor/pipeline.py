"""The monitor pipeline: one :class:`~monitor.busio.signals.SignalSnapshot`
in, one :class:`Decision` out, every cycle (fig. 6.1).
The daemon, the replay and the tests all use this object; it does no I/O.

Per cycle:

1. signal health (4.5): every required signal fresh and valid - the
   always-required ones (monitor.busio.signals.REQUIRED_SIGNALS), the propulsion group of the
   configured source (engine torque with gear or engine speed, or the e-axle
   torque), one brake-pressure form per axle, any mapped ESC/ABS/TCS/brake
   pedal flag (one the snapshot carries, whatever status it reports), and the side-slip measurement when ``sideslip_source`` is
   ``measured``. The master-cylinder pressure counts for an axle only when
   no pressure of that axle is mapped. An OK signal whose value is not finite is invalid. The
   request signals are checked separately: they gate ACTIVATE and abort an
   excitation, but do not put the monitor into FAULT;
2. the estimators (monitor.estimation.bank), then the friction the tires
   show (monitor.estimation.friction; its point estimate while the bus shows
   excitation torque applied, as the state machine judges it) and the
   friction judged with: the bus estimate, or the tires' lower value
   (FrictionBelief);
3. the monitors, all with the friction judged with: region lookup (with T,
   b_f from the request before the excitation runs, and once it runs from
   the estimated axle torques or the request, whichever has the larger T,
   so the ramp-up is judged by its target), rear slip limit, stable
   handling envelope, beta / beta-dot phase plane, rear utilization; below
   1 m/s the slip angles use vx = 1 m/s;
4. numerical check: a non-finite estimate the decision needs, with healthy
   signals, is an internal error (a fault, never a number); signals that
   contradict each other (monitor.monitors.plausibility) are IMPLAUSIBLE_SIGNAL;
5. the activation state machine (monitor.activation.state_machine).

Anything raised inside a cycle gives ABORT (when ACTIVE or within an abort's
hold-off) or INHIBIT with reason internal_error and the FAULT state; no
exception leaves :meth:`Pipeline.step`. :meth:`Pipeline.fail_safe` is that
answer, for this pipeline and for the callers around it (a decoder that
raised, a cycle decided too late).

``Decision.margin`` is the smallest margin of the gating monitors (1 deep
inside, 0 on the boundary, negative outside; -1 when unknown), clamped to
[-3, 3]. ``Decision.record`` is a flat dict of every input, estimate,
monitor value and the decision, keys in the fixed order of
:attr:`Pipeline.record_fields` (one row of the replay's cycles.csv): signal
values are NaN when not usable, statuses their SignalStatus value, booleans
0/1, enums their names.
"""

from __future__ import annotations

import math
import operator
import os
from collections.abc import Callable, Sequence
from dataclasses import fields
from typing import TYPE_CHECKING, Any

from monitor.activation.codes import Command, Reason, State
from monitor.activation.config import ActivationConfig
from monitor.activation.state_machine import ActivationStateMachine, CycleConditions
from monitor.busio.signals import (
    CANONICAL_INDEX,
    CANONICAL_NAMES,
    CANONICAL_SIGNALS,
    REQUIRED_SIGNALS,
    SignalSnapshot,
    SignalStatus,
    SignalValue,
)
from monitor.estimation.bank import Estimates, EstimatorBank
from monitor.estimation.config import EstimatorConfig
from monitor.estimation.friction import FrictionBelief, TireFrictionEstimator
from monitor.monitors.config import MonitorsConfig
from monitor.monitors.envelope import EnvelopeMonitor
from monitor.monitors.lookup import (
    LookupMonitor,
    RegionLookupLike,
    excitation_from_axle_torques,
    excitation_from_request,
)
from monitor.monitors.phase_plane import BetaPhasePlaneMonitor
from monitor.monitors.plausibility import PlausibilityMonitor
from monitor.monitors.rear_slip import RearSlipMonitor, peak_slip_table
from monitor.monitors.utilization import UtilizationMonitor
from monitor.tires.base import TireModel
from monitor.vehicle.params import BrakeParams, DrivelineParams, VehicleParams

if TYPE_CHECKING:
    from monitor.config.model import StabmonConfig

#: a cycle's record: every input, estimate, monitor value and the decision by name (floats and names)
Record = dict[str, Any]
#: Decision's lazy record values: (head function, snapshot, the bank's record values, tail values)
_Lazy = tuple[Callable[[SignalSnapshot, "Sequence[Any] | None"], list[Any]], SignalSnapshot, "Sequence[Any] | None",
              Sequence[Any]]

_NAN = math.nan
_OK = SignalStatus.OK
_NONE = Reason.NONE
_INVALID = Reason.SIGNAL_INVALID
_NOT_MAPPED = SignalStatus.NOT_MAPPED
_TIMEOUT_LIKE = frozenset({SignalStatus.NOT_MAPPED, SignalStatus.MISSING, SignalStatus.TIMEOUT})
_MIN_MONITOR_SPEED_MPS = 1.0
_MARGIN_CLAMP = 3.0
_PA_PER_BAR = 1e5

#: (name, canonical index) of the flags that must be usable when mapped
_SAFETY_FLAGS = tuple((n, CANONICAL_INDEX[n]) for n in ("esc_active", "abs_active", "tcs_active", "brake_pedal"))
_SIGNAL_NAMES = tuple(CANONICAL_SIGNALS)
_EST_FIELDS = tuple(f.name for f in fields(Estimates))
_EST_NANS = (_NAN,) * len(_EST_FIELDS)
_STATUS_VALUE = operator.attrgetter("_value_")
assert _SIGNAL_NAMES == CANONICAL_NAMES  # the record's signal part reads SignalSnapshot.canonical()




_REQUEST_VALUES = ("requested_torque", "requested_bias", "requested_front_torque", "requested_rear_torque")
_INTERVENTION_FLAGS = ("esc_active", "abs_active", "tcs_active")
_BRAKING_VALUES = ("brake_pressure_master", "brake_pressure_fl", "brake_pressure_fr", "brake_pressure_front",
                   "brake_pedal")
_PICK_REQUEST = operator.itemgetter(*(CANONICAL_INDEX[n] for n in _REQUEST_VALUES))
_PICK_INTERVENTION = operator.itemgetter(*(CANONICAL_INDEX[n] for n in _INTERVENTION_FLAGS))
_PICK_BRAKING = operator.itemgetter(*(CANONICAL_INDEX[n] for n in _BRAKING_VALUES))
#: the frames the friction estimator's inputs come from: the rear wheel speeds (its kinematics) and the rear
#: brake pressures (the rear axle's force, the one that nears its peak), per wheel or per axle
_PICK_KINEMATICS_FRAMES = operator.itemgetter(*(CANONICAL_INDEX[n] for n in ("wheel_speed_rl", "wheel_speed_rr")))
_PICK_FORCE_FRAMES = operator.itemgetter(*(CANONICAL_INDEX[n] for n in ("brake_pressure_rl", "brake_pressure_rr",
                                                                        "brake_pressure_rear")))


def _alternatives(*groups: tuple[str, ...]) -> tuple[tuple[int, ...], ...]:
    """Alternative groups of signal names as canonical indices (for _any_of)."""
    return tuple(tuple(CANONICAL_INDEX[n] for n in g) for g in groups)


_SIDESLIP_GROUP = _alternatives(("sideslip_angle",), ("lateral_velocity",))
_REQUEST_GROUP = _alternatives(("requested_torque", "requested_bias"),
                               ("requested_front_torque", "requested_rear_torque"))


def signal_reason(sv: SignalValue) -> Reason:
    """NONE for a usable signal, else SIGNAL_TIMEOUT (never received, timed
    out, not mapped) or SIGNAL_INVALID (counter, CRC, length, range, invalid
    flag, or an OK status carrying a non-finite value)."""
    st = sv.status
    if st is _OK:
        return Reason.NONE if math.isfinite(sv.value) else Reason.SIGNAL_INVALID
    return Reason.SIGNAL_TIMEOUT if st in _TIMEOUT_LIKE else Reason.SIGNAL_INVALID


def _worst(a: Reason, b: Reason) -> Reason:
    """Combine two signal reasons: invalid beats timeout beats none."""
    if a is _INVALID or b is _INVALID:
        return _INVALID
    if a is _NONE:
        return b
    return a


def _any_of(u: list[float], svs: list[SignalValue], alternatives: tuple[tuple[int, ...], ...]) -> Reason:
    """NONE when every signal of at least one alternative (canonical
    indices) is usable, else the worst reason over all of them; ``u`` and
    ``svs``: SignalSnapshot.usable_values() and canonical()."""
    worst = _NONE
    for group in alternatives:
        r = _NONE
        for i in group:
            x = u[i]
            if x - x == 0.0:  # OK and finite
                continue
            r = _worst(r, signal_reason(svs[i]))
        if r is _NONE:
            return _NONE
        worst = _worst(worst, r) if worst is not _NONE else r
    return worst


class Decision:
    """One cycle's output (module doc).

    ``values`` holds the record's values in the order of ``fields``
    (:attr:`Pipeline.record_fields`); ``record``, the same as a dict. Both
    are built on first access from what the cycle captured (its snapshot,
    its estimates and the monitor/decision values, copied in the cycle):
    most cycles of the daemon never read them."""

    __slots__ = ("time", "command", "state", "reason", "margin", "active_time_s", "fields", "_values", "_lazy",
                 "_record")

    def __init__(self, time: float, command: Command, state: State, reason: Reason, margin: float,
                 active_time_s: float, record: Record | None = None, *, values: list[Any] | None = None,
                 fields: tuple[str, ...] = (), lazy: _Lazy | None = None):
        self.time = time  #: cycle time [s]
        self.command = command
        self.state = state
        self.reason = reason
        self.margin = margin  #: smallest gating margin [-], -1 when unknown, clamped to [-3, 3]
        self.active_time_s = active_time_s  #: time since ACTIVATE began [s], 0 when not ACTIVE
        self._lazy: _Lazy | None = None
        self._record: Record | None
        self._values: list[Any] | None
        if record is not None:
            self._record = record
            self.fields = tuple(record)
            self._values = list(record.values())
        else:
            self._record = None
            self.fields = fields
            if values is None and lazy is not None:
                self._values = None
                self._lazy = lazy  # (head function, snapshot, estimates, tail values)
            else:
                self._values = values if values is not None else []

    @property
    def values(self) -> list[Any]:
        """The record's values in ``fields`` order."""
        vals = self._values
        if vals is None:
            assert self._lazy is not None  # values or the lazy record, set by __init__
            head, snap, e, tail = self._lazy
            vals = head(snap, e)
            vals += tail
            self._values, self._lazy = vals, None
        return vals

    @property
    def record(self) -> Record:
        """Flat dict of every input, estimate, monitor value and the decision (module doc)."""
        rec = self._record
        if rec is None:
            rec = self._record = dict(zip(self.fields, self.values))
        return rec

    def __repr__(self) -> str:
        return (f"Decision(time={self.time!r}, command={self.command!r}, state={self.state!r}, "
                f"reason={self.reason!r}, margin={self.margin!r}, active_time_s={self.active_time_s!r})")


class Pipeline:
    """Signals in, decision out (module doc)."""

    def __init__(
        self,
        vehicle: VehicleParams,
        driveline: DrivelineParams,
        brakes: BrakeParams,
        front_tire: TireModel,
        rear_tire: TireModel,
        estimators: EstimatorConfig,
        monitors: MonitorsConfig,
        activation: ActivationConfig,
        region_lookup: RegionLookupLike | None,
    ):
        self._parts = (vehicle, driveline, brakes, front_tire, rear_tire)
        self.vehicle = vehicle
        self.estimator_cfg = estimators
        self.monitors_cfg = monitors
        self.activation_cfg = activation
        self.bank = EstimatorBank(vehicle, driveline, brakes, front_tire, rear_tire, estimators,
                                  activation.default_friction)
        self.lookup = LookupMonitor(region_lookup)
        table = None
        if monitors.rear_slip.limit_mode == "tire_peak":
            table = peak_slip_table(rear_tire, vehicle.static_axle_loads_n()[1])
        self.rear_slip = RearSlipMonitor(monitors.rear_slip, vehicle.lr_m, table)
        self.envelope = EnvelopeMonitor(monitors.envelope, vehicle)
        self.phase_plane = BetaPhasePlaneMonitor(monitors.beta_phase_plane)
        self.plausibility = PlausibilityMonitor(monitors.plausibility, vehicle.wheel_radius_m, brakes.gain_rear_nm_per_bar)
        self.friction = TireFrictionEstimator(vehicle, front_tire, rear_tire, estimators.friction)
        self.belief = FrictionBelief(estimators.friction)
        self.utilization = UtilizationMonitor(monitors.utilization)
        self.state_machine = ActivationStateMachine(
            activation, envelope_gates=monitors.envelope.gates, phase_plane_gates=monitors.beta_phase_plane.gates,
            utilization_gates=monitors.utilization.gates,
        )
        if estimators.propulsion_source == "engine":
            self._propulsion_groups = (_alternatives(("engine_torque", "gear"), ("engine_torque", "engine_speed")),)
        else:
            self._propulsion_groups = (_alternatives(("front_axle_torque",)),)
        #: per axle: (its alternatives, those of the axle's own pressures: all but the master cylinder's)
        self._brake_groups = tuple((alts, alts[:-1]) for alts in (
            _alternatives(("brake_pressure_fl", "brake_pressure_fr"), ("brake_pressure_front",),
                          ("brake_pressure_master",)),
            _alternatives(("brake_pressure_rl", "brake_pressure_rr"), ("brake_pressure_rear",),
                          ("brake_pressure_master",)),
        ))
        self._measured_sideslip = estimators.sideslip_source == "measured"
        self._required = tuple(CANONICAL_INDEX[n] for n in REQUIRED_SIGNALS)
        #: the required signals and the first alternative of every propulsion and brake group: when all
        #: are usable, signal_health's required and group checks find nothing (its short cut)
        first = (*self._required, *(i for alts in self._propulsion_groups for i in alts[0]),
                 *(i for _, axle in self._brake_groups for i in axle[0]))
        self._pick_first = operator.itemgetter(*first, first[0])  # two or more indices: always a tuple
        self._hard_brake_pa = activation.hard_brake_pressure_bar * _PA_PER_BAR
        self.record_fields: tuple[str, ...] = self._record_template()
        self.last_error: str = ""
        self._cell_seen: tuple[Any, ...] | None = None  #: the last lookup cell and its text in the record
        self._cell_text = ""
        self._front_baseline_nm = 0.0  #: the driver's front net torque before the excitation [Nm]

    def reset(self) -> None:
        """Forget all state (estimators, monitors, state machine: back to
        INIT), keeping the configuration and the precomputed tables; e.g.
        between two replayed logs."""
        vehicle, driveline, brakes, front, rear = self._parts
        self.bank = EstimatorBank(vehicle, driveline, brakes, front, rear, self.estimator_cfg,
                                  self.activation_cfg.default_friction)
        self.lookup = LookupMonitor(self.lookup.lookup)
        self.rear_slip = RearSlipMonitor(self.monitors_cfg.rear_slip, vehicle.lr_m, self.rear_slip.table)
        self.envelope = EnvelopeMonitor(self.monitors_cfg.envelope, vehicle)
        self.phase_plane = BetaPhasePlaneMonitor(self.monitors_cfg.beta_phase_plane)
        self.plausibility = PlausibilityMonitor(self.monitors_cfg.plausibility, vehicle.wheel_radius_m,
                                                brakes.gain_rear_nm_per_bar)
        self.friction.reset()
        self.belief = FrictionBelief(self.estimator_cfg.friction)
        self.utilization = UtilizationMonitor(self.monitors_cfg.utilization)
        self.state_machine = ActivationStateMachine(
            self.activation_cfg, envelope_gates=self.monitors_cfg.envelope.gates,
            phase_plane_gates=self.monitors_cfg.beta_phase_plane.gates,
            utilization_gates=self.monitors_cfg.utilization.gates,
        )
        self.last_error = ""
        self._front_baseline_nm = 0.0

    @classmethod
    def from_config(cls, cfg: StabmonConfig, region_lookup: RegionLookupLike | None, *, config_dir: str | None = None) -> Pipeline:
        """Build from the root config (monitor.config.model.StabmonConfig):
        its vehicle, driveline, brakes, tires, estimators, monitors and
        activation sections; tire files resolve against ``config_dir``
        (default: the config file's directory)."""
        from monitor.tires.factory import axle_tire_models

        source = getattr(cfg, "source", None)  # a config built in code has none
        if config_dir is None and source:
            config_dir = os.path.dirname(os.path.abspath(source))
        front, rear = axle_tire_models(cfg.tires, cfg.vehicle, config_dir=config_dir)
        return cls(cfg.vehicle, cfg.driveline, cfg.brakes, front, rear, cfg.estimators, cfg.monitors,
                   cfg.activation, region_lookup)

    # ------------------------------------------------------------- health
    def signal_health(self, snap: SignalSnapshot) -> Reason:
        """NONE when every required signal is usable, else the reason (module doc, step 1)."""
        u = snap.usable_values()  # a usable signal's value is finite, else NaN or inf
        worst = _NONE
        total = sum(self._pick_first(u))  # finite only when each of them is: then all below give NONE
        if total - total != 0.0:
            svs = snap.canonical()
            for i in self._required:
                x = u[i]
                if x - x != 0.0:
                    worst = _worst(worst, signal_reason(svs[i]))
            for alts in self._propulsion_groups:
                worst = _worst(worst, _any_of(u, svs, alts))
            for alts, axle in self._brake_groups:
                # the master-cylinder pressure stands in only for an axle with no pressure of its own mapped:
                # it shows the driver's pedal, not an excitation's braking of that axle; an axle
                # pressure that is usable is mapped, so the examination of the rest waits for a first failure
                r = _any_of(u, svs, axle)
                if r is not _NONE:
                    own = tuple(g for g in axle if any(svs[i].status is not _NOT_MAPPED for i in g))
                    r = _any_of(u, svs, own or alts)
                worst = _worst(worst, r)
        for name, i in _SAFETY_FLAGS:
            # a flag the snapshot carries is mapped: it must be usable, whatever its status says
            # (a carried flag reporting NOT_MAPPED is unknown, hence unsafe); absent flags are not configured
            x = u[i]
            if x - x != 0.0 and name in snap:
                worst = _worst(worst, signal_reason(snap.canonical()[i]))
        if self._measured_sideslip:
            worst = _worst(worst, _any_of(u, snap.canonical(), _SIDESLIP_GROUP))
        return worst

    @staticmethod
    def request_state(snap: SignalSnapshot) -> tuple[bool, Reason]:
        """(requested, fault of the request signals). Without a mapped
        request signal nothing is ever requested (and nothing is wrong)."""
        sv = snap["excitation_request"]
        if sv.status is _NOT_MAPPED:
            return False, Reason.NONE
        fault = signal_reason(sv)
        act = snap["excitation_active"]
        if act.status is not _NOT_MAPPED:
            fault = _worst(fault, signal_reason(act))
        requested = fault is Reason.NONE and sv.value >= 0.5
        if requested:
            fault = _any_of(snap.usable_values(), snap.canonical(), _REQUEST_GROUP)
            if fault is Reason.NONE:
                t, bf = excitation_from_request(snap.value("requested_torque"), snap.value("requested_bias"),
                                                snap.value("requested_front_torque"), snap.value("requested_rear_torque"))
                if not (t >= 0.0 and 0.0 <= bf <= 1.0):
                    fault = Reason.SIGNAL_INVALID
        return requested and fault is Reason.NONE, fault

    def _driver_braking(self, snap: SignalSnapshot) -> bool:
        """Hard braking: master-cylinder pressure (else the front brake
        pressure) above the threshold; with no pressure to judge, the brake pedal."""
        pm, pl, pr, p_front, pedal = _PICK_BRAKING(snap.usable_values())
        if pm == pm:
            return bool(pm > self._hard_brake_pa)
        pf = 0.5 * (pl + pr) if (pl == pl and pr == pr) else p_front
        if pf == pf:
            return bool(pf > self._hard_brake_pa)
        return bool(pedal >= 0.5)  # an unusable pedal (NaN) is not pressed

    @staticmethod
    def _intervention(snap: SignalSnapshot) -> bool:
        esc, abs_, tcs = _PICK_INTERVENTION(snap.usable_values())
        return bool(esc >= 0.5 or abs_ >= 0.5 or tcs >= 0.5)  # an unusable flag (NaN) is not set

    # -------------------------------------------------------------- cycle
    def step(self, snap: SignalSnapshot) -> Decision:
        """One cycle: never raises (module doc)."""
        try:
            return self._step(snap)
        except Exception as exc:  # noqa: BLE001 - fail-safe boundary
            try:
                t = float(snap.time)
            except Exception:  # noqa: BLE001 - not even a snapshot
                t = _NAN
            return self.fail_safe(t, f"{type(exc).__name__}: {exc}", snap)

    def _step(self, snap: SignalSnapshot) -> Decision:
        t = snap.time
        sm = self.state_machine
        prev_state = sm.state
        signal_fault = self.signal_health(snap)
        requested, request_fault = self.request_state(snap)
        e = self.bank.update(snap, self.belief.mu)  # the observer with last cycle's believed friction

        act = snap["excitation_active"]
        flag = act.status is _OK and act.value >= 0.5
        # the rear brake torque counts as excitation while the front axle drives (state machine doc)
        rear_exc = e.brake_torque_rear_nm if e.front_net_torque_nm > 0.0 and e.brake_torque_rear_nm > 0.0 else 0.0
        started = flag or (prev_state is State.ACTIVE and act.status is _NOT_MAPPED) or (
            rear_exc >= self.activation_cfg.unpermitted_rear_torque_nm)

        # -- friction the tires show (its point estimate while the excitation runs), and the friction
        # judged with
        tf = self.friction.update(t, e, started, *self._frame_times(snap))
        mu, mismatch = self.belief.update(t, e.mu, tf)

        # -- monitors
        vx = e.vx_mps
        vx_m = vx if vx > _MIN_MONITOR_SPEED_MPS else (_MIN_MONITOR_SPEED_MPS if vx == vx else _NAN)
        beta, r = e.beta_rad, e.yaw_rate_radps
        T_req, bf_req = excitation_from_request(*_PICK_REQUEST(snap.usable_values()))
        # T and b_f are the torques the excitation adds: the front net torque
        # counts above the driver's own, latched in the last cycle before the excitation ran
        front = e.front_net_torque_nm
        if not started and front == front:
            self._front_baseline_nm = front
        T, bf = excitation_from_axle_torques(front - self._front_baseline_nm, e.brake_torque_rear_nm)
        torque_source = "estimated"
        if T_req == T_req and (not started or not T >= T_req):
            # before the excitation runs, and while it ramps up (estimated T
            # below the request), the requested excitation is the one to check
            T, bf, torque_source = T_req, bf_req, "request"
        lk = self.lookup
        lk.update(mu, vx, e.steering_wheel_angle_rad, T, bf, beta, r)
        rs = self.rear_slip
        rs.update(beta, r, vx_m, mu, e.fx_rear_n, e.fz_rear_n)
        env = self.envelope
        env.update(beta, r, vx_m, mu, e.fz_rear_n, e.fx_rear_n)
        pp = self.phase_plane
        pp.update(beta, e.beta_dot_radps, mu)
        um = self.utilization
        um.update(t, e.fx_front_n, e.fy_front_n, e.fz_front_n, e.fx_rear_n, e.fy_rear_n, e.fz_rear_n, mu)

        # -- numerical trouble with healthy signals is an internal error
        if signal_fault is Reason.NONE and not self._estimates_finite(e):
            signal_fault = Reason.INTERNAL_ERROR
        # -- signals contradicting each other count as invalid (monitor.monitors.plausibility)
        if not self.plausibility.update(snap, vx, e.yaw_accel_radps2) and signal_fault is Reason.NONE:
            signal_fault = Reason.IMPLAUSIBLE_SIGNAL

        c = CycleConditions(
            time=t,
            signal_fault=signal_fault,
            request=requested,
            request_fault=request_fault,
            speed_mps=vx,
            steering_angle_rad=e.steering_wheel_angle_rad,
            steering_rate_radps=e.steering_wheel_rate_radps,
            yaw_rate_radps=r,
            intervention=self._intervention(snap),
            driver_braking=self._driver_braking(snap),
            rear_slip_ratio=e.rear_slip_ratio_min,
            lookup_in_table=lk.in_table,
            lookup_stable=lk.stable,
            lookup_margin=lk.margin,
            lookup_input_side=lk.input_side,
            rear_slip_tripped=rs.tripped,
            envelope_slip_ok=env.slip_ok,
            envelope_yaw_ok=env.yaw_ok,
            phase_plane_ok=pp.ok,
            excitation_flag=flag,
            excitation_rear_torque_nm=rear_exc,
            friction_mismatch=mismatch,
            utilization_tripped=um.tripped,
        )
        res = sm.step(c)
        margin = self._margin()
        lk_cell = lk.cell
        if lk_cell != self._cell_seen:  # the cell repeats from cycle to cycle: its text made when it changes
            self._cell_seen, self._cell_text = lk_cell, (str(lk_cell) if lk_cell is not None else "")
        tail = (  # copied now: the monitors change in the next cycle (snapshot and estimates do not)
            int(lk.stable), int(lk.in_table), lk.margin, self._cell_text, lk.reason,
            T, bf, torque_source,
            rs.alpha_r_rad, rs.limit_rad, rs.peak_rad, rs.utilization_x, rs.margin, int(rs.tripped),
            env.alpha_r_rad, env.alpha_lim_rad, env.r_max_radps, int(env.slip_ok), int(env.yaw_ok), env.margin,
            pp.index, int(pp.ok), pp.margin, pp.b1_s, pp.b2,
            tf.mu, tf.sigma, int(tf.valid), tf.mu_any, tf.lower_bound, tf.lower_bound_front, tf.lower_bound_rear,
            tf.mu_front, tf.mu_rear, tf.mu_fit, tf.sigma_fit, mu, int(mismatch),
            um.front, um.rear, um.margin_front, um.margin_rear, int(um.tripped),
            int(res.rear_locked), int(c.intervention), int(c.driver_braking),
            int(res.excitation_applied), int(res.unpermitted), "|".join(r._name_ for r in res.conditions),
            int(requested), request_fault._name_, signal_fault._name_,
            res.previous_state._name_, res.command._name_, res.state._name_,
            res.reason._name_, margin, res.active_time_s, "",
        )
        return Decision(t, res.command, res.state, res.reason, margin, res.active_time_s,
                        fields=self.record_fields, lazy=(self._record_head, snap, self.bank.record_values, tail))

    @staticmethod
    def _frame_times(snap: SignalSnapshot) -> tuple[float, float]:
        """(kinematics, force) frame times [s] for the friction estimator: the
        newest usable rear wheel speed's and rear brake pressure's receive
        times, NaN when none is usable."""
        sts, times = snap.statuses(), snap.timestamps()
        t_kin = t_force = _NAN
        for st, ts in zip(_PICK_KINEMATICS_FRAMES(sts), _PICK_KINEMATICS_FRAMES(times)):
            if st is _OK and not ts <= t_kin:
                t_kin = ts
        for st, ts in zip(_PICK_FORCE_FRAMES(sts), _PICK_FORCE_FRAMES(times)):
            if st is _OK and not ts <= t_force:
                t_force = ts
        return t_kin, t_force

    @staticmethod
    def _estimates_finite(e: Estimates) -> bool:
        isf = math.isfinite
        return (
            isf(e.vx_mps) and isf(e.beta_rad) and isf(e.beta_dot_radps) and isf(e.mu)
            and isf(e.fx_front_n) and isf(e.fx_rear_n) and isf(e.fy_front_n) and isf(e.fy_rear_n)
            and isf(e.fz_front_n) and isf(e.fz_rear_n) and isf(e.slip_rl) and isf(e.slip_rr)
            and isf(e.steering_wheel_rate_radps) and isf(e.yaw_rate_radps)
        )

    def _margin(self) -> float:
        sm = self.state_machine
        ms = []
        if sm.lookup_gates:
            ms.append(self.lookup.margin)
        if sm.rear_slip_gates:
            ms.append(self.rear_slip.margin)
        if sm.envelope_gates:
            ms.append(self.envelope.margin)
        if sm.phase_plane_gates:
            ms.append(self.phase_plane.margin)
        if sm.utilization_gates:
            ms.append(self.utilization.margin_rear)
        if not ms:
            return -1.0
        m = min(ms)
        for x in ms:
            if x != x:
                return -1.0
        return max(-_MARGIN_CLAMP, min(_MARGIN_CLAMP, m))

    # ------------------------------------------------------------- record
    def _record_template(self) -> tuple[str, ...]:
        keys = ["time"]
        for n in _SIGNAL_NAMES:
            keys += [n, n + "_status"]
        keys += list(_EST_FIELDS)
        keys += [
            "lookup_stable", "lookup_in_table", "lookup_margin", "lookup_cell", "lookup_reason",
            "lookup_torque_nm", "lookup_bias_front", "lookup_torque_source",
            "rear_slip_alpha_rad", "rear_slip_limit_rad", "rear_slip_peak_rad", "rear_slip_utilization_x",
            "rear_slip_margin", "rear_slip_tripped",
            "envelope_alpha_r_rad", "envelope_alpha_lim_rad", "envelope_r_max_radps", "envelope_slip_ok",
            "envelope_yaw_ok", "envelope_margin",
            "phase_plane_index", "phase_plane_ok", "phase_plane_margin", "phase_plane_b1_s", "phase_plane_b2",
            "mu_tires", "mu_tires_sigma", "mu_tires_valid", "mu_tires_any", "mu_lower_bound", "mu_lower_front",
            "mu_lower_rear", "mu_tires_front_cycle", "mu_tires_rear_cycle", "mu_tires_fit", "mu_tires_fit_sigma",
            "mu_believed", "friction_mismatch",
            "utilization_front_believed", "utilization_rear_believed", "utilization_margin_front",
            "utilization_margin_rear", "utilization_tripped",
            "rear_locked", "intervention", "driver_braking",
            "excitation_applied", "unpermitted", "abort_conditions", "request", "request_fault", "signal_fault",
            "previous_state", "command", "state", "reason", "margin", "active_time_s", "error",
        ]
        return tuple(keys)

    def _record(self, snap: SignalSnapshot, est: Sequence[Any] | None) -> Record:
        """The record's leading part (time, signals with statuses, estimates)."""
        return dict(zip(self.record_fields, self._record_head(snap, est)))

    @staticmethod
    def _record_head(snap: SignalSnapshot, est: Sequence[Any] | None) -> list[Any]:
        """Values of the record's leading fields, in template order: time,
        (signal value or NaN, status value) per canonical signal, estimates
        (``est``: EstimatorBank.record_values, all NaN when None)."""
        vals: list[Any] = [snap.time]
        sts = snap.statuses()  # _SIGNAL_NAMES is the canonical order
        pairs: list[Any] = [None] * (2 * len(sts))  # value, status value, per signal
        pairs[0::2] = snap.usable_values()
        pairs[1::2] = map(_STATUS_VALUE, sts)
        vals += pairs
        vals.extend(_EST_NANS if est is None else est)
        return vals

    def fail_safe(self, t: float, error: str, snap: SignalSnapshot | None = None) -> Decision:
        """The decision of a cycle at ``t`` [s] that could not be decided (an
        exception in the cycle, the decoder's or this pipeline's, or a cycle
        decided too late; ``error`` says which): the state machine's
        fail-safe exit (ABORT when ACTIVE or within an abort's hold-off, else
        INHIBIT; -> FAULT, reason internal_error), margin unknown (-1). Its
        record carries ``snap``'s signals when they can be read."""
        self.last_error = error
        res = self.state_machine.force_fault(t, Reason.INTERNAL_ERROR)
        rec: Record = dict.fromkeys(self.record_fields, _NAN)
        try:
            rec.update(self._record(snap, None) if snap is not None else {"time": t})
        except Exception:  # noqa: BLE001 - a snapshot that cannot be read: its signals stay NaN
            rec["time"] = t
        rec.update(command=res.command.name, state=res.state.name, reason=res.reason.name,
                   previous_state=res.previous_state.name, signal_fault=Reason.INTERNAL_ERROR.name,
                   margin=-1.0, active_time_s=0.0, error=error)
        return Decision(t, res.command, res.state, res.reason, -1.0, 0.0, rec)
