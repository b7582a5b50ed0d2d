"""Maths of assisted landmarking: similarity fits, smooth warps, mirror planes, shape gates.

Pure functions over numpy arrays (no mesh objects, no files): the model layer
(:mod:`app.model.proposals`) and the detector (:mod:`app.detect`) build on them.

- :func:`similarity_fit` -- the scaled rotation + translation (Umeyama 1991) that maps one point
  set onto another in the least-squares sense; never a reflection.
- :class:`LandmarkMap` -- a smooth map of space from one landmark set onto another: a
  similarity fit followed by a thin-plate spline through the pairs (the kernel of
  ``scipy.interpolate.RBFInterpolator``'s ``thin_plate_spline``), with its closed-form Jacobian.
- :func:`transfer_points` -- carry points from a template to a target given a few picked pairs
  (a :class:`LandmarkMap` through them).
- :class:`Plane`, :func:`mirror_plane_from_landmarks`, :func:`refine_mirror_plane` -- the
  bilateral symmetry plane of a model, from paired and midline landmarks, then refined on the
  surface itself (iterated closest points between the surface and its reflection).
- :func:`plane_section_closest` -- the point of a triangle surface on a plane nearest a given
  point (midline snapping).
- :func:`shape_gate` -- how well a point set matches a template shape up to similarity, robust
  to a minority of bad points; the detector's test against confident garbage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

#: A point set whose thinnest direction is below this fraction of its widest is "coplanar".
COPLANAR_TOLERANCE = 0.05


def _points(a, what: str, min_rows: int = 0) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{what} must have shape (n, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} must be finite")
    if len(arr) < min_rows:
        raise ValueError(f"{what} needs at least {min_rows} points, got {len(arr)}")
    return arr


# --- similarity -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Similarity:
    """``x -> scale * rotation @ x + translation``.

    Parameters
    ----------
    scale : float
    rotation : (3, 3) float, a proper rotation (det +1)
    translation : (3,) float
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map ``(n, 3)`` points (or one ``(3,)`` point)."""
        p = np.asarray(points, dtype=np.float64)
        return self.scale * p @ self.rotation.T + self.translation

    def inverse(self) -> Similarity:
        r_t = self.rotation.T
        return Similarity(1.0 / self.scale, r_t, -(r_t @ self.translation) / self.scale)

    @staticmethod
    def identity() -> Similarity:
        return Similarity(1.0, np.eye(3), np.zeros(3))


def similarity_fit(src, dst, weights=None, scale: bool = True) -> Similarity:
    """The similarity that maps ``src`` onto ``dst`` best in the (weighted) least-squares sense.

    Umeyama's closed form ("Least-squares estimation of transformation parameters between two
    point patterns", IEEE PAMI 1991), with the sign correction that keeps the rotation proper:
    a mirror image of the template never fits.

    Parameters
    ----------
    src, dst : (n, 3) float
        Corresponding points, ``n >= 3`` and not all collinear.
    weights : (n,) float, optional
        Non-negative weights (default all 1).
    scale : bool
        Fit the scale too (default); otherwise a rigid motion.

    Returns
    -------
    Similarity

    Raises
    ------
    ValueError
        On shapes, non-finite values, fewer than 3 points, or a degenerate ``src``.
    """
    src = _points(src, "src", 3)
    dst = _points(dst, "dst", 3)
    if src.shape != dst.shape:
        raise ValueError(f"src and dst differ in shape: {src.shape} vs {dst.shape}")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(src),) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise ValueError("weights must be finite, non-negative, one per point, not all zero")
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    var_s = float(w @ np.sum(xs * xs, axis=1))
    if var_s <= 1e-300:
        raise ValueError("src points coincide: no transformation is defined")
    cov = (xd * w[:, None]).T @ xs
    u, sing, vt = np.linalg.svd(cov)
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    rot = u @ np.diag(d) @ vt
    s = float(np.sum(sing * d) / var_s) if scale else 1.0
    if not s > 0:
        raise ValueError("src is degenerate (collinear or coincident): no similarity fit")
    return Similarity(s, rot, mu_d - s * rot @ mu_s)


def coplanarity(points) -> float:
    """Thinnest over widest spread of a point set: 0 for coplanar points, 1 for a round cloud.

    Parameters
    ----------
    points : (n, 3) float
    """
    p = _points(points, "points")
    if len(p) < 4:
        return 0.0
    sing = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return float(sing[2] / sing[0]) if sing[0] > 0 else 0.0


# --- transfer by similarity + thin-plate spline ---------------------------------------------


def _tps_kernel(r: np.ndarray) -> np.ndarray:
    """``r^2 log r`` (0 at 0): ``RBFInterpolator``'s ``thin_plate_spline``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r > 0, r * r * np.log(np.where(r > 0, r, 1.0)), 0.0)


@dataclass(frozen=True)
class LandmarkMap:
    """A smooth map of space fitted from source landmarks to destination landmarks.

    ``x -> y + spread * f((y - centre) / spread)`` with ``y = similarity(x)``: a similarity fit
    of the landmarks (:func:`similarity_fit`), then a thin-plate spline ``f`` (kernel
    ``r^2 log r`` with an affine part, as ``scipy.interpolate.RBFInterpolator``'s
    ``thin_plate_spline``) through what the similarity leaves over, in coordinates of unit
    spread of the destination landmarks so that ``smoothing`` means the same on any model.
    Build it with :meth:`fit`; with ``smoothing = 0`` it carries every source landmark onto
    its destination exactly, and it is the identity when source and destination coincide.

    Attributes
    ----------
    similarity : Similarity
    centre : (3,) float
        The destination landmarks' mean.
    spread : float
        Their root-mean-square distance from ``centre``.
    nodes : (k, 3) float
        The spline's centres (the similarity's images of the source landmarks, normalised).
    weights : (k, 3) float
        The kernel's coefficients (all 0 for a similarity alone).
    affine : (4, 3) float
        The spline's affine part: constant row, then one row per coordinate.
    """

    similarity: Similarity
    centre: np.ndarray
    spread: float
    nodes: np.ndarray
    weights: np.ndarray
    affine: np.ndarray

    @staticmethod
    def fit(src, dst, smoothing: float = 0.0, spline: bool = True) -> LandmarkMap:
        """The map from ``src`` onto ``dst`` (``(k, 3)`` each, row for row, ``k >= 4``).

        Parameters
        ----------
        smoothing : float
            Added to the spline's kernel matrix diagonal (``RBFInterpolator``'s
            ``smoothing``), in squared units of the destination's spread; 0 interpolates.
        spline : bool
            ``False``: the similarity alone.

        Raises
        ------
        ValueError
            On shapes or non-finite values, fewer than 4 points, a degenerate ``src``, or
            points whose spline system is singular (coplanar).
        """
        a = _points(src, "src", 4)
        b = _points(dst, "dst", 4)
        if a.shape != b.shape:
            raise ValueError(f"src and dst differ in shape: {a.shape} vs {b.shape}")
        sim = similarity_fit(a, b)
        a1 = sim.apply(a)
        centre = b.mean(axis=0)
        spread = float(np.sqrt(np.mean(np.sum((b - centre) ** 2, axis=1))))
        if not spread > 0:
            raise ValueError("dst points coincide: no map is defined")
        nodes = (a1 - centre) / spread
        k = len(nodes)
        weights: np.ndarray = np.zeros((k, 3))
        affine: np.ndarray = np.zeros((4, 3))
        if spline:
            kern = _tps_kernel(np.linalg.norm(nodes[:, None] - nodes[None], axis=-1))
            poly = np.hstack([np.ones((k, 1)), nodes])
            lhs = np.zeros((k + 4, k + 4))
            lhs[:k, :k] = kern + float(smoothing) * np.eye(k)
            lhs[:k, k:], lhs[k:, :k] = poly, poly.T
            rhs = np.zeros((k + 4, 3))
            rhs[:k] = (b - a1) / spread
            try:
                sol = np.linalg.solve(lhs, rhs)
            except np.linalg.LinAlgError:
                raise ValueError("the landmarks are coplanar: no thin-plate spline") from None
            if not np.isfinite(sol).all():
                raise ValueError("the landmarks are coplanar: no thin-plate spline")
            weights, affine = sol[:k], sol[k:]
        return LandmarkMap(sim, centre, spread, nodes, weights, affine)

    @staticmethod
    def identity() -> LandmarkMap:
        z = np.zeros((0, 3))
        return LandmarkMap(Similarity.identity(), np.zeros(3), 1.0, z, z, np.zeros((4, 3)))

    def _normalised(self, points) -> tuple[np.ndarray, np.ndarray, bool]:
        p = np.asarray(points, dtype=np.float64)
        single = p.ndim == 1
        y = self.similarity.apply(np.atleast_2d(p))
        return y, (y - self.centre) / self.spread, single

    def apply(self, points) -> np.ndarray:
        """Map ``(n, 3)`` points (or one ``(3,)`` point)."""
        y, u, single = self._normalised(points)
        r = np.linalg.norm(u[:, None] - self.nodes[None], axis=-1)
        f = _tps_kernel(r) @ self.weights + self.affine[0] + u @ self.affine[1:]
        out = y + self.spread * f
        return out[0] if single else out

    def jacobian(self, points) -> np.ndarray:
        """The derivative of :meth:`apply` at ``(n, 3)`` points: ``(n, 3, 3)``, ``J[i, k, j]
        = d apply(x_i)_k / d x_j`` (``(3, 3)`` for one point).

        Closed form: ``d/du (r^2 log r) = (2 log r + 1) (u - node)``, 0 at a node.
        """
        _, u, single = self._normalised(points)
        diff = u[:, None] - self.nodes[None]  # (n, k, 3)
        r = np.linalg.norm(diff, axis=-1)
        with np.errstate(divide="ignore"):
            g = np.where(r > 0, 2.0 * np.log(np.where(r > 0, r, 1.0)) + 1.0, 0.0)
        grad = np.einsum("nk,kc,nkj->ncj", g, self.weights, diff) + self.affine[1:].T
        lin = self.similarity.scale * self.similarity.rotation
        jac = (np.eye(3) + grad) @ lin
        return jac[0] if single else jac


def transfer_points(src_picks, dst_picks, src_points, smoothing: float = 0.0) -> np.ndarray:
    """Carry ``src_points`` from a template to a target, given picked pairs.

    The template is first brought onto the target by :func:`similarity_fit` of the picks; the
    remaining misfit of the picks is then spread by a thin-plate spline (with its affine part),
    which interpolates them exactly (``smoothing = 0``) and varies smoothly in between
    (:class:`LandmarkMap`).

    Parameters
    ----------
    src_picks, dst_picks : (k, 3) float
        The picked landmarks on the template and on the target, ``k >= 4``, not coplanar.
    src_points : (n, 3) float
        Template points to carry (e.g. all its landmarks).
    smoothing : float
        ``RBFInterpolator`` smoothing, in squared units of the target's pick spread (0: exact).

    Returns
    -------
    (n, 3) float
        Predicted target positions (off the surface in general: project them afterwards).

    Raises
    ------
    ValueError
        Fewer than 4 picks, or picks that are (nearly) coplanar on either model.
    """
    a = _points(src_picks, "src_picks", 4)
    b = _points(dst_picks, "dst_picks", 4)
    q = _points(src_points, "src_points")
    if a.shape != b.shape:
        raise ValueError(f"src_picks and dst_picks differ in shape: {a.shape} vs {b.shape}")
    for what, p in (("template", a), ("target", b)):
        if coplanarity(p) < COPLANAR_TOLERANCE:
            raise ValueError(
                f"the picked landmarks are (nearly) coplanar on the {what}: "
                "pick at least one off the plane of the others"
            )
    return LandmarkMap.fit(a, b, smoothing).apply(q)


# --- mirror plane -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Plane:
    """The plane ``normal . x = offset`` (``normal`` a unit vector)."""

    normal: np.ndarray
    offset: float

    @staticmethod
    def make(normal, offset: float) -> Plane:
        n = np.asarray(normal, dtype=np.float64)
        length = float(np.linalg.norm(n))
        if not np.isfinite(n).all() or length == 0:
            raise ValueError(f"plane normal must be a finite non-zero vector, got {n.tolist()}")
        return Plane(n / length, float(offset) / length)

    def signed_distance(self, points) -> np.ndarray:
        return np.asarray(points, dtype=np.float64) @ self.normal - self.offset

    def reflect(self, points) -> np.ndarray:
        """Mirror ``(n, 3)`` points (or one point) through the plane."""
        p = np.asarray(points, dtype=np.float64)
        return p - 2.0 * self.signed_distance(p)[..., None] * self.normal

    def project(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        return p - self.signed_distance(p)[..., None] * self.normal


def _plane_params(n0: np.ndarray):
    """Parametrise unit normals near ``n0`` by two tangent offsets (no pole problems)."""
    helper = np.eye(3)[int(np.argmin(np.abs(n0)))]
    e1 = np.cross(n0, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n0, e1)

    def normal(ab):
        n = n0 + ab[0] * e1 + ab[1] * e2
        return n / np.linalg.norm(n)

    return normal


def _fit_plane(
    n0, d0, pairs_a, pairs_b, on_plane, w_pairs=None, w_plane=None, loss="linear", f_scale=1.0
) -> Plane:
    """Least squares: reflect(pairs_a) ~ pairs_b and ``on_plane`` points on the plane."""
    normal = _plane_params(n0)
    w_pairs = np.ones(len(pairs_a)) if w_pairs is None else w_pairs
    w_plane = np.ones(len(on_plane)) if w_plane is None else w_plane

    def residuals(x):
        n, d = normal(x[:2]), x[2]
        r = []
        if len(pairs_a):
            refl = pairs_a - 2.0 * (pairs_a @ n - d)[:, None] * n
            r.append(((refl - pairs_b) * np.sqrt(w_pairs)[:, None]).ravel())
        if len(on_plane):
            r.append((on_plane @ n - d) * np.sqrt(w_plane))
        return np.concatenate(r)

    sol = least_squares(residuals, np.array([0.0, 0.0, d0]), loss=loss, f_scale=f_scale)
    return Plane.make(normal(sol.x[:2]), sol.x[2])


def mirror_plane_from_landmarks(right, left, midline=None) -> Plane:
    """The symmetry plane from paired landmarks (right/left partners) and midline ones.

    Parameters
    ----------
    right, left : (k, 3) float
        Positions of the paired landmarks, row ``i`` of ``left`` the mirror of row ``i`` of
        ``right``; ``k >= 1``, or ``k = 0`` with at least 3 non-collinear midline points.
    midline : (m, 3) float, optional
        Midline landmarks (they lie on the plane).

    Returns
    -------
    Plane
        Oriented so that ``normal`` points from the subject's right to the left (when pairs
        are given).

    Raises
    ------
    ValueError
        When the landmarks do not define a plane.
    """
    r = _points(right, "right")
    lft = _points(left, "left")
    m = np.empty((0, 3)) if midline is None else _points(midline, "midline")
    if r.shape != lft.shape:
        raise ValueError(f"right and left differ in shape: {r.shape} vs {lft.shape}")
    if len(r):
        diff = lft - r
        n0 = diff.sum(axis=0)
        if np.linalg.norm(n0) < 1e-12 * (1 + np.abs(r).max()):
            raise ValueError("paired landmarks coincide with their partners: no mirror plane")
        n0 /= np.linalg.norm(n0)
    else:
        if len(m) < 3:
            raise ValueError("a mirror plane needs one pair of landmarks or three midline ones")
        centred = m - m.mean(axis=0)
        _, sing, vt = np.linalg.svd(centred)
        if sing[1] < 1e-9 * max(sing[0], 1e-300):
            raise ValueError("the midline landmarks are collinear: no mirror plane")
        n0 = vt[2]
    mids = np.vstack([(r + lft) / 2.0, m])
    d0 = float(np.mean(mids @ n0))
    if len(r) + len(m) < 3 and len(r) >= 1:
        return Plane.make(n0, d0)
    return _fit_plane(n0, d0, r, lft, m)


def refine_mirror_plane(
    plane: Plane,
    vertices,
    tree: cKDTree | None = None,
    region=None,
    right=None,
    left=None,
    midline=None,
    iterations: int = 8,
    landmark_weight: float = 1.0,
) -> Plane:
    """Refine a mirror plane on the surface: iterated closest points with the reflection.

    Each pass reflects the region's vertices, pairs each with the nearest vertex of the
    surface, drops pairs farther than three times the median distance (asymmetric parts, holes),
    and refits the plane to the pairs together with the landmark terms of
    :func:`mirror_plane_from_landmarks` (weighted by ``landmark_weight`` per landmark against
    the mean vertex term).

    Parameters
    ----------
    plane : Plane
        The starting plane (from the landmarks).
    vertices : (n, 3) float
        The mesh's vertices.
    tree : cKDTree, optional
        KD-tree over ``vertices`` (built if not given; pass the mesh's cached one).
    region : (n,) bool, optional
        Vertices to use (default: all).
    right, left, midline : (k, 3) float, optional
        Landmark terms, as in :func:`mirror_plane_from_landmarks`.
    iterations : int

    Returns
    -------
    Plane
    """
    v = _points(vertices, "vertices", 1)
    tree = cKDTree(v) if tree is None else tree
    idx = np.arange(len(v)) if region is None else np.flatnonzero(region)
    if len(idx) > 4000:  # an even subsample is plenty for a 3-parameter fit
        idx = idx[np.linspace(0, len(idx) - 1, 4000).astype(np.int64)]
    pts = v[idx]
    r = np.empty((0, 3)) if right is None else _points(right, "right")
    lft = np.empty((0, 3)) if left is None else _points(left, "left")
    m = np.empty((0, 3)) if midline is None else _points(midline, "midline")
    current = plane
    for _ in range(iterations):
        dist, j = tree.query(current.reflect(pts))
        keep = dist <= 3.0 * max(float(np.median(dist)), 1e-300)
        a, b = pts[keep], v[j[keep]]
        n_lm = len(r) + len(m)
        w_v = np.full(len(a), 1.0 / max(len(a), 1))
        w_lm = landmark_weight / max(n_lm, 1)
        new = _fit_plane(
            current.normal,
            current.offset,
            np.vstack([a, r]),
            np.vstack([b, lft]),
            m,
            np.concatenate([w_v, np.full(len(r), w_lm)]),
            np.full(len(m), w_lm),
        )
        moved = abs(new.offset - current.offset) + np.linalg.norm(new.normal - current.normal)
        current = new
        if moved < 1e-9:
            break
    return current


def plane_section_closest(vertices, faces, plane: Plane, point):
    """The point of the surface on ``plane`` nearest ``point``.

    The plane cuts each triangle that straddles it in a segment; the answer is the nearest
    point over those segments, returned with its triangle and barycentric weights.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    plane : Plane
    point : (3,) float

    Returns
    -------
    (triangle, barycentric, point) or None
        ``None`` when the plane misses the surface.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p = np.asarray(point, dtype=np.float64).reshape(3)
    s = plane.signed_distance(v)[f]  # (m, 3)
    crossing = (s.min(axis=1) <= 0) & (s.max(axis=1) >= 0)
    if not crossing.any():
        return None
    tri = np.flatnonzero(crossing)
    sd = s[tri]
    best = None
    # Each crossing triangle: the two edge points where the sign changes (or vertices on it).
    ends = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        si, sj = sd[:, i], sd[:, j]
        hit = (si * sj <= 0) & (si != sj)
        t = np.where(hit, si / np.where(si == sj, 1.0, si - sj), np.nan)
        bary = np.zeros((len(tri), 3))
        bary[:, i] = 1.0 - t
        bary[:, j] = t
        ends.append((hit, bary))
    # Triangles lying in the plane (all three distances zero) give their own closest point.
    corners = v[f[tri]]
    for a_k in range(3):
        for b_k in range(a_k + 1, 3):
            ha, ba = ends[a_k]
            hb, bb = ends[b_k]
            both = ha & hb
            if not both.any():
                continue
            pa = np.einsum("kc,kcx->kx", ba[both], corners[both])
            pb = np.einsum("kc,kcx->kx", bb[both], corners[both])
            seg = pb - pa
            len2 = np.einsum("kx,kx->k", seg, seg)
            u = np.clip(np.einsum("kx,kx->k", p - pa, seg) / np.where(len2 > 0, len2, 1.0), 0, 1)
            q = pa + u[:, None] * seg
            d2 = np.einsum("kx,kx->k", q - p, q - p)
            k = int(np.argmin(d2))
            if best is None or d2[k] < best[0]:
                bary = (1.0 - u[k]) * ba[both][k] + u[k] * bb[both][k]
                best = (float(d2[k]), int(tri[both][k]), bary, q[k])
    if best is None:
        return None
    bary = np.clip(best[2], 0.0, 1.0)
    bary = bary / bary.sum()
    return best[1], bary, best[3]


# --- shape gate -------------------------------------------------------------------------------


@dataclass(frozen=True)
class GateResult:
    """How well a point set matches a template up to similarity.

    Attributes
    ----------
    similarity : Similarity
        Maps the template onto the points (fitted on the inliers).
    residuals : (n,) float
        Per point distance to the fitted template, in units of ``unit`` (NaN where the point
        is missing).
    median, rms_inliers : float
        Robust summaries of ``residuals``.
    inlier_fraction : float
        Share of the valid points within ``inlier_limit`` units.
    """

    similarity: Similarity
    residuals: np.ndarray
    median: float
    rms_inliers: float
    inlier_fraction: float


def shape_gate(
    points, template, valid=None, unit_pair=(0, 1), inlier_limit: float = 0.15, iterations: int = 4
) -> GateResult:
    """Fit ``template`` to ``points`` by a similarity robustly and measure the misfit.

    The fit is repeated on the points whose residual is within ``inlier_limit`` (trimmed least
    squares), so a few points cast onto the wrong surface do not spoil it. Residuals are in
    units of the fitted template's distance between the two points ``unit_pair`` (e.g. the
    outer eye corners, so the unit is the inter-ocular distance).

    Parameters
    ----------
    points : (n, 3) float
        Measured points; rows where ``valid`` is False are ignored (may be NaN).
    template : (n, 3) float
        The template shape, row for row.
    valid : (n,) bool, optional
    unit_pair : (int, int)
    inlier_limit : float
    iterations : int

    Returns
    -------
    GateResult

    Raises
    ------
    ValueError
        Fewer than 3 valid points, or shapes that disagree.
    """
    tmpl = _points(template, "template")
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape != tmpl.shape:
        raise ValueError(f"points and template differ in shape: {pts.shape} vs {tmpl.shape}")
    ok = np.isfinite(pts).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    if ok.sum() < 3:
        raise ValueError(f"only {int(ok.sum())} valid points: a shape fit needs 3")
    unit_t = float(np.linalg.norm(tmpl[unit_pair[0]] - tmpl[unit_pair[1]]))
    use = ok.copy()
    sim = similarity_fit(tmpl[use], pts[use])
    res = np.full(len(pts), np.nan)
    for _ in range(iterations):
        unit = sim.scale * unit_t
        res[ok] = np.linalg.norm(sim.apply(tmpl[ok]) - pts[ok], axis=1) / unit
        new_use = ok & (res <= max(inlier_limit, float(np.nanmedian(res[ok]))))
        if new_use.sum() < 3 or np.array_equal(new_use, use):
            break
        use = new_use
        sim = similarity_fit(tmpl[use], pts[use])
    unit = sim.scale * unit_t
    res[ok] = np.linalg.norm(sim.apply(tmpl[ok]) - pts[ok], axis=1) / unit
    inl = ok & (res <= inlier_limit)
    return GateResult(
        sim,
        res,
        float(np.median(res[ok])),
        float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else float("inf"),
        float(inl.sum() / ok.sum()),
    )
