"""The thesis test matrix as recorded logs for replay (``replay/``; thesis
section 6.3, table 6.1): made with the simulated car (monitor.sim), not with
the monitor's own model, on the default DBC.

Manoeuvres: straight ahead 30 km/h, constant radius 30 km/h and 55 km/h,
step steer 65 km/h; each on a high-friction (mu 1.0) and a low-friction
(mu 0.3) road, with an excitation and as a control without one: 16 logs.

* High friction: excitation T 800 Nm, b_f 0.3 (front +240 Nm, rear -560 Nm);
  the friction estimator reports the true mu.
* Low friction: the friction estimator still reports the dry-road value 1.0
  (the excitation is what would reveal the low friction, so the monitor must
  judge from the measured motion). Excitation T 1000 Nm, b_f 0.3 in the
  corner and the step steer; on the straight a milder T 600 Nm, b_f 0.5
  (heavier rear braking locks the rear wheels there).
* Excitation: requested at 4 s (step steer 3.5 s, after the step at 2 s),
  ramp 0.5 s, hold 1.5 s, ramp 0.5 s (inside the 3 s maximum duration).
* Constant radius 30 km/h on the dry road uses R = 40 m (the default radius
  for 0.4 mu g would need more steering than the region table covers);
  every other run uses the simulator's default geometry, so
  ``stabmon simulate`` with the ``simulate_args`` of the expected-outcome
  file reproduces it.

Beside each ``<name>.log.gz`` (candump -L, gzip) is ``<name>.expected.json``:
the plant's true outcome, ``stable`` or unstable with ``loss_of_control_t``,
all times in seconds since the log's first frame.

Run: ``python -m monitor.sim.replay_set [--out replay] [--only NAME...]``.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
from dataclasses import asdict, dataclass

__all__ = ["MatrixCase", "MATRIX", "generate_case", "generate"]

#: the candump logs' time of simulation time 0 (an arbitrary real-looking epoch)
TIME_ORIGIN = 1_700_000_000.0


@dataclass(frozen=True)
class MatrixCase:
    """One run of the matrix (units in the names)."""

    name: str
    manoeuvre: str  #: straight | constant-radius | step-steer (the CLI names)
    speed_kmh: float
    mu: float
    friction_estimate: float | None  #: what the friction estimator reports; None: the true mu
    torque_nm: float  #: 0: no excitation (control run)
    bias: float = 0.5
    radius_m: float | None = None
    start_s: float | None = None  #: None: 4 s, step steer 3.5 s
    ramp_s: float = 0.5
    hold_s: float = 1.5
    seed: int = 0

    @property
    def excited(self) -> bool:
        return self.torque_nm > 0

    def simulate_args(self) -> list[str]:
        """``stabmon simulate`` arguments that reproduce this run."""
        a = [self.manoeuvre, "--speed", f"{self.speed_kmh:g}", "--mu", f"{self.mu:g}", "--seed", str(self.seed)]
        if self.radius_m is not None:
            a += ["--radius", f"{self.radius_m:g}"]
        if self.friction_estimate is not None:
            a += ["--friction-estimate", f"{self.friction_estimate:g}"]
        if self.excited:
            a += ["--torque", f"{self.torque_nm:g}", "--bias", f"{self.bias:g}", "--ramp", f"{self.ramp_s:g}",
                  "--hold", f"{self.hold_s:g}"]
            if self.start_s is not None:
                a += ["--start", f"{self.start_s:g}"]
        return a


def _matrix() -> tuple[MatrixCase, ...]:
    runs = (
        ("straight", 30.0, "straight_30kmh"),
        ("constant-radius", 30.0, "constant_radius_30kmh"),
        ("constant-radius", 55.0, "constant_radius_55kmh"),
        ("step-steer", 65.0, "step_steer_65kmh"),
    )
    out = []
    seed = 0
    for kind, speed, stem in runs:
        for mu in (1.0, 0.3):
            low = mu < 0.5
            if low:
                torque, bias = (600.0, 0.5) if kind == "straight" else (1000.0, 0.3)
            else:
                torque, bias = 800.0, 0.3
            radius = 40.0 if (kind == "constant-radius" and speed == 30.0 and not low) else None
            for excited in (True, False):
                seed += 1
                out.append(
                    MatrixCase(
                        name=f"{stem}_mu{mu:.1f}_{'excitation' if excited else 'control'}",
                        manoeuvre=kind,
                        speed_kmh=speed,
                        mu=mu,
                        friction_estimate=1.0 if low else None,
                        torque_nm=torque if excited else 0.0,
                        bias=bias if excited else 0.5,
                        radius_m=radius,
                        seed=seed,
                    )
                )
    return tuple(out)


MATRIX: tuple[MatrixCase, ...] = _matrix()


def shift_time(value, offset: float):
    """A simulation time [s] as seconds since the log's first frame (simulation time ``offset``)."""
    return None if value is None else round(float(value) - offset, 6)


def generate_case(case: MatrixCase, out_dir: pathlib.Path) -> tuple[pathlib.Path, dict]:
    """Simulate one case open loop; write ``<name>.log.gz`` and
    ``<name>.expected.json``; return the log path and the expectation."""
    from monitor.sim.can_output import write_candump_gz
    from monitor.sim.car import CarSetup, SimulatedCar
    from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre

    exc = None
    if case.excited:
        start = case.start_s if case.start_s is not None else (3.5 if case.manoeuvre == "step-steer" else 4.0)
        exc = ExcitationSchedule(torque_nm=case.torque_nm, bias=case.bias, start_s=start, ramp_s=case.ramp_s,
                                 hold_s=case.hold_s)
    man = build_manoeuvre(case.manoeuvre, speed_kmh=case.speed_kmh, mu=case.mu, radius_m=case.radius_m, excitation=exc)
    car = SimulatedCar(man, CarSetup(time_origin=TIME_ORIGIN, friction_estimate=case.friction_estimate), seed=case.seed)
    frames = car.run()
    outcome = car.outcome()
    offset = frames[0].timestamp - TIME_ORIGIN  # simulation time of the log's first frame
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / f"{case.name}.log.gz"
    write_candump_gz(frames, log)
    e = outcome.get("excitation")
    expected = {
        "name": case.name,
        "log": log.name,
        "time_base": "seconds since the log's first frame",
        "stable": bool(outcome["stable"]),
        "loss_of_control_t": shift_time(outcome.get("loss_of_control_t"), offset),
        "loss_of_control_criterion": outcome.get("loss_of_control_criterion"),
        "manoeuvre": case.manoeuvre,
        "speed_kmh": case.speed_kmh,
        "mu": case.mu,
        "friction_estimate": case.friction_estimate if case.friction_estimate is not None else case.mu,
        "radius_m": outcome.get("radius_m"),
        "steer_deg": outcome.get("steer_deg"),
        "direction": outcome.get("direction"),
        "duration_s": outcome.get("duration_s"),
        "excitation": None if e is None else {
            "torque_nm": e["torque_nm"], "bias": e["bias"], "ramp_s": e["ramp_s"], "hold_s": e["hold_s"],
            "t_request": shift_time(e.get("t_request"), offset), "t_apply": shift_time(e.get("t_apply"), offset),
            "t_end": shift_time(e.get("t_end"), offset),
        },
        "frames": len(frames),
        "first_frame_sim_t": round(offset, 6),
        "seed": case.seed,
        "simulate_args": case.simulate_args(),
        "plant": {k: v for k, v in outcome.items() if k.startswith(("max_", "peak_"))},
        "generator": "python -m monitor.sim.replay_set",
        "case": asdict(case),
    }
    expected = json.loads(json.dumps(expected, allow_nan=False, default=_jsonable))
    (out_dir / f"{case.name}.expected.json").write_text(json.dumps(expected, indent=2) + "\n", encoding="utf-8")
    return log, expected


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)


def generate(out_dir: pathlib.Path, cases=MATRIX) -> list[tuple[pathlib.Path, dict]]:
    return [generate_case(c, out_dir) for c in cases]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m monitor.sim.replay_set", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parents[2] / "replay"), help="folder (default replay/)")
    ap.add_argument("--only", nargs="*", metavar="NAME", help="generate only these cases")
    args = ap.parse_args(argv)
    cases = [c for c in MATRIX if not args.only or c.name in args.only]
    unknown = set(args.only or ()) - {c.name for c in MATRIX}
    if unknown:
        print(f"unknown case(s): {', '.join(sorted(unknown))}; known: {', '.join(c.name for c in MATRIX)}", file=sys.stderr)
        return 2
    total = 0
    for case in cases:
        log, exp = generate_case(case, pathlib.Path(args.out))
        size = log.stat().st_size
        total += size
        loc = exp["loss_of_control_t"]
        print(f"{log.name:<52s} {size / 1e3:6.0f} kB  {'stable' if exp['stable'] else f'UNSTABLE, loss of control at {loc:.2f} s'}")
    print(f"{len(cases)} logs, {total / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
