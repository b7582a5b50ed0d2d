"""Moving influence zones: the deformer of the paper (Eq. 1-4, Fig. 6) and its options.

A zone is a region of space (a sphere, or an ellipsoid) that moves along a path in ``N`` equal
steps. In each step every point inside the zone moves with it, weighted by a falloff that is 1
at the centre and 0 at the boundary; then the zone advances. Positions are updated in place, so
points enter and leave the moving zone (paper Fig. 10).

The operator is a warp of space: a point's path depends only on its own position (and, through
an optional restriction weight, on its own neutral position), never on a mesh. Landmarks,
measure polylines and vertices all move alike.

Several zones advance together: in step ``k`` each zone's displacement is computed from the
positions at the start of the step, the displacements are summed, then every zone advances. The
result does not depend on the order of the zones.

Culling. A point that starts farther than ``R`` from a zone's whole path is never inside it
while it has not moved, so a point that is outside every zone's swept region never moves. A
point that does move can travel at most the sum of the motion bounds of the zones it can reach;
each zone's candidate set is taken with that margin from a KD-tree, so the cost follows the
zones, not the mesh.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from app.deform import _kernel
from app.deform._arrays import unique
from app.deform._checks import as_points, as_vec3
from app.deform.falloff import FALLOFF_CODES, FALLOFFS, falloff_weight

MOTIONS = ("line", "arc")

# Below this many points a brute-force distance test is cheaper than a KD-tree.
_BRUTE_FORCE_MAX = 4096


def _vec3(value, what: str) -> np.ndarray:
    return as_vec3(value, what)


def _positive(value, what: str) -> float:
    val = float(value)
    if not np.isfinite(val) or val <= 0.0:
        raise ValueError(f"{what} must be a finite number > 0, got {value!r}")
    return val


@dataclass(frozen=True)
class Zone:
    """One moving influence zone.

    Parameters
    ----------
    center : (3,) float
        Centre at the start of the motion, ``c0``.
    radius : float
        Sphere radius ``R`` (> 0). For an ellipsoid, the largest semi-axis.
    translation : (3,) float
        Total translation ``v`` for ``motion="line"`` (ignored for arcs).
    motion : {"line", "arc"}
        ``line``: the paper's straight move from ``c0`` to ``c0 + v``. ``arc``: a rotation by
        ``angle`` (radians) about the axis through ``pivot`` along ``axis``; each step rotates
        the points in the zone by ``angle / N * weight`` and carries the centre along the arc.
    pivot, axis : (3,) float
        The rotation axis of an arc (``axis`` need not be unit length, but not zero).
    angle : float
        Total rotation of an arc, radians.
    falloff : {"linear", "smoothstep", "wendland"}
        ``linear`` is the paper's ``(R - d) / R``; the other two have zero slope at the centre
        and at the boundary (no cone at the centre, no crease at the rim).
    metric : (3, 3) float or None
        Ellipsoid shape: the normalised distance is ``|metric @ (x - c)|`` (1 on the boundary).
        ``None`` is the sphere, ``metric = I / R``. Build it with :meth:`ellipsoid`.
    """

    center: np.ndarray
    radius: float
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    motion: str = "line"
    pivot: np.ndarray | None = None
    axis: np.ndarray | None = None
    angle: float = 0.0
    falloff: str = "linear"
    metric: np.ndarray | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "center", _vec3(self.center, "zone centre"))
        set_(self, "radius", _positive(self.radius, "zone radius R"))
        set_(self, "translation", _vec3(self.translation, "zone translation v"))
        if self.motion not in MOTIONS:
            raise ValueError(f"zone motion must be one of {MOTIONS}, got {self.motion!r}")
        if self.falloff not in FALLOFFS:
            raise ValueError(f"zone falloff must be one of {FALLOFFS}, got {self.falloff!r}")
        if self.motion == "arc":
            if self.pivot is None or self.axis is None:
                raise ValueError("an arc zone needs a pivot and an axis")
            set_(self, "pivot", _vec3(self.pivot, "arc pivot"))
            axis = _vec3(self.axis, "arc axis")
            norm = np.linalg.norm(axis)
            if norm < 1e-12:
                raise ValueError("arc axis must not be zero")
            set_(self, "axis", axis / norm)
            if not np.isfinite(self.angle):
                raise ValueError(f"arc angle is not finite: {self.angle!r}")
            set_(self, "angle", float(self.angle))
        if self.metric is not None:
            m = np.asarray(self.metric, dtype=np.float64)
            if m.shape != (3, 3) or not np.isfinite(m).all():
                raise ValueError("zone metric must be a finite (3, 3) matrix")
            sv = np.linalg.svd(m, compute_uv=False)
            if sv.min() <= 0:
                raise ValueError("zone metric must be invertible")
            # The largest semi-axis is 1 / smallest singular value: that is the culling radius.
            if abs(1.0 / sv.min() - self.radius) > 1e-9 * self.radius:
                raise ValueError("zone radius must equal the ellipsoid's largest semi-axis")
            set_(self, "metric", m)

    @classmethod
    def ellipsoid(cls, center, radii, axes=None, **kwargs) -> Zone:
        """An ellipsoidal zone.

        Parameters
        ----------
        center : (3,) float
        radii : (3,) float
            Semi-axes (> 0) along the rows of ``axes``.
        axes : (3, 3) float, optional
            Orthonormal rows, e.g. the face frame's x, y, z. Default: the world axes.
        """
        r = np.asarray(radii, dtype=np.float64)
        if r.shape != (3,) or not np.isfinite(r).all() or (r <= 0).any():
            raise ValueError(f"ellipsoid radii must be three finite numbers > 0, got {radii!r}")
        a = np.eye(3) if axes is None else np.asarray(axes, dtype=np.float64)
        if a.shape != (3, 3) or not np.allclose(a @ a.T, np.eye(3), atol=1e-8):
            raise ValueError("ellipsoid axes must be an orthonormal (3, 3) matrix (rows)")
        metric = a / r[:, None]
        return cls(center=center, radius=float(r.max()), metric=metric, **kwargs)

    def motion_bound(self) -> float:
        """Upper bound of the distance any point can travel because of this zone."""
        if self.motion == "line":
            return float(np.linalg.norm(self.translation))
        # A point in the zone is at most rho + R from the axis, rho the centre's distance,
        # and an arc step moves it at most (angle / N) times that.
        pivot, axis = self._arc_axis()
        rel = self.center - pivot
        rho = float(np.linalg.norm(rel - np.dot(rel, axis) * axis))
        return abs(self.angle) * (rho + self.radius)

    def travel_bound(self) -> float:
        """Upper bound of the distance any point travels because of this zone, weight-aware.

        A line moves a point by at most ``|v|``. An arc moves a point at normalised distance
        ``s`` by at most ``angle / N * f(s)`` times its distance from the axis, which is at
        most ``rho + s R`` (``rho`` the centre's): in ``N`` steps at most ``|angle| max_s
        f(s) (rho + s R)``, below :meth:`motion_bound`'s ``|angle| (rho + R)`` because the
        falloff is 0 at the rim. The maximum is taken on a grid of ``s`` with the grid's
        error bound added (``f`` and ``rho + s R`` are Lipschitz).
        """
        if self.motion == "line":
            return float(np.linalg.norm(self.translation))
        pivot, axis = self._arc_axis()
        rel = self.center - pivot
        rho = float(np.linalg.norm(rel - np.dot(rel, axis) * axis))
        s = np.linspace(0.0, 1.0, 2001)
        g = falloff_weight(self.falloff, s) * (rho + s * self.radius)
        # |d/ds f (rho + s R)| <= f'max (rho + R) + R, with f'max <= 135/64 for every kind
        err = 0.5 * (s[1] - s[0]) * (2.2 * (rho + self.radius) + self.radius)
        return abs(self.angle) * min(float(g.max()) + err, rho + self.radius)

    def _arc_axis(self) -> tuple[np.ndarray, np.ndarray]:
        # An arc always has both (checked on construction).
        assert self.pivot is not None and self.axis is not None
        return self.pivot, self.axis

    def path(self, steps: int) -> np.ndarray:
        """Centre positions at the start of each step and at the end, ``(steps + 1, 3)``."""
        t = np.arange(steps + 1) / steps
        if self.motion == "line":
            return self.center + t[:, None] * self.translation
        pivot, axis = self._arc_axis()
        return _rotate(self.center[None, :] * np.ones((steps + 1, 1)), pivot, axis, self.angle * t)

    def path_samples(self, spacing: float) -> np.ndarray:
        """Points along the path no farther than ``spacing / 2`` from any path point."""
        length = (
            self.motion_bound()
            if self.motion == "line"
            else (abs(self.angle) * np.linalg.norm(self.center - self.pivot))
        )
        count = max(1, int(np.ceil(length / spacing)))
        return self.path(count)


def _rotate(
    points: np.ndarray, pivot: np.ndarray, axis: np.ndarray, angles: np.ndarray
) -> np.ndarray:
    """Rotate each point about the axis through ``pivot`` by its own angle (Rodrigues)."""
    r = points - pivot
    cos = np.cos(angles)[:, None]
    sin = np.sin(angles)[:, None]
    axis = np.broadcast_to(axis, r.shape)
    dot = np.einsum("ij,ij->i", r, axis)[:, None]
    return pivot + r * cos + np.cross(axis, r) * sin + axis * dot * (1.0 - cos)


def check_points(points, what: str = "points") -> np.ndarray:
    """Validate an ``(n, 3)`` finite array and return it as float64."""
    return as_points(points, what)


def _check_steps(steps) -> int:
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"step count N must be an integer >= 1, got {steps!r}")
    return int(steps)


class LazyWeights:
    """Restriction weights of one zone evaluated only at the points the warp asks about.

    ``LazyWeights(n, fn)`` stands for an ``(n,)`` array whose values at indices ``ids`` are
    ``fn(ids)`` (finite, within [0, 1]); each value is computed once. The culled warp asks
    only about its candidates, so a restricted zone on a large mesh costs in proportion to the
    points near it, not to the mesh (``app.model.cloning.record.apply_expression``).
    """

    def __init__(self, n: int, fn):
        self.shape = (int(n),)
        self._fn = fn
        self._values = np.full(int(n), np.nan)

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, ids) -> np.ndarray:
        ids = np.arange(self.shape[0])[ids] if not isinstance(ids, np.ndarray) else ids
        ids = np.asarray(ids, dtype=np.int64)
        todo = ids[np.isnan(self._values[ids])]
        if len(todo):
            todo = unique(todo)
            got = np.asarray(self._fn(todo), dtype=np.float64)
            if got.shape != todo.shape or not np.isfinite(got).all():
                raise ValueError("restriction weights must be finite, one per point asked")
            if len(got) and (got.min() < 0 or got.max() > 1):
                raise ValueError("restriction weights must be within [0, 1]")
            self._values[todo] = got
        return self._values[ids]


def _check_weights(weights, n_zones: int, n_points: int, lazy: bool = False) -> list:
    """The weights as a list (``None`` per unrestricted zone); :class:`LazyWeights` are kept
    as they are with ``lazy``, else evaluated everywhere."""
    if weights is None:
        return [None] * n_zones
    if len(weights) != n_zones:
        raise ValueError(f"got {len(weights)} restriction weights for {n_zones} zones")
    out: list = []
    for i, w in enumerate(weights):
        if w is None:
            out.append(None)
            continue
        if isinstance(w, LazyWeights):
            if w.shape != (n_points,):
                raise ValueError(
                    f"restriction weight {i} must have shape ({n_points},), got {w.shape}"
                )
            out.append(w if lazy else w[np.arange(n_points)])
            continue
        arr = np.asarray(w, dtype=np.float64)
        if arr.shape != (n_points,):
            raise ValueError(
                f"restriction weight {i} must have shape ({n_points},), got {arr.shape}"
            )
        if not np.isfinite(arr).all() or arr.min() < 0 or arr.max() > 1:
            raise ValueError(f"restriction weight {i} must be finite and within [0, 1]")
        out.append(arr)
    return out


class GridIndex:
    """A uniform grid over fixed points, for the warp's few, large ball queries.

    Points are sorted by cell; the cells of one grid row along ``z`` are contiguous in that
    order, so a ball query is one ``searchsorted`` per row of its bounding box and an exact
    distance filter, with no per-point Python objects (a KD-tree returns lists). Build it
    once per mesh (``TriMesh.warp_index``).

    Parameters
    ----------
    points : (n, 3) float
    per_cell : float
        Average number of points per occupied-volume cell.
    """

    def __init__(self, points, per_cell: float = 16.0):
        pts = check_points(points)
        self.points = pts
        self.n = len(pts)
        self.lo = pts.min(axis=0) if len(pts) else np.zeros(3)
        ext = np.maximum(np.ptp(pts, axis=0) if len(pts) else np.ones(3), 1e-12)
        size = max(ext.max() * 1e-3, (np.prod(ext) * per_cell / max(self.n, 1)) ** (1 / 3))
        self.h = float(size)
        self.dims = np.floor(ext / self.h).astype(np.int64) + 1
        cell = np.minimum(np.floor((pts - self.lo) / self.h).astype(np.int64), self.dims - 1)
        keys = (cell[:, 0] * self.dims[1] + cell[:, 1]) * self.dims[2] + cell[:, 2]
        self.order = np.argsort(keys, kind="stable")
        self.keys = keys[self.order]
        self.sorted_points = np.ascontiguousarray(pts[self.order])

    def ball(self, centre, radius: float) -> np.ndarray:
        """Indices of the points within ``radius`` of ``centre`` (unsorted)."""
        c0 = np.clip(
            np.floor((centre - radius - self.lo) / self.h).astype(np.int64), 0, self.dims - 1
        )
        c1 = np.clip(
            np.floor((centre + radius - self.lo) / self.h).astype(np.int64), 0, self.dims - 1
        )
        gx, gy = np.meshgrid(
            np.arange(c0[0], c1[0] + 1), np.arange(c0[1], c1[1] + 1), indexing="ij"
        )
        row = (gx.ravel() * self.dims[1] + gy.ravel()) * self.dims[2]
        start = np.searchsorted(self.keys, row + c0[2], side="left")
        stop = np.searchsorted(self.keys, row + c1[2], side="right")
        count = stop - start
        total = int(count.sum())
        if total == 0:
            return np.zeros(0, dtype=np.int64)
        # Concatenate the ranges [start, stop) without a Python loop.
        offsets = np.repeat(start - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
        idx = self.order[np.arange(total) + offsets]
        d = self.points[idx] - centre
        return idx[np.einsum("ij,ij->i", d, d) <= radius * radius]

    def near_path(self, path: np.ndarray, reach: float) -> np.ndarray:
        """Indices of the points closer than ``reach`` to the polyline ``path`` (k, 3)."""
        c0 = np.clip(
            np.floor((path.min(axis=0) - reach - self.lo) / self.h).astype(np.int64),
            0,
            self.dims - 1,
        )
        c1 = np.clip(
            np.floor((path.max(axis=0) + reach - self.lo) / self.h).astype(np.int64),
            0,
            self.dims - 1,
        )
        gx, gy = np.meshgrid(
            np.arange(c0[0], c1[0] + 1), np.arange(c0[1], c1[1] + 1), indexing="ij"
        )
        row = (gx.ravel() * self.dims[1] + gy.ravel()) * self.dims[2]
        start = np.searchsorted(self.keys, row + c0[2], side="left")
        stop = np.searchsorted(self.keys, row + c1[2], side="right")
        keep = stop > start
        return _kernel.near_polyline(
            self.sorted_points,
            self.order,
            start[keep],
            stop[keep],
            np.ascontiguousarray(path, dtype=np.float64),
            reach,
        )


def _candidates(
    zones: Sequence[Zone], margin: float, points: np.ndarray, tree, weights
) -> list[np.ndarray]:
    """Per zone, the indices of the points within ``R + margin`` of its whole path.

    One ball query per zone around its path (all zones in one call to the KD-tree, on every
    core), then an exact distance filter: to the segment for a line, to a dense sampling of
    the arc (with its sampling tolerance) for an arc.
    """
    if isinstance(tree, GridIndex):
        out = []
        for zone, weight in zip(zones, weights, strict=True):
            reach = zone.radius + margin
            if zone.motion == "line":
                path = np.stack([zone.center, zone.center + zone.translation])
            else:
                spacing = 0.25 * zone.radius
                path = zone.path_samples(spacing)
                reach += 0.5 * spacing
            idx = tree.near_path(path, reach)
            if weight is not None and len(idx):
                idx = idx[weight[idx] > 0.0]
            out.append(idx)
        return out
    # per zone: centre and radius of a ball around its whole path, path samples of an arc
    shapes: list[tuple[np.ndarray, float, np.ndarray | None, float]] = []
    for zone in zones:
        reach = zone.radius + margin
        if zone.motion == "line":
            a, v = zone.center, zone.translation
            shapes.append((a + 0.5 * v, 0.5 * float(np.linalg.norm(v)) + reach, None, 0.0))
        else:
            spacing = 0.25 * zone.radius
            samples = zone.path_samples(spacing)
            centre = samples.mean(axis=0)
            rad = float(np.linalg.norm(samples - centre, axis=1).max()) + reach + spacing
            shapes.append((centre, rad, samples, spacing))
    centres = np.array([c for c, _, _, _ in shapes])
    radii = np.array([r for _, r, _, _ in shapes])
    if tree is None:
        d2 = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
        hits = [np.flatnonzero(d2[:, j] <= radii[j] ** 2) for j in range(len(zones))]
    elif isinstance(tree, GridIndex):
        hits = [tree.ball(c, r) for c, r in zip(centres, radii, strict=True)]
    else:
        hits = tree.query_ball_point(centres, radii, return_sorted=False, workers=-1)
    out = []
    for zone, (_, _, arc, spacing), hit, weight in zip(zones, shapes, hits, weights, strict=True):
        idx = np.asarray(hit, dtype=np.int64)
        if len(idx):
            p = points[idx]
            reach = zone.radius + margin
            if zone.motion == "line":
                a, v = zone.center, zone.translation
                vv = float(np.dot(v, v))
                t = np.clip((p - a) @ v / vv, 0.0, 1.0) if vv > 0 else np.zeros(len(p))
                idx = idx[((p - a - t[:, None] * v) ** 2).sum(axis=1) < reach * reach]
            else:
                tol = reach + 0.5 * spacing
                near = np.zeros(len(p), dtype=bool)
                # few samples; keeps memory at O(len(p))
                for sample in arc if arc is not None else ():
                    near |= ((p - sample) ** 2).sum(axis=1) < tol * tol
                idx = idx[near]
            if weight is not None and len(idx):
                idx = idx[weight[idx] > 0.0]
        out.append(idx)
    return out


# First culling margin, in units of the largest single zone's motion bound: points rarely
# travel farther (overlapping zones add up); when they do, the run is redone (exact either way).
_MARGIN_FACTOR = 1.0
# Up to this many point-zone pairs the dense kernel (no culling) is the faster one.
_DENSE_MAX_PAIRS = 60_000


@dataclass(frozen=True)
class ZoneArrays:
    """Zones as arrays, for the dense kernel; motion may carry a leading batch axis ``B``.

    Attributes
    ----------
    centre : (Z, 3) float
    metric : (Z, 3, 3) float
        Normalised distance ``|metric @ (x - c)|`` (``I / R`` for a sphere).
    falloff : (Z,) int
        Index into :data:`FALLOFFS`.
    is_arc : (Z,) bool
    pivot, axis : (Z, 3) float
        Arc axis through the pivot (unit ``axis``; zeros for line zones).
    translation : (B, Z, 3) float
        Total translation of line zones (zeros for arcs).
    angle : (B, Z) float
        Total angle of arc zones (zeros for lines).
    """

    centre: np.ndarray
    metric: np.ndarray
    falloff: np.ndarray
    is_arc: np.ndarray
    pivot: np.ndarray
    axis: np.ndarray
    translation: np.ndarray
    angle: np.ndarray

    @classmethod
    def from_zones(cls, zones: Sequence[Zone]) -> ZoneArrays:
        z = list(zones)
        arc = np.array([q.motion == "arc" for q in z], dtype=bool)
        return cls(
            centre=np.array([q.center for q in z]).reshape(-1, 3),
            metric=np.array(
                [q.metric if q.metric is not None else np.eye(3) / q.radius for q in z]
            ).reshape(-1, 3, 3),
            falloff=np.array([FALLOFF_CODES[q.falloff] for q in z], dtype=np.int64),
            is_arc=arc,
            pivot=np.array([q.pivot if q.motion == "arc" else np.zeros(3) for q in z]).reshape(
                -1, 3
            ),
            axis=np.array([q.axis if q.motion == "arc" else np.zeros(3) for q in z]).reshape(-1, 3),
            translation=np.array(
                [q.translation if q.motion == "line" else np.zeros(3) for q in z]
            ).reshape(1, -1, 3),
            angle=np.array([q.angle if q.motion == "arc" else 0.0 for q in z]).reshape(1, -1),
        )

    def with_motion(self, translation: np.ndarray, angle: np.ndarray) -> ZoneArrays:
        """The same zones with other motions, ``(B, Z, 3)`` and ``(B, Z)``."""
        return replace(
            self,
            translation=np.asarray(translation, dtype=np.float64),
            angle=np.asarray(angle, dtype=np.float64),
        )


def _rotate_batch(
    points: np.ndarray, pivot: np.ndarray, axis: np.ndarray, angles: np.ndarray
) -> np.ndarray:
    """Rodrigues rotation, broadcasting: points (..., 3), pivot/axis (..., 3), angles (...)."""
    r = points - pivot
    cos = np.cos(angles)[..., None]
    sin = np.sin(angles)[..., None]
    dot = (r * axis).sum(-1, keepdims=True)
    return pivot + r * cos + np.cross(axis, r) * sin + axis * dot * (1.0 - cos)


def warp_dense(
    points, arrays: ZoneArrays, steps: int, weights=None, compiled: bool | None = None
) -> np.ndarray:
    """The warp of :func:`warp` without culling, for few points, over a batch of motions.

    Parameters
    ----------
    points : (P, 3) float
    arrays : ZoneArrays
        ``B`` motions of the same ``Z`` zones.
    steps : int
    weights : (Z, P) float or None
        Restriction weights (see :func:`warp`).
    compiled : bool, optional
        Use the compiled loop (default when numba is available) or the numpy one, which is
        the tested reference.

    Returns
    -------
    (B, P, 3) float
        The points warped by each of the ``B`` motions.
    """
    pts = check_points(points)
    steps = _check_steps(steps)
    a = arrays
    n_batch = a.translation.shape[0]
    y = np.broadcast_to(pts, (n_batch,) + pts.shape).copy()
    if len(a.centre) == 0 or len(pts) == 0:
        return y
    dv = a.translation / steps
    dth = a.angle / steps
    if compiled is None:
        compiled = _kernel.compiled_dense_steps is not None
    if compiled:
        line = ~a.is_arc
        w = (
            np.ones((len(a.centre), len(pts)))
            if weights is None
            else np.ascontiguousarray(weights, dtype=np.float64)
        )
        _kernel.compiled_dense_steps(
            y,
            a.centre,
            a.metric,
            a.falloff,
            a.is_arc,
            a.pivot,
            a.axis,
            np.ascontiguousarray(dv * line[None, :, None]),
            np.ascontiguousarray(dth * a.is_arc[None, :]),
            w,
            steps,
        )
        return y
    c = np.broadcast_to(a.centre, (n_batch,) + a.centre.shape).copy()
    w_restrict = None if weights is None else np.asarray(weights, dtype=np.float64).T
    codes = a.falloff
    uniform = codes.min() == codes.max()
    arcs = np.flatnonzero(a.is_arc)
    line_dv = dv * (~a.is_arc)[None, :, None]
    for _ in range(steps):
        diff = y[:, :, None, :] - c[:, None, :, :]  # (B, P, Z, 3)
        # metric @ diff for every (b, p, z), as three broadcast products (einsum is slower).
        q = (
            diff[..., 0, None] * a.metric[:, :, 0]
            + diff[..., 1, None] * a.metric[:, :, 1]
            + diff[..., 2, None] * a.metric[:, :, 2]
        )
        s = np.sqrt((q * q).sum(-1))  # (B, P, Z)
        if uniform:
            w = falloff_weight(FALLOFFS[codes[0]], s)
        else:
            w = np.zeros_like(s)
            for k in np.unique(codes):
                sel = codes == k
                w[..., sel] = falloff_weight(FALLOFFS[k], s[..., sel])
        if w_restrict is not None:
            w *= w_restrict
        step = np.matmul(w, line_dv)  # (B, P, Z) @ (B, Z, 3)
        if len(arcs):
            ya = y[:, :, None, :]
            rot = _rotate_batch(ya, a.pivot[arcs], a.axis[arcs], w[:, :, arcs] * dth[:, None, arcs])
            # Only points inside an arc zone rotate: pivot + (y - pivot) - y is not exactly
            # zero, so an unmasked difference would nudge every point outside by rounding.
            step += np.where(w[:, :, arcs, None] > 0.0, rot - ya, 0.0).sum(axis=2)
        y += step
        c += line_dv
        if len(arcs):
            c[:, arcs] = _rotate_batch(c[:, arcs], a.pivot[arcs], a.axis[arcs], dth[:, arcs])
    return y


def warp(points, zones: Sequence[Zone], steps: int, weights=None, tree=None) -> np.ndarray:
    """Move points with zones that advance together in ``steps`` equal steps.

    Parameters
    ----------
    points : (n, 3) float
        Positions to deform (vertices, landmarks, polyline points: all alike).
    zones : sequence of Zone
    steps : int
        The step count ``N`` (>= 1). ``N = 1`` is the paper's one-shot Figure 6.
    weights : sequence of ((n,) float in [0, 1], LazyWeights or None), optional
        Restriction weight per zone and point, evaluated on the neutral positions; it
        multiplies the falloff, so 0 means the zone cannot move that point.
        :class:`LazyWeights` are evaluated at the points a zone may reach only.
    tree : GridIndex or scipy.spatial.cKDTree, optional
        A spatial index over ``points``, built once per mesh (``TriMesh.warp_index``); a
        :class:`GridIndex` is built on demand for large inputs.

    Returns
    -------
    (n, 3) float
        The warped positions (a new array).
    """
    pts = check_points(points)
    steps = _check_steps(steps)
    zones = list(zones)
    for z in zones:
        if not isinstance(z, Zone):
            raise ValueError(f"expected Zone objects, got {type(z).__name__}")
    weights = _check_weights(weights, len(zones), len(pts), lazy=True)
    out = pts.copy()
    if not zones or len(pts) == 0:
        return out
    if tree is None and len(pts) * len(zones) <= _DENSE_MAX_PAIRS:
        dense_w = None
        if any(w is not None for w in weights):
            every = np.arange(len(pts))
            dense_w = np.stack(
                [np.ones(len(pts)) if w is None else np.asarray(w[every]) for w in weights]
            )
        return warp_dense(pts, ZoneArrays.from_zones(zones), steps, dense_w)[0]
    if tree is None and len(pts) > _BRUTE_FORCE_MAX:
        tree = GridIndex(pts)
    elif tree is not None and tree.n != len(pts):
        raise ValueError(f"the spatial index holds {tree.n} points but {len(pts)} were given")

    return _warp_culled(pts, zones, steps, weights, tree, out)


def _warp_culled(pts, zones, steps, weights, tree, out, kernel=None) -> np.ndarray:
    """The culled warp: only candidate points are touched.

    Candidates of a zone are the points within ``R + m`` of its path. The margin ``m`` is
    checked after the run rather than bounded before it: a point that started farther than
    ``R + m`` from a zone's path and travelled at most ``m`` was never inside that zone, so
    if no point travelled farther than ``m`` the result is exact; otherwise the warp runs
    again with a margin a quarter above the longest travel.
    """
    arrays = ZoneArrays.from_zones(zones)
    dv = arrays.translation[0] / steps
    dth = arrays.angle[0] / steps
    if kernel is None:
        kernel = _kernel.compiled_steps or _steps_numpy
    margin = _MARGIN_FACTOR * max(z.motion_bound() for z in zones)
    while True:
        cand = _candidates(zones, margin, pts, tree, weights)
        sizes = np.array([len(c) for c in cand])
        if sizes.sum() == 0:
            return out
        entry_pt = np.concatenate(cand)
        zone_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        # Active points and each entry's row among them (a mask, cheaper than np.unique).
        mark = np.zeros(len(pts), dtype=bool)
        mark[entry_pt] = True
        active = np.flatnonzero(mark)
        row = np.empty(len(pts), dtype=np.int64)
        row[active] = np.arange(len(active))
        entry_loc = row[entry_pt]
        entry_w = np.ones(len(entry_pt))
        for j, w in enumerate(weights):
            if w is not None:
                entry_w[zone_start[j] : zone_start[j + 1]] = w[cand[j]]
        y = pts[active].copy()
        travel = np.zeros(len(active))
        kernel(
            y,
            entry_loc,
            zone_start,
            entry_w,
            arrays.centre,
            arrays.metric,
            arrays.falloff,
            arrays.is_arc,
            dv,
            arrays.pivot,
            arrays.axis,
            dth,
            steps,
            travel,
        )
        longest = float(travel.max())
        if longest <= margin:
            out[active] = y
            return out
        margin = 1.25 * longest


def _steps_numpy(
    y,
    entry_loc,
    zone_start,
    entry_w,
    centres,
    metric,
    falloff,
    is_arc,
    dv,
    pivot,
    axis,
    dth,
    steps,
    path_len,
):
    """The numpy version of :func:`app.deform._kernel._steps` (same arguments)."""
    n_zones = len(centres)
    entry_zone = np.repeat(np.arange(n_zones), np.diff(zone_start))
    c = centres.copy()
    codes = np.asarray(falloff)
    arcs = np.flatnonzero(is_arc)
    line_dv = dv * (~np.asarray(is_arc))[:, None]
    for _ in range(steps):
        diff = y[entry_loc] - c[entry_zone]
        m = metric[entry_zone]
        q = (
            diff[:, 0, None] * m[:, :, 0]
            + diff[:, 1, None] * m[:, :, 1]
            + diff[:, 2, None] * m[:, :, 2]
        )
        s = np.sqrt((q * q).sum(axis=1))
        inside = np.flatnonzero(s < 1.0)
        if len(inside):
            zi = entry_zone[inside]
            w = np.empty(len(inside))
            for k in np.unique(codes[zi]):
                sel = codes[zi] == k
                w[sel] = falloff_weight(FALLOFFS[k], s[inside[sel]])
            w *= entry_w[inside]
            disp = w[:, None] * line_dv[zi]
            for j in arcs:
                sel = np.flatnonzero((zi == j) & (w > 0))
                if len(sel):
                    p0 = y[entry_loc[inside[sel]]]
                    disp[sel] = _rotate(p0, pivot[j], axis[j], dth[j] * w[sel]) - p0
            loc = entry_loc[inside]
            acc = np.empty((len(y), 3))
            for k in range(3):
                acc[:, k] = np.bincount(loc, weights=disp[:, k], minlength=len(y))
            y += acc
            path_len += np.sqrt((acc * acc).sum(axis=1))
        c += line_dv
        for j in arcs:
            c[j] = _rotate(c[j][None, :], pivot[j], axis[j], np.array([dth[j]]))[0]


def warp_sequential(
    points, zones: Sequence[Zone], steps: int, weights=None, tree: cKDTree | None = None
) -> np.ndarray:
    """Apply the zones one after another, each with its full ``steps``.

    This is a different, order-dependent operator, offered for comparison and for artists who
    want to layer moves; :func:`warp` is the method's operator.
    """
    weights = _check_weights(weights, len(zones), len(check_points(points)))
    out = check_points(points).copy()
    for z, w in zip(zones, weights, strict=True):
        out = warp(out, [z], steps, None if w is None else [w])
    return out
