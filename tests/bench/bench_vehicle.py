"""Throughput of the 5-DoF batch integrator: trajectory-steps per
second of the numba kernel and of the numpy path against scipy's solve_ivp
(Radau, rtol 1e-6, the naive per-trajectory baseline), measured in the same
run, plus what early stopping buys.

Workload: the phase-portrait grid of seed fig. 5.7 (mu 0.5, 55 km/h, straight,
T 400 Nm, b_f 0.5): initial (beta0, r0) on a GRID x GRID grid over +-20 deg x
+-60 deg/s, free-rolling wheels, default Magic Formula tires, 3 s horizon.
A "trajectory-step" is one fixed step of dt (default 2 ms; --dt): the numba
and numpy paths do two right-hand sides (four tire calls) per step. For
solve_ivp the equivalent is simulated time / dt.

Run: .venv/bin/python tests/bench/bench_vehicle.py [--grid 41] [--dt 0.002] [--ivp 4] [--quick]
Single-threaded; the machine may be shared, so figures vary between runs.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from monitor.tires.config import TireConfig  # noqa: E402
from monitor.tires.factory import axle_tire_models  # noqa: E402
from monitor.vehicle.excitation import excitation_axle_torques  # noqa: E402
from monitor.vehicle.fivedof import FiveDofInputs, FiveDofModel  # noqa: E402
from monitor.vehicle.integrate import Status, StopRule, simulate_batch, simulate_reference  # noqa: E402
from monitor.vehicle.params import VehicleParams  # noqa: E402


def workload(model: FiveDofModel, grid: int):
    b, r = np.meshgrid(np.radians(np.linspace(-20, 20, grid)), np.radians(np.linspace(-60, 60, grid)))
    x0 = model.free_rolling_state(55 / 3.6, b.ravel(), r.ravel())
    tf, tr = excitation_axle_torques(400.0, 0.5)
    return x0, FiveDofInputs(0.0, tf, tr, 0.5)


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", type=int, default=41, help="initial states per axis (default 41)")
    ap.add_argument("--dt", type=float, default=0.002, help="fixed step [s] (default 0.002)")
    ap.add_argument("--ivp", type=int, default=4, help="trajectories for the solve_ivp baseline (default 4)")
    ap.add_argument("--quick", action="store_true", help="small grid, short horizon")
    args = ap.parse_args()
    grid = 11 if args.quick else args.grid
    horizon = 1.0 if args.quick else 3.0
    n_steps = round(horizon / args.dt)

    vehicle = VehicleParams()
    model = FiveDofModel(vehicle, *axle_tire_models(TireConfig(), vehicle))
    x0, u = workload(model, grid)
    n = x0.shape[0]
    never = StopRule.never()

    # warm up (compile or load the cached kernel) outside the timings
    simulate_batch(model, x0[:2], u, dt=args.dt, n_steps=2, backend="numba")

    # baseline: solve_ivp one trajectory at a time
    pick = np.linspace(0, n - 1, min(args.ivp, n)).astype(int)
    _, t_ivp = timed(lambda: [simulate_reference(model, x0[i], u, horizon, rtol=1e-6, atol=1e-8) for i in pick])
    ivp_rate = len(pick) * horizon / args.dt / t_ivp

    res_nb, t_nb = timed(lambda: simulate_batch(model, x0, u, dt=args.dt, n_steps=n_steps, stop=never, backend="numba"))
    nb_rate = n * n_steps / t_nb

    n_np = min(n, 441)
    steps_np = min(n_steps, 250)
    _, t_np = timed(lambda: simulate_batch(model, x0[:n_np], u, dt=args.dt, n_steps=steps_np, stop=never, backend="numpy"))
    np_rate = n_np * steps_np / t_np

    res_stop, t_stop = timed(lambda: simulate_batch(model, x0, u, dt=args.dt, n_steps=n_steps, stop=StopRule(),
                                                    backend="numba"))
    steps_done = float(np.sum(np.round(res_stop.t_stop / args.dt)))

    print(f"workload: {n} trajectories ({grid} x {grid} initial states), {horizon:g} s at dt = {args.dt * 1e3:g} ms "
          f"({n_steps} steps), Magic Formula tires")
    print(f"{'path':34s}{'traj-steps/s':>14s}{'sim-s per CPU-s':>17s}{'vs solve_ivp':>14s}")
    for name, rate in (("solve_ivp Radau (rtol 1e-6)", ivp_rate), ("numpy batch (ROS2-W)", np_rate),
                       ("numba batch (ROS2-W)", nb_rate)):
        print(f"{name:34s}{rate:14.3g}{rate * args.dt:17.3g}{rate / ivp_rate:13.1f}x")
    print(f"numba, full horizon: {t_nb:.2f} s for the grid ({t_nb / n * 1e3:.2f} ms per trajectory)")
    counts = {s.name: int(np.sum(res_stop.status == s)) for s in Status if np.any(res_stop.status == s)}
    print(f"numba with the default stop rule: {t_stop:.2f} s ({t_nb / t_stop:.1f}x faster), "
          f"{steps_done / (n * n_steps) * 100:.0f} % of the steps run; outcomes {counts}")
    print(f"numpy path measured on {n_np} trajectories x {steps_np} steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
