"""Triangle-mesh geometry in one place: normals, edges, boundaries, closest points.

Pure functions over vertex and face arrays (numpy/scipy only). :class:`app.core.mesh.TriMesh`
caches their results on the mesh (``mesh.vertex_normals``, ``mesh.edges``, ...); everything
that needs them for a mesh asks the mesh, and array code calls these functions.

- :func:`face_normals`, :func:`vertex_normals` -- triangle and area-weighted vertex normals.
- :func:`folded_faces` -- triangles a deformation turned over (normal past 90 degrees).
- :func:`triangle_edges` -- each triangle's first corner and its two edges from it.
- :func:`edges`, :func:`boundary_edges` -- the unique undirected edges, and those on one
  triangle only (the open border).
- :func:`boundary_loops`, :func:`boundary_cycle` -- the open edges grouped into connected
  loops, and one loop's vertices in order.
- :func:`vertex_faces`, :func:`faces_around`, :func:`longest_edge` -- vertex-to-triangle
  adjacency and the longest triangle side.
- :func:`closest_points_on_triangles` -- the closest point of a triangle to a point.
- :class:`SurfaceIndex`, :func:`closest_points`, :func:`snap_points` -- closest points on the
  surface: exact, or among the triangles around the nearest vertices (faster, for proposals).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from app.deform._arrays import unique

#: Nearest vertices whose triangles :func:`snap_points` searches.
SNAP_NEIGHBOURS = 24


def _vertices(vertices, what: str = "vertices") -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"{what} must have shape (n, 3), got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{what} must be finite")
    return v


def _faces(faces, n_vertices: int | None = None) -> np.ndarray:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3), got {f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must be integers, got {f.dtype}")
    f = f.astype(np.int64, copy=False)
    if f.size and (f.min() < 0 or (n_vertices is not None and f.max() >= n_vertices)):
        raise ValueError(f"faces refer to vertices outside 0..{(n_vertices or 0) - 1}")
    return f


def _mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    v = _vertices(vertices)
    return v, _faces(faces, len(v))


# --- normals ----------------------------------------------------------------------------------


def face_normals(vertices, faces, unit: bool = True) -> np.ndarray:
    """The normal of each triangle, ``(b - a) x (c - a)``.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    unit : bool
        Unit vectors (a degenerate triangle keeps the zero vector); otherwise the cross
        products, whose length is twice the triangle's area.

    Returns
    -------
    (m, 3) float
    """
    v, f = _mesh(vertices, faces)
    t = v[f]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    if not unit:
        return n
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)


def folded_faces(neutral, deformed, faces, among=None, median_area=None) -> np.ndarray:
    """Triangles whose normal turns by more than 90 degrees from ``neutral`` to ``deformed``,
    as a bool mask ``(m,)``; degenerate neutral triangles (area below 1e-9 of the median) are
    never folded.

    ``among`` (indices): only these triangles can be folded (those with a moved corner: an
    unmoved triangle keeps its normal), so only they are tested; ``median_area``: the median
    of the neutral's ``|n0|`` (twice the areas), when the caller has it cached. Both leave the
    answer as it is and make it cost in proportion to the moved triangles.
    """
    if among is None:
        n0 = face_normals(neutral, faces, unit=False)
        n1 = face_normals(deformed, faces, unit=False)
        area = np.linalg.norm(n0, axis=1)
        ok = area > 1e-9 * (np.median(area) if len(area) else 0.0)
        return ok & ((n0 * n1).sum(axis=1) < 0)
    f = np.asarray(faces)
    sel = np.asarray(among, dtype=np.int64)
    if median_area is None:
        area = np.linalg.norm(face_normals(neutral, f, unit=False), axis=1)
        median_area = float(np.median(area)) if len(area) else 0.0
    n0 = face_normals(neutral, f[sel], unit=False)
    n1 = face_normals(deformed, f[sel], unit=False)
    ok = np.linalg.norm(n0, axis=1) > 1e-9 * median_area
    out = np.zeros(len(f), dtype=bool)
    out[sel] = ok & ((n0 * n1).sum(axis=1) < 0)
    return out


def creased_faces(neutral, deformed, faces, among=None, median_area=None) -> np.ndarray:
    """Triangles where the surface folds over onto itself, as a bool mask ``(m,)``: those with
    a neighbour across an edge that faced about the same way in ``neutral`` (normals less
    than 60 degrees apart: not a sharp edge of the model, where the inner corner of the lips
    meets) and faces the opposite way in ``deformed`` (more than 90 degrees apart).

    Unlike :func:`folded_faces` a region turned as a whole (a lid rolled over the eye, a jaw
    swung open) is not creased: only a triangle turned against its own neighbours is.
    Degenerate triangles (area below 1e-9 of the median) take no part.

    ``among`` (sorted indices): only these triangles and the edges between them are looked
    at. Given every triangle with a moved corner and every triangle around those corners
    (two triangles that did not move keep their angle, so cannot crease), the answer is the
    same, at the cost of the moved part; ``median_area``: the median of the neutral's
    ``|n0|`` when the caller has it cached."""
    f = _faces(faces)
    out = np.zeros(len(f), dtype=bool)
    if not len(f):
        return out
    if among is not None:
        sel = np.asarray(among, dtype=np.int64)
        if median_area is None:
            median_area = float(np.median(np.linalg.norm(face_normals(neutral, f, False), axis=1)))
        out[sel] = creased_faces(neutral, deformed, f[sel], None, median_area)
        return out
    n0 = face_normals(neutral, f, unit=False)
    n1 = face_normals(deformed, f, unit=False)
    area = np.linalg.norm(n0, axis=1)
    ok = area > 1e-9 * (np.median(area) if median_area is None else median_area)
    keys, _ = _edge_keys(f)
    owner = np.tile(np.arange(len(f)), 3)
    order = np.argsort(keys, kind="stable")
    k, o = keys[order], owner[order]
    pair = np.flatnonzero(k[1:] == k[:-1])  # interior edges: consecutive equal keys
    a, b = o[pair], o[pair + 1]
    cos0 = (n0[a] * n0[b]).sum(axis=1) / np.maximum(area[a] * area[b], 1e-300)
    flipped = ok[a] & ok[b] & (cos0 > 0.5) & ((n1[a] * n1[b]).sum(axis=1) < 0)
    out[a[flipped]] = True
    out[b[flipped]] = True
    return out


def vertex_normals(vertices, faces, fallback=None) -> np.ndarray:
    """Unit vertex normals, the area-weighted mean of the incident face normals.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    fallback : (3,) float, optional
        The normal of a vertex on no face (or only on degenerate ones): the zero vector by
        default; a unit vector where the consumer needs unit normals everywhere (glTF).

    Returns
    -------
    (n, 3) float64
    """
    v, f = _mesh(vertices, faces)
    fn = face_normals(v, f, unit=False)  # length = 2 * area: the sum weights by area
    n = len(v)
    # One bincount over the corners, first corners of all faces, then second, then third: the
    # same order of additions as ``np.add.at`` corner by corner, so the same bits, but faster.
    corner = f.T.ravel()
    vn = np.empty_like(v)
    for axis in range(3):
        vn[:, axis] = np.bincount(corner, np.tile(fn[:, axis], 3), n)
    length = np.linalg.norm(vn, axis=1, keepdims=True)
    ok = length > 0
    if fallback is None:
        out = np.zeros_like(vn)
    else:
        out = np.tile(np.asarray(fallback, dtype=np.float64).reshape(3), (n, 1))
    np.divide(vn, length, out=out, where=ok)
    return out


def triangle_edges(vertices, faces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(a, e1, e2)``: each triangle's first corner and its two edges from it, ``(m, 3)``
    each (the part of a ray-triangle test that depends on the mesh only)."""
    v, f = _mesh(vertices, faces)
    a = v[f[:, 0]]
    return a, v[f[:, 1]] - a, v[f[:, 2]] - a


# --- edges and boundaries ---------------------------------------------------------------------


def _edge_keys(faces) -> tuple[np.ndarray, int]:
    """Each triangle side as one integer ``low * n + high``, and ``n``; sides in the order
    (0, 1) of all faces, then (1, 2), then (2, 0)."""
    f = _faces(faces)
    n = int(f.max()) + 1 if f.size else 1
    e = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return e.min(axis=1) * n + e.max(axis=1), n


def edges(faces) -> np.ndarray:
    """The unique undirected edges of a triangle list.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    (e, 2) int64
        Lower index first, sorted by the lower then the higher index.
    """
    keys, n = _edge_keys(faces)
    k = unique(keys)
    return np.stack([k // n, k % n], axis=1)


def boundary_edges(faces) -> np.ndarray:
    """The open edges, those of one triangle only, as :func:`edges` gives them ``(b, 2)``."""
    keys, n = _edge_keys(faces)
    uniq, count = np.unique(keys, return_counts=True)
    single = uniq[count == 1]
    return np.stack([single // n, single % n], axis=1)


def boundary_loops(faces) -> list[np.ndarray]:
    """The mesh's open edges (used by one triangle only), grouped into connected loops.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    list of (k,) int
        Vertex indices of each connected group of boundary edges (an opening), largest first.
        A non-manifold tangle of boundary edges stays one group.
    """
    open_edges = boundary_edges(faces)
    if len(open_edges) == 0:
        return []
    ids, inverse = np.unique(open_edges, return_inverse=True)
    inverse = inverse.reshape(-1, 2)
    graph = coo_matrix(
        (np.ones(len(inverse)), (inverse[:, 0], inverse[:, 1])), shape=(len(ids), len(ids))
    )
    n, label = connected_components(graph, directed=False)
    loops = [ids[label == k] for k in range(n)]
    return sorted(loops, key=len, reverse=True)


def boundary_cycle(faces, loop) -> np.ndarray | None:
    """The vertices of one boundary loop (of :func:`boundary_loops`) in the order its open
    edges join them, ``(k,) int``, or ``None`` when the loop is not a single simple cycle (a
    non-manifold tangle)."""
    loop = np.asarray(loop, dtype=np.int64)
    open_edges = boundary_edges(faces)
    a, b = open_edges[:, 0], open_edges[:, 1]
    inside = np.isin(a, loop) & np.isin(b, loop)
    a, b = a[inside], b[inside]
    if len(a) != len(loop) or len(loop) < 3:
        return None
    nbrs: dict[int, list[int]] = {}
    for u, v in zip(a.tolist(), b.tolist(), strict=True):
        nbrs.setdefault(u, []).append(v)
        nbrs.setdefault(v, []).append(u)
    if any(len(x) != 2 for x in nbrs.values()):
        return None
    order = [int(loop[0])]
    prev, cur = -1, int(loop[0])
    for _ in range(len(loop) - 1):
        nxt = nbrs[cur][0] if nbrs[cur][0] != prev else nbrs[cur][1]
        prev, cur = cur, nxt
        order.append(cur)
    if len(set(order)) != len(loop):
        return None
    return np.asarray(order, dtype=np.int64)


# --- adjacency --------------------------------------------------------------------------------


def vertex_faces(faces, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """The triangles around each vertex as CSR arrays ``(indptr, faces)``: those of vertex
    ``i`` are ``faces[indptr[i]:indptr[i + 1]]``, in increasing order.

    Parameters
    ----------
    faces : (m, 3) int
    n_vertices : int

    Returns
    -------
    indptr : (n_vertices + 1,) int64
    faces : (3 m,) int64
    """
    f = _faces(faces, n_vertices)
    corner_vertex = f.ravel()
    order = np.argsort(corner_vertex, kind="stable")
    indptr = np.zeros(n_vertices + 1, dtype=np.int64)
    np.cumsum(np.bincount(corner_vertex, minlength=n_vertices), out=indptr[1:])
    return indptr, order // 3


def faces_around(adjacency: tuple[np.ndarray, np.ndarray], vertices) -> np.ndarray:
    """The triangles around ``vertices`` (indices), concatenated in their order; a triangle
    around several of them comes once per vertex. ``adjacency`` is :func:`vertex_faces`."""
    indptr, faces = adjacency
    v = np.asarray(vertices, dtype=np.int64).ravel()
    counts = indptr[v + 1] - indptr[v]
    start = np.repeat(indptr[v] - np.cumsum(counts) + counts, counts)
    return faces[np.arange(int(counts.sum())) + start]


def longest_edge(vertices, faces) -> float:
    """The length of the longest triangle side (0 without triangles)."""
    v, f = _mesh(vertices, faces)
    tri = v[f]
    return float(np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), initial=0.0))


# --- closest points ---------------------------------------------------------------------------


def closest_points_on_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Barycentric coordinates of the closest point of each triangle to each query point.

    Vectorised form of the region test in Ericson, *Real-Time Collision Detection*, 5.1.5:
    the closest point is a vertex, a point on an edge or an interior point, decided from the
    signs of a few dot products. Degenerate triangles get a vertex or edge answer.

    Parameters
    ----------
    p, a, b, c : (n, 3) float
        Query points and the corners of the triangle paired with each.

    Returns
    -------
    (n, 3) float
        Weights of ``a``, ``b``, ``c``; non-negative, summing to 1.
    """
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    def ratio(num, den):
        # Only read where the region test picked this case, which keeps den > 0 there.
        return num / np.where(den == 0, 1.0, den)

    n = len(p)
    bary = np.empty((n, 3))
    # Interior first, then overwrite with the regions Ericson tests earlier, so that the
    # earliest matching test wins just as in his sequence of early returns.
    denom = va + vb + vc
    v, w = ratio(vb, denom), ratio(vc, denom)
    bary[:] = np.column_stack([1.0 - v - w, v, w])
    cases = [
        # edge bc
        (
            (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
            lambda m: _edge(m, ratio((d4 - d3)[m], (d4 - d3)[m] + (d5 - d6)[m]), 1, 2),
        ),
        # edge ac
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), lambda m: _edge(m, ratio(d2[m], d2[m] - d6[m]), 0, 2)),
        # vertex c
        ((d6 >= 0) & (d5 <= d6), lambda m: _corner(m, 2)),
        # edge ab
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), lambda m: _edge(m, ratio(d1[m], d1[m] - d3[m]), 0, 1)),
        # vertex b
        ((d3 >= 0) & (d4 <= d3), lambda m: _corner(m, 1)),
        # vertex a
        ((d1 <= 0) & (d2 <= 0), lambda m: _corner(m, 0)),
    ]
    for mask, weights in cases:
        if mask.any():
            bary[mask] = weights(mask)
    # Rounding can leave -1e-17 or a sum of 1 - 1e-16; clean it so stored values validate.
    np.clip(bary, 0.0, 1.0, out=bary)
    bary /= bary.sum(axis=1, keepdims=True)
    return bary


def _corner(mask: np.ndarray, k: int) -> np.ndarray:
    out = np.zeros((int(mask.sum()), 3))
    out[:, k] = 1.0
    return out


def _edge(mask: np.ndarray, t: np.ndarray, i: int, j: int) -> np.ndarray:
    """Weights of the point ``(1 - t) * corner_i + t * corner_j``."""
    out = np.zeros((int(mask.sum()), 3))
    out[:, i] = 1.0 - t
    out[:, j] = t
    return out


@dataclass(frozen=True, eq=False)
class SurfaceIndex:
    """What closest-point queries on one mesh need, built once (:func:`surface_index`).

    Attributes
    ----------
    vertex_tree : cKDTree
        Over all vertices.
    surface_tree : cKDTree
        Over the vertices on some face (``vertex_tree`` itself when all are).
    tree_to_vertex : (k,) int or None
        Vertex index of each point of ``surface_tree``; ``None`` when it is ``vertex_tree``.
    adjacency : tuple of (n + 1,) int and (3 m,) int
        :func:`vertex_faces`.
    max_edge : float
        :func:`longest_edge`.
    """

    vertex_tree: cKDTree
    surface_tree: cKDTree
    tree_to_vertex: np.ndarray | None
    adjacency: tuple[np.ndarray, np.ndarray]
    max_edge: float


def surface_index(
    vertices, faces, tree: cKDTree | None = None, adjacency=None, max_edge: float | None = None
) -> SurfaceIndex:
    """The :class:`SurfaceIndex` of a mesh; ``tree`` (a KD-tree over all ``vertices``),
    ``adjacency`` (:func:`vertex_faces`) and ``max_edge`` (:func:`longest_edge`) are reused
    when given."""
    v, f = _mesh(vertices, faces)
    tree = cKDTree(v) if tree is None else tree
    used = unique(f)
    # The KD-tree over all vertices serves when every vertex is on a face; a stray vertex must
    # not be taken for the nearest surface point.
    if len(used) == len(v):
        surface_tree, tree_to_vertex = tree, None
    else:
        surface_tree, tree_to_vertex = cKDTree(v[used]), used
    return SurfaceIndex(
        tree,
        surface_tree,
        tree_to_vertex,
        vertex_faces(f, len(v)) if adjacency is None else adjacency,
        longest_edge(v, f) if max_edge is None else float(max_edge),
    )


def _nearest_of_pairs(vertices, faces, q, qid, tid):
    """For (query, triangle) pairs sorted by query, the closest point of each query's nearest
    triangle (ties to the lowest triangle index): ``(rows, points, bary)`` with ``rows`` the
    indices of the winning pairs."""
    corners = vertices[faces[tid]]
    bary = closest_points_on_triangles(q[qid], corners[:, 0], corners[:, 1], corners[:, 2])
    closest = np.einsum("kc,kcx->kx", bary, corners)
    dist2 = np.sum((closest - q[qid]) ** 2, axis=1)
    order = np.lexsort((tid, dist2, qid))
    first = order[np.flatnonzero(np.r_[True, np.diff(qid[order]) != 0])]
    return first, closest, bary


def _queries(points) -> np.ndarray:
    q = np.asarray(points, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 3:
        raise ValueError(f"points must have shape (k, 3), got {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError("points must be finite")
    return q


def _empty_answer() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.empty((0, 3)), np.empty(0, dtype=np.int64), np.empty((0, 3))


def closest_points(
    vertices, faces, points, index: SurfaceIndex | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact closest point on the triangle surface to each query point.

    Candidate triangles come from a KD-tree over the surface's vertices: if the nearest vertex
    is at distance ``d``, the closest surface point is no farther, so its triangle has a vertex
    within ``d + L`` (``L`` the longest edge) and only faces around those vertices are tested.
    The answer is exact, not an approximation by vertices.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        At least one triangle.
    points : (k, 3) float
        Query points.
    index : SurfaceIndex, optional
        :func:`surface_index` of the mesh, if already built (``TriMesh.surface_index``).

    Returns
    -------
    points : (k, 3) float
        The closest surface points.
    triangles : (k,) int
        Their triangles; among equally close triangles the lowest index.
    barycentric : (k, 3) float
        Their weights of the triangle's corners.

    Raises
    ------
    ValueError
        If ``points`` is not a finite (k, 3) array.
    """
    q = _queries(points)
    if len(q) == 0:
        return _empty_answer()
    v, f = (vertices, faces) if index is not None else _mesh(vertices, faces)
    index = surface_index(v, f) if index is None else index
    nearest, _ = index.surface_tree.query(q)
    radius = nearest + index.max_edge
    radius = radius * (1 + 1e-9) + 1e-12  # rounding must not lose the triangle at the limit
    near = index.surface_tree.query_ball_point(q, radius)

    # Flatten (query, vertex) pairs, expand each vertex to its faces through the CSR arrays,
    # and keep each (query, face) pair once.
    counts = np.fromiter((len(x) for x in near), dtype=np.int64, count=len(q))
    flat_q = np.repeat(np.arange(len(q)), counts)
    flat_v = np.concatenate([np.asarray(x, dtype=np.int64) for x in near])
    if index.tree_to_vertex is not None:
        flat_v = index.tree_to_vertex[flat_v]
    indptr, corner_faces = index.adjacency
    n_faces_at = indptr[flat_v + 1] - indptr[flat_v]
    pair_q = np.repeat(flat_q, n_faces_at)
    offsets = np.arange(len(pair_q)) - np.repeat(np.cumsum(n_faces_at) - n_faces_at, n_faces_at)
    pair_t = corner_faces[np.repeat(indptr[flat_v], n_faces_at) + offsets]
    m = len(f)
    key = unique(pair_q * m + pair_t)
    qid, tid = key // m, key % m
    first, closest, bary = _nearest_of_pairs(v, f, q, qid, tid)
    return closest[first], tid[first], bary[first]


def snap_points(
    vertices, faces, points, index: SurfaceIndex | None = None, neighbours: int = SNAP_NEIGHBOURS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest surface points, searched among the triangles around the nearest vertices.

    :func:`closest_points` is exact but searches a ball as wide as the mesh's longest edge,
    which on a scan with a few long edges (a cut neck) costs hundreds of milliseconds for a
    landmark set. This searches the triangles of the ``neighbours`` nearest vertices only: the
    same answer except where a triangle far larger than its neighbours is the closest. A query
    whose nearest vertices are on no face (stray vertices) gets the exact answer.

    Parameters and returns as :func:`closest_points`.
    """
    q = _queries(points)
    if len(q) == 0:
        return _empty_answer()
    v, f = (vertices, faces) if index is not None else _mesh(vertices, faces)
    index = surface_index(v, f) if index is None else index
    k = min(int(neighbours), len(v))
    _, near = index.vertex_tree.query(q, k=k)
    near = np.asarray(near).reshape(len(q), k)
    # Every (query, triangle around one of its nearest vertices) pair once, tested together.
    indptr, _ = index.adjacency
    counts = (indptr[near + 1] - indptr[near]).sum(axis=1)
    pair_q = np.repeat(np.arange(len(q)), counts)
    m = len(f)
    key = unique(pair_q * m + faces_around(index.adjacency, near.ravel()))
    qid, tid = key // m, key % m
    first, closest, bary = _nearest_of_pairs(v, f, q, qid, tid)
    out_p, out_t, out_b = (
        np.empty((len(q), 3)),
        np.empty(len(q), dtype=np.int64),
        np.empty((len(q), 3)),
    )
    found = np.zeros(len(q), dtype=bool)
    rows = qid[first]
    out_p[rows], out_t[rows], out_b[rows] = closest[first], tid[first], bary[first]
    found[rows] = True
    for i in np.flatnonzero(~found):  # only stray vertices nearby: the exact search answers
        p, t, b = closest_points(v, f, q[i : i + 1], index)
        out_p[i], out_t[i], out_b[i] = p[0], t[0], b[0]
    return out_p, out_t, out_b
