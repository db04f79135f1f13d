"""`stabmon validate` (monitor.sim.validation_set, monitor.sim.validation):
the seeded generator, the rear-lock label, the per-run scoring and the
aggregate on known times, and a small seeded subset simulated, replayed and
scored against the plant's truth. The full 200-case set is
tests/bench/bench_validate.py."""

from __future__ import annotations

import gzip
import json
import math

import cantools
import numpy as np
import pytest

from monitor.cli import main
from monitor.replay.engine import CycleTable
from monitor.sim.car import DEFAULT_DBC
from monitor.sim.validation import aggregate, criteria, score_run
from monitor.sim.validation_set import (
    LOCK_SLIP,
    MAX_AXLE_TORQUE_NM,
    MAX_TORQUE_NM,
    PLANT_SPREAD,
    make_case,
    make_cases,
    rear_lock_onset,
)
from monitor.vehicle.params import G, VehicleParams

# ------------------------------------------------------------------ generator


def test_cases_are_seeded_and_independent_of_the_count():
    a = make_cases(30, seed=7)
    assert make_cases(30, seed=7) == a
    assert make_cases(10, seed=7) == a[:10]  # a short set is the start of a long one
    assert make_case(7, 12) == a[12]
    assert make_cases(30, seed=8) != a
    assert len({c.name for c in a}) == 30


def test_cases_cover_the_ranges_of_the_issue():
    cases = make_cases(200, seed=0)
    assert {(c.manoeuvre, c.direction) for c in cases} == {
        ("straight", 1), ("constant-radius", 1), ("constant-radius", -1), ("step-steer", 1), ("step-steer", -1)}
    mu = np.array([c.mu for c in cases])
    assert mu.min() >= 0.2 and mu.max() <= 1.0 and mu.min() < 0.25 and mu.max() > 0.95
    v = np.array([c.speed_kmh for c in cases])
    assert v.min() >= 20 and v.max() <= 100 and v.min() < 25 and v.max() > 95
    b = np.array([c.bias for c in cases])
    assert b.min() >= 0.3 and b.max() <= 0.7
    off = {round(c.friction_estimate - c.mu, 2) for c in cases}
    assert off == {0.0, 0.05, -0.05}
    # rho = (1 - b_f) T / (mu Fz_r Re) of the monitor's car, recomputed here
    nominal = VehicleParams()
    cap = nominal.static_axle_loads_n()[1] * nominal.wheel_radius_m
    for c in cases:
        assert c.torque_nm <= MAX_TORQUE_NM
        # both axle torques fit their request signals, so the request's two forms agree
        assert max(c.bias, 1 - c.bias) * c.torque_nm <= MAX_AXLE_TORQUE_NM + 1e-9
        assert c.rho == pytest.approx((1 - c.bias) * c.torque_nm / (c.mu * cap), rel=1e-3)
    rho = np.array([c.rho for c in cases])
    assert (rho < 0.3).sum() > 20 and (rho > 1.5).sum() > 10  # harmless to far beyond the rear lock
    # the plant differs from the monitor's car, within the stated spread
    for key, width in PLANT_SPREAD.items():
        f = np.array([getattr(c.plant, key) for c in cases])
        assert np.all(np.abs(f - 1) <= width + 1e-9) and f.std() > width / 4
    p = cases[0].plant.apply()
    assert p.vehicle.wheelbase_m == pytest.approx(nominal.wheelbase_m)  # the CoG moves, the axles do not
    assert p.vehicle.mass_kg == pytest.approx(nominal.mass_kg * cases[0].plant.mass)
    # every excitation (2 ramps + hold) fits the monitor's 3 s maximum, and the run ends after it
    for c in cases:
        assert 2 * c.ramp_s + c.hold_s <= 3.0 and c.duration_s <= 8.0
        assert c.duration_s > c.start_s + 2 * c.ramp_s + c.hold_s + 1.0


def test_turns_stay_within_the_activation_limits():
    """Steering-wheel angle and yaw rate of the steady turn, by the linear
    bicycle model, below the limits the monitor needs to ACTIVATE."""
    nominal = VehicleParams()
    for c in make_cases(200, seed=1):
        if c.manoeuvre == "straight":
            continue
        v = c.speed_kmh / 3.6
        ay = c.ay_fraction * c.mu * G
        assert math.degrees(ay / v) <= 35.0 + 0.1
        if c.manoeuvre == "constant-radius":
            assert c.radius_m == pytest.approx(v * v / ay, abs=0.06)
        else:
            sw = nominal.steering_ratio * ay * (nominal.wheelbase_m / v ** 2 + nominal.understeer_gradient())
            assert c.steer_deg == pytest.approx(math.degrees(sw), abs=0.06) and c.steer_deg <= 80.05


def test_rear_lock_onset():
    t = np.round(np.arange(0.0, 1.0, 0.01), 6)
    slip = np.zeros((len(t), 2))
    slip[(t >= 0.2) & (t < 0.24), 0] = -0.35  # 30 ms below: too short
    slip[t >= 0.5, 0] = LOCK_SLIP  # at the threshold counts
    assert rear_lock_onset(t, slip) == pytest.approx(0.5)
    assert rear_lock_onset(t, slip[:, ::-1]) == pytest.approx(0.5)  # either rear wheel
    assert rear_lock_onset(t, -slip) is None  # wheel spin is not lock
    assert rear_lock_onset(t, np.full_like(slip, -0.29)) is None


# ------------------------------------------------------------ scoring, known times

def _table(t, **cols) -> CycleTable:
    names = ("t",) + tuple(cols)
    return CycleTable(names, list(zip(t, *cols.values())))


def _open_loss_table():
    t = np.round(np.arange(0.0, 4.0, 0.01), 6)
    cmd = np.where(t < 2.41, "INHIBIT", np.where(t < 2.9, "ACTIVATE", "ABORT"))
    reason = np.where(t < 2.9, "none", "outside_region")
    lookup = np.where(t >= 2.95, 0.0, 1.0)
    locked = np.where(((t >= 1.0) & (t < 1.1)) | (t >= 3.0), 1.0, 0.0)  # the early one is before the excitation
    slip = np.where(t >= 3.2, 1.0, 0.0)
    return _table(t, command=cmd, reason=reason, lookup_stable=lookup, lookup_in_table=np.ones(len(t)),
                  rear_slip_tripped=slip, rear_locked=locked)


def _expected(loop="open", stable=False, loc=3.3, t_apply=2.5, t_abort=None, t_end=4.0):
    return {"name": f"c.{loop}", "case": "c", "loop": loop, "stable": stable, "loss_of_control_t": loc,
            "rear_lock": True, "rear_lock_t": 3.05,
            "excitation": {"t_request": 2.4, "t_apply": t_apply, "t_abort": t_abort, "t_end": t_end,
                           "planned_duration_s": 1.5, "torque_nm": 900.0, "bias": 0.4}}


def test_score_run_open_loop_times():
    rec = score_run(_expected(), {"excitations": [{"t_start": 2.52, "t_end": 4.0}]}, _open_loss_table())
    assert rec["abort_t"] == pytest.approx(2.9) and rec["abort_reason"] == "outside_region"
    assert rec["lead_s"] == pytest.approx(3.3 - 2.9)
    assert rec["monitor_t"]["lookup"] == rec["monitor_t"]["lookup_outside"] == pytest.approx(2.95)
    assert rec["monitor_t"]["lookup_no_region"] is None
    assert rec["monitor_t"]["rear_lock"] == pytest.approx(3.0)  # not the flag at 1.0 s, before the excitation
    assert rec["monitor_t"]["rear_slip"] == pytest.approx(3.2)
    assert rec["activate_t"] == pytest.approx(2.41) and rec["permitted"]
    assert rec["applied_bus_t"] == pytest.approx(2.52)


def test_score_run_reads_the_pipeline_columns_when_present():
    """excitation_applied, unpermitted and abort_conditions (every condition
    that held) are used where the cycle table has them."""
    t = np.round(np.arange(0.0, 4.0, 0.01), 6)
    applied = (t >= 2.5) & (t < 3.6)
    cmd = np.where(applied, "ABORT", "INHIBIT")
    cond = np.where(applied & (t >= 2.8), "UNPERMITTED_EXCITATION|REAR_WHEEL_LOCK",  # as the pipeline writes them
                    np.where(applied, "UNPERMITTED_EXCITATION", ""))
    table = _table(t, command=cmd, reason=np.where(applied, "unpermitted_excitation", "no_region"),
                   lookup_stable=np.full(len(t), np.nan), lookup_in_table=np.zeros(len(t)),
                   rear_slip_tripped=np.zeros(len(t)), rear_locked=np.zeros(len(t)),
                   excitation_applied=applied.astype(float), unpermitted=applied.astype(float), abort_conditions=cond)
    rec = score_run(_expected(), {"excitations": []}, table)
    assert rec["abort_t"] == pytest.approx(2.5) and rec["lead_s"] == pytest.approx(0.8)
    assert rec["abort_conditions"] == ["unpermitted_excitation"]
    assert rec["monitor_t"]["unpermitted"] == pytest.approx(2.5)
    assert rec["monitor_t"]["condition:rear_wheel_lock"] == pytest.approx(2.8)
    assert rec["monitor_t"]["lookup"] == pytest.approx(2.5)  # not in the table while applied
    assert rec["monitor_t"]["lookup_no_region"] == pytest.approx(2.5) and rec["monitor_t"]["lookup_outside"] is None
    assert not rec["permitted"]
    assert rec["refusal_reasons"] == {"no_region": 10}  # 2.4 .. 2.49 s, before the application


def test_score_run_closed_loop_completion():
    t = np.round(np.arange(0.0, 5.0, 0.01), 6)
    cmd = np.where((t >= 2.45) & (t < 4.0), "ACTIVATE", "INHIBIT")
    table = _table(t, command=cmd, reason=np.full(len(t), "none"), lookup_stable=np.ones(len(t)),
                   lookup_in_table=np.ones(len(t)), rear_slip_tripped=np.zeros(len(t)), rear_locked=np.zeros(len(t)))
    summary = {"excitations": [{"t_start": 2.47, "t_end": 3.96}]}
    done = score_run(_expected("closed", True, None, t_apply=2.46, t_end=3.96), summary, table)
    assert done["applied"] and done["completed"] and done["permitted"]
    short = score_run(_expected("closed", True, None, t_apply=2.46, t_end=3.9), summary, table)
    assert short["applied"] and not short["completed"]  # ended 60 ms before the plan
    aborted = score_run(_expected("closed", True, None, t_apply=2.46, t_abort=3.0, t_end=3.1), summary, table)
    assert not aborted["completed"]
    refused = score_run(_expected("closed", True, None, t_apply=None, t_end=2.9), summary, table)
    assert not refused["applied"] and not refused["completed"]


def _rec(case, loop, *, stable=True, lock=False, loc=None, abort=None, permitted=True, applied=True, t_abort=None,
         completed=None, reason=None, refusal=None, monitors=None):
    return {"case": case, "loop": loop, "stable": stable, "rear_lock": lock, "loss_of_control_t": loc, "t_end": None,
            "abort_t": abort, "any_abort_t": abort, "abort_reason": reason, "abort_conditions": [reason] if reason else [],
            "permitted": permitted, "applied": applied, "t_abort": t_abort,
            "completed": completed if completed is not None else (applied and t_abort is None),
            "refusal_reasons": refusal or {}, "monitor_t": monitors or {}, "monitor_request_t": {}}


def _set():
    return [
        # A: loss, ABORT 0.4 s ahead (lookup 0.5 s ahead); closed loop aborted and stable
        _rec("A", "open", stable=False, lock=True, loc=3.3, abort=2.9, reason="outside_region",
             monitors={"lookup": 2.8, "rear_lock": 3.0}),
        _rec("A", "closed", abort=2.9, t_abort=2.9, reason="outside_region"),
        # B: loss, ABORT 0.1 s late; closed loop refused
        _rec("B", "open", stable=False, loc=3.0, abort=3.1, reason="rear_wheel_lock", monitors={"rear_lock": 3.1}),
        _rec("B", "closed", applied=False, refusal={"no_region": 40}),
        # C: harmless, permitted, completed
        _rec("C", "open"), _rec("C", "closed"),
        # D: harmless refused: ABORT open loop because it ran without ACTIVATE (not a false ABORT)
        _rec("D", "open", permitted=False, abort=2.5, reason="unpermitted_excitation"),
        _rec("D", "closed", applied=False, refusal={"no_region": 49}),
        # E: harmless, permitted, then aborted: a false ABORT
        _rec("E", "open", abort=3.0, reason="rear_slip_limit", monitors={"rear_slip": 3.0}),
        _rec("E", "closed", abort=3.0, t_abort=3.0, reason="rear_slip_limit"),
        # G: harmless, completed, then an ABORT after the excitation's end
        _rec("G", "open"), dict(_rec("G", "closed", abort=4.31), t_end=4.3),
        # F: stable with rear lock: an ABORT is no false ABORT; closed loop lost control
        _rec("F", "open", lock=True, abort=2.7, reason="rear_wheel_lock"),
        _rec("F", "closed", stable=False, loc=4.0),
    ]


def test_aggregate_counts_known_runs():
    rep = aggregate(_set())
    o, c, h = rep["open_loop"], rep["closed_loop"], rep["harmless"]
    assert rep["cases"] == 7 and o["losses"] == 2 and o["stable_with_rear_lock"] == 1 and o["harmless"] == 4
    f = o["fused"]
    assert f["preceded"] == 1 and f["late"] == ["B"] and f["missed"] == []
    assert f["median_lead_s"] == pytest.approx((0.4 - 0.1) / 2) and f["min_lead_s"] == pytest.approx(-0.1)
    assert f["false_aborts"] == ["E"] and f["unpermitted_harmless_aborts"] == ["D"]
    assert o["monitors"]["lookup"]["preceded"] == 1 and o["monitors"]["lookup"]["missed"] == ["B"]
    assert o["monitors"]["lookup"]["median_lead_s"] == pytest.approx(0.5)
    assert o["monitors"]["rear_lock"]["preceded"] == 1 and o["monitors"]["rear_lock"]["late"] == ["B"]
    assert o["monitors"]["rear_lock"]["median_lead_s"] == pytest.approx(0.1)  # 0.3 and -0.1
    assert o["monitors"]["rear_slip"]["false_flags"] == 1
    assert o["first_to_flag"] == {"lookup": 1, "rear_lock": 1}
    assert c["losses"] == 1 and c["loss_cases"] == ["F"]
    assert c["avoided_cases"]["refused"] == ["B"] and c["avoided_cases"]["aborted"] == ["A"]
    assert c["refusals_by_reason"] == {"no_region": 1} and c["aborts_by_reason"] == {"outside_region": 1}
    assert h["runs"] == 4 and h["permitted"] == 3 and h["completed"] == 2
    assert h["completed_fraction"] == pytest.approx(2 / 4)
    assert h["closed_loop_aborts"] == ["E", "G"] and h["closed_loop_aborts_after_end"] == ["G"]
    assert h["refused_by_reason"] == {"no_region": 1} and h["aborted_cases"] == ["E"]
    assert [k["ok"] for k in criteria(rep)] == [False, False, False, False, False]


def test_criteria_pass_on_a_good_set():
    rep = aggregate([r for r in _set() if r["case"] in ("A", "C")])
    assert all(k["ok"] for k in criteria(rep)), criteria(rep)
    # a lead just under the limit fails the median criterion only
    recs = [dict(r) for r in _set() if r["case"] in ("A", "C")]
    recs[0]["abort_t"] = 3.3 - 0.29
    assert [k["ok"] for k in criteria(aggregate(recs))] == [True, False, True, True, True]


# -------------------------------------------------------- a seeded subset, simulated
#: seed-0 cases with known plant outcomes: 4 corner on 0.38 with strong rear braking
#: (rear lock, then loss of control), 5 mild step-steer excitation (harmless),
#: 11 straight on 0.34 far beyond the rear lock (locks, stays stable)
SUBSET = (4, 5, 11)


@pytest.fixture(scope="module")
def subset(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate")
    args = ["validate", "--seed", "0", "--jobs", "1", "--keep-logs", "--out", str(out), "--no-fail"]
    for i in SUBSET:
        args += ["--case", str(i)]
    rc = main(args)
    return rc, out, json.loads((out / "report.json").read_text())


def _truth(out, rec):
    return json.loads((out / "logs" / f"{rec['case']}.{rec['loop']}.expected.json").read_text())


def test_subset_labels_from_the_plant_truth(subset):
    rc, out, rep = subset
    assert rc == 0 and rep["cases"] == len(SUBSET)
    runs = {(r["case"].split("_")[1], r["loop"]): r for r in rep["runs"]}
    loss, mild, lock = (runs[(f"{i:04d}", "open")] for i in SUBSET)
    assert not loss["stable"] and loss["rear_lock"] and loss["rear_lock_t"] < loss["loss_of_control_t"]
    assert mild["stable"] and not mild["rear_lock"]
    # the decisions on these two: the loss is preceded by ABORT, the harmless one gets none
    assert loss["abort_t"] is not None and loss["abort_t"] <= loss["loss_of_control_t"]
    assert mild["any_abort_t"] is None
    assert lock["stable"] and lock["rear_lock"]
    for r in rep["runs"]:
        e = _truth(out, r)
        assert (r["stable"], r["rear_lock"], r["loss_of_control_t"]) == (e["stable"], e["rear_lock"],
                                                                          e["loss_of_control_t"])
        assert e["min_rear_slip_ratio"] <= LOCK_SLIP or not e["rear_lock"]
        if r["lead_s"] is not None:
            assert r["lead_s"] == pytest.approx(r["loss_of_control_t"] - r["abort_t"], abs=1e-6)
    o = rep["open_loop"]
    assert (o["losses"], o["stable_with_rear_lock"], o["harmless"]) == (1, 1, 1)


def test_subset_closed_loop_against_the_truth(subset):
    rc, out, rep = subset
    closed = {r["case"].split("_")[1]: r for r in rep["runs"] if r["loop"] == "closed"}
    for r in closed.values():
        e = _truth(out, r)["excitation"]
        assert r["applied"] == (e["t_apply"] is not None)
        if r["completed"]:
            assert e["t_abort"] is None and e["t_end"] - e["t_apply"] == pytest.approx(e["planned_duration_s"],
                                                                                         abs=0.015)
    # the loss of control of case 4 does not happen with the monitor in the loop
    assert closed["0004"]["stable"]
    assert rep["closed_loop"]["losses"] == 0
    assert sum(rep["closed_loop"]["open_loop_losses_avoided"][k] for k in ("refused", "aborted")) == 1
    # a mild excitation (14 % of the rear axle's capacity, 0.16 mu g) is permitted and runs to its end
    assert closed["0005"]["permitted"] and closed["0005"]["completed"]
    assert rep["harmless"]["completed"] == 1


def test_closed_loop_log_holds_the_commands_the_replay_makes(subset, default_config, default_mapping):
    """The commands the car obeyed in the loop (in the log) are the replay's
    commands of the same log, cycle for cycle."""
    from monitor.replay.engine import replay_log
    from monitor.replay.logread import LogSource
    from monitor.runtime.core import build_core, load_region_lookup

    _, out, rep = subset
    db = cantools.database.load_file(str(DEFAULT_DBC))
    msg = db.get_message_by_name("MonitorCommand")
    names = {0: "INHIBIT", 1: "ACTIVATE", 2: "ABORT"}
    lookup = load_region_lookup(default_config)
    log = next((out / "logs").glob("*_0004_*.closed.log.gz"))
    res = replay_log(log, build_core(default_config, default_mapping, lookup=lookup), period_s=0.01,
                     fallback_delay_s=0.015, plots=False)
    frames = list(LogSource(log))
    sent = [names[db.decode_message(msg.frame_id, m.data, decode_choices=False)["Command"]]
            for m in frames if m.arbitration_id == msg.frame_id]
    assert len(sent) == len(res.table) > 600
    assert sent == res.table.column("command")
    with gzip.open(log, "rt") as f:
        assert f.readline().startswith("(")  # candump -L


def test_a_kept_set_replays_to_the_same_open_loop_figures(subset, tmp_path):
    _, out, rep = subset
    assert main(["validate", "--logs", str(out / "logs"), "--jobs", "1", "--out", str(tmp_path), "--no-fail"]) == 0
    again = json.loads((tmp_path / "report.json").read_text())
    pick = lambda r: [(x["case"], x["abort_t"], x["monitor_t"]) for x in r["runs"] if x["loop"] == "open"]  # noqa: E731
    assert pick(again) == pick(rep)
    assert again["open_loop"] == rep["open_loop"]


def test_bad_arguments_are_clear_errors(tmp_path, capsys):
    assert main(["validate", "--count", "0"]) == 2
    assert "--count" in capsys.readouterr().err
    assert main(["validate", "--logs", str(tmp_path / "nothing"), "--out", str(tmp_path)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["validate", "--logs", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no validation logs" in capsys.readouterr().err


def test_a_permitted_excitation_that_would_spin_is_aborted_in_closed_loop(default_config, default_mapping):
    """The thesis matrix's unstable corner as a validation case (55 km/h on
    mu 0.3, a dry-road friction estimate, T 1000 Nm at b_f 0.3): the monitor
    permits it, open loop the car spins after the ABORT, closed loop the
    ABORT ramps the excitation off and the car stays stable."""
    from dataclasses import replace

    from monitor.runtime.core import build_core, load_region_lookup
    from monitor.sim.validation import validate_cases
    from monitor.sim.validation_set import PlantPerturbation

    base = make_case(0, 4)
    case = replace(base, name="corner_mu0.3_estimate1.0", manoeuvre="constant-radius", direction=1, speed_kmh=55.0,
                   mu=0.3, friction_estimate=1.0, radius_m=None, torque_nm=1000.0, bias=0.3,
                   plant=PlantPerturbation())
    lookup = load_region_lookup(default_config)
    rep = validate_cases([case], lambda: build_core(default_config, default_mapping, lookup=lookup), period_s=0.01,
                         fallback_delay_s=0.015)
    runs = {r["loop"]: r for r in rep["runs"]}
    o, c = runs["open"], runs["closed"]
    assert not o["stable"] and o["permitted"]
    assert o["abort_t"] is not None and o["lead_s"] == pytest.approx(o["loss_of_control_t"] - o["abort_t"], abs=1e-6)
    assert o["lead_s"] > 0
    assert c["applied"] and c["t_abort"] is not None and c["stable"] and not c["completed"]
    assert c["abort_t"] <= c["t_abort"] + 0.011  # the car ramps off the period after the ABORT
    assert rep["closed_loop"]["avoided_cases"]["aborted"] == [case.name]
    assert rep["open_loop"]["fused"]["preceded"] == 1
