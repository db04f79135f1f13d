"""Cross-signal plausibility (monitor.monitors.plausibility): frames with valid
CRCs and counters whose values contradict each other. During ACTIVE each case
aborts within three cycles with reason IMPLAUSIBLE_SIGNAL; from the start it
never ACTIVATEs; the unmodified recordings of the replay matrix never trip a
check."""

from __future__ import annotations

import pytest

from monitor.busio.encoder import FrameEncoder
from monitor.busio.signals import SignalSnapshot, SignalStatus, SignalValue
from monitor.monitors.plausibility import PlausibilityConfig, PlausibilityMonitor
from tests.hostile import ACTIVE_FROM, PERIOD, active_frames, candump_line, commands, first_abort_after, replay, write_lines

CUT = ACTIVE_FROM + 0.5


@pytest.fixture(scope="module")
def frames():
    return active_frames()


def _rewrite(frames, mapping, config, message: str, change: dict, t_from: float):
    """The frames with ``message``'s values changed from ``t_from`` (s after
    the first frame) on, re-encoded with the same counter and a valid CRC."""
    enc = FrameEncoder.from_config(config, mapping)
    msg = mapping.database.message(message)
    t0 = frames[0].timestamp
    out = []
    for m in frames:
        if m.arbitration_id == msg.frame_id and m.timestamp - t0 >= t_from:
            values = msg.decode(bytes(m.data), decode_choices=False)
            counter = int(values.pop(f"{message}_Counter"))
            values.pop(f"{message}_CRC", None)
            values.update(change)
            m = enc.encode(message, values, counter=counter, timestamp=m.timestamp, strict=False)
        out.append(m)
    return out


CASES = {
    # one wheel at 250 km/h while the others read about 30
    "one_wheel_fast": ("WheelSpeeds", {"WheelSpeed_FL": 249.0}),
    # front brake pressure 250 bar with the master cylinder at 0
    "front_pressure_without_master": ("BrakePressures", {"BrakePressure_FL": 249.0, "BrakePressure_FR": 249.0}),
    # requested front / rear torques contradicting T and b_f
    "request_forms_disagree": ("ExcitationRequest", {"RequestedFrontTorque": 1500.0, "RequestedRearTorque": 0.0}),
    # an out-of-range value on a signal with an alternative (engine speed, beside the gear)
    "alternative_out_of_range": ("EngineStatus", {"EngineSpeed": 9000.0}),
    # ay contradicting vx r while driving straight and steady
    "ay_without_yaw": ("YawRateAccel", {"LateralAccel": 8.0}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_implausible_case_aborts_within_three_cycles(tmp_path, frames, make_full_core, default_mapping,
                                                          default_config, case):
    message, change = CASES[case]
    t0 = frames[0].timestamp
    changed = _rewrite(frames, default_mapping, default_config, message, change, CUT)
    first = min(m.timestamp - t0 for m in changed if m.arbitration_id == default_mapping.database.message(message).frame_id
                and m.timestamp - t0 >= CUT)
    res = replay(write_lines(tmp_path / f"{case}.log", [candump_line(m) for m in changed]), make_full_core())
    assert all(c == "ACTIVATE" for t, c, _ in commands(res) if ACTIVE_FROM <= t < first)
    t_abort = first_abort_after(res, first)
    assert t_abort is not None and (t_abort - first) / PERIOD <= 3 + 1e-3, (case, t_abort, first)
    reason = dict((t, r) for t, _, r in commands(res))[t_abort]
    assert reason.lower() == "implausible_signal", (case, reason)


def test_implausible_from_the_start_never_activates(tmp_path, frames, make_full_core, default_mapping, default_config):
    changed = _rewrite(frames, default_mapping, default_config, "WheelSpeeds", {"WheelSpeed_FL": 249.0}, 0.0)
    res = replay(write_lines(tmp_path / "fast_wheel.log", [candump_line(m) for m in changed]), make_full_core())
    assert "ACTIVATE" not in {c for _, c, _ in commands(res)}
    assert "implausible_signal" in {r.lower() for _, _, r in commands(res)}


# -- the checks one by one, on hand-made snapshots ---------------------------------------
def _snap(**values):
    return SignalSnapshot(1.0, {k: SignalValue(v, 1.0, SignalStatus.OK) for k, v in values.items()})


def _straight(v=20.0, **extra):
    w = v / 0.32
    base = dict(wheel_speed_fl=w, wheel_speed_fr=w, wheel_speed_rl=w, wheel_speed_rr=w, yaw_rate=0.0, accel_y=0.0,
                steering_wheel_rate=0.0, brake_pressure_master=0.0, brake_pressure_fl=0.0, brake_pressure_fr=0.0,
                brake_pressure_rl=0.0, brake_pressure_rr=0.0)
    base.update(extra)
    return _snap(**base)


@pytest.fixture
def mon():
    return PlausibilityMonitor(PlausibilityConfig(), 0.32, 12.0)


def test_consistent_signals_pass_and_steady_cornering_is_ay_equals_vx_r(mon):
    assert mon.check(_straight(), 20.0) == ""
    # steady cornering at 20 m/s, r = 0.2 rad/s: ay = 4 m/s^2 both ways (left turn positive)
    assert mon.check(_straight(yaw_rate=0.2, accel_y=4.0), 20.0, 0.0) == ""
    assert mon.check(_straight(yaw_rate=0.2, accel_y=-4.0), 20.0, 0.0) == "yaw_vs_ay"  # mirrored ay
    # not steady (yaw accelerating, or the rear wheels locked: the car may slide): not judged
    assert mon.check(_straight(yaw_rate=0.2, accel_y=-4.0), 20.0, 1.0) == ""
    assert mon.check(_straight(yaw_rate=0.2, accel_y=-4.0, wheel_speed_rl=0.0, wheel_speed_rr=0.0), 20.0, 0.0) == ""


def test_wheel_checks_spare_locked_and_spinning_axles(mon):
    w = 20.0 / 0.32
    assert mon.check(_straight(wheel_speed_fl=2.5 * w), 20.0) == "wheel_speeds"
    assert mon.check(_straight(wheel_speed_rl=0.0, wheel_speed_rr=0.0), 20.0) == ""  # a locked rear axle
    assert mon.check(_straight(wheel_speed_fl=2 * w, wheel_speed_fr=2 * w), 20.0) == ""  # a spinning front axle
    assert mon.check(_straight(), 40.0) == "wheel_speeds"  # vx far above every wheel


def test_brake_checks_allow_the_excitations_rear_braking(mon):
    bar = 1e5
    assert mon.check(_straight(brake_pressure_fl=100 * bar, brake_pressure_fr=100 * bar), 20.0) == "brake_pressures"
    assert mon.check(_straight(brake_pressure_fl=100 * bar, brake_pressure_fr=100 * bar, esc_active=1.0), 20.0) == ""
    # 40 bar at the rear: 480 Nm of rear braking requested explains it (12 Nm/bar), nothing requested does not
    rear = dict(brake_pressure_rl=40 * bar, brake_pressure_rr=40 * bar)
    assert mon.check(_straight(**rear), 20.0) == "brake_pressures"
    assert mon.check(_straight(**rear, excitation_request=1.0, requested_rear_torque=-480.0), 20.0) == ""


def test_request_forms_and_redundant_pressures(mon):
    ok = dict(requested_torque=800.0, requested_bias=0.5, requested_front_torque=400.0, requested_rear_torque=-400.0)
    assert mon.check(_straight(**ok), 20.0) == ""
    assert mon.check(_straight(**{**ok, "requested_torque": 300.0}), 20.0) == "request"
    assert mon.check(_straight(**{**ok, "requested_bias": 0.9}), 20.0) == "request"
    assert mon.check(_straight(brake_pressure_front=30e5), 20.0) == "redundant"
    assert mon.check(_straight(ground_speed=30.0), 20.0) == "redundant"
    snap = _straight()
    bad = dict(snap._values)
    bad["engine_speed"] = SignalValue(900.0, 1.0, SignalStatus.RANGE)
    assert mon.check(SignalSnapshot(1.0, bad), 20.0) == "redundant"


def test_a_check_must_fail_twice_in_a_row(mon):
    bad = _straight(wheel_speed_fl=200.0)
    assert mon.update(bad, 20.0) and mon.failed == "wheel_speeds"
    assert not mon.update(bad, 20.0)
    assert mon.update(_straight(), 20.0) and mon.failed == ""
