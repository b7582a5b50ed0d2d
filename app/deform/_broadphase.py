"""The broad phase of the self-intersection test on a uniform grid, compiled with numba.

Each triangle's bounding sphere is entered in every grid cell its bounding box touches; the
pairs are found cell by cell. :func:`app.deform.intersect.candidate_pairs` (KD-trees) is the
tested reference and the fallback without numba; the two give the same pairs (a test checks
it). The grid costs in proportion to the triangles given, where the trees' Python-side
bookkeeping of millions of neighbouring pairs did not.
"""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a pinned dependency
    numba = None  # type: ignore[assignment]


#: A grid cell's side in typical radii (on a surface, larger cells mean fewer entries to sort
#: and fewer pairs tried than cells of one diameter).
CELL = 5.0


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
def _pairs(starts, keys, owner, lo, dims, centre, radius, faces, wanted, out):
    """Pairs ``(a, b)`` (``a < b``, local indices) in a common cell with meeting spheres, at
    least one wanted, no shared corner, each written once: in the first cell (per axis the
    larger of the two lower cell bounds) that both boxes enter. Returns how many there are;
    when more than ``out`` holds, only the count is right (call again with room)."""
    n = 0
    cap = out.shape[0]
    for g in range(starts.shape[0] - 1):
        s, e = starts[g], starts[g + 1]
        key = keys[s]
        cx = key % dims[0]
        cy = (key // dims[0]) % dims[1]
        cz = key // (dims[0] * dims[1])
        for p in range(s, e):
            a = owner[p]
            for q in range(p + 1, e):
                b = owner[q]
                if not (wanted[a] or wanted[b]):
                    continue
                if max(lo[a, 0], lo[b, 0]) != cx or max(lo[a, 1], lo[b, 1]) != cy:
                    continue
                if max(lo[a, 2], lo[b, 2]) != cz:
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
                if n < cap:
                    out[n, 0] = min(a, b)
                    out[n, 1] = max(a, b)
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
    h = max(CELL * float(np.median(radius)), extent / 2e6, 1e-300)
    lo = np.floor((centre - radius[:, None] - origin) / h).astype(np.int64)
    hi = np.floor((centre + radius[:, None] - origin) / h).astype(np.int64)
    dims = hi.max(axis=0) + 1
    count = int(np.prod(hi - lo + 1, axis=1).sum())
    keys = np.empty(count, dtype=np.int64)
    owner = np.empty(count, dtype=np.int64)
    _fill(lo, hi, dims, keys, owner)
    order = np.argsort(keys)  # the order within a cell does not matter: pairs are sorted
    keys, owner = keys[order], owner[order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1], True]).astype(np.int64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    w = np.ascontiguousarray(wanted, dtype=np.bool_)
    c = np.ascontiguousarray(centre, dtype=np.float64)
    r = np.ascontiguousarray(radius, dtype=np.float64)
    out = np.empty((2 * t, 2), dtype=np.int64)  # room for most meshes' pairs in one pass
    n = _pairs(starts, keys, owner, lo, dims, c, r, f, w, out)
    if n > len(out):
        out = np.empty((n, 2), dtype=np.int64)
        _pairs(starts, keys, owner, lo, dims, c, r, f, w, out)
    key = np.sort(out[:n, 0] * t + out[:n, 1])  # each pair once (see _pairs)
    return np.stack([key // t, key % t], axis=1)
