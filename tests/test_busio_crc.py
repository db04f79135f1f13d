"""E2E Profile 1 CRC8 (poly 0x1D) against the autosar-e2e reference package."""

import random

import pytest

e2e_p01 = pytest.importorskip("e2e.p01", reason="autosar-e2e (test extra) is not installed")
e2e_crc = pytest.importorskip("e2e.crc", reason="autosar-e2e (test extra) is not installed")

from monitor.busio.crc import crc8_sae_j1850, e2e_p01_crc, e2e_p01_start  # noqa: E402


def test_sae_j1850_check_value():
    # catalogue check value of CRC-8/SAE-J1850 over "123456789"
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(b"123456789") == e2e_crc.calculate_crc8(b"123456789")


@pytest.mark.parametrize("length", [2, 3, 5, 8])
def test_e2e_p01_crc_matches_autosar_e2e(length):
    rng = random.Random(length)
    for _ in range(300):
        data_id = rng.randrange(0x10000)
        data = bytearray(rng.randrange(256) for _ in range(length))
        ref = bytearray(data)
        e2e_p01.e2e_p01_protect(ref, data_id, increment_counter=False)  # CRC into byte 0
        assert e2e_p01_crc(data_id, ref, 0) == ref[0]


def test_crc_covers_data_id_low_then_high_byte():
    payload = bytearray(8)
    a = e2e_p01_crc(0x1234, payload, 0)
    b = e2e_p01_crc(0x3412, payload, 0)
    assert a != b  # byte order of the data ID matters
    ref = bytearray(payload)
    e2e_p01.e2e_p01_protect(ref, 0x1234, increment_counter=False)
    assert a == ref[0]


def test_crc_byte_itself_is_excluded():
    payload = bytearray(range(8))
    other = bytearray(payload)
    other[0] ^= 0xFF
    assert e2e_p01_crc(0x10B0, payload, 0) == e2e_p01_crc(0x10B0, other, 0)
    other[3] ^= 0x01
    assert e2e_p01_crc(0x10B0, payload, 0) != e2e_p01_crc(0x10B0, other, 0)


def test_start_register_rejects_bad_data_id():
    with pytest.raises(ValueError):
        e2e_p01_start(0x10000)


def test_encoder_frames_pass_the_reference_check(car_encoder):
    """Our encoder's frames (CRC byte 0, counter low nibble of byte 1) pass
    autosar-e2e's own Profile 1 check, counter advancing 0..14."""
    prot = car_encoder.protection("WheelSpeeds")
    counters = []
    for k in range(20):
        msg = car_encoder.encode("WheelSpeeds", {"WheelSpeed_FL": 50.0 + k})
        data = bytearray(msg.data)
        assert e2e_p01.e2e_p01_check(data, prot.data_id), k
        counters.append(data[1] & 0x0F)
    assert counters == [k % 15 for k in range(20)]
