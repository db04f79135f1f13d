"""Coarse-to-fine classification of an initial-state grid (refine only near the boundary).

The fine grid (n_beta x n_r nodes) is first classified on every
``stride``-th node (plus optional seed nodes, e.g. around the equilibrium);
the resulting coarse cells are the leaves of a quadtree.
Each round:

* a leaf whose closed rectangle contains simulated nodes of both classes
  (corners, or nodes that a neighbour's refinement put on its edges) is split
  at its midpoints, and the new nodes are requested;
* a leaf whose simulated nodes all agree stays; leaves of one grid spacing
  are final.

When no leaf needs splitting, every node that was not simulated takes the
class of the leaf holding it. The result is exact wherever the boundary
crosses a leaf's edges; a feature smaller than a coarse cell that touches
none of its simulated nodes is filled over (tests compare with brute force;
``stride = 1`` is brute force).

The state machine does not simulate: :meth:`RegionRefinement.pending` gives
node indices to classify and :meth:`RegionRefinement.receive` takes the
labels, so a caller can batch the requests of many conditions into one
integrator call.
"""

from __future__ import annotations

import numpy as np

UNKNOWN, UNSTABLE, STABLE = -1, 0, 1


def _axis_nodes(n: int, stride: int) -> np.ndarray:
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


class RegionRefinement:
    """Quadtree refinement of one condition's (beta0, r0) grid (module docstring)."""

    def __init__(self, shape: tuple[int, int], stride: int, seeds: tuple[np.ndarray, np.ndarray] | None = None):
        """seeds: extra (beta index, r index) nodes for the first pass, e.g.
        the nodes around the equilibrium, so that a region smaller than a
        coarse cell is not missed."""
        if stride < 1:
            raise ValueError("stride must be >= 1")
        self.shape = tuple(shape)
        nb, nr = self.shape
        self.labels = np.full(self.shape, UNKNOWN, np.int8)
        self.simulated = np.zeros(self.shape, bool)
        ab = _axis_nodes(nb, stride)
        ar = _axis_nodes(nr, stride)
        b0, r0 = np.meshgrid(ab[:-1], ar[:-1], indexing="ij")
        b1, r1 = np.meshgrid(ab[1:], ar[1:], indexing="ij")
        #: leaf rectangles (b0, b1, r0, r1), closed node-index ranges
        self.leaves = np.stack([b0.ravel(), b1.ravel(), r0.ravel(), r1.ravel()], axis=1).astype(np.intp)
        bi, ri = np.meshgrid(ab, ar, indexing="ij")
        nodes = np.stack([bi.ravel(), ri.ravel()], axis=1).astype(np.intp)
        if seeds is not None:
            sb = np.asarray(seeds[0], np.intp).ravel()
            sr = np.asarray(seeds[1], np.intp).ravel()
            okay = (sb >= 0) & (sb < nb) & (sr >= 0) & (sr < nr)
            nodes = np.unique(np.concatenate([nodes, np.stack([sb[okay], sr[okay]], axis=1)]), axis=0)
        self._pending = (nodes[:, 0].copy(), nodes[:, 1].copy())
        self.rounds = 0

    @property
    def done(self) -> bool:
        return self._pending[0].size == 0

    def pending(self) -> tuple[np.ndarray, np.ndarray]:
        """(beta index, r index) arrays of the nodes to classify next."""
        return self._pending

    def receive(self, stable: np.ndarray) -> None:
        """Labels (bool, True = stable) for the nodes of :meth:`pending`, in order."""
        bi, ri = self._pending
        stable = np.asarray(stable, bool)
        if stable.shape != bi.shape:
            raise ValueError(f"expected {bi.size} labels, got {stable.shape}")
        self.labels[bi, ri] = np.where(stable, STABLE, UNSTABLE)
        self.simulated[bi, ri] = True
        self.rounds += 1
        self._split()

    def _split(self) -> None:
        sim = self.simulated.astype(np.int32)
        stab = (self.labels == STABLE).astype(np.int32)
        S = np.zeros((self.shape[0] + 1, self.shape[1] + 1), np.int32)
        P = np.zeros_like(S)
        S[1:, 1:] = sim.cumsum(0).cumsum(1)
        P[1:, 1:] = stab.cumsum(0).cumsum(1)
        b0, b1, r0, r1 = self.leaves.T

        def rect(s):
            return s[b1 + 1, r1 + 1] - s[b0, r1 + 1] - s[b1 + 1, r0] + s[b0, r0]

        n_sim = rect(S)
        n_stab = rect(P)
        mixed = (n_stab > 0) & (n_stab < n_sim) & ((b1 - b0 > 1) | (r1 - r0 > 1))
        if not mixed.any():
            self._pending = (np.empty(0, np.intp), np.empty(0, np.intp))
            self._fill()
            return
        keep = self.leaves[~mixed]
        split = self.leaves[mixed]
        children = []
        new_nodes: list[tuple[int, int]] = []
        for cb0, cb1, cr0, cr1 in split:
            bs = [cb0, (cb0 + cb1) // 2, cb1] if cb1 - cb0 > 1 else [cb0, cb1]
            rs = [cr0, (cr0 + cr1) // 2, cr1] if cr1 - cr0 > 1 else [cr0, cr1]
            for i in range(len(bs) - 1):
                for j in range(len(rs) - 1):
                    children.append((bs[i], bs[i + 1], rs[j], rs[j + 1]))
            new_nodes.extend((b, r) for b in bs for r in rs)
        self.leaves = np.concatenate([keep, np.asarray(children, np.intp)])
        nodes = np.unique(np.asarray(new_nodes, np.intp), axis=0)
        todo = ~self.simulated[nodes[:, 0], nodes[:, 1]]
        nodes = nodes[todo]
        if nodes.size == 0:  # split leaves whose nodes were all simulated already: split again
            self._split()
            return
        self._pending = (nodes[:, 0].copy(), nodes[:, 1].copy())

    def _fill(self) -> None:
        """Give unsimulated nodes the (uniform) class of their leaf."""
        for b0, b1, r0, r1 in self.leaves:
            if b1 - b0 <= 1 and r1 - r0 <= 1:
                continue
            block = self.labels[b0:b1 + 1, r0:r1 + 1]
            sim = self.simulated[b0:b1 + 1, r0:r1 + 1]
            value = block[sim][0]
            block[~sim & (block == UNKNOWN)] = value

    def result(self) -> np.ndarray:
        """Stable mask (bool, shape ``self.shape``); only valid when done."""
        if not self.done:
            raise RuntimeError("refinement not finished")
        if (self.labels == UNKNOWN).any():
            raise RuntimeError("refinement left unknown nodes")
        return self.labels == STABLE
