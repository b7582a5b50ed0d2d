"""Cast pixels back onto a triangle mesh through a known camera: exact ray/triangle hits.

No depth buffer is needed: the mesh's triangles are projected with the same
:class:`~app.detect.camera.Camera` the image was rendered with and binned on a coarse pixel
grid by their 2D bounding boxes; each pixel's ray is then tested (Moller-Trumbore) only
against the triangles of its grid cell, and the nearest hit is the visible surface point. The
result is exact (a point on a triangle, with barycentric weights), whatever the renderer's
depth precision, and costs a few milliseconds on a mesh of tens of thousands of triangles.
"""

from __future__ import annotations

import numpy as np

from app.detect.camera import Camera

#: Grid cell size in pixels for binning the projected triangles.
CELL = 8


def ray_triangle(origins, directions, a, b, c):
    """Moller-Trumbore, one ray per triangle (vectorised over pairs).

    Parameters
    ----------
    origins, directions : (k, 3) float
    a, b, c : (k, 3) float
        The triangle of each pair.

    Returns
    -------
    t : (k,) float
        Ray parameter of the hit, ``inf`` where the ray misses its triangle.
    bary : (k, 3) float
        Barycentric weights of the hit.
    """
    e1, e2 = b - a, c - a
    pvec = np.cross(directions, e2)
    det = np.einsum("kx,kx->k", e1, pvec)
    scale = np.maximum(np.einsum("kx,kx->k", e1, e1), 1e-300)
    ok = np.abs(det) > 1e-14 * scale
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = origins - a
    u = np.einsum("kx,kx->k", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = np.einsum("kx,kx->k", directions, qvec) * inv
    t = np.einsum("kx,kx->k", e2, qvec) * inv
    eps = 1e-9
    hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t > 0)
    return np.where(hit, t, np.inf), np.column_stack([1.0 - u - v, u, v])


def backproject(camera: Camera, pixels, vertices, faces, through_openings: bool = False):
    """The surface points seen at ``pixels`` by ``camera`` (the first hit along each ray).

    A ray that enters an opening (an open eye or mouth of a closed head) first meets the
    inside of the head, a triangle seen from its back. Such hits are dropped (NaN, as a miss)
    unless ``through_openings``: which side is the back is decided by most of the hits, so a
    mesh whose triangles all wind the other way is read the same.

    Parameters
    ----------
    camera : Camera
    pixels : (n, 2) float
        Continuous pixel positions ``(u, v)``; NaN rows are skipped.
    vertices : (nv, 3) float
    faces : (m, 3) int

    Returns
    -------
    points : (n, 3) float
        NaN where the ray misses the mesh (background, or off the image).
    triangles : (n,) int
        -1 where there is no hit.
    bary : (n, 3) float
        NaN where there is no hit.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    n = len(px)
    points = np.full((n, 3), np.nan)
    tris = np.full(n, -1, dtype=np.int64)
    bary = np.full((n, 3), np.nan)
    w, h = camera.width, camera.height
    query = (
        np.isfinite(px).all(axis=1)
        & (px[:, 0] >= 0)
        & (px[:, 0] < w)
        & (px[:, 1] >= 0)
        & (px[:, 1] < h)
    )
    if not query.any():
        return points, tris, bary

    uv, z = camera.project(v)
    # Triangles entirely in front of the eye, with a finite projection.
    front = (z[f] > 0).all(axis=1)
    ua, ub, uc = uv[f[:, 0]], uv[f[:, 1]], uv[f[:, 2]]  # (m, 2) each: faster than (m, 3, 2)
    lo = np.minimum(np.minimum(ua, ub), uc)
    hi = np.maximum(np.maximum(ua, ub), uc)
    inside = (
        front
        & np.isfinite(lo).all(axis=1)
        & (hi[:, 0] >= 0)
        & (lo[:, 0] < w)
        & (hi[:, 1] >= 0)
        & (lo[:, 1] < h)
    )
    tid = np.flatnonzero(inside)
    if len(tid) == 0:
        return points, tris, bary
    gw, gh = -(-w // CELL), -(-h // CELL)
    c0 = np.clip(np.floor(lo[tid] / CELL).astype(np.int64), 0, [gw - 1, gh - 1])
    c1 = np.clip(np.floor(hi[tid] / CELL).astype(np.int64), 0, [gw - 1, gh - 1])
    qid = np.flatnonzero(query)
    qx = np.floor(px[qid, 0] / CELL).astype(np.int64)
    qy = np.floor(px[qid, 1] / CELL).astype(np.int64)
    # Only triangles whose box covers a queried cell are binned: the number of queried cells
    # inside each box, from a summed-area table of the queried cells.
    sat = np.zeros((gh + 1, gw + 1), dtype=np.int64)
    np.add.at(sat, (qy + 1, qx + 1), 1)
    sat = sat.cumsum(axis=0).cumsum(axis=1)
    covered = (
        sat[c1[:, 1] + 1, c1[:, 0] + 1]
        - sat[c0[:, 1], c1[:, 0] + 1]
        - sat[c1[:, 1] + 1, c0[:, 0]]
        + sat[c0[:, 1], c0[:, 0]]
    ) > 0
    tid, c0, c1 = tid[covered], c0[covered], c1[covered]
    if len(tid) == 0:
        return points, tris, bary
    nx = c1[:, 0] - c0[:, 0] + 1
    ny = c1[:, 1] - c0[:, 1] + 1
    count = nx * ny
    # Expand each triangle to the cells its bounding box covers.
    rep = np.repeat(np.arange(len(tid)), count)
    local = np.arange(len(rep)) - np.repeat(np.cumsum(count) - count, count)
    cx = c0[rep, 0] + local % nx[rep]
    cy = c0[rep, 1] + local // nx[rep]
    cell = cy * gw + cx
    order = np.argsort(cell, kind="stable")
    cell_tri = tid[rep[order]]
    indptr = np.zeros(gw * gh + 1, dtype=np.int64)
    np.cumsum(np.bincount(cell, minlength=gw * gh), out=indptr[1:])

    qcell = qy * gw + qx
    start, stop = indptr[qcell], indptr[qcell + 1]
    m = stop - start
    if m.sum() == 0:
        return points, tris, bary
    pair_q = np.repeat(np.arange(len(qid)), m)
    offs = np.arange(len(pair_q)) - np.repeat(np.cumsum(m) - m, m)
    pair_t = cell_tri[np.repeat(start, m) + offs]
    # Only the triangles whose projected box holds the pixel (a cell holds a hundred or so).
    pix = px[qid[pair_q]]
    keep = ((lo[pair_t] <= pix) & (pix <= hi[pair_t])).all(axis=1)
    pair_q, pair_t = pair_q[keep], pair_t[keep]
    if len(pair_q) == 0:
        return points, tris, bary
    dirs = camera.rays(px[qid])
    eye = np.broadcast_to(np.asarray(camera.position, dtype=np.float64), (len(pair_q), 3))
    corners = v[f[pair_t]]
    t, b = ray_triangle(eye, dirs[pair_q], corners[:, 0], corners[:, 1], corners[:, 2])
    # Nearest hit per query: sort by (query, t) and take the first of each query.
    order = np.lexsort((t, pair_q))
    first = order[np.flatnonzero(np.r_[True, np.diff(pair_q[order]) != 0])]
    hit = np.isfinite(t[first])
    first = first[hit]
    if not through_openings and len(first):
        c = corners[first]
        facing = np.einsum(
            "kx,kx->k", np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), dirs[pair_q[first]]
        )
        outside = np.sign(np.median(np.sign(facing))) or -1.0
        first = first[np.sign(facing) == outside]
    q = qid[pair_q[first]]
    wts = np.clip(b[first], 0.0, 1.0)
    wts /= wts.sum(axis=1, keepdims=True)
    tris[q] = pair_t[first]
    bary[q] = wts
    points[q] = np.einsum("kc,kcx->kx", wts, corners[first])
    return points, tris, bary
