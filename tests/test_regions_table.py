"""Table file: round trip, strict validation (truncation, tampering, hash
mismatch) and the parameter hash (monitor.regions.table / params)."""

from __future__ import annotations

import dataclasses
import logging
import zipfile

import numpy as np
import pytest
from regions_synthetic import small_table

from monitor.errors import ConfigError, TableError
from monitor.regions.params import model_params_document, model_params_hash
from monitor.regions.table import (
    FORMAT_VERSION,
    INPUT_AXES,
    load_table,
    save_table,
)
from monitor.tires.config import TireConfig
from monitor.vehicle.params import DrivelineParams, VehicleParams


def test_round_trip(tmp_path):
    t = small_table()
    p = tmp_path / "t.npz"
    save_table(t, p)
    u = load_table(p, expected_params_hash=t.params_hash)
    assert np.array_equal(u.masks, t.masks)
    assert np.array_equal(u.status, t.status)
    np.testing.assert_array_equal(u.equilibrium, t.equilibrium)
    for n in INPUT_AXES:
        assert np.array_equal(u.axes[n], t.axes[n])
    assert u.params == t.params and u.settings == t.settings and u.builder_version == "test"
    assert np.array_equal(u.grid.beta_rad, t.grid.beta_rad)


def test_missing_file(tmp_path):
    with pytest.raises(TableError, match="not found"):
        load_table(tmp_path / "nope.npz")


@pytest.mark.parametrize("keep", [0.1, 0.5, 0.9, 0.999])
def test_truncated_file(tmp_path, keep):
    p = tmp_path / "t.npz"
    save_table(small_table(), p)
    data = p.read_bytes()
    p.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(TableError):
        load_table(p)


def test_not_a_table(tmp_path):
    p = tmp_path / "t.npz"
    np.savez(p, something=np.zeros(3))
    with pytest.raises(TableError, match="missing"):
        load_table(p)
    p.write_text("hello")
    with pytest.raises(TableError):
        load_table(p)


def test_tampered_region_is_detected(tmp_path):
    p = tmp_path / "t.npz"
    save_table(small_table(), p)
    with np.load(p) as z:
        entries = {k: z[k] for k in z.files}
    packed = entries["regions_packed"].copy()
    packed[len(packed) // 2] ^= 0x10  # one region node flipped
    entries["regions_packed"] = packed
    np.savez_compressed(p, **entries)
    with pytest.raises(TableError, match="content hash"):
        load_table(p)


def test_tampered_parameters_are_detected(tmp_path):
    """Editing the stored parameters and fixing the content hash still fails:
    the parameter hash no longer matches."""
    import json

    from monitor.regions import table as tmod

    p = tmp_path / "t.npz"
    save_table(small_table(), p)
    with np.load(p) as z:
        entries = {k: z[k] for k in z.files}
    meta = json.loads(str(entries["meta_json"][()]))
    meta["params"]["vehicle"]["mass_kg"] = 1500.0
    entries["meta_json"] = np.array(json.dumps(meta, sort_keys=True, separators=(",", ":")))
    entries["content_sha256"] = np.array(
        tmod._content_hash(entries, str(entries["format"][()]), int(entries["format_version"][()]), str(entries["meta_json"][()]))
    )
    np.savez_compressed(p, **entries)
    with pytest.raises(TableError, match="parameter hash"):
        load_table(p)


def test_flipped_byte_in_the_zip(tmp_path):
    p = tmp_path / "t.npz"
    save_table(small_table(), p)
    data = bytearray(p.read_bytes())
    with zipfile.ZipFile(p) as z:
        info = z.getinfo("regions_packed.npy")
    pos = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2
    data[pos] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(TableError):
        load_table(p)


def test_hash_mismatch_is_an_error_unless_allowed(tmp_path, caplog):
    t = small_table()
    p = tmp_path / "t.npz"
    save_table(t, p)
    with pytest.raises(TableError, match="other vehicle"):
        load_table(p, expected_params_hash="0" * 64)
    with caplog.at_level(logging.WARNING):
        u = load_table(p, expected_params_hash="0" * 64, allow_hash_mismatch=True)
    assert "allow_hash_mismatch" in caplog.text
    assert np.array_equal(u.masks, t.masks)


def test_inconsistent_table_is_refused(tmp_path):
    t = small_table()
    masks = t.masks.copy()
    masks[0, 1, 1, 1, 0, 10, 10] = True  # a region where no stable equilibrium exists
    bad = dataclasses.replace(t, masks=masks)
    with pytest.raises(TableError, match="without stable equilibrium"):
        save_table(bad, tmp_path / "t.npz")


def test_params_hash_tracks_every_parameter(tmp_path):
    v, d, tc = VehicleParams(), DrivelineParams(), TireConfig()
    h0 = model_params_hash(v, d, tc)
    assert model_params_hash(VehicleParams(), DrivelineParams(), TireConfig()) == h0
    assert model_params_hash(dataclasses.replace(v, mass_kg=1851.0), d, tc) != h0
    # the reflected engine inertia enters the front-axle spin inertia
    assert model_params_hash(v, dataclasses.replace(d, final_drive_ratio=3.5), tc) != h0
    assert model_params_hash(v, d, dataclasses.replace(tc, model="linear")) != h0


def test_params_hash_uses_tir_content_not_path(tmp_path):
    v, d = VehicleParams(), DrivelineParams()
    a = tmp_path / "a.tir"
    b = tmp_path / "sub" / "b.tir"
    b.parent.mkdir()
    a.write_text("[MODEL]\nFITTYP = 6\n")
    b.write_text("[MODEL]\nFITTYP = 6\n")
    ha = model_params_hash(v, d, TireConfig(tir_file_front="a.tir"), base_dir=tmp_path)
    hb = model_params_hash(v, d, TireConfig(tir_file_front="sub/b.tir"), base_dir=tmp_path)
    assert ha == hb
    b.write_text("[MODEL]\nFITTYP = 62\n")
    assert model_params_hash(v, d, TireConfig(tir_file_front="sub/b.tir"), base_dir=tmp_path) != ha
    assert "tir_file_front" not in model_params_document(v, d, TireConfig(tir_file_front="a.tir"), tmp_path)["tires"]
    with pytest.raises(ConfigError, match="tir_file_rear"):
        model_params_hash(v, d, TireConfig(tir_file_rear="missing.tir"), base_dir=tmp_path)


# --- format version 2: the stored node distance fields -----------------------


def _rewrite(p, entries, version):
    """Write ``entries`` back with a content hash valid for ``version``."""
    from monitor.regions import table as tmod

    entries["format_version"] = np.array(version, np.int64)
    entries["content_sha256"] = np.array(tmod._content_hash(entries, str(entries["format"][()]), version, str(entries["meta_json"][()])))
    np.savez_compressed(p, **entries)


def _entries(p):
    with np.load(p) as z:
        return {k: z[k] for k in z.files}


def test_node_distances_are_stored_and_equal_the_computed_ones(tmp_path):
    from monitor.regions.region import node_signed_distance_fixed

    t = small_table()
    p = tmp_path / "t.npz"
    save_table(t, p)
    assert "node_distance" in _entries(p)
    u = load_table(p)
    assert u.node_distance is not None and u.node_distance.dtype == np.int16
    np.testing.assert_array_equal(u.node_distance, node_signed_distance_fixed(t.masks, t.grid))
    assert ((u.node_distance >= 0) == u.masks).all()


def test_loaded_table_keeps_the_distances_only_and_makes_the_regions_on_read(tmp_path):
    """A loaded table holds the node distances alone (the lookup reads no
    region); ``masks``, read, are the stored regions, and a lookup's
    intersected region is the same as from the regions."""
    from monitor.regions.lookup import RegionLookup

    t = small_table()
    p = tmp_path / "t.npz"
    save_table(t, p)
    u = load_table(p)
    lk = RegionLookup(u)
    assert not u.masks_held
    mu, vx = 0.8, 15.0  # a cell without the condition that has no stable equilibrium
    region, res = lk.intersected_region(mu, vx, 0.01, 10.0, 0.5)
    assert not u.masks_held
    assert np.array_equal(u.masks, t.masks) and u.masks_held and u.masks is u.masks
    assert res.cell is not None and not res.mirrored
    sl = tuple(slice(lo, hi + 1) for lo, hi in res.cell)
    want = u.masks[sl].reshape(-1, *u.grid.shape).all(axis=0)
    assert want.any() and not want.all()
    assert np.array_equal(region.mask, want)
    assert np.array_equal(dataclasses.replace(u).masks, t.masks)


def test_distance_fields_store_the_all_outside_field_once(tmp_path):
    """The lookup's form of the distances (RegionTable.distance_fields): the
    fields of every condition, each condition without a region pointing at
    one shared all-outside field; the full array is let go, and expanded
    again on request it is the stored one, bit for bit."""
    from monitor.regions.lookup import RegionLookup
    from monitor.regions.region import FAR_OUTSIDE, SD_SCALE

    t = small_table()
    p = tmp_path / "t.npz"
    save_table(t, p)
    u = load_table(p)
    stored = u.node_distance.copy()
    far = -round(FAR_OUTSIDE * SD_SCALE)
    outside = (stored == far).all(axis=(-2, -1))  # conditions without a region: every node far outside
    assert outside.any() and not outside.all()  # the test needs both kinds of condition
    lk = RegionLookup(u)
    rows, fields = u.distance_fields()
    assert lk._fields is fields and u.node_distance is None
    assert fields.shape == (1 + int((~outside).sum()), *u.grid.shape) and fields.dtype == np.int16
    assert (fields[0] == far).all() and (rows[outside] == 0).all()
    assert sorted(rows[~outside].tolist()) == list(range(1, fields.shape[0]))  # each kept field once
    np.testing.assert_array_equal(u.node_distance_fixed(), stored)
    np.testing.assert_array_equal(u.masks, t.masks)
    save_table(u, tmp_path / "again.npz")  # a table in this form saves as before
    np.testing.assert_array_equal(load_table(tmp_path / "again.npz").node_distance, stored)


def test_distances_inside_a_condition_without_equilibrium_are_refused(tmp_path):
    """The regions are read as the distances' signs: a condition without a
    stable equilibrium whose distance field has an inside node is refused
    (with the regions and the content hash made to match)."""
    from monitor.regions.table import STATUS_NO_STABLE_EQUILIBRIUM

    t = small_table()
    p = tmp_path / "t.npz"
    save_table(t, p)
    entries = _entries(p)
    empty = np.argwhere(entries["status"] == STATUS_NO_STABLE_EQUILIBRIUM)
    if not empty.size:
        status = entries["status"].copy()
        status[(0,) * status.ndim] = STATUS_NO_STABLE_EQUILIBRIUM
        entries["status"] = status
        empty = np.argwhere(status == STATUS_NO_STABLE_EQUILIBRIUM)
    sd = entries["node_distance"].copy()
    sd[(*empty[0], 0, 0)] = 5
    entries["node_distance"] = sd
    masks = sd >= 0
    entries["regions_packed"] = np.packbits(masks.reshape(-1))
    _rewrite(p, entries, FORMAT_VERSION)
    with pytest.raises(TableError, match="without stable equilibrium has a non-empty region"):
        load_table(p)


def test_version_1_file_is_read_and_its_distances_computed(tmp_path, caplog):
    from monitor.cli.build_table import upgrade

    t = small_table()
    p = tmp_path / "v1.npz"
    save_table(t, p)
    stored = load_table(p).node_distance
    entries = _entries(p)
    del entries["node_distance"]
    _rewrite(p, entries, 1)
    with caplog.at_level(logging.INFO, logger="monitor.regions.table"):
        u = load_table(p)
    assert u.node_distance is None and "format version 1" in caplog.text
    np.testing.assert_array_equal(u.node_distance_fixed(), stored)
    out = tmp_path / "v2.npz"
    assert upgrade(p, out) == 0
    assert int(_entries(out)["format_version"]) == FORMAT_VERSION
    np.testing.assert_array_equal(load_table(out).node_distance, stored)


def test_version_2_without_node_distances_is_refused(tmp_path):
    p = tmp_path / "t.npz"
    save_table(small_table(), p)
    entries = _entries(p)
    del entries["node_distance"]
    np.savez_compressed(p, **entries)
    with pytest.raises(TableError, match="missing node_distance"):
        load_table(p)


def test_node_distances_that_contradict_the_regions_are_refused(tmp_path):
    """A distance field whose sign disagrees with a region (even with a
    recomputed content hash) would give the monitor a wrong margin: refused."""
    p = tmp_path / "t.npz"
    save_table(small_table(), p)
    entries = _entries(p)
    sd = entries["node_distance"].copy()
    inside = np.argwhere(sd >= 0)[0]
    sd[tuple(inside)] = -1
    entries["node_distance"] = sd
    _rewrite(p, entries, 2)
    with pytest.raises(TableError, match="disagree with the regions"):
        load_table(p)


def test_tampered_node_distance_is_detected_by_the_hash(tmp_path):
    p = tmp_path / "t.npz"
    save_table(small_table(), p)
    entries = _entries(p)
    sd = entries["node_distance"].copy()
    sd[sd > 0] += 1  # same signs, larger margins
    entries["node_distance"] = sd
    np.savez_compressed(p, **entries)
    with pytest.raises(TableError, match="content hash"):
        load_table(p)


def test_unknown_format_version_is_refused(tmp_path):
    p = tmp_path / "t.npz"
    save_table(small_table(), p)
    _rewrite(p, _entries(p), FORMAT_VERSION + 1)
    with pytest.raises(TableError, match=f"format version {FORMAT_VERSION + 1}"):
        load_table(p)


def test_state_scaling_round_trip_and_grid(tmp_path):
    """The state scaling is stored; a condition's grid is mu times the
    stored one with ``mu``, beta mu times and r mu v_ref / vx times with
    ``mu_speed``, the stored one itself with ``none`` (and in files without
    the key); an unknown scaling, or mu_speed without a reference speed, is
    refused."""
    p = tmp_path / "t.npz"
    for scaling, k_r in (("mu", 0.3), ("mu_speed", 0.3 * 15.0 / 20.0)):
        t = small_table(seed=1, state_scaling=scaling)
        save_table(t, p)
        back = load_table(p)
        assert back.state_scaling == scaling and back.state_reference_speed_mps == t.state_reference_speed_mps
        g = back.state_grid_at(0.3, 20.0)
        assert np.allclose(g.beta_rad, 0.3 * back.grid.beta_rad) and np.allclose(g.r_radps, k_r * back.grid.r_radps)
        assert g.beta_scale_rad == pytest.approx(0.3 * back.grid.beta_scale_rad)
        assert g.r_scale_radps == pytest.approx(k_r * back.grid.r_scale_radps)
        # condition (0, 1, ...): mu 0.3 at 20 m/s
        assert back.region((0, 1, 0, 0, 0)).grid.r_radps[-1] == pytest.approx(k_r * back.grid.r_radps[-1])
    # below the speed floor r scales as at the floor; the floor is stored
    floored = dataclasses.replace(t, state_speed_floor_mps=25.0)
    save_table(floored, p)
    back = load_table(p)
    assert back.state_speed_floor_mps == 25.0
    assert back.state_factors(0.3, 10.0) == pytest.approx(back.state_factors(0.3, 25.0))
    assert back.state_factors(0.3, 30.0)[1] == pytest.approx(0.3 * 15.0 / 30.0)
    plain = small_table(seed=1)
    save_table(plain, p)
    assert load_table(p).state_scaling == "none"
    assert np.array_equal(load_table(p).state_grid_at(0.3, 20.0).beta_rad, plain.grid.beta_rad)
    with pytest.raises(TableError, match="state scaling"):
        dataclasses.replace(t, state_scaling="speed").validate("t")
    with pytest.raises(TableError, match="state_reference_speed_mps"):
        dataclasses.replace(t, state_reference_speed_mps=0.0).validate("t")
