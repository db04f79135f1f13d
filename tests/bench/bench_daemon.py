"""Daemon decision latency on python-can's virtual bus (goal: p99
under 1 ms from the frame that completes a cycle to the command frame, no
missed cycle), alone and with 20,000 frames/s of unrelated traffic, plus the
loop's capacity on one core.

Latency of a cycle = the command frame's send time minus the send time of
the key frame (WheelSpeeds) that made the cycle, both stamped by the virtual
bus / the same clock: receive, decode, pipeline, encode and send.

Scenarios (each over --cycles cycles of the simulated car's real traffic,
~560 frames/s, sent at its wall-clock times):

1. threads: the car's traffic (and the flood: 20,000 frames/s of an ID the
   database does not know) sent by threads of the daemon's process, so they
   share its GIL (the demo's layout before it moved the car out);
2. processes: the same traffic from spawned processes, bridged onto the
   daemon's virtual bus by monitor.sim.bus_bridge (two mostly-blocked
   threads per participant in the daemon's process), so the measured
   latency is the daemon's, not the generator's; the flood's ID, which the
   daemon does not receive, stays in the flood's process (the bridge's
   ``deliver_ids``: a receive filter at the source, as a kernel filter on
   socketcan) and is counted by the bridge;
3. --notifier: the thread variants with a 0.2 ms switch interval and with
   frames handed over by a can.Notifier thread through a queue (the
   process-wide switch interval as given; scenarios 1 and 2 run with the
   daemon's own, monitor.runtime.daemon.SWITCH_INTERVAL_S, or --switch-ms);
4. capacity: the same loop in virtual time (scripted bus, no waiting), frames
   per second of CPU with the default traffic plus the 20,000 frames/s flood.

The machine's own scheduling noise (a fixed 0.2 ms of work, timed) is
printed first: on a loaded host every wake-up pays it, whatever the daemon
does. Run under ``chrt -f 10`` (real-time priority, as the systemd unit can
grant with CPUSchedulingPolicy=fifo) to take other load out of the figures.

Run: .venv/bin/python tests/bench/bench_daemon.py [--cycles N] [--quick]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import queue
import sys
import threading
import time
import uuid

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402
import numpy as np  # noqa: E402

from monitor.config.loader import default_config_path, load_config_and_mapping  # noqa: E402
from monitor.runtime.busio_link import BusLink, BusSettings  # noqa: E402
from monitor.runtime.daemon import SWITCH_INTERVAL_S, Daemon  # noqa: E402
from monitor.runtime.sdnotify import SdNotifier  # noqa: E402

FLOOD_ID = 0x555  # not in dbc/stabmon.dbc
WHEEL_SPEEDS_ID = 0xB0


def car_frames(seconds: float) -> list[can.Message]:
    from monitor.sim.car import CarSetup, SimulatedCar
    from monitor.sim.manoeuvres import build_manoeuvre

    car = SimulatedCar(build_manoeuvre("straight", speed_kmh=50.0, duration_s=seconds), CarSetup(bus_jitter_s=0.0))
    return car.run()


def make_core(cfg, mapping):
    from monitor.runtime.core import build_core, load_region_lookup

    try:
        lookup = load_region_lookup(cfg)
    except Exception:  # noqa: BLE001 - latency does not depend on the region's content
        lookup = None
    if lookup is not None:
        return build_core(cfg, mapping, lookup=lookup), "default region table"
    from monitor.busio.decoder import SignalDecoder
    from monitor.busio.outputs import OutputSender
    from monitor.pipeline import Pipeline
    from monitor.runtime.core import MonitorCore, diagnostics_from_decision, key_message_ids

    core = MonitorCore(SignalDecoder(mapping), Pipeline.from_config(cfg, None), OutputSender.from_config(cfg, None, mapping),
                       key_message_ids(mapping, cfg.service.key_messages), diagnostics_from_decision)
    return core, "no region table (lookup finds no region)"


class NotifierLink(BusLink):
    """BusLink whose frames come from a can.Notifier thread through a queue."""

    def open(self) -> bool:
        ok = super().open()
        if ok:
            self._q: queue.SimpleQueue = queue.SimpleQueue()
            self._notifier = can.Notifier(self.bus, [self._q.put], timeout=0.1)
        return ok

    def recv(self, timeout: float):
        try:
            return self._q.get(timeout=timeout) if timeout > 0 else self._q.get_nowait()
        except queue.Empty:
            return None

    def close(self) -> None:
        if getattr(self, "_notifier", None) is not None:
            self._notifier.stop()
        super().close()


def sender(bus: can.BusABC, frames: list[can.Message], stop: threading.Event, stats: dict) -> None:
    """Send the car's frames at their wall-clock times (relative to now)."""
    t0 = time.perf_counter() - frames[0].timestamp + 0.2
    late = 0
    for m in frames:
        if stop.is_set():
            break
        wait = t0 + m.timestamp - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        elif wait < -0.005:
            late += 1
        bus.send(m)
    stats["late"] = late
    stats["sent"] = len(frames)


def flooder(bus: can.BusABC, rate: float, stop: threading.Event, stats: dict) -> None:
    """``rate`` frames/s of FLOOD_ID in 1 ms bursts."""
    msg = can.Message(arbitration_id=FLOOD_ID, data=bytes(8), is_extended_id=False)
    per_ms = rate / 1000.0
    sent = 0
    t0 = time.perf_counter()
    while not stop.is_set():
        due = int((time.perf_counter() - t0) * rate) - sent
        for _ in range(max(0, min(due, int(4 * per_ms) + 1))):
            bus.send(msg)
            sent += 1
        time.sleep(0.001)
    stats["flood_sent"] = sent
    stats["flood_rate"] = sent / (time.perf_counter() - t0)


def car_participant(bus, stop, fields: list, lead_s: float) -> None:
    """Process side of the car traffic: the frames (as bridge fields) at
    their wall-clock times, the frames due together in one batch."""
    import logging

    from monitor.sim.bus_bridge import message_from_fields

    frames = [message_from_fields(f) for f in fields]
    t0 = time.perf_counter() - frames[0].timestamp + lead_s
    late = 0
    i, n = 0, len(frames)
    while i < n and not stop.is_set():
        wait = t0 + frames[i].timestamp - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        elif wait < -0.005:
            late += 1
        j = i + 1
        while j < n and frames[j].timestamp - frames[i].timestamp < 1e-4:
            j += 1
        bus.send_batch(frames[i:j])
        i = j
    bus.send_log(logging.DEBUG, "car traffic done", {"event": "car_done", "late": late, "sent": i})


def flood_participant(bus, stop, rate: float) -> None:
    """Process side of the flood: ``rate`` frames/s of FLOOD_ID, one batch
    per millisecond."""
    import logging

    msg = can.Message(arbitration_id=FLOOD_ID, data=bytes(8), is_extended_id=False)
    per_ms = rate / 1000.0
    sent = 0
    t0 = time.perf_counter()
    while not stop.is_set():
        due = int((time.perf_counter() - t0) * rate) - sent
        k = max(0, min(due, int(4 * per_ms) + 1))
        if k:
            bus.send_batch([msg] * k)
            sent += k
        time.sleep(0.001)
    bus.send_log(logging.DEBUG, "flood done", {"event": "flood_done", "sent": sent,
                                               "rate": sent / (time.perf_counter() - t0)})


def scenario(name: str, cfg, mapping, frames, *, flood: float, link_cls=BusLink, switch: float | None = None,
             processes: bool = False, daemon_switch: float | None = SWITCH_INTERVAL_S) -> dict:
    old_switch = sys.getswitchinterval()
    if switch is not None:
        sys.setswitchinterval(switch)
    channel = f"bench-{uuid.uuid4().hex}"
    core, note = make_core(cfg, mapping)

    class Timed(link_cls):
        """Stamps when the daemon got each key frame, to split latency into
        waiting (queue, wake-up, GIL, OS scheduling) and processing."""

        last_rx = 0.0
        key_ts = 0.0
        key_pending = False

        def recv(self, timeout):
            m = super().recv(timeout)
            if m is not None and m.arbitration_id == WHEEL_SPEEDS_ID:
                self.last_rx = time.time()
                self.key_ts = m.timestamp
                self.key_pending = True
            return m

    link = Timed(BusSettings("virtual", channel, {}, "bench"))
    lat_key: list[float] = []
    proc: list[float] = []

    first: dict = {}

    def on_cycle(out, latency):
        if link.key_pending and out.t >= link.key_ts:
            if not first:  # the timer cycles before the car's first frame are not counted
                first.update(timer=daemon.metrics.timer_cycles, missed=daemon.metrics.missed_deadlines)
            # a key-frame cycle (timer cycles have no completing frame); its
            # command went out at key_ts + latency (the diagnostics after it)
            link.key_pending = False
            lat_key.append(latency)
            proc.append(link.key_ts + latency - link.last_rx)

    daemon = Daemon(core, link, period_s=cfg.bus.command_period_s,
                    fallback_delay_s=cfg.service.fallback_delay_periods * cfg.bus.command_period_s,
                    health_interval_s=1e9, notifier=SdNotifier({}), on_cycle=on_cycle,
                    switch_interval_s=daemon_switch)
    link.open()
    stop = threading.Event()
    stats: dict = {}
    th_d = threading.Thread(target=daemon.run, daemon=True)
    if processes:
        from monitor.sim.bus_bridge import ParticipantProcess, message_fields

        car_p = ParticipantProcess(car_participant, ([message_fields(f) for f in frames], 1.5), channel=channel,
                                   forward_ids=(0x80,), name="bench-car")
        flood_p = ParticipantProcess(flood_participant, (flood,), channel=channel, forward_ids=(), name="bench-flood",
                                     deliver_ids=core.receive_ids) \
            if flood else None
        car_p.start()
        if flood_p is not None:
            flood_p.start()
        th_d.start()
        daemon.wait_running()
        load0 = os.getloadavg()[0]
        car_p.join(len(frames) / 400 + 60)  # the car's traffic ends by itself
        time.sleep(0.05)
        m = daemon.metrics
        key_cycles, timer_cycles, missed = m.key_cycles, m.timer_cycles - first.get("timer", 0), \
            m.missed_deadlines - first.get("missed", 0)
        if flood_p is not None:
            flood_p.stop()
            stats.update(flood_rate=flood_p.bridge.last_fields.get("flood_done", {}).get("rate", 0.0))
        stats.update(late=car_p.bridge.last_fields.get("car_done", {}).get("late", 0))
        n_cmd = car_p.bridge.frames_out
        car_p.stop()
        daemon.stop()
        th_d.join(5)
    else:
        car_bus = can.Bus(interface="virtual", channel=channel)  # the car and the flood share it (no copies to each other)
        th_d.start()
        daemon.wait_running()
        th_f = None
        if flood:
            th_f = threading.Thread(target=flooder, args=(car_bus, flood, stop, stats), daemon=True)
            th_f.start()
        load0 = os.getloadavg()[0]
        sender(car_bus, frames, stop, stats)
        time.sleep(0.05)
        stop.set()
        if th_f is not None:
            th_f.join()
        m = daemon.metrics
        key_cycles, timer_cycles, missed = m.key_cycles, m.timer_cycles - first.get("timer", 0), \
            m.missed_deadlines - first.get("missed", 0)
        daemon.stop()
        th_d.join(5)
        # drain the car bus's queue (the daemon's commands)
        n_cmd = 0
        while (x := car_bus.recv(0)) is not None:
            n_cmd += x.arbitration_id == 0x80
        car_bus.shutdown()
    sys.setswitchinterval(old_switch)
    keys_sent = sum(1 for f in frames if f.arbitration_id == WHEEL_SPEEDS_ID)
    lat = np.asarray(lat_key) * 1e3
    pr = np.asarray(proc) * 1e3
    res = {
        "name": name, "cycles": len(lat), "key_frames_sent": keys_sent, "key_cycles": key_cycles,
        "timer_cycles": timer_cycles, "missed_deadlines": missed, "commands_seen_by_car": n_cmd,
        "p50_ms": float(np.percentile(lat, 50)), "p99_ms": float(np.percentile(lat, 99)),
        "p999_ms": float(np.percentile(lat, 99.9)), "max_ms": float(lat.max()),
        "flood_rate": stats.get("flood_rate", 0.0), "late_car_frames": stats.get("late", 0), "note": note,
        "load": load0, "proc_p50_ms": float(np.percentile(pr, 50)), "proc_p99_ms": float(np.percentile(pr, 99)),
    }
    print(
        f"{name:<34s} cycles {res['cycles']:6d} (key frames {keys_sent}, key cycles {key_cycles}, timer {timer_cycles}, "
        f"missed {missed}; after the first key frame)  latency p50 {res['p50_ms']:.3f} ms  p99 {res['p99_ms']:.3f} ms  "
        f"p99.9 {res['p999_ms']:.3f} ms  "
        f"max {res['max_ms']:.2f} ms (of it processing p50 {res['proc_p50_ms']:.3f} p99 {res['proc_p99_ms']:.3f} ms)"
        + (f"  flood {res['flood_rate']:.0f} frames/s" if flood else "")
        + f"  [load {load0:.1f}, switch interval {sys.getswitchinterval() * 1e3 if daemon_switch is None else daemon_switch * 1e3:.1f} ms]",
        flush=True,
    )
    return res


def capacity(cfg, mapping, frames, flood_rate: float) -> None:
    """The loop in virtual time: frames handled per second of CPU."""
    from tests.service_harness import BusScript, FakeClock, ScriptedBus

    t0, t1 = frames[0].timestamp, frames[-1].timestamp
    n_flood = int((t1 - t0) * flood_rate)
    flood = [can.Message(timestamp=t0 + i / flood_rate, arbitration_id=FLOOD_ID, data=bytes(8), is_extended_id=False)
             for i in range(n_flood)]
    for label, extra in (("default traffic", []), (f"default traffic + {flood_rate:.0f}/s unrelated", flood)):
        allf = sorted(frames + extra, key=lambda m: m.timestamp)
        core, _ = make_core(cfg, mapping)
        clock = FakeClock(allf[0].timestamp)
        script = BusScript(allf)
        link = BusLink(BusSettings("scripted", "x", {}, "bench"), factory=lambda **kw: ScriptedBus(script, clock),
                       clock=clock, sleep=clock.sleep)

        def on_cycle(out, lat, _end=allf[-1].timestamp):
            if clock.now >= _end:
                daemon.stop()

        daemon = Daemon(core, link, period_s=0.01, health_interval_s=1e9, notifier=SdNotifier({}), clock=clock,
                        on_cycle=on_cycle)
        w = time.perf_counter()
        daemon.run()
        wall = time.perf_counter() - w
        span = allf[-1].timestamp - allf[0].timestamp
        print(f"capacity, {label:<40s} {len(allf) / wall:9.0f} frames/s of CPU; {span:.0f} s of bus in {wall:.2f} s "
              f"= {100 * wall / span:.0f} % of one core", flush=True)


def scheduling_noise(n: int = 2000) -> tuple[float, float, float]:
    """p50, p99, max [ms] of a fixed 0.2 ms piece of pure-Python work: what
    the OS (other processes, a VM's steal time) adds to any wake-up here."""
    d = np.empty(n)
    for k in range(n):
        t = time.perf_counter()
        s = 0
        for i in range(3500):
            s += i
        d[k] = time.perf_counter() - t
    d *= 1e3
    return float(np.percentile(d, 50)), float(np.percentile(d, 99)), float(d.max())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=10000)
    ap.add_argument("--flood", type=float, default=20000.0)
    ap.add_argument("--quick", action="store_true", help="1,000 cycles per scenario")
    ap.add_argument("--notifier", action="store_true", help="also the thread variants with a 0.2 ms switch interval "
                    "and with a can.Notifier")
    ap.add_argument("--no-capacity", action="store_true", help="skip the virtual-time capacity measurement")
    ap.add_argument("--switch-ms", type=float, default=None, help="the daemon's GIL switch interval [ms] (default: "
                    f"the daemon's own, {SWITCH_INTERVAL_S * 1e3:.1f} ms; 5 = Python's default)")
    ap.add_argument("--only", default="", help="comma-separated scenario numbers to run (1-4), e.g. 1,3")
    args = ap.parse_args()
    n = 1000 if args.quick else args.cycles
    cfg, mapping = load_config_and_mapping(default_config_path())
    frames = car_frames(n * cfg.bus.command_period_s + 0.05)
    print(f"{len(frames)} car frames ({n} cycles); load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores "
          f"(shared); GIL switch interval {sys.getswitchinterval() * 1e3:.1f} ms")
    noise = scheduling_noise()
    print(f"scheduling noise of this machine: 0.2 ms of pure-Python work takes p50 {noise[0]:.3f} ms, "
          f"p99 {noise[1]:.3f} ms, max {noise[2]:.2f} ms (a p99 well above 0.2 ms means other load preempts this process)")
    ds = SWITCH_INTERVAL_S if args.switch_ms is None else args.switch_ms * 1e-3
    plan = [
        ("threads: recv, alone", dict(flood=0, daemon_switch=ds)),
        ("threads: recv, flood", dict(flood=args.flood, daemon_switch=ds)),
        # the daemon's process holds only the bridge threads then
        ("processes: recv, alone", dict(flood=0, processes=True, daemon_switch=ds)),
        ("processes: recv, flood", dict(flood=args.flood, processes=True, daemon_switch=ds)),
    ]
    if args.notifier:  # the process-wide switch interval as given, not the daemon's
        plan += [
            ("threads: recv, flood, switch 0.2 ms", dict(flood=args.flood, switch=0.0002, daemon_switch=None)),
            ("threads: notifier, alone", dict(flood=0, link_cls=NotifierLink, daemon_switch=None)),
            ("threads: notifier, flood, switch 0.2 ms", dict(flood=args.flood, link_cls=NotifierLink, switch=0.0002,
                                                             daemon_switch=None)),
        ]
    only = {int(x) for x in args.only.split(",") if x.strip()}
    results = [scenario(label, cfg, mapping, frames, **kw) for i, (label, kw) in enumerate(plan, 1)
               if not only or i in only]
    if not args.no_capacity:
        capacity(cfg, mapping, frames[: min(len(frames), 56000)], args.flood)
    if not results:
        return 0
    base = results[0]
    print(f"baseline {base['name']} p99 {base['p99_ms']:.3f} ms; ratios of p99 to it: "
          + ", ".join(f"{r['name']}: {r['p99_ms'] / base['p99_ms']:.2f}" for r in results[1:]))
    ok = [r for r in results if r["p99_ms"] < 1.0 and r["missed_deadlines"] == 0 and r["key_cycles"] == r["key_frames_sent"]]
    print("goal (p99 < 1 ms, no missed cycle, one cycle per key frame) met by: " + (", ".join(r["name"] for r in ok) or "none"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
