"""Per-message supervision: timeout, alive counter, CRC, length, range,
qualifier, debouncing and counters; random frames never raise."""

from __future__ import annotations

import random

import can
import pytest

from monitor.busio.signals import SignalStatus
from monitor.busio.supervision import FrameStatus, MessageSupervisor, classify_counter

WHEELS = {"WheelSpeed_FL": 60.0, "WheelSpeed_FR": 60.0, "WheelSpeed_RL": 60.0, "WheelSpeed_RR": 60.0}
PERIOD = 0.01  # WheelSpeeds GenMsgCycleTime


def send_wheels(enc, dec, t, **kw):
    return dec.feed(enc.encode("WheelSpeeds", WHEELS, timestamp=t, **kw))


@pytest.mark.parametrize(
    "previous, received, expected",
    [
        (None, 7, FrameStatus.OK),
        (3, 4, FrameStatus.OK),
        (14, 0, FrameStatus.OK),  # Profile 1 wraps 14 -> 0
        (3, 3, FrameStatus.REPEATED),
        (3, 5, FrameStatus.OK_SOME_LOST),
        (13, 0, FrameStatus.OK_SOME_LOST),
        (3, 6, FrameStatus.WRONG_SEQUENCE),
        (3, 2, FrameStatus.WRONG_SEQUENCE),  # backwards
        (3, 15, FrameStatus.WRONG_SEQUENCE),  # 15 is not used under Profile 1
    ],
)
def test_classify_counter_profile1(previous, received, expected):
    assert classify_counter(previous, received, modulus=15, max_delta=2) is expected


def test_plain_counter_uses_modulus_16():
    assert classify_counter(15, 0, modulus=16, max_delta=2) is FrameStatus.OK
    assert classify_counter(14, 15, modulus=16, max_delta=2) is FrameStatus.OK


def test_stale_message_invalid_within_three_periods(car_encoder, decoder):
    for k in range(10):
        assert send_wheels(car_encoder, decoder, k * PERIOD) is FrameStatus.OK
    last = 9 * PERIOD
    assert decoder.snapshot(last + 2.9 * PERIOD)["wheel_speed_fl"].status is SignalStatus.OK
    stale = decoder.snapshot(last + 3.0 * PERIOD + 1e-6)
    for w in ("fl", "fr", "rl", "rr"):
        assert stale[f"wheel_speed_{w}"].status is SignalStatus.TIMEOUT
        assert stale[f"wheel_speed_{w}"].timestamp == pytest.approx(last)
    # other messages' signals were never received
    assert stale["yaw_rate"].status is SignalStatus.MISSING


def test_slow_message_timeout_scales_with_its_period(car_encoder, decoder):
    # FrictionEstimate runs at 10 Hz: 3 periods = 0.3 s
    decoder.feed(car_encoder.encode("FrictionEstimate", {"RoadFriction": 0.5}, timestamp=1.0))
    assert decoder.snapshot(1.29)["friction_estimate"].status is SignalStatus.OK
    assert decoder.snapshot(1.31)["friction_estimate"].status is SignalStatus.TIMEOUT


def test_repeated_counter_detected_counted_and_debounced(car_encoder, decoder):
    for k in range(5):
        send_wheels(car_encoder, decoder, k * PERIOD)
    t = 5 * PERIOD
    assert send_wheels(car_encoder, decoder, t, counter=4) is FrameStatus.REPEATED  # counter 4 was the last
    assert decoder.snapshot(t)["wheel_speed_fl"].status is SignalStatus.OK  # one failure is tolerated
    assert send_wheels(car_encoder, decoder, t + PERIOD, counter=4) is FrameStatus.REPEATED
    assert decoder.snapshot(t + PERIOD)["wheel_speed_fl"].status is SignalStatus.COUNTER
    c = decoder.counters()
    assert c.rejected == {"repeated": 2}
    assert c.messages["WheelSpeeds"].by_status == {"ok": 5, "repeated": 2}
    # valid again only after 3 consecutive good frames
    for k, expected in enumerate([SignalStatus.COUNTER, SignalStatus.COUNTER, SignalStatus.OK]):
        tk = t + (1.5 + k) * PERIOD  # within the timeout of the last good frame
        assert send_wheels(car_encoder, decoder, tk, counter=5 + k) is FrameStatus.OK
        assert decoder.snapshot(tk)["wheel_speed_fl"].status is expected


def test_skipped_counter_some_lost_and_wrong_sequence(car_encoder, decoder):
    for k in range(3):
        send_wheels(car_encoder, decoder, k * PERIOD)  # counters 0, 1, 2
    assert send_wheels(car_encoder, decoder, 3 * PERIOD, counter=4) is FrameStatus.OK_SOME_LOST  # 3 lost
    assert send_wheels(car_encoder, decoder, 4 * PERIOD, counter=10) is FrameStatus.WRONG_SEQUENCE
    # resynchronised on 10: 11 is in sequence again
    assert send_wheels(car_encoder, decoder, 5 * PERIOD, counter=11) is FrameStatus.OK
    c = decoder.counters()
    assert c.lost == 1
    assert c.rejected == {"wrong_sequence": 1}
    assert c.messages["WheelSpeeds"].by_status == {"ok": 4, "ok_some_lost": 1, "wrong_sequence": 1}
    assert decoder.snapshot(5 * PERIOD)["wheel_speed_fl"].status is SignalStatus.OK


def test_bad_crc_detected_counted_and_data_discarded(car_encoder, decoder):
    send_wheels(car_encoder, decoder, 0.0)
    bad = car_encoder.encode("WheelSpeeds", {**WHEELS, "WheelSpeed_FL": 120.0}, timestamp=PERIOD, corrupt_crc=True)
    assert decoder.feed(bad) is FrameStatus.CRC_ERROR
    snap = decoder.snapshot(PERIOD)
    assert snap["wheel_speed_fl"].value == pytest.approx(60.0 / 3.6 / 0.32)  # corrupted frame not used
    # a flipped payload bit with the original CRC is caught as well
    frame = car_encoder.encode("WheelSpeeds", WHEELS, timestamp=2 * PERIOD)
    data = bytearray(frame.data)
    data[5] ^= 0x10
    frame.data = data
    assert decoder.feed(frame) is FrameStatus.CRC_ERROR
    assert decoder.snapshot(2 * PERIOD)["wheel_speed_fl"].status is SignalStatus.CRC
    assert decoder.counters().rejected == {"crc_error": 2}


def test_wrong_data_id_is_a_crc_error(default_config, default_mapping, decoder):
    # the same payload protected with another message's data ID (masquerade)
    from monitor.busio.encoder import FrameEncoder
    from monitor.busio.mapping import ProtectionSpec

    real = default_mapping.messages["WheelSpeeds"].protection
    fake = ProtectionSpec("e2e_p01", real.counter, real.crc, real.crc_byte, 0x10B1, real.modulus, real.max_delta)
    enc = FrameEncoder(default_mapping.database, {"WheelSpeeds": fake})
    assert decoder.feed(enc.encode("WheelSpeeds", WHEELS)) is FrameStatus.CRC_ERROR


def test_length_check(car_encoder, decoder):
    frame = car_encoder.encode("WheelSpeeds", WHEELS, timestamp=0.0)
    short = can.Message(arbitration_id=frame.arbitration_id, is_extended_id=False, data=frame.data[:6], timestamp=0.0)
    assert decoder.feed(short) is FrameStatus.LENGTH_ERROR
    assert decoder.counters().rejected == {"length_error": 1}


def test_range_check_per_signal(car_encoder, decoder):
    # raw 8191 * 0.03125 = 255.97 km/h > database maximum 250: signal not available
    frame = car_encoder.encode("WheelSpeeds", {**WHEELS, "WheelSpeed_RR": 255.96875}, timestamp=0.0, strict=False)
    assert decoder.feed(frame) is FrameStatus.OK
    snap = decoder.snapshot(0.0)
    assert snap["wheel_speed_rr"].status is SignalStatus.RANGE
    assert snap["wheel_speed_fl"].status is SignalStatus.OK
    assert decoder.counters().range_violations == 1


def test_sensor_qualifier_marks_signals_invalid(car_encoder, decoder):
    frame = car_encoder.encode("YawRateAccel", {"YawRate": 5.0, "YawRateAccel_Qualifier": "INITIALIZING"}, timestamp=0.0)
    assert decoder.feed(frame) is FrameStatus.OK
    snap = decoder.snapshot(0.0)
    assert snap["yaw_rate"].status is SignalStatus.INVALID
    assert snap["accel_y"].status is SignalStatus.INVALID


def test_gap_longer_than_timeout_needs_recovery(car_encoder, decoder):
    for k in range(3):
        send_wheels(car_encoder, decoder, k * PERIOD)
    t = 1.0  # long gap; the counter is resynchronised, no WRONG_SEQUENCE
    assert send_wheels(car_encoder, decoder, t, counter=9) is FrameStatus.OK
    assert decoder.snapshot(t)["wheel_speed_fl"].status is SignalStatus.TIMEOUT
    send_wheels(car_encoder, decoder, t + PERIOD, counter=10)
    assert decoder.snapshot(t + PERIOD)["wheel_speed_fl"].status is SignalStatus.TIMEOUT
    send_wheels(car_encoder, decoder, t + 2 * PERIOD, counter=11)
    assert decoder.snapshot(t + 2 * PERIOD)["wheel_speed_fl"].status is SignalStatus.OK
    assert decoder.counters().timeouts == 1


def test_failures_within_window_but_not_consecutive_invalidate():
    sup = MessageSupervisor(0.03, failure_window=8, failures_to_invalid=2, good_frames_to_recover=3)
    t = 0.0
    sup.accepted(t)
    sup.failed(FrameStatus.CRC_ERROR)
    for _ in range(3):
        t += 0.01
        sup.accepted(t)
    assert sup.status(t) is SignalStatus.OK
    sup.failed(FrameStatus.CRC_ERROR)  # second failure within 8 frames
    assert sup.status(t) is SignalStatus.CRC


def test_unknown_and_error_frames_are_counted_and_ignored(decoder):
    assert decoder.feed(can.Message(arbitration_id=0x7FF, data=b"\x00" * 8)) is None
    assert decoder.feed(can.Message(arbitration_id=0xB0, is_extended_id=True, data=b"\x00" * 8)) is None
    assert decoder.feed(can.Message(arbitration_id=0xB0, is_error_frame=True, is_extended_id=False)) is None
    c = decoder.counters()
    assert (c.unknown, c.ignored, c.received) == (2, 1, 0)


def _random_field_values(message, rng):
    """Random raw values over each field's whole width (in and out of range)."""
    out = {}
    for s in message.signals:
        lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
        out[s.name] = rng.randint(lo, hi) * s.scale + s.offset
    return out


def test_10000_random_frames_raise_nothing(decoder, default_mapping, car_encoder):
    """A third random IDs/DLCs/payloads, a third mapped IDs with the right DLC
    and random payloads, a third well-protected frames with random field values
    and random counters: nothing raises, everything is accounted for."""
    rng = random.Random(2024)
    specs = list(default_mapping.messages.values())
    t = 0.0
    statuses = set()
    for i in range(10_000):
        t += rng.random() * 0.002
        kind = i % 3
        spec = rng.choice(specs)
        if kind == 0:
            fid = spec.frame_id if rng.random() < 0.5 else rng.randrange(0x800)
            msg = can.Message(arbitration_id=fid, is_extended_id=rng.random() < 0.05,
                              is_remote_frame=rng.random() < 0.01,
                              data=bytes(rng.randrange(256) for _ in range(rng.randrange(9))), timestamp=t)
        elif kind == 1:
            msg = can.Message(arbitration_id=spec.frame_id, is_extended_id=False,
                              data=bytes(rng.randrange(256) for _ in range(spec.message.length)), timestamp=t)
        else:
            values = _random_field_values(spec.message, rng)
            msg = car_encoder.encode(spec.name, values, timestamp=t, strict=False,
                                     counter=rng.randrange(16) if rng.random() < 0.3 else None)
        statuses.add(decoder.feed(msg))
        if rng.random() < 0.01:
            snap = decoder.snapshot(t)
            assert all(v.status in SignalStatus for v in snap.values())
    c = decoder.counters()
    assert c.received + c.unknown + c.ignored == 10_000
    assert c.rejected.get("crc_error", 0) > 3000  # random payloads fail the CRC
    assert c.rejected.get("length_error", 0) > 1000
    assert c.rejected.get("wrong_sequence", 0) > 100
    assert c.accepted > 2000 and c.range_violations > 100
    assert {FrameStatus.CRC_ERROR, FrameStatus.OK, FrameStatus.WRONG_SEQUENCE, None} <= statuses


def test_snapshots_taken_every_cycle_equal_a_fresh_decoders_under_faults(default_mapping):
    """The decoder keeps each signal's SignalValue from its last frame and
    reuses the one it made under a message-level status (timeout, counter,
    CRC) while nothing changes. A decoder that took a snapshot every 10 ms
    through gaps, corrupted, repeated and dropped frames must answer as a
    fresh decoder fed the same frames: a kept value that went stale (or one
    made under an old status) fails this."""
    import math
    import pathlib

    from monitor.busio.decoder import SignalDecoder
    from monitor.replay.logread import LogSource

    log = pathlib.Path(__file__).resolve().parents[1] / "replay" / "constant_radius_55kmh_mu1.0_excitation.log.gz"
    rng = random.Random(5)
    frames = []
    for k, msg in enumerate(LogSource(log)):
        if len(frames) >= 2500:
            break
        u = rng.random()
        if 300 < k < 420 or 1500 < k < 1530:
            continue  # two gaps: every message times out, then recovers
        if u < 0.02:
            data = bytearray(msg.data)
            data[-1] ^= 0x5A  # a corrupted payload: CRC error where protected, a range/value change elsewhere
            msg = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, data=bytes(data),
                              is_extended_id=msg.is_extended_id)
        elif u < 0.04:
            frames.append(msg)  # sent twice: a repeated counter
        elif u < 0.06:
            continue  # lost
        frames.append(msg)
    t0 = frames[0].timestamp
    checks = sorted(rng.sample(range(1, int((frames[-1].timestamp - t0) / 0.01)), 12))
    every = SignalDecoder(default_mapping)
    i = 0
    compared = statuses = 0
    seen: set = set()
    for k in range(1, checks[-1] + 1):
        t = t0 + 0.01 * k
        while i < len(frames) and frames[i].timestamp <= t:
            every.feed(frames[i])
            i += 1
        snap = every.snapshot(t)
        if k not in checks:
            continue
        fresh = SignalDecoder(default_mapping)
        for m in frames[:i]:
            fresh.feed(m)
        ref = fresh.snapshot(t)
        assert set(snap) == set(ref)
        for name in ref:
            a, b = snap[name], ref[name]
            assert a.status is b.status, (k, name)
            assert (a.value == b.value) or (math.isnan(a.value) and math.isnan(b.value)), (k, name)
            assert (a.timestamp == b.timestamp) or (math.isnan(a.timestamp) and math.isnan(b.timestamp)), (k, name)
            compared += 1
            statuses += a.status is not SignalStatus.OK
            seen.add(a.status)
    assert compared > 200 and statuses > 20 and len(seen) >= 2  # faults were visible in the compared snapshots


def test_the_rules_compiled_for_the_replay_answer_as_the_python_ones():
    """The replay's block path runs the supervision rules as numba compiles
    them (monitor.busio.block_decoder), on int64 state with the failure
    history as a 64-bit pattern; over random states, windows up to 64 frames
    and times with NaN and inf, every rule answers bit for bit as the Python
    functions the decoder calls."""
    import math

    import numba

    from monitor.busio import supervision as sv
    from monitor.busio.block_decoder import _int64_bits

    @numba.njit
    def compiled(h, valid, reason, run, mask, k, recover, failure, last, c, modulus, max_delta, received, t, t_good,
                 timeout, n, length, check):
        return (sv.after_failure(h, valid, reason, mask, k, failure), sv.after_good(h, valid, reason, run, mask, recover),
                sv.counter_check(last, c, modulus, max_delta), sv.message_status(received, valid, reason, t, t_good,
                                                                                 timeout),
                sv.stale(received, t, t_good, timeout), sv.timed_out(run), sv.bad_time(t),
                sv.length_error(n, length, check))

    rng = random.Random(11)
    failures = [code for code, reason in enumerate(sv.FAILURE_CODE) if reason >= 0]
    times = [0.0, 0.01, -0.02, 1e9, math.nan, math.inf, -math.inf]
    for _ in range(3000):
        window = rng.choice([1, 2, 8, 63, 64])
        mask = (1 << window) - 1
        h = rng.getrandbits(64) & mask
        valid, received, check = rng.random() < 0.5, rng.random() < 0.7, rng.random() < 0.5
        reason, run = rng.randrange(len(sv.SIGNAL_STATUSES)), rng.randrange(5)
        k, recover, failure = rng.randint(1, window), rng.randint(1, 5), rng.choice(failures)
        modulus = rng.choice([15, 16, 256])
        last, c, max_delta = rng.randrange(-1, modulus), rng.randrange(-2, modulus + 2), rng.randrange(1, 4)
        t, t_good, timeout = rng.choice(times), rng.choice(times), rng.choice([0.03, math.inf])
        n, length = rng.randrange(9), rng.randrange(1, 9)
        py = (sv.after_failure(h, valid, reason, mask, k, failure), sv.after_good(h, valid, reason, run, mask, recover),
              sv.counter_check(last, c, modulus, max_delta), sv.message_status(received, valid, reason, t, t_good,
                                                                               timeout),
              sv.stale(received, t, t_good, timeout), sv.timed_out(run), sv.bad_time(t),
              sv.length_error(n, length, check))
        got = compiled(_int64_bits(h), valid, reason, run, _int64_bits(mask), k, recover, failure, last, c, modulus,
                       max_delta, received, t, t_good, timeout, n, length, check)
        (fh, fv, fr), (gh, gv, gr, grun) = py[0], py[1]
        want = ((_int64_bits(fh), fv, fr), (_int64_bits(gh), gv, gr, grun)) + py[2:]
        assert got == want, (h, window, valid, reason, failure)
