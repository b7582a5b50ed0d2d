"""Capture: turn example meshes (blendshapes) of the base into rule-based library expressions.

For each example (the base's neutral mesh moved by a sculpted expression, same vertex order):

1. the displacement field is sampled on the base (more samples where it moves, weighted so
   the sample stands for every vertex);
2. candidate zones from :func:`candidate_rules` (centred on landmarks and on points derived
   from them: midpoints and face-frame offsets; lids and lips restricted to their own side of
   the mesh's opening; lids and jaw with arc motions about the eyeball centre and the jaw
   hinge) are evaluated on the base;
3. :func:`app.deform.capture.select_zones` picks a small set of them and their initial motions
   from the linearised model, and :func:`app.deform.capture.fit_zones` refines motions, radii
   and centres on the true warp at the playback step count;
4. the zones become ordinary :class:`~app.model.rules.ZoneRule` s (centres as landmark points
   with offsets, radii and amounts as ``factor x iod``, directions in the face frame) of an
   :class:`~app.model.rules.Expression`, whose proportions are recorded on the base with the
   measures of the chosen library, exactly as for a hand-written expression;
5. the expression is applied to the whole base mesh and compared with the example
   (:class:`CaptureQuality`).

The functions here take a progress callback ``progress(done, total, label)`` that may return
``False`` to cancel (:class:`app.core.progress.Cancelled`), so the
application can run them in a worker thread.
"""

from __future__ import annotations

import os
import time
import zipfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from app.core.errors import InputError
from app.core.progress import Cancelled, Progress
from app.deform import capture as fit
from app.model.character import Character
from app.model.cloning import (
    DEFAULT_OPTIONS,
    NeutralValues,
    _catalog_of,
    apply_expression,
    mirror_code,
    mirror_partners,
    mirror_ref,
    mirrored_centres,
    record_expression,
)
from app.model.library import Library
from app.model.rules import Direction, Expression, PointRef, Restriction, Scaled, ZoneRule

SIDES = {"r": -1.0, "l": 1.0}  # sign of the face frame's x towards the subject's side
# The eyeball centre behind the eye fissure and the jaw hinge in front of the ears, as offsets
# in the face frame (iod units). Anthropometric estimates; the fit adapts the zones around them.
EYE_CENTRE_OFFSET = (0.0, 0.03, -0.12)
JAW_HINGE_OFFSET = (0.0, -0.05, 0.08)
# The axis a whole lid turns about: behind the middle of the eye opening (the default
# library's blink).
LID_PIVOT_OFFSET = (0.0, 0.0, -0.16)
# An example whose displacement differs from its own mirror image by less than this share
# (on a base that is its own mirror image) is captured symmetric (CaptureOptions.symmetry).
SYMMETRIC_WITHIN = 0.15
# The base is its own mirror image when this share of the vertices the candidates reach
# have a vertex within MIRROR_VERTEX_TOLERANCE iod of their reflection.
MIRROR_VERTEX_SHARE = 0.9
MIRROR_VERTEX_TOLERANCE = 0.01
# Restrictions blend the two sides where they meet away from the opening (no crease across
# the cheeks), see Restriction.softness.
LIP_SOFTNESS = 0.3
LID_SOFTNESS = 0.2


# ------------------------------------------------------------------------------------------
# Candidate zones
# ------------------------------------------------------------------------------------------


def _lm(code, offset=None) -> PointRef:
    return PointRef((code,), tuple(offset) if offset else (0.0, 0.0, 0.0))


def _mid(a, b, offset=None) -> PointRef:
    return PointRef((a, b), tuple(offset) if offset else (0.0, 0.0, 0.0))


def _surface(closer, than, centre: PointRef, within: float, ramp: float,
             softness: float) -> Restriction:
    return Restriction("surface", (closer, than), within=Scaled(within), ramp=ramp,
                       centre=centre, softness=softness)


def upper_lid(s: str) -> Restriction:
    """Points on the upper lid's side of the eye opening, around the eye."""
    return _surface(f"ps_{s}", f"pi_{s}", _mid(f"en_{s}", f"ex_{s}"), 0.32, 0.5, LID_SOFTNESS)


def lower_lid(s: str) -> Restriction:
    return _surface(f"pi_{s}", f"ps_{s}", _mid(f"en_{s}", f"ex_{s}"), 0.32, 0.5, LID_SOFTNESS)


def upper_lip(within: float = 0.42, softness: float | None = None) -> Restriction:
    """Points on the upper lip's side of the mouth opening, around the mouth."""
    return _surface("ls", "li", _lm("sto"), within, 0.6,
                    LIP_SOFTNESS if softness is None else softness)


def lower_lip(within: float = 0.42, softness: float | None = None) -> Restriction:
    return _surface("li", "ls", _lm("sto"), within, 0.6,
                    LIP_SOFTNESS if softness is None else softness)


def _rule(zid, centre, radius, shape=None, falloff="smoothstep", restriction=None,
          arc=None) -> ZoneRule:
    common = dict(id=zid, centre=centre, radius=Scaled(radius), falloff=falloff,
                  shape=tuple(shape) if shape else None, restriction=restriction)
    if arc is None:
        return ZoneRule(motion="line", direction=Direction("frame", (0.0, 1.0, 0.0)),
                        amount=Scaled(0.0), **common)
    pivot, axis = arc
    return ZoneRule(motion="arc", pivot=pivot, axis=tuple(axis), angle_deg=0.0, **common)


def eye_centre(s: str) -> PointRef:
    return _mid(f"en_{s}", f"ex_{s}", EYE_CENTRE_OFFSET)


def jaw_hinge() -> PointRef:
    return _mid("t_r", "t_l", JAW_HINGE_OFFSET)


def candidate_rules() -> list[ZoneRule]:
    """The candidate zones a capture chooses from (amounts and angles 0).

    Readable ids say where each zone sits; ``*_arc`` zones rotate (lids about the eyeball
    centre, jaw about the hinge), the others translate. Radii are in iod units and are refined
    by the fit within a factor 0.6-1.7.
    """
    out: list[ZoneRule] = []
    add = out.append
    for s, sx in SIDES.items():
        eye = (eye_centre(s), (1.0, 0.0, 0.0))
        ul, ll = upper_lid(s), lower_lid(s)
        lid = (1.0, 0.8, 1.0)
        # The upper lid has no small zones of its own: it turns over the eye as a whole
        # (the arc below). Small zones along it fitted a sculpt's lid a little closer, but
        # on a face with another eyeball they moved the lid into the ball or creased it.
        for name, centre in (("mid", _lm(f"pi_{s}")), ("in", _mid(f"pi_{s}", f"en_{s}")),
                             ("out", _mid(f"pi_{s}", f"ex_{s}"))):
            add(_rule(f"lid_lower_{name}_{s}_arc", centre, 0.12, lid, restriction=ll, arc=eye))
            add(_rule(f"lid_lower_{name}_{s}", centre, 0.12, lid, restriction=ll))
        # the whole lid turning over the eye, as the default library's blink does (written in
        # the eye's width, see FEATURE_UNITS)
        hinge = (_mid(f"ps_{s}", f"pi_{s}", LID_PIVOT_OFFSET), (1.0, 0.0, 0.0))
        add(_rule(f"eyelid_upper_{s}_arc", _lm(f"ps_{s}"), 0.3, (1.0, 0.7, 0.8),
                  restriction=ul, arc=hinge))
        add(_rule(f"eyelid_lower_{s}_arc", _lm(f"pi_{s}"), 0.24, (1.0, 0.7, 0.8),
                  restriction=ll, arc=hinge))
        add(_rule(f"eye_inner_{s}", _lm(f"en_{s}"), 0.1))
        add(_rule(f"eye_outer_{s}", _lm(f"ex_{s}"), 0.12))
        add(_rule(f"orbit_upper_{s}", _lm(f"os_{s}"), 0.18, (1.0, 0.7, 1.0), restriction=ul))
        add(_rule(f"orbit_lower_{s}", _lm(f"or_{s}"), 0.2, (1.0, 0.7, 1.0), restriction=ll))
        brow = (1.0, 0.7, 1.0)
        add(_rule(f"brow_inner_{s}", _lm(f"brm_{s}"), 0.22, brow))
        add(_rule(f"brow_mid_{s}", _lm(f"sci_{s}"), 0.25, brow))
        add(_rule(f"brow_outer_{s}", _lm(f"brl_{s}"), 0.22, brow))
        add(_rule(f"brow_inner_mid_{s}", _mid(f"brm_{s}", f"sci_{s}"), 0.2, brow))
        add(_rule(f"brow_outer_mid_{s}", _mid(f"sci_{s}", f"brl_{s}"), 0.2, brow))
        add(_rule(f"temple_{s}", _lm(f"ft_{s}"), 0.3))
        add(_rule(f"forehead_{s}", _mid(f"sci_{s}", f"ft_{s}"), 0.28))
        add(_rule(f"nose_wing_{s}", _lm(f"al_{s}"), 0.12))
        add(_rule(f"nose_crease_{s}", _lm(f"ac_{s}"), 0.1))
        add(_rule(f"nostril_{s}", _lm(f"sbal_{s}"), 0.1))
        add(_rule(f"nose_side_{s}", _mid(f"al_{s}", "n"), 0.15))
        add(_rule(f"cheek_{s}", _lm(f"chk_{s}"), 0.3))
        add(_rule(f"cheekbone_{s}", _lm(f"zy_{s}"), 0.35))
        add(_rule(f"cheek_lower_{s}", _mid(f"chk_{s}", f"ch_{s}"), 0.25))
        add(_rule(f"nasolabial_upper_{s}", _mid(f"chk_{s}", f"al_{s}"), 0.2))
        add(_rule(f"nasolabial_{s}", _mid(f"ch_{s}", f"al_{s}"), 0.18))
        add(_rule(f"cheek_outer_{s}", _mid(f"chk_{s}", f"zy_{s}"), 0.25))
        add(_rule(f"masseter_{s}", _mid(f"zy_{s}", f"go_{s}"), 0.35))
        add(_rule(f"lip_upper_peak_{s}", _lm(f"cph_{s}"), 0.1, restriction=upper_lip()))
        add(_rule(f"lip_upper_side_{s}", _lm(f"lsl_{s}"), 0.1, restriction=upper_lip()))
        add(_rule(f"lip_upper_corner_{s}", _mid(f"lsl_{s}", f"ch_{s}"), 0.1,
                  restriction=upper_lip()))
        add(_rule(f"lip_lower_side_{s}", _lm(f"lil_{s}"), 0.1, restriction=lower_lip()))
        add(_rule(f"lip_lower_corner_{s}", _mid(f"lil_{s}", f"ch_{s}"), 0.1,
                  restriction=lower_lip()))
        add(_rule(f"lip_upper_broad_{s}", _lm(f"cph_{s}"), 0.25,
                  restriction=upper_lip(0.6, 0.15)))
        add(_rule(f"lip_lower_broad_{s}", _lm(f"lil_{s}"), 0.25,
                  restriction=lower_lip(0.6, 0.15)))
        add(_rule(f"mouth_corner_{s}", _lm(f"ch_{s}"), 0.13))
        add(_rule(f"mouth_corner_wide_{s}", _lm(f"ch_{s}", (0.1 * sx, 0.0, -0.04)), 0.25))
        add(_rule(f"jaw_side_{s}", _mid(f"go_{s}", "pg"), 0.35, restriction=lower_lip(0.5)))
        add(_rule(f"jaw_angle_{s}", _lm(f"go_{s}"), 0.35))
        add(_rule(f"ear_{s}", _lm(f"t_{s}"), 0.35))
        add(_rule(f"ear_front_{s}", _mid(f"t_{s}", f"zy_{s}"), 0.3))
        add(_rule(f"ear_lower_{s}", _mid(f"t_{s}", f"go_{s}"), 0.35))
        add(_rule(f"temple_side_{s}", _lm(f"t_{s}", (0.0, 0.35, 0.1)), 0.4))
        add(_rule(f"behind_ear_{s}", _lm(f"t_{s}", (0.0, -0.05, -0.3)), 0.45))
        add(_rule(f"neck_side_{s}", _lm(f"go_{s}", (-0.05 * sx, -0.4, -0.1)), 0.45))
        add(_rule(f"cheek_broad_{s}", _mid(f"zy_{s}", f"ch_{s}"), 0.55))
        add(_rule(f"jaw_side_{s}_arc", _mid(f"go_{s}", "pg"), 0.45, restriction=lower_lip(0.5),
                  arc=(jaw_hinge(), (1.0, 0.0, 0.0))))
    add(_rule("glabella", _lm("g"), 0.2))
    add(_rule("forehead", _mid("g", "tr"), 0.35))
    add(_rule("nasion", _lm("n"), 0.15))
    add(_rule("nose_tip", _lm("prn"), 0.15))
    add(_rule("nose_bridge", _mid("n", "prn"), 0.2))
    add(_rule("subnasale", _lm("sn"), 0.12))
    add(_rule("philtrum", _mid("sn", "ls"), 0.12, restriction=upper_lip()))
    add(_rule("lip_upper", _lm("ls"), 0.1, restriction=upper_lip()))
    add(_rule("lip_upper_inner", _lm("sto"), 0.1, restriction=upper_lip()))
    add(_rule("lip_lower", _lm("li"), 0.1, restriction=lower_lip()))
    add(_rule("lip_upper_broad", _lm("ls"), 0.25, restriction=upper_lip(0.6, 0.15)))
    add(_rule("lip_lower_broad", _lm("li"), 0.25, restriction=lower_lip(0.6, 0.15)))
    add(_rule("lip_lower_fold", _lm("sl"), 0.15, restriction=lower_lip()))
    add(_rule("chin", _lm("pg"), 0.25, restriction=lower_lip(0.5)))
    add(_rule("chin_lower", _lm("gn"), 0.3, restriction=lower_lip(0.5)))
    add(_rule("under_chin", _lm("gn", (0.0, -0.25, -0.3)), 0.4))
    add(_rule("neck_front", _lm("gn", (0.0, -0.55, -0.45)), 0.5))
    add(_rule("crown", _lm("tr", (0.0, 0.2, -0.3)), 0.6))
    # Broad zones for the small motion sculpted shapes spread over the whole head.
    add(_rule("face_broad", _mid("n", "sn"), 0.9))
    add(_rule("upper_face_broad", _lm("g"), 0.8))
    add(_rule("lower_face_broad", _lm("sto"), 0.8))
    add(_rule("head_broad", _mid("t_r", "t_l"), 1.3))
    for s in SIDES:
        add(_rule(f"side_broad_{s}", _lm(f"zy_{s}"), 0.8))
    hinge = (jaw_hinge(), (1.0, 0.0, 0.0))
    add(_rule("jaw_arc", _lm("pg"), 0.6, restriction=lower_lip(0.5), arc=hinge))
    add(_rule("jaw_lower_arc", _lm("gn"), 0.6, restriction=lower_lip(0.5), arc=hinge))
    add(_rule("jaw_broad_arc", _lm("pg"), 1.0, restriction=lower_lip(1.0), arc=hinge))
    add(_rule("lip_lower_arc", _lm("li"), 0.3, restriction=lower_lip(), arc=hinge))
    add(_rule("lip_lower_fold_arc", _lm("sl"), 0.3, restriction=lower_lip(), arc=hinge))
    return out


# ------------------------------------------------------------------------------------------
# Options, results
# ------------------------------------------------------------------------------------------


SYMMETRY_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class CaptureOptions:
    """How a capture fits.

    Attributes
    ----------
    steps : int
        The step count the expressions are played back with (the fit is exact for it).
    max_zones : int
        At most this many zones per expression.
    sample : int
        Vertices the fit works on (more where the example moves).
    iterations : int
        Budget of warp evaluations of the non-linear fit (all rounds).
    min_share : float
        A zone whose removal loses less than this share of the displacement is dropped.
    fit_radius, fit_centre : bool
        Let the fit adapt radii and centres (within bounds) besides the motions.
    extra_zones : bool
        Besides the candidates of :func:`candidate_rules`, offer zones centred where the fit
        leaves the most displacement (as offsets from the nearest landmark).
    coarse, polish : float
        Choose zones on this fraction of the sample, then fit all of them on the whole sample
        with this share of the budget (see :func:`app.deform.capture.fit_expression`).
    coarse_steps : int or None
        Step count while choosing zones (default: half of ``steps``, at least 2); the final
        fit, and so the expression, is always at ``steps``.
    motion_penalty : float
        Pull of the zone motions towards 0 (relative to the displacement's size): among
        overlapping zones that could cancel each other, prefer the least motion.
    residual : bool
        Also keep what the zones leave over as a per-vertex :class:`ResidualField` (off by
        default; not a rule: it lives beside the library, see :func:`save_residuals`).
    symmetry : str
        ``"auto"``: an example that is its own mirror image (within
        :data:`SYMMETRIC_WITHIN`, on a base that is one too) is captured with left and right
        zones tied as mirror images, so the expression is symmetric and its clone keeps both
        sides alike; ``"on"``: always tie; ``"off"``: fit each zone freely.
    seed : int
        Of the vertex sample (captures are reproducible).
    feature_units : bool
        Write the lengths of the mouth's and the jaw's zones in the mouth's own measures
        (:data:`FEATURE_UNITS`) instead of inter-ocular distances, so that on a character
        with a small mouth they stay as small as its mouth (:func:`in_feature_units`).
    """

    steps: int = 10
    max_zones: int = 48
    sample: int = 2000
    iterations: int = 100
    min_share: float = 0.002
    fit_radius: bool = True
    fit_centre: bool = True
    extra_zones: bool = True
    coarse: float = 0.4
    polish: float = 0.2
    coarse_steps: int | None = None
    motion_penalty: float = 0.15
    residual: bool = False
    symmetry: str = "auto"
    seed: int = 0
    feature_units: bool = True

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise InputError(f"steps must be an integer >= 1, got {self.steps!r}")
        if self.max_zones < 1:
            raise InputError(f"max_zones must be >= 1, got {self.max_zones!r}")
        if self.sample < 50:
            raise InputError(f"sample must be >= 50 vertices, got {self.sample!r}")
        if self.symmetry not in SYMMETRY_MODES:
            raise InputError(f"symmetry must be one of {', '.join(SYMMETRY_MODES)}, got "
                             f"{self.symmetry!r}")


@dataclass(frozen=True)
class CaptureQuality:
    """Fit of one captured expression against its example, on every vertex of the base.

    Errors are divided by the base's inter-ocular distance ``|ex_r - ex_l|``; ``share`` is
    ``1 - |fit - example| / |example - neutral|`` (Frobenius norms over all vertices).
    """

    expression: str
    mean_error: float
    max_error: float
    mean_error_moving: float
    share: float
    rms_displacement: float
    moving_vertices: int
    zones: int
    seconds: float

    def to_dict(self) -> dict:
        return {"expression": self.expression, "share": self.share,
                "mean_error_iod": self.mean_error, "max_error_iod": self.max_error,
                "mean_error_moving_iod": self.mean_error_moving,
                "rms_displacement_iod": self.rms_displacement,
                "moving_vertices": self.moving_vertices, "zones": self.zones,
                "seconds": self.seconds}


@dataclass
class CaptureResult:
    expression: Expression
    quality: CaptureQuality
    vertices: np.ndarray  # the captured expression (its zones) applied to the base
    refused: dict = field(default_factory=dict)  # measures refused for proportions
    timings: dict = field(default_factory=dict)  # seconds per phase
    rounds: list = field(default_factory=list)  # the fit's rounds (zones, sample share)
    residual: ResidualField | None = None  # with CaptureOptions.residual only
    symmetric: bool = False  # fitted with left and right zones tied as mirror images


# ------------------------------------------------------------------------------------------
# The capture
# ------------------------------------------------------------------------------------------


class _SingleThreadBlas:
    """Run numpy's OpenBLAS on one thread in this thread, for the duration of a ``with``.

    The fit's dense algebra is small (a few hundred unknowns): with several BLAS threads it
    gains nothing on an idle machine and on a busy one the threads wait for each other, which
    made a 230 x 230 solve 20 times slower than on one thread. ``openblas_set_num_threads_local``
    (OpenBLAS >= 0.3.27) changes the calling thread only, so a UI thread is not affected; when
    the library or the symbol is not there, this does nothing (what threadpoolctl does, without
    the dependency).
    """

    _fn = None
    _looked = False

    @classmethod
    def _function(cls):
        if not cls._looked:
            cls._looked = True
            try:
                import ctypes

                libs = Path(np.__file__).resolve().parent.parent / "numpy.libs"
                for lib in sorted(libs.glob("libscipy_openblas*.so*")):
                    fn = getattr(ctypes.CDLL(str(lib)), "openblas_set_num_threads_local", None)
                    if fn is not None:
                        fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
                        cls._fn = fn
                        break
            except OSError:
                cls._fn = None
        return cls._fn

    def __enter__(self):
        fn = self._function()
        self._old = fn(1) if fn is not None else None
        return self

    def __exit__(self, *exc):
        fn = self._function()
        if fn is not None and self._old is not None:
            fn(max(int(self._old), 1))
        return False


class CaptureSetup:
    """What a capture needs from the base, computed once for many examples.

    Parameters
    ----------
    base : Character
        The landmarked neutral base.
    library : Library
        Its measures are the ones proportions are recorded with.
    rules : list of ZoneRule, optional
        Candidate zones (default :func:`candidate_rules`); those whose landmarks the base
        lacks are left out.
    """

    def __init__(self, base: Character, library: Library, rules: list[ZoneRule] | None = None):
        self.base = base
        self.library = library
        self.values = NeutralValues(base, library)
        frame = base.frame  # raises a clear error for a degenerate or incomplete frame
        self.iod = frame.scale
        rules = candidate_rules() if rules is None else list(rules)
        self.rules = [r for r in rules if not base.missing(r.landmarks_used())]
        if not self.rules:
            raise InputError(f"{base.name}: no candidate zone has all its landmarks placed; "
                             "place at least the eye, nose and mouth landmarks")
        self.skipped = [r.id for r in rules if base.missing(r.landmarks_used())]
        zones = [base.build_zone(r, self.values) for r in self.rules]
        self.zoneset = replace(fit.ZoneSet.from_zones(zones), pivot_fixed=np.array(
            [r.motion == "arc" and r.id.startswith(FIXED_PIVOTS) for r in self.rules], bool))
        self._restriction_cache: dict = {}
        verts = base.mesh.vertices
        # Vertices any candidate can reach (with the largest radius the fit allows).
        reach = self.zoneset.radius * np.exp(fit.FitOptions().rho_bounds[1]) * 1.2
        hits = base.mesh.kdtree.query_ball_point(self.zoneset.centre, reach)
        roi = np.zeros(len(verts), dtype=bool)
        for h in hits:
            roi[h] = True
        self.reach = roi
        self.partner = candidate_partners(base, self.rules, self.zoneset, self.values)
        self._mirror: tuple | None = None
        # Per-base work the recording of every expression needs: the measures' surface
        # polylines (cached on the character).
        for m in library.measures:
            if m.kind == "tangential" and not base.missing(m.landmarks):
                base.polyline(*m.landmarks)

    def restriction(self, res: Restriction | None) -> np.ndarray | None:
        """Weight of a restriction on every base vertex (cached)."""
        if res is None:
            return None
        key = repr(res)
        if key not in self._restriction_cache:
            verts = self.base.mesh.vertices
            self._restriction_cache[key] = self.base.restriction_weight(
                res, verts, self.values, vertex_ids=np.arange(len(verts)))
        return self._restriction_cache[key]

    def mirror(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The reflection of vectors in the base's symmetry plane ``(3, 3)`` and, per vertex,
        the vertex at its reflection (``-1`` where there is none within
        :data:`MIRROR_VERTEX_TOLERANCE` iod); the map is ``None`` when the base is not its
        own mirror image over the region the candidates reach (computed once)."""
        if self._mirror is None:
            from app.model.assist import mirror_plane

            base = self.base
            try:
                plane = mirror_plane(base.mesh, base.landmarks)
                normal = plane.normal
                verts = base.mesh.vertices
                dist, near = base.mesh.kdtree.query(plane.reflect(verts))
                ok = dist <= MIRROR_VERTEX_TOLERANCE * self.iod
                vmap = np.where(ok, near, -1)
                if ok[self.reach].mean() < MIRROR_VERTEX_SHARE:
                    vmap = None
            except InputError:
                normal, vmap = base.frame.axis("x"), None
            self._mirror = (np.eye(3) - 2.0 * np.outer(normal, normal), vmap)
        return self._mirror

    def asymmetry(self, displacement: np.ndarray) -> float:
        """How far a displacement field is from its own mirror image: ``|d - M d'| / |d|``
        over the vertices that have a mirror vertex (``d'`` the displacement there);
        ``inf`` on a base that is not its own mirror image."""
        m, vmap = self.mirror()
        if vmap is None:
            return float("inf")
        ok = vmap >= 0
        d = displacement[ok]
        total = float(np.linalg.norm(d))
        if total == 0:
            return 0.0
        return float(np.linalg.norm(d - displacement[vmap[ok]] @ m.T)) / total

    def symmetry(self) -> fit.Symmetry:
        """The candidates' mirror ties (:func:`candidate_partners`)."""
        return fit.Symmetry(self.partner, self.mirror()[0])

    def weights(self, idx: np.ndarray, sample: np.ndarray) -> np.ndarray:
        """Restriction weights ``(len(idx), P)`` of candidates ``idx`` on sample vertices."""
        out = np.ones((len(idx), len(sample)))
        for i, j in enumerate(idx):
            w = self.restriction(self.rules[j].restriction)
            if w is not None:
                out[i] = w[sample]
        return out


def candidate_partners(base: Character, rules: list[ZoneRule], zoneset: fit.ZoneSet,
                       values) -> np.ndarray:
    """Per candidate, the candidate that is its mirror image on the base, itself when it
    sits on the midline (its mirrored centre within ``mirror_match`` of its radius of its
    own), ``-1`` for none: the pairing the clone uses (:func:`app.model.cloning.mirror_partners`,
    by where the zones act and how they move), so a tied capture clones tied."""
    holder = SimpleNamespace(zones=tuple(rules))
    mirrored = mirrored_centres(holder, base, values)
    pairs = mirror_partners(holder, zoneset.centre, zoneset.radius, mirrored,
                            _catalog_of(base))
    out = np.array([-1 if p is None else p for p in pairs], dtype=np.int64)
    for i in np.flatnonzero(out < 0):
        at = mirrored[i]
        if (np.isfinite(at).all() and np.linalg.norm(at - zoneset.centre[i])
                < DEFAULT_OPTIONS.mirror_match * zoneset.radius[i]):
            out[i] = i
    return out


def mirror_restriction(res: Restriction | None, catalog) -> Restriction | None:
    """A restriction's mirror image (its landmarks and centre mirrored, :func:`mirror_ref`)."""
    if res is None:
        return None
    return replace(res, landmarks=tuple(mirror_code(c, catalog) for c in res.landmarks),
                   centre=None if res.centre is None else mirror_ref(res.centre, catalog))


def sample_vertices(displacement: np.ndarray, region: np.ndarray, count: int,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A vertex sample standing for every vertex: (indices, weights).

    Half the inclusion probability is uniform over ``region`` plus the moving vertices, half
    follows the displacement magnitude; each sampled vertex is weighted by
    ``1 / sqrt(probability)`` so that the weighted sum of squares estimates the sum over all.
    """
    mag = np.linalg.norm(displacement, axis=1)
    pool = np.flatnonzero(region | (mag > 0))
    if len(pool) <= count:
        return pool, np.ones(len(pool))
    m = mag[pool]
    prob = 0.5 * count / len(pool) + (0.5 * count * m / m.sum() if m.sum() > 0 else
                                      0.5 * count / len(pool))
    # Cap at 1 and give the spare probability to the others (a few rounds suffice).
    for _ in range(5):
        over = prob > 1
        if not over.any():
            break
        spare = (prob[over] - 1).sum()
        prob[over] = 1
        under = ~over & (prob < 1)
        prob[under] += spare * prob[under] / prob[under].sum()
    prob = np.minimum(prob, 1.0)
    take = rng.random(len(pool)) < prob
    return pool[take], 1.0 / np.sqrt(prob[take])


def capture_expression(setup: CaptureSetup, name: str, example: np.ndarray,
                       options: CaptureOptions | None = None,
                       progress: Callable[[int, int], bool | None] | None = None,
                       description: str = "") -> CaptureResult:
    """Fit one example and return it as a recorded library expression.

    Parameters
    ----------
    setup : CaptureSetup
    name : str
        The expression's name.
    example : (n, 3) float
        The example's vertex positions, in the base's vertex order.
    progress : callable, optional
        ``progress(evaluations, budget)``; ``False`` cancels (:class:`Cancelled`).
    """
    opt = options or CaptureOptions()
    t0 = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(what):
        nonlocal t0
        now = time.perf_counter()
        timings[what] = timings.get(what, 0.0) + now - t0
        t0 = now

    base = setup.base
    neutral = base.mesh.vertices
    ex = np.asarray(example, dtype=np.float64)
    if ex.shape != neutral.shape:
        raise InputError(f"{name}: the example has {len(ex)} vertices, the base "
                         f"{len(neutral)}: examples must have the base's topology and order")
    if not np.isfinite(ex).all():
        raise InputError(f"{name}: the example has non-finite coordinates")
    disp = ex - neutral
    rng = np.random.default_rng(opt.seed)
    sample, pw = sample_vertices(disp, setup.reach, opt.sample, rng)
    x = neutral[sample]
    d = disp[sample]
    zs = setup.zoneset
    w_all = setup.weights(np.arange(len(zs)), sample)
    budget = opt.iterations
    lap("sample")

    def tick(k, total):
        if progress is not None and progress(min(k, budget), budget) is False:
            return False
        return None

    if tick(0, budget) is False:
        raise Cancelled()
    symmetric = opt.symmetry == "on" or (
        opt.symmetry == "auto" and setup.asymmetry(disp) <= SYMMETRIC_WITHIN)
    pool = list(setup.rules)
    proposer = (_Proposer(setup, sample, pw, pool, mirrored=symmetric) if opt.extra_zones
                else None)
    workers = max(1, min(4, os.cpu_count() or 1))
    try:
        with _SingleThreadBlas(), ThreadPoolExecutor(
                workers, initializer=_SingleThreadBlas().__enter__) as threads:
            res = fit.fit_expression(
                x, d, zs, opt.steps, w_all, pw, max_zones=opt.max_zones,
                min_gain=opt.min_share, min_share=opt.min_share, evaluations=budget,
                coarse=opt.coarse, polish=opt.polish,
                coarse_steps=(opt.coarse_steps if opt.coarse_steps is not None
                              else max(2, opt.steps // 2)),
                options=fit.FitOptions(fit_radius=opt.fit_radius, fit_centre=opt.fit_centre,
                                       reg_motion=opt.motion_penalty),
                progress=tick, propose=proposer, executor=threads if workers > 1 else None,
                workers=workers, symmetry=setup.symmetry() if symmetric else None)
    except fit.FitStopped:
        raise Cancelled() from None
    chosen, params = res.chosen, res.params
    lap("fit")
    rules = [_to_rule(setup, pool[j], p) for j, p in zip(chosen, params, strict=True)]
    rules = _unique_ids(rules)
    if opt.feature_units:
        rules = [in_feature_units(r, setup.values) for r in rules]
    rules = [replace(r, solve_direction=True) if r.id.startswith(FREE_DIRECTIONS)
             and r.motion == "line" else r for r in rules]
    expr = Expression(name, tuple(rules), opt.steps, description or
                      f"Captured from an example mesh ({len(rules)} zones).")
    rec = record_expression(expr, base, setup.library)
    expr = rec.expression
    lap("record")
    verts = apply_expression(expr, base, setup.library)
    q = fit.quality(neutral, ex, verts, setup.iod)
    lap("apply")
    tick(budget, budget)
    quality = CaptureQuality(name, q.mean_error, q.max_error, q.mean_error_moving, q.share,
                             q.displacement, q.moving, len(rules), sum(timings.values()))
    field_ = residual_field(base, ex, verts) if opt.residual else None
    return CaptureResult(expr, quality, verts, rec.refused, timings, res.rounds, field_,
                         symmetric)


class _Proposer:
    """Extra candidate zones where the fit so far leaves the most displacement.

    Each round, the sample's residual energy is smoothed over a small neighbourhood and its
    peaks (farther apart than a lip's width) become zone centres, written as an offset in the
    face frame from the nearest landmark (``extra_<code>``), with a small and a larger radius;
    a centre on one side of a lip or lid opening gets that side's restriction.
    """

    PEAKS = 6
    RADII = (0.09, 0.18)

    def __init__(self, setup: CaptureSetup, sample: np.ndarray, pw: np.ndarray,
                 pool: list[ZoneRule], mirrored: bool = False):
        from scipy.spatial import cKDTree

        self.mirrored = mirrored
        self.setup = setup
        self.sample = sample
        self.pw = pw
        self.pool = pool
        base = setup.base
        self.x = base.mesh.vertices[sample]
        iod = setup.iod
        tree = cKDTree(self.x)
        self.near = tree.sparse_distance_matrix(tree, 0.06 * iod, output_type="coo_matrix")
        self.near = (self.near + sparse_identity(len(self.x))).tocsr()
        self.near.data[:] = 1.0
        self.tree = tree
        self.codes = list(base.landmarks)
        self.lm = np.array([base.point(c) for c in self.codes])
        self.done: list[np.ndarray] = []
        sides = []
        for res in _side_restrictions():
            if not base.missing(res.landmarks) and (
                    res.centre is None or not base.missing(res.centre.landmarks)):
                sides.append(res)
        self.sides = sides

    def _restriction_for(self, vertex: int) -> Restriction | None:
        for res in self.sides:
            other = replace(res, landmarks=res.landmarks[::-1])
            keep = self.setup.restriction(res)[vertex]
            if keep >= 0.999 and self.setup.restriction(other)[vertex] <= 0.01:
                return res
        return None

    def __call__(self, view: np.ndarray, residual: np.ndarray):
        setup = self.setup
        iod = setup.iod
        energy = np.zeros(len(self.x))
        energy[view] = (residual**2).sum(1) * self.pw[view] ** 2
        dens = self.near @ energy
        rules: list[ZoneRule] = []
        partner: list[int] = []
        catalog = setup.base.landmarks.catalog
        for _ in range(self.PEAKS):
            i = int(np.argmax(dens))
            if dens[i] <= 0:
                break
            c = self.x[i]
            for j in self.tree.query_ball_point(c, 0.18 * iod):
                dens[j] = 0.0
            if any(np.linalg.norm(c - p) < 0.05 * iod for p in self.done):
                continue
            self.done.append(c)
            k = int(np.argmin(np.linalg.norm(self.lm - c, axis=1)))
            code = self.codes[k]
            offset = tuple(_round(v, 4) for v in setup.base.frame.to_frame(c - self.lm[k]) / iod)
            res = self._restriction_for(int(self.sample[i]))
            ref = PointRef((code,), offset)
            mref = mirror_ref(ref, catalog) if self.mirrored else None
            mc = None if mref is None else setup.base.resolve_point(mref, setup.values)
            own = mc is not None and np.linalg.norm(mc - c) < 0.05 * iod
            for r in self.RADII:
                rules.append(_rule(f"extra_{code}", ref, r, restriction=res))
                partner.append(-1 if mc is None else len(rules) - 1 if own else len(rules))
                if mc is not None and not own:
                    rules.append(_rule(f"extra_{mref.landmarks[0]}", mref, r,
                                       restriction=mirror_restriction(res, catalog)))
                    partner.append(len(rules) - 2)
            if mc is not None and not own:  # its mirror image is proposed with it
                self.done.append(mc)
                for j in self.tree.query_ball_point(mc, 0.18 * iod):
                    dens[j] = 0.0
        if not rules:
            return None, None, None
        zones = [setup.base.build_zone(r, setup.values) for r in rules]
        w = np.ones((len(rules), len(self.sample)))
        for i, r in enumerate(rules):
            rw = setup.restriction(r.restriction)
            if rw is not None:
                w[i] = rw[self.sample]
        self.pool.extend(rules)
        return (fit.ZoneSet.from_zones(zones), w,
                np.array(partner, dtype=np.int64) if self.mirrored else None)


def sparse_identity(n: int):
    from scipy import sparse

    return sparse.identity(n, format="coo")


def _side_restrictions() -> list[Restriction]:
    out = [upper_lip(), lower_lip()]
    for s in SIDES:
        out += [upper_lid(s), lower_lid(s)]
    return out


def _unique_ids(rules: list[ZoneRule]) -> list[ZoneRule]:
    """Number repeated zone ids (``extra_chk_l``, ``extra_chk_l_2``, ...)."""
    seen: dict[str, int] = {}
    out = []
    for r in rules:
        n = seen.get(r.id, 0) + 1
        seen[r.id] = n
        out.append(r if n == 1 else replace(r, id=f"{r.id}_{n}"))
    return out


#: Zone id prefixes (of :func:`candidate_rules`) -> the measure their lengths are written in:
#: a mouth a third as wide as the base's keeps its lip zones a third as large, where in iod
#: units they would cover the whole mouth and move it as one block (Suzanne: 69 -> 88 of 259
#: measure-expression pairs within tolerance, no more folds; the eyes stay in iod, the same
#: change there folded Suzanne's lids). A brow zone is written in its side's brow height
#: (``{s}``: the zone's side), on Suzanne 1.6 times the ICT face's in iod: her raised brows
#: no longer fold (12 folded triangles -> 0; reached pairs: the scan 176 -> 181, Suzanne 91 ->
#: 95).
FEATURE_UNITS = (
    (("lip_", "mouth_corner", "philtrum"), "mouth_width"),
    (("jaw_side", "jaw_arc", "jaw_lower", "chin"), "lower_face_height"),
    (("brow_",), "brow_height_{s}"),
    (("eyelid_",), "eye_width_{s}"),
)


#: Zone id prefixes whose direction the cloning solve may tilt (``ZoneRule.solve_direction``),
#: as in the default library: the mouth corners, whose way up and out differs most between
#: faces (the ICT library's reached pairs within tolerance: the scan 168 -> 176, Suzanne 88 ->
#: 91, the cat 95 -> 103; freeing the lips' and cheeks' zones too reached more, 187-192 on the
#: scan, but bent Suzanne's smile to one side).
FREE_DIRECTIONS = ("mouth_corner",)

# Arcs whose pivot the fit keeps where the candidate puts it: the whole lid turns about the
# default library's blink axis. A pivot fitted to the base's own eyeball does not carry to
# another face's (Suzanne's lids then closed round her protruding eyeballs instead of over
# them); the designed one closes every bundled character's eyes.
FIXED_PIVOTS = ("eyelid_",)


def feature_unit(zone_id: str) -> str | None:
    """The measure :data:`FEATURE_UNITS` gives a zone id, or ``None`` (iod)."""
    for prefixes, measure in FEATURE_UNITS:
        if zone_id.startswith(prefixes):
            if "{s}" not in measure:
                return measure
            side = next((t for t in reversed(zone_id.split("_")) if t in SIDES), None)
            return measure.format(s=side) if side else None
    return None


def in_feature_units(rule: ZoneRule, values) -> ZoneRule:
    """``rule`` with its iod lengths (radius, amount, centre offset, restriction extent) written
    as factors of its feature's measure (:func:`feature_unit`), the same lengths on the base
    (``values``: the base's neutral measures). Unchanged when the zone has no feature unit or
    the library lacks its measure (or it is not positive on the base); pivots stay in iod (a
    jaw hinge is where the head's size puts it)."""
    measure = feature_unit(rule.id)
    if measure is None:
        return rule
    try:
        value = float(values[measure])
    except (InputError, KeyError):
        return rule
    if not np.isfinite(value) or value <= 1e-9 * float(values["iod"]):  # also a negative one
        return rule
    k = float(values["iod"]) / value

    def scaled(sc: Scaled | None) -> Scaled | None:
        if sc is None or sc.measure != "iod":
            return sc
        return Scaled(_round(sc.factor * k, 6), measure)

    def point(p: PointRef | None) -> PointRef | None:
        if p is None or p.offset_unit != "iod" or not any(p.offset):
            return p
        return replace(p, offset=tuple(_round(o * k) for o in p.offset), offset_unit=measure)

    res = rule.restriction
    if res is not None and res.within is not None:
        res = replace(res, within=scaled(res.within), centre=point(res.centre))
    return replace(rule, radius=scaled(rule.radius), amount=scaled(rule.amount),
                   centre=point(rule.centre), restriction=res)


def _round(v: float, digits: int = 5) -> float:
    return float(round(float(v), digits))


def _to_rule(setup: CaptureSetup, template: ZoneRule, p: np.ndarray) -> ZoneRule:
    """The rule of a fitted zone: template centre + offset, scaled radius, fitted motion."""
    frame = setup.base.frame
    iod = setup.iod
    off = frame.to_frame(p[fit.OFF]) / iod
    c = template.centre
    if c.offset_unit != "iod":
        raise InputError(f"candidate zone {template.id}: offsets must be in iod units")
    offset = tuple(_round(a + b) for a, b in zip(c.offset, off, strict=True))
    centre = PointRef(c.landmarks, offset, "iod")
    radius = Scaled(_round(template.radius.factor * np.exp(p[fit.RHO])), template.radius.measure)
    if template.motion == "arc":
        zs1 = fit.ZoneSet.from_zones([setup.base.build_zone(template, setup.values)])
        shift = frame.to_frame(p[1] * zs1.pivot_basis[0, 0] + p[2] * zs1.pivot_basis[0, 1])
        pv = template.pivot
        pivot = PointRef(pv.landmarks, tuple(_round(a + b / iod) for a, b in
                                             zip(pv.offset, shift, strict=True)), "iod")
        return replace(template, centre=centre, radius=radius, pivot=pivot,
                       angle_deg=_round(np.degrees(p[fit.ANGLE]), 4))
    t = frame.to_frame(p[fit.T]) / iod
    amount = float(np.linalg.norm(t))
    direction = tuple(_round(v) for v in (t / amount if amount > 0 else np.array([0, 1.0, 0])))
    if not any(direction):
        direction = (0.0, 1.0, 0.0)
    return replace(template, centre=centre, radius=radius,
                   direction=Direction("frame", direction), amount=Scaled(_round(amount, 6)))


# ------------------------------------------------------------------------------------------
# Many examples
# ------------------------------------------------------------------------------------------


def capture_library(base: Character, examples: list[tuple[str, np.ndarray]], library: Library,
                    options: CaptureOptions | None = None, progress: Progress | None = None,
                    name: str = "captured") -> tuple[Library, list[CaptureResult]]:
    """Capture every example; return a library and the per-expression results.

    The library has ``library``'s measures and one captured expression per example (in the
    examples' order), recorded on ``base``. This is the entry point for a worker thread:
    ``progress(done, total, label)`` is called often, with ``done`` and ``total`` in units of
    warp evaluations (``total`` = examples x the per-expression budget) and ``label`` the
    expression being fitted; returning ``False`` cancels with :class:`Cancelled`
    before anything is returned, so there is nothing half-done to undo.
    """
    opt = options or CaptureOptions()
    if not examples:
        raise InputError("no example expressions to capture")
    seen = set()
    for n, _ in examples:
        if not isinstance(n, str) or not n.strip():
            raise InputError("an example has an empty name")
        if n in seen:
            raise InputError(f"two examples are named {n!r}")
        seen.add(n)
    setup = CaptureSetup(base, library)
    per = opt.iterations
    total = len(examples) * per
    results = []
    for i, (n, verts) in enumerate(examples):
        def inner(k, _budget, i=i, n=n):
            if progress is None:
                return None
            return progress(i * per + min(int(k), per), total, n)

        if progress is not None and progress(i * per, total, n) is False:
            raise Cancelled()
        results.append(capture_expression(setup, n, verts, opt, inner))
    if progress is not None:
        progress(total, total, "done")
    lib = Library(measures=library.measures, expressions=tuple(r.expression for r in results),
                  name=name, base_name=base.name,
                  base_neutral={m.name: setup.values[m.name] for m in library.measures
                                if not base.missing(m.landmarks)})
    return lib, results


def read_examples(path, base_vertices: int | None = None) -> tuple[object, list]:
    """Examples from a folder of meshes (one per expression, named after it by file stem)
    or from one glTF/GLB with morph targets (names kept).

    Returns ``(neutral, [(name, vertices)])``: ``neutral`` is the GLB's base mesh (or the
    folder's ``neutral.*`` file) when there is one, else ``None``. A folder's file called
    ``neutral`` is the neutral, not an expression.
    """
    from app.io.meshes import SUPPORTED_READ, read_glb_targets, read_mesh

    p = Path(path)
    if p.is_dir():
        files = sorted(f for f in p.iterdir()
                       if f.is_file() and f.suffix.lower() in SUPPORTED_READ)
        if not files:
            raise InputError(f"{p}: no mesh files ({', '.join(SUPPORTED_READ)}) in the folder")
        neutral, out = None, []
        for f in files:
            mesh = read_mesh(f)
            if f.stem.lower() == "neutral":
                neutral = mesh
                continue
            out.append((f.stem, mesh.vertices))
        if not out:
            raise InputError(f"{p}: the folder holds only a neutral mesh, no expressions")
        return neutral, out
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    if p.suffix.lower() in (".glb", ".gltf"):
        neutral, targets = read_glb_targets(p)
        if not targets:
            raise InputError(f"{p.name}: no morph targets to capture")
        return neutral, [(n, v) for n, v in targets]
    raise InputError(f"{p}: give a folder of meshes or a .glb/.gltf file with morph targets")


# ------------------------------------------------------------------------------------------
# Diagnostics
# ------------------------------------------------------------------------------------------


def opening_loop(base: Character, corner_a: str, corner_b: str) -> np.ndarray | None:
    """Vertices of the mesh's boundary loop around an opening (eye or mouth), in order.

    The loop whose centre is nearest the midpoint of the two corner landmarks, if that is
    closer than a third of their distance; ``None`` for a closed mesh there.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = base.mesh.faces
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    be = uniq[count == 1]
    if not len(be):
        return None
    n = base.mesh.n_vertices
    graph = coo_matrix((np.ones(len(be)), (be[:, 0], be[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    verts = np.unique(be)
    a, b = base.point(corner_a), base.point(corner_b)
    mid = 0.5 * (a + b)
    best, best_d = None, np.inf
    for lab in np.unique(label[verts]):
        loop = verts[label[verts] == lab]
        d = np.linalg.norm(base.mesh.vertices[loop].mean(axis=0) - mid)
        if d < best_d:
            best, best_d = loop, d
    if best is None or best_d > np.linalg.norm(b - a) / 3:
        return None
    return best


def opening_gap(base: Character, vertices: np.ndarray, corner_a: str, corner_b: str,
                rings=(1, 2, 3), inner: float = 0.8) -> tuple[float, float] | None:
    """How far an opening's two margins are apart on a deformed mesh: ``(crossing, open)``.

    Around the boundary loop of the opening (:func:`opening_loop`) the margin is the band of
    vertex rings ``rings`` edges away from it (where lids or lips touch when closed). Each ring
    is split into its upper and lower side by the line between the corners (on the neutral
    mesh); along the middle ``inner`` part of the width, the gap is the upper side's height
    above the lower one (face-frame ``y``), in inter-ocular distances. Returns the smallest gap
    over the band (``< 0``: the margins cross) and the largest gap along the ring where the
    margins are closest (``~0``: they meet). ``None`` if the mesh has no such opening.
    """
    from scipy.sparse import coo_matrix

    loop = opening_loop(base, corner_a, corner_b)
    if loop is None:
        return None
    f = base.mesh.faces
    n = base.mesh.n_vertices
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    adj = adj + adj.T
    seen = np.zeros(n, dtype=bool)
    seen[loop] = True
    ring_of = {0: loop}
    for k in range(1, max(rings) + 1):
        nb = np.flatnonzero(adj @ seen.astype(np.float64) > 0)
        new = nb[~seen[nb]]
        seen[new] = True
        ring_of[k] = new
    fr = base.frame
    a, b = base.point(corner_a), base.point(corner_b)
    width = np.linalg.norm(b - a)
    u = (b - a) / width
    up = fr.axis("y") - u * (fr.axis("y") @ u)
    up /= np.linalg.norm(up)
    ts = np.linspace(0.5 * (1 - inner) * width, (1 - 0.5 * (1 - inner)) * width, 50)
    verts = np.asarray(vertices, np.float64)
    lows, highs = [], []
    for k in rings:
        ring = ring_of[k]
        upper = (base.mesh.vertices[ring] - a) @ up > 0
        if upper.sum() < 2 or (~upper).sum() < 2:
            continue
        rel = verts[ring] - a
        t, h = rel @ u, rel @ up
        ou, ol = np.argsort(t[upper]), np.argsort(t[~upper])
        gap = (np.interp(ts, t[upper][ou], h[upper][ou])
               - np.interp(ts, t[~upper][ol], h[~upper][ol])) / fr.scale
        lows.append(gap.min())
        highs.append(gap.max())
    if not lows:
        return None
    return float(min(lows)), float(min(highs))


# ------------------------------------------------------------------------------------------
# Optional per-vertex residual (off by default)
# ------------------------------------------------------------------------------------------

RESIDUAL_FORMAT = "expression-cloning/capture-residual"


@dataclass(frozen=True)
class ResidualField:
    """What the zones of one captured expression leave over, as a field on the base's face.

    NOT a rule: a per-vertex correction sampled on the base, kept beside the library (never in
    it) and carried onto another model through the landmarks: points and vectors are in the
    base's face frame, in inter-ocular distances; a target point is mapped into that space by a
    thin-plate spline from the target's landmarks to the base's (both in their own face frames,
    scaled by their own iod), and takes the inverse-distance mean of the nearest residual
    vectors, turned into the target's frame and scaled by its iod.

    Attributes
    ----------
    points : (K, 3) float
        Base vertices (face frame / iod) where the residual is not negligible.
    vectors : (K, 3) float
        The residual there (face frame / iod).
    """

    points: np.ndarray
    vectors: np.ndarray


def residual_field(base: Character, example: np.ndarray, fitted: np.ndarray,
                   threshold: float = 2e-4) -> ResidualField:
    """The residual ``example - fitted`` on the base vertices that move by more than
    ``threshold`` iod, in the base's face frame."""
    fr = base.frame
    r = (np.asarray(example, np.float64) - np.asarray(fitted, np.float64)) / fr.scale
    keep = np.linalg.norm(r, axis=1) > threshold
    pts = fr.to_frame(base.mesh.vertices[keep] - fr.origin) / fr.scale
    return ResidualField(pts, fr.to_frame(r[keep]))


def library_residuals(base: Character, library: Library, examples
                      ) -> tuple[dict, dict[str, ResidualField]]:
    """The per-vertex residuals of a captured ``library`` against its ``examples`` (``[(name,
    vertices)]`` on the base): each example minus its expression's zones on the base, as
    ``capture --residual`` computes them; ``(base landmarks, fields)`` as
    :func:`load_residuals` returns them. Examples without an expression are skipped."""
    names = set(library.expression_names())
    fields = {n: residual_field(base, ex, apply_expression(library.expression(n), base, library))
              for n, ex in examples if n in names}
    codes = list(base.landmarks)
    return dict(zip(codes, frame_landmarks(base, codes), strict=True)), fields


def frame_landmarks(char: Character, codes) -> np.ndarray:
    """The landmarks ``codes`` of ``char`` in its face frame, in inter-ocular distances (the
    space residual fields live in), ``(k, 3)``."""
    fr = char.frame
    return fr.to_frame(np.array([char.point(c) for c in codes]) - fr.origin) / fr.scale


def _tps(src: np.ndarray, dst: np.ndarray):
    """The 3-D thin-plate (biharmonic, kernel ``r``) spline mapping ``src`` landmarks onto
    ``dst``, with its affine part (``scipy.interpolate.RBFInterpolator``)."""
    from scipy.interpolate import RBFInterpolator

    return RBFInterpolator(src, dst, kernel="linear", degree=1)


def transfer_residual(field: ResidualField, base_landmarks: dict, target: Character,
                      neighbours: int = 4, reach: float = 0.03) -> np.ndarray:
    """The residual displacement ``(n, 3)`` for the target's vertices.

    ``base_landmarks`` maps codes to the base's landmarks in its face frame / iod (as stored
    with the field). Target vertices farther than ``reach`` iod (after the landmark mapping)
    from every residual point get none.
    """
    from scipy.spatial import cKDTree

    codes = [c for c in base_landmarks if target.has(c)]
    if len(codes) < 8:
        raise InputError(f"{target.name}: the residual needs at least 8 of the base's "
                         "landmarks placed on the target")
    src = frame_landmarks(target, codes)
    dst = np.array([base_landmarks[c] for c in codes])
    fr = target.frame
    q = fr.to_frame(target.mesh.vertices - fr.origin) / fr.scale
    mapped = _tps(src, dst)(q)
    out = np.zeros_like(q)
    if not len(field.points):
        return out
    dist, idx = cKDTree(field.points).query(mapped, k=min(neighbours, len(field.points)))
    dist = dist.reshape(len(q), -1)
    idx = idx.reshape(len(q), -1)
    w = 1.0 / np.maximum(dist, 1e-6)
    w[dist > reach] = 0.0
    tot = w.sum(1)
    ok = tot > 0
    vec = (field.vectors[idx] * w[..., None]).sum(1)
    out[ok] = vec[ok] / tot[ok, None]
    return fr.to_model(out) * fr.scale


def save_residuals(path, base: Character, fields: dict[str, ResidualField]) -> None:
    """Write the residual fields of a captured library beside it (``.npz``, no pickle)."""
    import io

    from app.io.atomic import atomic_write_bytes

    codes = list(base.landmarks)
    arrays = {"format": np.array(RESIDUAL_FORMAT), "landmark_codes": np.array(codes),
              "landmark_points": frame_landmarks(base, codes)}
    for i, (name, f) in enumerate(fields.items()):
        arrays[f"name_{i}"] = np.array(name)
        arrays[f"points_{i}"] = f.points
        arrays[f"vectors_{i}"] = f.vectors
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(Path(path), buf.getvalue())


def load_residuals(path) -> tuple[dict, dict[str, ResidualField]]:
    """Read residual fields written by :func:`save_residuals`: (base landmarks, fields)."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            if str(z["format"]) != RESIDUAL_FORMAT:
                raise InputError(f"{path}: not a capture residual file")
            lms = dict(zip([str(c) for c in z["landmark_codes"]], z["landmark_points"],
                           strict=True))
            fields = {}
            i = 0
            while f"name_{i}" in z:
                fields[str(z[f"name_{i}"])] = ResidualField(z[f"points_{i}"],
                                                             z[f"vectors_{i}"])
                i += 1
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: cannot read the residual file ({exc})") from None
    return lms, fields
