"""The built-in demo: the simulated car on the daemon's virtual bus, so that
``stabmon run`` (``make run``) on a machine without vcan0 and without a
configured bus shows the monitor working, state changes in the log.

A separate process drives :class:`monitor.sim.closed_loop.BusCarRunner` in
real time (``gated=True``: the car applies its excitation only while the
monitor says ACTIVATE and ramps it off on ABORT), one manoeuvre after the
other from :data:`DEMO_PROGRAMME`, without a silence between them (a silent
bus is a real signal timeout, which the demo should not show between runs).
"""

from __future__ import annotations

import gc
import logging
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import can

log = logging.getLogger("stabmon.demo")

__all__ = ["DemoCar", "DemoRun", "DEMO_PROGRAMME"]


@dataclass(frozen=True)
class DemoRun:
    """One manoeuvre of the demo (monitor.sim.manoeuvres.build_manoeuvre)."""

    kind: str
    speed_kmh: float
    mu: float
    torque_nm: float
    bias: float
    start_s: float
    duration_s: float
    note: str


#: what the demo car drives, in a loop. One run follows the next without a
#: pause, so the wheel speeds jump to the next run's speed: a drop of more
#: than 15 % (the rear-lock slip of the default config) reads as locked rear
#: wheels, and the monitor would rightly hold the next excitation off. The
#: speeds therefore differ by less than that from one run to the next
#: (55 -> 55 -> 60 -> 55 km/h).
DEMO_PROGRAMME: tuple[DemoRun, ...] = (
    DemoRun("straight", 55.0, 1.0, 600.0, 0.5, 3.0, 8.0, "straight ahead, moderate excitation on a dry road"),
    DemoRun("constant-radius", 55.0, 0.3, 1200.0, 0.3, 4.0, 10.0, "cornering on a slippery road, strong rear braking"),
    DemoRun("step-steer", 60.0, 1.0, 1000.0, 0.3, 3.5, 9.0, "step steer with a strong excitation"),
)


class DemoCar:
    """The simulated car in a process of its own (spawned), bridged onto
    ``channel`` of python-can's virtual interface in this process by
    :class:`monitor.sim.bus_bridge.ParticipantProcess`; :meth:`stop`
    ends it after the current control period.

    The car's plant (numba) and frame encoding are CPU work of several
    milliseconds per burst: as a thread of the daemon's process they would
    hold the daemon's GIL, delaying its cycles and the car's own frames
    (past the 30 ms signal supervision). In its own process only the
    bridge's two mostly-blocked threads share the daemon's GIL."""

    def __init__(self, channel: str, programme: tuple[DemoRun, ...] = DEMO_PROGRAMME, pause_s: float = 0.0,
                 seed: int = 0):
        from monitor.sim.bus_bridge import ParticipantProcess

        self.channel = channel
        self.programme = programme
        self.pause_s = pause_s
        self.seed = seed
        # frames stamped when the car sends them: a stall of the daemon's
        # process (whose bridge thread puts them on the bus) is then the
        # daemon's late cycle, as on a real bus, not a false signal timeout
        self._participant = ParticipantProcess(drive_programme, (programme, pause_s, seed), channel=channel,
                                               name="stabmon-demo-car", logger="stabmon.demo", sender_stamps=True)

    @property
    def error(self) -> str | None:
        """The car's error message, if it stopped on one."""
        return self._participant.bridge.last_error if self._participant.bridge else None

    @property
    def frames_sent(self) -> int:
        """Car frames put on the virtual bus so far."""
        return self._participant.bridge.frames_in if self._participant.bridge else 0

    def start(self) -> None:
        self._participant.start()

    def stop(self, timeout: float = 3.0) -> None:
        self._participant.stop(timeout)


def drive_programme(bus, stop, programme: tuple[DemoRun, ...], pause_s: float, seed: int) -> None:
    """The car process: drive ``programme`` in a loop on ``bus`` (a
    :class:`~monitor.sim.bus_bridge.PipeBus`) in real time until
    ``stop`` is set; log lines go to the daemon through the bridge."""
    from monitor.sim.car import CarSetup, SimulatedCar
    from monitor.sim.closed_loop import BusCarRunner
    from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre

    def build(i: int):
        run = programme[i % len(programme)]
        exc = ExcitationSchedule(torque_nm=run.torque_nm, bias=run.bias, start_s=run.start_s) if run.torque_nm > 0 else None
        man = build_manoeuvre(run.kind, speed_kmh=run.speed_kmh, mu=run.mu, excitation=exc, duration_s=run.duration_s)
        return run, SimulatedCar(man, CarSetup(), gated=True, seed=seed + i)

    # building a car takes longer than the 30 ms signal supervision allows
    # the bus to be silent: the next run's car is built in a helper thread while the
    # current one drives, so the bus never falls silent between runs; the
    # short switch interval lets the pacing thread take the GIL back within
    # 0.5 ms of its sleep's end
    sys.setswitchinterval(0.0005)
    # the cyclic GC's full passes over the car's long-lived objects (plant,
    # tire models, database, recorders) would stall the pacing: freeze them,
    # as the daemon does, after every build
    gc.collect()
    builder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="demo-car-builder")
    try:
        i = 0
        upcoming = builder.submit(build, 0)
        encoder = None
        while not stop.is_set():
            run, car = upcoming.result()
            gc.freeze()
            # the car's ECUs keep running between manoeuvres: their alive
            # counters continue (a restart at 0 is an E2E sequence error, and
            # the rejected frames a signal timeout, at every change of run)
            if encoder is not None:
                car.frames.encoder = encoder
            encoder = car.frames.encoder
            upcoming = builder.submit(build, i + 1)
            bus.send_log(
                logging.INFO,
                "demo car: %s at %.0f km/h, mu %.1f, excitation T %.0f Nm b_f %.2f at %.1f s (%s)" % (
                    run.kind, run.speed_kmh, run.mu, run.torque_nm, run.bias, run.start_s, run.note),
                {"event": "demo_run", "manoeuvre": run.kind, "speed_kmh": run.speed_kmh,
                 "mu": run.mu, "torque_nm": run.torque_nm, "bias": run.bias},
            )
            # a period's frames in one burst, the waits spent receiving the
            # monitor's commands: a few wake-ups per period, not one per
            # frame, each a chance to be scheduled late on a
            # busy host and, through the bridge, a wake-up of the daemon's
            # process too
            runner = BusCarRunner(car, bus, pace="realtime", batch_s=car.dt, listen=True)
            while not stop.is_set() and not car.finished:
                runner.send_period()
                runner.collect(0.0)
            if stop.is_set():
                break
            out = car.outcome()
            exc_out = out.get("excitation") or {}
            bus.send_log(
                logging.INFO,
                "demo car: run finished, %s; excitation %s; %d periods, %d late (most %.1f ms behind)" % (
                    "stable" if out["stable"] else f"LOST CONTROL at {out['loss_of_control_t']:.2f} s",
                    "never applied (monitor did not ACTIVATE)" if exc_out and exc_out.get("t_apply") is None
                    else (f"aborted by the monitor at {exc_out['t_abort']:.2f} s" if exc_out.get("t_abort") is not None
                          else "completed" if exc_out else "none"),
                    runner.stats.periods, runner.stats.late_periods, runner.stats.max_late_s * 1e3),
                {"event": "demo_outcome", "stable": out["stable"], "loss_of_control_t": out["loss_of_control_t"],
                 "t_abort": exc_out.get("t_abort"), "t_apply": exc_out.get("t_apply"),
                 "late_periods": runner.stats.late_periods, "max_late_ms": round(runner.stats.max_late_s * 1e3, 3)},
            )
            i += 1
            if pause_s > 0:
                stop.wait(pause_s)
    except can.CanError:
        pass  # the bridge closed: the daemon is gone
    except Exception as exc:  # noqa: BLE001 - the demo car must not take the daemon down
        import traceback

        bus.send_log(logging.ERROR, f"demo car stopped: {exc}\n{traceback.format_exc()}",
                     {"event": "demo_error", "error": str(exc)})
    finally:
        builder.shutdown(wait=False, cancel_futures=True)
