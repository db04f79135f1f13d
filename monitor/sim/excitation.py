"""The friction estimator's excitation controller as the simulated car runs
it: requests an excitation on the bus, applies it (ramp to T, hold, ramp
off) and, when gated by the monitor, applies it only while the monitor's
command says ACTIVATE and ramps it off at once on anything else.

Open loop (``gated=False``): a recording in which the excitation happens
whatever the monitor says: requested ``request_lead_s`` before the planned
start, applied at the planned start.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from monitor.busio.outputs import Command
from monitor.sim.manoeuvres import ExcitationSchedule

__all__ = ["ExcitationPhase", "ExcitationOutput", "ExcitationController"]


class ExcitationPhase(enum.Enum):
    IDLE = "idle"  #: before the request
    REQUESTING = "requesting"  #: request on the bus, waiting for ACTIVATE
    APPLYING = "applying"  #: following the planned trapezoid
    ABORTING = "aborting"  #: ramping off after ABORT / lost permission
    DONE = "done"  #: finished (or withdrawn), never again in this run


@dataclass(frozen=True)
class ExcitationOutput:
    """What the excitation controller does and says this control period."""

    request: bool  #: ExcitationRequested on the bus
    active: bool  #: ExcitationActive: torque is being applied
    requested_torque: float  #: requested T [Nm] (the plan's full T while requesting)
    bias: float  #: requested b_f [-]
    applied_torque: float  #: T applied now [Nm] (before the actuator lags)
    front_torque: float  #: +b_f T applied [Nm]
    rear_torque: float  #: -(1 - b_f) T applied [Nm]
    phase: ExcitationPhase


class ExcitationController:
    """State machine IDLE -> REQUESTING -> APPLYING -> DONE (or ABORTING ->
    DONE). ``update`` is called once per control period."""

    def __init__(self, schedule: ExcitationSchedule | None, gated: bool, command_timeout_s: float = 0.03):
        self.schedule = schedule
        self.gated = gated
        self.command_timeout = command_timeout_s
        self.phase = ExcitationPhase.IDLE if schedule is not None and schedule.torque_nm > 0 else ExcitationPhase.DONE
        self.level_nm = 0.0
        self.t_request: float | None = None
        self.t_apply: float | None = None
        self.t_end: float | None = None
        self.t_abort: float | None = None
        self.abort_cause: str | None = None

    def update(self, t: float, dt: float, verdict: Command | None, verdict_age_s: float = 0.0) -> ExcitationOutput:
        """Decide for the control period [t, t + dt] [s] given the latest
        monitor verdict and its age [s] at t (None: none received yet); the
        applied torque is the plan's level at the period's end."""
        sch = self.schedule
        if sch is None:  # nothing planned: DONE from the start
            return self._output(ExcitationPhase.DONE, 0.5, 0.0)
        permitted = (not self.gated) or (verdict is Command.ACTIVATE and verdict_age_s <= self.command_timeout)
        ph = self.phase
        if ph is ExcitationPhase.IDLE and t >= sch.request_s - 1e-9:
            self.t_request = t
            ph = ExcitationPhase.REQUESTING
        if ph is ExcitationPhase.REQUESTING:
            if not self.gated:
                if t >= sch.start_s - 1e-9:
                    self.t_apply = t
                    ph = ExcitationPhase.APPLYING
            elif permitted:
                self.t_apply = t
                ph = ExcitationPhase.APPLYING
            elif self.t_request is not None and t - self.t_request >= sch.wait_s - 1e-9:
                ph = ExcitationPhase.DONE
                self.t_end = t
                self.abort_cause = "no ACTIVATE within the wait time"
        if ph is ExcitationPhase.APPLYING:
            t_apply = self.t_apply
            assert t_apply is not None  # set on entering APPLYING
            if not permitted:
                ph = ExcitationPhase.ABORTING
                self.t_abort = t
                self.abort_cause = verdict.name if verdict is not None else "no monitor command"
                if verdict is Command.ACTIVATE:
                    self.abort_cause = "monitor command timed out"
            elif t + dt - t_apply >= sch.duration_s - 1e-9:
                self.level_nm = 0.0
                ph = ExcitationPhase.DONE
                self.t_end = t + dt
            else:
                self.level_nm = sch.level(t + dt - t_apply) * sch.torque_nm
        if ph is ExcitationPhase.ABORTING:
            self.level_nm = max(self.level_nm - sch.torque_nm * dt / sch.abort_ramp_s, 0.0)
            if self.level_nm <= 0.0:
                ph = ExcitationPhase.DONE
                self.t_end = t + dt
        self.phase = ph
        return self._output(ph, sch.bias, sch.torque_nm)

    def _output(self, ph: ExcitationPhase, bias: float, torque_nm: float) -> ExcitationOutput:
        request = ph in (ExcitationPhase.REQUESTING, ExcitationPhase.APPLYING)
        level = self.level_nm
        return ExcitationOutput(
            request=request,
            active=level > 0.0,
            requested_torque=torque_nm if request else 0.0,
            bias=bias,
            applied_torque=level,
            front_torque=bias * level,
            rear_torque=-(1.0 - bias) * level,
            phase=ph,
        )
