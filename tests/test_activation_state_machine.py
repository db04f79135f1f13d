"""Activation / abort state machine: transitions,
abort latencies, hold-off, fault clearing, fusion and reasons."""

from __future__ import annotations

import dataclasses
import math

import pytest

from monitor.activation.codes import Command, Reason, State
from monitor.activation.config import ActivationConfig
from monitor.activation.state_machine import ActivationStateMachine, CycleConditions

DT = 0.01  # 100 Hz


def good(t: float, **kw) -> CycleConditions:
    """Every precondition met, an excitation requested."""
    c = CycleConditions(
        time=t, signal_fault=Reason.NONE, request=True, request_fault=Reason.NONE, speed_mps=15.0,
        steering_angle_rad=0.0, steering_rate_radps=0.0, yaw_rate_radps=0.0, intervention=False,
        driver_braking=False, rear_slip_ratio=0.0, lookup_in_table=True, lookup_stable=True,
        lookup_margin=0.5, rear_slip_tripped=False, envelope_slip_ok=True, envelope_yaw_ok=True,
        phase_plane_ok=True, utilization_tripped=False,
    )
    return dataclasses.replace(c, **kw)


class Run:
    """Drive a state machine cycle by cycle at 100 Hz."""

    def __init__(self, cfg: ActivationConfig | None = None, **kw):
        self.sm = ActivationStateMachine(cfg or ActivationConfig(), **kw)
        self.k = 0
        self.log = []

    @property
    def t(self) -> float:
        return self.k * DT

    def step(self, **kw):
        res = self.sm.step(good(self.t, **kw))
        self.log.append(res)
        self.k += 1
        return res

    def steps(self, n: int, **kw):
        return [self.step(**kw) for _ in range(n)]

    def activate_after_debounce(self, **kw):
        """A request that passes every gate from now on: INHIBIT (ARMED, reason
        none) for activate_debounce_cycles - 1 cycles, then ACTIVATE; returns
        the ACTIVATE cycle's result."""
        n = self.sm.cfg.activate_debounce_cycles
        waiting = self.steps(n - 1, **kw)
        assert all(r.command is Command.INHIBIT and r.state is State.ARMED and r.reason is Reason.NONE
                   for r in waiting), waiting
        res = self.step(**kw)
        assert res.command is Command.ACTIVATE and res.state is State.ACTIVE, res
        return res

    def activate(self):
        """From start-up to ACTIVE; returns the ACTIVATE cycle's result."""
        for _ in range(200):
            res = self.step()
            if res.command is Command.ACTIVATE:
                return res
        raise AssertionError("never activated")


def test_start_up_waits_for_fresh_valid_signals_then_activates_on_request():
    run = Run()
    first = run.steps(50, request=False)  # 0 .. 0.49 s: INIT, fault_clear_s = 0.5 s not yet over
    assert all(r.state is State.INIT and r.command is Command.INHIBIT for r in first)
    res = run.step(request=False)
    assert res.state is State.ARMED and res.command is Command.INHIBIT and res.reason is Reason.NONE
    assert run.sm.cfg.activate_debounce_cycles == 3  # the default: 30 ms of a request passing every gate
    res = run.activate_after_debounce(request=True)
    assert res.reason is Reason.NONE and res.previous_state is State.ARMED


def test_missing_signals_at_start_keep_init_broken_ones_fault():
    run = Run()
    assert run.step(signal_fault=Reason.SIGNAL_TIMEOUT).state is State.INIT
    res = run.step(signal_fault=Reason.SIGNAL_INVALID)
    assert res.state is State.FAULT and res.reason is Reason.SIGNAL_INVALID and res.command is Command.INHIBIT


def test_no_activate_without_request():
    run = Run()
    results = run.steps(300, request=False)
    assert all(r.command is not Command.ACTIVATE for r in results)
    assert results[-1].state is State.ARMED


PRECONDITIONS = [
    ({"intervention": True}, Reason.ESC_ABS_ACTIVE),
    ({"driver_braking": True}, Reason.DRIVER_INTERVENTION),
    ({"steering_angle_rad": math.radians(95.0)}, Reason.DRIVER_INTERVENTION),
    ({"steering_rate_radps": math.radians(-400.0)}, Reason.DRIVER_INTERVENTION),
    ({"speed_mps": 17.0 / 3.6}, Reason.NO_REGION),
    ({"speed_mps": 121.0 / 3.6}, Reason.NO_REGION),
    ({"speed_mps": math.nan}, Reason.NO_REGION),
    ({"yaw_rate_radps": math.radians(41.0)}, Reason.OUTSIDE_REGION),
    ({"rear_slip_tripped": True}, Reason.REAR_SLIP_LIMIT),
    ({"lookup_margin": 0.015}, Reason.OUTSIDE_REGION),  # inside, but below the required 0.02
    ({"lookup_stable": False, "lookup_margin": -0.2}, Reason.OUTSIDE_REGION),
    ({"lookup_in_table": False, "lookup_stable": False}, Reason.NO_REGION),
    ({"request_fault": Reason.SIGNAL_TIMEOUT}, Reason.SIGNAL_TIMEOUT),
    ({"steering_rate_radps": math.nan}, Reason.DRIVER_INTERVENTION),
]


@pytest.mark.parametrize("bad,reason", PRECONDITIONS, ids=[f"{next(iter(b))}={next(iter(b.values()))}" for b, _ in PRECONDITIONS])
def test_every_precondition_blocks_activate_with_its_reason(bad, reason):
    run = Run()
    results = run.steps(120, **bad)
    assert all(r.command is not Command.ACTIVATE for r in results)
    assert results[-1].reason is reason
    assert results[-1].state in (State.STANDBY, State.ARMED)
    # once the precondition holds again, ACTIVATE follows after the activation debounce
    run.activate_after_debounce()


def test_abort_within_one_cycle_of_leaving_the_region_far_within_the_debounce_near():
    run = Run()
    run.activate()
    run.steps(20)
    res = run.step(lookup_stable=False, lookup_margin=-0.3)  # beyond debounce_margin (0.05): at once
    assert res.command is Command.ABORT and res.reason is Reason.OUTSIDE_REGION and res.state is State.ABORTED
    run = Run()
    run.activate()
    run.steps(20)
    near = run.steps(3, lookup_stable=False, lookup_margin=-0.01)  # just outside: abort_debounce_cycles (3)
    assert [r.command for r in near] == [Command.ACTIVATE, Command.ACTIVATE, Command.ABORT]
    assert near[-1].reason is Reason.OUTSIDE_REGION


def test_inside_but_below_required_margin_does_not_abort():
    run = Run()
    run.activate()
    assert all(r.command is Command.ACTIVATE for r in run.steps(50, lookup_margin=0.01))


def test_required_margin_at_the_lookups_fixed_point_resolution():
    """A state exactly one state cell (0.05) inside reads 102 / 2048 from the
    lookup's int16 distances (rounded down): that meets a required margin of
    0.05; one fixed-point step less does not."""
    assert ActivationStateMachine(ActivationConfig(required_margin=0.05)).margin_needed == 102 / 2048
    for margin, expected in ((102 / 2048, Command.ACTIVATE), (101 / 2048, Command.INHIBIT)):
        run = Run(ActivationConfig(required_margin=0.05))
        run.steps(51, request=False, lookup_margin=margin)  # start-up to ARMED
        res = run.steps(run.sm.cfg.activate_debounce_cycles, request=True, lookup_margin=margin)[-1]
        assert res.command is expected, margin
        if expected is Command.INHIBIT:
            assert res.reason is Reason.OUTSIDE_REGION


def test_debounce_only_for_small_margins():
    run = Run(ActivationConfig(abort_debounce_cycles=3, debounce_margin=0.05))
    run.activate()
    r1, r2, r3 = run.steps(3, lookup_stable=False, lookup_margin=-0.02)
    assert r1.command is r2.command is Command.ACTIVATE and r3.command is Command.ABORT
    run2 = Run(ActivationConfig(abort_debounce_cycles=3, debounce_margin=0.05))
    run2.activate()
    assert run2.step(lookup_stable=False, lookup_margin=-0.3).command is Command.ABORT  # far outside: at once
    # the count restarts when the state is back inside
    run3 = Run(ActivationConfig(abort_debounce_cycles=3))
    run3.activate()
    run3.steps(2, lookup_stable=False, lookup_margin=-0.02)
    run3.step()
    assert [r.command for r in run3.steps(2, lookup_stable=False, lookup_margin=-0.02)] == [Command.ACTIVATE] * 2


ABORTS = [
    ({"signal_fault": Reason.SIGNAL_TIMEOUT}, Reason.SIGNAL_TIMEOUT, State.FAULT),
    ({"signal_fault": Reason.SIGNAL_INVALID}, Reason.SIGNAL_INVALID, State.FAULT),  # counter / CRC
    ({"signal_fault": Reason.INTERNAL_ERROR}, Reason.INTERNAL_ERROR, State.FAULT),  # NaN estimate
    ({"request_fault": Reason.SIGNAL_INVALID}, Reason.SIGNAL_INVALID, State.ABORTED),
    ({"intervention": True}, Reason.ESC_ABS_ACTIVE, State.ABORTED),
    ({"driver_braking": True}, Reason.DRIVER_INTERVENTION, State.ABORTED),
    ({"steering_rate_radps": math.radians(350.0)}, Reason.DRIVER_INTERVENTION, State.ABORTED),
    ({"rear_slip_tripped": True}, Reason.REAR_SLIP_LIMIT, State.ABORTED),
    # the lookup could not answer (unknown inputs): NaN margin, not a grid crossing
    ({"lookup_in_table": False, "lookup_stable": False, "lookup_margin": math.nan}, Reason.NO_REGION, State.ABORTED),
]


@pytest.mark.parametrize("bad,reason,state", ABORTS, ids=[r.label for _, r, _ in ABORTS])
def test_abort_at_once_during_active(bad, reason, state):
    run = Run()
    run.activate()
    run.steps(10)
    res = run.step(**bad)
    assert res.command is Command.ABORT and res.reason is reason and res.state is state
    assert res.previous_state is State.ACTIVE


def test_rear_lock_aborts_within_three_cycles_of_the_lock_time():
    cfg = ActivationConfig()  # slip below -0.15 for 50 ms
    run = Run(cfg)
    run.activate()
    run.steps(10)
    k0 = run.k
    cmds = [r.command for r in run.steps(12, rear_slip_ratio=-0.3)]
    k_abort = k0 + cmds.index(Command.ABORT)
    lock_reached = k0 + round(cfg.rear_lock_time_s / DT)
    assert lock_reached <= k_abort <= lock_reached + 2
    assert run.log[k_abort].reason is Reason.REAR_WHEEL_LOCK


def test_short_rear_slip_dip_does_not_abort():
    run = Run()
    run.activate()
    run.steps(3, rear_slip_ratio=-0.3)  # 30 ms < 50 ms
    assert all(r.command is Command.ACTIVATE for r in run.steps(50))


def test_maximum_duration():
    cfg = ActivationConfig(max_duration_s=3.0)
    run = Run(cfg)
    start = run.activate()
    k_start = run.k - 1
    cmds = [r.command for r in run.steps(400)]
    k_abort = k_start + 1 + cmds.index(Command.ABORT)
    assert 300 <= k_abort - k_start <= 302
    assert run.log[k_abort].reason is Reason.MAX_DURATION
    assert run.log[k_abort - 1].active_time_s == pytest.approx(2.99, abs=1e-9)
    assert start.active_time_s == 0.0


def test_hold_off_after_abort_and_request_release():
    cfg = ActivationConfig(holdoff_s=2.0)
    run = Run(cfg)
    run.activate()
    run.step(intervention=True)  # ABORT at t_a
    t_abort = run.t - DT
    hold = run.steps(199)  # the request stays set
    assert all(r.command is Command.ABORT and r.state is State.ABORTED for r in hold)
    assert all(r.reason is Reason.ESC_ABS_ACTIVE for r in hold)
    res = run.step()
    assert run.t - DT - t_abort == pytest.approx(2.0)
    assert res.command is Command.INHIBIT and res.state is State.ARMED  # request never released
    assert all(r.command is Command.INHIBIT for r in run.steps(50))
    run.step(request=False)
    run.activate_after_debounce()  # a fresh request


def test_normal_end_when_the_request_drops():
    run = Run()
    run.activate()
    res = run.step(request=False)
    assert res.command is Command.INHIBIT and res.state is State.ARMED and res.reason is Reason.NONE
    # no hold-off after a normal end: a new request activates after the activation debounce
    run.activate_after_debounce()


def test_fault_clears_only_after_fresh_valid_signals_for_the_clear_time():
    cfg = ActivationConfig(fault_clear_s=0.5, holdoff_s=0.0)
    run = Run(cfg)
    run.activate()
    assert run.step(signal_fault=Reason.SIGNAL_INVALID).state is State.FAULT
    run.steps(10, signal_fault=Reason.SIGNAL_TIMEOUT)
    good_run = run.steps(30)  # 0.3 s good ...
    assert all(r.state is State.FAULT and r.command is not Command.ACTIVATE for r in good_run)
    run.step(signal_fault=Reason.SIGNAL_INVALID)  # ... interrupted: the timer restarts
    good_run = run.steps(50)
    assert all(r.state is State.FAULT for r in good_run)
    assert all(r.reason is Reason.SIGNAL_INVALID for r in good_run)
    run.step(request=False)  # 0.5 s after the last bad cycle: leaves FAULT
    assert run.log[-1].state is State.ARMED
    run.activate_after_debounce()


def test_fault_after_abort_keeps_abort_during_hold_off():
    run = Run(ActivationConfig(holdoff_s=2.0, fault_clear_s=0.5))
    run.activate()
    res = run.step(signal_fault=Reason.SIGNAL_TIMEOUT)
    assert res.command is Command.ABORT and res.state is State.FAULT
    results = run.steps(100)
    assert all(r.command is Command.ABORT and r.state is State.FAULT for r in results)


@pytest.mark.parametrize("fusion,region_aborts,slip_aborts", [
    ("either", True, True), ("lookup", True, False), ("rear_slip", False, True)])
def test_fusion(fusion, region_aborts, slip_aborts):
    for bad, aborts in (({"lookup_stable": False, "lookup_margin": -0.5}, region_aborts),
                        ({"rear_slip_tripped": True}, slip_aborts)):
        run = Run(ActivationConfig(fusion=fusion))
        run.activate()
        res = run.step(**bad)
        assert (res.command is Command.ABORT) is aborts


def test_comparison_monitors_gate_only_when_configured():
    for gates in (False, True):
        run = Run(envelope_gates=gates, phase_plane_gates=gates)
        run.activate()
        res = run.step(envelope_slip_ok=False)
        assert (res.command is Command.ABORT) is gates
        if gates:
            assert res.reason is Reason.REAR_SLIP_LIMIT
    run = Run(phase_plane_gates=True)
    run.activate()
    assert run.step(phase_plane_ok=False).reason is Reason.OUTSIDE_REGION


def test_force_fault():
    run = Run()
    run.activate()
    res = run.sm.force_fault(run.t)
    assert res.command is Command.ABORT and res.state is State.FAULT and res.reason is Reason.INTERNAL_ERROR
    run2 = Run()
    run2.steps(60, request=False)
    assert run2.sm.force_fault(run2.t).command is Command.INHIBIT


def test_every_transition_and_every_abort_carries_a_reason():
    """A long scripted drive through every state; each cycle's (command,
    state, reason) must be consistent."""
    import random

    rng = random.Random(3)
    run = Run(ActivationConfig(holdoff_s=0.3, fault_clear_s=0.2, max_duration_s=1.0))
    choices = [{}] * 6 + [b for b, _ in PRECONDITIONS] + [b for b, _, _ in ABORTS] + [{"request": False}] * 4
    for _ in range(300):
        bad = rng.choice(choices)
        run.steps(rng.randint(1, 30), **bad)
    seen_states = {r.state for r in run.log}
    assert seen_states == set(State)
    for r in run.log:
        if r.command is Command.ABORT:
            assert r.reason is not Reason.NONE
        if r.state in (State.STANDBY, State.ABORTED, State.FAULT) and r.state is not r.previous_state:
            assert r.reason is not Reason.NONE, r
        if r.command is Command.ACTIVATE:
            assert r.state is State.ACTIVE and r.reason is Reason.NONE
        if r.state is State.ACTIVE:
            assert r.command is Command.ACTIVATE


# -- an excitation the monitor never permitted (module doc of the state machine)
def _armed() -> Run:
    """Healthy, no request, ARMED."""
    run = Run(ActivationConfig(fault_clear_s=0.1, holdoff_s=0.5))
    run.steps(20, request=False)
    assert run.log[-1].state is State.ARMED and run.log[-1].command is Command.INHIBIT
    return run


def test_unpermitted_excitation_flag_aborts_for_as_long_as_it_runs_then_holds_off():
    run = _armed()
    res = run.steps(30, request=False, excitation_flag=True)
    assert all(r.command is Command.ABORT and r.reason is Reason.UNPERMITTED_EXCITATION for r in res)
    assert all(r.state is State.ABORTED and r.unpermitted for r in res)
    # it ends; the hold-off (0.5 s) counts from its last cycle
    after = run.steps(60, request=False)
    assert all(r.command is Command.ABORT and r.reason is Reason.UNPERMITTED_EXCITATION for r in after[:49])
    assert after[-1].command is Command.INHIBIT and after[-1].state is State.ARMED
    assert not any(r.unpermitted for r in after)


def test_unpermitted_excitation_reports_the_other_abort_conditions():
    run = _armed()
    run.steps(3, request=False, excitation_flag=True)
    res = run.steps(10, request=False, excitation_flag=True, rear_slip_ratio=-0.5, lookup_stable=False,
                    lookup_margin=-0.4, rear_slip_tripped=True)
    assert all(r.reason is Reason.UNPERMITTED_EXCITATION for r in res)
    last = res[-1].conditions
    assert last[0] is Reason.UNPERMITTED_EXCITATION
    assert {Reason.REAR_WHEEL_LOCK, Reason.OUTSIDE_REGION, Reason.REAR_SLIP_LIMIT} <= set(last)
    assert Reason.MAX_DURATION not in last  # counts only for a permitted excitation


def test_unpermitted_excitation_from_the_estimated_rear_torque_needs_threshold_and_time():
    cfg = ActivationConfig(fault_clear_s=0.1, holdoff_s=0.5, unpermitted_rear_torque_nm=100.0,
                           unpermitted_detect_time_s=0.02)
    run = Run(cfg)
    run.steps(20, request=False)
    assert all(r.command is Command.INHIBIT for r in run.steps(50, request=False, excitation_rear_torque_nm=99.0))
    res = run.steps(5, request=False, excitation_rear_torque_nm=150.0)
    assert [r.command for r in res[:2]] == [Command.INHIBIT, Command.INHIBIT]
    assert all(r.command is Command.ABORT and r.reason is Reason.UNPERMITTED_EXCITATION for r in res[2:])
    # an unknown estimate (NaN) is no signature; broken signals are the FAULT path anyway
    run2 = Run(cfg)
    run2.steps(20, request=False)
    assert all(r.command is Command.INHIBIT for r in run2.steps(10, request=False, excitation_rear_torque_nm=math.nan))


def test_a_request_with_the_excitation_already_applied_is_not_activated():
    run = _armed()
    res = run.steps(5, request=True, excitation_flag=True)
    assert all(r.command is Command.ABORT for r in res) and not any(r.state is State.ACTIVE for r in res)


def test_ramp_off_after_a_permitted_excitation_is_not_unpermitted_within_the_grace():
    cfg = ActivationConfig(fault_clear_s=0.1, holdoff_s=0.5, unpermitted_grace_s=0.1)
    run = Run(cfg)
    run.activate()
    run.steps(50, excitation_flag=True)
    # the request drops (normal end); the controller's torque decays over 0.1 s
    ramp = run.steps(10, request=False, excitation_flag=True)
    assert all(r.command is Command.INHIBIT and r.reason is Reason.NONE for r in ramp)
    # still applied after the grace: unpermitted
    late = run.steps(3, request=False, excitation_flag=True)
    assert late[-1].command is Command.ABORT and late[-1].reason is Reason.UNPERMITTED_EXCITATION
    # after a permitted excitation's ABORT the latched reason stays during the ramp-off
    run = Run(cfg)
    run.activate()
    ab = run.step(excitation_flag=True, rear_slip_tripped=True)
    assert ab.command is Command.ABORT and ab.reason is Reason.REAR_SLIP_LIMIT
    ramp = run.steps(10, request=False, excitation_flag=True)
    assert all(r.command is Command.ABORT and r.reason is Reason.REAR_SLIP_LIMIT for r in ramp)


def test_unpermitted_excitation_with_broken_signals_is_fault_with_abort():
    run = _armed()
    res = run.steps(5, request=False, excitation_flag=True, signal_fault=Reason.SIGNAL_TIMEOUT)
    assert all(r.command is Command.ABORT and r.state is State.FAULT and r.reason is Reason.SIGNAL_TIMEOUT
               for r in res)
    # signals back, excitation still running: FAULT until fault_clear_s, ABORT unpermitted throughout
    res = run.steps(15, request=False, excitation_flag=True)
    assert all(r.command is Command.ABORT and r.reason is Reason.UNPERMITTED_EXCITATION for r in res)
    assert res[0].state is State.FAULT and res[-1].state is State.ABORTED


def test_friction_mismatch_names_the_region_abort_and_the_inhibit():
    """Outside the region (or no region) for the lower friction the tires
    show: friction_mismatch, not outside_region / no_region; without the
    mismatch the usual reasons."""
    run = Run()
    run.activate()
    res = run.step(lookup_stable=False, lookup_margin=-0.5, friction_mismatch=True)
    assert res.command is Command.ABORT and res.reason is Reason.FRICTION_MISMATCH
    run = Run()
    run.activate()
    res = run.step(lookup_in_table=False, lookup_stable=False, lookup_margin=math.nan, friction_mismatch=True)
    assert res.command is Command.ABORT and res.reason is Reason.FRICTION_MISMATCH
    run = Run()
    run.activate()
    assert run.step(lookup_stable=False, lookup_margin=-0.5).reason is Reason.OUTSIDE_REGION
    # inside the lower friction's region the mismatch alone does not abort
    run = Run()
    run.activate()
    assert run.steps(20, friction_mismatch=True)[-1].command is Command.ACTIVATE
    # before ACTIVATE: INHIBIT with the same reason
    run = Run()
    run.steps(60, request=False)
    res = run.step(lookup_stable=False, lookup_margin=-0.2, friction_mismatch=True)
    assert res.command is Command.INHIBIT and res.reason is Reason.FRICTION_MISMATCH


def test_utilization_limit_gates_only_when_configured():
    run = Run(utilization_gates=True)
    run.activate()
    res = run.step(utilization_tripped=True)
    assert res.command is Command.ABORT and res.reason is Reason.UTILIZATION_LIMIT
    run = Run(utilization_gates=True)
    res = run.steps(60, request=False, utilization_tripped=True)[-1]
    assert res.state is State.STANDBY and res.reason is Reason.UTILIZATION_LIMIT
    run = Run()  # not gating: the monitor's trip is reported, nothing aborts
    run.activate()
    assert run.steps(20, utilization_tripped=True)[-1].command is Command.ACTIVATE


def test_normal_end_is_not_an_abort_for_inputs_off_the_table_but_is_for_the_car():
    run = Run(ActivationConfig(fault_clear_s=0.1, holdoff_s=0.5))
    run.activate()
    run.steps(20, excitation_flag=True)
    # the request drops while the ramp-down's torques are off the table: a normal end
    end = run.step(request=False, excitation_flag=True, lookup_in_table=False, lookup_stable=False)
    assert end.command is Command.INHIBIT and end.reason is Reason.NONE and end.state is State.ARMED
    # the same with a rear wheel locking: ABORT
    run = Run(ActivationConfig(fault_clear_s=0.1, holdoff_s=0.5, rear_lock_time_s=0.0))
    run.activate()
    run.steps(20, excitation_flag=True)
    end = run.step(request=False, excitation_flag=True, lookup_in_table=False, rear_slip_ratio=-0.5)
    assert end.command is Command.ABORT and end.reason is Reason.REAR_WHEEL_LOCK
    # while the request stands, inputs off the table abort after the debounce (a grid crossing)
    run = Run(ActivationConfig(fault_clear_s=0.1, holdoff_s=0.5))
    run.activate()
    res = run.steps(3, excitation_flag=True, lookup_in_table=False, lookup_stable=False, lookup_margin=-4.0,
                    lookup_input_side=True)
    assert [r.command for r in res] == [Command.ACTIVATE, Command.ACTIVATE, Command.ABORT]
    assert res[-1].reason is Reason.NO_REGION


def test_one_cycle_of_permission_is_not_an_activate():
    """Signal noise moves the inputs across a grid line: a request whose
    region answer flickers (inside one cycle, an empty corner the next) is
    never ACTIVATEd; a steady one is, after activate_debounce_cycles."""
    run = Run()
    run.steps(51, request=False)
    empty = {"lookup_stable": False, "lookup_margin": -4.0, "lookup_input_side": True}
    flicker = [run.step(**(empty if k % 2 else {})) for k in range(40)]
    assert all(r.command is Command.INHIBIT for r in flicker)
    assert {r.reason for r in flicker} == {Reason.NONE, Reason.OUTSIDE_REGION}
    two = run.steps(2)
    assert all(r.command is Command.INHIBIT for r in two)
    assert run.step(**empty).command is Command.INHIBIT  # the count restarts
    run.activate_after_debounce()


def test_an_empty_corner_for_one_cycle_does_not_abort_an_excitation():
    """During ACTIVE, an input-side answer (no region for the inputs, or a
    corner of their cell without a stable equilibrium) must persist for
    abort_debounce_cycles; the same margin with the state outside an
    existing region aborts at once."""
    empty = {"lookup_stable": False, "lookup_margin": -4.0, "lookup_input_side": True}
    run = Run()
    run.activate()
    for _ in range(10):  # single-cycle crossings, each followed by a cycle inside
        assert run.step(**empty).command is Command.ACTIVATE
        assert run.step().command is Command.ACTIVATE
    res = run.steps(3, **empty)
    assert [r.command for r in res] == [Command.ACTIVATE, Command.ACTIVATE, Command.ABORT]
    assert res[-1].reason is Reason.OUTSIDE_REGION
    run = Run()
    run.activate()
    res = run.step(lookup_stable=False, lookup_margin=-4.0)  # the state far outside its region
    assert res.command is Command.ABORT and res.reason is Reason.OUTSIDE_REGION


def test_debounce_margin_at_the_lookups_fixed_point_resolution():
    """A state exactly one state cell (0.05) outside reads -103 / 2048 from the
    lookup's int16 distances (rounded down): still the debounced near miss;
    one fixed-point step further aborts at once."""
    sm = ActivationStateMachine(ActivationConfig(debounce_margin=0.05))
    assert sm.far_margin == -103 / 2048
    for margin, first in ((-103 / 2048, Command.ACTIVATE), (-104 / 2048, Command.ABORT)):
        run = Run(ActivationConfig(debounce_margin=0.05, abort_debounce_cycles=3))
        run.activate()
        assert run.step(lookup_stable=False, lookup_margin=margin).command is first, margin
