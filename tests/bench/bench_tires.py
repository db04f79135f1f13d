"""Benchmark: 10^6 combined-slip force evaluations per tire model.

Not collected by pytest. Prints, per model, the time of 10^6 evaluations
(random s in [-1, 1], alpha in [-0.5, 0.5] rad, Fz, mu) through
1. the numpy path ``model.forces`` (numba gufunc over the arrays),
2. the scalar numba kernel called in a compiled loop (what a compiled vehicle
   integrator does),
and the baseline measured in the same run: the same kernel as plain Python
(``kernel.py_func``) on 2 * 10^4 samples, extrapolated to 10^6. Also the
vectorized inverse slip_for_fx on 10^4 samples. Goal: well under 1 s per 10^6.

    .venv/bin/python tests/bench/bench_tires.py
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from monitor.tires.config import TireConfig
from monitor.tires.factory import MODEL_NAMES, axle_tire_models
from monitor.vehicle.params import VehicleParams

N = 1_000_000
N_PY = 20_000
N_INV = 10_000


def make_loop(kernel):
    @njit
    def loop(s, a, fz, mu, p, fx, fy):
        for i in range(s.size):
            fx[i], fy[i] = kernel(s[i], a[i], fz[i], mu[i], p)

    return loop


def best_of(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    vehicle = VehicleParams()
    fz0 = vehicle.static_axle_loads_n()[0]
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, N)
    a = rng.uniform(-0.5, 0.5, N)
    fz = rng.uniform(0.5, 1.5, N) * fz0
    mu = rng.uniform(0.2, 1.0, N)
    fx = np.empty(N)
    fy = np.empty(N)
    print(f"{'model':16s} {'numpy path':>11s} {'njit loop':>10s} {'pure Python':>12s} {'speed-up':>9s} {'inverse 1e4':>12s}")
    for name in MODEL_NAMES:
        model = axle_tire_models(TireConfig(), vehicle, model=name)[0]
        p = model.kernel_params()
        model.forces(s[:10], a[:10], fz[:10], mu[:10])
        t_np = best_of(lambda: model.forces(s, a, fz, mu))
        loop = make_loop(model.kernel)
        loop(s[:10], a[:10], fz[:10], mu[:10], p, fx, fy)
        t_jit = best_of(lambda: loop(s, a, fz, mu, p, fx, fy))
        py = model.kernel.py_func

        def python_loop():
            for i in range(N_PY):
                py(s[i], a[i], fz[i], mu[i], p)

        t_py = best_of(python_loop, repeat=1) * N / N_PY
        target = model.forces(s[:N_INV], a[:N_INV], fz[:N_INV], mu[:N_INV])[0] * 0.9
        t_inv = best_of(lambda: model.slip_for_fx(target, fz[:N_INV], mu[:N_INV], a[:N_INV]), repeat=1)
        print(f"{name:16s} {t_np * 1e3:9.1f} ms {t_jit * 1e3:7.1f} ms {t_py:10.2f} s {t_py / t_np:8.0f}x {t_inv * 1e3:9.0f} ms")
    print(f"(10^6 evaluations each; pure Python extrapolated from {N_PY}; speed-up = pure Python / numpy path)")


if __name__ == "__main__":
    main()
