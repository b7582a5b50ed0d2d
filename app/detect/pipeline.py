"""Detect our landmarks on a mesh: view search, MediaPipe, back-projection, gates.

1. **View search.** The mesh is rendered from candidate directions around its bounding sphere
   (the six axis directions first, then the eight diagonals), each image also tried turned by
   90, 180 and 270 degrees, so a face lying on its side or upside down is seen upright once.
2. **Coarse gate.** Every face MediaPipe reports is cast back onto the mesh (exact rays
   through the known camera) and fitted to MediaPipe's canonical face by a similarity
   (:func:`shape_gate`). A face found on the back of a head, a profile or a cartoon does not
   have a face's 3D shape where it lands on the mesh, and fails. The best candidate that
   passes is kept.
3. **Refined view.** The fit gives the face's pose; the face is rendered again from straight in
   front, upright and filling the image, and detected again (accuracy).
4. **Final gates.** The refined detection must pass the shape gate again, and must be stable:
   two more renders with the camera rolled by +-:data:`ROLL_DEGREES` must land on the same
   surface points. Per landmark, the spread between the three views and how obliquely the view
   meets the surface give its confidence.

A failed gate means "not detected": nothing is proposed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from app.core.errors import InputError
from app.core.mesh import TriMesh
from app.core.progress import Progress, report
from app.deform.landmark_fit import GateResult, shape_gate
from app.detect.backproject import backproject
from app.detect.camera import Camera, rotate_image, unrotate_pixels
from app.detect.mapping import EX_L, EX_R, N_MESH_POINTS, MediaPipeTable, default_table
from app.model.landmark_rules import OUTLINE_CODES as OUTLINE
from app.model.landmarks import SurfacePoint, project_to_surface, snap_to_surface

#: Shape gate (units: inter-ocular distances). A real face of another person than MediaPipe's
#: canonical one stays well within these; calibrated in docs/landmarking/README.md.
COARSE_MEDIAN = 0.12
FINAL_MEDIAN = 0.10
FINAL_INLIERS = 0.80
#: Stability gate: median spread of the 468 points between the rolled views (iod).
STABILITY_MEDIAN = 0.04
ROLL_DEGREES = 8.0
VIEW_ANGLE = 30.0
#: A coarse candidate this good ends the view search early.
GOOD_ENOUGH = 0.07
#: Codes on the face's outline (ears, jaw angle, cheekbone width, hairline, temples), where
#: MediaPipe's mesh is least accurate: 0.17-0.35 iod mean error on the shipped humans against
#: 0.03-0.04 for the rest (docs/landmarking/README.md). Their confidence is scaled by
#: OUTLINE_FACTOR so a reviewer looks at them first (when they are not derived, see below).
OUTLINE_CODES = frozenset(OUTLINE)
OUTLINE_FACTOR = 0.4
#: Codes that ``detect(derive=True)`` places from the other detected landmarks (a proposal from
#: them as picks, with the geometric rules of app.model.landmark_rules) instead of MediaPipe's: the
#: outline, and nasion and glabella, which MediaPipe puts low on a textureless render. Codes
#: MediaPipe's rays miss (through an opened eye) are derived too.
DERIVED_CODES = OUTLINE_CODES | {"n", "g"}
#: The landmarks the outline is derived from (see :func:`_derive`): well spread, and where
#: MediaPipe is surest. The scan: 0.064 from all detected landmarks (0.057 with the eye
#: corners its rays miss placed first), 0.052 from these; with ``sn`` and ``sto`` 0.060.
CORE_CODES = ("ex_r", "ex_l", "en_r", "en_l", "prn", "ch_r", "ch_l", "gn")

_AXES = [(0, 0, 1), (0, 0, -1), (0, 1, 0), (0, -1, 0), (1, 0, 0), (-1, 0, 0)]
_DIAGONALS = [(sx, sy, sz) for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)]


@dataclass
class Detection:
    """What :func:`detect` found.

    Attributes
    ----------
    detected : bool
        False when no candidate passed the gates: then ``points`` is empty.
    message : str
        One line for the user: what was detected, or why not.
    points : dict of code -> SurfacePoint
    confidence : dict of code -> float in [0, 1]
    scores : dict
        Gate values: ``median`` (shape misfit, iod), ``inliers``, ``stability`` (iod),
        ``candidates`` (views tried), ``faces_seen`` (raw MediaPipe detections).
    seconds : float
    camera : Camera or None
        The refined frontal view.
    derived : tuple of str
        The codes placed from the other detected landmarks rather than by MediaPipe
        (:data:`DERIVED_CODES` and those MediaPipe missed), and the detected eye corners the
        opening rule moved onto the mesh's eye openings.
    """

    detected: bool
    message: str
    points: dict[str, SurfacePoint] = field(default_factory=dict)
    confidence: dict[str, float] = field(default_factory=dict)
    scores: dict = field(default_factory=dict)
    seconds: float = 0.0
    camera: Camera | None = None
    derived: tuple[str, ...] = ()


@dataclass
class _Candidate:
    camera: Camera
    pixels: np.ndarray  # (478, 2) in the camera's image
    points: np.ndarray  # (468, 3) cast onto the mesh, NaN off it
    gate: GateResult


def _up_for(direction: np.ndarray) -> np.ndarray:
    helper = np.array([0.0, 1.0, 0.0]) if abs(direction[1]) < 0.9 else np.array([0.0, 0, 1])
    return helper - (helper @ direction) * direction


def _gate(points: np.ndarray, table: MediaPipeTable) -> GateResult | None:
    ok = np.isfinite(points).all(axis=1)
    if ok.sum() < 0.5 * N_MESH_POINTS:
        return None
    return shape_gate(points, table.canonical, ok, unit_pair=(EX_R, EX_L))


def _candidate(mesh, camera, rgb, landmarker, table, quarter_turns=(0, 1, 2, 3)):
    """Detect in ``rgb`` (turned by each of ``quarter_turns``); the best gated candidate."""
    best, seen = None, 0
    for k in quarter_turns:
        found = landmarker.detect(rotate_image(rgb, k))
        if found is None:
            continue
        seen += 1
        h, w = rgb.shape[:2]
        rw, rh = (w, h) if k % 2 == 0 else (h, w)
        pix = unrotate_pixels(found[:, :2] * np.array([rw, rh]), k, w, h)
        pts, _, _ = backproject(camera, pix[:N_MESH_POINTS], mesh.vertices, mesh.faces)
        gate = _gate(pts, table)
        if gate is not None and (best is None or gate.median < best.gate.median):
            best = _Candidate(camera, pix, pts, gate)
    return best, seen


def _frontal_camera(
    gate: GateResult, table: MediaPipeTable, size: int, roll: float = 0.0
) -> Camera:
    sim = gate.similarity
    canon = table.canonical
    centre = sim.apply(canon.mean(axis=0))
    front = sim.rotation @ np.array([0.0, 0.0, 1.0])
    up = sim.rotation @ np.array([0.0, 1.0, 0.0])
    radius = sim.scale * float(np.max(np.linalg.norm(canon - canon.mean(axis=0), axis=1)))
    distance = radius / np.sin(np.radians(VIEW_ANGLE) / 2.0) / 0.95
    cam = Camera.look_at(centre, front, up, distance, VIEW_ANGLE, size)
    return cam.rolled(roll) if roll else cam


def detect(
    mesh: TriMesh,
    renderer,
    landmarker=None,
    progress: Progress | None = None,
    table: MediaPipeTable | None = None,
    diagonals: bool = True,
    search_size: int = 320,
    refine_size: int = 512,
    derive: bool = True,
) -> Detection:
    """Detect landmarks on a human-like face.

    Parameters
    ----------
    mesh : TriMesh
    renderer : object
        ``renderer.render(camera) -> (h, w, 3) uint8`` at the camera's image size, e.g.
        :class:`app.render.detection.DetectionRenderer`.
    landmarker : FaceLandmarker, optional
        Default: one is created with the bundled model (and closed again).
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`Cancelled`).
    table : MediaPipeTable, optional
        Default: :func:`app.detect.mapping.default_table`.
    diagonals : bool
        Also search the eight diagonal directions when no axis view passes.
    search_size, refine_size : int
        Image sizes (pixels) of the view search and of the refined frontal views.
    derive : bool
        Place :data:`DERIVED_CODES` (and codes MediaPipe missed) from the other detected
        landmarks, as :func:`app.model.proposals.propose_from_picks` does from picks, with the
        bundled base face as the template (default). ``False`` keeps MediaPipe's.

    Returns
    -------
    Detection
        ``detected`` False, with the reason in ``message``, when the gates fail.

    Raises
    ------
    DetectorUnavailable
        MediaPipe or its model cannot be loaded.
    Cancelled
    """
    t0 = time.perf_counter()
    table = default_table() if table is None else table
    own = landmarker is None
    if own:
        from app.detect.landmarker import FaceLandmarker

        landmarker = FaceLandmarker()
    try:
        return _detect(
            mesh,
            renderer,
            landmarker,
            progress,
            table,
            diagonals,
            t0,
            search_size,
            refine_size,
            derive,
        )
    finally:
        if own:
            landmarker.close()


def _detect(
    mesh,
    renderer,
    landmarker,
    progress,
    table,
    diagonals,
    t0,
    search_size,
    refine_size,
    derive=True,
) -> Detection:
    v = mesh.vertices
    centre = (v.max(axis=0) + v.min(axis=0)) / 2.0
    radius = float(np.max(np.linalg.norm(v - centre, axis=1)))
    if radius <= 0:
        raise InputError(f"{mesh.name}: the mesh has no extent")
    distance = radius / np.sin(np.radians(VIEW_ANGLE) / 2.0) * 1.02
    directions = list(_AXES) + (list(_DIAGONALS) if diagonals else [])
    total = len(directions) + 3
    best, seen, tried = None, 0, 0
    for i, d in enumerate(directions):
        if i == len(_AXES) and best is not None and best.gate.median <= COARSE_MEDIAN:
            break  # an axis view passed: no need for the diagonals
        report(progress, i, total, f"searching views ({i + 1}/{len(directions)})")
        d = np.asarray(d, dtype=np.float64)
        d /= np.linalg.norm(d)
        cam = Camera.look_at(centre, d, _up_for(d), distance, VIEW_ANGLE, search_size)
        rgb = renderer.render(cam)
        cand, n = _candidate(mesh, cam, rgb, landmarker, table)
        tried += 1
        seen += n
        if cand is not None and (best is None or cand.gate.median < best.gate.median):
            best = cand
        if best is not None and best.gate.median <= GOOD_ENOUGH:
            break
    scores = {"candidates": tried, "faces_seen": seen}
    elapsed = time.perf_counter() - t0
    if best is None:
        why = (
            "no face found in any view"
            if seen == 0
            else f"{seen} face-like image(s), none lands on a face-shaped surface"
        )
        return Detection(False, f"not detected: {why}", scores=scores, seconds=elapsed)
    scores["coarse_median"] = best.gate.median
    if best.gate.median > COARSE_MEDIAN:
        return Detection(
            False,
            f"not detected: the best face found does not have a face's "
            f"shape on the mesh (misfit {best.gate.median:.2f} iod > "
            f"{COARSE_MEDIAN})",
            scores=scores,
            seconds=elapsed,
        )

    # Refined frontal view and the two rolled ones.
    views = []
    gate = best.gate
    for j, roll in enumerate((0.0, ROLL_DEGREES, -ROLL_DEGREES)):
        report(progress, len(directions) + j, total, "refining the view")
        cam = _frontal_camera(gate, table, refine_size, roll)
        rgb = renderer.render(cam)
        cand, _ = _candidate(mesh, cam, rgb, landmarker, table, (0,))
        if cand is None:
            return Detection(
                False,
                "not detected: the face is lost when seen from the front"
                + (" with a rolled camera" if roll else ""),
                scores=scores,
                seconds=time.perf_counter() - t0,
            )
        views.append(cand)
        if j == 0:
            gate = cand.gate
    main = views[0]
    scores.update(median=main.gate.median, inliers=main.gate.inlier_fraction)
    worst = max(c.gate.median for c in views)
    if worst > FINAL_MEDIAN or main.gate.inlier_fraction < FINAL_INLIERS:
        return Detection(
            False,
            f"not detected: the face's shape on the mesh is off "
            f"(misfit {worst:.2f} iod, {100 * main.gate.inlier_fraction:.0f}% "
            f"inliers)",
            scores=scores,
            seconds=time.perf_counter() - t0,
        )
    iod = main.gate.similarity.scale * float(
        np.linalg.norm(table.canonical[EX_R] - table.canonical[EX_L])
    )
    stack = np.stack([c.points for c in views])  # (3, 468, 3)
    seen_all = np.isfinite(stack).all(axis=(0, 2))
    if seen_all.sum() < 0.5 * N_MESH_POINTS:
        return Detection(
            False,
            "not detected: the face is only partly on the mesh",
            scores=scores,
            seconds=time.perf_counter() - t0,
        )
    s = stack[:, seen_all]
    spread = np.linalg.norm(s - s.mean(axis=0), axis=2).max(axis=0) / iod
    stability = float(np.median(spread))
    scores["stability"] = stability
    if not stability <= STABILITY_MEDIAN:
        return Detection(
            False,
            f"not detected: unstable under a small camera roll (points move {stability:.3f} iod)",
            scores=scores,
            seconds=time.perf_counter() - t0,
        )

    # The codes: exact hits in each view, averaged, projected onto the surface.
    codes = table.codes
    hits = []
    for cand in views:
        px = table.combine(cand.pixels[:N_MESH_POINTS], codes)
        hits.append(backproject(cand.camera, px, mesh.vertices, mesh.faces)[0])
    hits = np.stack(hits)  # (3, k, 3)
    # A code must be hit in the frontal view; the rolled views refine and check it.
    found = np.isfinite(hits[0]).all(axis=1)
    valid = np.isfinite(hits).all(axis=2)  # (3, k)
    count = valid.sum(axis=0)
    mean = np.where(valid[..., None], hits, 0.0).sum(axis=0) / np.maximum(count, 1)[:, None]
    dev = np.where(valid, np.linalg.norm(np.where(valid[..., None], hits, 0.0) - mean, axis=2), 0.0)
    # A code lost in a rolled view (it sits on a silhouette) counts as fully unstable.
    code_spread = np.where(count == len(views), dev.max(axis=0) / iod, np.inf)
    keep = [i for i in range(len(codes)) if found[i]]
    sps = project_to_surface(mesh, mean[keep]) if keep else []
    front = -views[0].camera.forward
    normals = mesh.face_normals
    points, confidence = {}, {}
    for i, sp in zip(keep, sps, strict=True):
        facing = abs(float(normals[sp.triangle] @ front))
        conf = np.clip(1.0 - code_spread[i] / 0.1, 0.0, 1.0) * np.clip(facing / 0.5, 0.0, 1.0)
        conf *= np.clip((FINAL_MEDIAN - worst) / (FINAL_MEDIAN - 0.03), 0.2, 1.0)
        if codes[i] in OUTLINE_CODES:
            conf *= OUTLINE_FACTOR
        points[codes[i]] = sp
        confidence[codes[i]] = round(float(conf), 3)
    margin = float(np.clip((FINAL_MEDIAN - worst) / (FINAL_MEDIAN - 0.03), 0.2, 1.0))
    derived, moved = _derive(mesh, points, confidence, margin) if derive else ((), ())
    report(progress, total, total, "done")
    msg = (
        f"detected {len(points)} landmarks (shape misfit {main.gate.median:.3f} iod, "
        f"stability {stability:.3f} iod, mean confidence "
        f"{np.mean(list(confidence.values())):.2f})"
    )
    if derived:
        msg = msg[:-1] + f"; {len(derived)} derived from the others"
        msg += f", {len(moved)} moved onto the eye openings)" if moved else ")"
    return Detection(
        True,
        msg,
        points,
        confidence,
        scores,
        time.perf_counter() - t0,
        views[0].camera,
        derived + moved,
    )


def _derive(
    mesh: TriMesh, points: dict, confidence: dict, margin: float
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Replace, in place, :data:`DERIVED_CODES` (and add codes MediaPipe missed) by a proposal
    from the other detected landmarks, and move the detected eye corners onto the mesh's eye
    openings; returns the codes derived and the detected codes moved."""
    from app.model.proposals import bundled_template, propose_from_picks

    template = bundled_template()
    if template is None:
        return (), ()
    picks = {c: sp for c, sp in points.items() if c not in DERIVED_CODES}
    wanted = [c for c in template if c in DERIVED_CODES or c not in points]
    try:
        proposals = propose_from_picks(mesh, picks, template, codes=wanted)
        # The outline is far from the picks: a spline through forty noisy detected points bends
        # there, and its rules build on the face frame of the outer eye corners, which the rays
        # miss through an opened eye. It is derived again from the core landmarks (those
        # placed in the first pass included), as a proposal from a few picks would.
        core = {
            c: picks[c] if c in picks else proposals[c].point
            for c in CORE_CODES
            if c in picks or c in proposals
        }
        outline = [c for c in wanted if c in OUTLINE_CODES]
        if outline and len(core) == len(CORE_CODES):
            proposals |= propose_from_picks(mesh, core, template, codes=outline)
    except InputError:
        return (), ()
    for c, p in proposals.items():
        points[c] = p.point
        confidence[c] = round(float(p.confidence * margin), 3)
    snapped = _onto_openings(mesh, points, template, [c for c in points if c not in proposals])
    if "tr" in proposals:
        _trichion(mesh, points)
    order = [c for c in template if c in points] + [c for c in points if c not in template]
    for d in (points, confidence):  # catalog order, as detected codes come
        items = {c: d[c] for c in order}
        d.clear()
        d.update(items)
    return tuple(proposals), snapped


def _trichion(mesh: TriMesh, points: dict) -> None:
    """Move a derived ``tr`` to the forehead-height norm above the nasion, a human's
    (:func:`app.model.landmark_rules.trichion_by_norm`): the template's is on its mask's top
    border."""
    from app.model.landmark_rules import frame_of, trichion_by_norm

    frame = frame_of({c: np.asarray(sp.point, dtype=np.float64) for c, sp in points.items()})
    if frame is None or "n" not in points:
        return
    p = trichion_by_norm(mesh, frame, points["n"].point)
    if p is not None:
        points["tr"] = snap_to_surface(mesh, p[None])[0]


def _onto_openings(mesh: TriMesh, points: dict, template, detected) -> tuple[str, ...]:
    """Move the ``detected`` eye corners and lid margins onto the mesh's eye openings, where
    it has them (the opening rule of :mod:`app.model.landmark_rules`, in the landmarks' own
    face frame); returns the codes moved."""
    from app.model.landmark_rules import RULES, frame_of, refine_landmarks, template_offsets
    from app.model.proposals import bundled_template_mesh

    pos = {c: np.asarray(sp.point, dtype=np.float64) for c, sp in points.items()}
    frame = frame_of(pos)
    template_mesh = bundled_template_mesh(template)
    if frame is None or template_mesh is None:
        return ()
    tpoints = {c: np.asarray(template[c].point, dtype=np.float64) for c in template}
    codes = [c for c in RULES["opening"] if c in detected]
    moved = refine_landmarks(
        mesh,
        frame,
        {c: pos[c] for c in codes},
        {c: p for c, p in pos.items() if c not in codes},
        {},
        template_offsets(template_mesh, tpoints),
    )
    moved = {c: r for c, r in moved.items() if r.rule == "opening"}
    for c, sp in zip(
        moved,
        snap_to_surface(mesh, np.array([r.point for r in moved.values()])) if moved else [],
        strict=True,
    ):
        points[c] = sp
    return tuple(c for c in moved)
