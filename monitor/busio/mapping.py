"""Resolve the config's mapping against the loaded databases.

:func:`resolve_mapping` checks every mapped message and signal, the
protection settings, units, qualifiers, derived signals, the required
canonical signals and the output messages, and returns a
:class:`ResolvedMapping` (the decoder's and encoders' plan). All problems are
collected and raised at once as one :class:`MappingError` naming each key
path and what was expected.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeVar

from cantools.database.can import Message, Signal

from monitor.busio import units
from monitor.busio.bitcodec import byte_aligned_index
from monitor.busio.config import AUX_PREFIX, MessageConfig, SecurityConfig, SupervisionDefaults
from monitor.busio.database import CanDatabase, e2e_attributes
from monitor.busio.signals import CANONICAL_SIGNALS, REQUIRED_SIGNALS
from monitor.errors import ConfigError

if TYPE_CHECKING:
    from monitor.busio.secoc import SecuredLayout
    from monitor.config.model import StabmonConfig

T = TypeVar("T")

__all__ = ["ProtectionSpec", "MessageSpec", "SignalSpec", "DerivedSpec", "ResolvedMapping", "MappingError",
           "resolve_mapping", "protection_for", "E2E_P01_COUNTER_MODULUS"]

E2E_P01_COUNTER_MODULUS = 15  #: Profile 1 counter runs 0..14

#: signals the output encoder writes into the command message
COMMAND_SIGNALS = ("Command", "MonitorState", "AbortReason", "StabilityMargin")


class MappingError(ConfigError):
    """Mapping does not match the database; ``problems`` holds (key path, text)."""

    def __init__(self, file: str | None, header: str, problems: list[tuple[str, str]]):
        self.file = file
        self.header = header
        self.problems = problems
        super().__init__(self.format())

    def format(self, line_of: Callable[[str], int | None] | None = None) -> str:
        """One paragraph; ``line_of(key_path)`` may add config-file lines."""
        parts = []
        for path, text in self.problems:
            line = line_of(path) if line_of else None
            where = f"{path} (line {line})" if line else path
            parts.append(f"{where}: {text}")
        loc = f"{self.file}: " if self.file else ""
        n = len(self.problems)
        return f"{loc}{self.header}: {n} problem{'s' if n != 1 else ''}: " + "; ".join(parts) + "."


@dataclass(frozen=True)
class ProtectionSpec:
    """End-to-end protection of one message."""

    kind: str  #: "none" | "counter" | "e2e_p01"
    counter: Signal | None = None
    crc: Signal | None = None
    crc_byte: int | None = None  #: byte index of the CRC
    data_id: int | None = None
    modulus: int = 16
    max_delta: int = 2


NO_PROTECTION = ProtectionSpec("none")


@dataclass(frozen=True)
class MessageSpec:
    """A database message with its supervision settings."""

    name: str
    message: Message
    file: str | None
    frame_id: int  #: the database's ID unless the config overrides it
    period_s: float | None
    timeout_s: float | None
    protection: ProtectionSpec
    failure_window: int
    failures_to_invalid: int
    good_frames_to_recover: int
    check_length: bool
    check_range: bool
    #: timeout while ACTIVE [s] (None: no period known, the timeout applies); the three-cycle rule
    active_timeout_s: float | None = None
    long_timeout_reason: str | None = None  #: why a longer timeout while ACTIVE is safe (config)
    #: authenticated frames (monitor.busio.secoc): (key, data ID, layout, window), None when not secured
    auth: tuple[bytes, int, SecuredLayout, int] | None = None


@dataclass(frozen=True)
class SignalSpec:
    """A mapped signal: si = a * physical + b; range checked in bus units."""

    name: str
    message: str
    signal: Signal
    bus_unit: str
    si_unit: str
    a: float
    b: float
    minimum: float | None
    maximum: float | None
    qualifier: Signal | None
    qualifier_ok: frozenset[int]


@dataclass(frozen=True)
class DerivedSpec:
    name: str
    function: str
    inputs: tuple[str, ...]


@dataclass(frozen=True)
class ResolvedMapping:
    database: CanDatabase
    output_database: CanDatabase
    messages: Mapping[str, MessageSpec]  #: mapped input messages by name
    signals: Mapping[str, SignalSpec]
    derived: Mapping[str, DerivedSpec]
    outputs: Mapping[str, MessageSpec]  #: command + diagnostics messages by name
    command_message: str
    diagnostics_messages: tuple[str, ...]


def _suggest(name: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _pick(value: T | None, default: T) -> T:
    return default if value is None else value


def protection_for(message: Message, entry: MessageConfig | None, defaults: SupervisionDefaults,
                   path: str, problems: list[tuple[str, str]]) -> ProtectionSpec:
    """Protection from the config entry, else from the database attributes
    (E2EProfile / E2EDataID, counter/CRC signals named *_Counter / *_CRC)."""
    db_profile, db_data_id = e2e_attributes(message)
    names = [s.name for s in message.signals]
    if entry is None or entry.protection is None:
        if db_profile not in ("P01", "COUNTER"):
            return NO_PROTECTION
        counter_name = next((n for n in names if n.lower().endswith("counter")), None)
        crc_name = next((n for n in names if n.lower().endswith("crc")), None)
        kind: Literal["e2e_p01", "counter"] = "e2e_p01" if db_profile == "P01" else "counter"
        entry = MessageConfig(protection=kind, counter_signal=counter_name, crc_signal=crc_name if kind == "e2e_p01" else None,
                              data_id=db_data_id if kind == "e2e_p01" else None,
                              counter_modulus=entry.counter_modulus if entry else None,
                              max_counter_delta=entry.max_counter_delta if entry else None)
        if counter_name is None or (kind == "e2e_p01" and crc_name is None):
            problems.append((path, f"database says {db_profile} protection but has no *_Counter/*_CRC signal; "
                                   f"configure mapping.messages.{message.name}"))
            return NO_PROTECTION
    protection = entry.protection
    if protection is None or protection == "none":
        return NO_PROTECTION
    crc: Signal | None = None
    crc_byte = None
    counter = message.get_signal_by_name(entry.counter_signal) if entry.counter_signal in names else None
    if counter is None:
        problems.append((f"{path}.counter_signal", f"signal {entry.counter_signal!r} not in message {message.name}"
                                                   f"{_suggest(entry.counter_signal or '', names)}"))
    if entry.protection == "e2e_p01":
        crc = message.get_signal_by_name(entry.crc_signal) if entry.crc_signal in names else None
        if crc is None:
            problems.append((f"{path}.crc_signal", f"signal {entry.crc_signal!r} not in message {message.name}"
                                                   f"{_suggest(entry.crc_signal or '', names)}"))
        else:
            crc_byte = byte_aligned_index(crc)
            if crc_byte is None:
                problems.append((f"{path}.crc_signal", f"CRC signal {crc.name} must be 8 bits on a byte boundary "
                                                       f"(start {crc.start}, length {crc.length})"))
    default_modulus = E2E_P01_COUNTER_MODULUS if entry.protection == "e2e_p01" else (1 << counter.length if counter else 16)
    modulus = _pick(entry.counter_modulus, default_modulus)
    if counter is not None and modulus > (1 << counter.length):
        problems.append((f"{path}.counter_modulus", f"modulus {modulus} does not fit the {counter.length}-bit counter {counter.name}"))
    max_delta = _pick(entry.max_counter_delta, defaults.max_counter_delta)
    if max_delta >= modulus:
        problems.append((f"{path}.max_counter_delta", f"expected a value below the counter modulus {modulus}, got {max_delta}"))
    data_id = None
    if entry.protection == "e2e_p01":
        data_id = entry.data_id if entry.data_id is not None else db_data_id
        if data_id is None:
            problems.append((f"{path}.data_id", f"e2e_p01 needs a data ID (0..65535); the database has no E2EDataID for {message.name}"))
        elif entry.data_id is not None and db_data_id is not None and entry.data_id != db_data_id:
            problems.append((f"{path}.data_id", f"0x{entry.data_id:04X} differs from the database's E2EDataID 0x{db_data_id:04X}"))
    if counter is None or (entry.protection == "e2e_p01" and (crc is None or crc_byte is None)):
        return NO_PROTECTION
    return ProtectionSpec(protection, counter, crc, crc_byte, data_id, modulus, max_delta)


#: while ACTIVE a message may be missed for at most this many monitor cycles
#: after its expected frame before the monitor aborts
ACTIVE_ABORT_CYCLES = 3


def active_timeout(timeout_s: float | None, period_s: float | None, cycle_s: float, entry: MessageConfig | None) -> float | None:
    """The timeout while ACTIVE: the configured one, else ``timeout_s`` when the
    config states why a longer one is safe, else the shorter of ``timeout_s``
    and ``period_s + (ACTIVE_ABORT_CYCLES - 1) * cycle_s``: the first cycle after
    it lies at most 3 cycles after the first frame that did not come."""
    if entry is not None and entry.active_timeout_s is not None:
        return entry.active_timeout_s
    if entry is not None and entry.long_timeout_reason is not None:
        return timeout_s
    if period_s is None:
        return timeout_s
    bound = period_s + (ACTIVE_ABORT_CYCLES - 1) * cycle_s
    return bound if timeout_s is None else min(timeout_s, bound)


def _message_spec(name: str, message: Message, file: str | None, entry: MessageConfig | None,
                  defaults: SupervisionDefaults, path: str, problems: list[tuple[str, str]], *, need_period: bool,
                  cycle_s: float = 0.01) -> MessageSpec:
    def setting(name: str) -> Any:  # the entry's value, else the supervision default
        return _pick(getattr(entry, name, None), getattr(defaults, name))

    protection = protection_for(message, entry, defaults, path, problems)
    period = entry.period_s if entry and entry.period_s is not None else (
        message.cycle_time / 1000.0 if message.cycle_time else None)
    timeout = None
    if entry and entry.timeout_s is not None:
        timeout = entry.timeout_s
    elif period is not None:
        timeout = setting("timeout_periods") * period
    if need_period and timeout is None:
        problems.append((path, f"message {name} has no cycle time (GenMsgCycleTime) in {file}; "
                               f"expected mapping.messages.{name}.period_s or timeout_s"))
    window = setting("failure_window")
    to_invalid = setting("failures_to_invalid")
    if to_invalid > window:
        problems.append((f"{path}.failures_to_invalid", f"expected at most failure_window ({window}), got {to_invalid}"))
    frame_id = entry.frame_id if entry and entry.frame_id is not None else message.frame_id
    if not message.is_extended_frame and frame_id > 0x7FF:
        problems.append((f"{path}.frame_id", f"expected an 11-bit ID (<= 0x7FF) for the standard frame {name}, got 0x{frame_id:X}"))
    return MessageSpec(
        name=name, message=message, file=file, frame_id=frame_id, period_s=period, timeout_s=timeout, protection=protection,
        failure_window=window, failures_to_invalid=to_invalid,
        good_frames_to_recover=setting("good_frames_to_recover"), check_length=setting("check_length"),
        check_range=setting("check_range"),
        active_timeout_s=active_timeout(timeout, period, cycle_s, entry),
        long_timeout_reason=entry.long_timeout_reason if entry else None,
    )


def _secure(sec: SecurityConfig, messages: dict[str, MessageSpec], outputs: dict[str, MessageSpec], command: str,
            problems: list[tuple[str, str]]) -> None:
    """Attach the authenticator settings of ``security`` to the verified
    input messages and the command message (monitor.busio.secoc)."""
    import dataclasses

    from monitor.busio.secoc import load_key, secured_layout

    assert sec.key_file is not None  # the caller's condition
    key = load_key(sec.key_file)
    targets = [(name, messages, f"security.authenticated_messages[{i}]")
               for i, name in enumerate(sec.authenticated_messages)]
    if sec.sign_command:
        targets.append((command, outputs, "security.sign_command"))
    for name, table, path in targets:
        spec = table.get(name)
        if spec is None:
            problems.append((path, f"message {name!r} is not mapped; expected a message the mapping uses"))
            continue
        layout, why = secured_layout(spec.message)
        if layout is None:
            problems.append((path, why))
            continue
        data_id = spec.protection.data_id
        if data_id is None:
            data_id = e2e_attributes(spec.message)[1]  # the database's data ID (E2EDataID), else the CAN ID
        if data_id is None:
            data_id = spec.frame_id
        table[name] = dataclasses.replace(spec, auth=(key, data_id & 0xFFFF, layout, sec.freshness_window))


def _si_unit_for(name: str, bus_unit: str) -> str:
    if name in CANONICAL_SIGNALS:
        return CANONICAL_SIGNALS[name][0]
    return units.dimension_of(bus_unit)


def resolve_mapping(cfg: StabmonConfig, database: CanDatabase | None = None,
                    output_database: CanDatabase | None = None) -> ResolvedMapping:
    """Check ``cfg.mapping`` against the databases and build the plan.
    Raises DatabaseError when a database cannot be loaded, MappingError for
    every mismatch at once."""
    dbc = cfg.database
    if database is None:
        database = CanDatabase.load([dbc.path, *dbc.extra_paths], strict=dbc.strict)
    if output_database is None:
        out_path = dbc.output_path or dbc.path
        output_database = database if out_path == dbc.path and not dbc.extra_paths else CanDatabase.load([out_path], strict=dbc.strict)
    mapping = cfg.mapping
    problems: list[tuple[str, str]] = []
    all_names = database.message_names()
    dups = database.duplicates()

    # messages referenced by signals (and configured explicitly)
    used: dict[str, str] = {}  # message -> first key path that uses it
    users: dict[str, list[str]] = {}  # message -> mapped names that use it
    for key, sm in mapping.signals.items():
        used.setdefault(sm.message, f"mapping.signals.{key}.message")
        users.setdefault(sm.message, []).append(key)
    output_names = (dbc.command_message, *dbc.diagnostics_messages)
    for mname in mapping.messages:
        if mname in output_names:
            continue  # protection of an output message, not an input
        used.setdefault(mname, f"mapping.messages.{mname}")

    messages: dict[str, MessageSpec] = {}
    for mname, path in used.items():
        msg = database.message(mname)
        if msg is None:
            by = f" (used by {', '.join(users[mname])})" if len(users.get(mname, ())) > 1 else ""
            problems.append((path, f"message {mname!r}{by} not in {', '.join(database.files)}{_suggest(mname, all_names)}"))
            continue
        if mname in dups:
            problems.append((path, f"message {mname!r} is defined in several databases ({', '.join(dups[mname])}); expected one"))
        messages[mname] = _message_spec(mname, msg, database.file_of(mname), mapping.messages.get(mname),
                                        mapping.defaults, f"mapping.messages.{mname}", problems, need_period=True,
                                        cycle_s=cfg.bus.command_period_s)
    by_id: dict[tuple[int, bool], str] = {}
    for mname, spec in messages.items():
        id_key = (spec.frame_id, bool(spec.message.is_extended_frame))
        if id_key in by_id:
            problems.append((f"mapping.messages.{mname}", f"frame ID 0x{id_key[0]:X} is also used by mapped message "
                                                          f"{by_id[id_key]}; expected distinct IDs"))
        by_id[id_key] = mname
    db_ids: dict[tuple[int, bool], str] = {}
    for m in database.messages:
        db_ids.setdefault((m.frame_id, bool(m.is_extended_frame)), m.name)
    for mname, spec in messages.items():
        id_key = (spec.frame_id, bool(spec.message.is_extended_frame))
        other = db_ids.get(id_key)
        if spec.frame_id != spec.message.frame_id and other is not None and other != mname:
            problems.append((f"mapping.messages.{mname}.frame_id",
                             f"0x{id_key[0]:X} is used by {other} in the database; expected a free ID"))

    signals: dict[str, SignalSpec] = {}
    radius = cfg.vehicle.wheel_radius_m
    for key, sm in mapping.signals.items():
        path = f"mapping.signals.{key}"
        found = messages.get(sm.message)
        if found is None:
            continue
        spec = found
        msg = spec.message
        names = [s.name for s in msg.signals]
        if sm.signal not in names:
            problems.append((f"{path}.signal", f"signal {sm.signal!r} not in message {sm.message}{_suggest(sm.signal, names)}"))
            continue
        sig = msg.get_signal_by_name(sm.signal)
        bus_unit = sm.unit if sm.unit is not None else (sig.unit or "")
        try:
            si_unit = _si_unit_for(key, bus_unit)
            a, b = units.conversion(bus_unit, si_unit, wheel_radius_m=radius)
        except ValueError as exc:
            hint = "" if sm.unit is not None else f" (the database states {sig.unit!r}; set unit)"
            problems.append((f"{path}.unit", f"{exc}{hint}"))
            continue
        # si = sign * (a * (scale * phys + offset) + b)
        sgn = float(sm.sign)
        total_a = sgn * a * sm.scale
        total_b = sgn * (a * sm.offset + b)
        qualifier = None
        ok_values: frozenset[int] = frozenset()
        if sm.qualifier is not None:
            if sm.qualifier.signal not in names:
                problems.append((f"{path}.qualifier.signal", f"signal {sm.qualifier.signal!r} not in message "
                                                             f"{sm.message}{_suggest(sm.qualifier.signal, names)}"))
            else:
                qualifier = msg.get_signal_by_name(sm.qualifier.signal)
                ok_values = frozenset(sm.qualifier.ok_values)
        lo = sm.minimum if sm.minimum is not None else sig.minimum
        hi = sm.maximum if sm.maximum is not None else sig.maximum
        if not spec.check_range:
            lo = hi = None
        signals[key] = SignalSpec(key, sm.message, sig, bus_unit, si_unit, total_a, total_b,
                                  None if lo is None else float(lo), None if hi is None else float(hi), qualifier, ok_values)

    derived = {name: DerivedSpec(name, d.function, tuple(d.inputs)) for name, d in mapping.derived.items()}
    available = {k for k in mapping.signals if not k.startswith(AUX_PREFIX)} | set(derived)
    for name in REQUIRED_SIGNALS:
        if name not in available:
            problems.append((f"mapping.signals.{name}", "required canonical signal is not mapped (nor derived)"))
    if not any(n.startswith("brake_pressure") for n in available):
        problems.append(("mapping.signals", "no brake pressure is mapped; expected brake_pressure_fl/_fr/_rl/_rr, "
                                             "brake_pressure_front/_rear or brake_pressure_master"))
    source = cfg.estimators.propulsion_source
    need = ("engine_torque", "gear") if source == "engine" else ("front_axle_torque",)
    for name in need:
        if name not in available:
            problems.append((f"mapping.signals.{name}", f"not mapped, but estimators.propulsion_source is {source!r}"))
    for name in ("excitation_request", "requested_torque", "requested_bias"):
        if name not in available:
            problems.append((f"mapping.signals.{name}",
                             "not mapped (nor derived); the monitor can never ACTIVATE without the excitation request"))

    outputs: dict[str, MessageSpec] = {}
    out_names = output_database.message_names()
    for i, oname in enumerate(output_names):
        path = "database.command_message" if i == 0 else f"database.diagnostics_messages[{i - 1}]"
        msg = output_database.message(oname)
        if msg is None:
            problems.append((path, f"output message {oname!r} not in {', '.join(output_database.files)}{_suggest(oname, out_names)}"))
            continue
        if i == 0:
            missing = [s for s in COMMAND_SIGNALS if s not in {x.name for x in msg.signals}]
            if missing:
                problems.append((path, f"output message {oname} lacks the signals {', '.join(missing)}"))
        ospec = _message_spec(oname, msg, output_database.file_of(oname), mapping.messages.get(oname),
                              mapping.defaults, f"mapping.messages.{oname}", problems, need_period=False)
        outputs[oname] = ospec
        id_key = (ospec.frame_id, bool(msg.is_extended_frame))
        clash = by_id.get(id_key) or (db_ids.get(id_key) if db_ids.get(id_key) != oname else None)
        if clash:
            problems.append((f"mapping.messages.{oname}", f"output frame ID 0x{id_key[0]:X} is also used by {clash} on "
                                                          f"the input bus; expected a free ID (set mapping.messages.{oname}.frame_id)"))
    sec = getattr(cfg, "security", None)
    if sec is not None and sec.key_file is not None:
        _secure(sec, messages, outputs, dbc.command_message, problems)
    if problems:
        raise MappingError(cfg.source, f"mapping does not match the database ({', '.join(database.files)})", problems)
    return ResolvedMapping(database, output_database, messages, signals, derived, outputs,
                           dbc.command_message, tuple(dbc.diagnostics_messages))
