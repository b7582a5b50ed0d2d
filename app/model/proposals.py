"""Assisted landmarking on a model: proposals, symmetry, review state and the checklist.

Everything here returns new values and changes nothing in place, so that an interface can
wrap each step in one undoable command (store the old and the new :class:`Review`).

- :func:`propose_from_picks` -- from 4 or more picked landmarks (any species), every other
  landmark of a template (the base face by default) carried over by a similarity fit and a
  thin-plate spline, projected onto the target surface and, for the landmarks with a
  geometric definition, moved by the rules of :mod:`app.model.landmark_rules`; each with a
  confidence.
- :func:`detect` (in :mod:`app.detect.pipeline`) -- automatic detection on human-like faces;
  :func:`proposals_from_detection` turns its result into proposals.
- :func:`mirror_plane`, :func:`mirror_landmarks`, :func:`snap_to_midline` -- symmetry.
- :class:`Review` -- confirmed landmarks plus proposals awaiting the artist (accept one, accept
  all, reject, move), and :func:`checklist` of what each library expression still lacks.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from app.core.errors import InputError
from app.core.mesh import TriMesh
from app.deform.landmark_fit import (
    COPLANAR_TOLERANCE,
    Plane,
    coplanarity,
    mirror_plane_from_landmarks,
    plane_section_closest,
    refine_mirror_plane,
    similarity_fit,
    transfer_points,
)
from app.model.landmark_rules import (
    RULES,
    carried_frame,
    frame_of,
    from_the_front,
    refine_landmarks,
    template_offsets,
)
from app.model.landmarks import (
    LandmarkSet,
    SurfacePoint,
    project_to_surface,
    snap_to_surface,
)

#: Where a proposal came from.
SOURCES = ("picks", "detected", "mirrored", "midline")
#: Minimum number of picks for a proposal.
MIN_PICKS = 4


@dataclass(frozen=True)
class Proposal:
    """A landmark suggested to the artist, not yet confirmed.

    Attributes
    ----------
    code : str
    point : SurfacePoint
    confidence : float
        In [0, 1]: 1 is as sure as the method gets; below ~0.5 it deserves a look.
    source : str
        One of :data:`SOURCES`.
    """

    code: str
    point: SurfacePoint
    confidence: float
    source: str


# --- proposals from picks --------------------------------------------------------------------


def propose_from_picks(
    mesh: TriMesh,
    picks: Mapping[str, SurfacePoint],
    template: Mapping[str, SurfacePoint],
    codes: Iterable[str] | None = None,
    template_mesh: TriMesh | None = None,
    refine: bool = True,
) -> dict[str, Proposal]:
    """Propose landmarks on ``mesh`` from a few picked ones and a landmarked template.

    The template's landmarks are carried onto the target by a similarity fit of the picks
    followed by a thin-plate spline through them
    (:func:`app.deform.landmark_fit.transfer_points`) and projected onto the target surface
    (closest point); then, with ``refine``, the landmarks with a geometric definition are moved
    by :func:`app.model.landmark_rules.refine_landmarks` (outline depth from the head's width,
    zygion at the widest point, tragion at the ear's root, eyelid margins on an eye opening,
    glabella and nasion on the midline profile).

    Parameters
    ----------
    mesh : TriMesh
        The target.
    picks : mapping of code -> SurfacePoint
        Landmarks placed on the target (at least :data:`MIN_PICKS`, not coplanar); only codes
        the template also has are used.
    template : mapping of code -> SurfacePoint
        A landmarked model, e.g. the base face's :class:`LandmarkSet`.
    codes : iterable of str, optional
        Which codes to propose (default: every template code not picked).
    template_mesh : TriMesh, optional
        The template's mesh. The rules are also applied on the template, each landmark keeps
        the template's offset from its rule's answer, and a rule that does not describe the
        template's own landmark is not used for it
        (:func:`app.model.landmark_rules.template_offsets`):
        so the template onto itself, or onto a rotated, scaled copy, is reproduced exactly.
        Default: the bundled base face's mesh when ``template`` is its landmark set
        (:func:`bundled_template_mesh`); for any other template without a mesh the rules are
        skipped (the plain transfer).
    refine : bool
        Apply the geometric rules (default). ``False`` gives the plain transfer.

    Returns
    -------
    dict of code -> Proposal
        In template order. Confidence falls with the distance to the nearest pick (in units of
        the picks' spread) and with the gap between the carried point and the surface; a
        landmark a rule placed has it scaled by the rule's factor
        (:data:`app.model.landmark_rules.RULE_CONFIDENCE`: low for the outline, whose place on a
        non-human head is partly a matter of definition).

    Raises
    ------
    InputError
        Too few shared picks, or coplanar ones (the message names them).
    """
    shared = [c for c in template if c in picks]
    if len(shared) < MIN_PICKS:
        raise InputError(
            f"place at least {MIN_PICKS} landmarks the template also has "
            f"(have {len(shared)}: {', '.join(shared) or 'none'})"
        )
    dst = np.array([picks[c].point for c in shared])
    src = np.array([template[c].point for c in shared])
    if coplanarity(dst) < COPLANAR_TOLERANCE or coplanarity(src) < COPLANAR_TOLERANCE:
        raise InputError(
            f"the picked landmarks {', '.join(shared)} are (nearly) coplanar: "
            "pick one off their plane (e.g. the nose tip)"
        )
    wanted = [c for c in (template if codes is None else codes) if c in template and c not in picks]
    if not wanted:
        return {}
    q = np.array([template[c].point for c in wanted])
    try:
        carried = transfer_points(src, dst, q)
    except ValueError as exc:
        raise InputError(f"cannot propose from these picks: {exc}") from None
    sps = snap_to_surface(mesh, carried)
    spread = float(np.sqrt(np.mean(np.sum((dst - dst.mean(axis=0)) ** 2, axis=1))))
    near = np.min(np.linalg.norm(carried[:, None, :] - dst[None, :, :], axis=2), axis=1)
    gap = np.array([np.linalg.norm(sp.point - p) for sp, p in zip(sps, carried, strict=True)])
    conf = np.clip(1.0 - 0.5 * near / spread, 0.05, 1.0) * np.clip(1.0 - gap / spread, 0.05, 1)
    if refine and template_mesh is None:
        template_mesh = bundled_template_mesh(template)
    if refine and template_mesh is not None:
        sps, conf = _refined(
            mesh, template, template_mesh, shared, src, dst, wanted, carried, sps, conf
        )
    return {
        c: Proposal(c, sp, round(float(k), 3), "picks")
        for c, sp, k in zip(wanted, sps, conf, strict=True)
    }


_BUNDLED: dict = {}


def bundled_template() -> LandmarkSet | None:
    """The bundled base face's landmarks (the default template), or ``None`` if not shipped
    or unreadable. Read once; the one loader of them (proposals, the detector's MediaPipe
    table, the command line's default template)."""
    if "landmarks" not in _BUNDLED:
        from app.core.resources import DEFAULT_BASE_MESH, landmarks_beside
        from app.model.landmarks import load_landmarks

        try:
            _BUNDLED["landmarks"] = load_landmarks(landmarks_beside(DEFAULT_BASE_MESH))
        except (OSError, InputError):
            _BUNDLED["landmarks"] = None
    return _BUNDLED["landmarks"]


def bundled_template_mesh(template: Mapping[str, SurfacePoint]) -> TriMesh | None:
    """The bundled base face's mesh if ``template`` holds its landmarks (the default template
    of the command line and the interface), else ``None``. Read once."""
    known = bundled_template()
    if known is None or set(known) != set(template):
        return None
    if any(not np.allclose(template[c].point, known[c].point, rtol=0, atol=1e-9) for c in known):
        return None
    if "mesh" not in _BUNDLED:
        from app.core.resources import DEFAULT_BASE_MESH
        from app.io.meshes import read_mesh

        try:
            _BUNDLED["mesh"] = read_mesh(DEFAULT_BASE_MESH)
        except (OSError, InputError):
            _BUNDLED["mesh"] = None
    return _BUNDLED["mesh"]


def _refined(mesh, template, template_mesh, shared, src, dst, wanted, carried, sps, conf):
    """:func:`propose_from_picks`' geometric rules (unchanged when the template has no frame)."""
    tpoints = {c: np.asarray(template[c].point, dtype=np.float64) for c in template}
    tframe = frame_of(tpoints)
    if tframe is None:
        return sps, conf
    picked = dict(zip(shared, dst, strict=True))
    frame = carried_frame(tframe, similarity_fit(src, dst), picked)
    local = {c: tframe.point_to_frame(p) / tframe.scale for c, p in tpoints.items()}
    offsets = template_offsets(template_mesh, tpoints) if template_mesh is not None else None
    sps, conf = list(sps), np.array(conf, dtype=np.float64)
    index = {c: i for i, c in enumerate(wanted)}
    # Landmarks no rule places: off the surface, where a viewer facing the face sees them.
    plain = [c for c in wanted if not any(c in codes for codes in RULES.values())]
    if plain:
        i = np.array([index[c] for c in plain])
        closest = np.array([sps[j].point for j in i])
        front = from_the_front(mesh, frame, carried[i], closest)
        changed = np.flatnonzero(np.any(front != closest, axis=1))
        if len(changed):
            for j, sp in zip(i[changed], snap_to_surface(mesh, front[changed]), strict=True):
                sps[j] = sp
    est = {c: sp.point for c, sp in zip(wanted, sps, strict=True)}
    moved = refine_landmarks(mesh, frame, est, picked, local, offsets)
    if not moved:
        return sps, conf
    codes = list(moved)
    snapped = snap_to_surface(mesh, np.array([moved[c].point for c in codes]))
    for c, sp in zip(codes, snapped, strict=True):
        sps[index[c]] = sp
        conf[index[c]] *= moved[c].confidence
    return sps, conf


def proposals_from_detection(detection) -> dict[str, Proposal]:
    """The proposals of a :class:`app.detect.pipeline.Detection` (empty if not detected)."""
    if not detection.detected:
        return {}
    return {
        c: Proposal(c, sp, float(detection.confidence.get(c, 0.0)), "detected")
        for c, sp in detection.points.items()
    }


# --- symmetry --------------------------------------------------------------------------------


def _pairs_and_midline(landmarks: Mapping[str, SurfacePoint], catalog):
    right, left, mid = [], [], []
    for lm in catalog:
        if lm.code not in landmarks:
            continue
        if lm.side == "midline":
            mid.append(landmarks[lm.code].point)
        elif lm.side == "right" and lm.mirror in landmarks:
            right.append(landmarks[lm.code].point)
            left.append(landmarks[lm.mirror].point)
    as_arr = lambda a: np.array(a).reshape(-1, 3)  # noqa: E731
    return as_arr(right), as_arr(left), as_arr(mid)


def mirror_plane(mesh: TriMesh, landmarks: LandmarkSet, refine: bool = True) -> Plane:
    """The model's bilateral symmetry plane.

    From the paired landmarks (both partners placed) and the midline ones; with ``refine``,
    then fitted to the surface near the landmarks (vertices within 1.5 x the landmarks' radius
    of their centroid), keeping the landmark terms.

    Raises
    ------
    InputError
        Not enough landmarks (one pair, or three midline landmarks, are needed).
    """
    right, left, mid = _pairs_and_midline(landmarks, landmarks.catalog)
    try:
        plane = mirror_plane_from_landmarks(right, left, mid)
    except ValueError as exc:
        raise InputError(f"{mesh.name}: no mirror plane: {exc}") from None
    if not refine:
        return plane
    pts = np.vstack([right, left, mid])
    centre = pts.mean(axis=0)
    reach = 1.5 * max(float(np.max(np.linalg.norm(pts - centre, axis=1))), 1e-12)
    region = np.linalg.norm(mesh.vertices - centre, axis=1) <= reach
    if region.sum() < 10:
        return plane
    refined = refine_mirror_plane(plane, mesh.vertices, mesh.kdtree, region, right, left, mid)
    # Refinement must not run off to another plane (a head can also be symmetric front/back).
    if abs(float(refined.normal @ plane.normal)) < np.cos(np.radians(20.0)):
        return plane
    return refined


def mirror_landmarks(
    mesh: TriMesh,
    landmarks: LandmarkSet,
    plane: Plane,
    codes: Iterable[str] | None = None,
    side: str | None = None,
    overwrite: bool = False,
) -> dict[str, Proposal]:
    """Mirror placed landmarks to their partners, snapped onto the surface.

    Parameters
    ----------
    mesh : TriMesh
    landmarks : LandmarkSet
    plane : Plane
    codes : iterable of str, optional
        Landmarks to mirror (e.g. ``["ex_r"]`` proposes ``ex_l``).
    side : {"right", "left"}, optional
        Mirror every placed landmark of that side (the subject's) to the other side.
    overwrite : bool
        Also propose partners that are already placed (default: only missing ones).

    Returns
    -------
    dict of partner code -> Proposal
        Confidence from how far the reflected point was from the surface.
    """
    cat = landmarks.catalog
    if codes is None and side is None:
        raise InputError("say which landmarks to mirror (codes) or which side")
    if side is not None and side not in ("right", "left"):
        raise InputError(f"side must be 'right' or 'left', got {side!r}")
    chosen = list(codes) if codes is not None else [c for c in landmarks if cat[c].side == side]
    todo = []
    for c in chosen:
        if c not in landmarks:
            raise InputError(f"landmark {c!r} is not placed, so it cannot be mirrored")
        partner = cat.mirror_of(c)
        if partner is None:
            continue  # midline: see snap_to_midline
        if partner in landmarks and not overwrite:
            continue
        todo.append((c, partner))
    if not todo:
        return {}
    reflected = plane.reflect(np.array([landmarks[c].point for c, _ in todo]))
    sps = project_to_surface(mesh, reflected)
    scale = _model_scale(landmarks, mesh)
    out = {}
    for (_, partner), sp, p in zip(todo, sps, reflected, strict=True):
        gap = float(np.linalg.norm(sp.point - p)) / scale
        out[partner] = Proposal(
            partner, sp, round(float(np.clip(1 - gap / 0.1, 0.05, 1)), 3), "mirrored"
        )
    return out


def snap_to_midline(
    mesh: TriMesh, landmarks: LandmarkSet, plane: Plane, codes: Iterable[str] | None = None
) -> dict[str, Proposal]:
    """Move midline landmarks onto the mirror plane, staying on the surface.

    Each goes to the point of the surface on the plane nearest to where it is.

    Parameters
    ----------
    codes : iterable of str, optional
        Default: every placed midline landmark.
    """
    cat = landmarks.catalog
    chosen = [c for c in landmarks if cat[c].side == "midline"] if codes is None else list(codes)
    out = {}
    scale = _model_scale(landmarks, mesh)
    for c in chosen:
        if c not in landmarks:
            raise InputError(f"landmark {c!r} is not placed")
        if cat[c].side != "midline":
            raise InputError(f"landmark {c!r} is not a midline landmark")
        hit = plane_section_closest(mesh.vertices, mesh.faces, plane, landmarks[c].point)
        if hit is None:
            raise InputError(f"{mesh.name}: the mirror plane does not cut the surface")
        tri, bary, point = hit
        moved = float(np.linalg.norm(point - landmarks[c].point)) / scale
        out[c] = Proposal(
            c,
            SurfacePoint(point, tri, bary),
            round(float(np.clip(1 - moved / 0.2, 0.05, 1)), 3),
            "midline",
        )
    return out


def _model_scale(landmarks: Mapping[str, SurfacePoint], mesh: TriMesh) -> float:
    """Inter-ocular distance when both outer eye corners are placed, else a tenth of the mesh."""
    if "ex_r" in landmarks and "ex_l" in landmarks:
        d = float(np.linalg.norm(landmarks["ex_r"].point - landmarks["ex_l"].point))
        if d > 0:
            return d
    return 0.1 * mesh.bbox_diagonal


# --- review ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Review:
    """Confirmed landmarks and the proposals awaiting the artist. Immutable: every operation
    returns a new Review, so an undo command just keeps the one before.

    Attributes
    ----------
    confirmed : LandmarkSet
    proposals : dict of code -> Proposal
        Never a code that is confirmed.
    """

    confirmed: LandmarkSet
    proposals: dict[str, Proposal] = field(default_factory=dict)

    def is_confirmed(self, code: str) -> bool:
        return code in self.confirmed

    def is_proposed(self, code: str) -> bool:
        return code in self.proposals

    def point(self, code: str) -> SurfacePoint:
        """The confirmed point, else the proposed one (``KeyError`` if neither)."""
        if code in self.confirmed:
            return self.confirmed[code]
        if code in self.proposals:
            return self.proposals[code].point
        raise KeyError(f"landmark {code!r} is neither placed nor proposed")

    def confidence(self, code: str) -> float:
        """1 for a confirmed landmark, the proposal's confidence otherwise."""
        if code in self.confirmed:
            return 1.0
        return self.proposals[code].confidence

    def with_proposals(
        self, proposals: Mapping[str, Proposal], replace_existing: bool = True
    ) -> Review:
        """Add proposals (never over confirmed landmarks)."""
        new = dict(self.proposals)
        for c, p in proposals.items():
            if c in self.confirmed or (c in new and not replace_existing):
                continue
            new[c] = p
        return replace(self, proposals=new)

    def accept(self, codes: Iterable[str]) -> Review:
        """Confirm the given proposals."""
        conf = self.confirmed.copy()
        props = dict(self.proposals)
        for c in codes:
            if c not in props:
                raise InputError(f"landmark {c!r} has no proposal to accept")
            conf.set(c, props.pop(c).point)
        return Review(conf, props)

    def accept_all(self, min_confidence: float = 0.0) -> Review:
        """Confirm every proposal at or above ``min_confidence``."""
        return self.accept([c for c, p in self.proposals.items() if p.confidence >= min_confidence])

    def reject(self, codes: Iterable[str]) -> Review:
        props = dict(self.proposals)
        for c in codes:
            props.pop(c, None)
        return replace(self, proposals=props)

    def place(self, code: str, point: SurfacePoint) -> Review:
        """The artist placed or dragged ``code``: it is confirmed there."""
        conf = self.confirmed.copy()
        conf.set(code, point)
        props = {c: p for c, p in self.proposals.items() if c != code}
        return Review(conf, props)

    def with_landmarks(self, changes: Mapping[str, SurfacePoint | None]) -> Review:
        """Confirm several landmarks where given (``None`` removes one); codes confirmed
        afterwards lose their proposal (placing, dragging, mirroring, accepting)."""
        conf = self.confirmed.copy()
        for c, sp in changes.items():
            if sp is None:
                if c in conf:
                    conf.remove(c)
            else:
                conf.set(c, sp)
        return Review(conf, {c: p for c, p in self.proposals.items() if c not in conf})

    def carried_codes(self) -> list[str]:
        """The proposed codes carried from picks (source ``"picks"``)."""
        return [c for c, p in self.proposals.items() if p.source == "picks"]

    def carried_again(self, mesh: TriMesh, template: Mapping[str, SurfacePoint]) -> Review:
        """The proposals carried from picks carried again from the confirmed landmarks (after
        the confirmed set changed, see :func:`propose_from_picks`); kept as they were when the
        confirmed landmarks no longer allow it (too few, coplanar)."""
        again = self.carried_codes()
        if not again:
            return self
        try:
            carried = propose_from_picks(mesh, self.confirmed, template, codes=again)
        except InputError:
            return self
        return replace(self, proposals={**self.proposals, **carried})

    def combined(self) -> LandmarkSet:
        """Confirmed plus proposed landmarks, as one set (e.g. to preview a clone)."""
        out = self.confirmed.copy()
        for c, p in self.proposals.items():
            out.set(c, p.point)
        return out


# --- checklist -------------------------------------------------------------------------------


@dataclass(frozen=True)
class ChecklistItem:
    """What one expression needs that the model does not have confirmed yet.

    Attributes
    ----------
    expression : str
    missing : tuple of str
        Needed landmarks neither confirmed nor proposed.
    proposed : tuple of str
        Needed landmarks that are only proposed (accept them to use them).
    findings : tuple of str
        The messages of the model's findings that break the expression
        (:class:`app.model.diagnosis.Finding`, when the checklist was given them).
    """

    expression: str
    missing: tuple[str, ...]
    proposed: tuple[str, ...]
    findings: tuple[str, ...] = ()

    @property
    def ready(self) -> bool:
        """Every needed landmark is confirmed: the expression can be cloned."""
        return not self.missing and not self.proposed

    @property
    def sound(self) -> bool:
        """Ready, and no finding of :func:`app.model.diagnosis.diagnose` breaks it: the
        expression can be cloned and will read."""
        return self.ready and not self.findings


def checklist(
    library,
    landmarks: Mapping[str, SurfacePoint],
    proposals: Mapping[str, Proposal] | None = None,
    findings=(),
) -> list[ChecklistItem]:
    """Per expression of ``library``, what is missing before it can be cloned.

    Parameters
    ----------
    library : Library
    landmarks : mapping of code -> SurfacePoint
        The confirmed landmarks.
    proposals : mapping of code -> Proposal, optional
    findings : iterable of Finding, optional
        What :func:`app.model.diagnosis.diagnose` found on the model: those that break an
        expression are in its item (:attr:`ChecklistItem.findings`).

    Returns
    -------
    list of ChecklistItem
        In library order; codes in catalog order.
    """
    proposals = proposals or {}
    order = (
        {c: i for i, c in enumerate(getattr(landmarks, "catalog", None).codes)}
        if hasattr(landmarks, "catalog")
        else {}
    )
    items = []
    for expr in library.expressions:
        needed = sorted(library.landmarks_needed(expr), key=lambda c: (order.get(c, 1 << 30), c))
        missing = tuple(c for c in needed if c not in landmarks and c not in proposals)
        proposed = tuple(c for c in needed if c not in landmarks and c in proposals)
        broken = tuple(
            f.message for f in findings if f.severity == "error" and expr.name in f.expressions
        )
        items.append(ChecklistItem(expr.name, missing, proposed, broken))
    return items
