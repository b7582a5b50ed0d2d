"""Cut an opening (an eye or mouth slit) into a closed surface along a groove.

Many characters are modelled with their eyes and mouth as closed grooves: the lids or lips are
one sheet of triangles. Zones then cannot part them: the jaw stretches the skin instead of
opening the mouth, and a blink folds the groove. Rigging practice is to split the surface
along the lip or lid line so the two sides move apart; this module does that without changing
the number or order of the faces, so landmarks stored as (triangle, barycentric) stay valid.

Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from app.deform.geometry import edges as _edges
from app.deform.geometry import vertex_normals


def relief(vertices: np.ndarray, faces: np.ndarray, rings: int = 2) -> np.ndarray:
    """Signed height of each vertex above its smoothed neighbourhood, along the normal,
    divided by the mean edge length: negative in grooves, positive on ridges."""
    edges = _edges(faces)
    n = len(vertices)
    adj = coo_matrix(
        (
            np.ones(2 * len(edges)),
            (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]]),
        ),
        shape=(n, n),
    ).tocsr()
    deg = np.asarray(adj.sum(axis=1)).ravel()
    deg[deg == 0] = 1.0
    smooth = vertices.copy()
    for _ in range(rings):
        smooth = (adj @ smooth) / deg[:, None]
    mean_edge = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1).mean()
    return np.einsum("ij,ij->i", vertices - smooth, vertex_normals(vertices, faces)) / mean_edge


def smooth_curve(points: np.ndarray, samples: int = 64) -> np.ndarray:
    """A smooth open curve through ``points`` (3+ points, in order): a centripetal
    Catmull-Rom spline with its end tangents taken from the end chords, sampled densely."""
    p = np.asarray(points, dtype=np.float64)
    ext = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    out = []
    per = max(samples // (len(p) - 1), 2)
    for i in range(1, len(ext) - 2):
        p0, p1, p2, p3 = ext[i - 1], ext[i], ext[i + 1], ext[i + 2]
        t = np.linspace(0.0, 1.0, per, endpoint=i == len(ext) - 3)[:, None]
        out.append(
            0.5
            * (
                2 * p1
                + (-p0 + p2) * t
                + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3
            )
        )
    return np.vstack(out)


def _distance_to_polyline(x: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point of ``x`` to a polyline, and the closest point on it."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("nkj,kj->nk", x[:, None, :] - a[None], ab) / np.maximum(
        np.einsum("kj,kj->k", ab, ab), 1e-300
    )
    t = np.clip(t, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    d = np.linalg.norm(x[:, None, :] - closest, axis=2)
    k = d.argmin(axis=1)
    return d[np.arange(len(x)), k], closest[np.arange(len(x)), k]


def groove_path(
    vertices: np.ndarray,
    faces: np.ndarray,
    waypoints: list[int],
    groove_weight: float = 2.0,
    guide: np.ndarray | None = None,
    snap: bool = True,
) -> np.ndarray:
    """Vertex ids of an edge path through ``waypoints`` (vertex ids, in order).

    Without ``guide`` the path follows the bottom of a groove: each edge costs its length
    times ``exp(groove_weight * relief)``, so concave vertices are cheap. With ``guide`` (a
    polyline, e.g. :func:`smooth_curve` through the waypoints) edges far from the guide are
    dear instead, and with ``snap`` the path's interior vertices are moved onto the guide
    (in place in ``vertices``) so the opening's edge is smooth, not the mesh's zig-zag.
    """
    edges = _edges(faces)
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    if guide is None:
        h = relief(vertices, faces)
        cost = length * np.exp(
            groove_weight * np.clip(0.5 * (h[edges[:, 0]] + h[edges[:, 1]]), -3.0, 3.0)
        )
    else:
        mid = 0.5 * (vertices[edges[:, 0]] + vertices[edges[:, 1]])
        near = np.linalg.norm(mid - guide.mean(axis=0), axis=1) < (
            np.linalg.norm(guide - guide.mean(axis=0), axis=1).max() + 4 * length.mean()
        )
        # edges far from the guide are dear; a zero-length (degenerate) edge costs nothing
        cost = length * 1e3
        d = _distance_to_polyline(mid[near], guide)[0]
        cost[near] = length[near] * (1.0 + (d / max(length.mean(), 1e-300)) ** 2 * 10.0)
    n = len(vertices)
    graph = coo_matrix(
        (np.r_[cost, cost], (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
        shape=(n, n),
    ).tocsr()
    path: list[int] = [int(waypoints[0])]
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        _, pred = dijkstra(graph, indices=int(a), return_predecessors=True)
        if pred[int(b)] < 0 and a != b:
            raise ValueError(f"vertices {a} and {b} are not connected")
        leg = [int(b)]
        while leg[-1] != int(a):
            leg.append(int(pred[leg[-1]]))
        path.extend(leg[::-1][1:])
    if len(set(path)) != len(path):
        raise ValueError("the path through the waypoints crosses itself")
    path_ids = np.asarray(path, dtype=np.int64)
    if guide is not None and snap and len(path_ids) > 2:
        inner = path_ids[1:-1]
        vertices[inner] = _distance_to_polyline(vertices[inner], guide)[1]
    return path_ids


def cut_along(
    vertices: np.ndarray, faces: np.ndarray, path: np.ndarray, down: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the surface along an edge path: every interior vertex of ``path`` is duplicated
    and the faces on the side of ``down`` (a direction: the lower lid, the lower lip) use the
    copies. The end vertices stay shared: they are the corners of the opening.

    Returns ``(vertices, faces, copies)``: the new arrays (faces keep their count and order)
    and, for each interior path vertex, the id of its copy.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).copy()
    path = np.asarray(path, dtype=np.int64)
    if len(path) < 3:
        raise ValueError("a cut needs a path of at least three vertices")
    interior = path[1:-1]
    cut_edges = {tuple(sorted(e)) for e in zip(path[:-1].tolist(), path[1:].tolist(), strict=True)}
    around = np.flatnonzero(np.isin(faces, interior).any(axis=1))
    # Faces around the cut, joined across the edges that are not cut.
    edge_owner: dict[tuple[int, int], list[int]] = {}
    for k, fi in enumerate(around):
        f = faces[fi]
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            e = (int(min(a, b)), int(max(a, b)))
            if e in cut_edges:
                continue
            if e[0] in interior or e[1] in interior:
                edge_owner.setdefault(e, []).append(k)
    rows, cols = [], []
    for owners in edge_owner.values():
        for i in owners:
            for j in owners:
                if i != j:
                    rows.append(i)
                    cols.append(j)
    m = len(around)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(m, m))
    count, label = connected_components(graph, directed=False)
    if count != 2:
        raise ValueError(
            f"the path does not split its neighbourhood in two sides "
            f"({count} parts): it may run along a border or cross itself"
        )
    centres = vertices[faces[around]].mean(axis=1)
    side = [np.dot(centres[label == s].mean(axis=0), down) for s in (0, 1)]
    lower = around[label == int(np.argmax(side))]
    copies = np.arange(len(vertices), len(vertices) + len(interior))
    remap = dict(zip(interior.tolist(), copies.tolist(), strict=True))
    sub = faces[lower]
    for old, new in remap.items():
        sub[sub == old] = new
    faces[lower] = sub
    return np.vstack([vertices, vertices[interior]]), faces, copies
