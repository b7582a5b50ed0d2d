"""The fidelity benchmark's own machinery: scoring, face region, remeshing, baselines.

Kept apart from ``benchmarks/fidelity.py`` (the script) so that the scorer can be unit-tested
and the few application imports are in one place (:func:`app_api`). Everything here works on
plain arrays except where it says so.

- :func:`face_region`: the vertices within ``margin`` inter-ocular distances of the landmarks'
  3-D convex hull (inside it or that close to its surface);
- :func:`share`: ``1 - ||pred - gt|| / ||gt - neutral||`` (Frobenius norms over a region);
- :func:`remesh`: a new triangulation of a surface (subdivide, quadric decimation, a seeded
  tangential jitter, projection back onto the original triangles, shuffled order) with each
  new vertex's triangle and barycentric coordinates on the original, so any per-vertex field
  of the original is carried by :func:`carry`;
- :func:`similarity`: least-squares similarity (Umeyama) between landmark sets;
- :class:`DenseTransfer`: the two dense baselines (landmark-aligned nearest point, and a
  thin-plate spline warp of the source surface then nearest point).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, Delaunay, cKDTree

REMESH_VERSION = 1  # part of the cache key: bump when remesh() changes


def add_option_argument(ap, what: str = "a CloneOptions setting") -> None:
    """The benchmarks' repeatable ``--option KEY=VALUE`` (read by :func:`parse_options`)."""
    ap.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"{what}, e.g. placement=rules (repeatable)",
    )


def parse_options(pairs):
    """``app.model.cloning.CloneOptions`` from ``KEY=VALUE`` strings (numbers, true/false,
    or words), for the benchmarks' ``--option``."""
    from app.model.cloning import CloneOptions

    kw: dict = {}
    for pair in pairs:
        key, value = pair.split("=", 1)
        low = value.lower()
        if low in ("true", "false"):
            kw[key] = low == "true"
        else:
            try:
                kw[key] = float(value)
            except ValueError:
                kw[key] = value
    return CloneOptions(**kw)


def app_api():
    """The application functions the benchmark uses, in one namespace (re-point here)."""
    from types import SimpleNamespace

    from app.core.mesh import TriMesh
    from app.deform.compression import guard_compression
    from app.deform.geometry import closest_points_on_triangles
    from app.deform.measures import MeasureRefused, proportion
    from app.io.meshes import read_glb_targets
    from app.model.capture import library_residuals, transfer_residual
    from app.model.character import Character
    from app.model.cloning import DEFAULT_OPTIONS, apply_expression, clone_expression
    from app.model.cloning.options import tolerance
    from app.model.cloning.probe import Probe
    from app.model.landmarks import (
        LandmarkSet,
        SurfacePoint,
        load_landmarks,
        reproject,
    )
    from app.model.library import load_library

    return SimpleNamespace(
        TriMesh=TriMesh,
        read_glb_targets=read_glb_targets,
        library_residuals=library_residuals,
        transfer_residual=transfer_residual,
        Character=Character,
        clone_expression=clone_expression,
        apply_expression=apply_expression,
        guard_compression=guard_compression,
        DEFAULT_OPTIONS=DEFAULT_OPTIONS,
        LandmarkSet=LandmarkSet,
        SurfacePoint=SurfacePoint,
        closest_points_on_triangles=closest_points_on_triangles,
        load_landmarks=load_landmarks,
        reproject=reproject,
        load_library=load_library,
        Probe=Probe,
        proportion=proportion,
        MeasureRefused=MeasureRefused,
        tolerance=tolerance,
    )


# ------------------------------------------------------------------------------ geometry


def closest_on_surface(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Triangle index ``(k,)`` and barycentric weights ``(k, 3)`` of the closest point of the
    surface ``(vertices, faces)`` to each of ``points``.

    Exact: VTK's cell locator finds the closest triangle (the app's
    ``project_to_surface`` gives the same distances but is slow on a mesh with a few long
    edges, as the ICT head's back has), then the weights on it come from the app's
    closest-point-on-triangle test.
    """
    api = app_api()
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(_polydata(v, f).find_closest_cell(p), dtype=np.int64).reshape(-1)
    c = v[f[tri]]
    bary = api.closest_points_on_triangles(p, c[:, 0], c[:, 1], c[:, 2])
    return tri, bary


def carry(field: np.ndarray, faces: np.ndarray, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """A per-vertex field ``(n, d)`` of a mesh evaluated at surface points given by triangle
    and barycentric weights (linear interpolation on each triangle), ``(k, d)``."""
    field = np.asarray(field, dtype=np.float64)
    return np.einsum("kc,kcd->kd", bary, field[faces[tri]])


def point_triangle_distance(points: np.ndarray, a, b, c) -> np.ndarray:
    """Distance of each point ``(n, 3)`` to one triangle ``a, b, c``."""
    api = app_api()
    n = len(points)
    A, B, C = (np.broadcast_to(np.asarray(x, dtype=np.float64), (n, 3)) for x in (a, b, c))
    w = api.closest_points_on_triangles(points, A, B, C)
    q = w[:, :1] * A + w[:, 1:2] * B + w[:, 2:] * C
    return np.linalg.norm(points - q, axis=1)


def face_region(
    vertices: np.ndarray, landmark_points: np.ndarray, iod: float, margin: float = 0.25
) -> np.ndarray:
    """Boolean mask of the vertices inside the landmarks' convex hull or within
    ``margin * iod`` of it."""
    v = np.asarray(vertices, dtype=np.float64)
    lm = np.asarray(landmark_points, dtype=np.float64)
    inside = Delaunay(lm).find_simplex(v) >= 0
    hull = ConvexHull(lm)
    # Only points within the margin of the hull's bounding box can be near it.
    lo, hi = lm.min(0) - margin * iod, lm.max(0) + margin * iod
    cand = np.flatnonzero(~inside & np.all((v >= lo) & (v <= hi), axis=1))
    dist = np.full(len(cand), np.inf)
    for s in hull.simplices:
        dist = np.minimum(dist, point_triangle_distance(v[cand], *lm[s]))
    out = inside.copy()
    out[cand[dist <= margin * iod]] = True
    return out


def share(
    pred: np.ndarray, gt: np.ndarray, neutral: np.ndarray, mask: np.ndarray | None = None
) -> float:
    """``1 - ||pred - gt|| / ||gt - neutral||`` over ``mask`` (Frobenius norms): 1 for the
    truth, 0 for the neutral, negative when the prediction is farther than no motion."""
    m = slice(None) if mask is None else np.asarray(mask)
    den = np.linalg.norm(np.asarray(gt)[m] - np.asarray(neutral)[m])
    if den == 0:
        return float("nan")
    return float(1.0 - np.linalg.norm(np.asarray(pred)[m] - np.asarray(gt)[m]) / den)


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``dst ≈ s R src + t`` (Umeyama 1991, no reflection):
    ``(s, R (3, 3), t (3,))``; apply as ``s * x @ R.T + t``."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, sig, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    R = u @ np.diag(d) @ vt
    s = float((sig * d).sum() / (a**2).sum(1).mean())
    return s, R, md - s * R @ ms


# ------------------------------------------------------------------------------ remeshing


@dataclass(frozen=True)
class Remesh:
    """A new triangulation of a surface and where its vertices lie on the original."""

    vertices: np.ndarray  # (k, 3), on the original surface
    faces: np.ndarray  # (m, 3)
    triangle: np.ndarray  # (k,) original triangle of each new vertex
    barycentric: np.ndarray  # (k, 3) its weights on that triangle

    def carry(self, field: np.ndarray, faces: np.ndarray) -> np.ndarray:
        return carry(field, faces, self.triangle, self.barycentric)


def _polydata(vertices, faces):
    import pyvista as pv

    cells = np.hstack([np.full((len(faces), 1), 3), faces]).astype(np.int64).ravel()
    return pv.PolyData(np.asarray(vertices, dtype=np.float64), cells)


def remesh(vertices: np.ndarray, faces: np.ndarray, seed: int = 0, jitter: float = 0.15) -> Remesh:
    """A different triangulation of the surface with about as many vertices.

    One linear subdivision (every triangle into four), VTK quadric decimation back to the
    original triangle count (boundaries kept: the eye, mouth and neck openings stay open),
    then every vertex moved tangentially by a seeded random offset of up to ``jitter`` times
    its shortest edge (so none stays on an original vertex) and projected onto the original
    surface (exact closest point). Vertex order and face order are shuffled (seeded).
    """
    v0, f0 = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    pd = _polydata(v0, f0).subdivide(1, "linear")
    target = len(f0)
    dec = pd.decimate(1.0 - target / pd.n_cells, boundary_constraints=True)
    dec = dec.clean().triangulate()
    v = np.asarray(dec.points, dtype=np.float64)
    f = np.asarray(dec.faces).reshape(-1, 4)[:, 1:].astype(np.int64)
    # drop degenerate triangles and unreferenced points
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    used = np.unique(f)
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    v, f = v[used], remap[f]
    rng = np.random.default_rng(seed)
    # shortest incident edge per vertex, vertex normals for the tangent plane
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    el = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    short = np.full(len(v), np.inf)
    np.minimum.at(short, e[:, 0], el)
    np.minimum.at(short, e[:, 1], el)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    off = rng.normal(size=v.shape)
    off -= (off * vn).sum(1, keepdims=True) * vn
    off /= np.maximum(np.linalg.norm(off, axis=1, keepdims=True), 1e-300)
    off *= (jitter * short * rng.uniform(0.3, 1.0, len(v)))[:, None]
    # A vertex the projection puts on (or next to) an original vertex (a boundary corner, a
    # vertex the decimation kept) is moved part of the way towards the centre of one of its
    # new triangles instead, into the surface.
    corner = np.argsort(f.ravel(), kind="stable")
    start = np.searchsorted(f.ravel()[corner], np.arange(len(v)))
    count = np.bincount(f.ravel(), minlength=len(v))
    centre = v[f].mean(axis=1)
    tree = cKDTree(v0)
    # "on an original vertex": within 5 % of that vertex's shortest edge
    e0 = np.concatenate([f0[:, [0, 1]], f0[:, [1, 2]], f0[:, [2, 0]]])
    eps = np.full(len(v0), np.inf)
    el0 = np.linalg.norm(v0[e0[:, 0]] - v0[e0[:, 1]], axis=1)
    np.minimum.at(eps, e0[:, 0], 0.05 * el0)
    np.minimum.at(eps, e0[:, 1], 0.05 * el0)
    for _ in range(40):
        tri, bary = closest_on_surface(v0, f0, v + off)
        p = carry(v0, f0, tri, bary)
        dist, near = tree.query(p)
        bad = dist <= eps[near]
        if not bad.any():
            break
        ids = np.flatnonzero(bad)
        pick = corner[start[ids] + rng.integers(0, count[ids])] // 3
        off[ids] = rng.uniform(0.1, 0.3, (len(ids), 1)) * (centre[pick] - v[ids])
    else:
        raise RuntimeError(f"remesh: {int(bad.sum())} vertices stay on original vertices")
    v = p
    # shuffle vertex order and face order
    perm = rng.permutation(len(v))  # new index i holds old vertex perm[i]
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    f = inv[f][rng.permutation(len(f))]
    f = np.roll(f, rng.integers(0, 3), axis=1)  # another first corner (same orientation)
    return Remesh(v[perm], f, tri[perm], bary[perm])


def remesh_key(vertices: np.ndarray, faces: np.ndarray, seed: int) -> str:
    h = hashlib.sha256()
    for a in (np.ascontiguousarray(vertices, np.float64), np.ascontiguousarray(faces, np.int64)):
        h.update(a.tobytes())
    h.update(f"seed={seed};v={REMESH_VERSION}".encode())
    return h.hexdigest()[:20]


def cached_remesh(vertices, faces, seed: int, cache: Path | None) -> Remesh:
    """:func:`remesh`, read from / written to ``cache`` (a folder) when given."""
    if cache is None:
        return remesh(vertices, faces, seed)
    path = Path(cache) / f"remesh_{remesh_key(vertices, faces, seed)}.npz"
    if path.exists():
        with np.load(path) as z:
            return Remesh(z["vertices"], z["faces"], z["triangle"], z["barycentric"])
    r = remesh(vertices, faces, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(
        tmp, vertices=r.vertices, faces=r.faces, triangle=r.triangle, barycentric=r.barycentric
    )
    tmp.replace(path)
    return r


# ------------------------------------------------------------------------------ baselines


class DenseTransfer:
    """Dense baselines from a source face with per-vertex displacements to a target face.

    The source's landmarks are aligned onto the target's by a least-squares similarity; then
    ``"nearest"``: each target vertex takes the displacement of its closest point on the
    aligned source surface; ``"tps"``: the aligned source surface is first warped by a
    thin-plate spline taking its landmarks onto the target's (scipy ``RBFInterpolator``,
    ``kernel="thin_plate_spline"``), then the same. The displacement (barycentric on the
    source triangle) is rotated and scaled by the similarity.
    """

    def __init__(self, src_vertices, src_faces, src_landmarks, dst_vertices, dst_landmarks):
        from scipy.interpolate import RBFInterpolator

        self.faces = np.asarray(src_faces, np.int64)
        s, R, t = similarity(src_landmarks, dst_landmarks)
        self.s, self.R = s, R
        aligned = s * np.asarray(src_vertices, np.float64) @ R.T + t
        lm = s * np.asarray(src_landmarks, np.float64) @ R.T + t
        tps = RBFInterpolator(lm, np.asarray(dst_landmarks, np.float64), kernel="thin_plate_spline")
        warped = tps(aligned)
        dst = np.asarray(dst_vertices, np.float64)
        self.where = {
            "nearest": closest_on_surface(aligned, self.faces, dst),
            "tps": closest_on_surface(warped, self.faces, dst),
        }

    def displacement(self, method: str, src_displacement: np.ndarray) -> np.ndarray:
        tri, bary = self.where[method]
        return self.s * carry(src_displacement, self.faces, tri, bary) @ self.R.T
