"""Property-based tests (hypothesis) of the fail-safe rule 4.5: over random
sequences of signal validity and values, the logic never outputs ACTIVATE
while any required input is invalid - at the state-machine level (random
cycle conditions) and end to end through the pipeline (random snapshots)."""

from __future__ import annotations

import math

from hand_region import HandRegionLookup
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pipeline_scenarios import BRAKES, DRIVELINE, VEHICLE, tires

from monitor.activation.codes import Command, Reason, State
from monitor.activation.config import ActivationConfig
from monitor.activation.state_machine import ActivationStateMachine, CycleConditions
from monitor.busio.signals import REQUIRED_SIGNALS, SignalSnapshot, SignalStatus, SignalValue
from monitor.estimation.config import EstimatorConfig
from monitor.monitors.config import MonitorsConfig
from monitor.pipeline import Pipeline

FAULTS = st.sampled_from([Reason.NONE] * 6 + [Reason.SIGNAL_TIMEOUT, Reason.SIGNAL_INVALID, Reason.INTERNAL_ERROR])
REQ_FAULTS = st.sampled_from([Reason.NONE] * 6 + [Reason.SIGNAL_TIMEOUT, Reason.SIGNAL_INVALID])
FLOATS = st.one_of(st.floats(-50, 50), st.just(math.nan), st.just(math.inf))

conditions = st.builds(
    CycleConditions,
    time=st.just(0.0),
    signal_fault=FAULTS,
    request=st.booleans(),
    request_fault=REQ_FAULTS,
    speed_mps=st.one_of(st.floats(0, 40), st.just(math.nan)),
    steering_angle_rad=st.one_of(st.floats(-0.5, 0.5), st.just(math.nan)),
    steering_rate_radps=st.one_of(st.floats(-1, 1), st.just(math.nan)),
    yaw_rate_radps=st.one_of(st.floats(-1, 1), st.just(math.nan)),
    intervention=st.booleans(),
    driver_braking=st.booleans(),
    rear_slip_ratio=st.one_of(st.floats(-1, 0.2), st.just(math.nan)),
    lookup_in_table=st.booleans(),
    lookup_stable=st.booleans(),
    lookup_margin=st.one_of(st.floats(-1, 1), st.just(math.nan)),
    rear_slip_tripped=st.booleans(),
    envelope_slip_ok=st.booleans(),
    envelope_yaw_ok=st.booleans(),
    phase_plane_ok=st.booleans(),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(conditions, min_size=1, max_size=80), st.booleans())
def test_state_machine_never_activates_on_invalid_inputs(seq, gates):
    cfg = ActivationConfig(fault_clear_s=0.02, holdoff_s=0.05, max_duration_s=0.3)
    sm = ActivationStateMachine(cfg, envelope_gates=gates, phase_plane_gates=gates)
    for k, c in enumerate(seq):
        c.time = 0.01 * k
        res = sm.step(c)
        if res.command is Command.ACTIVATE:
            assert c.signal_fault is Reason.NONE and c.request_fault is Reason.NONE and c.request
            assert not c.intervention and not c.driver_braking
            assert abs(c.steering_rate_radps) <= math.radians(cfg.max_steering_rate_degps)
            assert c.lookup_in_table and c.lookup_stable and c.lookup_margin >= 0.0
            assert not c.rear_slip_tripped
            if gates:
                assert c.envelope_slip_ok and c.envelope_yaw_ok and c.phase_plane_ok
            if res.previous_state is not State.ACTIVE:  # the ACTIVATE decision itself
                # the requirement at the lookup's fixed-point resolution (1 / 2048)
                assert c.lookup_margin >= cfg.required_margin - 1 / 2048
                assert 20 / 3.6 <= c.speed_mps <= 120 / 3.6
        if c.signal_fault is not Reason.NONE:
            assert res.state is State.FAULT or (res.state is State.INIT and c.signal_fault is Reason.SIGNAL_TIMEOUT)
        if res.command is Command.ABORT:
            assert res.reason is not Reason.NONE


# -- end to end through the pipeline --------------------------------------------------
#: a car cruising straight at 15 m/s on mu 0.8 with an excitation request
V_WHEEL = 15.0 / VEHICLE.wheel_radius_m
BASE = {
    "wheel_speed_fl": V_WHEEL, "wheel_speed_fr": V_WHEEL, "wheel_speed_rl": V_WHEEL, "wheel_speed_rr": V_WHEEL,
    "yaw_rate": 0.0, "accel_x": 0.0, "accel_y": 0.0, "steering_wheel_angle": 0.0,
    "engine_torque": 20.0, "engine_speed": V_WHEEL * DRIVELINE.total_ratio(4), "gear": 4.0,
    "brake_pressure_fl": 0.0, "brake_pressure_fr": 0.0, "brake_pressure_rl": 0.0, "brake_pressure_rr": 0.0,
    "brake_pressure_master": 0.0, "esc_active": 0.0, "friction_estimate": 0.8,
    "excitation_request": 1.0, "requested_torque": 400.0, "requested_bias": 0.5,
}
#: what must be usable for an ACTIVATE, stated independently of the pipeline code
NEEDED = set(REQUIRED_SIGNALS) | {"engine_torque", "esc_active", "excitation_request", "requested_torque",
                                  "requested_bias"}
STATUSES = st.sampled_from([SignalStatus.OK] * 12 + [s for s in SignalStatus if s is not SignalStatus.OK])
perturbation = st.tuples(
    st.sampled_from(sorted(BASE)),
    STATUSES,
    st.one_of(st.none(), FLOATS),  # None: keep the base value
)
cycle = st.one_of(st.just([]), st.just([]), st.lists(perturbation, min_size=1, max_size=3))  # mostly clean cycles

_P: list = []


def shared_pipeline() -> Pipeline:
    if not _P:
        front, rear = tires()
        _P.append(Pipeline(VEHICLE, DRIVELINE, BRAKES, front, rear, EstimatorConfig(), MonitorsConfig(),
                           ActivationConfig(fault_clear_s=0.05, holdoff_s=0.1), HandRegionLookup(shrink=3.0)))
    p = _P[0]
    p.reset()
    return p


def usable(sv: SignalValue) -> bool:
    return sv.status is SignalStatus.OK and math.isfinite(sv.value)


def brakes_usable(s: SignalSnapshot) -> bool:
    ok = lambda n: usable(s[n])  # noqa: E731
    front = (ok("brake_pressure_fl") and ok("brake_pressure_fr")) or ok("brake_pressure_master")
    rear = (ok("brake_pressure_rl") and ok("brake_pressure_rr")) or ok("brake_pressure_master")
    return front and rear


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(cycle, min_size=10, max_size=40))
def test_pipeline_never_activates_while_a_required_input_is_invalid(cycles):
    p = shared_pipeline()
    activated = 0
    for k, perturb in enumerate(cycles):
        t = 0.01 * k
        vals = {n: SignalValue(v, t, SignalStatus.OK) for n, v in BASE.items()}
        for name, status, value in perturb:
            vals[name] = SignalValue(BASE[name] if value is None else value, t, status)
        snap = SignalSnapshot(t, vals)
        d = p.step(snap)
        if d.command is Command.ACTIVATE:
            activated += 1
            bad = [n for n in NEEDED if not usable(snap[n])]
            assert not bad, bad
            assert usable(snap["gear"]) or usable(snap["engine_speed"])
            assert brakes_usable(snap)
            assert 0.0 <= snap["requested_bias"].value <= 1.0 and snap["requested_torque"].value >= 0.0
        if d.command is Command.ABORT or d.state is State.FAULT:
            assert d.reason is not Reason.NONE
    event(f"activated in {min(activated, 5)}+ cycles" if activated >= 5 else f"activated in {activated} cycles")


def test_the_property_is_not_vacuous():
    """With no perturbation the cruising car does get ACTIVATE."""
    p = shared_pipeline()
    cmds = [p.step(SignalSnapshot(0.01 * k, {n: SignalValue(v, 0.01 * k, SignalStatus.OK) for n, v in BASE.items()})).command
            for k in range(20)]
    assert Command.ACTIVATE in cmds
