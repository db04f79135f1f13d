"""Exact Euclidean distance transform of many small 2-D boolean grids
(Felzenszwalb & Huttenlocher 2012, separable lower envelope of parabolas),
compiled with numba; anisotropic node spacing. Used for the region margins
(monitor.regions.region): scipy.ndimage's transform is exact too but an order
of magnitude slower on 15,000 grids of 43 x 43 nodes."""

from __future__ import annotations

import numba
import numpy as np

import monitor.numba_cache  # noqa: F401  (numba's on-disk cache made process-safe before anything compiles)

_INF = 1e30


@numba.njit(cache=True)
def _dt1d(f, h, out, v, z):
    """Squared distance transform of one line: out[p] = min_q (h (p - q))^2 + f[q]."""
    n = f.size
    k = -1
    for q in range(n):
        if f[q] >= _INF:
            continue
        xq = q * h
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -_INF
            z[1] = _INF
            continue
        while True:
            xv = v[k] * h
            s = ((f[q] + xq * xq) - (f[v[k]] + xv * xv)) / (2.0 * (xq - xv))
            if s <= z[k]:
                k -= 1
                if k < 0:
                    break
            else:
                break
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -_INF
            z[1] = _INF
            continue
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = _INF
    if k < 0:
        for p in range(n):
            out[p] = _INF
        return
    j = 0
    for p in range(n):
        xp = p * h
        while z[j + 1] < xp:
            j += 1
        d = xp - v[j] * h
        out[p] = d * d + f[v[j]]


@numba.njit(cache=True)
def _edt_batch(features, hb, hr, out):
    """out[k] = Euclidean distance of every node of grid k to its nearest
    feature node (True in features[k]); 1e15 when grid k has none."""
    nk, nb, nr = features.shape
    m = max(nb, nr)
    f = np.empty(m)
    o = np.empty(m)
    v = np.empty(m, np.int64)
    z = np.empty(m + 1)
    tmp = np.empty((nb, nr))
    for k in range(nk):
        for i in range(nb):
            for j in range(nr):
                f[j] = 0.0 if features[k, i, j] else _INF
            _dt1d(f[:nr], hr, o[:nr], v, z)
            for j in range(nr):
                tmp[i, j] = o[j]
        for j in range(nr):
            for i in range(nb):
                f[i] = tmp[i, j]
            _dt1d(f[:nb], hb, o[:nb], v, z)
            for i in range(nb):
                out[k, i, j] = np.sqrt(o[i]) if o[i] < _INF else 1e15


def edt(features: np.ndarray, spacing: tuple[float, float]) -> np.ndarray:
    """Distance [units of spacing] from each node of each (..., nb, nr) grid to
    the nearest True node of the same grid (1e15 when the grid has none)."""
    features = np.ascontiguousarray(features, dtype=np.bool_)
    shape = features.shape
    flat = features.reshape(-1, *shape[-2:])
    out = np.empty(flat.shape)
    _edt_batch(flat, float(spacing[0]), float(spacing[1]), out)
    return out.reshape(shape)


@numba.njit(cache=True)
def _signed_batch(masks, hb, hr, far, scale, out):
    """Signed node distances of each region k (see monitor.regions.region):
    the grid is padded by one ring of outside nodes; inside nodes get
    max(d_out - max(hb, hr), 0), outside nodes -min(d_in, far). With
    scale > 0 the result is fixed point floor(sd * scale) (outside <= -1)."""
    nk, nb, nr = masks.shape
    pb, pr = nb + 2, nr + 2
    m = max(pb, pr)
    f = np.empty(m)
    o = np.empty(m)
    v = np.empty(m, np.int64)
    z = np.empty(m + 1)
    tmp = np.empty((pb, pr))
    d_out = np.empty((pb, pr))
    d_in = np.empty((pb, pr))
    hmax = max(hb, hr)
    for k in range(nk):
        for pass_ in range(2):
            # pass 0: distance to the nearest outside node; pass 1: to the nearest inside node
            for i in range(pb):
                for j in range(pr):
                    inner = 0 < i < pb - 1 and 0 < j < pr - 1
                    inside = inner and masks[k, i - 1, j - 1]
                    feature = (not inside) if pass_ == 0 else inside
                    f[j] = 0.0 if feature else _INF
                _dt1d(f[:pr], hr, o[:pr], v, z)
                for j in range(pr):
                    tmp[i, j] = o[j]
            dst = d_out if pass_ == 0 else d_in
            for j in range(pr):
                for i in range(pb):
                    f[i] = tmp[i, j]
                _dt1d(f[:pb], hb, o[:pb], v, z)
                for i in range(pb):
                    dst[i, j] = np.sqrt(o[i]) if o[i] < _INF else 1e15
        for i in range(nb):
            for j in range(nr):
                if masks[k, i, j]:
                    sd = max(d_out[i + 1, j + 1] - hmax, 0.0)
                else:
                    sd = -min(d_in[i + 1, j + 1], far)
                if scale > 0:
                    q = np.floor(sd * scale)
                    if sd < 0 and q > -1:
                        q = -1
                    q = min(max(q, -32768.0), 32767.0)
                    out[k, i, j] = q
                else:
                    out[k, i, j] = sd


def signed_distance(masks: np.ndarray, spacing: tuple[float, float], far: float, scale: float = 0.0) -> np.ndarray:
    """Signed node distances of (..., nb, nr) region masks: float32, or int16
    fixed point (floor(sd * scale)) when scale > 0."""
    masks = np.ascontiguousarray(masks, dtype=np.bool_)
    shape = masks.shape
    flat = masks.reshape(-1, *shape[-2:])
    out = np.empty(flat.shape, np.int16 if scale > 0 else np.float32)
    _signed_batch(flat, float(spacing[0]), float(spacing[1]), float(far), float(scale), out)
    return out.reshape(shape)
