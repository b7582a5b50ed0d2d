"""How much a deformation squeezes the surface, and a guard that keeps it mixable.

A clone is exported as a morph target: engines add the displacements of the expressions they
play, ``x + w_a d_a(x) + w_b d_b(x)``. Each clone on its own can be free of folds and still
fold when mixed with another that squeezes the same skin (two brow raises compress the
forehead twice). Per triangle, the deformation's tangent map ``A`` (3x2, from the neutral
triangle's plane to the deformed triangle) has singular values ``s1 >= s2``; ``s2`` is how
much the triangle is squeezed in its most squeezed direction (1: not at all, 0: flattened).
Squeezes in one direction add up under mixing: two clones that each keep ``s2 >= 1 - c``
mix, in the worst case of the same direction, to about ``1 - 2c``. With ``c`` below 1/2
every pair mixed at full weight keeps its triangles unflattened; stretching (``s1`` large:
a lid closing over the eye) never folds and is left alone.

:func:`guard_compression` enforces ``s2 >= floor`` on a result by a gradient-domain solve:
the triangles that squeeze too much get their tangent map with ``s2`` raised to ``floor``
(the stretch and the rotation kept), every other triangle keeps its own, and the positions
near them are solved so that the surface's gradients match these targets in the least
squares sense (the cotangent Poisson system), the rest of the surface held where it is. The
squeeze is spread over more skin instead of piling up: the motion's reach grows a little,
its size where it is largest barely changes. Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from app.deform._arrays import unique
from app.deform.geometry import faces_around

#: The least squeeze a guarded clone keeps (``s2 >= SQUEEZE_FLOOR``): ``1 - 2 (1 -
#: 0.62) = 0.24`` for two clones squeezing the same skin the same way, still unfolded.
SQUEEZE_FLOOR = 0.62
#: The squeezed triangles' targets aim this far above the floor: the least-squares solve
#: lands a little short of its targets, and should land at the floor.
OVERSHOOT = 0.05


def _frames(neutral: np.ndarray, faces: np.ndarray):
    """Per triangle: the inverse (2x2) of its neutral edges in its own plane, the plane's
    basis (3x2), the area, and whether it is not degenerate."""
    p0 = neutral[faces[:, 0]]
    e1, e2 = neutral[faces[:, 1]] - p0, neutral[faces[:, 2]] - p0
    n = np.cross(e1, e2)
    area2 = np.linalg.norm(n, axis=1)
    ok = area2 > 1e-12 * max(float(np.median(area2)) if len(area2) else 0.0, 1e-300)
    u = e1 / np.maximum(np.linalg.norm(e1, axis=1), 1e-300)[:, None]
    w = np.cross(n / np.maximum(area2, 1e-300)[:, None], u)
    a, b = np.einsum("ij,ij->i", e1, u), np.einsum("ij,ij->i", e2, u)
    c, d = np.einsum("ij,ij->i", e1, w), np.einsum("ij,ij->i", e2, w)  # c is 0: e1 along u
    det = np.where(ok, a * d - b * c, 1.0)
    inv = (
        np.stack([np.stack([d, -b], axis=1), np.stack([-c, a], axis=1)], axis=1)
        / det[:, None, None]
    )
    inv[~ok] = 0.0
    return inv, np.stack([u, w], axis=2), 0.5 * area2, ok


def tangent_maps(neutral, deformed, faces, frames=None) -> tuple[np.ndarray, np.ndarray]:
    """``(A, ok)``: per triangle the 3x2 map from its neutral plane to the deformed triangle,
    and which triangles are not degenerate in the neutral (``frames``: :func:`_frames` of
    the neutral, when already made)."""
    neutral = np.asarray(neutral, dtype=np.float64)
    deformed = np.asarray(deformed, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    inv, _, _, ok = frames if frames is not None else _frames(neutral, faces)
    d0 = deformed[faces[:, 0]]
    edges = np.stack([deformed[faces[:, 1]] - d0, deformed[faces[:, 2]] - d0], axis=2)
    return edges @ inv, ok


def _singular(a: np.ndarray):
    """Closed-form singular values ``s1 >= s2`` of 3x2 maps and the right singular vectors
    ``v1``, ``v2`` (from the eigen-decomposition of ``A^T A``)."""
    c11 = np.einsum("ij,ij->i", a[:, :, 0], a[:, :, 0])
    c22 = np.einsum("ij,ij->i", a[:, :, 1], a[:, :, 1])
    c12 = np.einsum("ij,ij->i", a[:, :, 0], a[:, :, 1])
    mean = 0.5 * (c11 + c22)
    r = np.sqrt((0.5 * (c11 - c22)) ** 2 + c12**2)
    s1 = np.sqrt(mean + r)
    s2 = np.sqrt(np.maximum(mean - r, 0.0))
    # Eigenvector of the smaller eigenvalue: (c12, lam - c11) or (lam - c22, c12).
    lam = mean - r
    va = np.stack([c12, lam - c11], axis=1)
    vb = np.stack([lam - c22, c12], axis=1)
    v2 = np.where((np.abs(va).sum(axis=1) >= np.abs(vb).sum(axis=1))[:, None], va, vb)
    norm = np.linalg.norm(v2, axis=1)
    iso = norm <= 1e-12 * np.maximum(mean, 1e-300)
    v2 = np.where(iso[:, None], np.array([0.0, 1.0]), v2 / np.maximum(norm, 1e-300)[:, None])
    v1 = np.stack([v2[:, 1], -v2[:, 0]], axis=1)
    return s1, s2, v1, v2


def squeeze(neutral, deformed, faces, frames=None) -> np.ndarray:
    """Per triangle the smaller singular value of its tangent map (1 for a degenerate
    neutral triangle): how much it is squeezed in its most squeezed direction."""
    a, ok = tangent_maps(neutral, deformed, faces, frames)
    return np.where(ok, _singular(a)[1], 1.0)


def _unsqueezed(a: np.ndarray, floor: float) -> np.ndarray:
    """The maps with both singular values raised to at least ``floor``, the singular
    vectors (stretch directions and rotation) kept."""
    s1, s2, v1, v2 = _singular(a)
    av1 = np.einsum("mij,mj->mi", a, v1)
    av2 = np.einsum("mij,mj->mi", a, v2)
    u1 = av1 / np.maximum(s1, 1e-300)[:, None]
    # u2: A v2 / s2, or (flattened) the in-plane direction at right angles to u1.
    u2 = av2 - np.einsum("ij,ij->i", av2, u1)[:, None] * u1
    n2 = np.linalg.norm(u2, axis=1)
    side = np.cross(np.cross(u1, a[:, :, 1] - a[:, :, 0] + av2), u1)
    u2 = np.where(
        (n2 > 1e-9 * np.maximum(s1, 1e-300))[:, None],
        u2 / np.maximum(n2, 1e-300)[:, None],
        side / np.maximum(np.linalg.norm(side, axis=1), 1e-300)[:, None],
    )
    out = a + (np.maximum(s1, floor) - s1)[:, None, None] * u1[:, :, None] * v1[:, None, :]
    out += (np.maximum(s2, floor) - s2)[:, None, None] * u2[:, :, None] * v2[:, None, :]
    return out


def _gradient_operator(frames, faces: np.ndarray, columns: np.ndarray):
    """Sparse ``G`` (3m x k): row block ``3t..3t+2`` is the gradient (in 3D) over triangle
    ``t`` of a piecewise-linear function given at the vertices ``columns`` (every corner of
    ``faces`` is one of them)."""
    inv, basis, _, ok = frames
    # Barycentric gradients: grad phi_1, grad phi_2 in (u, w) are the rows of inv;
    # grad phi_0 = -(grad phi_1 + grad phi_2). In 3D: basis @ (row).
    g1 = np.einsum("mij,mj->mi", basis, inv[:, 0, :])
    g2 = np.einsum("mij,mj->mi", basis, inv[:, 1, :])
    g0 = -(g1 + g2)
    m = len(faces)
    rows = np.broadcast_to(
        (3 * np.arange(m))[:, None, None] + np.arange(3)[None, :, None], (m, 3, 3)
    )
    cols = np.broadcast_to(np.searchsorted(columns, faces)[:, None, :], (m, 3, 3))
    vals = np.where(ok[:, None, None], np.stack([g0, g1, g2], axis=2), 0.0)
    return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, len(columns)))


def _rings(faces: np.ndarray, seed_faces: np.ndarray, n_vertices: int, rings: int, around=None):
    """Vertices within ``rings`` face-rings of the seed triangles (``around``: the triangles
    around each vertex, :func:`app.deform.geometry.vertex_faces`; with it the rings are grown
    from their edge, in proportion to their size)."""
    mark = np.zeros(n_vertices, dtype=bool)
    mark[faces[seed_faces].ravel()] = True
    if around is not None:
        edge = unique(faces[seed_faces])
        for _ in range(rings):
            reached = unique(faces[faces_around(around, edge)])
            edge = reached[~mark[reached]]
            mark[edge] = True
        return mark
    for _ in range(rings):
        touch = mark[faces].any(axis=1)
        mark[faces[touch].ravel()] = True
    return mark


def guard_compression(
    neutral,
    deformed,
    faces,
    floor: float = SQUEEZE_FLOOR,
    rings: int = 10,
    rounds: int = 8,
    frames=None,
    around=None,
) -> tuple[np.ndarray, int]:
    """``(vertices, squeezed)``: ``deformed`` with every triangle's squeeze raised to at least
    ``floor`` where it can be (see the module docstring), and how many triangles were below
    it before. Vertices farther than ``rings`` triangle rings from a squeezed triangle do
    not move; each round re-solves with the targets of the current result, the region grown
    by the squeezed triangles left. ``frames``: :func:`neutral_frames` of ``neutral``, to
    share between the expressions of one target; ``around``: the triangles around each
    vertex (:func:`app.deform.geometry.vertex_faces`), so that only the squeezed triangles'
    surroundings are visited (the same result)."""
    neutral = np.asarray(neutral, dtype=np.float64)
    x = np.asarray(deformed, dtype=np.float64).copy()
    faces = np.asarray(faces, dtype=np.int64)
    frames = frames if frames is not None else neutral_frames(neutral, faces)
    n = len(neutral)
    # Only triangles with a moved corner can be squeezed: the rest is not looked at.
    moved = np.flatnonzero((x != neutral).any(axis=1)[faces].any(axis=1))
    moved_frames = tuple(f[moved] for f in frames)

    # each triangle's squeeze; a round changes only those around the region it solved
    s2 = squeeze(neutral, x, faces[moved], moved_frames)
    low = moved[s2 < floor]
    first = len(low)
    region = np.zeros(n, dtype=bool)
    for _ in range(rounds if first else 0):
        region |= _rings(faces, low, n, rings, around)
        if around is None:
            tris = np.flatnonzero(region[faces].any(axis=1))
        else:
            tris = unique(faces_around(around, np.flatnonzero(region)))
        sub = faces[tris]
        local = unique(sub)
        sub_frames = tuple(f[tris] for f in frames)
        g = _gradient_operator(sub_frames, sub, local)
        a, ok = tangent_maps(neutral, x, sub, sub_frames)
        target = np.where(ok[:, None, None], _unsqueezed(a, floor + OVERSHOOT), a)
        # The 3D Jacobian J = A basis^T: row k of J is the gradient of coordinate k.
        jac = target @ np.transpose(sub_frames[1], (0, 2, 1))  # (m, 3 coords, 3 dims)
        w = sp.diags(np.repeat(sub_frames[2], 3))
        lap = (g.T @ w @ g).tocsc()
        is_free = region[local]
        free, fixed = np.flatnonzero(is_free), np.flatnonzero(~is_free)
        if not len(fixed):  # the whole surface is free: hold one vertex (translation)
            free, fixed = free[1:], free[:1]
        solver = splu(lap[free][:, free].tocsc())
        a_fx = lap[free][:, fixed]
        for k in range(3):
            rhs = g.T @ (w @ jac[:, k, :].ravel())
            x[local[free], k] = solver.solve(rhs[free] - a_fx @ x[local[fixed], k])
        pos = np.searchsorted(moved, tris).clip(max=max(len(moved) - 1, 0))
        hit = pos[moved[pos] == tris] if len(moved) else pos[:0]
        s2[hit] = squeeze(neutral, x, faces[moved[hit]], tuple(f[hit] for f in moved_frames))
        low = moved[s2 < floor - 1e-3]
        if not len(low):
            break
    return x, first


def neutral_frames(neutral, faces):
    """What :func:`guard_compression` and :func:`squeeze` need of the neutral mesh, made
    once per target."""
    return _frames(np.asarray(neutral, dtype=np.float64), np.asarray(faces, dtype=np.int64))
