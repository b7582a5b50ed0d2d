"""Apply expressions, record their proportions on the base, clone them onto targets.

The flow of the paper (Sec. V) with the solve of DESIGN section 5:

* :func:`apply_expression` evaluates an expression's rules on a model and warps its mesh;
* :func:`record_expression` applies it to the base and stores the proportion of every library
  measure, and which measures its zones reach;
* :func:`clone_expression` evaluates the rules on a target, solves the zone amounts (and the
  directions the rules leave free) so that the target's measures reproduce the stored
  proportions, warping only landmarks and measure polylines, then warps the mesh once and
  reports the residual of every measure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from app.deform.measures import (
    MeasureRefused,
    check_proportionable,
    is_length,
    proportion,
)
from app.deform.solve import solve_parameters
from app.deform.warp import ZoneArrays, warp, warp_dense
from app.errors import InputError
from app.model.character import Character, measure_value
from app.model.library import Library
from app.model.rules import Expression, MeasureDef

LENGTH_TOLERANCE = 0.01  # proportion units (1 %)
ANGLE_TOLERANCE = 0.01  # radians
HELD_WEIGHT = 0.3  # weight of the measures an expression should leave about neutral
SALIENT_CHANGE = 10.0  # a reached measure changed by this many tolerances counts in full
SCALE_BOUNDS = (0.0, 4.0)  # how far the solve may scale a rule's own amount
TILT_BOUND = 1.0  # tan of the largest direction change the solve may make (45 degrees)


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
            raise InputError(f"{char.name}: measures need landmarks that are not placed: "
                             f"{', '.join(missing)}")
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
                lm = np.array([[self.slot[c] for c in m.landmarks] for m in ms]
                              if kind != "tangential" else np.zeros((len(ms), 0), int))
                axes = (np.array([self.frame.axis(m.axis) for m in ms])
                        if kind in ("axial", "axis_angle") else None)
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
        return {m.name: measure_value(m, pos, self.frame, points[self.lines[m.name]]
                                      if m.name in self.lines else None)
                for m in self.measures}

    def moved(self, points: np.ndarray, tol: float) -> set[str]:
        """Names of the measures any of whose points moved farther than ``tol``."""
        d = np.linalg.norm(points - self.points, axis=1) > tol
        out = set()
        for m in self.measures:
            if any(d[self.slot[c]] for c in m.landmarks) or (
                    m.name in self.lines and d[self.lines[m.name]].any()):
                out.add(m.name)
        return out


def _check_landmarks(expr: Expression, char: Character, library: Library) -> None:
    missing = char.missing(library.landmarks_needed(expr))
    if missing:
        raise InputError(f"{char.name}: expression {expr.name!r} needs landmarks that are not "
                         f"placed: {', '.join(missing)}")


def apply_expression(expr: Expression, char: Character, library: Library,
                     intensity: float = 1.0, params=None) -> np.ndarray:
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
    zones, weights = char.zones_and_weights(expr, values, verts, params, intensity,
                                            vertex_ids=np.arange(len(verts)))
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
            props[m.name] = proportion(m.kind, neutral[m.name], after[m.name],
                                       base.frame.scale, m.name)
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
        d = {"measure": self.measure, "kind": self.kind, "stored": self.stored,
             "initial": self.initial, "achieved": self.achieved, "error": self.error,
             "tolerance": self.tolerance, "ok": self.ok,
             "unit": "ratio" if is_length(self.kind) else "radians", "role": self.role}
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

    @property
    def ok(self) -> bool:
        """Every measure the expression reaches is within its tolerance."""
        return all(r.ok for r in self.residuals if r.role == "reached")

    def to_dict(self) -> dict:
        return {"expression": self.expression, "ok": self.ok,
                "solve_seconds": self.solve_seconds, "evaluations": self.evaluations,
                "zones": [{"scale": float(s), "tilt": [float(t[0]), float(t[1])]}
                          for s, t in self.params],
                "measures": [r.to_dict() for r in self.residuals]}


class _Solve:
    """The residual function of one expression on one target, and its parameter layout.

    Per zone the parameters are a scale of the rule's own amount (or arc angle) and, where
    the rule allows it, a tilt of its direction (two numbers). The zones' centres, radii and
    restriction weights do not depend on the parameters, so they are computed once; each
    evaluation warps only the probe points, for a whole batch of parameter vectors at once
    (the finite-difference Jacobian is one batch).
    """

    def __init__(self, expr: Expression, target: Character, library: Library):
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
        self.weights = None
        if any(z.restriction is not None for z in expr.zones):
            self.weights = np.stack([
                np.ones(len(pts)) if z.restriction is None else
                target.restriction_weight(z.restriction, pts, self.values)
                for z in expr.zones])
        self.tol = np.array([tolerance(m.kind) for m in fit])
        self.stored = np.array([expr.proportions[m.name] for m in fit])
        # Residuals are divided by tol / weight. A held measure counts less; so does a reached
        # one the expression changes only a little on the base (a blink moves the brow 2 %
        # while it closes the eye 94 %): the weight grows with the change, from the held
        # weight to 1 at SALIENT_CHANGE tolerances, so the expression's intent wins where a
        # target's proportions cannot hold everything.
        change = np.abs(self.stored - np.array([1.0 if is_length(m.kind) else 0.0
                                                for m in fit])) / np.maximum(self.tol, 1e-300)
        weight = np.where([self.role[m.name] == "reached" for m in fit],
                          np.clip(change / SALIENT_CHANGE, HELD_WEIGHT, 1.0), HELD_WEIGHT)
        self.scale = self.tol / weight
        self.neutral = np.array([self.values[m.name] for m in fit])
        self.is_length = np.array([is_length(m.kind) for m in fit], dtype=bool)
        self.free_dir = [z.solve_direction and z.motion == "line" for z in expr.zones]
        # Rule amounts and directions on this target, with the tilt basis of each direction.
        t = self.arrays.translation[0]
        self.amount = np.linalg.norm(t, axis=1)
        self.dir0 = np.where(self.amount[:, None] > 0, t / np.maximum(self.amount, 1e-300)[
            :, None], 0.0)
        basis = [_normal_basis_or_zero(d) for d in self.dir0]
        self.e1 = np.array([b[0] for b in basis]).reshape(-1, 3)
        self.e2 = np.array([b[1] for b in basis]).reshape(-1, 3)
        self.angle0 = self.arrays.angle[0]
        layout, k = [], 0
        for free in self.free_dir:
            layout.append((k, k + 1 if free else None))
            k += 3 if free else 1
        self.layout = layout
        self.n_params = k

    def unpack(self, x: np.ndarray) -> list:
        return [(x[i], (x[j], x[j + 1]) if j is not None else (0.0, 0.0))
                for i, j in self.layout]

    def x0(self):
        x0, lo, hi = [], [], []
        for free in self.free_dir:
            x0.append(1.0), lo.append(SCALE_BOUNDS[0]), hi.append(SCALE_BOUNDS[1])
            if free:
                x0 += [0.0, 0.0]
                lo += [-TILT_BOUND] * 2
                hi += [TILT_BOUND] * 2
        return np.array(x0), np.array(lo), np.array(hi)

    def _motions(self, X: np.ndarray):
        """Zone motions for a batch of parameter vectors ``(B, p)``."""
        n_batch = X.shape[0]
        scale = np.stack([X[:, i] for i, _ in self.layout], axis=1)  # (B, Z)
        d = np.broadcast_to(self.dir0, (n_batch,) + self.dir0.shape).copy()
        for z, (_, j) in enumerate(self.layout):
            if j is not None:
                d[:, z] += X[:, j, None] * self.e1[z] + X[:, j + 1, None] * self.e2[z]
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        d = np.where(norm > 0, d / np.maximum(norm, 1e-300), 0.0)
        return (d * (scale * self.amount)[..., None], scale * self.angle0)

    def proportions_batch(self, X: np.ndarray) -> np.ndarray:
        trans, ang = self._motions(np.atleast_2d(X))
        moved = warp_dense(self.probe.points, self.arrays.with_motion(trans, ang),
                           self.expr.steps, self.weights)
        vals = self.probe.values_batch(moved)
        return np.where(self.is_length, vals / np.where(self.is_length, self.neutral, 1.0),
                        vals - self.neutral)

    def proportions(self, params) -> np.ndarray:
        x = np.concatenate([[s] + ([t[0], t[1]] if j is not None else [])
                            for (s, t), (_, j) in zip(params, self.layout, strict=True)])
        return self.proportions_batch(x[None, :])[0]

    def residuals_batch(self, X: np.ndarray) -> np.ndarray:
        return (self.proportions_batch(X) - self.stored) / self.scale


def _normal_basis_or_zero(d: np.ndarray):
    if not d.any():
        return np.zeros(3), np.zeros(3)
    helper = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def clone_expression(expr: Expression, library: Library, target: Character,
                     solve: bool = True) -> CloneResult:
    """Clone one recorded expression onto a target (see the module docstring)."""
    if not expr.proportions:
        raise InputError(f"expression {expr.name!r} has no recorded proportions: record it on "
                         "the base first")
    _check_landmarks(expr, target, library)
    sv = _Solve(expr, target, library)  # per-target setup (polylines, sides): cached
    t0 = time.perf_counter()
    x0, lo, hi = sv.x0()
    evaluations = 0
    x = x0
    if sv.fit:
        initial = sv.proportions(sv.unpack(x0))
        if solve:
            res = solve_parameters(None, x0, lo, hi, batch=sv.residuals_batch)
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
            report.append(MeasureResidual(n, m.kind, float(sv.stored[i]), float(initial[i]),
                                          float(achieved[i]), tol, role=role))
        else:
            report.append(MeasureResidual(n, m.kind, expr.proportions[n], float("nan"),
                                          float("nan"), tol, sv.refused.get(n, "refused"),
                                          role=role))
    return CloneResult(expr.name, verts, params, report, seconds, evaluations)
