"""Derived canonical signals: T and b_f from front and rear torque requests."""

from __future__ import annotations

import pytest

from monitor.busio.decoder import SignalDecoder
from monitor.busio.derived import excitation_front_bias, excitation_torque
from monitor.busio.signals import SignalStatus


@pytest.mark.parametrize("T, bf", [(400.0, 0.5), (1200.0, 0.3), (600.0, 0.7), (200.0, 1.0)])
def test_t_and_bias_inverse_of_axle_split(T, bf):
    front, rear = bf * T, -(1.0 - bf) * T  # the excitation: +b_f T front, -(1 - b_f) T rear
    assert excitation_torque(front, rear) == pytest.approx(T)
    assert excitation_front_bias(front, rear) == pytest.approx(bf)


def test_zero_torque_bias_is_force_neutral():
    assert excitation_front_bias(0.0, 0.0) == 0.5


def test_decoder_derives_t_and_bias(derived_request_mapping, car_encoder):
    dec = SignalDecoder(derived_request_mapping)
    dec.feed(car_encoder.encode("ExcitationRequest", {"RequestedFrontTorque": 240, "RequestedRearTorque": -560}, timestamp=1.0))
    snap = dec.snapshot(1.0)
    assert snap["requested_torque"].value == pytest.approx(800.0)
    assert snap["requested_bias"].value == pytest.approx(0.3)
    assert snap["requested_bias"].status is SignalStatus.OK
    assert snap["requested_torque"].timestamp == 1.0
    # inputs stale -> derived stale
    assert dec.snapshot(1.1)["requested_torque"].status is SignalStatus.TIMEOUT
