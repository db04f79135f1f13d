"""Activation / abort state machine (patent fig. 1.8 block H).

States INIT -> STANDBY <-> ARMED -> ACTIVE -> ABORTED / FAULT; one command
(INHIBIT / ACTIVATE / ABORT) and one reason every cycle.

* INIT: start-up. Leaves for STANDBY once every required signal has been
  fresh and valid for ``fault_clear_s``.
* STANDBY: healthy, but an ACTIVATE precondition fails: INHIBIT with the
  failing precondition as reason.
* ARMED: healthy and every precondition but the request holds: INHIBIT,
  reason none. With a request, the region gate (the requested excitation's
  region contains the state with at least ``required_margin``) decides:
  ACTIVATE (-> ACTIVE) once the request has passed every gate in
  ``activate_debounce_cycles`` consecutive cycles (INHIBIT, reason none,
  before that), or INHIBIT with outside_region / no_region. One cycle's
  answer is not a permission: signal noise moves the inputs across a grid
  line of the region table, and a cell that touches a condition without a
  stable equilibrium one cycle and not the next would otherwise give
  ACTIVATE and then ABORT. After an excitation the request must drop once
  before the next ACTIVATE (``require_request_release``).
* ACTIVE: ACTIVATE every cycle while nothing aborts; the request dropping
  ends the excitation normally (INHIBIT, none), unless an abort condition of
  the car holds in that cycle (no region for the ramp-down's inputs and the
  maximum duration do not count then: nothing more is permitted). Any abort condition gives
  ABORT in the same cycle with its reason and -> ABORTED (or -> FAULT for a
  signal or numerical fault).
* ABORTED: ABORT with the latched reason for ``holdoff_s``, then STANDBY.
* FAULT: a required signal is not fresh/valid or an estimate is not a
  number. Leaves (for STANDBY) only after ``fault_clear_s`` of fresh valid
  signals and, after an abort, the hold-off; sends ABORT while the hold-off
  of an abort runs, INHIBIT otherwise.

"During an excitation" means whenever the bus shows excitation torque
applied, whether or not the monitor permitted it: the controller's
``excitation_active`` flag, or the estimated rear brake torque while the
front axle drives at or above ``unpermitted_rear_torque_nm`` for
``unpermitted_detect_time_s``. An excitation applied outside ACTIVE (and
outside ``unpermitted_grace_s`` after ACTIVE ended, the controller's
ramp-off) is unpermitted: ABORT with reason unpermitted_excitation every
cycle for as long as it lasts (state ABORTED, or FAULT with the signal
fault when signals are broken), then the usual hold-off from its last
cycle. The abort conditions that hold meanwhile (rear lock, region, rear
slip, ...) are still evaluated and reported in
:attr:`StepResult.conditions`.

Abort conditions while ACTIVE, first match wins: signal fault; request
signal fault; ESC/ABS/TCS; driver (hard braking, fast steering); rear wheel
lock (slip ratio below ``rear_lock_slip`` for ``rear_lock_time_s``); the
lookup monitor (the state outside the inputs' region by more than
``debounce_margin``: at once; outside by less, no region for the inputs, or
a corner of their cell without a stable equilibrium: after
``abort_debounce_cycles`` consecutive cycles, since an input crossing a grid
line for one cycle is noise, not a state leaving its region; reason
friction_mismatch instead when the region is the one of the lower friction
the tires show); the rear slip monitor; the utilization monitor; gating
comparison monitors; the maximum duration. Which monitors gate is
``fusion`` (either / lookup / rear_slip) plus the utilization and
comparison monitors' ``gates`` flags.

Every comparison is written so that NaN fails it: unknown means unsafe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from monitor.activation.codes import Command, Reason, State
from monitor.activation.config import ActivationConfig
from monitor.regions.region import SD_SCALE

_NAN = math.nan
_EPS_T = 1e-9  # time comparisons tolerate float round-off of summed cycle times
#: abort conditions that do not turn the normal end of an excitation (request dropped) into an ABORT
_MOOT_AT_END = frozenset({Reason.NO_REGION, Reason.MAX_DURATION})


@dataclass(slots=True)
class CycleConditions:
    """What the state machine needs from one cycle (SI units)."""

    time: float  #: cycle time [s]
    signal_fault: Reason = Reason.NONE  #: NONE, SIGNAL_TIMEOUT, SIGNAL_INVALID or INTERNAL_ERROR
    request: bool = False  #: an excitation is requested (request signals valid and set)
    request_fault: Reason = Reason.NONE  #: NONE or the request signals' fault
    speed_mps: float = _NAN  #: estimated vx
    steering_angle_rad: float = _NAN  #: steering-wheel angle
    steering_rate_radps: float = _NAN  #: steering-wheel rate
    yaw_rate_radps: float = _NAN
    intervention: bool = True  #: ESC / ABS / TCS active (or its state unknown)
    driver_braking: bool = True  #: hard braking / brake pedal
    rear_slip_ratio: float = _NAN  #: the lower of the two rear wheels' slip ratios
    lookup_in_table: bool = False  #: the lookup found a region for the inputs
    lookup_stable: bool = False  #: (beta, r) inside it
    lookup_margin: float = _NAN  #: its signed normalized margin
    lookup_input_side: bool = False  #: not stable because of the inputs' cell (no region, an empty corner)
    rear_slip_tripped: bool = True
    envelope_slip_ok: bool = False
    envelope_yaw_ok: bool = False
    phase_plane_ok: bool = False
    excitation_flag: bool = False  #: the controller reports excitation torque applied (excitation_active)
    excitation_rear_torque_nm: float = 0.0  #: estimated rear brake torque while the front axle drives [Nm], else 0
    friction_mismatch: bool = False  #: the tires show less friction than the bus estimate (judged with the lower)
    utilization_tripped: bool = True  #: the rear axle's utilization stayed above its limit


@dataclass(slots=True)
class StepResult:
    command: Command
    state: State
    reason: Reason
    previous_state: State
    active_time_s: float  #: time since ACTIVATE began, 0 when not ACTIVE [s]
    rear_locked: bool
    excitation_applied: bool = False  #: the bus shows an excitation applied (module doc)
    unpermitted: bool = False  #: ... and the monitor had not permitted it
    conditions: tuple[Reason, ...] = ()  #: every abort condition that held, in priority order (ACTIVE or unpermitted)


class ActivationStateMachine:
    """The state machine of the module doc; ``step(conditions) -> StepResult``."""

    def __init__(self, cfg: ActivationConfig, envelope_gates: bool = False, phase_plane_gates: bool = False,
                 utilization_gates: bool = False):
        self.cfg = cfg
        self.utilization_gates = utilization_gates
        self.lookup_gates = cfg.fusion in ("either", "lookup")
        # the lookup's margins are fixed point, rounded down to 1 / SD_SCALE: a
        # state exactly required_margin inside reads a hair less, so the
        # requirement is rounded down to the same resolution (0.05 is then one
        # state cell, not one cell and one fixed-point step)
        self.margin_needed = math.floor(cfg.required_margin * SD_SCALE) / SD_SCALE
        # likewise a state exactly debounce_margin outside reads one step beyond it: "outside by more
        # than debounce_margin" starts below the fixed-point value of -debounce_margin
        self.far_margin = math.floor(-cfg.debounce_margin * SD_SCALE) / SD_SCALE
        self.rear_slip_gates = cfg.fusion in ("either", "rear_slip")
        self.envelope_gates = envelope_gates
        self.phase_plane_gates = phase_plane_gates
        self.v_min = cfg.speed_min_kmh / 3.6
        self.v_max = cfg.speed_max_kmh / 3.6
        self.max_steer = math.radians(cfg.max_steering_angle_deg)
        self.max_steer_rate = math.radians(cfg.max_steering_rate_degps)
        self.max_yaw = math.radians(cfg.max_yaw_rate_degps)
        self.state = State.INIT
        self.fault_reason = Reason.NONE
        self.abort_reason = Reason.NONE
        self.abort_time = -math.inf
        self.active_since = _NAN
        self.good_since = _NAN
        self.lock_since = _NAN
        self.outside_cycles = 0
        self.permit_cycles = 0  #: consecutive cycles the request has passed every gate (ARMED)
        self._permit_before = 0
        self.request_released = True
        self.applied_since = _NAN  #: first cycle of the current estimated-torque excitation signature
        self.permitted_until = -math.inf  #: last cycle in ACTIVE [s]

    # -- helpers -----------------------------------------------------------
    def _rear_locked(self, c: CycleConditions) -> bool:
        if c.rear_slip_ratio < self.cfg.rear_lock_slip:
            if self.lock_since != self.lock_since:
                self.lock_since = c.time
            return c.time - self.lock_since >= self.cfg.rear_lock_time_s - _EPS_T
        self.lock_since = _NAN
        return False

    def _excitation_applied(self, c: CycleConditions) -> bool:
        """The bus shows an excitation applied (module doc): the flag, or the
        estimated rear torque signature held for the detection time."""
        if c.excitation_rear_torque_nm >= self.cfg.unpermitted_rear_torque_nm:
            if self.applied_since != self.applied_since:
                self.applied_since = c.time
            estimated = c.time - self.applied_since >= self.cfg.unpermitted_detect_time_s - _EPS_T
        else:
            self.applied_since = _NAN
            estimated = False
        return c.excitation_flag or estimated

    def _in_holdoff(self, t: float) -> bool:
        return t - self.abort_time < self.cfg.holdoff_s - _EPS_T

    def _comparison_reason(self, c: CycleConditions) -> Reason:
        if self.envelope_gates:
            if not c.envelope_slip_ok:
                return Reason.REAR_SLIP_LIMIT
            if not c.envelope_yaw_ok:
                return Reason.OUTSIDE_REGION
        if self.phase_plane_gates and not c.phase_plane_ok:
            return Reason.OUTSIDE_REGION
        return Reason.NONE

    def precondition_reason(self, c: CycleConditions, locked: bool) -> Reason:
        """The first failing ACTIVATE precondition other than the request and
        the region, or NONE."""
        if c.intervention:
            return Reason.ESC_ABS_ACTIVE
        if c.driver_braking:
            return Reason.DRIVER_INTERVENTION
        if not (abs(c.steering_angle_rad) <= self.max_steer and abs(c.steering_rate_radps) <= self.max_steer_rate):
            return Reason.DRIVER_INTERVENTION
        if not (self.v_min <= c.speed_mps <= self.v_max):
            return Reason.NO_REGION
        if not abs(c.yaw_rate_radps) <= self.max_yaw:
            return Reason.OUTSIDE_REGION
        if locked:
            return Reason.REAR_WHEEL_LOCK
        if self.rear_slip_gates and c.rear_slip_tripped:
            return Reason.REAR_SLIP_LIMIT
        if self.utilization_gates and c.utilization_tripped:
            return Reason.UTILIZATION_LIMIT
        return self._comparison_reason(c)

    def region_reason(self, c: CycleConditions) -> Reason:
        """The region gate for ACTIVATE: NONE when the lookup does not gate or
        the state is inside with at least the required margin."""
        if not self.lookup_gates:
            return Reason.NONE
        if not (c.lookup_in_table and c.lookup_stable and c.lookup_margin >= self.margin_needed):
            if c.friction_mismatch:
                return Reason.FRICTION_MISMATCH
            return Reason.OUTSIDE_REGION if c.lookup_in_table else Reason.NO_REGION
        return Reason.NONE

    def abort_conditions(self, c: CycleConditions, locked: bool) -> tuple[Reason, ...]:
        """Every abort condition that holds during an excitation, in
        priority order (the first is the abort reason); advances the region
        debounce once per call. The maximum duration counts only while ACTIVE."""
        out: list[Reason] = []
        if c.signal_fault is not Reason.NONE:
            out.append(c.signal_fault)
        if c.request_fault is not Reason.NONE:
            out.append(c.request_fault)
        if c.intervention:
            out.append(Reason.ESC_ABS_ACTIVE)
        if c.driver_braking or not abs(c.steering_rate_radps) <= self.max_steer_rate:
            out.append(Reason.DRIVER_INTERVENTION)
        if locked:
            out.append(Reason.REAR_WHEEL_LOCK)
        if self.lookup_gates:
            if c.lookup_in_table and c.lookup_stable and c.lookup_margin >= 0.0:
                self.outside_cycles = 0
            else:
                self.outside_cycles += 1
                # no debounce when the state is far outside an existing region (it has left it)
                # or the lookup could not answer (unknown inputs, no lookup; a NaN margin is far)
                far = not c.lookup_input_side and not (c.lookup_in_table and c.lookup_margin >= self.far_margin)
                if far or self.outside_cycles >= self.cfg.abort_debounce_cycles:
                    if c.friction_mismatch:
                        out.append(Reason.FRICTION_MISMATCH)
                    else:
                        out.append(Reason.OUTSIDE_REGION if c.lookup_in_table else Reason.NO_REGION)
        if self.rear_slip_gates and c.rear_slip_tripped:
            out.append(Reason.REAR_SLIP_LIMIT)
        if self.utilization_gates and c.utilization_tripped:
            out.append(Reason.UTILIZATION_LIMIT)
        r = self._comparison_reason(c)
        if r is not Reason.NONE:
            out.append(r)
        if self.active_since == self.active_since and not c.time - self.active_since < self.cfg.max_duration_s - _EPS_T:
            out.append(Reason.MAX_DURATION)
        return tuple(out)

    # -- the cycle ---------------------------------------------------------
    def step(self, c: CycleConditions) -> StepResult:
        t = c.time
        prev = self.state
        # the permission count survives only a cycle that passes every gate again (_idle)
        self._permit_before, self.permit_cycles = self.permit_cycles, 0
        locked = self._rear_locked(c)
        healthy = c.signal_fault is Reason.NONE
        if healthy:
            if self.good_since != self.good_since:
                self.good_since = t
        else:
            self.good_since = _NAN
        if not c.request and c.request_fault is Reason.NONE:
            self.request_released = True
        applied = self._excitation_applied(c)

        if prev is State.ACTIVE:
            conds = self.abort_conditions(c, locked)
            if not c.request and c.request_fault is Reason.NONE:
                # the request dropped: the excitation ends and nothing more is permitted, so
                # inputs off the table (the ramp-down's torque estimates) and the duration no
                # longer matter; a condition of the car itself still makes the end an ABORT
                conds = tuple(r for r in conds if r not in _MOOT_AT_END)
            if conds:
                self.permitted_until = t
                res = self._abort(c, prev, conds[0], locked)
                res.excitation_applied, res.conditions = applied, conds
                return res
            if c.request:
                res = self._result(Command.ACTIVATE, State.ACTIVE, Reason.NONE, prev, t, locked)
                res.excitation_applied = applied
                return res
            # the request dropped: a normal end
            self.active_since = _NAN
            self.permitted_until = t
            res = self._idle(c, prev, locked, ended=True)
            res.excitation_applied = applied
            return res

        if applied and not t - self.permitted_until <= self.cfg.unpermitted_grace_s + _EPS_T:
            return self._unpermitted(c, prev, locked)
        res = self._step_idle(c, prev, locked, healthy)
        res.excitation_applied = applied
        return res

    def _step_idle(self, c: CycleConditions, prev: State, locked: bool, healthy: bool) -> StepResult:
        """A cycle outside ACTIVE with no unpermitted excitation."""
        t = c.time

        if prev in (State.INIT, State.FAULT):
            hold = self._in_holdoff(t)
            cmd = Command.ABORT if hold else Command.INHIBIT
            if not healthy:
                # INIT keeps waiting for signals that have not arrived yet;
                # a broken signal (or a fault after start-up) is FAULT
                self.fault_reason = c.signal_fault
                stay_init = prev is State.INIT and c.signal_fault is Reason.SIGNAL_TIMEOUT
                return self._result(cmd, State.INIT if stay_init else State.FAULT, c.signal_fault, prev, t, locked)
            cleared = t - self.good_since >= self.cfg.fault_clear_s - _EPS_T
            if not cleared:
                reason = self.fault_reason if prev is State.FAULT else Reason.NONE
                return self._result(cmd, prev, reason, prev, t, locked)
            if hold:
                return self._result(cmd, prev, self.abort_reason, prev, t, locked)
            self.fault_reason = Reason.NONE
            return self._idle(c, prev, locked)

        # STANDBY, ARMED, ABORTED
        if not healthy:
            self.fault_reason = c.signal_fault
            cmd = Command.ABORT if self._in_holdoff(t) else Command.INHIBIT
            return self._result(cmd, State.FAULT, c.signal_fault, prev, t, locked)
        if prev is State.ABORTED and self._in_holdoff(t):
            return self._result(Command.ABORT, State.ABORTED, self.abort_reason, prev, t, locked)
        return self._idle(c, prev, locked)

    def _idle(self, c: CycleConditions, prev: State, locked: bool, ended: bool = False) -> StepResult:
        """STANDBY / ARMED evaluation (and the ACTIVATE decision)."""
        t = c.time
        if c.signal_fault is not Reason.NONE:  # only reachable from ACTIVE's normal end
            self.fault_reason = c.signal_fault
            return self._result(Command.INHIBIT, State.FAULT, c.signal_fault, prev, t, locked)
        pre = self.precondition_reason(c, locked)
        if pre is not Reason.NONE:
            return self._result(Command.INHIBIT, State.STANDBY, pre, prev, t, locked)
        if c.request_fault is not Reason.NONE:
            return self._result(Command.INHIBIT, State.ARMED, c.request_fault, prev, t, locked)
        if ended or not c.request:
            return self._result(Command.INHIBIT, State.ARMED, Reason.NONE, prev, t, locked)
        if self.cfg.require_request_release and not self.request_released:
            return self._result(Command.INHIBIT, State.ARMED, self.abort_reason, prev, t, locked)
        region = self.region_reason(c)
        if region is not Reason.NONE:
            return self._result(Command.INHIBIT, State.ARMED, region, prev, t, locked)
        self.permit_cycles = self._permit_before + 1
        if self.permit_cycles < self.cfg.activate_debounce_cycles:
            return self._result(Command.INHIBIT, State.ARMED, Reason.NONE, prev, t, locked)
        self.permit_cycles = 0
        self.active_since = t
        self.outside_cycles = 0
        self.request_released = False
        self.abort_reason = Reason.NONE
        return self._result(Command.ACTIVATE, State.ACTIVE, Reason.NONE, prev, t, locked)

    def _unpermitted(self, c: CycleConditions, prev: State, locked: bool) -> StepResult:
        """ABORT for an excitation the monitor had not permitted (module doc):
        ABORTED with unpermitted_excitation (FAULT with the signal fault when
        signals are broken); the hold-off runs from the last such cycle."""
        t = c.time
        conds = self.abort_conditions(c, locked)
        self.abort_time = t
        self.active_since = _NAN
        if c.signal_fault is not Reason.NONE:
            self.fault_reason = self.abort_reason = c.signal_fault
            state = State.FAULT
        else:
            self.abort_reason = Reason.UNPERMITTED_EXCITATION
            cleared = t - self.good_since >= self.cfg.fault_clear_s - _EPS_T
            # INIT and FAULT are left only after fault_clear_s of fresh valid signals, excitation or not
            state = prev if prev in (State.INIT, State.FAULT) and not cleared else State.ABORTED
        res = self._result(Command.ABORT, state, self.abort_reason, prev, t, locked)
        res.excitation_applied, res.unpermitted = True, True
        res.conditions = (Reason.UNPERMITTED_EXCITATION,) + conds
        return res

    def _abort(self, c: CycleConditions, prev: State, reason: Reason, locked: bool) -> StepResult:
        self.abort_reason = reason
        self.abort_time = c.time
        self.active_since = _NAN
        if c.signal_fault is not Reason.NONE:
            self.fault_reason = c.signal_fault
            state = State.FAULT
        else:
            state = State.ABORTED
        return self._result(Command.ABORT, state, reason, prev, c.time, locked)

    def _result(self, cmd: Command, state: State, reason: Reason, prev: State, t: float, locked: bool) -> StepResult:
        self.state = state
        active = t - self.active_since if state is State.ACTIVE else 0.0
        return StepResult(cmd, state, reason, prev, active, locked)

    def force_fault(self, t: float, reason: Reason = Reason.INTERNAL_ERROR) -> StepResult:
        """Fail-safe exit for a cycle that could not be computed: ABORT when
        ACTIVE (or within an abort's hold-off), else INHIBIT; -> FAULT."""
        prev = self.state
        self.good_since = _NAN
        self.fault_reason = reason
        if prev is State.ACTIVE:
            self.abort_reason = reason
            self.abort_time = t
            self.active_since = _NAN
            cmd = Command.ABORT
        else:
            cmd = Command.ABORT if self._in_holdoff(t) else Command.INHIBIT
        self.state = State.FAULT
        return StepResult(cmd, State.FAULT, reason, prev, 0.0, False)
