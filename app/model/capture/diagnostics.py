"""Diagnostics of a captured expression: how its eye and mouth openings close."""

from __future__ import annotations

import numpy as np

from app.model.character import Character


def opening_loop(base: Character, corner_a: str, corner_b: str) -> np.ndarray | None:
    """Vertices of the mesh's boundary loop around an opening (eye or mouth), in order.

    The loop whose centre is nearest the midpoint of the two corner landmarks, if that is
    closer than a third of their distance; ``None`` for a closed mesh there.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = base.mesh.faces
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    be = uniq[count == 1]
    if not len(be):
        return None
    n = base.mesh.n_vertices
    graph = coo_matrix((np.ones(len(be)), (be[:, 0], be[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    verts = np.unique(be)
    a, b = base.point(corner_a), base.point(corner_b)
    mid = 0.5 * (a + b)
    best, best_d = None, np.inf
    for lab in np.unique(label[verts]):
        loop = verts[label[verts] == lab]
        d = np.linalg.norm(base.mesh.vertices[loop].mean(axis=0) - mid)
        if d < best_d:
            best, best_d = loop, d
    if best is None or best_d > np.linalg.norm(b - a) / 3:
        return None
    return best


def opening_gap(
    base: Character,
    vertices: np.ndarray,
    corner_a: str,
    corner_b: str,
    rings=(1, 2, 3),
    inner: float = 0.8,
) -> tuple[float, float] | None:
    """How far an opening's two margins are apart on a deformed mesh: ``(crossing, open)``.

    Around the boundary loop of the opening (:func:`opening_loop`) the margin is the band of
    vertex rings ``rings`` edges away from it (where lids or lips touch when closed). Each ring
    is split into its upper and lower side by the line between the corners (on the neutral
    mesh); along the middle ``inner`` part of the width, the gap is the upper side's height
    above the lower one (face-frame ``y``), in inter-ocular distances. Returns the smallest gap
    over the band (``< 0``: the margins cross) and the largest gap along the ring where the
    margins are closest (``~0``: they meet). ``None`` if the mesh has no such opening.
    """
    from scipy.sparse import coo_matrix

    loop = opening_loop(base, corner_a, corner_b)
    if loop is None:
        return None
    f = base.mesh.faces
    n = base.mesh.n_vertices
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    adj = adj + adj.T
    seen = np.zeros(n, dtype=bool)
    seen[loop] = True
    ring_of = {0: loop}
    for k in range(1, max(rings) + 1):
        nb = np.flatnonzero(adj @ seen.astype(np.float64) > 0)
        new = nb[~seen[nb]]
        seen[new] = True
        ring_of[k] = new
    fr = base.frame
    a, b = base.point(corner_a), base.point(corner_b)
    width = np.linalg.norm(b - a)
    u = (b - a) / width
    up = fr.axis("y") - u * (fr.axis("y") @ u)
    up /= np.linalg.norm(up)
    ts = np.linspace(0.5 * (1 - inner) * width, (1 - 0.5 * (1 - inner)) * width, 50)
    verts = np.asarray(vertices, np.float64)
    lows, highs = [], []
    for k in rings:
        ring = ring_of[k]
        upper = (base.mesh.vertices[ring] - a) @ up > 0
        if upper.sum() < 2 or (~upper).sum() < 2:
            continue
        rel = verts[ring] - a
        t, h = rel @ u, rel @ up
        ou, ol = np.argsort(t[upper]), np.argsort(t[~upper])
        gap = (
            np.interp(ts, t[upper][ou], h[upper][ou]) - np.interp(ts, t[~upper][ol], h[~upper][ol])
        ) / fr.scale
        lows.append(gap.min())
        highs.append(gap.max())
    if not lows:
        return None
    return float(min(lows)), float(min(highs))
