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


@pytest.fixture(scope="session")
def default_lookup(default_config):
    """The region lookup of the default config's table."""
    from monitor.runtime.core import load_region_lookup

    return load_region_lookup(default_config)


@pytest.fixture(scope="session")
def make_full_core(default_config, default_mapping, default_lookup):
    """Makes a fresh core of the default config with its region table."""
    from monitor.runtime.core import build_core

    return lambda: build_core(default_config, default_mapping, lookup=default_lookup)


@pytest.fixture(scope="session")
def make_core(default_config, default_mapping):
    """Makes a fresh core of the default config without a region table
    (the lookup finds no region, so the monitor never ACTIVATEs): for tests of
    timing, frames, bookkeeping and fail-safety."""
    from monitor.busio.outputs import OutputSender
    from monitor.pipeline import Pipeline
    from monitor.runtime.core import MonitorCore, diagnostics_from_decision, key_message_ids

    def make() -> MonitorCore:
        return MonitorCore(SignalDecoder(default_mapping), Pipeline.from_config(default_config, None),
                           OutputSender.from_config(default_config, None, default_mapping),
                           key_message_ids(default_mapping, default_config.service.key_messages),
                           diagnostics_from_decision)

    return make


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
