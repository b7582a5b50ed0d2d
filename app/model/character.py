"""A landmarked model (the base or a target) and what rules need from it.

A :class:`Character` owns a mesh and its landmarks and caches what is expensive to derive on
its neutral shape: the face frame, the KD-tree, the geodesic solver, measure polylines and the
upper/lower side labels of its openings. Zone rules are evaluated against it.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from app.core.errors import InputError
from app.core.mesh import TriMesh
from app.deform._arrays import unique
from app.deform.falloff import falloff_weight
from app.deform.features import slit_margins
from app.deform.frame import DegenerateFrameError, FaceFrame, face_frame
from app.deform.geodesic import GeodesicPaths
from app.deform.warp import Zone
from app.model.rules import Direction, Expression, MeasureDef, PointRef, Restriction, ZoneRule

# Landmarks the face frame is built from; "sn" may be replaced by "gn".
FRAME_LANDMARKS = ("ex_r", "ex_l", "n", "sn")

# An opening's margins are measured from their middle part: the vertices farther than this
# share of the corner-to-corner distance from both corners (see Character._middle).
CORNER_SHARE = 0.45
# Two landmarks face each other across an opening when the way between them over the surface
# is at least this many times their straight distance (see Character.opening_margins).
DETOUR = 1.5
# Above this many vertices the sides of a restriction are measured only as far over the surface
# as the vertices asked about (Character.surface_side_at), not over the whole mesh.
BOUNDED_ABOVE = 100_000


class Character:
    """A mesh with landmarks.

    Parameters
    ----------
    mesh : TriMesh
    landmarks : LandmarkSet (mapping of code -> SurfacePoint with a ``point``)
    name : str, optional
        Used in messages; defaults to the mesh's name.
    """

    def __init__(self, mesh: TriMesh, landmarks, name: str | None = None):
        self.mesh = mesh
        self.landmarks = landmarks
        self.name = name or mesh.name
        self._polylines: dict[tuple, np.ndarray] = {}
        self._sides: dict[tuple, np.ndarray] = {}
        self._bounded: dict[tuple, tuple[float, np.ndarray]] = {}  # see _bounded_distance

    def drop_caches(self) -> None:
        """Forget the surface's distance fields, paths and indices (built again if asked) and
        the mesh's (:meth:`TriMesh.drop_caches`): what a batch frees once a target is cloned."""
        for name in ("geodesics", "_edge_graph"):
            self.__dict__.pop(name, None)
        self._polylines.clear()
        self._sides.clear()
        self._bounded.clear()
        self.mesh.drop_caches()

    # -- landmarks ---------------------------------------------------------------------------
    def has(self, code: str) -> bool:
        return code in self.landmarks

    def point(self, code: str) -> np.ndarray:
        """Neutral position of a landmark, ``(3,)``."""
        if code not in self.landmarks:
            raise InputError(f"{self.name}: landmark {code!r} is not placed")
        return np.asarray(self.landmarks[code].point, dtype=np.float64)

    def missing(self, codes) -> list[str]:
        return sorted(c for c in codes if c not in self.landmarks)

    @cached_property
    def frame(self) -> FaceFrame:
        lower = "sn" if self.has("sn") or not self.has("gn") else "gn"
        codes = ("ex_r", "ex_l", lower, "n")
        missing = self.missing(codes)
        if missing:
            raise InputError(f"{self.name}: the face frame needs landmarks {', '.join(missing)}")
        try:
            return face_frame(*(self.point(c) for c in codes), names=codes)
        except DegenerateFrameError as exc:
            raise InputError(f"{self.name}: {exc}") from None

    # -- derived on the neutral surface ------------------------------------------------------
    @cached_property
    def geodesics(self) -> GeodesicPaths:
        return GeodesicPaths(self.mesh.vertices, self.mesh.faces, edges=self.mesh.edges)

    def polyline(self, a: str, b: str) -> np.ndarray:
        """Surface polyline from landmark ``a`` to ``b`` on the neutral mesh, ``(k, 3)``."""
        key = (a, b)
        if key not in self._polylines:
            try:
                self._polylines[key] = self.geodesics.path(self.point(a), self.point(b))
            except ValueError as exc:
                raise InputError(f"{self.name}: no surface path from {a} to {b}: {exc}") from None
        return self._polylines[key]

    @cached_property
    def _edge_graph(self):
        e = self.mesh.edges
        w = np.linalg.norm(self.mesh.vertices[e[:, 0]] - self.mesh.vertices[e[:, 1]], axis=1)
        n = self.mesh.n_vertices
        w = np.maximum(w, 1e-300)  # csgraph drops explicit zeros; keep coincident vertices linked
        return coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()

    def surface_side(self, closer_to: str, than: str) -> np.ndarray:
        """Per vertex, ``q = (d_than - d_closer) / (d_than + d_closer)`` in [-1, 1].

        ``d`` is the distance over the surface (along mesh edges): ``q > 0`` where the vertex
        is closer to ``closer_to``, measured from the triangles the two landmarks sit on.
        When the landmarks face each other across an opening of the mesh (a mouth slit, an
        eyelid gap: see :meth:`opening_margins`), the same ratio measured from the opening's
        two margins, ``qm``, leads: ``q = qm + (1 - |qm|) q_landmarks``. A margin's vertices
        are then wholly on their side (``qm = ±1``) wherever the landmarks sit on the lips; at
        the corners (``qm = 0``) and away from the opening, where the margins tell the sides
        apart less and less, the landmarks' broad field takes over. Vertices reached from
        neither side (another part) get -1.
        """
        key = (closer_to, than)
        if key not in self._sides:
            q = self._side_from(self._distance_to(closer_to), self._distance_to(than))
            margins = self.opening_margins(closer_to, than)
            if margins is not None:
                qm = self._side_from(*(self._distance_from(self._middle(m)) for m in margins))
                q = qm + (1.0 - np.abs(qm)) * q
            self._sides[key] = q
        return self._sides[key]

    def surface_side_at(self, closer_to: str, than: str, ids: np.ndarray) -> np.ndarray:
        """:meth:`surface_side` at the vertices ``ids`` only, ``(k,)``: the same values.

        On a large mesh the distances over the surface are then searched only as far as these
        vertices need (:meth:`_bounded_distance`), not over the whole mesh; once the whole
        field is known (or the mesh is small) it is read from it.
        """
        ids = np.asarray(ids, dtype=np.int64)
        key = (closer_to, than)
        if key in self._sides or self.mesh.n_vertices <= BOUNDED_ABOVE:
            return self.surface_side(closer_to, than)[ids]
        need = unique(ids)
        da = self._bounded_distance(("distance", closer_to), need)
        db = self._bounded_distance(("distance", than), need)
        q = self._side_from(da[ids], db[ids])
        margins = self.opening_margins(closer_to, than)
        if margins is not None:
            dm = [self._bounded_distance(("middle", m.tobytes()), need, m) for m in margins]
            qm = self._side_from(dm[0][ids], dm[1][ids])
            q = qm + (1.0 - np.abs(qm)) * q
        return q

    def _bounded_distance(self, key, need: np.ndarray, margin=None) -> np.ndarray:
        """The distance field of ``key`` (``("distance", code)``: from landmark ``code``'s
        triangle; ``("middle", ...)``: from :meth:`_middle` of ``margin``), exact at least at
        the vertices ``need``: Dijkstra stops at a limit (every vertex nearer than the limit
        gets its exact distance, the others inf), doubled until every needed vertex is
        reached, then unlimited (a vertex on another part is never reached). Kept per key with
        its limit; a later call that needs farther vertices searches farther."""
        full = self._sides.get(key) if key[0] == "distance" else None
        if full is not None:
            return full
        sources = self._source_vertices(key[1]) if margin is None else self._middle(margin)
        v = self.mesh.vertices
        got = self._bounded.get(key)
        if got is not None and np.isfinite(got[1][need]).all():
            return got[1]
        start = got[0] * 2.0 if got is not None else None
        if start is None:
            # the nearest source of each needed vertex (a KD-tree: the full need x sources
            # table took seconds and hundreds of MB on a big mesh), measured as before
            _, near = cKDTree(v[sources]).query(v[need])
            reach = np.linalg.norm(v[need] - v[sources][near], axis=1)
            start = 2.0 * float(reach.max()) + 4.0 * self.mesh.longest_edge
        limit = start
        for _ in range(4):
            d = dijkstra(
                self._edge_graph, directed=False, indices=sources, min_only=True, limit=limit
            )
            if np.isfinite(d[need]).all():
                self._bounded[key] = (limit, d)
                return d
            limit *= 2.0
        d = self._distance_from(sources)
        if key[0] == "distance":
            self._sides[key] = d
        self._bounded[key] = (np.inf, d)
        return d

    def _middle(self, margin: np.ndarray) -> np.ndarray:
        """The vertices of a margin farther than CORNER_SHARE of the slit from its corners.

        Measured from the middle part, a margin's side still rises from half-way at a corner
        over a short stretch, instead of switching at the corner's own triangles (which tore
        the triangles at Suzanne's mouth corners and at the base's eye corners).
        """
        v = self.mesh.vertices
        ends = v[[margin[0], margin[-1]]]
        reach = CORNER_SHARE * float(np.linalg.norm(ends[0] - ends[1]))
        far = np.linalg.norm(v[margin][:, None, :] - ends[None], axis=2).min(axis=1) >= reach
        return margin[far] if far.any() else margin[len(margin) // 2 : len(margin) // 2 + 1]

    def _distance_from(self, vertices) -> np.ndarray:
        """Distance over the surface (along mesh edges) from the nearest of ``vertices``."""
        return dijkstra(self._edge_graph, directed=False, indices=vertices, min_only=True)

    def _distance_to(self, code: str) -> np.ndarray:
        """:meth:`_distance_from` the triangle landmark ``code`` sits on (cached)."""
        key = ("distance", code)
        if key not in self._sides:
            self._sides[key] = self._distance_from(self._source_vertices(code))
        return self._sides[key]

    @staticmethod
    def _side_from(da: np.ndarray, db: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            q = (db - da) / (db + da)
        q[~np.isfinite(da)] = -1.0
        q[np.isfinite(da) & ~np.isfinite(db)] = 1.0
        q[(da == 0) & (db == 0)] = 0.0
        return np.clip(np.nan_to_num(q, nan=0.0), -1.0, 1.0)

    def opening_margins(self, closer_to: str, than: str) -> tuple[np.ndarray, np.ndarray] | None:
        """The margins ``(closer_to's, than's)`` of the opening between two landmarks, or None.

        The opening is the boundary loop nearest the landmarks' midpoint, within their distance
        apart, when it lies between them: the way over the surface from one to the other is
        at least DETOUR times the straight distance, since it goes round the opening's corner
        (``ls``/``li`` across the mouth, ``ps``/``pi`` across an eye; never a closed mouth or
        the rim of a mask beside them).
        It is split at its corners (:func:`app.deform.features.slit_margins`); the margin that
        is nearer ``closer_to`` over the surface, on average, is its side. Decided this way,
        a lower lip whose ``li`` sits far down a chin behind a deep crease (Suzanne's) is
        still wholly the lower lip.
        """
        key, other = ("margins", closer_to, than), ("margins", than, closer_to)
        if key not in self._sides:
            if other in self._sides:  # the same opening seen from the other side
                found = self._sides[other]
                self._sides[key] = None if found is None else found[::-1]
            else:
                self._sides[key] = self._find_margins(closer_to, than)
        return self._sides[key]

    def _find_margins(self, closer_to: str, than: str):
        pa, pb = self.point(closer_to), self.point(than)
        mid, sep = 0.5 * (pa + pb), float(np.linalg.norm(pa - pb))
        v = self.mesh.vertices
        best = None
        for loop in self._boundary_loops:
            d = float(np.linalg.norm(v[loop] - mid, axis=1).min())
            if d <= sep and (best is None or d < best[0]):
                best = (d, loop)
        if best is None:
            return None
        if self.mesh.n_vertices > BOUNDED_ABOVE:  # read below at these vertices only
            need = unique(np.concatenate([self._source_vertices(than), best[1]]))
            fields = [self._bounded_distance(("distance", c), need) for c in (closer_to, than)]
        else:
            fields = [self._distance_to(closer_to), self._distance_to(than)]
        to_a, to_b = (np.where(np.isfinite(d), d, np.nan) for d in fields)
        if not np.nanmin(to_a[self._source_vertices(than)]) >= DETOUR * sep:
            return None  # the surface runs straight from one to the other: nothing between
        arcs = slit_margins(v, self.mesh.faces, best[1])
        if arcs is None or min(len(a) for a in arcs) < 3:
            return None
        gap = to_b - to_a  # > 0: nearer closer_to
        score = [float(np.nan_to_num(np.nanmean(gap[a[1:-1]]))) for a in arcs]
        if score[0] == score[1]:
            return None
        return (arcs[0], arcs[1]) if score[0] > score[1] else (arcs[1], arcs[0])

    @cached_property
    def _boundary_loops(self) -> list[np.ndarray]:
        return self.mesh.boundary_loops

    def _source_vertices(self, code: str) -> np.ndarray:
        sp = self.landmarks[code] if code in self.landmarks else None
        if sp is None:
            raise InputError(f"{self.name}: landmark {code!r} is not placed")
        tri = getattr(sp, "triangle", None)
        if tri is not None:
            return np.asarray(self.mesh.faces[int(tri)])
        _, idx = self.mesh.kdtree.query(self.point(code))
        return np.array([int(idx)])

    # -- rule evaluation ---------------------------------------------------------------------
    def resolve_point(self, ref: PointRef, values: dict) -> np.ndarray:
        p = np.mean([self.point(c) for c in ref.landmarks], axis=0)
        if any(ref.offset):
            p = p + self.frame.to_model(ref.offset) * values[ref.offset_unit]
        return p

    def direction(self, d: Direction, origin: np.ndarray) -> np.ndarray:
        if d.kind == "frame":
            v = self.frame.to_model(d.vector)
        else:
            v = self.point(d.landmark) - origin
            if d.kind == "away_from":
                v = -v
        n = np.linalg.norm(v)
        if n < 1e-12 * self.frame.scale:
            raise InputError(
                f"{self.name}: zone direction towards {d.landmark!r} is undefined "
                "(the landmark is at the zone centre)"
            )
        return v / n

    def build_zone(self, rule: ZoneRule, values: dict, scale: float = 1.0, tilt=(0.0, 0.0)) -> Zone:
        """The zone a rule gives on this character.

        ``scale`` multiplies the amount (or the angle), ``tilt`` turns a line direction within
        the plane normal to it (the cloning solve's free parameters).
        """
        c = self.resolve_point(rule.centre, values)
        r = rule.radius.factor * values[rule.radius.measure]
        if not r > 0:
            raise InputError(
                f"zone {rule.id!r}: its radius {rule.radius.factor:g} x "
                f"{rule.radius.measure} is {r:g} on {self.name} (the measure's "
                "sign or size differs from the base's: check its landmarks)"
            )
        if rule.motion == "line":
            d = self.direction(rule.direction, c)
            if tilt[0] or tilt[1]:
                e1, e2 = _normal_basis(d)
                d = d + tilt[0] * e1 + tilt[1] * e2
                d /= np.linalg.norm(d)
            motion = dict(translation=d * rule.amount.factor * values[rule.amount.measure] * scale)
        else:
            motion = dict(
                motion="arc",
                pivot=self.resolve_point(rule.pivot, values),
                axis=self.frame.to_model(rule.axis),
                angle=np.radians(rule.angle_deg) * scale,
            )
        if rule.shape is not None:
            return Zone.ellipsoid(
                c, np.asarray(rule.shape) * r, self.frame.axes, falloff=rule.falloff, **motion
            )
        return Zone(center=c, radius=r, falloff=rule.falloff, **motion)

    def restriction_weight(
        self,
        res: Restriction,
        points: np.ndarray,
        values: dict,
        vertex_ids: np.ndarray | None = None,
    ) -> np.ndarray:
        """Weight in [0, 1] per neutral point: 0 where the zone may not move the point.

        ``vertex_ids`` gives, for points that are mesh vertices, their index (faster and
        exact); other points take the side of their nearest vertex.
        """
        if res.kind == "surface":
            if vertex_ids is None:
                _, vertex_ids = self.mesh.kdtree.query(points)
            q = self.surface_side_at(*res.landmarks, vertex_ids)
            if res.softness > 0:
                keep = falloff_weight(
                    "smoothstep", np.clip((res.softness - q) / (2 * res.softness), 0.0, 1.0)
                )
            else:
                keep = q > 0
        else:
            p0, p1, p2 = (self.point(c) for c in res.landmarks)
            nrm = np.cross(p1 - p0, p2 - p0)
            if np.linalg.norm(nrm) < 1e-9 * self.frame.scale**2:
                raise InputError(
                    f"{self.name}: restriction plane through "
                    f"{', '.join(res.landmarks)} is degenerate (collinear)"
                )
            if np.dot(nrm, self.frame.axis("y")) < 0:
                nrm = -nrm
            above = (points - p0) @ nrm > 0
            keep = above if res.keep == "above" else ~above
        w = keep.astype(np.float64)
        if res.within is not None:
            centre = (
                self.resolve_point(res.centre, values)
                if res.centre is not None
                else np.mean([self.point(c) for c in res.landmarks], axis=0)
            )
            r_in = res.within.factor * values[res.within.measure]
            dist = np.linalg.norm(points - centre, axis=1)
            if res.ramp > 0:
                s = np.clip((dist - r_in) / (r_in * res.ramp), 0.0, 1.0)
                free = 1.0 - falloff_weight("smoothstep", s)  # 0 inside, 1 beyond the ramp
            else:
                free = (dist >= r_in).astype(np.float64)
            w = np.maximum(w, free)
        return w

    def zones_and_weights(
        self,
        expr: Expression,
        values: dict,
        points: np.ndarray,
        params=None,
        intensity: float = 1.0,
        vertex_ids=None,
    ):
        """Zones of ``expr`` and their restriction weights over ``points`` (neutral)."""
        zones, weights = [], []
        for i, rule in enumerate(expr.zones):
            scale, tilt = intensity, (0.0, 0.0)
            if params is not None:
                scale *= params[i][0]
                tilt = params[i][1]
            zones.append(self.build_zone(rule, values, scale, tilt))
            weights.append(
                None
                if rule.restriction is None
                else self.restriction_weight(rule.restriction, points, values, vertex_ids)
            )
        return zones, weights


def _normal_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to the unit vector ``d`` and to each other."""
    helper = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def measure_value(m: MeasureDef, pos: dict, frame: FaceFrame, polyline=None) -> float:
    """Value of a measure given landmark positions (``code -> (3,)``) and, for a tangential
    measure, its (warped) polyline."""
    from app.deform import measures as ms

    if m.kind == "distance":
        return ms.distance(pos[m.landmarks[0]], pos[m.landmarks[1]])
    if m.kind == "axial":
        return ms.axial(pos[m.landmarks[0]], pos[m.landmarks[1]], frame.axis(m.axis))
    if m.kind == "tangential":
        return ms.polyline_length(polyline)
    if m.kind == "axis_angle":
        return ms.axis_angle(pos[m.landmarks[0]], pos[m.landmarks[1]], frame.axis(m.axis))
    return ms.angle(*(pos[c] for c in m.landmarks))
