"""Surface features that landmark definitions refer to: rays, sections, openings, thin parts.

Pure functions over vertex and face arrays (numpy/scipy only); :mod:`app.model.landmark_rules`
builds the landmark rules on them (tragion at the ear, zygion at the widest point, the eyelid
margins on an eye opening, nasion and glabella on the midline profile, ...). The mesh's own
structures (normals, edges, boundary loops) are in :mod:`app.deform.geometry`.

- :func:`line_hits` -- every crossing of a straight line with the surface (Moller-Trumbore,
  all triangles at once).
- :func:`plane_section_points` -- points of the curve where a plane cuts the surface.
- :func:`slit_margins` -- an opening's boundary cut into its two margins (upper and lower
  lip, upper and lower lid) at its two farthest-apart points, the corners.
- :func:`thin_vertices` -- vertices whose surface has the opposite side within a given
  thickness (an ear, a lip, an eyelid), found from the normals of near vertices.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from app.deform.geometry import boundary_cycle, edges, triangle_edges


def line_hits(vertices, faces, origin, direction, edges_of=None) -> tuple[np.ndarray, np.ndarray]:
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


def plane_section_points(
    vertices, faces, normal, offset, tolerance: float = 1e-9, edge_list=None
) -> np.ndarray:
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


def slit_margins(vertices, faces, loop) -> tuple[np.ndarray, np.ndarray] | None:
    """The two margins of an opening: its boundary loop split at the corners.

    The corners are the loop's two vertices farthest apart (the ends of a lip or lid slit);
    both margins include them, so a corner is on both sides. Returns ``None`` when the loop is
    not a simple cycle.
    """
    v = np.asarray(vertices, dtype=np.float64)
    cycle = boundary_cycle(faces, np.asarray(loop, dtype=np.int64))
    if cycle is None:
        return None
    p = v[cycle]
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=2)
    i, j = sorted(np.unravel_index(int(np.argmax(d2)), d2.shape))
    if i == j:
        return None
    return cycle[i : j + 1], np.concatenate([cycle[j:], cycle[: i + 1]])


def thin_vertices(
    vertices, normals, candidates, thickness: float, max_partners: int = 500
) -> np.ndarray:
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
