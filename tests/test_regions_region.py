"""Region representation: conservative membership, signed margins, point
reflection, distance transform (monitor.regions.region / distance)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from monitor.regions.distance import edt
from monitor.regions.region import FAR_OUTSIDE, SD_SCALE, Region, StateGrid, node_signed_distance, node_signed_distance_fixed


@pytest.fixture
def grid():
    return StateGrid(np.deg2rad(np.linspace(-20, 20, 41)), np.deg2rad(np.linspace(-60, 60, 41)))


def _ellipse(grid, a=0.6, b=0.4, cx=0.1, cy=-0.2):
    B, R = grid.mesh()
    u = B / grid.beta_scale_rad - cx
    v = R / grid.r_scale_radps - cy
    return (u / a) ** 2 + (v / b) ** 2 <= 1.0


def _random_mask(rng, grid, p=0.8):
    m = rng.random(grid.shape) < p
    return ndimage.binary_opening(m)


def test_default_scales_are_half_ranges(grid):
    assert grid.beta_scale_rad == pytest.approx(np.deg2rad(20))
    assert grid.r_scale_radps == pytest.approx(np.deg2rad(60))
    assert grid.spacing_normalized == pytest.approx((0.05, 0.05))


def test_grid_must_be_symmetric_and_uniform():
    with pytest.raises(ValueError):
        StateGrid(np.linspace(-0.1, 0.3, 5), np.linspace(-1, 1, 5))
    with pytest.raises(ValueError):
        StateGrid(np.array([-0.3, -0.1, 0.0, 0.1, 0.3]), np.linspace(-1, 1, 5))


def test_membership_exact_at_nodes(grid):
    rng = np.random.default_rng(1)
    reg = Region(grid, _random_mask(rng, grid))
    for i, j in rng.integers(0, 41, size=(300, 2)):
        assert reg.contains(grid.beta_rad[i], grid.r_radps[j]) == reg.mask[i, j]


def test_membership_between_nodes_needs_every_cell_node(grid):
    rng = np.random.default_rng(2)
    reg = Region(grid, _random_mask(rng, grid, 0.7))
    hb = grid.beta_rad[1] - grid.beta_rad[0]
    hr = grid.r_radps[1] - grid.r_radps[0]
    for _ in range(500):
        i, j = rng.integers(0, 40, size=2)
        fb, fr = rng.uniform(0.01, 0.99, size=2)
        b = grid.beta_rad[i] + fb * hb
        r = grid.r_radps[j] + fr * hr
        corners = reg.mask[i, j] and reg.mask[i + 1, j] and reg.mask[i, j + 1] and reg.mask[i + 1, j + 1]
        assert reg.contains(b, r) == corners
        # on a grid line only the two nodes of the edge count
        edge = reg.mask[i, j] and reg.mask[i + 1, j]
        assert reg.contains(b, grid.r_radps[j]) == edge


def test_outside_grid_and_nan_are_outside(grid):
    reg = Region(grid, np.ones(grid.shape, bool))
    assert reg.contains(0.0, 0.0)
    assert not reg.contains(np.deg2rad(20.5), 0.0)
    assert not reg.contains(0.0, -np.deg2rad(61))
    assert not reg.contains(np.nan, 0.0)
    assert reg.margin(np.deg2rad(25), 0.0) == -FAR_OUTSIDE


def test_vectorized_membership_matches_scalar(grid):
    rng = np.random.default_rng(3)
    reg = Region(grid, _random_mask(rng, grid))
    b = rng.uniform(-0.4, 0.4, 2000)
    r = rng.uniform(-1.1, 1.1, 2000)
    b[:50] = grid.beta_rad[rng.integers(0, 41, 50)]  # some on grid lines
    many = reg.contains_many(b, r)
    assert np.array_equal(many, [reg.contains(x, y) for x, y in zip(b, r)])


def test_margin_sign_matches_membership(grid):
    rng = np.random.default_rng(4)
    reg = Region(grid, _random_mask(rng, grid))
    for b, r in zip(rng.uniform(-0.36, 0.36, 1000), rng.uniform(-1.06, 1.06, 1000)):
        assert reg.contains(b, r) == (reg.margin(b, r) >= 0)


def test_node_distance_definition_by_brute_force(grid):
    """inside: max(dist to nearest outside node (grid padded by outside) - h, 0);
    outside: -(dist to nearest inside node)."""
    rng = np.random.default_rng(5)
    mask = _random_mask(rng, grid, 0.85)
    sd = node_signed_distance(mask, grid)
    hb, hr = grid.spacing_normalized
    ib, jr = np.meshgrid(np.arange(-1, 42), np.arange(-1, 42), indexing="ij")
    padded = np.zeros((43, 43), bool)
    padded[1:-1, 1:-1] = mask
    pts_out = np.stack([ib[~padded] * hb, jr[~padded] * hr], 1)
    pts_in = np.stack([ib[padded] * hb, jr[padded] * hr], 1)
    for i, j in rng.integers(0, 41, size=(200, 2)):
        p = np.array([i * hb, j * hr])
        if mask[i, j]:
            d = np.min(np.hypot(*(pts_out - p).T))
            assert sd[i, j] == pytest.approx(max(d - max(hb, hr), 0.0), abs=1e-6)
        else:
            d = np.min(np.hypot(*(pts_in - p).T))
            assert sd[i, j] == pytest.approx(-min(d, FAR_OUTSIDE), abs=1e-6)


def test_margin_of_a_disk_is_radius_minus_distance(grid):
    B, R = grid.mesh()
    rho = np.hypot(B / grid.beta_scale_rad, R / grid.r_scale_radps)
    reg = Region(grid, rho <= 0.5)
    # at the centre the distance to the first outside node is just above 0.5
    m0 = reg.margin(0.0, 0.0)
    assert 0.5 - 0.05 <= m0 + 0.05 <= 0.5 + 0.05
    # margin falls by the distance moved toward the edge (1-Lipschitz at grid resolution)
    m1 = reg.margin(0.2 * grid.beta_scale_rad, 0.0)
    assert m1 == pytest.approx(m0 - 0.2, abs=0.03)
    assert reg.margin(0.7 * grid.beta_scale_rad, 0.0) < 0


def test_fixed_point_distance_never_exceeds_float(grid):
    rng = np.random.default_rng(6)
    masks = np.stack([_random_mask(rng, grid) for _ in range(5)] + [np.zeros(grid.shape, bool)])
    sd = node_signed_distance(masks, grid)
    q = node_signed_distance_fixed(masks, grid)
    assert np.all(q / SD_SCALE <= sd + 1e-7)
    assert np.all((q >= 0) == masks)
    assert np.all(q[-1] == np.floor(-FAR_OUTSIDE * SD_SCALE))


def test_numba_edt_matches_scipy():
    rng = np.random.default_rng(7)
    feats = rng.random((20, 30, 17)) < 0.05
    feats[0] = False
    d = edt(feats, (0.05, 0.07))
    assert np.all(d[0] >= 1e14)
    for k in range(1, 20):
        if feats[k].any():
            ref = ndimage.distance_transform_edt(~feats[k], sampling=(0.05, 0.07))
            assert np.allclose(d[k], ref)


def test_point_reflection(grid):
    rng = np.random.default_rng(8)
    reg = Region(grid, _ellipse(grid))
    ref = reg.reflected()
    for b, r in zip(rng.uniform(-0.36, 0.36, 500), rng.uniform(-1.06, 1.06, 500)):
        assert ref.contains(b, r) == reg.contains(-b, -r)
        assert ref.margin(b, r) == pytest.approx(reg.margin(-b, -r), abs=1e-6)


def test_intersection_margin_is_min_of_margins_inside(grid):
    a = Region(grid, _ellipse(grid, 0.6, 0.4, 0.1, -0.2))
    b = Region(grid, _ellipse(grid, 0.5, 0.5, -0.1, 0.0))
    both = a.intersect(b)
    rng = np.random.default_rng(9)
    for x, y in zip(rng.uniform(-0.3, 0.3, 400), rng.uniform(-0.9, 0.9, 400)):
        assert both.contains(x, y) == (a.contains(x, y) and b.contains(x, y))
        if both.contains(x, y):
            assert both.margin(x, y) == pytest.approx(min(a.margin(x, y), b.margin(x, y)), abs=1e-6)


def test_area_fraction(grid):
    assert Region(grid, np.ones(grid.shape, bool)).area_fraction() == 1.0
    assert Region.empty(grid).area_fraction() == 0.0
    B, R = grid.mesh()
    half = Region(grid, B >= 0)
    assert half.area_fraction() == pytest.approx(0.5)
