"""The built-in demo: the simulated car on the daemon's virtual bus, so that
``stabmon run`` (``make run``) on a machine without vcan0 and without a
configured bus shows the monitor working, state changes in the log.

A background thread drives :class:`monitor.sim.closed_loop.BusCarRunner` in
real time (``gated=True``: the car applies its excitation only while the
monitor says ACTIVATE and ramps it off on ABORT), one manoeuvre after the
other from :data:`DEMO_PROGRAMME`, with a short silence between them.
"""

from __future__ import annotations

import logging
import threading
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


#: what the demo car drives, in a loop
DEMO_PROGRAMME: tuple[DemoRun, ...] = (
    DemoRun("straight", 50.0, 1.0, 600.0, 0.5, 3.0, 8.0, "straight ahead, moderate excitation on a dry road"),
    DemoRun("constant-radius", 55.0, 0.3, 1200.0, 0.3, 4.0, 10.0, "cornering on a slippery road, strong rear braking"),
    DemoRun("step-steer", 65.0, 1.0, 1000.0, 0.3, 3.5, 9.0, "step steer with a strong excitation"),
)


class DemoCar:
    """The simulated car in a thread on ``channel`` of python-can's virtual
    interface; :meth:`stop` ends it after the current control period."""

    def __init__(self, channel: str, programme: tuple[DemoRun, ...] = DEMO_PROGRAMME, pause_s: float = 1.0,
                 seed: int = 0):
        self.channel = channel
        self.programme = programme
        self.pause_s = pause_s
        self.seed = seed
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.runs_done = 0
        self.error: BaseException | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._main, name="stabmon-demo-car", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _main(self) -> None:
        from monitor.sim.car import CarSetup, SimulatedCar
        from monitor.sim.closed_loop import BusCarRunner
        from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre

        bus = can.Bus(interface="virtual", channel=self.channel)
        try:
            i = 0
            while not self._stop.is_set():
                run = self.programme[i % len(self.programme)]
                exc = ExcitationSchedule(torque_nm=run.torque_nm, bias=run.bias, start_s=run.start_s) if run.torque_nm > 0 else None
                man = build_manoeuvre(run.kind, speed_kmh=run.speed_kmh, mu=run.mu, excitation=exc, duration_s=run.duration_s)
                car = SimulatedCar(man, CarSetup(), gated=True, seed=self.seed + i)
                log.info(
                    "demo car: %s at %.0f km/h, mu %.1f, excitation T %.0f Nm b_f %.2f at %.1f s (%s)",
                    run.kind, run.speed_kmh, run.mu, run.torque_nm, run.bias, run.start_s, run.note,
                    extra={"fields": {"event": "demo_run", "manoeuvre": run.kind, "speed_kmh": run.speed_kmh,
                                      "mu": run.mu, "torque_nm": run.torque_nm, "bias": run.bias}},
                )
                runner = BusCarRunner(car, bus, pace="realtime")
                while not self._stop.is_set() and not car.finished:
                    runner.send_period()
                    runner.collect(0.0)
                if self._stop.is_set():
                    break
                out = car.outcome()
                exc_out = out.get("excitation") or {}
                log.info(
                    "demo car: run finished, %s; excitation %s",
                    "stable" if out["stable"] else f"LOST CONTROL at {out['loss_of_control_t']:.2f} s",
                    "never applied (monitor did not ACTIVATE)" if exc_out and exc_out.get("t_apply") is None
                    else (f"aborted by the monitor at {exc_out['t_abort']:.2f} s" if exc_out.get("t_abort") is not None
                          else "completed" if exc_out else "none"),
                    extra={"fields": {"event": "demo_outcome", "stable": out["stable"],
                                      "loss_of_control_t": out["loss_of_control_t"],
                                      "t_abort": exc_out.get("t_abort"), "t_apply": exc_out.get("t_apply")}},
                )
                self.runs_done += 1
                i += 1
                self._stop.wait(self.pause_s)
        except Exception as exc:  # noqa: BLE001 - the demo car must not take the daemon down
            self.error = exc
            log.exception("demo car stopped: %s", exc)
        finally:
            bus.shutdown()
