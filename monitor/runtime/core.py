"""The monitor core shared by the daemon and the replay: frames in, one
decision per cycle and its output frames out. No I/O, no clock.

It wires the bus edge (monitor.busio.decoder.SignalDecoder and
monitor.busio.outputs.OutputSender without a bus) to the pipeline
(monitor.pipeline.Pipeline). Two service rules live here, not in the
pipeline:

* while the bus is down (``inputs_down``) every mapped input is handed to
  the pipeline as TIMEOUT, whatever was received before the outage, so the
  state machine cannot ACTIVATE until fresh frames arrive;
* while the last decision's state is ACTIVE, an input slower than the cycle
  is TIMEOUT once it is older than its timeout while ACTIVE
  (monitor.busio.supervision.ActiveFreshness), so its loss aborts within
  three cycles of its first missing frame;
* a cycle never steps back in time (monitor.busio.scheduler.cycle_time): one
  due at or before the previous cycle's time (out-of-order timestamps in a
  log, a frame stamped ahead of the daemon's clock) is decided just after it;
* a cycle that raises (decoder snapshot or pipeline), or that is decided too
  late, is answered fail-safe: the pipeline's answer to a cycle it could not
  decide (monitor.pipeline.Pipeline.fail_safe: ABORT when ACTIVE or within an
  abort's hold-off, else INHIBIT; FAULT, internal_error); the error is logged
  once per run of failures. A frame the decoder raises on is counted and
  dropped (the first and every 1000th logged), so the loop and its command
  frames go on.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import can

from monitor.activation.codes import Command, Reason, State
from monitor.busio.scheduler import cycle_time
from monitor.busio.signals import SignalSnapshot, SignalStatus, SignalValue
from monitor.errors import ConfigError

if TYPE_CHECKING:
    from monitor.busio.decoder import DecoderCounters
    from monitor.busio.mapping import ResolvedMapping
    from monitor.busio.outputs import DiagnosticsValues, OutputSender
    from monitor.config.model import StabmonConfig
    from monitor.regions.lookup import RegionLookup

log = logging.getLogger("stabmon.core")

__all__ = ["MonitorCore", "CycleOutput", "Decision", "DecisionPipeline", "FrameDecoder", "key_message_ids",
           "stale_snapshot"]

_NAN = float("nan")


class Decision(Protocol):
    """One cycle's decision (monitor.pipeline.Decision)."""

    time: float  #: cycle time [s]
    command: Command
    state: State
    reason: Reason
    margin: float  #: smallest gating margin [-]
    active_time_s: float  #: time since ACTIVATE began [s]

    @property
    def record(self) -> dict[str, Any] | None:
        """Every input, estimate and monitor value of the cycle (None: not known)."""


class FrameDecoder(Protocol):
    """The bus decoder (monitor.busio.decoder.SignalDecoder): frames in, the
    signals' snapshot at a cycle time out."""

    mapping: ResolvedMapping

    def feed(self, msg: can.Message) -> object: ...

    def snapshot(self, t: float) -> SignalSnapshot: ...

    def counters(self) -> DecoderCounters: ...


class DecisionPipeline(Protocol):
    """The decision layer (monitor.pipeline.Pipeline)."""

    def step(self, snap: SignalSnapshot) -> Decision: ...

    def fail_safe(self, t: float, error: str, snap: SignalSnapshot | None = None) -> Decision: ...


@dataclass(slots=True)
class CycleOutput:
    """One cycle's result: cycle time [s], the snapshot the pipeline saw,
    its decision and the frames to send (MonitorCommand first)."""

    t: float
    snapshot: SignalSnapshot
    decision: Decision
    frames: list[can.Message]


def stale_snapshot(snap: SignalSnapshot) -> SignalSnapshot:
    """``snap`` with every mapped signal marked TIMEOUT (bus outage)."""
    values = {}
    for name in snap:
        v = snap[name]
        if v.status is SignalStatus.NOT_MAPPED:
            values[name] = v
        else:
            values[name] = SignalValue(v.value, v.timestamp, SignalStatus.TIMEOUT)
    return SignalSnapshot(snap.time, values)


def key_message_ids(mapping: ResolvedMapping, names: tuple[str, ...], file: str | None = None) -> frozenset[int]:
    """Arbitration IDs of the cycle's key messages. ``names`` empty: the
    message carrying ``wheel_speed_rr`` (the wheel-speed message)."""
    if not names:
        spec = mapping.signals.get("wheel_speed_rr")
        if spec is None:
            raise ConfigError(
                f"{file or '<config>'}: service.key_messages: empty and wheel_speed_rr is not mapped; "
                "expected the name of the message that completes a cycle"
            )
        names = (spec.message,)
    ids = []
    for name in names:
        msg = mapping.database.message(name)
        if msg is None:
            raise ConfigError(
                f"{file or '<config>'}: service.key_messages: no message {name!r} in the database; "
                f"expected one of {', '.join(sorted(mapping.database.message_names())[:12])}"
            )
        ids.append(msg.frame_id)
    return frozenset(ids)


class MonitorCore:
    """Decoder + pipeline + output encoder (see the module doc).

    ``sender``: its ``command`` and ``diagnostics`` encoders build the
    cycle's frames, the diagnostics every ``diagnostics_period_s``;
    ``diagnostics``: maps a decision and the decision latency [s] to the
    diagnostics values (None: no diagnostics frames)."""

    def __init__(
        self,
        decoder: FrameDecoder,
        pipeline: DecisionPipeline,
        sender: OutputSender,
        key_ids: frozenset[int],
        diagnostics: Callable[[Any, float], DiagnosticsValues] | None = None,
    ):
        self.decoder = decoder
        self.pipeline = pipeline
        self.sender = sender
        self.key_ids = frozenset(key_ids)
        self._diagnostics = diagnostics
        self.last_decision: Decision | None = None
        self.last_t = -math.inf  #: time of the last cycle [s]
        self.failures = 0
        self._failing = False
        self.feed_failures = 0  #: frames the decoder raised on (dropped)
        self.latency_s = _NAN  #: the previous cycle's decision latency [s], sent in the diagnostics
        self.late_cycles = 0  #: cycles answered fail-safe because they were decided too late
        self._late = False
        self._last_diag_t = -math.inf
        #: the three-cycle rule while ACTIVE for inputs slower than the cycle (supervision.ActiveFreshness)
        from monitor.busio.supervision import ActiveFreshness

        rule = ActiveFreshness.from_mapping(decoder.mapping)
        self.active_freshness = rule if rule.limits else None

    @property
    def receive_ids(self) -> frozenset[int]:
        """Arbitration IDs the core uses: the decoder's mapped messages and the key messages."""
        return frozenset(spec.frame_id for spec in self.decoder.mapping.messages.values()) | self.key_ids

    # -- per frame ------------------------------------------------------------
    def feed(self, msg: can.Message) -> None:
        try:
            self.decoder.feed(msg)
        except Exception as exc:  # noqa: BLE001 - one bad frame must not end the loop; its signal goes stale
            self.feed_failures += 1
            n = self.feed_failures
            if n == 1 or n % 1000 == 0:  # the first, then every 1000th: no log flood at the frame rate
                log.error("decoding frame 0x%X failed (%s: %s); frame dropped (%d so far)", msg.arbitration_id,
                          type(exc).__name__, exc, n, exc_info=exc if n == 1 else None,
                          extra={"fields": {"event": "feed_error", "id": msg.arbitration_id, "count": n,
                                            "error": f"{type(exc).__name__}: {exc}"}})

    # -- per cycle ------------------------------------------------------------
    def decide(self, t: float, inputs_down: bool = False,
               snapshot: Callable[[], SignalSnapshot] | None = None) -> tuple[SignalSnapshot, Decision]:
        """Snapshot at ``t`` [s] (moved past the last cycle's time, module doc)
        and the pipeline's decision (fail-safe on error); the decision's
        ``time`` is the cycle's. ``snapshot``: makes the cycle's snapshot
        instead of the decoder (the replay's compiled frame path, which
        moved its time past the last cycle's already)."""
        t = self.last_t = cycle_time(t, self.last_t)
        snap = None
        try:
            snap = self.decoder.snapshot(t) if snapshot is None else snapshot()
            if inputs_down:
                snap = stale_snapshot(snap)
            last = self.last_decision
            if self.active_freshness is not None and last is not None and last.state is State.ACTIVE:
                snap = self.active_freshness.apply(snap)
            decision = self.pipeline.step(snap)
        except Exception as exc:  # noqa: BLE001 - any failure inside a cycle must still yield a safe frame
            decision = self._fail_safe(t, exc)
            if snap is None:
                snap = SignalSnapshot(t, {})  # nothing known: unknown means unsafe
        else:
            self._failing = False
        self.last_decision = decision
        return snap, decision

    def cycle(self, t: float, inputs_down: bool = False, diagnostics: bool = True, late_s: float = 0.0) -> CycleOutput:
        """One cycle: decision and its frames (command, then diagnostics when due).

        ``diagnostics=False``: only the command frame; the daemon sends it
        first and asks for the diagnostics afterwards
        (:meth:`diagnostics_frames`), so their values and encoding do not
        delay the command. ``late_s`` > 0: the caller decides this cycle that
        much later than its lag limit allows; the pipeline still steps (its
        estimators stay current) but the answer is the fail-safe one (ABORT
        when active, else INHIBIT; FAULT, internal_error)."""
        snap, d = self.decide(t, inputs_down)
        t = d.time
        if late_s > 0.0:
            d = self.late_decision(t, late_s)
        elif self._late:
            self._late = False
        cmd = self.sender.command.encode(d.command, d.state, d.reason, d.margin, d.active_time_s, timestamp=t)
        out = CycleOutput(t, snap, d, [cmd])
        if diagnostics:
            out.frames.extend(self.diagnostics_frames(out))
        return out

    def diagnostics_frames(self, out: CycleOutput) -> list[can.Message]:
        """The diagnostics frames of cycle ``out`` when they are due (every
        ``diagnostics_period_s``), else an empty list; never raises (they
        are informative, the command frame is what counts)."""
        t = out.t
        sender = self.sender
        diag_enc = sender.diagnostics
        period = sender.diagnostics_period_s
        if self._diagnostics is None or diag_enc is None or t - self._last_diag_t < period - 1e-6:
            return []
        self._last_diag_t = t
        try:
            values = self._diagnostics(out.decision, self.latency_s)
            frames: list[can.Message] = diag_enc.encode(values, timestamp=t)
            return frames
        except Exception:  # noqa: BLE001 - diagnostics are informative; never block the command
            return []

    def late_decision(self, t: float, late_s: float) -> Decision:
        """The fail-safe answer to a cycle decided ``late_s`` [s] too late
        (logged once per run of late cycles)."""
        self.late_cycles += 1
        if not self._late:
            self._late = True
            log.warning("cycle at t=%.3f decided %.1f ms after its lag limit; sending the fail-safe command until "
                        "the loop keeps up again", t, late_s * 1e3,
                        extra={"fields": {"event": "late_cycle", "late_ms": round(late_s * 1e3, 3)}})
        d = self._fail_safe(t, None)
        self.last_decision = d
        return d

    def _fail_safe(self, t: float, exc: BaseException | None) -> Decision:
        """The pipeline's fail-safe decision (Pipeline.fail_safe) after an
        exception ``exc`` (counted, logged once per run of failures), or for
        a late cycle (``exc`` None)."""
        if exc is not None:
            self.failures += 1
            if not self._failing:
                log.error("cycle at t=%.3f failed (%s: %s); sending the fail-safe command", t, type(exc).__name__,
                          exc, exc_info=exc,
                          extra={"fields": {"event": "cycle_error", "error": f"{type(exc).__name__}: {exc}"}})
                self._failing = True
        return self.pipeline.fail_safe(t, f"{type(exc).__name__}: {exc}" if exc is not None else "late")

    def final_frames(self, t: float) -> list[can.Message]:
        """The command frame sent when the daemon stops: INHIBIT, state INIT
        (no monitor from now on), counter and CRC continuing the sequence.
        INHIBIT also ends a running excitation (only ACTIVATE permits one)."""
        return [self.sender.command.encode(Command.INHIBIT, State.INIT, Reason.NONE, _NAN, 0.0, timestamp=t)]

    def rejected(self) -> dict[str, int]:
        """Cumulative rejected frames by reason (plus unknown IDs)."""
        c = self.decoder.counters()
        out = dict(c.rejected)
        out["unknown_id"] = c.unknown
        if self.feed_failures:
            out["decoder_error"] = self.feed_failures
        return out


# -- building the core from a config ------------------------------------------------
def diagnostics_from_decision(decision: Decision, latency_s: float = _NAN) -> DiagnosticsValues:
    """The diagnostics frames' values (monitor.busio.outputs.DiagnosticsValues)
    from a pipeline decision's record; NaN where the record has no value."""
    from monitor.busio.outputs import DiagnosticsValues

    r = decision.record or {}
    g = r.get

    def f(key: str) -> float:
        v = g(key, _NAN)
        try:
            return float(v)
        except (TypeError, ValueError):
            return _NAN

    def flag(key: str, good: int = 1) -> bool:
        v = g(key)
        return v is not None and v == v and int(v) == good

    return DiagnosticsValues(
        beta_rad=f("beta_rad"),
        alpha_r_rad=f("rear_slip_alpha_rad"),
        utilization_front=f("utilization_front_believed"),
        utilization_rear=f("utilization_rear_believed"),
        mu_used=f("mu_believed"),
        vx_mps=f("vx_mps"),
        region_margin=f("lookup_margin"),
        rear_slip_limit_rad=f("rear_slip_limit_rad"),
        decision_latency_s=latency_s,
        region_found=flag("lookup_in_table"),
        lookup_ok=flag("lookup_stable"),
        rear_slip_ok=flag("rear_slip_tripped", 0),
        rear_lock_ok=flag("rear_locked", 0),
        envelope_ok=flag("envelope_slip_ok") and flag("envelope_yaw_ok"),
        phase_plane_ok=flag("phase_plane_ok"),
        mu_bus=f("mu"),
        mu_tires=f("mu_tires"),
        mu_tires_sigma=f("mu_tires_sigma"),
        mu_lower_bound=f("mu_lower_bound"),
        friction_mismatch=flag("friction_mismatch"),
        utilization_ok=flag("utilization_tripped", 0),
        utilization_margin_front=f("utilization_margin_front"),
        utilization_margin_rear=f("utilization_margin_rear"),
    )


def load_region_lookup(cfg: StabmonConfig) -> RegionLookup:
    """The region lookup of the config's ``table`` section; the table must
    have been built for the configured vehicle, driveline and tires
    (TableError otherwise, naming the file)."""
    import os

    from monitor.regions.lookup import RegionLookup
    from monitor.regions.params import model_params_hash
    from monitor.regions.table import load_table

    base = os.path.dirname(os.path.abspath(cfg.source)) if cfg.source else None
    expected = model_params_hash(cfg.vehicle, cfg.driveline, cfg.tires, base_dir=base)
    table = load_table(cfg.table.path, expected_params_hash=expected, allow_hash_mismatch=cfg.table.allow_hash_mismatch)
    return RegionLookup(table)


def build_core(cfg: StabmonConfig, mapping: ResolvedMapping | None = None, *,
               lookup: RegionLookup | None = None) -> MonitorCore:
    """Decoder, pipeline (with the region table of ``cfg.table``) and output
    encoder for a loaded config (monitor.config.loader.load_config)."""
    from monitor.busio.decoder import SignalDecoder
    from monitor.busio.mapping import resolve_mapping
    from monitor.busio.outputs import OutputSender
    from monitor.pipeline import Pipeline

    if mapping is None:
        mapping = resolve_mapping(cfg)
    if lookup is None:
        lookup = load_region_lookup(cfg)
    decoder = SignalDecoder(mapping)
    sender = OutputSender.from_config(cfg, None, mapping)
    pipeline = Pipeline.from_config(cfg, lookup)
    keys = key_message_ids(mapping, cfg.service.key_messages, cfg.source)
    return MonitorCore(decoder, pipeline, sender, keys, diagnostics_from_decision)
