"""Two sheets of a surface that a deformation presses through each other, pushed back to touch.

Across an opening (the lips, the lids) the surface is two sheets that nothing in the warp
ties: a clone that closes the mouth harder than its zones allow for, or lids that meet a
little early, presses one sheet through the other. :func:`separate_sheets` finds the
triangle pairs that cross in the result but not in the neutral
(:func:`app.deform.intersect.intersecting_pairs`), and for each corner of one that has gone
that has gone behind the other's plane (it was in front of it in the neutral, or on it, on the
side of its own triangle's centre: freshly cut closed lips) moves it back onto that plane, a
small margin on its side; the push is spread over the corner's
neighbours by a few rounds of averaging (the pushed corners held), so the sheets come back
as surfaces that touch rather than as spikes. It repeats until no new crossing is left or
the rounds run out. Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from app.deform._arrays import unique
from app.deform.geometry import edges, faces_around
from app.deform.intersect import (
    TriangleSpheres,
    intersecting_pairs,
    near_pairs,
    triangles_intersect,
)


def new_crossings(
    neutral,
    deformed,
    faces,
    moved: np.ndarray | None = None,
    index: TriangleSpheres | None = None,
) -> np.ndarray:
    """Pairs of triangles ``(k, 2)`` that cross in ``deformed`` and did not in ``neutral``
    (``moved``: a triangle mask; only pairs with a moved triangle are looked at).
    ``index``: the neutral's :class:`~app.deform.intersect.TriangleSpheres`; with it only
    the triangles near the moved ones are visited (the same pairs)."""
    f = np.asarray(faces, dtype=np.int64)
    v0 = np.asarray(neutral, dtype=np.float64)
    v1 = np.asarray(deformed, dtype=np.float64)
    if moved is None:
        moved = (v1 != v0).any(axis=1)[f].any(axis=1)
    if not moved.any():
        return np.zeros((0, 2), dtype=np.int64)
    cand = None if index is None else near_pairs(v0, v1, f, moved, index)
    now = intersecting_pairs(v1, f, among=moved, pairs=cand)
    if not len(now):
        return now.reshape(0, 2)
    before = triangles_intersect(v0[f[now[:, 0]]], v0[f[now[:, 1]]])
    return now[~before]


def _planes(points: np.ndarray, tri: np.ndarray):
    a = points[tri[:, 0]]
    n = np.cross(points[tri[:, 1]] - a, points[tri[:, 2]] - a)
    return a, n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]


def _pushes(neutral, x, faces, pairs, margin: float, size: float | None = None):
    """Per vertex, the push that brings it back in front of the triangle it crossed, where it
    was in the neutral (for a corner lying on that plane in the neutral, as the two lips of a
    freshly cut closed mouth do, the side its own triangle's centre was on; ``size``: the
    neutral's largest extent, when the caller has it)."""
    push = np.zeros_like(x)
    count = np.zeros(len(x))
    if size is None:
        size = float(np.ptp(neutral, axis=0).max()) if len(neutral) else 1.0
    for a_col, b_col in ((0, 1), (1, 0)):
        ta, tb = faces[pairs[:, a_col]], faces[pairs[:, b_col]]
        pb, nb = _planes(x, tb)
        pb0, nb0 = _planes(neutral, tb)
        centre = np.einsum("ij,ij->i", neutral[ta].mean(axis=1) - pb0, nb0)
        for k in range(3):
            vid = ta[:, k]
            d = np.einsum("ij,ij->i", x[vid] - pb, nb)
            d0 = np.einsum("ij,ij->i", neutral[vid] - pb0, nb0)
            # in front in the neutral (the sheets faced each other), or on the plane (a freshly
            # cut closed mouth: its triangle's centre says which side); a corner that was
            # behind the other triangle is not one of two facing sheets and is left alone
            on = np.abs(d0) <= 1e-9 * size
            side = np.where(on, np.sign(centre), np.where(d0 > 0, 1.0, 0.0))
            behind = (side != 0) & (side * d < margin)
            if not behind.any():
                continue
            step = (margin - side * d)[behind] * side[behind]
            np.add.at(push, vid[behind], step[:, None] * nb[behind])
            np.add.at(count, vid[behind], 1.0)
    hit = count > 0
    push[hit] /= count[hit][:, None]
    return push, hit


def _spread(push: np.ndarray, hit: np.ndarray, n: int, faces: np.ndarray, rounds: int, around=None):
    """The pushes carried onto the neighbours by ``rounds`` of averaging, pushed vertices
    held. ``around``: the triangles around each vertex
    (:func:`app.deform.geometry.vertex_faces`); with it only the triangles within ``rounds``
    rings of the pushed vertices are visited (the same bits: the same neighbours, summed in
    the same order)."""
    if rounds <= 0:
        return push
    if around is not None:
        reach = np.flatnonzero(hit)  # the vertices within ``rounds`` rings, all their triangles
        for _ in range(rounds):
            reach = unique(faces[faces_around(around, reach)])
        local = faces[unique(faces_around(around, reach))]
        ids = unique(local)
        inner = _spread(push[ids], hit[ids], len(ids), np.searchsorted(ids, local), rounds)
        out = push.copy()
        out[ids] = inner
        return out
    e = edges(faces)
    adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])))
    adj = adj.tocsr()[:n, :n] if adj.shape[0] >= n else sp.csr_matrix((n, n))
    deg = np.asarray(adj.sum(axis=1)).ravel()
    out = push.copy()
    for _ in range(rounds):
        avg = adj @ out / np.maximum(deg, 1.0)[:, None]
        out = np.where(hit[:, None], push, avg)
    return out


def separate_sheets(
    neutral,
    deformed,
    faces,
    margin: float = 0.0,
    rounds: int = 12,
    spread: int = 1,
    where: np.ndarray | None = None,
    index: TriangleSpheres | None = None,
    around=None,
) -> tuple[np.ndarray, int]:
    """``(vertices, crossing)``: ``deformed`` with the sheets it pressed through each other
    pushed back to touch (see the module docstring), and how many new crossing pairs there
    were before. ``margin``: how far in front of the other sheet a pushed corner is left
    (a length; default 0, on the plane, nudged by 1e-6 of the mesh's size). ``where``: a
    triangle mask; only pairs with a triangle in it are separated (default: every pair).
    ``index``: the neutral's :class:`~app.deform.intersect.TriangleSpheres`, so that only
    the surface near the moved triangles is visited (the same result); ``around``: the
    triangles around each vertex (:func:`app.deform.geometry.vertex_faces`), so that the
    pushes spread over the pushed vertices' surroundings only."""
    neutral = np.asarray(neutral, dtype=np.float64)
    x = np.asarray(deformed, dtype=np.float64).copy()
    f = np.asarray(faces, dtype=np.int64)
    size = float(np.ptp(neutral, axis=0).max()) if len(neutral) else 1.0
    margin = max(margin, 1e-6 * size)
    region = np.ones(len(f), dtype=bool) if where is None else np.asarray(where, dtype=bool)
    # only pairs with a moved triangle in the region: the others are not looked at
    moved = region & (x != neutral).any(axis=1)[f].any(axis=1)
    keep = (lambda p: p) if where is None else (lambda p: p[region[p].any(axis=1)])
    pairs = keep(new_crossings(neutral, x, f, moved, index))
    first = len(pairs)
    for _ in range(rounds):
        if not len(pairs):
            break
        push, hit = _pushes(neutral, x, f, pairs, margin, size)
        if not hit.any():  # edges crossing with every corner in front: push the pair apart
            for col in (0, 1):
                hit[f[pairs[:, col]].ravel()] = True
            _, nb = _planes(x, f[pairs[:, 1]])
            np.add.at(push, f[pairs[:, 0]].ravel(), np.repeat(margin * nb, 3, axis=0))
        step = _spread(push, hit, len(x), f, spread, around)
        x += step
        moved = region & (x != neutral).any(axis=1)[f].any(axis=1)
        if index is None:
            pairs = keep(new_crossings(neutral, x, f, moved, index))
            continue
        # Only pairs with a triangle this round moved can have changed: the others' crossings
        # are last round's. The same pairs, in the same order, as looking at every pair again.
        d = step != 0
        tv = d[:, 0] | d[:, 1] | d[:, 2]
        touched = tv[f[:, 0]] | tv[f[:, 1]] | tv[f[:, 2]]
        fresh = new_crossings(neutral, x, f, touched, index)
        fresh = fresh[moved[fresh].any(axis=1)]
        both = np.concatenate([pairs[~touched[pairs].any(axis=1)], fresh])
        pairs = keep(both[np.argsort(both[:, 0] * len(f) + both[:, 1], kind="stable")])
    return x, first
