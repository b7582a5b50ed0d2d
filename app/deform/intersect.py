"""Self-intersections of a triangle mesh, and the ones a deformation creates.

A broad phase over bounding spheres (a KD-tree on the triangles' centroids: a pair is a
candidate when the centres are closer than the two radii) and a vectorised narrow phase,
Moeller's interval test ("A fast triangle-triangle intersection test", 1997): each triangle
cuts the other's plane in a segment of the planes' common line, and two triangles meet when
the two segments overlap. Pairs that share a vertex (and so those that share an edge) are
never counted: they touch by construction. Coplanar pairs are not counted either (after a
warp they are a set of measure zero; a coplanar overlap already in the neutral is not the
clone's).

numpy/scipy only; ``DESIGN-DECISIONS.md`` ("Self-intersections") says why not a library.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from app.deform import _broadphase
from app.deform._arrays import unique

# Signed distances below this share of the pair's size count as on the plane.
_EPS = 1e-12


def _as_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError("vertices must be (n, 3) and faces (m, 3)")
    return v, f


def candidate_pairs(vertices, faces, among=None) -> np.ndarray:
    """Triangle pairs ``(k, 2)`` (``i < j``) whose bounding spheres meet, sharing no vertex.

    ``among``: a bool mask or indices of triangles; only pairs with at least one of them.

    The triangles are split into size classes (radii within a factor sqrt 2), one KD-tree each, so
    a few large triangles do not widen every query: two classes are queried against each
    other with the sum of their largest radii.
    """
    v, f = _as_mesh(vertices, faces)
    if len(f) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    tri = v[f]
    centre = tri.mean(axis=1)
    radius = np.linalg.norm(tri - centre[:, None], axis=2).max(axis=1)
    wanted = np.ones(len(f), dtype=bool)
    if among is not None:
        sel = np.asarray(among)
        wanted = np.zeros(len(f), dtype=bool)
        wanted[np.flatnonzero(sel) if sel.dtype == bool else sel.astype(np.int64)] = True
        if not wanted.any():
            return np.zeros((0, 2), dtype=np.int64)
    typical = max(float(np.median(radius)), 1e-300)
    size_class = np.floor(2.0 * np.log2(np.maximum(radius, typical) / typical)).astype(np.int64)
    classes = [
        c for c in (np.flatnonzero(size_class == k) for k in range(size_class.max() + 1)) if len(c)
    ]
    trees = [cKDTree(centre[c]) for c in classes]
    reach = [float(radius[c].max()) for c in classes]
    found = []
    for a, ca in enumerate(classes):
        for b in range(a, len(classes)):
            cb = classes[b]
            r = reach[a] + reach[b]
            if a == b and wanted[ca].all():
                p = trees[a].query_pairs(r, output_type="ndarray")
                if len(p):
                    found.append(ca[p])
                continue
            if a == b:  # only pairs with a wanted triangle: query from that side
                keep = wanted[ca]
                if keep.any():
                    sub = cKDTree(centre[ca[keep]])
                    m = sub.sparse_distance_matrix(trees[a], r, output_type="ndarray")
                    if len(m):
                        found.append(np.stack([ca[keep][m["i"]], ca[m["j"]]], axis=1))
                continue
            # queries from the wanted side only
            for left, right, tr in ((ca, cb, b), (cb, ca, a)):
                keep = wanted[left]
                if not keep.any():
                    continue
                sub = cKDTree(centre[left[keep]])
                m = sub.sparse_distance_matrix(trees[tr], r, output_type="ndarray")
                if len(m):
                    found.append(np.stack([left[keep][m["i"]], right[m["j"]]], axis=1))
    if not found:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = np.sort(np.concatenate(found), axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    key = np.sort(pairs[:, 0] * len(f) + pairs[:, 1])  # one int per pair, sorted: unique
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    pairs = np.stack([key // len(f), key % len(f)], axis=1)
    i, j = pairs[:, 0], pairs[:, 1]
    keep = (wanted[i] | wanted[j]) & (
        np.linalg.norm(centre[i] - centre[j], axis=1) <= radius[i] + radius[j]
    )
    pairs = pairs[keep]
    fa, fb = f[pairs[:, 0]], f[pairs[:, 1]]
    shared = (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
    return pairs[~shared].astype(np.int64)


def _interval(d: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where a triangle meets the other's plane, as an interval of the common line.

    ``d`` (k, 3): its corners' signed distances to the other plane (0 on it); ``p`` (k, 3):
    their positions along the line. The interval spans the crossings of the edges whose ends
    are on opposite sides and the corners on the plane.
    """
    lo = np.full(len(d), np.inf)
    hi = np.full(len(d), -np.inf)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        da, db = d[:, a], d[:, b]
        cross = da * db < 0
        with np.errstate(invalid="ignore", divide="ignore"):
            t = p[:, a] + (p[:, b] - p[:, a]) * da / (da - db)
        lo = np.where(cross, np.minimum(lo, t), lo)
        hi = np.where(cross, np.maximum(hi, t), hi)
    for a in range(3):
        on = d[:, a] == 0
        lo = np.where(on, np.minimum(lo, p[:, a]), lo)
        hi = np.where(on, np.maximum(hi, p[:, a]), hi)
    return lo, hi


def triangles_intersect(t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
    """Whether each pair of triangles meets, ``(k,)`` bool (``t1``, ``t2``: ``(k, 3, 3)``).

    Touching pairs (a corner on the other triangle, intervals that only share an end) do not
    count; nor do coplanar pairs.
    """
    t1 = np.asarray(t1, dtype=np.float64)
    t2 = np.asarray(t2, dtype=np.float64)
    k = len(t1)
    if k == 0:
        return np.zeros(0, dtype=bool)
    size = np.maximum(np.ptp(np.concatenate([t1, t2], axis=1), axis=1).max(axis=1), 1e-300)
    n1 = np.cross(t1[:, 1] - t1[:, 0], t1[:, 2] - t1[:, 0])
    n2 = np.cross(t2[:, 1] - t2[:, 0], t2[:, 2] - t2[:, 0])
    l1 = np.linalg.norm(n1, axis=1)
    l2 = np.linalg.norm(n2, axis=1)
    ok = (l1 > 0) & (l2 > 0)
    n1 = n1 / np.maximum(l1, 1e-300)[:, None]
    n2 = n2 / np.maximum(l2, 1e-300)[:, None]
    eps = _EPS * size[:, None] * 1e3
    d2 = np.einsum("kij,kj->ki", t2 - t1[:, :1], n1)  # t2's corners against t1's plane
    d1 = np.einsum("kij,kj->ki", t1 - t2[:, :1], n2)
    d2 = np.where(np.abs(d2) < eps, 0.0, d2)
    d1 = np.where(np.abs(d1) < eps, 0.0, d1)
    apart = ((d2 > 0).all(1) | (d2 < 0).all(1)) | ((d1 > 0).all(1) | (d1 < 0).all(1))
    coplanar = (d2 == 0).all(1) | (d1 == 0).all(1)
    line = np.cross(n1, n2)
    ln = np.linalg.norm(line, axis=1)
    parallel = ln < 1e-12
    line = line / np.maximum(ln, 1e-300)[:, None]
    p1 = np.einsum("kij,kj->ki", t1, line)
    p2 = np.einsum("kij,kj->ki", t2, line)
    lo1, hi1 = _interval(d1, p1)
    lo2, hi2 = _interval(d2, p2)
    overlap = np.minimum(hi1, hi2) - np.maximum(lo1, lo2)
    meets = overlap > _EPS * size * 1e3
    return ok & ~apart & ~coplanar & ~parallel & meets


def intersecting_pairs(vertices, faces, among=None, pairs=None) -> np.ndarray:
    """Pairs ``(k, 2)`` of triangles that cross each other (see :func:`candidate_pairs`)."""
    v, f = _as_mesh(vertices, faces)
    cand = candidate_pairs(v, f, among) if pairs is None else np.asarray(pairs, dtype=np.int64)
    if len(cand) == 0:
        return cand.reshape(0, 2)
    hit = np.zeros(len(cand), dtype=bool)
    chunk = 200_000
    for s in range(0, len(cand), chunk):
        c = cand[s : s + chunk]
        hit[s : s + chunk] = triangles_intersect(v[f[c[:, 0]]], v[f[c[:, 1]]])
    return cand[hit]


def _spheres(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding spheres of triangles ``f``: centres ``(k, 3)`` (corner means), radii ``(k,)``.

    Row by row the same arithmetic as :func:`candidate_pairs`, so the same bits on any subset.
    """
    tri = v[f]
    centre = tri.mean(axis=1)
    radius = np.linalg.norm(tri - centre[:, None], axis=2).max(axis=1)
    return centre, radius


class TriangleSpheres:
    """The triangles' bounding spheres of a mesh in one pose (its neutral), with a KD-tree per
    size class (radii within a factor sqrt 2, as in :func:`candidate_pairs`): built once per
    mesh, so that checking a deformation that moves a part of a large mesh
    (:func:`created_intersections` with ``index``) costs in proportion to the moved part.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    """

    def __init__(self, vertices, faces):
        v, f = _as_mesh(vertices, faces)
        centre, radius = _spheres(v, f)
        self._index(centre, radius)
        area = np.linalg.norm(_cross_of(v, f), axis=1)
        self.median_area = float(np.median(area)) if len(area) else 0.0

    @classmethod
    def of_spheres(cls, centre: np.ndarray, radius: np.ndarray) -> TriangleSpheres:
        """The index of given spheres (``median_area`` is then 0)."""
        out = cls.__new__(cls)
        out._index(centre, radius)
        out.median_area = 0.0
        return out

    def _index(self, centre: np.ndarray, radius: np.ndarray) -> None:
        self.centre, self.radius = centre, radius
        self.max_radius = float(radius.max()) if len(radius) else 0.0

    @cached_property
    def _trees(self) -> tuple[list, list, list]:
        """``(classes, trees, reach)``: the KD-trees per size class, built at the first
        :meth:`meeting` (the clone's checks need only the spheres)."""
        size_class = _size_classes(self.radius)
        order = np.argsort(size_class, kind="stable")
        bounds = np.searchsorted(size_class[order], unique(size_class), side="left")
        classes = np.split(order, bounds[1:]) if len(order) else []
        trees = [cKDTree(self.centre[c]) for c in classes]
        return classes, trees, [float(self.radius[c].max()) for c in classes]

    def meeting(self, centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Pairs ``(query, triangle)`` ``(k, 2)`` of query spheres and the index's spheres
        that meet (centres no farther apart than the sum of the radii)."""
        classes, trees, reaches = self._trees
        if len(centre) == 0 or not classes:
            return np.zeros((0, 2), dtype=np.int64)
        qclass = _size_classes(radius)
        found = []
        for k in np.unique(qclass):
            rows = np.flatnonzero(qclass == k)
            sub = cKDTree(centre[rows])
            r_q = float(radius[rows].max())
            for cls, tree, reach in zip(classes, trees, reaches, strict=True):
                m = sub.sparse_distance_matrix(tree, r_q + reach, output_type="ndarray")
                if len(m):
                    q, j = rows[m["i"]], cls[m["j"]]
                    ok = np.linalg.norm(centre[q] - self.centre[j], axis=1) <= (
                        radius[q] + self.radius[j]
                    )
                    found.append(np.stack([q[ok], j[ok]], axis=1))
        if not found:
            return np.zeros((0, 2), dtype=np.int64)
        return np.concatenate(found).astype(np.int64)


def _size_classes(radius: np.ndarray) -> np.ndarray:
    typical = max(float(np.median(radius)), 1e-300) if len(radius) else 1.0
    return np.floor(2.0 * np.log2(np.maximum(radius, typical) / typical)).astype(np.int64)


def _cross_of(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    t = v[f]
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def moved_faces(neutral, deformed, faces) -> np.ndarray:
    """Indices of the triangles with a corner whose coordinates changed at all (exact)."""
    v0, f = _as_mesh(neutral, faces)
    v1, _ = _as_mesh(deformed, faces)
    d = v1 != v0
    mark = d[:, 0] | d[:, 1] | d[:, 2]  # column by column: faster than any(axis=1)
    if not mark.any():
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(mark[f[:, 0]] | mark[f[:, 1]] | mark[f[:, 2]])


def _pairs_near_moved(v1, f, wanted, changed, index: TriangleSpheres) -> np.ndarray:
    """:func:`candidate_pairs` ``(v1, f, wanted)`` from the index of the neutral pose:
    ``changed`` (sorted indices, a superset of ``wanted``'s) are the only triangles whose
    sphere differs from the index's. Every pair of triangles that cross is among the pairs
    returned, so :func:`intersecting_pairs` on them gives the same answer."""
    c_m, r_m = _spheres(v1, f[changed])
    is_wanted = wanted[changed]
    if not is_wanted.any():
        return np.zeros((0, 2), dtype=np.int64)
    # Every triangle that may meet a wanted one lies in the wanted ones' box, widened by the
    # largest wanted radius and the largest radius of any triangle: the pairs come from the
    # triangles (changed or not) in that box only, however far the other changes reach.
    c_w = c_m[is_wanted]
    reach = float(r_m[is_wanted].max()) + max(float(r_m.max()), index.max_radius)
    lo = c_w.min(axis=0) - reach
    hi = c_w.max(axis=0) + reach
    box = ((index.centre >= lo) & (index.centre <= hi)).all(axis=1)
    box[changed] = False
    near = np.flatnonzero(box)
    in_box = is_wanted | ((c_m >= lo) & (c_m <= hi)).all(axis=1)
    ids = np.concatenate([changed[in_box], near])
    centre = np.concatenate([c_m[in_box], index.centre[near]])
    radius = np.concatenate([r_m[in_box], index.radius[near]])
    local = _broadphase.grid_pairs(centre, radius, f[ids], wanted[ids])
    pairs = np.sort(ids[local], axis=1)
    key = unique(pairs[:, 0] * len(f) + pairs[:, 1])
    return np.stack([key // len(f), key % len(f)], axis=1)


def near_pairs(neutral, deformed, faces, among, index: TriangleSpheres) -> np.ndarray:
    """:func:`candidate_pairs` ``(deformed, faces, among)`` narrowed by the neutral's
    ``index``: a superset of the crossing pairs with a triangle of ``among`` (a bool mask of
    moved triangles), so :func:`intersecting_pairs` on them gives the same answer, found
    among the triangles near ``among`` only."""
    v0, f = _as_mesh(neutral, faces)
    v1, _ = _as_mesh(deformed, faces)
    wanted = np.asarray(among, dtype=bool)
    if not wanted.any():
        return np.zeros((0, 2), dtype=np.int64)
    # spheres from ``deformed`` for the moved triangles and the wanted ones (an unmoved
    # triangle's are the index's, bit for bit)
    changed = unique(np.concatenate([moved_faces(v0, v1, f), np.flatnonzero(wanted)]))
    return _pairs_near_moved(v1, f, wanted, changed, index)


def created_intersections(
    neutral,
    deformed,
    faces,
    moved_tolerance: float = 0.0,
    index: TriangleSpheres | None = None,
    where: np.ndarray | None = None,
) -> np.ndarray:
    """Triangles that cross another in ``deformed`` but did not cross it in ``neutral``.

    Only pairs with a triangle that moved (a corner displaced by more than
    ``moved_tolerance``) can be new, so only those are tested. Returns the sorted indices of
    the triangles in such new pairs.

    ``index``: :class:`TriangleSpheres` of ``neutral`` (cached by the mesh that owns it,
    :attr:`app.core.mesh.TriMesh.triangle_spheres`); with it the broad phase visits only the
    moved triangles and their neighbours instead of the whole mesh (the same answer).

    ``where`` (bool ``(m,)``): only pairs with a triangle there are tested, so the answer is
    every new pair's triangles for the pairs that touch ``where`` (those in ``where`` are
    the same as without it; the narrow phase costs only those pairs).
    """
    v0, f = _as_mesh(neutral, faces)
    v1, _ = _as_mesh(deformed, faces)
    if index is not None:
        changed = moved_faces(v0, v1, f)
        if len(changed) == 0:
            return np.zeros(0, dtype=np.int64)
        c = unique(f[changed])
        moved_vertex = np.zeros(len(v0), dtype=bool)
        moved_vertex[c] = np.linalg.norm(v1[c] - v0[c], axis=1) > moved_tolerance
        moved = np.zeros(len(f), dtype=bool)
        moved[changed] = moved_vertex[f[changed]].any(axis=1)
        if not moved.any():
            return np.zeros(0, dtype=np.int64)
        pairs = _pairs_near_moved(v1, f, moved, changed, index)
        if where is not None and len(pairs):
            pairs = pairs[np.asarray(where, dtype=bool)[pairs].any(axis=1)]
        now = intersecting_pairs(v1, f, pairs=pairs)
    else:
        moved_vertex = np.linalg.norm(v1 - v0, axis=1) > moved_tolerance
        moved = moved_vertex[f].any(axis=1)
        if not moved.any():
            return np.zeros(0, dtype=np.int64)
        now = intersecting_pairs(v1, f, among=moved)
    if len(now) == 0:
        return np.zeros(0, dtype=np.int64)
    before = triangles_intersect(v0[f[now[:, 0]]], v0[f[now[:, 1]]])
    return unique(now[~before])
