"""Apply expressions, record their proportions on the base, clone them onto targets.

The flow of the paper (Sec. V) with the solve of DESIGN section 5:

* :func:`apply_expression` evaluates an expression's rules on a model and warps its mesh;
* :func:`record_expression` applies it to the base and stores the proportion of every library
  measure, and which measures its zones reach;
* :func:`clone_expression` evaluates the rules on a target, solves the zone amounts (and the
  directions the rules leave free) so that the target's measures reproduce the stored
  proportions, warping only landmarks and measure polylines, then warps the mesh once and
  reports the residual of every measure. The zones' scales are not independent: overlapping
  zones and mirror images are pulled alike, and mirror partners share a scale where both the
  expression and the target are symmetric (:class:`_Solve`). The solve's settings are one
  :class:`CloneOptions` passed down (default :data:`DEFAULT_OPTIONS`), never module state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from app.core.errors import InputError
from app.deform.measures import (
    MeasureRefused,
    check_proportionable,
    is_length,
    proportion,
)
from app.deform.solve import solve_parameters
from app.deform.warp import ZoneArrays, warp, warp_dense
from app.model.character import Character, measure_value
from app.model.library import Library
from app.model.rules import Expression, MeasureDef, PointRef

# What "within tolerance" means, in every report and symmetry test (not a solve setting).
LENGTH_TOLERANCE = 0.01  # proportion units (1 %)
ANGLE_TOLERANCE = 0.01  # radians


@dataclass(frozen=True)
class CloneOptions:
    """The settings of the cloning solve (:func:`clone_expression`, :class:`_Solve`).

    The defaults are the shipped solve; benchmarks and tests pass others (e.g. the ablation
    of ``benchmarks/clone_quality.py --variants``) instead of changing module state.

    Attributes
    ----------
    held_weight : float
        Weight of the measures an expression should leave about neutral.
    salient_change : float
        A reached measure changed by this many tolerances counts in full.
    scale_bounds : (float, float)
        How far the solve may scale a rule's own amount.
    tilt_bound : float
        Tan of the largest direction change the solve may make (45 degrees).
    pull_weight : float
        Pull of every parameter towards the rule's own (scale 1, no tilt).
    smooth_weight : float
        Pull of overlapping zones' scales towards each other (x overlap); the zones of one
        expression are not independent (DESIGN-DECISIONS, "Scales of many zones").
    mirror_weight : float
        Pull of a zone's scale towards the zones at its mirror image (x overlap) ...
    near_symmetric : float
        ... on expressions whose left/right proportions agree within this (tolerances).
    mirror_tie : bool
        Share one scale between mirror partners when the expression ...
    tie_within : float
        ... is symmetric within this many tolerances ...
    tie_target_within : float
        ... and so is the target.
    mirror_match : float
        A mirror partner's centre: within this share of the mean radius ...
    mirror_radius_ratio : float
        ... and radii within this ratio.
    mirror_direction : float
        Free directions this close to mirror images share their tilt.
    robust_scale : float
        Data residuals beyond this many tolerances count linearly (soft L1); 0: plain
        least squares.
    """

    held_weight: float = 0.3
    salient_change: float = 10.0
    scale_bounds: tuple[float, float] = (0.0, 4.0)
    tilt_bound: float = 1.0
    pull_weight: float = 0.05
    smooth_weight: float = 2.0
    mirror_weight: float = 1.0
    near_symmetric: float = 5.0
    mirror_tie: bool = True
    tie_within: float = 1.0
    tie_target_within: float = 1.0
    mirror_match: float = 0.25
    mirror_radius_ratio: float = 1.5
    mirror_direction: float = 0.2
    robust_scale: float = 2.0


DEFAULT_OPTIONS = CloneOptions()


def tolerance(kind: str) -> float:
    """How close a clone must reproduce a proportion of this kind of measure."""
    return LENGTH_TOLERANCE if is_length(kind) else ANGLE_TOLERANCE


class NeutralValues(dict):
    """Neutral measure values of a character, computed on first use.

    ``"iod"`` is the inter-ocular distance (the face frame's scale).
    """

    def __init__(self, char: Character, library: Library):
        super().__init__()
        self.char = char
        self.library = library

    def __missing__(self, name: str) -> float:
        if name == "iod":
            value = self.char.frame.scale
        else:
            try:
                m = self.library.measure(name)
            except KeyError:
                raise InputError(f"no measure named {name!r} in the library") from None
            probe = Probe(self.char, [m])
            value = probe.values(probe.points)[name]
        self[name] = value
        return value


class Probe:
    """The points a set of measures is taken on: their landmarks and surface polylines.

    Warping ``probe.points`` and calling :meth:`values` gives the measures of the warped
    model: the operator is a warp of space, so this equals measuring the warped mesh.
    """

    def __init__(self, char: Character, measures: list[MeasureDef]):
        self.char = char
        self.measures = list(measures)
        codes: list[str] = []
        for m in self.measures:
            for c in m.landmarks:
                if c not in codes:
                    codes.append(c)
        missing = char.missing(codes)
        if missing:
            raise InputError(
                f"{char.name}: measures need landmarks that are not placed: {', '.join(missing)}"
            )
        chunks = [np.array([char.point(c) for c in codes]).reshape(-1, 3)]
        self.slot = {c: i for i, c in enumerate(codes)}
        self.lines: dict[str, slice] = {}
        start = len(codes)
        for m in self.measures:
            if m.kind == "tangential":
                line = char.polyline(*m.landmarks)
                self.lines[m.name] = slice(start, start + len(line))
                start += len(line)
                chunks.append(line)
        self.points = np.concatenate(chunks)
        self.frame = char.frame

    def _index(self):
        """Index arrays per measure kind, built once, for :meth:`values_batch`."""
        if getattr(self, "_idx", None) is None:
            kinds: dict[str, list] = {}
            for i, m in enumerate(self.measures):
                kinds.setdefault(m.kind, []).append(i)
            idx = {}
            for kind, rows in kinds.items():
                ms = [self.measures[i] for i in rows]
                lm = np.array(
                    [[self.slot[c] for c in m.landmarks] for m in ms]
                    if kind != "tangential"
                    else np.zeros((len(ms), 0), int)
                )
                axes = (
                    np.array([self.frame.axis(m.axis) for m in ms])
                    if kind in ("axial", "axis_angle")
                    else None
                )
                idx[kind] = (np.array(rows), lm, axes, [self.lines.get(m.name) for m in ms])
            self._idx = idx
        return self._idx

    def values_batch(self, points: np.ndarray) -> np.ndarray:
        """Measure values for a batch of warped probes: ``(B, P, 3) -> (B, M)``."""
        out = np.empty((points.shape[0], len(self.measures)))
        for kind, (rows, lm, axes, lines) in self._index().items():
            if kind == "tangential":
                for r, sl in zip(rows, lines, strict=True):
                    seg = np.diff(points[:, sl], axis=1)
                    out[:, r] = np.sqrt((seg * seg).sum(-1)).sum(-1)
                continue
            a, b = points[:, lm[:, 0]], points[:, lm[:, 1]]
            if kind == "distance":
                out[:, rows] = np.linalg.norm(b - a, axis=-1)
            elif kind == "axial":
                out[:, rows] = ((b - a) * axes).sum(-1)
            else:
                if kind == "axis_angle":
                    u, v = b - a, np.broadcast_to(axes, (b - a).shape)
                else:
                    c = points[:, lm[:, 2]]
                    u, v = a - b, c - b
                cross = np.linalg.norm(np.cross(u, v), axis=-1)
                out[:, rows] = np.arctan2(cross, (u * v).sum(-1))
        return out

    def values(self, points: np.ndarray) -> dict[str, float]:
        pos = {c: points[i] for c, i in self.slot.items()}
        return {
            m.name: measure_value(
                m, pos, self.frame, points[self.lines[m.name]] if m.name in self.lines else None
            )
            for m in self.measures
        }

    def moved(self, points: np.ndarray, tol: float) -> set[str]:
        """Names of the measures any of whose points moved farther than ``tol``."""
        d = np.linalg.norm(points - self.points, axis=1) > tol
        out = set()
        for m in self.measures:
            if any(d[self.slot[c]] for c in m.landmarks) or (
                m.name in self.lines and d[self.lines[m.name]].any()
            ):
                out.add(m.name)
        return out


def _catalog_of(char: Character | None = None):
    cat = getattr(getattr(char, "landmarks", None), "catalog", None)
    if cat is None:
        from app.model.catalog import default_catalog

        cat = default_catalog()
    return cat


def mirror_code(code: str, catalog) -> str:
    """The catalog's mirror partner of a landmark (itself on the midline).

    A code the catalog does not know is mirrored by its ``_r`` / ``_l`` suffix.
    """
    try:
        partner = catalog.mirror_of(code)
    except KeyError:
        partner = None
        if code.endswith(("_r", "_l")):
            partner = code[:-1] + ("l" if code[-1] == "r" else "r")
    return partner or code


def mirror_ref(ref: PointRef, catalog) -> PointRef:
    """A point reference's mirror image: landmarks swapped for their partners
    (:func:`mirror_code`), the face-frame ``x`` of its offset negated."""
    return PointRef(
        tuple(mirror_code(c, catalog) for c in ref.landmarks),
        (-ref.offset[0], ref.offset[1], ref.offset[2]),
        ref.offset_unit,
    )


def measure_mirrors(library: Library, catalog=None) -> dict[str, str]:
    """Measure name -> the name of its mirror image, for measures with a distinct partner.

    Two measures are mirror images when they are of the same kind (and axis) and the landmarks
    of one are the catalog's mirror partners of the other's (in order, or reversed for a
    distance or a surface path): ``eye_opening_r`` and ``eye_opening_l``. A midline measure
    (``mouth_width``) is its own mirror and is not listed.
    """
    catalog = catalog or _catalog_of()
    by_key: dict[tuple, str] = {}
    for m in library.measures:
        by_key[(m.kind, m.axis, m.landmarks)] = m.name
    out = {}
    for m in library.measures:
        lm = tuple(mirror_code(c, catalog) for c in m.landmarks)
        keys = [lm] + ([lm[::-1]] if m.kind in ("distance", "tangential") else [])
        for k in keys:
            partner = by_key.get((m.kind, m.axis, k))
            if partner is not None and partner != m.name:
                out[m.name] = partner
                break
    return out


def asymmetry(expr: Expression, library: Library, catalog=None) -> float:
    """How far the expression is from left/right symmetric on the base, in tolerances.

    The largest difference between the recorded proportions of a pair of mirror-image
    measures (:func:`measure_mirrors`), divided by the measure's tolerance; ``inf`` when the
    expression has no such pair (nothing says it is symmetric).
    """
    pairs = measure_mirrors(library, catalog)
    worst = -1.0
    for a, b in pairs.items():
        if a in expr.proportions and b in expr.proportions:
            worst = max(
                worst,
                abs(expr.proportions[a] - expr.proportions[b]) / tolerance(library.measure(a).kind),
            )
    return worst if worst >= 0 else float("inf")


def is_symmetric(expr: Expression, library: Library, catalog=None, within: float = 1.0) -> bool:
    """Whether every pair of mirror-image proportions agrees within ``within`` tolerances."""
    return asymmetry(expr, library, catalog) <= within * (1 + 1e-9)


def target_asymmetry(values: dict, library: Library, catalog=None) -> float:
    """How far a model is from left/right symmetric, in tolerances: the largest difference
    between the neutral values of a pair of mirror-image measures (relative, for lengths),
    over the pairs ``values`` can give; ``inf`` when there is none."""
    worst = -1.0
    for a, b in measure_mirrors(library, catalog).items():
        m = library.measure(a)
        try:
            va, vb = values[a], values[b]
        except InputError:
            continue
        diff = (
            abs(va - vb) / max(0.5 * (abs(va) + abs(vb)), 1e-300)
            if is_length(m.kind)
            else abs(va - vb)
        )
        worst = max(worst, diff / tolerance(m.kind))
    return worst if worst >= 0 else float("inf")


def _check_landmarks(expr: Expression, char: Character, library: Library) -> None:
    missing = char.missing(library.landmarks_needed(expr))
    if missing:
        raise InputError(
            f"{char.name}: expression {expr.name!r} needs landmarks that are not "
            f"placed: {', '.join(missing)}"
        )


def apply_expression(
    expr: Expression, char: Character, library: Library, intensity: float = 1.0, params=None
) -> np.ndarray:
    """Warp the character's mesh with the expression's rules evaluated on it.

    Parameters
    ----------
    intensity : float
        Multiplies every zone's amount (and arc angle): 0 is neutral, 1 the expression.
    params : list of (scale, (tilt_a, tilt_b)), optional
        Per-zone solve parameters (from :func:`clone_expression`); default: the rules as-is.

    Returns
    -------
    (n, 3) float
        The expressive vertex positions.
    """
    if not np.isfinite(intensity):
        raise InputError(f"intensity must be a finite number, got {intensity!r}")
    _check_landmarks(expr, char, library)
    values = NeutralValues(char, library)
    verts = char.mesh.vertices
    zones, weights = char.zones_and_weights(
        expr, values, verts, params, intensity, vertex_ids=np.arange(len(verts))
    )
    return warp(verts, zones, expr.steps, weights, tree=char.mesh.warp_index)


@dataclass
class RecordReport:
    expression: Expression
    refused: dict = field(default_factory=dict)  # measure -> reason


def record_expression(expr: Expression, base: Character, library: Library) -> RecordReport:
    """Apply ``expr`` to the base and store every library measure's proportion.

    Measures whose neutral length is about zero are refused (listed in the report, never
    divided by); measures whose landmarks the base lacks are an error.
    """
    _check_landmarks(expr, base, library)
    values = NeutralValues(base, library)
    probe = Probe(base, list(library.measures))
    zones, weights = base.zones_and_weights(expr, values, probe.points)
    moved_pts = warp(probe.points, zones, expr.steps, weights)
    neutral = probe.values(probe.points)
    after = probe.values(moved_pts)
    props, refused = {}, {}
    for m in library.measures:
        try:
            props[m.name] = proportion(
                m.kind, neutral[m.name], after[m.name], base.frame.scale, m.name
            )
        except MeasureRefused as exc:
            refused[m.name] = str(exc)
    moved = probe.moved(moved_pts, 1e-7 * base.frame.scale)
    reached, held = [], []
    for m in library.measures:
        if m.name in moved and m.name in props:
            change = props[m.name] - (1.0 if is_length(m.kind) else 0.0)
            (reached if abs(change) > tolerance(m.kind) else held).append(m.name)
    return RecordReport(expr.with_proportions(props, reached, held), refused)


def record_library(library: Library, base: Character) -> tuple[Library, dict]:
    """Record every expression; returns the new library and the refused measures."""
    lib = library
    refused: dict = {}
    for e in library.expressions:
        rep = record_expression(e, base, lib)
        lib = lib.with_expression(rep.expression)
        refused.update(rep.refused)
    values = NeutralValues(base, lib)
    neutral = {m.name: values[m.name] for m in lib.measures}
    from dataclasses import replace

    return replace(lib, base_name=base.name, base_neutral=neutral), refused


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

    @property
    def ok(self) -> bool:
        """Every measure the expression reaches is within its tolerance."""
        return all(r.ok for r in self.residuals if r.role == "reached")

    def to_dict(self) -> dict:
        return {
            "expression": self.expression,
            "ok": self.ok,
            "solve_seconds": self.solve_seconds,
            "evaluations": self.evaluations,
            "residual_applied": self.residual,
            "zones": [
                {"scale": float(s), "tilt": [float(t[0]), float(t[1])]} for s, t in self.params
            ],
            "measures": [r.to_dict() for r in self.residuals],
        }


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
        zones = [target.build_zone(rule, self.values) for rule in expr.zones]
        self.arrays = ZoneArrays.from_zones(zones)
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
        catalog = _catalog_of(target)
        asym = asymmetry(expr, library, catalog)
        self.near_symmetric = asym <= opt.near_symmetric * (1 + 1e-9)
        self.mirrored = mirrored_centres(expr, target, self.values)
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


def mirrored_centres(expr: Expression, target: Character, values: dict) -> np.ndarray:
    """Per zone, where its rule's centre lands once mirrored, on ``target`` (NaN if it cannot).

    The mirrored rule has its landmarks replaced by their catalog partners and the ``x`` of
    its face-frame offset negated; it is evaluated on the target's own landmarks, so an
    asymmetric target gets the point that plays the mirrored part on it.
    """
    catalog = _catalog_of(target)
    out = np.full((len(expr.zones), 3), np.nan)
    for i, rule in enumerate(expr.zones):
        try:
            out[i] = target.resolve_point(mirror_ref(rule.centre, catalog), values)
        except (InputError, KeyError):
            pass
    return out


def mirror_partners(
    expr: Expression,
    centres: np.ndarray,
    radii: np.ndarray,
    mirrored: np.ndarray,
    catalog=None,
    options: CloneOptions | None = None,
) -> list[int | None]:
    """Per zone, the index of the zone that is its mirror image, or ``None``.

    Zone ``j`` mirrors zone ``i`` when both move alike (line or arc), their radii differ by
    less than ``mirror_radius_ratio``, their restrictions are mirror images (or both absent),
    and ``j``'s centre lies within ``mirror_match`` x their mean radius of ``i``'s mirrored
    centre (:func:`mirrored_centres`), nearer than ``i`` itself is. The relation is kept only
    where it is mutual, so a zone has at most one partner, and zones on the midline
    (``glabella``, ``lip_upper``) have none. Rules fitted one by one (captured expressions)
    pair up by where they act, whatever their ids. The two settings are those of ``options``
    (:class:`CloneOptions`, default :data:`DEFAULT_OPTIONS`).
    """
    opt = options or DEFAULT_OPTIONS
    catalog = catalog or _catalog_of()
    rules = list(expr.zones)
    best: list[int | None] = [None] * len(rules)
    for i, rule in enumerate(rules):
        at = mirrored[i]
        if not np.isfinite(at).all():
            continue
        res = rule.restriction
        mres = (
            None
            if res is None
            else (res.kind, tuple(mirror_code(k, catalog) for k in res.landmarks))
        )
        found, nearest = None, np.linalg.norm(centres[i] - at) / radii[i]
        for j, other in enumerate(rules):
            if j == i or other.motion != rule.motion:
                continue
            ores = other.restriction
            if (None if ores is None else (ores.kind, ores.landmarks)) != mres:
                continue
            ratio = radii[j] / radii[i]
            if not 1 / opt.mirror_radius_ratio <= ratio <= opt.mirror_radius_ratio:
                continue
            d = np.linalg.norm(centres[j] - at) / (0.5 * (radii[i] + radii[j]))
            if d < opt.mirror_match and d < nearest:
                found, nearest = j, d
        best[i] = found
    return [j if j is not None and best[j] == i else None for i, j in enumerate(best)]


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
    verts = apply_expression(expr, target, library, 1.0, params)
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
    return CloneResult(expr.name, verts, params, report, seconds, evaluations)
