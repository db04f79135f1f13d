"""`stabmon simulate MANOEUVRE`: the vehicle simulator.

Open loop it writes a CAN log of the manoeuvre (candump format for .log;
any other format python-can's Logger writes by suffix: .asc, .blf, .csv,
...), the ground truth (CSV) and the expected outcome (JSON: stable, or the
time of loss of control from the plant's true state). With ``--closed-loop``
it drives on a python-can bus against the daemon: it requests the excitation,
applies it only while the monitor says ACTIVATE and ramps it off on ABORT.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from monitor.errors import ConfigError, StabmonError
from monitor.timescale import TimeScale


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "simulate",
        help="simulate a test manoeuvre (CAN log or closed loop)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Simulate one test manoeuvre of the thesis matrix on a two-track vehicle plant (four wheels, "
            "Magic Formula combined slip per wheel, load transfer, actuator lags, a driver) that is not the "
            "monitor's own model, and write the car's CAN traffic on the default database.\n\n"
            "Manoeuvres: straight (30 km/h), constant-radius (30 km/h; radius for 0.4 mu g unless --radius), "
            "step-steer (65 km/h; step at --step-time, angle for 0.4 mu g unless --steer-deg).\n"
            "Excitation (with --torque > 0): front axle +b_f*T propulsive, rear axle -(1-b_f)*T braking; "
            "requested 0.1 s before --start, applied at --start (closed loop: on ACTIVATE), ramp to T in --ramp, "
            "hold --hold, ramp off."
        ),
        epilog=(
            "examples:\n"
            "  stabmon simulate constant-radius --speed 55 --mu 0.3 --torque 1200 --bias 0.3 --log cr55.log\n"
            "  stabmon simulate straight --log straight.log --truth straight.csv\n"
            "  stabmon simulate step-steer --closed-loop --interface socketcan --channel vcan0 --torque 800"
        ),
    )
    parser.add_argument("manoeuvre", metavar="MANOEUVRE", choices=("straight", "constant-radius", "step-steer"),
                        help="straight | constant-radius | step-steer")
    road = parser.add_argument_group("road and driving")
    road.add_argument("--mu", type=float, default=1.0, help="road friction coefficient (default 1.0)")
    road.add_argument("--speed", type=float, metavar="KMH", help="target speed in km/h (default 30, step steer 65)")
    road.add_argument("--radius", type=float, metavar="M", help="constant-radius: circle radius in m")
    road.add_argument("--direction", choices=("left", "right"), default="left", help="turn direction (default left)")
    road.add_argument("--steer-deg", type=float, metavar="DEG", help="step steer: steering-wheel angle in deg")
    road.add_argument("--steer-rate", type=float, default=400.0, metavar="DEGPS", help="step steer: steering rate (default 400 deg/s)")
    road.add_argument("--step-time", type=float, default=2.0, metavar="S", help="step steer: time of the step (default 2 s)")
    road.add_argument("--duration", type=float, metavar="S", help="run length in s (default 10, constant radius 12)")
    exc = parser.add_argument_group("excitation")
    exc.add_argument("--torque", type=float, default=0.0, metavar="NM", help="excitation torque T in Nm (default 0: none)")
    exc.add_argument("--bias", type=float, default=0.5, metavar="B", help="front bias b_f (default 0.5, force neutral)")
    exc.add_argument(
        "--start", type=float, metavar="S", help="planned start in s (default 4, step steer step time + 1.5); requested 0.1 s earlier"
    )
    exc.add_argument("--ramp", type=float, default=0.5, metavar="S", help="ramp time in s (default 0.5)")
    exc.add_argument("--hold", type=float, default=2.0, metavar="S", help="hold time in s (default 2)")
    exc.add_argument("--abort-ramp", type=float, default=0.1, metavar="S", help="ramp-off time after ABORT (default 0.1)")
    car = parser.add_argument_group("car and sensors")
    car.add_argument("--plant", metavar="FILE", help="YAML of plant parameters (monitor.sim.plant_params.PlantParams)")
    car.add_argument("--database", metavar="FILE", help="CAN database with the default DBC's messages (default dbc/stabmon.dbc)")
    car.add_argument("--seed", type=int, default=0, help="seed of sensor noise and bus jitter (default 0)")
    car.add_argument("--no-noise", action="store_true", help="ideal sensors (quantization only)")
    car.add_argument("--ins", action="store_true", help="also send the optional INS reference (side slip, ground speed)")
    car.add_argument("--friction-estimate", metavar="MU|none", default=None,
                     help="friction the estimator reports (default: the true mu; 'none': no FrictionEstimate frames)")
    out = parser.add_argument_group("output")
    out.add_argument("--log", metavar="FILE", help="CAN log to write (.log = candump -L; .asc, .blf, ... by suffix)")
    out.add_argument("--truth", metavar="FILE", help="ground-truth CSV (true state every control period)")
    out.add_argument("--outcome", metavar="FILE", help="expected-outcome JSON (default with --log: LOG stem + .outcome.json)")
    out.add_argument("--channel-name", default="can0", help="channel name written in the log (default can0)")
    cl = parser.add_argument_group("closed loop")
    cl.add_argument("--closed-loop", action="store_true", help="run on a CAN bus against the monitor daemon")
    cl.add_argument("--interface", help="python-can interface (default: python-can config / CAN_INTERFACE)")
    cl.add_argument("--channel", help="python-can channel, e.g. vcan0 (default: python-can config / CAN_CHANNEL)")
    cl.add_argument("--pace", choices=("realtime", "lockstep"), default="realtime",
                    help="realtime: frames at wall-clock time; lockstep: wait for each command (default realtime)")
    cl.add_argument("--reply-timeout", type=float, default=0.05, metavar="S", help="lockstep: wait per period (default 0.05 s)")
    parser.set_defaults(func=run)
    return parser


def _excitation(args):
    from monitor.sim.manoeuvres import ExcitationSchedule

    if args.torque <= 0:
        return None
    start = args.start
    if start is None:
        start = args.step_time + 1.5 if args.manoeuvre == "step-steer" else 4.0
    return ExcitationSchedule(torque_nm=args.torque, bias=args.bias, start_s=start, ramp_s=args.ramp,
                              hold_s=args.hold, abort_ramp_s=args.abort_ramp)


def _plant_params(path: str | None):
    from monitor.config.loader import parse_yaml
    from monitor.config.schema import build
    from monitor.sim.plant_params import PlantParams

    if path is None:
        return PlantParams()
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read plant parameters ({exc.strerror})") from None
    data, _ = parse_yaml(text, path)
    params = build(PlantParams, data, file=path)
    tir = params.tires.tir_file
    if tir is not None and not Path(tir).is_absolute():  # relative to the plant file, as in every config
        params = replace(params, tires=replace(params.tires, tir_file=str(Path(path).resolve().parent / tir)))
    return params


def _setup(args):
    from monitor.sim.car import CarSetup
    from monitor.sim.sensors import SensorNoise

    kwargs = {"plant": _plant_params(args.plant), "channel": args.channel_name}
    if args.database:
        kwargs["database"] = args.database
    if args.no_noise:
        kwargs["noise"] = SensorNoise.none()
    kwargs["send_ins"] = args.ins
    fe = args.friction_estimate
    if fe is not None:
        if fe.lower() == "none":
            kwargs["send_friction_estimate"] = False
        else:
            try:
                kwargs["friction_estimate"] = float(fe)
            except ValueError:
                raise ConfigError(f"--friction-estimate: expected a number or 'none', got {fe!r}") from None
    if args.closed_loop:
        kwargs["time_origin"] = TimeScale.from_env().time()  # logical time under $STABMON_TIME_SCALE
    return CarSetup(**kwargs)


def _write_log(frames, path: str, channel: str) -> int:
    from monitor.sim.can_output import write_log

    try:
        return write_log(frames, path, channel)
    except ValueError as exc:
        raise StabmonError(f"{path}: cannot write this log format ({exc}); expected .log (candump), .asc, .blf, .csv, ...") from None


def run(args: argparse.Namespace) -> int:
    from monitor.sim.car import SimulatedCar
    from monitor.sim.manoeuvres import build_manoeuvre

    for name, value, lo, hi in (("--mu", args.mu, 0.05, 1.5), ("--bias", args.bias, 0.0, 1.0)):
        if not lo <= value <= hi:
            raise ConfigError(f"{name}: expected a value within {lo}..{hi}, got {value}")
    if args.speed is not None and not 1.0 <= args.speed <= 250.0:
        raise ConfigError(f"--speed: expected 1..250 km/h, got {args.speed}")
    if args.radius is not None and not args.radius > 0:
        raise ConfigError(f"--radius: expected a radius > 0 m, got {args.radius}")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration: expected > 0 s, got {args.duration}")
    setup = _setup(args)
    try:
        exc = _excitation(args)
        step_kwargs = {}
        if args.manoeuvre == "step-steer":
            car_v = setup.plant.vehicle  # the default angle (0.4 mu g) is for this car
            step_kwargs = {"start_s": args.step_time, "rate_degps": args.steer_rate,
                           "steering_ratio": car_v.steering_ratio, "wheelbase_m": car_v.wheelbase_m,
                           "understeer_gradient": car_v.understeer_gradient()}
        man = build_manoeuvre(args.manoeuvre, speed_kmh=args.speed, mu=args.mu, radius_m=args.radius,
                              steer_deg=args.steer_deg, direction=1 if args.direction == "left" else -1,
                              duration_s=args.duration, excitation=exc, **step_kwargs)
    except ValueError as e:
        raise ConfigError(f"simulate {args.manoeuvre}: {e}") from None
    t_wall = time.monotonic()
    car = SimulatedCar(man, setup, gated=args.closed_loop, seed=args.seed)

    if args.closed_loop:
        frames, stats_line = _closed_loop(car, args)
    else:
        frames = car.run()
        stats_line = None
    wall = time.monotonic() - t_wall

    outcome = car.outcome()
    if args.log:
        n = _write_log(frames, args.log, args.channel_name)
        outcome["log"] = str(args.log)
        outcome["frames"] = n
    if args.truth:
        car.truth.write_csv(args.truth)
    outcome_path = args.outcome
    if outcome_path is None and args.log:
        p = Path(args.log)
        outcome_path = str(p.with_name(p.name.split(".")[0] + ".outcome.json"))
    if outcome_path:
        Path(outcome_path).write_text(json.dumps(outcome, indent=2) + "\n")

    verdict = "stable" if outcome["stable"] else (
        f"LOSS OF CONTROL at t = {outcome['loss_of_control_t']:.3f} s ({outcome['loss_of_control_criterion']})")
    radius = f", R = {outcome['radius_m']:.1f} m" if outcome["radius_m"] else ""
    steer = f", steer {outcome['steer_deg']:.1f} deg" if outcome["steer_deg"] is not None else ""
    exc_txt = "no excitation"
    if man.excitation is not None:
        ex = outcome["excitation"]
        exc_txt = f"excitation T = {ex['torque_nm']:.0f} Nm, b_f = {ex['bias']:.2f}"
        exc_txt += (
            f", applied {ex['t_apply']:.2f}..{ex['t_end'] if ex['t_end'] is not None else man.duration_s:.2f} s"
            if ex["t_apply"] is not None
            else ", never applied"
        )
        if ex["t_abort"] is not None:
            exc_txt += f", ramped off at {ex['t_abort']:.2f} s ({ex['abort_cause']})"
    print(f"{man.name} {outcome['speed_kmh']:.0f} km/h, mu {man.mu}{radius}{steer}, {man.duration_s:.1f} s, {exc_txt}: {verdict}; "
          f"max |beta| {outcome['max_abs_beta_deg']:.1f} deg; "
          f"{len(frames) if not args.closed_loop else car.frames_sent} frames in {wall:.2f} s wall")
    if stats_line:
        print(stats_line)
    if args.log:
        print(f"log: {args.log}" + (f", outcome: {outcome_path}" if outcome_path else ""))
    sys.stdout.flush()
    return 0


def _closed_loop(car, args):
    import can

    from monitor.sim.closed_loop import BusCarRunner

    kwargs = {}
    if args.interface:
        kwargs["interface"] = args.interface
    if args.channel:
        kwargs["channel"] = args.channel
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise StabmonError(
            f"cannot open the CAN bus ({', '.join(f'{k}={v}' for k, v in kwargs.items()) or 'python-can defaults'}): {exc}"
        ) from None
    # $STABMON_TIME_SCALE: the car's period lasts k x its dt of wall time (as the daemon's, monitor.timescale)
    runner = BusCarRunner(car, bus, pace=args.pace, reply_timeout_s=args.reply_timeout, record=bool(args.log),
                          time_scale=TimeScale.from_env())
    try:
        stats = runner.run()
    except KeyboardInterrupt:
        stats = runner.stats
    finally:
        bus.shutdown()
    line = (f"closed loop ({args.pace}): {stats.periods} periods, {stats.frames_sent} frames sent, "
            f"{stats.commands_received} monitor commands, {stats.missed_replies} missed replies, "
            + (f"{stats.late_periods} late periods, first ABORT at {car.first_abort_t:.3f} s"
               if car.first_abort_t is not None else "no ABORT"))
    return stats.log, line
