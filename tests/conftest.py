"""Shared pytest fixtures: the default config and mapping, fresh encoders and
decoders, and a python-can 'virtual' bus pair (one side plays the car, the
other is the monitor's) with a channel name unique to each test, so tests
never hear each other and need no kernel CAN support."""

from __future__ import annotations

import uuid

import can
import pytest

from monitor.busio.decoder import SignalDecoder
from monitor.busio.encoder import FrameEncoder
from monitor.config.loader import default_config_path, load_config_and_mapping


@pytest.fixture(scope="session")
def default_config_and_mapping():
    """(StabmonConfig, ResolvedMapping) of config/default.yaml."""
    return load_config_and_mapping(default_config_path())


@pytest.fixture(scope="session")
def default_config(default_config_and_mapping):
    return default_config_and_mapping[0]


@pytest.fixture(scope="session")
def default_mapping(default_config_and_mapping):
    return default_config_and_mapping[1]


@pytest.fixture(scope="session")
def derived_request_mapping(default_config):
    """The default mapping with the requested T and b_f derived from the
    front and rear torque requests (monitor.busio.derived) instead of mapped."""
    import dataclasses

    from monitor.busio.config import DerivedSignalConfig
    from monitor.busio.mapping import resolve_mapping

    mapping_cfg = default_config.mapping
    signals = {k: v for k, v in mapping_cfg.signals.items() if k not in ("requested_torque", "requested_bias")}
    axle_requests = ("requested_front_torque", "requested_rear_torque")
    derived = {
        "requested_torque": DerivedSignalConfig("excitation_torque", axle_requests),
        "requested_bias": DerivedSignalConfig("excitation_front_bias", axle_requests),
    }
    cfg = dataclasses.replace(default_config, mapping=dataclasses.replace(mapping_cfg, signals=signals, derived=derived))
    object.__setattr__(cfg, "source", default_config.source)
    return resolve_mapping(cfg)


@pytest.fixture
def car_encoder(default_config, default_mapping) -> FrameEncoder:
    """Encoder of the car's input frames (counter + CRC), fresh counters."""
    return FrameEncoder.from_config(default_config, default_mapping)


@pytest.fixture
def decoder(default_config, default_mapping) -> SignalDecoder:
    """A fresh decoder of the default mapping."""
    return SignalDecoder.from_config(default_config, default_mapping)


@pytest.fixture
def bus_pair():
    """(car_bus, monitor_bus) on a python-can virtual channel of their own."""
    channel = f"stabmon-test-{uuid.uuid4().hex}"
    car = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    monitor = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        yield car, monitor
    finally:
        car.shutdown()
        monitor.shutdown()
