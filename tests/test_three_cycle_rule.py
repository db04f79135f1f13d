"""The three-cycle rule for every input: each mapped
message of the default config lost during ACTIVE gives ABORT within three
monitor cycles of its first missing frame, whatever its own period, unless
the config states why a longer time (or none) is safe for it."""

from __future__ import annotations

import pytest

from monitor.busio.mapping import ACTIVE_ABORT_CYCLES
from tests.hostile import ACTIVE_FROM, PERIOD, active_frames, candump_line, commands, first_abort_after, replay, write_lines

CUT = ACTIVE_FROM + 0.5  #: s after the log's first frame: the message stops here


@pytest.fixture(scope="module")
def frames():
    return active_frames()


def _message_names():
    from monitor.busio.mapping import resolve_mapping
    from monitor.config.loader import default_config_path, load_config

    return sorted(resolve_mapping(load_config(default_config_path())).messages)


def test_every_default_message_either_gates_or_states_why_not(default_mapping):
    for name, spec in default_mapping.messages.items():
        assert spec.active_timeout_s is not None, name
        if spec.long_timeout_reason is None:
            # the first cycle after the timeout lies within 3 cycles of the first missing frame
            assert spec.active_timeout_s <= spec.period_s + (ACTIVE_ABORT_CYCLES - 1) * PERIOD + 1e-12, name


@pytest.mark.parametrize("message", _message_names())
def test_losing_a_message_during_active_aborts_within_three_cycles(tmp_path, frames, make_full_core,
                                                                    default_mapping, message):
    spec = default_mapping.messages[message]
    t0 = frames[0].timestamp
    ident = spec.frame_id
    ours = [m.timestamp - t0 for m in frames if m.arbitration_id == ident]
    kept = [m for m in frames if not (m.arbitration_id == ident and m.timestamp - t0 >= CUT)]
    res = replay(write_lines(tmp_path / f"lost_{message}.log", [candump_line(m) for m in kept]), make_full_core())
    cmds = commands(res)
    if spec.long_timeout_reason is not None:
        # stated not to gate a running excitation within 3 cycles: the reason is in the config
        assert len(spec.long_timeout_reason.split()) >= 5
        return
    assert ours, f"{message} is not in the log but gates nothing? state long_timeout_reason"
    t_last = max(t for t in ours if t < CUT)
    t_missing = t_last + spec.period_s  # the first frame that did not come
    assert all(c == "ACTIVATE" for t, c, _ in cmds if ACTIVE_FROM <= t < t_last), message
    t_abort = first_abort_after(res, t_last)
    assert t_abort is not None, message
    cycles_late = (t_abort - t_missing) / PERIOD
    assert cycles_late <= ACTIVE_ABORT_CYCLES + 1e-3, (message, cycles_late)
    reason = dict((t, r) for t, _, r in cmds)[t_abort]
    assert reason.lower() in ("signal_timeout", "signal_invalid"), (message, reason)
