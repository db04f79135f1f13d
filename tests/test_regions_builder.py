"""Table builder infrastructure: identical results in-process, on a local
process pool and on a Dask LocalCluster; resume from a partial file;
progress bar; the build-table command (monitor.regions.builder, cli)."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest

from monitor.errors import TableError
from monitor.regions.builder import BuildContext, PartialResults, build_table, make_units
from monitor.regions.config import ClassificationSettings, RegionGrid, TableConfig
from monitor.regions.progress import ProgressBar, format_duration
from monitor.regions.table import load_table, save_table
from monitor.tires.config import TireConfig
from monitor.vehicle.params import DrivelineParams, VehicleParams

TINY = RegionGrid(
    axes="excitation", mu=(0.5, 1.0), speed_kmh=(50.0,), steer_deg=(0.0, 20.0), torque_nm=(0.0, 600.0), bias_front=(0.3, 0.5),
    beta0_deg=(-20.0, 20.0), r0_degps=(-60.0, 60.0), beta0_step_deg=4.0, r0_step_degps=12.0,
)


@pytest.fixture(scope="module")
def ctx():
    table = TableConfig(grid=TINY, classification=ClassificationSettings(horizon_s=2.0))
    return BuildContext(VehicleParams(), DrivelineParams(), TireConfig(), table)


@pytest.fixture(scope="module")
def reference(ctx):
    return build_table(ctx, workers=1, progress=False).table


def _same(a, b):
    assert np.array_equal(a.masks, b.masks)
    assert np.array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.equilibrium, b.equilibrium)
    assert a.params_hash == b.params_hash and a.settings == b.settings


def test_units_cover_the_grid_once(ctx):
    units = make_units(ctx.table)
    flat = np.concatenate([u.flat for u in units])
    assert np.array_equal(np.sort(flat), np.arange(16))
    assert len(units) == 4 and all(u.inputs.shape == (4, 5) for u in units)


def test_reference_table_is_physical(reference):
    t = reference
    assert t.masks.shape == (2, 1, 2, 2, 2, 11, 11)
    area = t.area_fraction()
    # T = 0: the bias has no effect
    assert np.array_equal(t.masks[:, :, :, 0, 0], t.masks[:, :, :, 0, 1])
    # more friction, larger region (physical area: the stored fraction times mu^2, each
    # condition's state grid being mu times the stored one); rear braking shrinks it
    mu = t.axes["mu"].reshape(-1, 1, 1, 1, 1)
    assert np.all(area[1] * mu[1] ** 2 >= area[0] * mu[0] ** 2)
    assert np.all(area[:, :, :, 1, 0] <= area[:, :, :, 0, 0])


def test_equilibria_found_in_batches_give_the_same_regions(ctx, monkeypatch):
    """The builder finds the equilibria of many units' conditions in batches before solving them
    (builder.find_equilibria_of); each condition's are its own, so every unit's regions, statuses and
    equilibria are those it finds alone, also with batches that split units."""
    import monitor.regions.builder as builder

    monkeypatch.setattr(builder, "EQUILIBRIA_BATCH", 3)  # 16 conditions in 6 batches, units of 4 split
    units = make_units(ctx.table)
    batched = builder.find_equilibria_of(ctx, units)
    assert all(u.equilibria is not None and u.equilibria.ok.shape == (u.inputs.shape[0],) for u in batched)
    for alone, with_eq in zip(units, batched):
        a, b = builder.solve_unit(ctx, alone), builder.solve_unit(ctx, with_eq)
        assert np.array_equal(a.masks, b.masks) and np.array_equal(a.status, b.status)
        np.testing.assert_array_equal(a.equilibrium, b.equilibrium)
        assert np.array_equal(a.n_simulated, b.n_simulated)


def test_process_pool_gives_identical_results(ctx, reference):
    _same(build_table(ctx, workers=2, progress=False).table, reference)


def test_dask_local_cluster_gives_identical_results(ctx, reference):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        table = build_table(ctx, scheduler=cluster.scheduler_address, progress=False).table
    _same(table, reference)


class _Stop(Exception):
    pass


def test_resume_after_interruption(ctx, reference, tmp_path):
    partial = tmp_path / "t.partial.jsonl"
    seen = []

    def interrupt(res):
        seen.append(res.index)
        if len(seen) == 2:
            raise _Stop

    with pytest.raises(_Stop):
        build_table(ctx, workers=1, partial_path=partial, progress=False, on_unit=interrupt)
    lines = partial.read_text().splitlines()
    assert len(lines) == 3  # header + two units
    with open(partial, "a") as fh:  # a torn record, as a kill mid-write leaves it
        fh.write(lines[2][: len(lines[2]) // 2])
    computed = []
    report = build_table(ctx, workers=1, partial_path=partial, resume=True, progress=False,
                         on_unit=lambda r: computed.append(r.index))
    assert report.units_resumed == 2 and sorted(computed + seen) == [0, 1, 2, 3]
    _same(report.table, reference)


def test_resume_refuses_another_build(ctx, tmp_path):
    partial = tmp_path / "p.jsonl"
    PartialResults(partial, ctx.fingerprint(), (11, 11), resume=False).close()
    other = dataclasses.replace(ctx, vehicle=dataclasses.replace(ctx.vehicle, mass_kg=1900.0))
    with pytest.raises(TableError, match="another build"):
        PartialResults(partial, other.fingerprint(), (11, 11), resume=True)
    partial.write_text("garbage\n")
    with pytest.raises(TableError, match="not a partial"):
        PartialResults(partial, ctx.fingerprint(), (11, 11), resume=True)


def test_table_round_trip_keeps_the_build(reference, tmp_path, ctx):
    from monitor.regions.params import model_params_hash

    p = tmp_path / "t.npz"
    save_table(reference, p)
    t = load_table(p, expected_params_hash=model_params_hash(ctx.vehicle, ctx.driveline, ctx.tires))
    _same(t, reference)
    assert t.settings["classification"]["horizon_s"] == 2.0
    assert t.builder_version == reference.builder_version


def test_progress_bar_shows_rate_and_eta():
    out = io.StringIO()
    bar = ProgressBar(100, already=10, stream=out, log_interval=0.0)
    bar.update(30)
    bar.close()
    text = out.getvalue()
    assert "40/100 conditions" in text and "ETA" in text and "/s" in text
    assert format_duration(3725) == "1:02:05" and format_duration(65) == "1:05"


def test_cli_builds_a_table(tmp_path, monkeypatch, capsys):
    from monitor.cli import main

    grid = tmp_path / "grid.yaml"
    grid.write_text(
        "mu: [1.0, 0.5]\nspeed_kmh: [50]\nsteer_deg: [0, 20]\ntorque_nm: [0, 600]\nbias_front: [0.3, 0.5]\n"
    )
    assert main(["build-table", "--grid", str(grid), "--out", str(tmp_path / "x.npz"), "--workers", "1", "--no-progress"]) == 2
    assert "strictly increasing" in capsys.readouterr().err
    grid.write_text("axes: excitation\nmu: [0.5, 1.0]\nspeed_kmh: [50]\nsteer_deg: [0, 20]\ntorque_nm: [0, 600]\n"
                    "bias_front: [0.3, 0.5]\nbeta0_step_deg: 4\nr0_step_degps: 12\n")
    out = tmp_path / "x.npz"
    assert main(["build-table", "--grid", str(grid), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert "wrote" in capsys.readouterr().out
    t = load_table(out)
    assert t.masks.shape == (2, 1, 2, 2, 2, 11, 11)
    assert not (tmp_path / "x.npz.partial.jsonl").exists()
    meta = json.loads(json.dumps(t.settings))
    assert meta["grid"]["mu"] == [0.5, 1.0]
