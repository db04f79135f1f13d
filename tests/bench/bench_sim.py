"""Simulator benchmark: wall time of simulated driving.

1. The two-track plant alone at its 1 kHz internal step, in blocks of one
   control period (10 ms, as the car runs it), against a baseline measured in
   the same run: the same kernel called from Python once per 1 ms step.
2. The whole car (plant + driver + powertrain + excitation + sensors + CAN
   encoding with counters and CRCs): 10 minutes of constant-radius driving
   at 55 km/h, in multiples of real time and frames per second.

Run: .venv/bin/python tests/bench/bench_sim.py [--minutes M]
"""

from __future__ import annotations

import argparse
import time

from monitor.sim.car import CarSetup, SimulatedCar
from monitor.sim.manoeuvres import ExcitationSchedule, constant_radius
from monitor.sim.plant_params import PlantParams
from monitor.sim.plant_tires import plant_tire_models
from monitor.sim.plant_twotrack import PlantInputs, TwoTrackPlant


def plant_seconds_per_sim_second(block_s: float, sim_s: float) -> float:
    p = PlantParams()
    plant = TwoTrackPlant(p, plant_tire_models(p))
    plant.reset(15.0)
    inputs = PlantInputs(0.3, 60.0, p.driveline.total_ratio(5), (0.0, 0.0, 50.0, 50.0), (0.5,) * 4)
    plant.advance(inputs, block_s)  # compile / load the cache
    n = int(round(sim_s / block_s))
    t0 = time.perf_counter()
    for _ in range(n):
        plant.advance(inputs, block_s)
    return (time.perf_counter() - t0) / sim_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="simulated driving for the whole-car figure (default 10)")
    args = ap.parse_args()

    base = plant_seconds_per_sim_second(1e-3, 5.0)
    block = plant_seconds_per_sim_second(1e-2, 30.0)
    print(f"plant, 1 ms steps, one Python call per step (baseline): {base * 600:6.2f} s wall per 10 min simulated")
    print(f"plant, 1 ms steps, one call per 10 ms control period:   {block * 600:6.2f} s wall per 10 min simulated "
          f"({base / block:.1f}x the baseline, {1 / block:.0f}x real time)")

    sim_s = args.minutes * 60.0
    exc = ExcitationSchedule(torque_nm=600.0, bias=0.5, start_s=30.0, ramp_s=0.5, hold_s=2.0)
    car = SimulatedCar(constant_radius(55.0, 0.8, excitation=exc, duration_s=sim_s), CarSetup())
    car.run(0.1)  # warm up
    t0 = time.perf_counter()
    n = 0
    while not car.finished:
        n += len(car.step())
    wall = time.perf_counter() - t0
    print(f"whole car, {args.minutes:g} min simulated (1 kHz plant, 100 Hz driver, CAN encoding): {wall:6.2f} s wall, "
          f"{sim_s / wall:.0f}x real time, {n} frames ({n / wall:.0f} frames/s encoded)")


if __name__ == "__main__":
    main()
