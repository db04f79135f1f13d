"""The monitor's output frames: enums equal the DBC value tables, counter and
CRC filled in, command every cycle and diagnostics at the lower rate."""

from __future__ import annotations

import math

import pytest

from monitor.busio.crc import e2e_p01_crc
from monitor.busio.outputs import AbortReason, Command, DiagnosticsValues, MonitorState, OutputSender


@pytest.fixture
def sender(default_config, default_mapping):
    return OutputSender.from_config(default_config, None, default_mapping)


@pytest.mark.parametrize("enum_cls, signal", [(Command, "Command"), (MonitorState, "MonitorState"), (AbortReason, "AbortReason")])
def test_enums_match_dbc_value_tables(default_mapping, enum_cls, signal):
    sig = default_mapping.output_database.message("MonitorCommand").get_signal_by_name(signal)
    assert {int(k): str(v) for k, v in sig.choices.items()} == {m.value: m.name for m in enum_cls}


def test_command_frame_fields_counter_and_crc(sender, default_mapping):
    spec = default_mapping.outputs["MonitorCommand"]
    db_msg = spec.message
    counters = []
    for k in range(17):
        frame = sender.frames(k * 0.01, "activate", MonitorState.ACTIVE, AbortReason.NONE, 0.37, active_time_s=0.5)[0]
        d = db_msg.decode(frame.data, decode_choices=False)
        assert frame.arbitration_id == 0x80
        assert (d["Command"], d["MonitorState"], d["AbortReason"]) == (1, 3, 0)
        assert d["StabilityMargin"] == pytest.approx(0.37, abs=1e-4)
        assert d["ExcitationActiveTime"] == pytest.approx(0.5, abs=0.02)
        assert frame.data[0] == e2e_p01_crc(spec.protection.data_id, frame.data, 0)
        counters.append(d["MonitorCommand_Counter"])
    assert counters == [k % 15 for k in range(17)]


def test_nan_margin_is_sent_as_unsafe_minimum(sender, default_mapping):
    frame = sender.frames(0.0, Command.ABORT, MonitorState.ABORTED, "rear_slip_limit", math.nan)[0]
    d = default_mapping.outputs["MonitorCommand"].message.decode(frame.data, decode_choices=False)
    assert d["StabilityMargin"] == pytest.approx(-3.2768)
    assert d["AbortReason"] == AbortReason.REAR_SLIP_LIMIT


def test_bad_command_name_is_rejected(sender):
    with pytest.raises(ValueError, match="Command"):
        sender.frames(0.0, "launch", MonitorState.INIT)


def test_diagnostics_rate_and_si_conversion(bus_pair, default_config, default_mapping):
    car, monitor = bus_pair
    sender = OutputSender.from_config(default_config, monitor, default_mapping)
    diag = DiagnosticsValues(beta_rad=math.radians(-2.5), alpha_r_rad=math.radians(3.0), utilization_front=0.6,
                             utilization_rear=0.85, mu_used=0.3, vx_mps=20.0, region_margin=0.25,
                             region_found=True, lookup_ok=True, rear_slip_ok=False)
    for k in range(20):  # 0.2 s of 100 Hz cycles
        sender.send(k * 0.01, Command.INHIBIT, MonitorState.STANDBY, diagnostics=diag)
    frames = []
    while (m := car.recv(timeout=0.5)) is not None:
        frames.append(m)
        if len(frames) == sender.sent:
            break
    ids = [f.arbitration_id for f in frames]
    assert ids.count(0x80) == 20  # command every cycle
    assert ids.count(0x3F0) == ids.count(0x3F1) == ids.count(0x3F2) == 4  # every 50 ms
    est = default_mapping.output_database.message("MonitorDiagnostics")
    mar = default_mapping.output_database.message("MonitorMargins")
    d = est.decode(next(f for f in frames if f.arbitration_id == 0x3F0).data, decode_choices=False)
    assert d["EstSideslipAngle"] == pytest.approx(-2.5, abs=0.01)
    assert d["EstRearSlipAngle"] == pytest.approx(3.0, abs=0.01)
    assert d["UtilizationRear"] == pytest.approx(0.85, abs=0.005)
    m = mar.decode(next(f for f in frames if f.arbitration_id == 0x3F1).data, decode_choices=False)
    assert m["EstLongitudinalVelocity"] == pytest.approx(72.0, abs=0.01)
    assert (m["RegionFound"], m["LookupMonitorOk"], m["RearSlipMonitorOk"]) == (1, 1, 0)
    assert m["RegionMargin"] == pytest.approx(0.25, abs=1e-4)


def test_diagnostics_plain_counter_wraps_at_16(sender, default_mapping):
    msg = default_mapping.output_database.message("MonitorDiagnostics")
    counters = []
    for k in range(18):
        frames = sender.frames(k * 0.05, Command.INHIBIT, MonitorState.STANDBY, diagnostics=DiagnosticsValues())
        assert len(frames) == 4  # command, then the three diagnostics frames
        counters.append(msg.decode(frames[1].data, decode_choices=False)["MonitorDiagnostics_Counter"])
    assert counters == [k % 16 for k in range(18)]


def test_friction_frame_si_values_flags_and_unknowns(sender, default_mapping):
    msg = default_mapping.output_database.message("MonitorFriction")
    diag = DiagnosticsValues(mu_bus=1.0, mu_tires=0.31, mu_tires_sigma=0.04, mu_lower_bound=0.18,
                             friction_mismatch=True, utilization_ok=False, utilization_margin_front=0.62,
                             utilization_margin_rear=-0.07)
    frames = sender.frames(0.0, Command.ABORT, MonitorState.ABORTED, AbortReason.FRICTION_MISMATCH, diagnostics=diag)
    d = msg.decode(next(f for f in frames if f.arbitration_id == 0x3F2).data, decode_choices=False)
    assert (d["FrictionMismatch"], d["TireFrictionValid"], d["UtilizationMonitorOk"]) == (1, 1, 0)
    assert d["FrictionTires"] == pytest.approx(0.31, abs=0.005) and d["FrictionBus"] == pytest.approx(1.0, abs=0.005)
    assert d["FrictionTiresSigma"] == pytest.approx(0.04, abs=0.0025)
    assert d["FrictionLowerBound"] == pytest.approx(0.18, abs=0.005)
    assert d["UtilizationMarginRear"] == pytest.approx(-0.07, abs=0.005)
    assert d["UtilizationMarginFront"] == pytest.approx(0.62, abs=0.005)
    # not observable: the estimate at its maximum with the flag off, sigma unbounded at its maximum,
    # unknown margins at the unsafe minimum
    none = DiagnosticsValues(mu_tires=math.nan, mu_tires_sigma=math.inf)
    frames = sender.frames(0.05, Command.INHIBIT, MonitorState.STANDBY, diagnostics=none)
    d = msg.decode(next(f for f in frames if f.arbitration_id == 0x3F2).data, decode_choices=False)
    assert d["TireFrictionValid"] == 0 and d["FrictionTires"] == pytest.approx(2.55)
    assert d["FrictionTiresSigma"] == pytest.approx(1.275)
    assert d["UtilizationMarginRear"] == pytest.approx(-1.28)
