"""Frame times that cannot be trusted (NaN, inf, far from the bus clock):
rejected and counted, never stored as a receive time, in the decoder, the
daemon and both replay paths."""

from __future__ import annotations

import json
import math

import can
import pytest

from monitor.busio.signals import SignalStatus
from monitor.busio.supervision import FrameStatus
from tests.hostile import (
    ACTIVE_FROM,
    PERIOD,
    active_frames,
    candump_line,
    commands,
    first_abort_after,
    replay,
    write_lines,
)

YAW_ID = 0xB1
WHEEL_ID = 0xB0


@pytest.fixture(scope="module")
def frames():
    return active_frames()


def _strict_json(text: str):
    def no_constant(name):
        raise ValueError(f"{name} in JSON")

    return json.loads(text, parse_constant=no_constant)


# -- the decoder -------------------------------------------------------------------
def _wheels(car_encoder, t):
    return car_encoder.encode("WheelSpeeds", {"WheelSpeed_FL": 36.0, "WheelSpeed_FR": 36.0, "WheelSpeed_RL": 36.0,
                                              "WheelSpeed_RR": 36.0}, timestamp=t)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_frame_time_is_a_rejected_frame_not_a_receive_time(decoder, car_encoder, bad):
    for k in range(5):
        assert decoder.feed(_wheels(car_encoder, k * 0.01)) is FrameStatus.OK
    assert decoder.feed(_wheels(car_encoder, bad)) is FrameStatus.BAD_TIME
    assert decoder.counters().rejected == {"bad_time": 1}
    assert decoder.message_status("WheelSpeeds", 0.05) is SignalStatus.OK
    # silence after it: the timeout counts from the last trusted frame (0.04 s; 3 periods)
    assert decoder.message_status("WheelSpeeds", 0.04 + 0.031) is SignalStatus.TIMEOUT
    assert decoder.snapshot(0.04 + 0.031)["wheel_speed_fl"].timestamp == pytest.approx(0.04)


def test_a_frame_stamped_far_ahead_keeps_nothing_fresh(decoder, car_encoder):
    for k in range(5):
        decoder.feed(_wheels(car_encoder, k * 0.01))
    assert decoder.feed(_wheels(car_encoder, 1e12)).good
    # the cycles go on at bus time: a receive time a timeout or more after the cycle is not fresh
    assert decoder.message_status("WheelSpeeds", 0.05) is SignalStatus.TIMEOUT
    # the next frames at bus time start a recovery run (a gap either way is a timeout)
    for k in range(5, 8):
        decoder.feed(_wheels(car_encoder, k * 0.01))
    assert decoder.message_status("WheelSpeeds", 0.075) is SignalStatus.OK


# -- the daemon ----------------------------------------------------------------------
def test_daemon_drops_a_nan_stamped_frame_and_the_timeout_still_counts(make_core, frames):
    from tests.service_harness import CommandDecoder
    from tests.test_service_daemon import T0, _run_scripted

    t_first = frames[0].timestamp
    shifted = [can.Message(timestamp=T0 + m.timestamp - t_first, arbitration_id=m.arbitration_id, data=m.data,
                           is_extended_id=m.is_extended_id) for m in frames if m.timestamp - t_first < 2.0]
    t_cut = T0 + 1.5
    last_yaw = max(m.timestamp for m in shifted if m.arbitration_id == YAW_ID and m.timestamp < t_cut)
    kept = [m for m in shifted if not (m.arbitration_id == YAW_ID and m.timestamp >= t_cut)]
    nan_yaw = next(m for m in shifted if m.arbitration_id == YAW_ID and m.timestamp >= t_cut)
    nan_yaw = can.Message(timestamp=math.nan, arbitration_id=YAW_ID, data=nan_yaw.data)
    # delivered just after the last good yaw frame (the scripted bus delivers by list order and time)
    kept.insert(kept.index(next(m for m in kept if m.timestamp > last_yaw)), nan_yaw)

    daemon, script = _run_scripted(make_core(), kept, until=T0 + 1.8, health_s=0.5, presorted=True)
    cmds = CommandDecoder().commands(script.sent)
    after = [(t, d["AbortReason"]) for t, d in cmds if t > last_yaw + 0.031 + 1e-9 and t < T0 + 1.79]
    assert after and {r for _, r in after} == {"SIGNAL_TIMEOUT"}
    before = [d["AbortReason"] for t, d in cmds if last_yaw - 0.2 < t <= last_yaw]
    assert "SIGNAL_TIMEOUT" not in before
    assert daemon.bad_time == 1
    assert sum(h.rejected.get("bad_time", 0) for h in [daemon.last_health]) <= 1


# -- the replay ------------------------------------------------------------------------
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "frame_by_frame"])
def test_replay_a_nan_stamped_yaw_frame_then_silence_aborts_within_three_cycles(tmp_path, make_full_core, frames,
                                                                                  compiled):
    t0 = frames[0].timestamp
    cut = t0 + ACTIVE_FROM + 0.5
    lines, line_of_nan, last_yaw = [], None, None
    for m in frames:
        if m.arbitration_id == YAW_ID and m.timestamp >= cut:
            if line_of_nan is None:
                lines.append(candump_line(m, "nan"))
                line_of_nan = len(lines)
            continue
        if m.arbitration_id == YAW_ID:
            last_yaw = m.timestamp - t0
        lines.append(candump_line(m))
    path = write_lines(tmp_path / "nan_yaw.log", lines)
    res = replay(path, make_full_core(), compiled=compiled, out_dir=tmp_path / "out")
    # ACTIVATE up to the loss, then ABORT within three cycles of the first missing frame
    assert [c for t, c, _ in commands(res) if ACTIVE_FROM <= t < last_yaw] == ["ACTIVATE"] * sum(
        1 for t, _, _ in commands(res) if ACTIVE_FROM <= t < last_yaw)
    t_abort = first_abort_after(res, last_yaw)
    assert t_abort is not None and t_abort <= last_yaw + PERIOD + 3 * PERIOD + 1e-6
    reason = dict((t, r) for t, _, r in commands(res))[t_abort]
    assert reason.lower() == "signal_timeout"
    # the line is reported with its number, counted, and summary.json is valid JSON
    assert [p.where for p in res.problems] == [f"line {line_of_nan}"]
    assert "not finite" in res.problems[0].what
    summary = _strict_json((tmp_path / "out" / "summary.json").read_text())
    assert summary["rejected_frames"]["bad_time"] == 1


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "frame_by_frame"])
@pytest.mark.parametrize("stamp", ["nan", "inf", "-inf", "1e12", "-1e12"])
@pytest.mark.timeout(120)
def test_replay_of_a_key_frame_with_an_absurd_time_neither_hangs_nor_stops_the_timer(tmp_path, make_full_core,
                                                                                      frames, stamp, compiled):
    t0 = frames[0].timestamp
    short = [m for m in frames if m.timestamp - t0 < 3.0]
    lines = [candump_line(m) for m in short]
    k = next(i for i, m in enumerate(short) if m.arbitration_id == WHEEL_ID and m.timestamp - t0 > 1.0)
    lines[k] = candump_line(short[k], stamp)
    # and a silence of all frames after it for 0.5 s: the timer must still make the cycles
    bad = lines[k]
    lines = [ln for ln, m in zip(lines, short) if not (1.0 < m.timestamp - t0 < 1.5) or ln is bad]
    k = lines.index(bad)
    path = write_lines(tmp_path / f"bad_{stamp}.log", lines)
    res = replay(path, make_full_core(), compiled=compiled, out_dir=tmp_path / "out")
    duration = short[-1].timestamp - t0
    assert res.cycles == pytest.approx(duration / PERIOD, abs=3)
    assert max(t for t, _, _ in commands(res)) <= duration + 1e-6
    assert [p.where for p in res.problems] == [f"line {k + 1}"]
    summary = _strict_json((tmp_path / "out" / "summary.json").read_text())
    assert summary["rejected_frames"]["bad_time"] == 1
    assert summary["timer_cycles"] >= 40  # the silence was covered by timer cycles


def test_a_first_frame_with_an_absurd_time_does_not_become_the_log_clock(tmp_path, make_full_core, frames):
    short = [m for m in frames if m.timestamp - frames[0].timestamp < 1.0]
    lines = [candump_line(short[0], "5000000000.0")] + [candump_line(m) for m in short[1:]]
    res = replay(write_lines(tmp_path / "first.log", lines), make_full_core())
    assert [p.where for p in res.problems] == ["line 1"]
    assert res.frames == len(short) - 1
    assert res.duration_s == pytest.approx(short[-1].timestamp - short[1].timestamp, abs=1e-6)


def test_json_safe_turns_every_non_finite_float_into_null():
    from monitor.replay.engine import json_safe

    out = json.dumps(json_safe({"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": "x"}), allow_nan=False)
    assert _strict_json(out) == {"a": None, "b": [1.0, None, {"c": None}], "d": "x"}


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "frame_by_frame"])
def test_replay_of_a_key_frame_burst_makes_at_most_one_cycle_per_period(tmp_path, make_full_core, frames, compiled):
    t0 = frames[0].timestamp
    short = [m for m in frames if m.timestamp - t0 < 2.0]
    key = next(m for m in short if m.arbitration_id == WHEEL_ID and m.timestamp - t0 > 1.0)
    burst = [can.Message(timestamp=key.timestamp + 0.01 * (i + 1) / 10_001, arbitration_id=WHEEL_ID, data=key.data)
             for i in range(10_000)]
    merged = sorted(short + burst, key=lambda m: m.timestamp)
    res = replay(write_lines(tmp_path / "burst.log", [candump_line(m) for m in merged]), make_full_core(),
                 compiled=compiled)
    t = [c[0] for c in commands(res)]
    assert min(b - a for a, b in zip(t, t[1:])) >= PERIOD - 1e-6
    assert res.summary["key_bursts"] >= 10_000 - 1
    assert len(t) == pytest.approx((short[-1].timestamp - t0) / PERIOD, abs=2)


@pytest.mark.parametrize("case", ["empty", "backwards"])
def test_replay_warns_about_an_empty_log_or_times_going_backwards_and_strict_fails(tmp_path, frames, case):
    from monitor.cli import main

    t0 = frames[0].timestamp
    short = [m for m in frames if m.timestamp - t0 < 0.5]
    if case == "empty":
        lines = []
    else:
        lines = [candump_line(m) for m in short]
        lines[20], lines[21] = lines[21], lines[20]  # two frames out of order (different IDs, 1 ms apart or less)
        lines[40] = candump_line(short[40], f"{short[40].timestamp - 0.5:.6f}")  # and one half a second back
    path = tmp_path / f"{case}.log"
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    args = ["replay", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--jobs", "1"]
    assert main(args) == 0
    summary = _strict_json((tmp_path / "out" / case / "summary.json").read_text())
    assert len(summary["warnings"]) == 1
    assert ("no frames" in summary["warnings"][0]) if case == "empty" else ("2 frame(s) stamped before" in summary["warnings"][0])
    assert main(args + ["--strict"]) == 3


@pytest.mark.parametrize("max_frames", [65536, 7])
def test_one_frame_jumping_ahead_is_rejected_but_a_silence_of_the_log_is_kept(tmp_path, frames, max_frames):
    """A lone frame 40 s ahead (then the log goes on) is rejected; a real
    silence of 5 s (every frame after it at the new time) passes; the same
    whichever way the log is read, a held frame crossing a block's end too."""
    from monitor.replay.logread import LogSource

    t0 = frames[0].timestamp
    short = [m for m in frames if m.timestamp - t0 < 1.0]
    lines = [candump_line(m) for m in short[:50]]
    lines.append(candump_line(short[50], f"{short[50].timestamp + 40.0:.6f}"))  # line 51: alone 40 s ahead
    lines += [candump_line(m) for m in short[51:100]]
    lines += [candump_line(m, f"{m.timestamp + 5.0:.6f}") for m in short[100:]]  # a 5 s silence, then on
    path = write_lines(tmp_path / "jump.log", lines)
    by_line = LogSource(path)
    msgs = list(by_line)
    blocks = list(LogSource(path).blocks(max_frames))
    times = [t for b in blocks for t in b.t.tolist()]
    assert times == [m.timestamp for m in msgs]
    assert len(msgs) == len(short) - 1 and [p.where for p in by_line.problems] == ["line 51"]
    assert msgs[-1].timestamp == pytest.approx(short[-1].timestamp + 5.0)
