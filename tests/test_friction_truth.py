"""The friction the tires show against the simulator's truth: the simulated
car (its own two-track plant and tires, not the monitor's model) runs open
loop, its frames go through the monitor's decoder and pipeline (a cycle at
each key frame, as the daemon runs them: the 50 Hz brake and torque frames
then lag the 100 Hz wheel speeds by 0-20 ms), and the pipeline's friction
estimate is compared with the road's mu and the plant's true axle forces,
cycle by cycle, up to the loss of control."""

from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.busio.decoder import SignalDecoder
from monitor.pipeline import Pipeline
from monitor.runtime.core import key_message_ids
from monitor.sim.car import CarSetup, SimulatedCar
from monitor.sim.manoeuvres import ExcitationSchedule, build_manoeuvre
from monitor.sim.plant_params import PlantParams
from monitor.sim.plant_tires import plant_tire_models
from monitor.sim.truth import TRUTH_COLUMNS

SEED = 3
TRUTH_NAMES = [n for n, _ in TRUTH_COLUMNS]

#: (manoeuvre, speed km/h, road mu, friction estimate on the bus, T Nm, b_f, excitation start s)
RUNS = {
    "corner_mu0.3": ("constant-radius", 30.0, 0.3, 1.0, 1000.0, 0.3, 2.0),
    "straight_mu0.5": ("straight", 40.0, 0.5, 1.0, 1400.0, 0.3, 1.5),
    "corner_mu0.5": ("constant-radius", 55.0, 0.5, 1.0, 1400.0, 0.3, 2.0),
    "corner_mu1.0": ("constant-radius", 55.0, 1.0, 1.0, 800.0, 0.3, 2.0),
    # a tight corner braked to 0.8 of the rear capacity without passing the peak: the fit alone tells mu, from
    # the ramp, where forces (from 50 Hz frames) and slips (100 Hz) must be paired by their frames' times
    "slow_corner_mu0.5": ("constant-radius", 30.0, 0.5, 1.0, 1100.0, 0.3, 2.0),
    # the excitation starts with the steering: the lateral force estimates trail the slip angles at first
    "step_steer_mu0.4": ("step-steer", 65.0, 0.4, 0.8, 1100.0, 0.3, 2.0),
    # braked corners at 0.82-0.87 of the rear capacity: the light (inner) rear wheel locks while the heavy one
    # rolls near its peak, then rolls again as the excitation ramps down; the bus right on mu 1.0
    "braked_corner_mu0.7": ("constant-radius", 55.0, 0.7, 1.0, 1900.0, 0.3, 2.0),
    "braked_corner_mu1.0": ("constant-radius", 55.0, 1.0, 1.0, 2700.0, 0.3, 2.0),
}
#: runs whose rear axle passes its force peak (the others stay below it)
SATURATING = {"corner_mu0.3", "corner_mu0.5", "step_steer_mu0.4"}


def _peak_ratio(tire, fz_wheel: float, mu: float) -> float:
    """The plant tire's largest combined |F| / Fz at one wheel load."""
    s = np.linspace(-1.0, 1.0, 201)[:, None]
    a = np.radians(np.linspace(0.0, 30.0, 61))[None, :]
    fx, fy = tire.forces(s, a, fz_wheel, mu)
    return float(np.max(np.hypot(fx, fy)) / fz_wheel)


@pytest.fixture(scope="module", params=sorted(RUNS))
def run(request, default_config, default_mapping):
    kind, speed, mu, est, torque, bias, start = RUNS[request.param]
    exc = ExcitationSchedule(torque_nm=torque, bias=bias, start_s=start, ramp_s=0.5, hold_s=1.5)
    man = build_manoeuvre(kind, speed_kmh=speed, mu=mu, excitation=exc, duration_s=start + 3.0)
    car = SimulatedCar(man, CarSetup(friction_estimate=est), seed=SEED)
    decoder = SignalDecoder(default_mapping)
    pipeline = Pipeline.from_config(default_config, None)  # no table: never ACTIVATE; the estimators run
    recs, truth = [], []
    cols = [f"{q}_{w}_n" for q in ("fx", "fy", "fz") for w in ("rl", "rr")] + ["slip_ratio_rl", "slip_ratio_rr"]
    keys = key_message_ids(default_mapping, default_config.service.key_messages)
    while not car.finished:
        # the cycle at the key frame (the wheel speeds), as the daemon and the replay run it: the frames sent
        # after it in the same period wait for the next cycle
        frames = sorted(car.step(), key=lambda f: f.timestamp)
        k = next((i for i, f in enumerate(frames) if f.arbitration_id in keys), len(frames) - 1)
        t_cycle = frames[k].timestamp if frames else car.time
        for f in frames[:k + 1]:
            decoder.feed(f)
        d = pipeline.step(decoder.snapshot(t_cycle))
        for f in frames[k + 1:]:
            decoder.feed(f)
        r = d.record
        recs.append((r["time"], r["mu_tires"], r["mu_tires_sigma"], r["mu_lower_bound"], r["friction_mismatch"],
                     r["excitation_active"], r["mu_tires_any"], r["mu_tires_rear_cycle"], r["fx_rear_n"],
                     r["fy_rear_n"], r["excitation_applied"], r["steering_wheel_rate_radps"]))
        row = car.truth.array()[-1]
        truth.append([row[TRUTH_NAMES.index(c)] for c in cols])
    rec = np.array(recs, dtype=float)
    tr = np.array(truth)
    fx, fy, fz = tr[:, 0] + tr[:, 1], tr[:, 2] + tr[:, 3], tr[:, 4] + tr[:, 5]
    _, rear_tire = plant_tire_models(PlantParams())
    capacity = _peak_ratio(rear_tire, float(np.median(fz)) / 2, mu) * fz  # the rear axle's friction capacity [N]
    loss = car.outcome()["loss_of_control_t"]
    before = rec[:, 0] < (loss if loss is not None else math.inf)
    # both rear wheels roll (true slip), and have rolled for the estimator's slide hold (its Fx trails a
    # wheel's spin-up after a slide and is not used then)
    c = default_config.estimators.friction
    t = rec[:, 0]
    slide = np.maximum(np.abs(tr[:, 6]), np.abs(tr[:, 7])) > c.rolling_slip_max
    t_slide = np.maximum.accumulate(np.where(slide, t, -math.inf))
    rolling = ~slide & (t - t_slide >= c.slide_hold_s)
    return {"name": request.param, "mu": mu, "bus": est, "rec": rec, "use": np.hypot(fx, fy) / capacity,
            "before": before, "loss": loss, "fx": fx, "fy": fy, "rolling": rolling, "slid": slide.any()}


def test_estimate_within_0_1_of_the_road_where_the_excitation_reaches_half_the_capacity(run):
    """Every published estimate before the loss of control is within 0.1 of
    the road's mu. The runs whose rear axle reaches 0.8 of its capacity
    publish one (the saturating runs and the straight run holding 0.8 for
    1.5 s: the two-axle slip fit); the dry-road corner stays below half its
    capacity and publishes none. In the braked corners the inner rear wheel
    locks while the outer one rolls near its peak: the axle's mean slip is
    neither wheel's, and read at it (one wheel) the rear channels published
    0.2-0.3 below the road's mu."""
    rec, mu = run["rec"], run["mu"]
    est = rec[:, 1]
    published = np.isfinite(est) & run["before"]
    assert np.all(np.abs(est[published] - mu) <= 0.1), (run["name"], np.nanmax(np.abs(est[published] - mu)))
    half = (run["use"] >= 0.5) & run["before"]
    if run["name"] == "corner_mu1.0":  # the dry-road excitation stays well inside the linear range
        assert not half.any() and not published.any()
        assert not np.any(rec[:, 4] > 0.5)  # and never a mismatch with the (right) bus value
    else:
        assert half.sum() >= 20 and published.sum() >= 10, (run["name"], half.sum(), published.sum())
    if run["name"] == "slow_corner_mu0.5":  # forces and slips paired by their frames' times: 0.03 (0.09 unpaired)
        assert np.max(np.abs(est[published] - mu)) <= 0.05
    if run["name"] == "straight_mu0.5":  # 0.8 of the capacity for 1.5 s: published for most of the hold
        assert published.sum() >= 100, published.sum()
    if run["name"].startswith("braked_corner"):  # the inner rear wheel locks, and the estimate holds through it
        assert run["slid"] and published.sum() >= 150, published.sum()


def test_weak_excitation_gives_no_estimate(run):
    """Until the plant's rear axle has used half its capacity there is no
    published estimate: too weak to tell, never a made-up value, nor a
    mismatch (README: which excitation levels make mu observable)."""
    rec = run["rec"]
    peak_use = np.maximum.accumulate(run["use"])
    weak = (peak_use < 0.5) & run["before"]
    assert weak.sum() >= 50
    assert not np.isfinite(rec[weak, 1]).any()
    assert not np.any(rec[weak, 4] > 0.5)  # nor a mismatch


def test_lower_bound_below_the_road_mu_until_the_loss_of_control(run):
    rec = run["rec"]
    assert np.all(rec[run["before"], 3] <= run["mu"])


def test_too_high_bus_estimate_is_seen_as_a_mismatch(run):
    """The saturating runs lose control on a road with less friction than
    the bus says and show the mismatch at least 0.3 s before the loss of
    control; the straight run on mu 0.5 under a bus value of 1.0 stays
    stable and shows it too (its excitation reaches 0.8 of the capacity);
    the runs whose bus value is right (the dry-road corners, one braked
    until its inner rear wheel locks) show none."""
    rec = run["rec"]
    shown = (rec[:, 4] > 0.5) & run["before"]
    if run["bus"] <= run["mu"]:
        assert run["loss"] is None and not shown.any(), run["name"]
        return
    assert run["bus"] > run["mu"] and shown.any(), run["name"]
    if run["name"] not in SATURATING:
        assert run["loss"] is None, run["name"]
        return
    assert run["loss"] is not None, run["name"]
    first = rec[np.argmax(shown), 0]
    assert first <= run["loss"] - 0.3, (run["name"], first, run["loss"])


def test_force_estimates_stay_inside_the_lower_bounds_error_bounds(run, default_config):
    """The lower bound holds as long as the axle force estimates stay inside
    its configured error bounds (bound_fx_n / bound_fy_n plus
    bound_force_rel of the force): on the simulator's truth they do, in
    every cycle with the excitation applied, the rear wheels rolling and
    before any loss of control (Fy at most 230 N in the saturating corners;
    the Fx estimate is net of the configured rolling resistance); after a
    rear wheel slid, once the estimator's slide hold has passed. During a
    steering transient (and the estimator's steering hold after it) the Fy
    estimate, from ay and the yaw acceleration, trails the rising force (by
    up to 400 N in the step steer's first 0.15 s): there only its excess
    over the true force counts, the one error that could raise the bound."""
    c = default_config.estimators.friction
    rec = run["rec"]
    sel = (rec[:, 10] > 0.5) & run["before"] & run["rolling"]
    assert sel.sum() >= 20
    t = rec[:, 0]
    steering = ~(np.abs(rec[:, 11]) <= math.radians(c.steady_steering_rate_degps))
    t_steer = np.maximum.accumulate(np.where(steering, t, -math.inf))
    transient = (t - t_steer < c.steering_hold_s)[sel]
    ex = np.abs(rec[sel, 8] - run["fx"][sel])
    ey = np.abs(rec[sel, 9] - run["fy"][sel])
    ey = np.where(transient, np.abs(rec[sel, 9]) - np.abs(run["fy"][sel]), ey)
    assert np.all(ex <= c.bound_fx_n + c.bound_force_rel * np.abs(run["fx"][sel])), (run["name"], ex.max())
    assert np.all(ey <= c.bound_fy_n + c.bound_force_rel * np.abs(run["fy"][sel])), (run["name"], ey.max())
    # and a wrong unit or sign in the chain would not: the same errors against the mirrored true force
    assert np.max(np.abs(rec[sel, 8] + run["fx"][sel])) > c.bound_fx_n + c.bound_force_rel * np.max(np.abs(run["fx"][sel]))
