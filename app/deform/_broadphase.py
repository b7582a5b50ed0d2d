"""The broad phase of the self-intersection test on a uniform grid, compiled with numba.

Each triangle's bounding sphere is entered in every grid cell its bounding box touches; the
pairs are found cell by cell. :func:`app.deform.intersect.candidate_pairs` (KD-trees) is the
tested reference and the fallback without numba; the two give the same pairs (a test checks
it). The grid costs in proportion to the triangles given, where the trees' Python-side
bookkeeping of millions of neighbouring pairs did not.
"""

from __future__ import annotations

import numpy as np

from app.deform._arrays import unique

try:
    import numba
except ImportError:  # pragma: no cover - numba is a pinned dependency
    numba = None  # type: ignore[assignment]


def _jit(fn):
    return numba.njit(cache=True, nogil=True)(fn) if numba is not None else fn


@_jit
def _fill(lo, hi, dims, keys, owner):
    """Cell keys of every (triangle, cell) entry, triangle by triangle."""
    k = 0
    for t in range(lo.shape[0]):
        for x in range(lo[t, 0], hi[t, 0] + 1):
            for y in range(lo[t, 1], hi[t, 1] + 1):
                for z in range(lo[t, 2], hi[t, 2] + 1):
                    keys[k] = x + dims[0] * (y + dims[1] * z)
                    owner[k] = t
                    k += 1


@_jit
def _pairs(starts, owner, centre, radius, faces, wanted, out, fill):
    """Pairs ``(a, b)`` (``a < b``, local indices) in a common cell with meeting spheres, at
    least one wanted, no shared corner; counts them (``fill`` False) or writes them."""
    n = 0
    for g in range(starts.shape[0] - 1):
        s, e = starts[g], starts[g + 1]
        for p in range(s, e):
            a = owner[p]
            for q in range(p + 1, e):
                b = owner[q]
                if not (wanted[a] or wanted[b]):
                    continue
                dx = centre[a, 0] - centre[b, 0]
                dy = centre[a, 1] - centre[b, 1]
                dz = centre[a, 2] - centre[b, 2]
                rr = radius[a] + radius[b]
                if dx * dx + dy * dy + dz * dz > rr * rr:
                    continue
                shared = False
                for i in range(3):
                    for j in range(3):
                        if faces[a, i] == faces[b, j]:
                            shared = True
                if shared:
                    continue
                if fill:
                    if a < b:
                        out[n, 0] = a
                        out[n, 1] = b
                    else:
                        out[n, 0] = b
                        out[n, 1] = a
                n += 1
    return n


def grid_pairs(centre: np.ndarray, radius: np.ndarray, faces: np.ndarray, wanted: np.ndarray):
    """Triangle pairs ``(k, 2)`` (local indices, ``i < j``, sorted, unique) whose bounding
    spheres meet, with a wanted one, sharing no corner.

    Parameters
    ----------
    centre : (t, 3) float, radius : (t,) float
        The triangles' bounding spheres.
    faces : (t, 3) int
        Their corners (vertex ids: pairs sharing one are left out).
    wanted : (t,) bool
    """
    t = len(centre)
    if t < 2:
        return np.zeros((0, 2), dtype=np.int64)
    origin = (centre - radius[:, None]).min(axis=0)
    extent = float(((centre + radius[:, None]).max(axis=0) - origin).max())
    # cells of twice the typical radius; coarser if the keys would not fit in 63 bits
    h = max(2.0 * float(np.median(radius)), extent / 2e6, 1e-300)
    lo = np.floor((centre - radius[:, None] - origin) / h).astype(np.int64)
    hi = np.floor((centre + radius[:, None] - origin) / h).astype(np.int64)
    dims = hi.max(axis=0) + 1
    count = int(np.prod(hi - lo + 1, axis=1).sum())
    keys = np.empty(count, dtype=np.int64)
    owner = np.empty(count, dtype=np.int64)
    _fill(lo, hi, dims, keys, owner)
    order = np.argsort(keys, kind="stable")
    keys, owner = keys[order], owner[order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1], True]).astype(np.int64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    w = np.ascontiguousarray(wanted, dtype=np.bool_)
    c = np.ascontiguousarray(centre, dtype=np.float64)
    r = np.ascontiguousarray(radius, dtype=np.float64)
    out = np.empty((0, 2), dtype=np.int64)
    n = _pairs(starts, owner, c, r, f, w, out, False)
    out = np.empty((n, 2), dtype=np.int64)
    _pairs(starts, owner, c, r, f, w, out, True)
    key = unique(out[:, 0] * t + out[:, 1])  # a pair in several cells comes once
    return np.stack([key // t, key % t], axis=1)
