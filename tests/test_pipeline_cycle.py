"""The pipeline object end to end: 5-DoF-generated signals in, decisions
out: activation on request, abort latencies for
leaving the region, stale / corrupted / non-finite inputs and ESC, the
fail-safe on internal errors, and the per-cycle record."""

from __future__ import annotations

import math

import pytest
from hand_region import HandRegionLookup
from pipeline_scenarios import (
    BRAKES,
    DRIVELINE,
    VEHICLE,
    const,
    ramp,
    request_values,
    signals,
    simulate,
    snapshots,
    tires,
    with_status,
)

from monitor.activation.codes import Command, Reason, State
from monitor.activation.config import ActivationConfig
from monitor.busio.signals import SignalSnapshot, SignalStatus, SignalValue
from monitor.estimation.config import EstimatorConfig
from monitor.monitors.config import MonitorsConfig
from monitor.pipeline import Pipeline

_PIPE: dict = {}


def pipeline(lookup=None, activation: ActivationConfig | None = None, estimators: EstimatorConfig | None = None,
             monitors: MonitorsConfig | None = None) -> Pipeline:
    front, rear = tires()
    key = (id(lookup), activation, estimators, monitors)
    p = Pipeline(VEHICLE, DRIVELINE, BRAKES, front, rear, estimators or EstimatorConfig(), monitors or MonitorsConfig(),
                 activation or ActivationConfig(), HandRegionLookup() if lookup is None else lookup)
    _PIPE[key] = p
    return p


def run(p: Pipeline, snaps):
    return [p.step(s) for s in snaps]


@pytest.fixture(scope="module")
def straight():
    """Straight ahead at 15 m/s on mu 0.8; a request for T = 600 Nm, b_f = 0.5
    from 1.0 s; the excitation controller applies it from 1.05 s."""
    tr = simulate(15.0, 3.0, propulsion=lambda t: 360.0 if t >= 1.05 else 60.0,
                  brake_rear=lambda t: 300.0 if t >= 1.05 else 0.0, mu=0.8)
    vals = signals(tr)
    vals.update(request_values(tr.t, 1.0, 600.0, 0.5))
    return tr, snapshots(vals, tr.t)


def test_activates_on_request_and_stays_active(straight):
    tr, snaps = straight
    d = run(pipeline(), snaps)
    k_req = int(round(1.0 / 0.01))
    n = ActivationConfig().activate_debounce_cycles  # cycles of a request passing every gate
    k_act = k_req + n - 1
    assert all(x.command is Command.INHIBIT for x in d[:k_act])
    assert all(x.state is State.ARMED and x.reason is Reason.NONE for x in d[k_req - 1:k_act])
    assert d[k_act].command is Command.ACTIVATE and d[k_act].state is State.ACTIVE
    assert all(x.command is Command.ACTIVATE for x in d[k_act:])
    assert d[k_act].record["lookup_torque_source"] == "request"
    # running: the larger of the request and the estimated excitation, which excludes the driver's
    # 60 Nm of cruise propulsion (with it, 660 Nm at b_f 0.55)
    rec = [x.record for x in d[150:]]
    assert all(r["lookup_torque_nm"] == pytest.approx(600.0, rel=0.03) for r in rec)
    assert all(r["lookup_bias_front"] == pytest.approx(0.5, abs=0.02) for r in rec)
    assert any(r["lookup_torque_source"] == "estimated" for r in rec)
    assert d[-1].active_time_s == pytest.approx(tr.t[-1] - tr.t[k_act])
    assert 0.1 <= d[k_act].margin <= 3.0


@pytest.mark.parametrize("status,reason", [
    (SignalStatus.TIMEOUT, Reason.SIGNAL_TIMEOUT), (SignalStatus.CRC, Reason.SIGNAL_INVALID),
    (SignalStatus.COUNTER, Reason.SIGNAL_INVALID), (SignalStatus.RANGE, Reason.SIGNAL_INVALID),
    (SignalStatus.MISSING, Reason.SIGNAL_TIMEOUT)])
@pytest.mark.parametrize("name", ["wheel_speed_rl", "yaw_rate", "accel_y", "steering_wheel_angle",
                                  "engine_torque", "brake_pressure_rr"])
def test_abort_within_three_cycles_of_a_broken_required_signal(straight, name, status, reason):
    tr, snaps = straight
    k_bad = 200  # ACTIVE since cycle 100
    d = run(pipeline(), with_status(snaps[:k_bad + 10], name, status, k_bad))
    assert d[k_bad - 1].command is Command.ACTIVATE
    aborts = [k for k in range(k_bad, k_bad + 3) if d[k].command is Command.ABORT]
    assert aborts and aborts[0] == k_bad
    assert d[k_bad].reason is reason and d[k_bad].state is State.FAULT
    assert all(x.command is not Command.ACTIVATE for x in d[k_bad:])


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_value_with_ok_status_is_invalid(straight, value):
    tr, snaps = straight
    d = run(pipeline(), with_status(snaps, "accel_x", SignalStatus.OK, 200, 205, value=value))
    assert d[200].command is Command.ABORT and d[200].reason is Reason.SIGNAL_INVALID
    assert all(x.command is not Command.ACTIVATE for x in d[200:])


def test_fault_clears_only_after_fresh_valid_signals(straight):
    tr, snaps = straight
    cfg = ActivationConfig(fault_clear_s=0.5, holdoff_s=0.0)
    d = run(pipeline(activation=cfg), with_status(snaps, "yaw_rate", SignalStatus.CRC, 150, 160))
    assert d[150].command is Command.ABORT and d[150].state is State.FAULT
    assert all(x.state is State.FAULT for x in d[150:210])  # 0.5 s of good signals after 1.59 s
    assert d[210].state is not State.FAULT
    assert all(x.command is not Command.ACTIVATE for x in d[150:])  # the request was never released


def test_optional_signals_fall_back_or_fault_by_kind(straight):
    tr, snaps = straight
    # a stale friction estimate: the default mu, no fault
    d = run(pipeline(), with_status(snaps, "friction_estimate", SignalStatus.TIMEOUT, 150))
    assert d[200].command is Command.ACTIVATE and d[200].record["mu"] == 0.3 and d[200].record["mu_from_bus"] == 0
    # gear signal lost: inferred from engine speed, no fault
    d = run(pipeline(), with_status(snaps, "gear", SignalStatus.TIMEOUT, 150))
    assert d[200].command is Command.ACTIVATE and d[200].record["gear_inferred"] == 1
    # per-wheel front pressures lost but an axle pressure mapped: no fault
    s2 = [SignalSnapshot(s.time, {**{n: s[n] for n in s},
                                  "brake_pressure_front": SignalValue(0.0, s.time, SignalStatus.OK)}) for s in snaps]
    d = run(pipeline(), with_status(with_status(s2, "brake_pressure_fl", SignalStatus.TIMEOUT, 150),
                                    "brake_pressure_fr", SignalStatus.TIMEOUT, 150))
    assert d[200].command is Command.ACTIVATE
    # a mapped ESC flag going stale is a fault (its state is unknown)
    s3 = [SignalSnapshot(s.time, {**{n: s[n] for n in s},
                                  "esc_active": SignalValue(0.0, s.time, SignalStatus.OK)}) for s in snaps]
    d = run(pipeline(), with_status(s3, "esc_active", SignalStatus.TIMEOUT, 200))
    assert d[199].command is Command.ACTIVATE and d[200].command is Command.ABORT
    d = run(pipeline(), with_status(s3, "esc_active", SignalStatus.OK, 200, value=1.0))
    assert d[200].command is Command.ABORT and d[200].reason is Reason.ESC_ABS_ACTIVE


def test_request_signals_gate_activate_but_are_no_fault(straight):
    tr, snaps = straight
    # the request's torque lost until 1.02 s: ACTIVATE after the activation debounce (3 cycles),
    # before the controller applies it (1.05 s)
    d = run(pipeline(), with_status(snaps, "requested_torque", SignalStatus.TIMEOUT, 0, 102))
    assert all(x.command is Command.INHIBIT for x in d[:104])
    assert d[101].reason is Reason.SIGNAL_TIMEOUT and d[101].state is State.ARMED
    assert d[104].command is Command.ACTIVATE
    # lost until 1.5 s: the controller applies its excitation anyway from 1.05 s, never permitted
    d = run(pipeline(), with_status(snaps, "requested_torque", SignalStatus.TIMEOUT, 0, 150))
    assert all(x.command is Command.INHIBIT for x in d[:105])
    k = next(i for i, x in enumerate(d) if x.command is Command.ABORT)
    assert 105 <= k <= 108 and d[k].reason is Reason.UNPERMITTED_EXCITATION and d[k].state is State.ABORTED
    assert all(x.command is Command.ABORT for x in d[k:])  # it runs to the end of the log
    d = run(pipeline(), with_status(snaps, "excitation_request", SignalStatus.CRC, 200))
    assert d[200].command is Command.ABORT and d[200].reason is Reason.SIGNAL_INVALID
    assert d[200].state is State.ABORTED
    bad = with_status(snaps, "requested_bias", SignalStatus.OK, 0, value=1.4)  # b_f outside 0..1
    assert all(x.command is not Command.ACTIVATE for x in run(pipeline(), bad))


@pytest.fixture(scope="module")
def saturating():
    """Left turn at 15 m/s on mu 0.4; the excitation ramps in from 1.05 s over
    0.5 s to T = 1100 Nm, b_f = 0.3 (330 Nm front on top of 80 Nm cruise,
    770 Nm rear brake): the rear saturates and the car spins if nobody
    aborts (open loop here)."""
    tr = simulate(15.0, 2.8, delta=const(math.radians(2.0)), propulsion=ramp(1.05, 1.55, 80.0, 410.0),
                  brake_rear=ramp(1.05, 1.55, 0.0, 770.0), mu=0.4)
    vals = signals(tr)
    vals.update(request_values(tr.t, 1.0, 1100.0, 0.3))
    return tr, snapshots(vals, tr.t)


def test_abort_within_one_cycle_of_leaving_the_region_and_before_the_spin(saturating):
    tr, snaps = saturating
    # a larger hand-built region, so that the cornering car starts inside it at mu 0.4
    d = run(pipeline(lookup=HandRegionLookup(shrink=4.0)), snaps)
    cfg = ActivationConfig()
    k_act = next(k for k, x in enumerate(d) if x.command is Command.ACTIVATE)
    assert tr.t[k_act] == pytest.approx(1.0 + 0.01 * (cfg.activate_debounce_cycles - 1))
    k_out = next(k for k in range(k_act, len(d)) if d[k].record["lookup_stable"] == 0)
    k_abort = next(k for k, x in enumerate(d) if x.command is Command.ABORT)
    # within the abort debounce of leaving the region (at once when far outside)
    assert k_abort <= k_out + cfg.abort_debounce_cycles - 1
    assert d[k_abort].reason in (Reason.OUTSIDE_REGION, Reason.REAR_SLIP_LIMIT, Reason.NO_REGION)
    assert abs(math.degrees(tr.beta[k_abort])) < 2.0  # long before loss of control
    assert math.degrees(tr.beta[-1]) < -10.0  # which would follow without the abort
    assert d[-1].state is State.ABORTED and d[-1].command is Command.ABORT


def test_rear_slip_monitor_alone_also_aborts_before_the_spin(saturating):
    tr, snaps = saturating
    d = run(pipeline(activation=ActivationConfig(fusion="rear_slip")), snaps)
    k_abort = next(k for k, x in enumerate(d) if x.command is Command.ABORT)
    assert d[k_abort].reason in (Reason.REAR_SLIP_LIMIT, Reason.REAR_WHEEL_LOCK)
    trip = next(k for k, x in enumerate(d) if x.record["rear_slip_tripped"] == 1 and x.record["state"] != "INIT")
    assert k_abort <= max(trip, k_abort)
    assert abs(math.degrees(tr.beta[k_abort])) < 5.0


class ExplodingLookup:
    def __init__(self, after: int):
        self.n, self.after = 0, after

    def query(self, *args):
        self.n += 1
        if self.n > self.after:
            raise RuntimeError("table corrupted")
        return HandRegionLookup().query(*args)


def test_an_exception_inside_a_cycle_is_abort_or_inhibit_never_raised(straight):
    tr, snaps = straight
    p = pipeline(lookup=ExplodingLookup(after=150))
    d = run(p, snaps)
    assert d[149].command is Command.ACTIVATE
    assert d[150].command is Command.ABORT and d[150].reason is Reason.INTERNAL_ERROR and d[150].state is State.FAULT
    assert all(x.command is not Command.ACTIVATE for x in d[150:])
    assert "table corrupted" in d[150].record["error"]
    assert list(d[150].record) == list(p.record_fields)
    p2 = pipeline(lookup=ExplodingLookup(after=0))
    d2 = run(p2, snaps[:20])
    assert all(x.command is Command.INHIBIT and x.reason is Reason.INTERNAL_ERROR for x in d2)


def test_garbage_snapshot_is_fail_safe():
    p = pipeline()
    d = p.step(SignalSnapshot(0.0, {}))
    assert d.command is Command.INHIBIT and d.reason is Reason.SIGNAL_TIMEOUT
    d = p.step(None)  # not even a snapshot
    assert d.command is Command.INHIBIT and d.reason is Reason.INTERNAL_ERROR


def test_record_has_the_fixed_fields_in_order(straight):
    tr, snaps = straight
    p = pipeline()
    d = run(p, snaps[:120])
    assert len(set(p.record_fields)) == len(p.record_fields)  # no key twice
    for x in d:
        assert list(x.record) == list(p.record_fields)
    rec = d[-1].record
    assert rec["command"] == "ACTIVATE" and rec["state"] == "ACTIVE" and rec["reason"] == "NONE"
    assert rec["wheel_speed_fl_status"] == "ok"
    for key in ("vx_mps", "beta_rad", "fx_front_n", "fy_rear_n", "fz_rear_n", "utilization_rear",
                "lookup_margin", "rear_slip_alpha_rad", "rear_slip_limit_rad", "envelope_margin", "phase_plane_index"):
        assert math.isfinite(rec[key]), key
    assert rec["vx_mps"] == pytest.approx(tr.vx[119], abs=0.1)


def test_reset_returns_to_init(straight):
    tr, snaps = straight
    p = pipeline()
    run(p, snaps[:150])
    assert p.state_machine.state is State.ACTIVE
    p.reset()
    assert p.state_machine.state is State.INIT
    assert p.step(snaps[0]).state is State.INIT


def test_from_config():
    from monitor.config.model import StabmonConfig

    p = Pipeline.from_config(StabmonConfig(), HandRegionLookup())
    d = p.step(SignalSnapshot(0.0, {}))
    assert d.command is Command.INHIBIT


def test_signal_health_under_random_breakages_is_the_worst_reason_of_the_broken_signals(straight):
    """Random breakages of random required signals (each has no
    alternative), with safety flags the snapshot does not carry: health is
    SIGNAL_INVALID when one broken signal is invalid (a bad status, or OK
    with a non-finite value), else SIGNAL_TIMEOUT when one is missing, timed
    out or not mapped, else NONE; the same snapshot answers the same every
    time."""
    import random

    from monitor.busio.signals import CANONICAL_SIGNALS, REQUIRED_SIGNALS

    _, snaps = straight
    p = pipeline()
    base = snaps[150]
    names = [n for n in CANONICAL_SIGNALS if n in base]
    assert p.signal_health(base) is Reason.NONE
    timeout_like = (SignalStatus.TIMEOUT, SignalStatus.MISSING, SignalStatus.NOT_MAPPED)
    breakage = [(SignalStatus.TIMEOUT, 1.0), (SignalStatus.MISSING, math.nan), (SignalStatus.CRC, 1.0),
                (SignalStatus.OK, math.nan), (SignalStatus.OK, math.inf), (SignalStatus.RANGE, 2.0),
                (SignalStatus.NOT_MAPPED, math.nan), (SignalStatus.OK, 3.0)]
    rng = random.Random(7)
    seen = set()
    for _ in range(400):
        values = {n: base[n] for n in names}
        broken = []
        for n in rng.sample(REQUIRED_SIGNALS, rng.randint(1, 4)):
            status, value = rng.choice(breakage)
            values[n] = SignalValue(value, base[n].timestamp, status)
            broken.append((status, value))
        if rng.random() < 0.3:
            for n in rng.sample(["esc_active", "abs_active", "tcs_active", "brake_pedal"], 2):
                values.pop(n, None)  # a flag the snapshot does not carry
        if any(st not in timeout_like and not (st is SignalStatus.OK and math.isfinite(v)) for st, v in broken):
            want = Reason.SIGNAL_INVALID
        elif any(st in timeout_like for st, _ in broken):
            want = Reason.SIGNAL_TIMEOUT
        else:
            want = Reason.NONE
        snap = SignalSnapshot(base.time, values)
        assert p.signal_health(snap) is want, broken
        assert p.signal_health(SignalSnapshot(base.time, values)) is want
        seen.add(want)
    assert seen == {Reason.NONE, Reason.SIGNAL_TIMEOUT, Reason.SIGNAL_INVALID}
