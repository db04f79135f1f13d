"""Authenticated frames (monitor.busio.secoc): AES-128 CMAC truncated to 32
bits plus a freshness value on the excitation request (verified by the
decoder) and on the command (produced by the monitor, verified by the
simulated car). With a key configured a forged or replayed request never
leads to ACTIVATE, and the car ignores a forged or replayed command."""

from __future__ import annotations

import dataclasses

import can
import pytest

from monitor.activation.codes import Command, Reason, State
from monitor.busio.block_decoder import unsupported_reason
from monitor.busio.config import SecurityConfig, SignalMappingConfig
from monitor.busio.encoder import FrameEncoder
from monitor.busio.mapping import resolve_mapping
from monitor.busio.secoc import Authenticator, SecuredLayout, load_key, secured_layout
from monitor.busio.supervision import FrameStatus
from monitor.errors import ConfigError
from monitor.runtime.core import build_core, load_region_lookup
from tests.hostile import ACTIVE_FROM, active_frames, candump_line, commands, replay, write_lines

KEY_HEX = "000102030405060708090a0b0c0d0e0f"
REQUEST_ID = 0xC0
SECURED = "ExcitationRequestSecured"
REQUEST_SIGNALS = {"excitation_request": "ExcitationRequested", "excitation_active": "ExcitationActive",
                   "requested_torque": "RequestedTorque", "requested_bias": "RequestedFrontBias",
                   "requested_front_torque": "RequestedFrontTorque", "requested_rear_torque": "RequestedRearTorque"}


# -- the authenticator ---------------------------------------------------------------
def test_the_mac_is_aes128_cmac_of_data_id_and_payload_truncated_to_32_bits():
    # RFC 4493, example 2: key 2b7e1516..., message 6bc1bee2 2e409f96 e93d7e11 7393172a -> 070a16b4 6b4d4144 ...
    key = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
    message = bytes.fromhex("6bc1bee22e409f96e93d7e117393172a")
    auth = Authenticator(key, int.from_bytes(message[:2], "big"), SecuredLayout(0, 14, 18))
    assert auth.mac(message[2:] + bytes(4)) == bytes.fromhex("070a16b4")


def test_sign_then_verify_and_every_kind_of_rejection():
    key = bytes.fromhex(KEY_HEX)
    lay = SecuredLayout(8, 12, 16)
    tx, rx = Authenticator(key, 0x10C4, lay), Authenticator(key, 0x10C4, lay, window=4)
    frames = [tx.sign(bytes([k]) + bytes(15)) for k in range(6)]
    assert rx.verify(frames[0]) is FrameStatus.OK and rx.verify(frames[1]) is FrameStatus.OK
    assert rx.verify(frames[1]) is FrameStatus.FRESHNESS  # the same frame again: replayed
    assert rx.verify(frames[0]) is FrameStatus.FRESHNESS  # an older one: replayed
    forged = bytearray(frames[2])
    forged[0] ^= 1  # a payload bit changed, MAC kept
    assert rx.verify(forged) is FrameStatus.AUTH_FAILED
    assert Authenticator(bytes(16), 0x10C4, lay).verify(frames[2]) is FrameStatus.AUTH_FAILED  # another key
    assert Authenticator(key, 0x10C5, lay).verify(frames[2]) is FrameStatus.AUTH_FAILED  # another data ID
    assert rx.verify(frames[5]) is FrameStatus.OK  # 4 ahead: within the window (frames lost)
    far = Authenticator(key, 0x10C4, lay)
    far.next_freshness = 100
    assert rx.verify(far.sign(bytes(16))) is FrameStatus.FRESHNESS  # too far ahead: stale or forged clock
    assert (rx.verified, rx.auth_failed, rx.replayed) == (3, 1, 3)


def test_key_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "k.hex"
    bad.write_text("abc")
    with pytest.raises(ConfigError, match=r"k\.hex: security\.key_file: expected a 128-bit key"):
        load_key(bad)
    with pytest.raises(ConfigError, match=r"missing\.hex: security\.key_file cannot be read"):
        load_key(tmp_path / "missing.hex")
    good = tmp_path / "good.hex"
    good.write_text(KEY_HEX + "\n")
    assert load_key(good) == bytes.fromhex(KEY_HEX)


# -- the secured configuration -----------------------------------------------------------
@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("key") / "stabmon.key"
    p.write_text(KEY_HEX + "\n")
    return p


@pytest.fixture(scope="module")
def secured(default_config, key_file):
    """The default config with the request read from ExcitationRequestSecured
    (verified), MonitorCommandSecured as the command (signed)."""
    m = default_config.mapping
    signals = dict(m.signals)
    for name, sig in REQUEST_SIGNALS.items():
        signals[name] = SignalMappingConfig(message=SECURED, signal=sig, unit=m.signals[name].unit)
    # the unauthenticated request and command are not used
    messages = {k: v for k, v in m.messages.items() if k not in ("ExcitationRequest", "MonitorCommand")}
    cfg = dataclasses.replace(
        default_config,
        mapping=dataclasses.replace(m, signals=signals, messages=messages),
        database=dataclasses.replace(default_config.database, command_message="MonitorCommandSecured"),
        security=SecurityConfig(key_file=str(key_file), authenticated_messages=(SECURED,)),
    )
    object.__setattr__(cfg, "source", default_config.source)
    return cfg, resolve_mapping(cfg)


@pytest.fixture(scope="module")
def make_secured_core(secured, default_config):
    cfg, mapping = secured
    lookup = load_region_lookup(default_config)
    return lambda: build_core(cfg, mapping, lookup=lookup)


def _secure_requests(frames, mapping, key, change=None):
    """The recording with every ExcitationRequest frame replaced by a signed
    ExcitationRequestSecured frame of the same values (``change(t_rel,
    values)`` may alter them), as the requester with the key sends them."""
    enc = FrameEncoder(mapping.database)
    src = mapping.database.message("ExcitationRequest")
    spec = mapping.messages[SECURED]
    signer = Authenticator(key, spec.auth[1], spec.auth[2])
    t0 = frames[0].timestamp
    out = []
    for m in frames:
        if m.arbitration_id == REQUEST_ID:
            values = src.decode(bytes(m.data), decode_choices=False)
            values = {k: v for k, v in values.items() if not k.startswith("ExcitationRequest_")}
            if change is not None:
                change(m.timestamp - t0, values)
            frame = enc.encode(SECURED, values, timestamp=m.timestamp)
            m = can.Message(timestamp=m.timestamp, arbitration_id=frame.arbitration_id, data=signer.sign(frame.data),
                            is_fd=True, is_extended_id=False)
        out.append(m)
    return out


def test_the_secured_config_verifies_the_request_and_signs_the_command(secured):
    cfg, mapping = secured
    assert mapping.messages[SECURED].auth is not None and mapping.outputs["MonitorCommandSecured"].auth is not None
    assert mapping.messages[SECURED].auth[1] == 0x10C4
    core = build_core(cfg, mapping, lookup=None)
    assert unsupported_reason(core.decoder).startswith(f"message {SECURED} is authenticated")
    frame = core.sender.command.encode(Command.INHIBIT, State.ARMED, Reason.NONE)
    layout, _ = secured_layout(mapping.outputs["MonitorCommandSecured"].message)
    rx = Authenticator(bytes.fromhex(KEY_HEX), 0x1084, layout)
    assert rx.verify(frame.data) is FrameStatus.OK


def test_authentic_requests_still_activate(tmp_path, secured, make_secured_core):
    _, mapping = secured
    frames = _secure_requests(active_frames(), mapping, bytes.fromhex(KEY_HEX))
    res = replay(write_lines(tmp_path / "secured.log", [candump_line(m) for m in frames]), make_secured_core())
    assert sum(1 for _, c, _ in commands(res) if c == "ACTIVATE") > 200
    assert res.summary["rejected_frames"].get("auth_failed", 0) == 0


def _no_request(t, values):
    values.update(ExcitationRequested=0, ExcitationActive=0)


@pytest.mark.parametrize("attack", ["forged_beside", "forged_instead", "replayed_beside", "replayed_instead"])
def test_forged_or_replayed_requests_never_lead_to_activate(tmp_path, secured, make_secured_core, attack):
    """The genuine requester asks for nothing; an attacker without the key
    sends request frames beside it (or instead of it, the genuine frames
    gone): forged ones (the next freshness value, a MAC guessed as zero) or
    recorded genuine requesting frames replayed later."""
    _, mapping = secured
    key = bytes.fromhex(KEY_HEX)
    frames = active_frames()
    t0 = frames[0].timestamp
    honest = _secure_requests(frames, mapping, key, _no_request)
    # what the attacker has: a recording of an earlier session's requesting frames (the same key)
    recorded = [m for m in _secure_requests(frames, mapping, key) if m.arbitration_id == 0xC4
                and ACTIVE_FROM <= m.timestamp - t0 < ACTIVE_FROM + 2.0]
    sec_id = 0xC4
    out = []
    k = 0
    for m in honest:
        is_req = m.arbitration_id == sec_id
        if not (is_req and attack.endswith("instead") and m.timestamp - t0 >= 1.0):
            out.append(m)  # (instead: the genuine requester is silenced after 1 s; the receiver has synchronised)
        if is_req and m.timestamp - t0 >= 1.0:
            t = m.timestamp + 0.001
            if attack.startswith("forged"):
                fake = bytearray(recorded[k % len(recorded)].data)
                fv = int.from_bytes(m.data[8:12], "little") + 1
                fake[8:12] = fv.to_bytes(4, "little")
                fake[12:16] = bytes(4)
            else:
                fake = recorded[k % len(recorded)].data
            out.append(can.Message(timestamp=t, arbitration_id=sec_id, data=bytes(fake), is_fd=True, is_extended_id=False))
            k += 1
    res = replay(write_lines(tmp_path / f"{attack}.log", [candump_line(m) for m in out]), make_secured_core())
    assert "ACTIVATE" not in {c for _, c, _ in commands(res)}
    rejected = res.summary["rejected_frames"]
    assert rejected.get("auth_failed" if attack.startswith("forged") else "freshness", 0) >= 100


# -- the simulated car, the command's receiver ------------------------------------------------
def test_the_simulated_car_ignores_a_forged_or_replayed_command(secured):
    from monitor.busio.outputs import OutputSender
    from monitor.sim.car import CarSetup, SimulatedCar
    from monitor.sim.manoeuvres import build_manoeuvre

    cfg, mapping = secured
    key = bytes.fromhex(KEY_HEX)
    sender = OutputSender.from_config(cfg, None, mapping)
    car = SimulatedCar(build_manoeuvre("straight", speed_kmh=50.0, duration_s=1.0),
                       CarSetup(command_message="MonitorCommandSecured", command_key=key), gated=True)
    inhibit = sender.command.encode(Command.INHIBIT, State.ARMED, Reason.NONE)
    car.on_frame(inhibit)
    assert car.verdict is Command.INHIBIT and car.commands_rejected == 0
    activate = sender.command.encode(Command.ACTIVATE, State.ACTIVE, Reason.NONE)
    forged = bytearray(inhibit.data)
    forged[0] = (forged[0] & 0xF0) | int(Command.ACTIVATE)  # the command changed, the MAC kept
    car.on_frame(can.Message(arbitration_id=inhibit.arbitration_id, data=bytes(forged), is_fd=True, is_extended_id=False))
    assert car.verdict is Command.INHIBIT and car.commands_rejected == 1
    car.on_frame(activate)
    assert car.verdict is Command.ACTIVATE
    car.on_frame(inhibit)  # the older INHIBIT frame replayed after the ACTIVATE: stale
    assert car.verdict is Command.ACTIVATE and car.commands_rejected == 2
    # the unauthenticated command is not even read by a car that expects the secured one
    plain = FrameEncoder.from_config(cfg, mapping, outputs=True)
    assert car.command_reader.read(plain.encode("MonitorCommand", {"Command": 1, "MonitorState": 3, "AbortReason": 0,
                                                                   "StabilityMargin": 0.5})) is None
