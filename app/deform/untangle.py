"""Where a deformation still folds or pierces the surface, the motion drawn back until it does not.

The warp's step bound (:mod:`app.deform.injectivity`) does not reach across a hard seam,
and the two sheets of a freshly cut opening lie on each other (the upper and the lower lip
of a closed mouth are one surface cut along a line, the lids of a closed eye the same): any
motion of one sheet towards the other presses it through, and near the cut's corners the
two copies of a slit vertex stay together while the sheets around them turn into each
other. :func:`app.deform.contact.separate_sheets` pushes pressed sheets back where they
faced each other in the neutral; on coplanar sheets the neutral does not say which side is
which, so crossings remain there, and it is not applied to the lids.

:func:`untangle` does not need a side. The neutral surface neither folds nor crosses itself,
so keeping a small enough share of the motion is clean. Each vertex keeps a share ``k`` of
its motion, 1 to start with; while some triangles are damaged (creased against a neighbour,
or crossing one they did not cross in the neutral), the corners of the damaged ones keep
``shrink`` times their share, and no vertex keeps more than ``1 / ramp`` above the least
of its neighbours (so the draw-back fades out over ``ramp`` edge rings, with no crease of
its own). The share shrinks only where damage persists: the upper lid of a blink stops
about where it meets the lower lid rather than passing it (to within the shrink's step),
lips close onto each other instead of through, a crease at a cut's corner opens back;
everything away from the damage keeps its motion exactly. It ends, since at share 0 a
region is its neutral. Pure numpy/scipy.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from app.deform.geometry import creased_faces, edges, face_normals
from app.deform.intersect import TriangleSpheres, created_intersections

#: A damage function: the triangles (indices) a pose folds or makes cross.
Damage = Callable[[np.ndarray], np.ndarray]


def cut_seams(neutral, faces, rings: int = 6) -> np.ndarray:
    """Triangles ``(m,)`` bool within ``rings`` edge rings of a cut: vertices that share
    their position with another vertex (the two copies of a slit vertex that cutting a
    closed mouth or eye leaves at one point)."""
    v0 = np.asarray(neutral, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if not len(v0):
        return np.zeros(len(f), dtype=bool)
    _, inv, count = np.unique(v0, axis=0, return_inverse=True, return_counts=True)
    near = count[inv.ravel()] > 1
    if near.any():
        adj = _adjacency(f, len(v0))
        for _ in range(rings):
            near = near | ((adj @ near.astype(np.float64)) > 0)
    return np.asarray(near[f].any(axis=1), dtype=bool)


def surface_damage_of(
    neutral,
    faces,
    moved_tolerance: float = 0.0,
    index: TriangleSpheres | None = None,
    where: np.ndarray | None = None,
) -> Damage:
    """The damage function of a mesh: triangles creased against a neighbour
    (:func:`app.deform.geometry.creased_faces`) or crossing one they did not cross in the
    neutral (:func:`app.deform.intersect.created_intersections`, with ``index`` the
    neutral's :class:`TriangleSpheres` when the caller has it cached); ``where``: a triangle
    mask, only damage there counts (e.g. :func:`cut_seams`)."""
    v0 = np.asarray(neutral, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    among = median = None
    if where is not None:
        where = np.asarray(where, dtype=bool)
        # a triangle's crease needs its neighbours: the triangles sharing a corner with it
        touched = np.zeros(len(v0), dtype=bool)
        touched[f[where].ravel()] = True
        among = np.flatnonzero(touched[f].any(axis=1))
        median = float(np.median(np.linalg.norm(face_normals(v0, f, False), axis=1)))

    def damage(x: np.ndarray) -> np.ndarray:
        folded = np.flatnonzero(creased_faces(v0, x, f, among=among, median_area=median))
        crossing = created_intersections(v0, x, f, moved_tolerance, index=index, where=where)
        out = np.union1d(folded, crossing)
        return out if where is None else out[where[out]]

    return damage


def _adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    e = edges(faces)
    data = np.ones(2 * len(e))
    return sp.csr_matrix((data, (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))


def _least_neighbour(adj: sp.csr_matrix, values: np.ndarray) -> np.ndarray:
    """Per vertex the least value over its neighbours (its own for a vertex on no edge)."""
    out = values.copy()
    rows = np.flatnonzero(np.diff(adj.indptr) > 0)
    if len(rows):
        least = np.minimum.reduceat(values[adj.indices], adj.indptr[rows])
        out[rows] = least
    return out


def untangle(
    neutral,
    deformed,
    faces,
    damage: Damage | None = None,
    shrink: float = 0.8,
    ramp: int = 4,
    rounds: int = 60,
) -> tuple[np.ndarray, int, int]:
    """``(vertices, damaged, left)``: ``deformed`` with the motion drawn back where it folds
    or crosses the surface (see the module docstring); ``damaged``: the triangles damaged
    before, ``left``: after (0 unless the rounds ran out).

    Parameters
    ----------
    neutral, deformed : (n, 3) float
    faces : (m, 3) int
    damage : callable, optional
        ``x -> triangle indices`` damaged in pose ``x`` (default :func:`surface_damage_of`
        the neutral).
    shrink : float
        Each round the damaged triangles' corners keep this share of their share.
    ramp : int
        The draw-back fades out over this many edge rings (a vertex keeps at most
        ``1 / ramp`` more than its neighbours).
    rounds : int
        At most this many rounds (one damage check each); after the last, the corners
        still damaged are held at their neutral and the last check counts what is left.
    """
    if not 0 < shrink < 1 or ramp < 1:
        raise ValueError("shrink must be in (0, 1) and ramp at least 1")
    v0 = np.asarray(neutral, dtype=np.float64)
    x = np.asarray(deformed, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v0.shape != x.shape or v0.ndim != 2 or v0.shape[1] != 3:
        raise ValueError("neutral and deformed must both be (n, 3)")
    damage = damage or surface_damage_of(v0, f)
    bad = damage(x)
    first = len(bad)
    if not first:
        return x.copy(), 0, 0
    adj = _adjacency(f, len(v0))
    disp = x - v0
    keep = np.ones(len(v0))
    for k in range(rounds + 1):
        corners = np.unique(f[bad].ravel())
        keep[corners] = 0.0 if k == rounds else keep[corners] * shrink
        for _ in range(ramp):  # fade out: at most 1 / ramp above the least neighbour
            keep = np.minimum(keep, _least_neighbour(adj, keep) + 1.0 / ramp)
        pose = v0 + keep[:, None] * disp
        bad = damage(pose)
        if not len(bad):
            break
    return pose, first, int(len(bad))
