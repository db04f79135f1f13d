"""Opening the daemon's CAN bus: where the settings come from, and a link
that survives bus errors and vanished interfaces by reopening with
exponential backoff.

Settings, first match wins:

1. command-line flags ``--interface/--channel/--bitrate``;
2. the config file's ``bus`` section, when it names an interface;
3. python-can's own configuration: ``CAN_INTERFACE``/``CAN_CHANNEL``/
   ``CAN_BITRATE`` and the files ``~/can.conf``, ``/etc/can.conf``,
   ``~/.can``, ``~/.canrc`` (via :func:`can.util.load_config`);
4. a ``vcan0`` present on this host: socketcan ``vcan0``;
5. otherwise the demo: a python-can ``virtual`` bus shared with the
   simulated car in the same process.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import can

from monitor.config.service import ReconnectConfig
from monitor.runtime.socketcan_io import KernelFilter, is_socketcan, receive_filters
from monitor.timescale import TimeScale

if TYPE_CHECKING:
    from can.typechecking import CanFilter

log = logging.getLogger("stabmon.bus")

__all__ = ["BusSettings", "resolve_bus_settings", "BusLink", "DEMO_CHANNEL", "vcan0_present"]

#: virtual-bus channel of the built-in demo (daemon + simulated car)
DEMO_CHANNEL = "stabmon-demo"

#: errors that mean "the bus failed", as opposed to bugs
BUS_ERRORS: tuple[type[BaseException], ...] = (can.CanError, OSError)


@dataclass(frozen=True)
class BusSettings:
    """How to open the bus, and where that choice came from."""

    interface: str
    channel: Any
    options: dict[str, Any] = field(default_factory=dict)  #: further can.Bus keyword arguments (bitrate, ...)
    source: str = ""  #: "command line", "config file", "python-can configuration", "vcan0 present", "demo"
    demo: bool = False  #: True: run the simulated car next to the daemon

    def describe(self) -> str:
        extra = "".join(f" {k}={v}" for k, v in self.options.items())
        return f"{self.interface} {self.channel}{extra} (from {self.source})"


def vcan0_present() -> bool:
    """True when this Linux host has a network interface named vcan0."""
    return os.path.exists("/sys/class/net/vcan0")


def _section_value(section: Any, name: str) -> Any:
    if section is None:
        return None
    if isinstance(section, dict):
        return section.get(name)
    return getattr(section, name, None)


def resolve_bus_settings(
    interface: str | None = None,
    channel: str | None = None,
    bitrate: int | None = None,
    config_bus: Any = None,
    *,
    python_can_config: Callable[[], dict[str, Any]] | None = None,
    has_vcan0: Callable[[], bool] = vcan0_present,
) -> BusSettings:
    """Pick the bus settings by the precedence of this module's docstring.

    ``config_bus`` is the config's ``bus`` section (an object or mapping
    with ``interface``, ``channel``, ``bitrate`` and optionally ``options``);
    ``python_can_config`` defaults to :func:`can.util.load_config`."""
    if interface or channel:
        if not interface:
            interface = _section_value(config_bus, "interface") or "socketcan"
        opts = {"bitrate": bitrate} if bitrate else {}
        return BusSettings(interface, channel if channel is not None else _default_channel(interface), opts, "command line")

    cfg_interface = _section_value(config_bus, "interface")
    if cfg_interface:
        opts = dict(_section_value(config_bus, "options") or {})
        br = bitrate or _section_value(config_bus, "bitrate")
        if br:
            opts["bitrate"] = int(br)
        ch = _section_value(config_bus, "channel")
        return BusSettings(cfg_interface, ch if ch is not None else _default_channel(cfg_interface), opts, "config file")

    loader = python_can_config or can.util.load_config
    try:
        found = dict(loader())
    except (can.CanInterfaceNotImplementedError, ValueError):
        found = {}
    if found.get("interface"):
        iface = found.pop("interface")
        ch = found.pop("channel", None)
        opts = {k: v for k, v in found.items() if v is not None}
        if bitrate:
            opts["bitrate"] = bitrate
        return BusSettings(iface, ch if ch is not None else _default_channel(iface), opts, "python-can configuration")

    if has_vcan0():
        return BusSettings("socketcan", "vcan0", {"bitrate": bitrate} if bitrate else {}, "vcan0 present")
    return BusSettings("virtual", DEMO_CHANNEL, {}, "demo: no bus configured and no vcan0", demo=True)


def _default_channel(interface: str) -> Any:
    return {"socketcan": "vcan0", "virtual": DEMO_CHANNEL}.get(interface)


class BusLink:
    """A CAN bus that reopens itself after errors.

    ``recv`` and ``send`` never raise bus errors: a failure closes the bus,
    logs it once and schedules a reopen after a delay that grows by
    ``reconnect.factor`` per failed attempt up to ``reconnect.max_s``; the
    delay resets once a frame is received again. While the link is down,
    ``recv`` sleeps for its timeout (so the caller's timer cycles keep
    running) and ``send`` returns False.

    ``factory`` builds the bus from the settings (``can.Bus`` by default;
    tests pass fault injectors). Frames go through python-can's own
    ``send`` and ``recv``.

    :attr:`receive_ids` (None: all) become the bus's python-can receive
    filters (``can_filters``, and ``set_filters`` when they change): on
    SocketCAN the kernel's, whose kept-away frames :attr:`filtered` counts
    (monitor.runtime.socketcan_io.KernelFilter); other interfaces filter as
    python-can does for them (the virtual bus in this process's ``recv``,
    uncounted).

    ``time_scale`` (:class:`monitor.timescale.TimeScale`; replaces ``clock``
    and ``sleep``): the link works in logical time: its clock and sleeps (the
    reconnect delays) are logical, a receive timeout is logical seconds and
    a received frame's stamp is logical time (wall stamp / k). With the
    daemon's clock (the same scale's ``time``) this is the one place where
    the daemon's frames and waits meet the wall clock."""

    def __init__(
        self,
        settings: BusSettings,
        reconnect: ReconnectConfig = ReconnectConfig(),
        factory: Callable[..., can.BusABC] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        time_scale: TimeScale | None = None,
    ):
        if time_scale is not None:
            clock, sleep = time_scale.monotonic, time_scale.sleep
        #: the stretched clock whose conversions recv applies (None: real time, k = 1)
        self.time_scale = time_scale if time_scale is not None and not time_scale.real_time else None
        self.settings = settings
        self.reconnect = reconnect
        self._factory = factory or can.Bus
        self._clock = clock
        self._sleep = sleep
        self.bus: can.BusABC | None = None
        self.retry_at = 0.0
        self._delay = reconnect.initial_s
        self._down_since: float | None = None
        self._last_error = ""
        self.errors = 0  #: bus failures (open, recv or send) since start
        self.outages = 0  #: times the link went down
        self.receive_ids: frozenset[int] | None = None
        self._filter: KernelFilter | None = None
        self._filtered_before = 0  #: frames filtered on buses closed since
        self._next_filter_sample = 0.0  #: clock time of the next KernelFilter.sample
        self.received = 0  #: frames received since start
        self.sent = 0  #: frames sent since start

    def set_receive_ids(self, ids: frozenset[int] | None) -> None:
        """The IDs this link receives (None: all); applies now and at every reopen."""
        self.receive_ids = None if ids is None else frozenset(ids)
        self._unregister()
        if self.bus is not None:
            try:
                self.bus.set_filters(self._can_filters())
            except BUS_ERRORS as exc:  # no filter: the daemon drops and counts unknown IDs itself
                log.warning("bus %s: receive filter not set (%s); unknown IDs are dropped in the daemon",
                            self.settings.channel, exc)
                return
            self._register()

    def _can_filters(self) -> list[CanFilter] | None:
        return None if self.receive_ids is None else receive_filters(self.receive_ids)

    @property
    def filtered(self) -> int:
        """Frames the kernel's receive filter kept away from this link since start (socketcan)."""
        return self._filtered_before + (self._filter.dropped if self._filter is not None else 0)

    def _register(self) -> None:
        if self.receive_ids is not None and self.bus is not None and is_socketcan(self.bus):
            self._filter = KernelFilter(self.bus, lambda: (self.received, self.sent))

    def _unregister(self) -> None:
        f, self._filter = self._filter, None
        if f is not None:
            self._filtered_before += f.dropped

    @property
    def up(self) -> bool:
        return self.bus is not None

    def open(self) -> bool:
        """Try to open now; on failure schedule the next attempt. After an
        outage the link counts as back only once a frame was received or
        sent on it (a socketcan bus opens on a link that is down)."""
        options = dict(self.settings.options)
        filters = self._can_filters()
        if filters is not None:
            options["can_filters"] = filters
        try:
            self.bus = self._factory(interface=self.settings.interface, channel=self.settings.channel, **options)
        except BUS_ERRORS as exc:
            self.bus = None
            self._failed(f"cannot open {self.settings.interface} {self.settings.channel}: {exc}")
            return False
        self._register()
        return True

    def _working(self) -> None:
        """A frame went through: end an outage and reset the backoff."""
        if self._down_since is not None:
            down = self._clock() - self._down_since
            log.warning("bus %s %s works again after %.1f s down; inputs count as stale until fresh frames arrive",
                        self.settings.interface, self.settings.channel, down,
                        extra={"fields": {"event": "bus_up", "down_s": round(down, 3)}})
            self._down_since = None
        self._delay = self.reconnect.initial_s

    @property
    def in_outage(self) -> bool:
        """True from a failure until a frame goes through again."""
        return self._down_since is not None

    def _failed(self, what: str) -> None:
        now = self._clock()
        self.errors += 1
        if self._down_since is None:
            self._down_since = now
            self.outages += 1
            self._delay = self.reconnect.initial_s
            level = logging.ERROR
        else:
            self._delay = min(self._delay * self.reconnect.factor, self.reconnect.max_s)
            level = logging.WARNING if what != self._last_error else logging.INFO
        self._last_error = what
        self.retry_at = now + self._delay
        log.log(level, "bus error: %s; retrying in %.2f s", what, self._delay,
                extra={"fields": {"event": "bus_error", "error": what, "retry_in_s": round(self._delay, 3)}})

    def _drop(self, what: str) -> None:
        self.close()
        self._failed(what)

    def poll(self) -> None:
        """Reopen when the link is down and the retry time has come."""
        if self.bus is None and self._clock() >= self.retry_at:
            self.open()

    def recv(self, timeout: float) -> can.Message | None:
        """Next frame within ``timeout`` [s], or None."""
        bus = self.bus
        if bus is None:
            wait = min(timeout, max(self.retry_at - self._clock(), 0.0))
            if wait > 0:
                self._sleep(wait)
            self.poll()
            return None
        scale = self.time_scale
        if scale is not None:
            timeout = scale.wall_s(timeout)
        try:
            msg = bus.recv(timeout)
        except BUS_ERRORS as exc:
            self._drop(f"receive on {self.settings.interface} {self.settings.channel} failed: {exc}")
            return None
        if msg is not None:
            if scale is not None:
                msg.timestamp = scale.stamp(msg.timestamp)
            self.received += 1
            if self._down_since is not None:
                self._working()
        elif self._filter is not None:
            now = self._clock()
            if now >= self._next_filter_sample:  # the queue is empty now: the kernel filter's count is exact
                self._next_filter_sample = now + 1.0
                self._filter.sample()
        return msg

    def send(self, msg: can.Message) -> bool:
        """Send one frame; False when the link is down or the send failed."""
        bus = self.bus
        if bus is None:
            return False
        try:
            bus.send(msg)
        except BUS_ERRORS as exc:
            self._drop(f"send on {self.settings.interface} {self.settings.channel} failed: {exc}")
            return False
        self.sent += 1
        if self._down_since is not None:
            self._working()
        return True

    def close(self) -> None:
        self._unregister()
        bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - a broken bus may fail to close; it is dropped anyway
                pass
