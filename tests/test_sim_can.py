"""The simulated car's CAN output: frames decode back (cantools) to the
true signals within the DBC quantization, at the DBC rates, with alive
counters and E2E Profile 1 CRCs; candump logs read back; the monitor's
command is read with its CRC checked."""

from __future__ import annotations

import math
from collections import Counter, defaultdict

import can
import cantools
import numpy as np
import pytest
from e2e import p01 as e2e_p01

from monitor.busio.encoder import FrameEncoder
from monitor.busio.outputs import Command, MonitorCommandEncoder
from monitor.replay.logread import LogSource
from monitor.sim import plant_kernel as K
from monitor.sim.can_output import MonitorCommandReader, write_candump
from monitor.sim.car import DEFAULT_DBC, CarSetup, SimulatedCar
from monitor.sim.manoeuvres import ExcitationSchedule, constant_radius
from monitor.sim.sensors import SensorNoise

DB = cantools.database.load_file(str(DEFAULT_DBC))


def _quantum(message: str, signal: str) -> float:
    return DB.get_message_by_name(message).get_signal_by_name(signal).scale


@pytest.fixture(scope="module")
def run_with_records():
    """(car, [(frames, record, t0) per control period]) of a constant-radius
    run with an excitation, ideal sensors and no bus jitter."""
    setup = CarSetup(noise=SensorNoise.none(), bus_jitter_s=0.0, send_ins=True)
    exc = ExcitationSchedule(torque_nm=700.0, bias=0.4, start_s=1.0, ramp_s=0.2, hold_s=0.8)
    car = SimulatedCar(constant_radius(40.0, 1.0, excitation=exc, duration_s=3.0), setup)
    periods = []
    while not car.finished:
        t0 = car.time
        frames = car.step()
        periods.append((frames, car.last_record, t0, car.last_excitation))
    return car, periods


def test_frames_decode_to_the_true_signals_within_quantization(run_with_records):
    car, periods = run_with_records
    re = car.setup.plant.vehicle.wheel_radius_m
    kf, _, kr, _ = car.setup.plant.brake_gains_nm_per_pa()
    checked = Counter()
    for frames, rec, t0, exc in periods:
        for msg in frames:
            m = DB.get_message_by_frame_id(msg.arbitration_id)
            d = m.decode(msg.data, decode_choices=False)
            k = int(round((msg.timestamp - t0) / car.setup.plant.step_s)) - 1
            row = rec.data[k]

            def close(signal, true_value):
                q = _quantum(m.name, signal)
                assert abs(d[signal] - true_value) <= 0.5 * q + 1e-9 * max(1.0, abs(true_value)), (m.name, signal, d[signal], true_value)
                checked[m.name] += 1

            if m.name == "WheelSpeeds":
                for i, w in enumerate(("FL", "FR", "RL", "RR")):
                    close(f"WheelSpeed_{w}", abs(row[K.R_W + i]) * re * 3.6)
            elif m.name == "YawRateAccel":
                close("YawRate", math.degrees(row[K.R_R]))
                close("LongitudinalAccel", row[K.R_AX])
                close("LateralAccel", row[K.R_AY])
                assert d["YawRateAccel_Qualifier"] == 0
            elif m.name == "SteeringAngle":
                close("SteeringWheelAngle", math.degrees(row[K.R_SW]))
            elif m.name == "EngineStatus":
                close("EngineTorque", row[K.R_TE])
                close("EngineSpeed", row[K.R_ENGINE_SPEED] * 60 / (2 * math.pi))
                close("FrontAxleTorque", row[K.R_TP])
                assert 1 <= d["EngineGear"] <= 8
            elif m.name == "BrakePressures":
                for i, (w, k_gain) in enumerate(zip(("FL", "FR", "RL", "RR"), (kf, kf, kr, kr))):
                    close(f"BrakePressure_{w}", row[K.R_TB + i] / k_gain * 1e-5)
            elif m.name == "ExcitationRequest":
                assert d["ExcitationRequested"] == int(exc.request)
                assert d["ExcitationActive"] == int(exc.active)
                close("RequestedTorque", exc.requested_torque)
                close("RequestedFrontBias", exc.bias)
                close("RequestedFrontTorque", exc.bias * exc.requested_torque)
                close("RequestedRearTorque", -(1 - exc.bias) * exc.requested_torque)
            elif m.name == "InsMotion":
                close("SideslipAngle", math.degrees(math.atan2(row[K.R_VY], row[K.R_VX])))
                close("LateralVelocity", row[K.R_VY])
                close("GroundSpeed", row[K.R_VX] * 3.6)
            elif m.name == "FrictionEstimate":
                close("RoadFriction", car.manoeuvre.mu)
    for name in ("WheelSpeeds", "YawRateAccel", "SteeringAngle", "EngineStatus", "BrakePressures",
                 "ExcitationRequest", "InsMotion", "FrictionEstimate"):
        assert checked[name] > 0, name
    # the excitation was requested and applied during the run
    assert any(exc.active for *_, exc in periods) and any(exc.request for *_, exc in periods)


def test_message_rates_follow_the_database(run_with_records):
    car, periods = run_with_records
    frames = [m for p in periods for m in p[0]]
    duration = car.time
    counts = Counter(DB.get_message_by_frame_id(m.arbitration_id).name for m in frames)
    for name, n in counts.items():
        period = DB.get_message_by_name(name).cycle_time / 1000.0
        assert n == pytest.approx(duration / period, abs=1), name
    assert set(counts) >= {"WheelSpeeds", "YawRateAccel", "SteeringAngle", "ExcitationRequest", "EngineStatus",
                           "BrakePressures", "BrakePedal", "EscAbsStatus", "FrictionEstimate", "InsMotion"}
    stamps = [m.timestamp for m in frames]
    assert stamps == sorted(stamps)


def test_counters_and_crcs_are_valid(run_with_records):
    _, periods = run_with_records
    encoder = FrameEncoder(DB)
    last = defaultdict(lambda: None)
    for frames, *_ in periods:
        for msg in frames:
            m = DB.get_message_by_frame_id(msg.arbitration_id)
            prot = encoder.protection(m.name)
            assert prot.crc_byte == 0 and prot.data_id == 0x1000 + m.frame_id
            assert e2e_p01.e2e_p01_check(bytearray(msg.data), prot.data_id), m.name  # independent reference
            c = m.decode(msg.data)[f"{m.name}_Counter"]
            if last[m.name] is not None:
                assert c == (last[m.name] + 1) % 15
            last[m.name] = c


def test_candump_log_reads_back(tmp_path, run_with_records):
    _, periods = run_with_records
    frames = [m for p in periods for m in p[0]]
    path = tmp_path / "run.log"
    assert write_candump(frames, path) == len(frames)
    first = path.read_text().splitlines()[0]
    assert first.startswith("(0.001000) can0 0B0#")
    back = list(LogSource(path))
    assert len(back) == len(frames)
    for a, b in zip(frames, back):
        assert a.arbitration_id == b.arbitration_id and bytes(a.data) == bytes(b.data)
        assert a.timestamp == pytest.approx(b.timestamp, abs=1e-6)
    assert [m.arbitration_id for m in can.LogReader(str(path))] == [m.arbitration_id for m in frames]


def test_monitor_command_reader_checks_crc_and_id():
    reader = MonitorCommandReader(DEFAULT_DBC)
    enc = MonitorCommandEncoder(FrameEncoder(DB))
    for command in Command:
        assert reader.read(enc.encode(command, "ARMED")) is command
    bad = enc.encode(Command.ACTIVATE, "ACTIVE")
    data = bytearray(bad.data)
    data[0] ^= 0x01
    assert reader.read(can.Message(arbitration_id=bad.arbitration_id, data=data, is_extended_id=False)) is None
    assert reader.read(can.Message(arbitration_id=0x0B0, data=bad.data, is_extended_id=False)) is None
    assert reader.read(can.Message(arbitration_id=bad.arbitration_id, data=bad.data[:4], is_extended_id=False)) is None


def test_sensor_noise_is_seeded_and_within_its_sigma():
    man = constant_radius(30.0, 1.0, duration_s=2.0)
    a = SimulatedCar(man, seed=7).run()
    b = SimulatedCar(man, seed=7).run()
    c = SimulatedCar(man, seed=8).run()
    assert [bytes(m.data) for m in a] == [bytes(m.data) for m in b]
    assert [bytes(m.data) for m in a] != [bytes(m.data) for m in c]
    quiet = SimulatedCar(man, CarSetup(noise=SensorNoise.none())).run()
    yaw = [DB.decode_message(m.arbitration_id, m.data)["YawRate"] for m in a if m.arbitration_id == 0x0B1]
    yaw0 = [DB.decode_message(m.arbitration_id, m.data)["YawRate"] for m in quiet if m.arbitration_id == 0x0B1]
    diff = np.array(yaw) - np.array(yaw0)
    noise = SensorNoise()
    assert abs(diff.std() - math.degrees(noise.yaw_rate)) < 0.3 * math.degrees(noise.yaw_rate)
    assert abs(diff.mean()) < 4 * math.degrees(noise.yaw_rate_bias)


def test_the_monitors_decoder_accepts_every_frame(run_with_records, decoder):
    """Through the project's own decoder and supervision (default config):
    no frame rejected, every required signal OK, values in SI match the truth."""
    car, periods = run_with_records
    for frames, _rec, _t0, _exc in periods:
        for msg in frames:
            decoder.feed(msg)
    counters = decoder.counters()
    assert counters.rejected == {} or sum(counters.rejected.values()) == 0, counters.rejected
    assert counters.unknown == 0
    frames, rec, t0, exc = periods[-1]
    snap = decoder.snapshot(frames[-1].timestamp)
    assert snap.problems() == {}
    row = rec.data[-1]
    assert snap.value("yaw_rate") == pytest.approx(row[K.R_R], abs=math.radians(0.02))
    assert snap.value("wheel_speed_rl") == pytest.approx(row[K.R_W + 2], abs=0.05)
    assert snap.value("accel_y") == pytest.approx(row[K.R_AY], abs=0.05)
    assert snap.value("steering_wheel_angle") == pytest.approx(row[K.R_SW], abs=math.radians(0.1))
