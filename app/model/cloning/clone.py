"""Cloning an expression onto a target: the regularised solve of the zones' scales (and the
directions the rules leave free), and the per-measure report of what it reached."""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, replace

import numpy as np

from app.core.errors import InputError
from app.deform._arrays import unique
from app.deform.compression import guard_compression
from app.deform.contact import separate_sheets
from app.deform.geometry import creased_faces
from app.deform.intersect import created_intersections, moved_faces
from app.deform.measures import (
    MeasureRefused,
    check_proportionable,
    is_length,
)
from app.deform.solve import solve_parameters
from app.deform.untangle import cut_seams, surface_damage_of, untangle
from app.deform.warp import ZoneArrays, warp_dense
from app.model.character import Character
from app.model.cloning.options import (
    DEFAULT_OPTIONS,
    CloneOptions,
    tolerance,
)
from app.model.cloning.placement import place_zones, placed_mirrored_centres
from app.model.cloning.probe import NeutralValues, Probe
from app.model.cloning.reach import scale_limits
from app.model.cloning.record import (
    _check_landmarks,
    apply_expression,
)
from app.model.cloning.symmetry import (
    asymmetry,
    catalog_of,
    mirror_partners,
    target_asymmetry,
)
from app.model.cloning.verdicts import Verdict, verdict
from app.model.library import Library
from app.model.rules import Expression


@dataclass
class MeasureResidual:
    """How well one measure's stored proportion is reproduced on the target."""

    measure: str
    kind: str
    stored: float  # the base's proportion (ratio, or radians for angles)
    initial: float  # the proportion the rules give before the solve
    achieved: float  # after the solve
    tolerance: float
    refused: str = ""  # why it could not be evaluated on the target, if so
    role: str = "reached"  # or "held": moved on the base but changed less than the tolerance

    @property
    def error(self) -> float:
        return self.achieved - self.stored

    @property
    def ok(self) -> bool:
        return not self.refused and abs(self.error) <= self.tolerance * (1 + 1e-9)

    def to_dict(self) -> dict:
        d = {
            "measure": self.measure,
            "kind": self.kind,
            "stored": self.stored,
            "initial": self.initial,
            "achieved": self.achieved,
            "error": self.error,
            "tolerance": self.tolerance,
            "ok": self.ok,
            "unit": "ratio" if is_length(self.kind) else "radians",
            "role": self.role,
        }
        if self.refused:
            d["refused"] = self.refused
        return d


@dataclass
class CloneResult:
    expression: str
    vertices: np.ndarray
    params: list  # per zone (scale, (tilt_a, tilt_b))
    residuals: list[MeasureResidual]
    solve_seconds: float
    evaluations: int
    residual: bool = False  # a capture's per-vertex residual was added (not rules)
    # Triangles the clone turned over / made cross another (None: not checked, see
    # check_surface; the jobs check every clone they make).
    folded_triangles: int | None = None
    intersecting_triangles: int | None = None
    folds_at_openings: int = 0  # of the folded triangles, those at the lips' or lids' lines
    squeezed_triangles: int = 0  # squeezed below the floor before the guard relaxed them
    pressed_pairs: int = 0  # triangle pairs pressed through each other, pushed back
    drawn_back: int = 0  # triangles still folded or crossing after that, motion drawn back
    mix_drawn_back: int = 0  # damaged triangles of mixes with other clones it was drawn back for
    # ... of which where an opening's two margins meet (lips or lids pressing through)
    crossings_at_openings: int | None = None
    # The solve's settings the clone was made with (the verdict weighs measures as they did).
    options: CloneOptions | None = None

    @property
    def ok(self) -> bool:
        """Every measure the expression reaches is within its tolerance."""
        return all(r.ok for r in self.residuals if r.role == "reached")

    @property
    def verdict(self) -> Verdict:
        """Whether it reads, in words (:func:`app.model.cloning.verdicts.verdict`)."""
        return verdict(self, self.options)

    def to_dict(self) -> dict:
        judged = self.verdict
        return {
            "expression": self.expression,
            "ok": self.ok,
            "verdict": judged.word,
            "reasons": list(judged.reasons),
            "solve_seconds": self.solve_seconds,
            "evaluations": self.evaluations,
            "residual_applied": self.residual,
            "folded_triangles": self.folded_triangles,
            "folds_at_openings": self.folds_at_openings,
            "squeezed_triangles_relaxed": self.squeezed_triangles,
            "pressed_pairs_separated": self.pressed_pairs,
            "damaged_triangles_drawn_back": self.drawn_back,
            "mixed_damaged_triangles_drawn_back": self.mix_drawn_back,
            "intersecting_triangles": self.intersecting_triangles,
            "crossings_at_openings": self.crossings_at_openings,
            "zones": [
                {"scale": float(s), "tilt": [float(t[0]), float(t[1])]} for s, t in self.params
            ],
            "measures": [r.to_dict() for r in self.residuals],
        }


# Where the two margins of an opening meet: the lip line and the lid lines, as polylines of
# landmarks (corner, middle, corner).
OPENING_LINES = (
    ("ch_r", "sto", "ch_l"),
    ("ex_r", "ps_r", "en_r"),
    ("ex_r", "pi_r", "en_r"),
    ("ex_l", "ps_l", "en_l"),
    ("ex_l", "pi_l", "en_l"),
)
AT_OPENING = 0.15  # iod: a crossing this close to an opening's line is the margins meeting


def _distance_to_lines(points: np.ndarray, target: Character, lines=OPENING_LINES) -> np.ndarray:
    """Distance of each point to the nearest of ``lines`` (landmark polylines; default the
    opening lines) on ``target`` (inf: none whose landmarks are all placed)."""
    out = np.full(len(points), np.inf)
    for line in lines:
        if not all(target.has(c) for c in line):
            continue
        for a, b in zip(line[:-1], line[1:], strict=True):
            pa, pb = target.point(a), target.point(b)
            ab = pb - pa
            t = np.clip((points - pa) @ ab / max(float(ab @ ab), 1e-300), 0.0, 1.0)
            out = np.minimum(out, np.linalg.norm(points - (pa + t[:, None] * ab), axis=1))
    return out


def _damage(target: Character, vertices: np.ndarray) -> tuple[int, int, int, int]:
    """``(folded, intersecting, crossings at openings, folds at openings)``: one pass of the
    surface check (see :func:`surface_damage` and :func:`folds_at_openings`)."""
    mesh = target.mesh
    index = mesh.triangle_spheres  # cached: the checks cost in proportion to what moved
    moved = moved_faces(mesh.vertices, vertices, mesh.faces)
    around = unique(mesh.faces_around(unique(mesh.faces[moved])))  # and their neighbours
    folded = np.flatnonzero(
        creased_faces(mesh.vertices, vertices, mesh.faces, around, index.median_area)
    )
    crossing = created_intersections(
        mesh.vertices, vertices, mesh.faces, 1e-9 * target.frame.scale, index=index
    )
    reach = AT_OPENING * target.frame.scale
    at = [
        int(
            (_distance_to_lines(mesh.vertices[mesh.faces[ids]].mean(axis=1), target) <= reach).sum()
        )
        if len(ids)
        else 0
        for ids in (crossing, folded)
    ]
    return len(folded), int(len(crossing)), at[0], at[1]


def surface_damage(target: Character, vertices: np.ndarray) -> tuple[int, int, int]:
    """``(folded, intersecting, at_openings)`` triangles of ``vertices`` on ``target``'s mesh:
    folded over onto their neighbours (:func:`app.deform.geometry.creased_faces`; a region
    turned as a whole, a lid rolled over the eye, is not folded); crossing a
    triangle they did not cross in the neutral
    (:func:`app.deform.intersect.created_intersections`); and of those, the ones within
    :data:`AT_OPENING` iod of an opening's line (:data:`OPENING_LINES`), where the lips or the
    lids press through each other rather than the surface piercing itself elsewhere."""
    return _damage(target, vertices)[:3]


def folds_at_openings(target: Character, vertices: np.ndarray) -> int:
    """Of the folded triangles (:func:`surface_damage`), those within :data:`AT_OPENING` iod
    of an opening's line: the corners of the lids or lips turned against each other where the
    cut ends, not the skin folding elsewhere."""
    return _damage(target, vertices)[3]


LIP_REACH = 0.5  # iod from the mouth's line (ch_r - sto - ch_l): where the lips are


_MOUTHS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _near_mouth(target: Character) -> np.ndarray | None:
    """Triangles within :data:`LIP_REACH` of the mouth's line (None without its landmarks);
    made once per target (its mesh and mouth landmarks), not per expression."""
    if not all(target.has(c) for c in ("ch_r", "sto", "ch_l")):
        return None
    mesh = target.mesh
    key = (mesh, (target.frame.scale, *(target.point(c).tobytes() for c in OPENING_LINES[0])))
    seen = _MOUTHS.get(target)
    if seen is not None and seen[0][0] is key[0] and seen[0][1] == key[1]:
        return seen[1]
    centres = mesh.vertices[mesh.faces].mean(axis=1)
    d = _distance_to_lines(centres, target, (OPENING_LINES[0],))  # the mouth's line
    near = d <= LIP_REACH * target.frame.scale
    near.setflags(write=False)
    _MOUTHS[target] = (key, near)
    return near


_SEAMS: dict[int, tuple[object, np.ndarray]] = {}
# Above this many vertices the draw-back near cuts (and so the pairwise mix guard) is not run:
# its damage checks follow the moved region, and on the 1M-vertex character (cut eyes and
# mouth) the default library's clone took more than 18 minutes with it, 70 s without
# (benchmarks/bench_big.py; DESIGN-DECISIONS, "No clone folds or pierces").
UNTANGLE_MAX_VERTICES = 300_000


def seam_damage(target: Character):
    """The damage function (:func:`app.deform.untangle.surface_damage_of`) of ``target``'s
    mesh restricted to its cut openings (:func:`app.deform.untangle.cut_seams`), or None
    when the mesh has none (its openings, if any, are the model's own: there the lips'
    separation is enough, and drawing motion back costs the clones their lips and lids), or
    more than :data:`UNTANGLE_MAX_VERTICES` vertices."""
    mesh = target.mesh
    if mesh.n_vertices > UNTANGLE_MAX_VERTICES:
        return None
    got = _SEAMS.get(id(mesh))
    if got is None or got[0] is not mesh:
        got = (mesh, cut_seams(mesh.vertices, mesh.faces))
        if len(_SEAMS) > 16:
            _SEAMS.clear()
        _SEAMS[id(mesh)] = got
    seams = got[1]
    if not seams.any():
        return None
    return surface_damage_of(
        mesh.vertices, mesh.faces, 1e-9 * target.frame.scale, mesh.triangle_spheres, seams
    )


def guard_squeeze(result: CloneResult, target: Character) -> CloneResult:
    """The result made safe to mix and free of pressed-through sheets, with what was done
    counted in :attr:`CloneResult.squeezed_triangles` and :attr:`CloneResult.pressed_pairs`:

    1. the lips pressed through each other pushed back to touch
       (:func:`app.deform.contact.separate_sheets` on the triangles within
       :data:`LIP_REACH` iod of the mouth's line, with the options' ``separate_sheets``; the
       lids are left to meet as the zones close them: pushed apart they stopped a blink 15-20
       % open on the scan);
    2. no triangle squeezed below the options' ``squeeze_floor``
       (:func:`app.deform.compression.guard_compression`; skipped when it is 0);
    3. the sheets separated again where the guard pushed them back through;
    4. with the options' ``untangle``, on a mesh whose openings were cut (:func:`seam_damage`),
       whatever still folds or crosses near the cuts (the lids meeting, the coplanar lips of
       a freshly cut mouth, a crease at a cut's corner) drawn back where it does until it
       does not (:func:`app.deform.untangle.untangle`), counted in
       :attr:`CloneResult.drawn_back`, then the squeeze guard and the draw-back once more
       if the draw-back's fade squeezed skin below the floor.
    """
    opts = result.options or DEFAULT_OPTIONS
    mesh = target.mesh
    verts, squeezed, pressed = result.vertices, 0, 0
    lips = _near_mouth(target) if opts.separate_sheets else None
    # the mesh's cached indices: the work costs in proportion to what moved
    local = {"index": mesh.triangle_spheres, "around": mesh.vertex_faces}

    def squeeze(x: np.ndarray) -> tuple[np.ndarray, int]:
        return guard_compression(
            mesh.vertices,
            x,
            mesh.faces,
            opts.squeeze_floor,
            frames=mesh.squeeze_frames,
            around=mesh.vertex_faces,
        )

    if lips is not None:
        verts, pressed = separate_sheets(mesh.vertices, verts, mesh.faces, where=lips, **local)
    if opts.squeeze_floor:
        verts, squeezed = squeeze(verts)
        if lips is not None and squeezed:
            verts, _ = separate_sheets(mesh.vertices, verts, mesh.faces, where=lips, **local)
    drawn = 0
    damage = seam_damage(target) if opts.untangle else None
    if damage is not None:
        verts, drawn, _ = untangle(mesh.vertices, verts, mesh.faces, damage)
        if drawn and opts.squeeze_floor:  # the draw-back's ramp kept mixable, then clean
            verts, more = squeeze(verts)
            if more:
                squeezed += more
                verts, _, _ = untangle(mesh.vertices, verts, mesh.faces, damage)
    if not squeezed and not pressed and not drawn:
        return result
    return replace(
        result,
        vertices=verts,
        squeezed_triangles=result.squeezed_triangles + squeezed,
        pressed_pairs=result.pressed_pairs + pressed,
        drawn_back=result.drawn_back + drawn,
    )


def check_surface(result: CloneResult, target: Character) -> CloneResult:
    """The result with its folded and intersecting triangles counted (:func:`surface_damage`)."""
    folded, crossing, at_openings, folds_open = _damage(target, result.vertices)
    return replace(
        result,
        folded_triangles=folded,
        folds_at_openings=folds_open,
        intersecting_triangles=crossing,
        crossings_at_openings=at_openings,
    )


class _Solve:
    """The residual function of one expression on one target, and its parameter layout.

    Per zone the parameters are a scale of the rule's own amount (or arc angle) and, where
    the rule allows it, a tilt of its direction (two numbers). The zones' centres, radii and
    restriction weights do not depend on the parameters, so they are computed once; each
    evaluation warps only the probe points, for a whole batch of parameter vectors at once
    (the finite-difference Jacobian is one batch).

    The zones of an expression are not free of each other (DESIGN-DECISIONS, "Scales of many
    zones"); an expression captured from a sculpt has 40+ zones for 10-25 measures, and left
    alone the solve would trade neighbouring zones against each other:

    * :attr:`prior` holds rows ``w (s_i - s_j)`` pulling the scales of overlapping zones
      together (``smooth_weight`` x their overlap) and, on an expression whose mirror-image
      proportions agree within ``near_symmetric`` tolerances, each zone's scale towards the
      scales of the zones at its mirror image (``mirror_weight`` x the overlap of those zones
      with the zone's mirrored sphere);
    * when the expression and the target are both symmetric within ``tie_within`` and
      ``tie_target_within`` tolerances (:func:`asymmetry`, :func:`target_asymmetry`), a zone
      and its mirror partner (:func:`mirror_partners`) share one scale, and their free
      directions mirrored tilts;
      on an asymmetric target (a scan) each side keeps its own scale, as its own proportions
      need;
    * data residuals beyond ``robust_scale`` tolerances count linearly (a soft L1 loss), so a
      measure a target cannot hold (Suzanne's lip stands 0.03 iod in front of its eyes,
      against 0.23 on the ICT face) is not chased at the price of every other.

    The settings named in ``lower_case`` are those of ``options`` (:class:`CloneOptions`,
    default :data:`DEFAULT_OPTIONS`).
    """

    def __init__(
        self,
        expr: Expression,
        target: Character,
        library: Library,
        options: CloneOptions | None = None,
    ):
        opt = self.options = options or DEFAULT_OPTIONS
        self.expr = expr
        self.target = target
        self.values = NeutralValues(target, library)
        self.role = {n: "reached" for n in expr.reached}
        self.role.update({n: "held" for n in expr.held})
        names = [n for n in list(expr.reached) + list(expr.held) if n in expr.proportions]
        self.refused: dict[str, str] = {}
        fit = []
        for n in names:
            m = library.measure(n)
            try:
                check_proportionable(m.kind, self.values[n], target.frame.scale, n)
                fit.append(m)
            except MeasureRefused as exc:
                self.refused[n] = str(exc)
        self.all_names = names
        self.fit = fit
        self.probe = Probe(target, fit) if fit else None
        pts = self.probe.points if self.probe else np.zeros((0, 3))
        zones = place_zones(expr, library, target, self.values, opt)
        self.arrays = ZoneArrays.from_zones(zones)
        # the largest scale each zone may take: no farther than its feature allows (reach)
        self.limit = scale_limits(expr, zones, self.values)
        # Centre and largest semi-axis of every zone on this target.
        self.centres = self.arrays.centre
        self.radii = (
            1.0 / np.linalg.svd(self.arrays.metric, compute_uv=False).min(axis=1)
            if len(zones)
            else np.zeros(0)
        )
        self.weights = None
        if any(z.restriction is not None for z in expr.zones):
            self.weights = np.stack(
                [
                    np.ones(len(pts))
                    if z.restriction is None
                    else target.restriction_weight(z.restriction, pts, self.values)
                    for z in expr.zones
                ]
            )
        self.tol = np.array([tolerance(m.kind) for m in fit])
        self.stored = np.array([expr.proportions[m.name] for m in fit])
        # Residuals are divided by tol / weight. A held measure counts less; so does a reached
        # one the expression changes only a little on the base (a blink moves the brow 2 %
        # while it closes the eye 94 %): the weight grows with the change, from the held
        # weight to 1 at salient_change tolerances, so the expression's intent wins where a
        # target's proportions cannot hold everything.
        change = np.abs(
            self.stored - np.array([1.0 if is_length(m.kind) else 0.0 for m in fit])
        ) / np.maximum(self.tol, 1e-300)
        weight = np.where(
            [self.role[m.name] == "reached" for m in fit],
            np.clip(change / opt.salient_change, opt.held_weight, 1.0),
            opt.held_weight,
        )
        self.scale = self.tol / weight
        self.neutral = np.array([self.values[m.name] for m in fit])
        self.is_length = np.array([is_length(m.kind) for m in fit], dtype=bool)
        self.free_dir = [z.solve_direction and z.motion == "line" for z in expr.zones]
        # Rule amounts and directions on this target, with the tilt basis of each direction.
        t = self.arrays.translation[0]
        self.amount = np.linalg.norm(t, axis=1)
        self.dir0 = np.where(
            self.amount[:, None] > 0, t / np.maximum(self.amount, 1e-300)[:, None], 0.0
        )
        basis = [_normal_basis_or_zero(d) for d in self.dir0]
        self.e1 = np.array([b[0] for b in basis]).reshape(-1, 3)
        self.e2 = np.array([b[1] for b in basis]).reshape(-1, 3)
        self.angle0 = self.arrays.angle[0]
        catalog = catalog_of(target)
        asym = asymmetry(expr, library, catalog)
        self.near_symmetric = asym <= opt.near_symmetric * (1 + 1e-9)
        self.mirrored = placed_mirrored_centres(expr, library, target, self.values, opt)
        tie = (
            opt.mirror_tie
            and asym <= opt.tie_within * (1 + 1e-9)
            and target_asymmetry(self.values, library, catalog)
            <= opt.tie_target_within * (1 + 1e-9)
        )
        self.partner = (
            mirror_partners(expr, self.centres, self.radii, self.mirrored, catalog, opt)
            if tie
            else [None] * len(expr.zones)
        )
        self._layout()
        self.prior = self._smoothness()

    def _layout(self) -> None:
        """Parameter indices per zone: its scale, and its tilt with the map into its basis.

        A zone tied to its mirror partner (of lower index) uses the partner's scale; its
        tilt is the partner's mirrored (``tilt_map`` takes the partner's tilt coordinates to
        the zone's own basis) when both directions are free and mirror images.
        """
        n_zones = len(self.expr.zones)
        x_axis = self.target.frame.axis("x")
        mirror = np.eye(3) - 2.0 * np.outer(x_axis, x_axis)
        self.scale_index = np.zeros(n_zones, dtype=np.int64)
        self.tilt_index: list[int | None] = [None] * n_zones
        self.tilt_map = np.broadcast_to(np.eye(2), (n_zones, 2, 2)).copy()
        self.owns_tilt = [False] * n_zones
        self.param_kind: list[str] = []
        for z in range(n_zones):
            p = self.partner[z]
            if p is not None and p < z:
                self.scale_index[z] = self.scale_index[p]
            else:
                self.scale_index[z] = len(self.param_kind)
                self.param_kind.append("scale")
            if not self.free_dir[z]:
                continue
            if (
                p is not None
                and p < z
                and self.free_dir[p]
                and np.linalg.norm(mirror @ self.dir0[p] - self.dir0[z])
                < self.options.mirror_direction
            ):
                self.tilt_index[z] = self.tilt_index[p]
                me1, me2 = mirror @ self.e1[p], mirror @ self.e2[p]
                self.tilt_map[z] = [
                    [self.e1[z] @ me1, self.e1[z] @ me2],
                    [self.e2[z] @ me1, self.e2[z] @ me2],
                ]
            else:
                self.tilt_index[z] = len(self.param_kind)
                self.owns_tilt[z] = True
                self.param_kind += ["tilt", "tilt"]
        self.n_params = len(self.param_kind)

    def _smoothness(self) -> np.ndarray | None:
        """The rows ``w (s_i - s_j)`` of :attr:`prior` (see the class), or ``None``.

        Two zones overlap by ``1 - d / (r_i + r_j)`` (0 when they do not meet), with ``d``
        the distance of their centres and ``r`` their largest semi-axes on the target.
        """
        opt = self.options
        rows = []
        c, r = self.centres, self.radii
        rsum = r[:, None] + r[None]

        def add(weights):
            for i, j in zip(*np.nonzero(weights), strict=True):
                a, b = self.scale_index[i], self.scale_index[j]
                if a != b:
                    row = np.zeros(self.n_params)
                    row[a], row[b] = 1.0, -1.0
                    rows.append(weights[i, j] * row)

        if opt.smooth_weight and len(c) > 1:
            overlap = np.clip(1.0 - np.linalg.norm(c[:, None] - c[None], axis=-1) / rsum, 0.0, 1.0)
            add(opt.smooth_weight * np.triu(overlap, 1))
        if opt.mirror_weight and len(c) > 1 and self.near_symmetric:
            m = np.where(np.isfinite(self.mirrored), self.mirrored, np.inf)
            overlap = np.clip(1.0 - np.linalg.norm(m[:, None] - c[None], axis=-1) / rsum, 0.0, 1.0)
            np.fill_diagonal(overlap, 0.0)
            add(opt.mirror_weight * overlap)
        return np.array(rows) if rows else None

    def unpack(self, x: np.ndarray) -> list:
        out = []
        for z, si in enumerate(self.scale_index):
            j = self.tilt_index[z]
            tilt = (
                (0.0, 0.0)
                if j is None
                else tuple(float(v) for v in self.tilt_map[z] @ x[j : j + 2])
            )
            out.append((x[si], tilt))
        return out

    def x0(self):
        bounds, tilt = self.options.scale_bounds, self.options.tilt_bound
        x0 = np.array([1.0 if k == "scale" else 0.0 for k in self.param_kind])
        lo = np.array([bounds[0] if k == "scale" else -tilt for k in self.param_kind])
        hi = np.array([bounds[1] if k == "scale" else tilt for k in self.param_kind])
        for z, si in enumerate(self.scale_index):  # a tied scale: the tighter of its zones'
            hi[si] = max(lo[si], min(hi[si], self.limit[z]))
        x0 = np.minimum(x0, hi)
        return x0, lo, hi

    def _motions(self, X: np.ndarray):
        """Zone motions for a batch of parameter vectors ``(B, p)``."""
        n_batch = X.shape[0]
        scale = X[:, self.scale_index]  # (B, Z)
        d = np.broadcast_to(self.dir0, (n_batch,) + self.dir0.shape).copy()
        for z, j in enumerate(self.tilt_index):
            if j is not None:
                tv = X[:, j : j + 2] @ self.tilt_map[z].T
                d[:, z] += tv[:, 0, None] * self.e1[z] + tv[:, 1, None] * self.e2[z]
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        d = np.where(norm > 0, d / np.maximum(norm, 1e-300), 0.0)
        return (d * (scale * self.amount)[..., None], scale * self.angle0)

    def proportions_batch(self, X: np.ndarray) -> np.ndarray:
        trans, ang = self._motions(np.atleast_2d(X))
        moved = warp_dense(
            self.probe.points, self.arrays.with_motion(trans, ang), self.expr.steps, self.weights
        )
        vals = self.probe.values_batch(moved)
        return np.where(
            self.is_length, vals / np.where(self.is_length, self.neutral, 1.0), vals - self.neutral
        )

    def pack(self, params) -> np.ndarray:
        """The parameter vector of per-zone ``(scale, tilt)`` (inverse of :meth:`unpack`)."""
        x = np.zeros(self.n_params)
        for z, (s, t) in enumerate(params):
            x[self.scale_index[z]] = s
            if self.owns_tilt[z]:
                x[self.tilt_index[z] : self.tilt_index[z] + 2] = t
        return x

    def proportions(self, params) -> np.ndarray:
        return self.proportions_batch(self.pack(params)[None, :])[0]

    def residuals_batch(self, X: np.ndarray) -> np.ndarray:
        """Data residuals in tolerances, through the soft L1 loss: their squares are
        ``2 f^2 (sqrt(1 + (r / f)^2) - 1)``, ``r^2`` for small ``r`` and ``2 f |r|`` beyond
        ``f = robust_scale`` (scipy's ``soft_l1``, kept off the regularisation rows)."""
        r = (self.proportions_batch(X) - self.stored) / self.scale
        f = self.options.robust_scale
        if f:
            # r * sqrt(2 / (1 + sqrt(1 + (r / f)^2))): the same, exact for small r
            r = r * np.sqrt(2.0 / (1.0 + np.sqrt(1.0 + (r / f) ** 2)))
        return r


def _normal_basis_or_zero(d: np.ndarray):
    if not d.any():
        return np.zeros(3), np.zeros(3)
    helper = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def clone_expression(
    expr: Expression,
    library: Library,
    target: Character,
    solve: bool = True,
    options: CloneOptions | None = None,
) -> CloneResult:
    """Clone one recorded expression onto a target (see the module docstring).

    Parameters
    ----------
    solve : bool
        Solve the zone parameters; ``False`` reports the rules as they are.
    options : CloneOptions, optional
        The solve's settings (default :data:`DEFAULT_OPTIONS`, the shipped solve).
    """
    options = options or DEFAULT_OPTIONS
    if not expr.proportions:
        raise InputError(
            f"expression {expr.name!r} has no recorded proportions: record it on the base first"
        )
    _check_landmarks(expr, target, library)
    sv = _Solve(expr, target, library, options)  # per-target setup (polylines, sides): cached
    t0 = time.perf_counter()
    x0, lo, hi = sv.x0()
    evaluations = 0
    x = x0
    if sv.fit:
        initial = sv.proportions(sv.unpack(x0))
        if solve:
            res = solve_parameters(
                None,
                x0,
                lo,
                hi,
                batch=sv.residuals_batch,
                prior=sv.prior,
                reg_weight=options.pull_weight,
            )
            x, evaluations = res.x, res.evaluations
        achieved = sv.proportions(sv.unpack(x))
    else:
        initial = achieved = np.zeros(0)
    seconds = time.perf_counter() - t0
    params = sv.unpack(x)
    verts = apply_expression(expr, target, library, 1.0, params, options)
    report = []
    by_name = {m.name: i for i, m in enumerate(sv.fit)}
    for n in sv.all_names:
        m = library.measure(n)
        tol = tolerance(m.kind)
        role = sv.role[n]
        if n in by_name:
            i = by_name[n]
            report.append(
                MeasureResidual(
                    n,
                    m.kind,
                    float(sv.stored[i]),
                    float(initial[i]),
                    float(achieved[i]),
                    tol,
                    role=role,
                )
            )
        else:
            report.append(
                MeasureResidual(
                    n,
                    m.kind,
                    expr.proportions[n],
                    float("nan"),
                    float("nan"),
                    tol,
                    sv.refused.get(n, "refused"),
                    role=role,
                )
            )
    result = CloneResult(expr.name, verts, params, report, seconds, evaluations, options=options)
    return guard_squeeze(result, target)
