"""Surface features that landmark definitions refer to: rays, sections, openings, thin parts.

Pure functions over vertex and face arrays (numpy/scipy only); :mod:`app.model.refine` builds
the landmark rules on them (tragion at the ear, zygion at the widest point, the eyelid margins
on an eye opening, nasion and glabella on the midline profile, ...).

- :func:`vertex_normals` -- area-weighted vertex normals.
- :func:`line_hits` -- every crossing of a straight line with the surface (Moller-Trumbore,
  all triangles at once).
- :func:`plane_section_points` -- points of the curve where a plane cuts the surface.
- :func:`boundary_loops` -- the open edges of a mesh grouped into connected loops (an eye
  opening, a mouth opening, the rim of a mask).
- :func:`slit_margins` -- an opening's boundary cut into its two margins (upper and lower
  lip, upper and lower lid) at its two farthest-apart points, the corners.
- :func:`thin_vertices` -- vertices whose surface has the opposite side within a given
  thickness (an ear, a lip, an eyelid), found from the normals of near vertices.
- :func:`edges` -- the unique undirected edges.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _edge_keys(faces) -> tuple[np.ndarray, int]:
    """Each triangle side as one integer ``low * n + high``, and ``n``."""
    f = np.asarray(faces, dtype=np.int64)
    n = int(f.max()) + 1 if f.size else 1
    e = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return e.min(axis=1) * n + e.max(axis=1), n


def edges(faces) -> np.ndarray:
    """The unique undirected edges ``(e, 2)`` (lower index first) of a triangle list."""
    keys, n = _edge_keys(faces)
    k = np.unique(keys)
    return np.stack([k // n, k % n], axis=1)


def vertex_normals(vertices, faces) -> np.ndarray:
    """Unit vertex normals, the area-weighted mean of the incident face normals.

    A vertex on no face (or only on degenerate ones) gets the zero vector.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    t = v[f]
    fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    length = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, length, out=np.zeros_like(vn), where=length > 0)


def triangle_edges(vertices, faces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(a, e1, e2)``: each triangle's first corner and its two edges from it, the part of
    :func:`line_hits` that depends on the mesh only (worth keeping for many lines)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    a = v[f[:, 0]]
    return a, v[f[:, 1]] - a, v[f[:, 2]] - a


def line_hits(vertices, faces, origin, direction, edges_of=None
              ) -> tuple[np.ndarray, np.ndarray]:
    """Where the line ``origin + s * direction`` (both ways) crosses the surface.

    ``edges_of``: :func:`triangle_edges` of the mesh, if already computed.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    origin, direction : (3,) float
        ``direction`` need not be a unit vector; ``s`` is in its units.

    Returns
    -------
    s : (k,) float
        Line parameters of the hits, sorted.
    triangles : (k,) int
        The triangle of each hit.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    a, e1, e2 = triangle_edges(vertices, faces) if edges_of is None else edges_of
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-300
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
    tv = o - a
    u = np.einsum("ij,ij->i", tv, p) * inv
    q = np.cross(tv, e1)
    w = (q @ d) * inv
    s = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1)
    tri = np.flatnonzero(hit)
    order = np.argsort(s[tri], kind="stable")
    return s[tri][order], tri[order]


def plane_section_points(vertices, faces, normal, offset, tolerance: float = 1e-9,
                         edge_list=None) -> np.ndarray:
    """Points of the curve where the plane ``normal . x = offset`` cuts the surface.

    Every edge whose ends lie strictly on both sides gives its crossing point, and every vertex
    within ``tolerance`` (relative to the mesh's size) of the plane is a point of the curve
    itself, so a plane through a row of vertices (a symmetric model's midline) gives the same
    curve as that plane moved by rounding noise.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    normal : (3,) float
        A unit vector.
    offset : float
    tolerance : float
    edge_list : (e, 2) int, optional
        :func:`edges` of ``faces``, if already known.

    Returns
    -------
    (k, 3) float
        Unordered points on the section (each edge once).
    """
    v = np.asarray(vertices, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64).reshape(3)
    sd = v @ n - float(offset)
    size = float(np.ptp(v, axis=0).max()) if len(v) else 0.0
    on = np.abs(sd) <= tolerance * max(size, 1e-300)
    e = edges(faces) if edge_list is None else np.asarray(edge_list, dtype=np.int64)
    si, sj = sd[e[:, 0]], sd[e[:, 1]]
    cross = (si * sj < 0) & ~on[e[:, 0]] & ~on[e[:, 1]]
    a, b = e[cross, 0], e[cross, 1]
    t = si[cross] / (si[cross] - sj[cross])
    points = v[a] + t[:, None] * (v[b] - v[a])
    used = np.zeros(len(v), dtype=bool)
    used[np.asarray(faces, dtype=np.int64).ravel()] = True
    return np.vstack([points, v[on & used]])


def boundary_loops(faces) -> list[np.ndarray]:
    """The mesh's open edges (used by one triangle only), grouped into connected loops.

    Returns
    -------
    list of (k,) int
        Vertex indices of each connected group of boundary edges (an opening), largest first.
        A non-manifold tangle of boundary edges stays one group.
    """
    keys, n = _edge_keys(faces)
    uniq, count = np.unique(keys, return_counts=True)
    single = uniq[count == 1]
    if len(single) == 0:
        return []
    open_edges = np.stack([single // n, single % n], axis=1)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ids, inverse = np.unique(open_edges, return_inverse=True)
    inverse = inverse.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(inverse)), (inverse[:, 0], inverse[:, 1])),
                       shape=(len(ids), len(ids)))
    n, label = connected_components(graph, directed=False)
    loops = [ids[label == k] for k in range(n)]
    return sorted(loops, key=len, reverse=True)


def _boundary_cycle(faces, loop: np.ndarray) -> np.ndarray | None:
    """The vertices of one boundary loop in the order its open edges join them, or ``None``
    when the loop is not a single simple cycle (a non-manifold tangle)."""
    keys, n = _edge_keys(faces)
    uniq, count = np.unique(keys, return_counts=True)
    single = uniq[count == 1]
    a, b = single // n, single % n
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


def slit_margins(vertices, faces, loop) -> tuple[np.ndarray, np.ndarray] | None:
    """The two margins of an opening: its boundary loop split at the corners.

    The corners are the loop's two vertices farthest apart (the ends of a lip or lid slit);
    both margins include them, so a corner is on both sides. Returns ``None`` when the loop is
    not a simple cycle.
    """
    v = np.asarray(vertices, dtype=np.float64)
    cycle = _boundary_cycle(faces, np.asarray(loop, dtype=np.int64))
    if cycle is None:
        return None
    p = v[cycle]
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=2)
    i, j = sorted(np.unravel_index(int(np.argmax(d2)), d2.shape))
    if i == j:
        return None
    return cycle[i:j + 1], np.concatenate([cycle[j:], cycle[:i + 1]])


def thin_vertices(vertices, normals, candidates, thickness: float,
                  max_partners: int = 500) -> np.ndarray:
    """Which of ``candidates`` lie on a thin part of the surface (an ear, a lip, an eyelid).

    A vertex is thin when another candidate within ``thickness`` faces the opposite way
    (normals more than 120 degrees apart) and each lies behind the other's surface: the two
    sides of a plate. Normals must be consistently oriented (outwards or inwards, either).

    Parameters
    ----------
    vertices, normals : (n, 3) float
    candidates : (k,) int
        Vertex indices to test (e.g. those near a landmark); both sides of a plate must be
        among them.
    thickness : float
    max_partners : int
        The opposite side is looked for among an even subsample of at most this many
        candidates, as long as the subsample stays denser than half the thickness (keeps dense
        meshes fast; the far side of a plate is still sampled).

    Returns
    -------
    (k,) bool
    """
    v = np.asarray(vertices, dtype=np.float64)
    vn = np.asarray(normals, dtype=np.float64)
    idx = np.asarray(candidates, dtype=np.int64)
    out = np.zeros(len(idx), dtype=bool)
    if len(idx) < 2:
        return out
    tree = cKDTree(v[idx])
    step = max(1, -(-len(idx) // max_partners))
    if step > 1:
        spacing = float(np.median(tree.query(v[idx], k=2)[0][:, 1]))
        step = max(1, min(step, int(0.5 * thickness / max(spacing, 1e-300))))
    partners = idx[::step]
    pairs = tree.sparse_distance_matrix(cKDTree(v[partners]), thickness, output_type="ndarray")
    if len(pairs) == 0:
        return out
    k = pairs["i"]
    a, b = idx[k], partners[pairs["j"]]
    na, nb = vn[a], vn[b]
    opposite = np.einsum("ij,ij->i", na, nb) < -0.5  # most pairs are on one side: drop them
    k, a, b, na, nb = k[opposite], a[opposite], b[opposite], na[opposite], nb[opposite]
    d = v[b] - v[a]
    behind = (np.einsum("ij,ij->i", na, d) < 0) & (np.einsum("ij,ij->i", nb, d) > 0)
    out[k[behind]] = True
    return out
