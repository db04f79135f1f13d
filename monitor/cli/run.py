"""`stabmon run`: the monitor daemon on a CAN bus.

Loads the config and the region table (exit 2 with one message if either is
unreadable), opens the bus (flags, else the config's bus section, else
python-can's own configuration, else socketcan vcan0 if present, else the
demo: a virtual bus with the simulated car), then runs until SIGINT/SIGTERM,
which send a final INHIBIT and exit 0.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import threading
import time
from typing import Literal

from monitor.errors import ConfigError

log = logging.getLogger("stabmon.run")

#: python-can interfaces whose frames carry receive stamps of the local clock (time.time)
LOCAL_CLOCK_INTERFACES = frozenset({"socketcan", "virtual"})


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "run",
        help="run the monitor daemon on a CAN bus",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Run the stability monitor on a CAN bus: decode the car's frames, run one monitor cycle per "
            "key message (timer fallback when the bus is silent) and send the MonitorCommand every cycle "
            "and the diagnostics at their rate.\n\n"
            "Bus: --interface/--channel, else the config's bus section, else python-can's configuration "
            "(CAN_INTERFACE, CAN_CHANNEL, ~/.canrc, /etc/can.conf), else socketcan vcan0 when it exists, "
            "else a demo: a python-can virtual bus together with the simulated car.\n\n"
            "Logs one line per state change with its reason and a health line every --health-interval "
            "seconds. SIGINT/SIGTERM stop it cleanly: the last frame sent is INHIBIT, exit code 0. "
            "Under systemd (Type=notify) it reports READY=1 and pings the watchdog."
        ),
        epilog=(
            "examples:\n"
            "  stabmon run                                   # demo, or vcan0 if present\n"
            "  stabmon run --interface socketcan --channel vcan0\n"
            "  stabmon run --config car.yaml --log-format json --health-interval 5"
        ),
    )
    parser.add_argument("--config", metavar="FILE", help="config YAML (default: config/default.yaml)")
    parser.add_argument("--interface", help="python-can interface, e.g. socketcan, virtual, pcan")
    parser.add_argument("--channel", help="python-can channel, e.g. vcan0, can0")
    parser.add_argument("--bitrate", type=int, metavar="BIT/S", help="bus bitrate (default: config bus.bitrate)")
    parser.add_argument("--log-format", choices=("text", "json"), help="log lines as text or JSON (default: config logging.json)")
    parser.add_argument(
        "--health-interval", type=float, metavar="S", help="seconds between health lines (default: config logging.health_period_s)"
    )
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (as if SIGTERM came)")
    parser.add_argument("--demo", action="store_true",
                        help="run on a python-can virtual bus with the simulated car, whatever else is configured")
    parser.add_argument("--no-demo-car", action="store_true", help="in demo mode, do not start the simulated car")
    parser.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="run with real-time priority N (Linux SCHED_FIFO, 1-99; needs root or CAP_SYS_NICE, "
                             "else a warning and normal priority); 0 (default): normal priority. On a loaded host "
                             "this removes the preemption that otherwise dominates the cycle time p99")
    parser.set_defaults(func=run)
    return parser


def _log_level(name: str, verbose: int) -> int:
    """The config's logging.level; -v (or more) means debug."""
    if verbose:
        return logging.DEBUG
    return {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}[name]


def request_realtime_priority(priority: int) -> bool:
    """Put this process's calling thread (and the threads and processes it
    starts afterwards, which inherit it) under SCHED_FIFO at ``priority``.
    Returns False, with a warning, where that is not allowed or not Linux."""
    import os

    lo, hi = (os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)) \
        if hasattr(os, "SCHED_FIFO") else (1, 99)
    if not lo <= priority <= hi:
        raise ConfigError(f"--rt-priority: expected 0 (off) or {lo}..{hi}, got {priority}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        log.warning("--rt-priority %d: real-time scheduling not available (%s); running at normal priority",
                    priority, exc, extra={"fields": {"event": "rt_priority", "granted": False, "error": str(exc)}})
        return False
    log.info("running with real-time priority SCHED_FIFO %d", priority,
             extra={"fields": {"event": "rt_priority", "granted": True, "priority": priority}})
    return True


def run(args: argparse.Namespace) -> int:
    from monitor.config.loader import default_config_path, load_config_and_mapping
    from monitor.runtime.busio_link import BusLink, resolve_bus_settings
    from monitor.runtime.core import build_core
    from monitor.runtime.daemon import Daemon
    from monitor.runtime.logsetup import configure_logging
    from monitor.timescale import ENV as TIME_SCALE_ENV
    from monitor.timescale import TimeScale

    cfg, mapping = load_config_and_mapping(args.config or default_config_path())
    fmt: Literal["text", "json"] = args.log_format or ("json" if cfg.logging.json else "text")
    stream = None
    if cfg.logging.file:
        stream = open(cfg.logging.file, "a", encoding="utf-8", buffering=1)  # noqa: SIM115 - lives as long as the process
    configure_logging(fmt, _log_level(cfg.logging.level, getattr(args, "verbose", 0)), stream=stream)

    # $STABMON_TIME_SCALE (tests under emulation): the link and the daemon read one stretched
    # clock, so every period, timeout and deadline lasts k times longer on the wall clock
    scale = TimeScale.from_env()  # ConfigError -> exit 2
    core = build_core(cfg, mapping)  # TableError / ConfigError -> exit 2 via the CLI
    health = args.health_interval if args.health_interval is not None else cfg.logging.health_period_s
    if not health > 0:
        raise ConfigError(f"--health-interval: expected a positive number of seconds, got {health}")
    if args.demo:
        if args.interface or args.channel:
            raise ConfigError("--demo: runs on its own virtual bus; leave out --interface/--channel")
        from monitor.runtime.busio_link import DEMO_CHANNEL, BusSettings

        settings = BusSettings("virtual", DEMO_CHANNEL, {}, "--demo", demo=True)
    else:
        settings = resolve_bus_settings(args.interface, args.channel, args.bitrate or None, cfg.bus)
    if not scale.real_time:
        if settings.demo:  # the demo's car and bus bridge keep real time
            raise ConfigError(f"${TIME_SCALE_ENV}={scale.k:g}: the demo runs in real time only; "
                              "unset it or name a bus (--interface/--channel)")
        log.warning("%s from $%s: every period, timeout and deadline lasts %g times longer on the wall clock "
                    "(a test setting, never for a car)", scale.describe(), TIME_SCALE_ENV, scale.k,
                    extra={"fields": {"event": "time_scale", "k": scale.k}})
    if getattr(args, "rt_priority", 0):
        request_realtime_priority(args.rt_priority)
    link = BusLink(settings, cfg.service.reconnect, time_scale=scale)
    period = cfg.bus.command_period_s
    # the lag guard compares a cycle's due time (its key frame's receive stamp) with the local
    # clock: only where the bus stamps frames with that clock (the kernel, python-can's virtual bus);
    # an interface's own hardware clock may be off by more than the limit and would fault every cycle
    lag_guard = settings.interface in LOCAL_CLOCK_INTERFACES
    if not lag_guard:
        log.info("lag guard off: %s stamps frames with its own clock", settings.interface,
                 extra={"fields": {"event": "lag_guard_off", "interface": settings.interface}})
    daemon = Daemon(core, link, period_s=period, fallback_delay_s=cfg.service.fallback_delay_periods * period,
                    health_interval_s=health, max_lag_s=cfg.service.max_lag_periods * period if lag_guard else math.inf,
                    clock=time.time if scale.real_time else scale.time)
    keys = ", ".join(f"0x{k:03X}" for k in sorted(core.key_ids))
    log.info(
        "stabmon monitoring %s; cycle %.0f ms on key frame(s) %s, timer after %.0f ms of silence; config %s; table %s",
        settings.describe(), period * 1e3, keys, cfg.service.fallback_delay_periods * period * 1e3, cfg.source,
        cfg.table.path,
        extra={"fields": {"event": "start", "interface": settings.interface, "channel": str(settings.channel),
                          "bus_source": settings.source, "demo": settings.demo, "config": cfg.source,
                          "table": cfg.table.path}},
    )

    demo = None
    if settings.demo and not args.no_demo_car:
        from monitor.sim.demo import DemoCar

        log.info("no bus configured and no vcan0: demo mode, the simulated car drives on the virtual bus %r",
                 settings.channel, extra={"fields": {"event": "demo"}})
        link.open()  # join the virtual channel before the car sends
        demo = DemoCar(str(settings.channel))
        # the car runs in its own process; only the bridge's two threads share
        # this process's GIL: let the daemon's thread take it back within
        # 0.5 ms of a bridge burst instead of the default 5 ms
        import sys

        sys.setswitchinterval(0.0005)

    def on_signal(signum, _frame):
        log.info("received %s, stopping", signal.Signals(signum).name,
                 extra={"fields": {"event": "signal", "signal": signal.Signals(signum).name}})
        daemon.stop()

    in_main = threading.current_thread() is threading.main_thread()
    old = {}
    if in_main:
        for s in (signal.SIGINT, signal.SIGTERM):
            old[s] = signal.signal(s, on_signal)
    timer = None
    if args.duration is not None:
        timer = threading.Timer(scale.wall_s(max(args.duration, 0.0)), daemon.stop)
        timer.daemon = True
        timer.start()
    try:
        if demo is not None:
            demo.start()
        return daemon.run()
    finally:
        if timer is not None:
            timer.cancel()
        if demo is not None:
            demo.stop()
        for s, h in old.items():
            signal.signal(s, h)
