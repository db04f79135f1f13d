"""Coarse-to-fine refinement against brute force on known shapes
(monitor.regions.refine); the physics version is in test_regions_portrait."""

from __future__ import annotations

import numpy as np
import pytest

from monitor.regions.refine import RegionRefinement


def _run(truth: np.ndarray, stride: int) -> tuple[np.ndarray, int]:
    ref = RegionRefinement(truth.shape, stride)
    n = 0
    while not ref.done:
        bi, ri = ref.pending()
        assert not ref.simulated[bi, ri].any()  # never asks twice
        n += bi.size
        ref.receive(truth[bi, ri])
    return ref.result(), n


def _ellipse(shape, cx, cy, a, b, rot):
    B, R = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    x, y = B - cx, R - cy
    c, s = np.cos(rot), np.sin(rot)
    return ((c * x + s * y) / a) ** 2 + ((-s * x + c * y) / b) ** 2 < 1


@pytest.mark.parametrize("seed", range(10))
def test_refinement_equals_brute_force_on_blobs(seed):
    rng = np.random.default_rng(seed)
    shape = (41, 41)
    truth = _ellipse(shape, *rng.uniform(5, 35, 2), *rng.uniform(4, 25, 2), rng.uniform(0, np.pi))
    if seed % 2:  # a second blob, partly overlapping: non-convex
        truth |= _ellipse(shape, *rng.uniform(5, 35, 2), *rng.uniform(5, 15, 2), rng.uniform(0, np.pi))
    got, n = _run(truth, 4)
    assert np.array_equal(got, truth)
    assert n < 0.45 * truth.size  # it did save work


def test_stride_one_is_brute_force():
    rng = np.random.default_rng(0)
    truth = rng.random((13, 9)) < 0.5
    got, n = _run(truth, 1)
    assert np.array_equal(got, truth) and n == truth.size


def test_grid_not_a_multiple_of_the_stride():
    truth = _ellipse((23, 30), 11, 14, 7, 9, 0.3)
    got, _ = _run(truth, 4)
    assert np.array_equal(got, truth)


def test_uniform_grids_need_only_the_coarse_pass():
    for value in (True, False):
        truth = np.full((41, 41), value)
        got, n = _run(truth, 4)
        assert np.array_equal(got, truth) and n == 121


def test_thin_slot_through_coarse_nodes_is_resolved_exactly():
    """A slot two nodes wide reaching in from the edge: its boundary crosses
    many coarse cells through their edges, and cells that look uniform at
    their corners are reopened when a neighbour's refinement puts a
    disagreeing node on their edge."""
    truth = np.ones((41, 41), bool)
    truth[:27, 23:25] = False
    got, _ = _run(truth, 8)
    assert np.array_equal(got, truth)


def test_feature_missing_every_coarse_node_is_filled_over():
    """The documented limit: a feature inside one coarse cell that touches
    none of its simulated nodes takes the class of the cell."""
    truth = np.ones((41, 41), bool)
    truth[17:22, 18:23] = False  # strictly inside the coarse cell [16, 24] x [16, 24], holds node (20, 20)
    got, _ = _run(truth, 8)
    assert got.all()
    got4, _ = _run(truth, 4)  # a finer first pass sees it
    assert np.array_equal(got4, truth)


def test_seed_nodes_find_a_region_smaller_than_a_coarse_cell():
    truth = np.zeros((41, 41), bool)
    truth[9:12, 13:15] = True  # between coarse lines: invisible to the coarse pass alone
    assert not _run(truth, 4)[0].any()
    ref = RegionRefinement(truth.shape, 4, seeds=(np.array([10, 11]), np.array([13, 14])))
    while not ref.done:
        bi, ri = ref.pending()
        ref.receive(truth[bi, ri])
    assert np.array_equal(ref.result(), truth)
