"""Every message of the default database round-trips through the encoder and
back (cantools and our shift/mask plans), and the decoder turns frames sent
over a virtual bus into the right SI values."""

from __future__ import annotations

import math
import os
import random

import pytest

from monitor.busio.bitcodec import FieldLayout
from monitor.busio.database import load_database
from monitor.busio.encoder import FrameEncoder
from monitor.busio.signals import SignalStatus

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_DBC = os.path.join(ROOT, "dbc", "stabmon.dbc")


def _random_physical(sig, rng: random.Random) -> float:
    """A representable value inside the signal's [min, max]."""
    lo = sig.minimum if sig.minimum is not None else sig.offset
    hi = sig.maximum if sig.maximum is not None else sig.offset + sig.scale * ((1 << sig.length) - 1)
    raw_lo = math.ceil((lo - sig.offset) / sig.scale - 1e-9)
    raw_hi = math.floor((hi - sig.offset) / sig.scale + 1e-9)
    if sig.choices:
        return float(rng.choice(sorted(int(k) for k in sig.choices if raw_lo <= int(k) <= raw_hi)))
    return rng.randint(raw_lo, raw_hi) * sig.scale + sig.offset


def _skip_protection(sig, prot) -> bool:
    return (prot.counter is not None and sig.name == prot.counter.name) or (prot.crc is not None and sig.name == prot.crc.name)


@pytest.mark.parametrize("name", [m.name for m in load_database(DEFAULT_DBC).messages])
def test_every_default_message_round_trips(name):
    db = load_database(DEFAULT_DBC)
    enc = FrameEncoder(db)
    message = db.get_message_by_name(name)
    prot = enc.protection(name)
    rng = random.Random(name)
    for trial in range(50):
        values = {s.name: _random_physical(s, rng) for s in message.signals if not _skip_protection(s, prot)}
        frame = enc.encode(name, values)
        assert frame.arbitration_id == message.frame_id and not frame.is_extended_id
        assert len(frame.data) == message.length
        decoded = db.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
        for sig in message.signals:
            layout = FieldLayout.from_signal(sig, message.length)
            le = int.from_bytes(frame.data, "little")
            be = int.from_bytes(frame.data, "big")
            assert layout.physical(le, be) == pytest.approx(decoded[sig.name], abs=1e-9)
            if sig.name in values:
                assert decoded[sig.name] == pytest.approx(values[sig.name], abs=sig.scale * 1e-6)
        if prot.counter is not None:
            assert decoded[prot.counter.name] == trial % prot.modulus


def _dbc_files() -> list[str]:
    files = [DEFAULT_DBC]
    try:
        import opendbc

        base = os.path.join(os.path.dirname(opendbc.__file__), "dbc")
        for f in ("hyundai_2015_ccan.dbc", "volvo_v60_2015_pt.dbc", "cadillac_ct6_powertrain.dbc"):
            if os.path.exists(os.path.join(base, f)):
                files.append(os.path.join(base, f))
    except ImportError:
        pass
    return files


@pytest.mark.parametrize("path", _dbc_files(), ids=os.path.basename)
def test_shift_mask_plans_equal_cantools(path):
    """FieldLayout (both byte orders, signed, scaled) == cantools on random payloads."""
    db = load_database(path, strict=False)
    rng = random.Random(path)
    checked = 0
    for message in db.messages:
        if message.is_multiplexed():
            continue
        layouts = []
        for sig in message.signals:
            try:
                layouts.append((sig, FieldLayout.from_signal(sig, message.length)))
            except ValueError:
                continue  # float signals take cantools' path
        for _ in range(20):
            data = bytes(rng.randrange(256) for _ in range(message.length))
            decoded = message.decode(data, decode_choices=False, scaling=True)
            le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
            for sig, lay in layouts:
                assert lay.physical(le, be) == pytest.approx(decoded[sig.name], rel=1e-12, abs=1e-9), (message.name, sig.name)
                checked += 1
    assert checked > 100
    if "volvo" in path:
        assert any(s.byte_order == "big_endian" for m in db.messages for s in m.signals)


def test_layout_insert_is_inverse_of_raw():
    db = load_database(DEFAULT_DBC)
    msg = db.get_message_by_name("ExcitationRequest")
    sig = msg.get_signal_by_name("RequestedRearTorque")  # 12-bit signed
    lay = FieldLayout.from_signal(sig, msg.length)
    for raw in (-2048, -1, 0, 1, 2047):
        le, be = lay.insert(0, 0, raw)
        assert lay.raw(le, be) == raw


# --- SI values through the decoder, over a virtual bus ------------------------------

CAR_VALUES = {
    "WheelSpeeds": {"WheelSpeed_FL": 72.0, "WheelSpeed_FR": 73.0, "WheelSpeed_RL": 71.5, "WheelSpeed_RR": 72.5},
    "YawRateAccel": {"YawRate": 15.0, "LongitudinalAccel": -0.5, "LateralAccel": 4.0},
    "SteeringAngle": {"SteeringWheelAngle": -30.0, "SteeringWheelRate": 20.0},
    "EngineStatus": {"EngineGear": 3, "EngineTorque": 150.0, "EngineSpeed": 3000.0, "FrontAxleTorque": 2000.0},
    "BrakePressures": {"BrakePressure_FL": 0.0, "BrakePressure_FR": 0.0, "BrakePressure_RL": 20.0, "BrakePressure_RR": 21.0},
    "BrakePedal": {"BrakePedalPressed": 1, "MasterCylinderPressure": 35.5},
    "EscAbsStatus": {"AbsActive": 1},
    "FrictionEstimate": {"RoadFriction": 0.45, "RoadFrictionQuality": 0.8},
    "ExcitationRequest": {"ExcitationRequested": 1, "ExcitationActive": 1, "RequestedTorque": 600.0,
                          "RequestedFrontBias": 0.6, "RequestedFrontTorque": 360.0, "RequestedRearTorque": -240.0},
    "InsMotion": {"SideslipAngle": 2.5, "LateralVelocity": 0.8, "GroundSpeed": 72.0},
}

RE = 0.32
DEG = math.pi / 180.0
EXPECTED_SI = {
    "wheel_speed_fl": 72.0 / 3.6 / RE, "wheel_speed_rr": 72.5 / 3.6 / RE,
    "yaw_rate": 15.0 * DEG, "accel_x": -0.5, "accel_y": 4.0,
    "steering_wheel_angle": -30.0 * DEG, "steering_wheel_rate": 20.0 * DEG,
    "gear": 3.0, "engine_torque": 150.0, "engine_speed": 3000.0 * 2 * math.pi / 60, "front_axle_torque": 2000.0,
    "brake_pressure_rl": 20.0e5, "brake_pressure_rr": 21.0e5, "brake_pressure_fl": 0.0,
    "brake_pressure_master": 35.5e5, "brake_pedal": 1.0, "abs_active": 1.0, "esc_active": 0.0,
    "friction_estimate": 0.45, "friction_quality": 0.8, "excitation_request": 1.0, "excitation_active": 1.0,
    "requested_torque": 600.0, "requested_bias": 0.6, "requested_front_torque": 360.0, "requested_rear_torque": -240.0,
    "sideslip_angle": 2.5 * DEG, "lateral_velocity": 0.8, "ground_speed": 20.0,
}


def test_virtual_bus_decode_to_si(bus_pair, car_encoder, decoder):
    car, monitor = bus_pair
    for name, values in CAR_VALUES.items():
        car.send(car_encoder.encode(name, values))
    received = 0
    while (msg := monitor.recv(timeout=1.0)) is not None:
        decoder.feed(msg)
        received += 1
        if received == len(CAR_VALUES):
            break
    assert received == len(CAR_VALUES)
    snap = decoder.snapshot(msg.timestamp)
    for name, expected in EXPECTED_SI.items():
        sv = snap[name]
        assert sv.status is SignalStatus.OK, (name, sv)
        assert sv.value == pytest.approx(expected, rel=1e-3, abs=1e-3), name
    assert snap["tcs_active"].value == 0.0
    assert snap["not_a_signal"].status is SignalStatus.NOT_MAPPED
    counters = decoder.counters()
    assert counters.received == counters.accepted == len(CAR_VALUES)
    assert not counters.rejected
