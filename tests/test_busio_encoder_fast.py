"""The encoder's shift-and-mask path gives the same frames as cantools'
strict encoding followed by counter and CRC (the path it replaces in the
daemon's and the simulator's hot loop), and leaves every value it cannot
pack to cantools, which raises the same errors as before."""

from __future__ import annotations

import math
import os
import random

import pytest

from monitor.busio.database import load_database
from monitor.busio.encoder import FrameEncoder

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_DBC = os.path.join(ROOT, "dbc", "stabmon.dbc")
NAMES = [m.name for m in load_database(DEFAULT_DBC).messages]


def _pair() -> tuple[FrameEncoder, FrameEncoder]:
    """(fast, reference): the reference encoder has no packing plans, so every
    frame goes through cantools."""
    db = load_database(DEFAULT_DBC)
    fast, ref = FrameEncoder(db), FrameEncoder(db)
    for name in NAMES:
        fast._entry(name)
        ref._entry(name).plan = None
    return fast, ref


def _value(sig, rng: random.Random) -> float:
    """A value in [min, max], not necessarily on the raw grid (rounding is
    part of what must match)."""
    lo = sig.minimum if sig.minimum is not None else sig.offset
    hi = sig.maximum if sig.maximum is not None else sig.offset + sig.scale * ((1 << sig.length) - 1)
    k = rng.random()
    if k < 0.1:
        return lo
    if k < 0.2:
        return hi
    if k < 0.3 and math.ceil(lo) <= math.floor(hi):
        return rng.randint(math.ceil(lo), math.floor(hi))  # ints as well as floats
    return lo + (hi - lo) * rng.random()


def test_default_messages_have_plans():
    fast, _ = _pair()
    assert all(fast._entry(n).plan is not None for n in NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_fast_path_matches_cantools_on_random_values(name):
    fast, ref = _pair()
    rng = random.Random(hash(name) & 0xFFFF)
    msg = fast.message(name)
    for _ in range(300):
        values = {s.name: _value(s, rng) for s in msg.signals if rng.random() < 0.85}  # some left to defaults
        a = fast.encode(name, values, timestamp=1.5)
        b = ref.encode(name, values, timestamp=1.5)
        assert bytes(a.data) == bytes(b.data), (name, values)
        assert (a.arbitration_id, a.dlc, a.is_extended_id, a.timestamp) == (b.arbitration_id, b.dlc, b.is_extended_id, 1.5)
    # explicit counter, no values, corrupted CRC
    for kw in ({"counter": 3}, {"corrupt_crc": True}, {}):
        assert bytes(fast.encode(name, None, **kw).data) == bytes(ref.encode(name, None, **kw).data)
    assert fast._entry(name).next_counter == ref._entry(name).next_counter


def test_values_it_cannot_pack_go_to_cantools():
    fast, ref = _pair()
    sig = fast.message("MonitorCommand").get_signal_by_name("Command")
    choice = str(next(iter(sig.choices.values())))
    assert bytes(fast.encode("MonitorCommand", {"Command": choice}).data) == \
        bytes(ref.encode("MonitorCommand", {"Command": choice}).data)
    assert bytes(fast.encode("MonitorCommand", {"Command": True}).data) == \
        bytes(ref.encode("MonitorCommand", {"Command": True}).data)
    for bad in ({"StabilityMargin": 4.0}, {"StabilityMargin": -4.0}, {"StabilityMargin": math.nan}, {"NoSuchSignal": 1}):
        with pytest.raises(Exception) as e_fast:
            fast.encode("MonitorCommand", bad)
        with pytest.raises(Exception) as e_ref:
            ref.encode("MonitorCommand", bad)
        assert type(e_fast.value) is type(e_ref.value) and str(e_fast.value) == str(e_ref.value)
    # a failed encode does not advance the counter
    assert fast._entry("MonitorCommand").next_counter == ref._entry("MonitorCommand").next_counter


def test_non_strict_encoding_still_saturates():
    fast, ref = _pair()
    a = fast.encode("MonitorCommand", {"StabilityMargin": 9.0}, strict=False)
    b = ref.encode("MonitorCommand", {"StabilityMargin": 9.0}, strict=False)
    assert bytes(a.data) == bytes(b.data)
