"""The project's databases: `cantools dump` works, and the default DBC has
comments, units, ranges, value tables, cycle times and E2E attributes."""

from __future__ import annotations

import glob
import os
import subprocess
import sys

import pytest

from monitor.busio.database import e2e_attributes, load_database

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DBC_FILES = sorted(glob.glob(os.path.join(ROOT, "dbc", "*.dbc")))
DEFAULT = os.path.join(ROOT, "dbc", "stabmon.dbc")

#: the input messages of dbc/stabmon.dbc with their rates [ms]
EXPECTED_PERIODS_MS = {
    "WheelSpeeds": 10, "YawRateAccel": 10, "SteeringAngle": 10, "InsMotion": 10,
    "EngineStatus": 20, "BrakePressures": 20, "BrakePedal": 20, "EscAbsStatus": 20, "ExcitationRequest": 20,
    "FrictionEstimate": 100, "MonitorCommand": 10, "MonitorDiagnostics": 50, "MonitorMargins": 50,
    # the authenticated (SecOC-style, CAN FD) variants used when a key is configured
    "ExcitationRequestSecured": 20, "MonitorCommandSecured": 10,
    "MonitorFriction": 50,
}
SECURED = {"ExcitationRequestSecured", "MonitorCommandSecured"}


@pytest.mark.parametrize("path", DBC_FILES, ids=os.path.basename)
def test_cantools_dump_succeeds(path):
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", path], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr and "Messages" in out.stdout


def test_default_dbc_contents():
    db = load_database(DEFAULT)
    assert {m.name for m in db.messages} == set(EXPECTED_PERIODS_MS)
    assert db.dbc.attributes["Baudrate"].value == 500000
    for m in db.messages:
        assert not m.is_extended_frame and m.frame_id <= 0x7FF, m.name
        assert m.length <= 8 and not m.is_fd if m.name not in SECURED else m.is_fd and m.length == 16, m.name
        assert m.cycle_time == EXPECTED_PERIODS_MS[m.name], m.name
        assert m.comment, m.name
        for s in m.signals:
            assert s.comment, (m.name, s.name)
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)
            is_enum_or_protection = bool(s.choices) or s.name.endswith(("_CRC", "_Counter", "_Qualifier", "_Freshness",
                                                                        "_MAC"))
            assert s.unit or is_enum_or_protection, (m.name, s.name)
            if s.length == 1:
                assert s.choices, (m.name, s.name)  # every flag has a value table
        profile, data_id = e2e_attributes(m)
        names = {s.name for s in m.signals}
        if m.name in SECURED:  # MAC and freshness instead of CRC and counter
            assert profile in (None, "NONE") and {f"{m.name}_Freshness", f"{m.name}_MAC"} <= names
            assert data_id == 0x1000 + m.frame_id
        elif profile == "P01":
            assert {f"{m.name}_CRC", f"{m.name}_Counter"} <= names
            assert data_id == 0x1000 + m.frame_id  # documented convention
        else:
            assert profile == "COUNTER" and f"{m.name}_Counter" in names


def test_every_safety_relevant_message_is_e2e_protected():
    db = load_database(DEFAULT)
    diagnostics = {"MonitorDiagnostics", "MonitorMargins", "MonitorFriction"}
    for m in db.messages:
        if m.name in SECURED:
            continue  # authenticated instead (monitor.busio.secoc)
        assert (e2e_attributes(m)[0] == "P01") == (m.name not in diagnostics), m.name


def test_data_ids_match_default_config(default_mapping):
    for name, spec in default_mapping.messages.items():
        assert spec.protection.kind == "e2e_p01"
        assert spec.protection.data_id == 0x1000 + spec.frame_id, name
        assert spec.protection.modulus == 15
