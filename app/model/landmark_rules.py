"""Geometric refinement of proposed landmarks: the rules that place a landmark by its definition.

A landmark carried from a template by a smooth map (:func:`app.deform.landmark_fit.transfer_points`)
lands where the template's shape says; on another species the definition of many landmarks
is geometric, and the target's own surface says better. After the transfer,
:func:`refine_landmarks` applies these rules, each in a neighbourhood of the carried estimate:

``outline`` (``t``, ``go``, ``tr``, ``ft``)
    Far from the picks the map's depth comes from the picks' depth (the nose), which is a poor
    guide to the depth of a head: a cartoon with a flat face had its tragion carried to the
    cheek. The point is rebuilt in the target's face frame with the template's lateral and
    depth coordinates (in inter-ocular distances, the head's width scaling with the eyes'), the
    carried height kept, and moved onto the surface along the ray from the head's vertical axis
    (:data:`HEAD_AXIS_DEPTH` behind the eyes) through it (the hit nearest the rebuilt point;
    the closest surface point when the ray misses).
``lateral`` (``zy``)
    Zygion is the most lateral point of the cheekbone arch: the vertex farthest from the
    midline within :data:`LATERAL_RADIUS` of the estimate, at the same height, off the ear and
    at least :data:`LATERAL_AHEAD` in front of the tragion (the arch runs forward from there).
``ear`` (``t``)
    Tragion is where the ear leaves the head. When the neighbourhood holds a thin plate (an
    ear: both sides within :data:`EAR_THICKNESS`), the point moves to the nearest vertex of the
    plate's root (a head vertex next to an ear vertex).
``opening`` (``ps``, ``pi``, ``en``, ``ex``)
    When an eye is modelled open (a boundary loop of eye size next to the estimate), the
    eyelid margins are on it: ``en`` its medial and ``ex`` its lateral end, ``ps`` and ``pi``
    the highest and lowest points of the middle third of the upper and lower lid's margins
    (Farkas' "middle portion": on a slanted eye, a cat's, the highest point overall is the
    lateral corner).
``profile`` (``g``, ``n``)
    On the midline profile (the surface cut by the face frame's mirror plane): glabella is the
    most forward point between nasion and trichion, nasion the deepest point between glabella
    and pronasale; only an extremum strictly inside the stretch counts.

Each rule returns nothing when its feature is not there (no ear, no opening, a monotonic
profile), and the estimate stands. The rules run in the order above (the ear rule starts from
the outline rule's tragion, zygion is placed in front of the tragion found).

Every rule is also applied on the template, to its own landmarks (:func:`template_offsets`):
the template's offset from the rule's answer is carried over to the target, so the template
onto itself (or a rotated, scaled copy of it) is reproduced exactly and a target receives the
template's way of placing the landmark relative to the feature; a rule whose answer on the
template is farther than :data:`OFFSET_LIMIT` from the template's landmark does not describe
it and is not used for that code.

The constants are in inter-ocular distances (iod); they were set on the shipped models
(docs/landmarking/README.md gives the figures with and without the rules).

:mod:`app.model.proposals` builds on these rules; they import nothing from it (closest points
come from :mod:`app.deform.geometry`).
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from app.core.mesh import TriMesh
from app.deform.features import line_hits, plane_section_points, thin_vertices
from app.deform.frame import FaceFrame, face_frame
from app.deform.geometry import snap_points
from app.deform.landmark_fit import Similarity

#: The landmarks on the outline of the face (ears, jaw angle, cheekbone width, hairline,
#: temples), where neither a template's shape nor MediaPipe's face mesh is reliable.
OUTLINE_CODES = ("t_r", "t_l", "zy_r", "zy_l", "go_r", "go_l", "tr", "ft_r", "ft_l")
#: Depth of the head's vertical axis behind the eyes, in inter-ocular distances (iod).
HEAD_AXIS_DEPTH = 0.6
#: Search radius (iod) and height band of the lateral rule.
LATERAL_RADIUS = 0.2
LATERAL_BAND = 0.08
#: Zygion is at least this far (iod) in front of the tragion.
LATERAL_AHEAD = 0.15
#: The ear rule: neighbourhood (iod), thickness of a plate (iod), vertices that make an ear.
EAR_RADIUS = 0.5
EAR_THICKNESS = 0.15
EAR_MIN_VERTICES = 30
#: The opening rule: a loop at most this wide (iod) passing within this distance (iod).
OPENING_MAX_EXTENT = 0.8
OPENING_NEAR = 0.15
#: The opening rule: ``ps`` / ``pi`` are searched on this middle share of the eye's width.
LID_MIDDLE = 1.0 / 3.0
#: The profile rule: the extremum must be this far (share of the stretch) from its ends.
PROFILE_MARGIN = 0.1
#: Frontal projection (:func:`from_the_front`): a carried landmark farther than this (iod) from
#: the surface is projected along the face's depth axis, if the surface is met within
#: :data:`FRONTAL_REACH` of it and at most :data:`FRONTAL_RATIO` times as far as the closest
#: surface point; nearer ones keep the closest point. Set on the shipped models: 6 picks within
#: 0.10 iod on all three for a gap of 0.03-0.05, a reach of 0.15-0.25 and a ratio of 2-3.
FRONTAL_GAP = 0.04
FRONTAL_REACH = 0.2
FRONTAL_RATIO = 2.0
#: Forehead height, trichion to nasion, in inter-ocular distances (ex-ex): a population norm
#: (72.2 / 98.2 mm in men, 67.5 / 94.4 mm in women: "forehead height II (tr-n)" and "biocular
#: width (ex-ex)" of a published table of facial measurements, Maxillofacial Plastic and
#: Reconstructive Surgery 2019, doi:10.1186/s40902-019-0191-7, table 9; the mean of the two
#: ratios). Used by :func:`trichion_by_norm` on faces detected as human.
FOREHEAD_HEIGHT = 0.725
#: With the template's mesh, a rule is not used for a code whose template landmark is farther
#: than this (iod) from the rule's answer on the template: the rule does not describe how the
#: template places it (the base face's zygion, a mask's rim next to it being wider).
OFFSET_LIMIT = 0.1

RULES = {
    "outline": ("t_r", "t_l", "go_r", "go_l", "tr", "ft_r", "ft_l"),
    "ear": ("t_r", "t_l"),
    "lateral": ("zy_r", "zy_l"),
    "opening": ("ps_r", "ps_l", "pi_r", "pi_l", "en_r", "en_l", "ex_r", "ex_l"),
    "profile": ("g", "n"),
}
#: Confidence factor of a landmark a rule placed: how well its feature pins it down.
RULE_CONFIDENCE = {"outline": 0.5, "lateral": 0.8, "ear": 0.7, "opening": 1.0, "profile": 0.8}
#: Per opening code: frame axis and sign of the extreme (``en`` medial, ``ex`` lateral).
_OPENING_EXTREME = {"ps": (1, 1.0), "pi": (1, -1.0), "en": (0, -1.0), "ex": (0, 1.0)}
#: Profile codes: the landmarks bounding the stretch, and which extreme of depth.
_PROFILE = {"g": ("n", "tr", 1.0), "n": ("g", "prn", -1.0)}


@dataclass(frozen=True)
class Refined:
    """A landmark moved by a rule: where to, by which rule, and the rule's confidence factor."""

    point: np.ndarray
    rule: str
    confidence: float


def frame_of(points: Mapping[str, np.ndarray]) -> FaceFrame | None:
    """The face frame of a landmarked model (``ex_r``, ``ex_l``, ``sn`` or ``gn``, ``n``)."""
    lower = "sn" if "sn" in points else "gn"
    if not all(c in points for c in ("ex_r", "ex_l", lower, "n")):
        return None
    try:
        return face_frame(points["ex_r"], points["ex_l"], points[lower], points["n"])
    except ValueError:
        return None


def carried_frame(
    template: FaceFrame, sim: Similarity, picks: Mapping[str, np.ndarray]
) -> FaceFrame:
    """The target's face frame: the template's carried by ``sim``, its ``x`` axis, origin and
    scale taken from the picked outer eye corners when both are picked."""
    x = sim.rotation @ template.axes[0]
    y = sim.rotation @ template.axes[1]
    origin = sim.apply(template.origin)
    scale = sim.scale * template.scale
    if "ex_r" in picks and "ex_l" in picks:
        d = np.asarray(picks["ex_l"], float) - np.asarray(picks["ex_r"], float)
        if np.linalg.norm(d) > 0:
            scale = float(np.linalg.norm(d))
            x = d / scale
            origin = (np.asarray(picks["ex_l"], float) + np.asarray(picks["ex_r"], float)) / 2
    y = y - (y @ x) * x
    y /= np.linalg.norm(y)
    return FaceFrame(origin, np.stack([x, y, np.cross(x, y)]), scale)


#: Per mesh, per thickness (to 1 %): which vertices are known, and whether each is thin.
_THIN: weakref.WeakKeyDictionary[TriMesh, dict] = weakref.WeakKeyDictionary()
#: Per template mesh, per landmark set: :func:`template_offsets`.
_OFFSETS: weakref.WeakKeyDictionary[TriMesh, dict] = weakref.WeakKeyDictionary()


class _Surface:
    """A mesh with the derived data the rules need (the mesh-only parts cached on the mesh)."""

    def __init__(self, mesh: TriMesh):
        self.mesh = mesh
        self.normals = mesh.vertex_normals
        self.edges = mesh.edges

    @property
    def triangle_edges(self):
        return self.mesh.triangle_edges

    @property
    def loops(self) -> list[np.ndarray]:
        return self.mesh.boundary_loops

    def thin(self, idx: np.ndarray, thickness: float) -> np.ndarray:
        """:func:`thin_vertices` of ``idx``, cached per mesh for the thickness (to 1 %)."""
        key = round(float(np.log(thickness)) / np.log(1.01))
        cache = _THIN.setdefault(self.mesh, {})
        if key not in cache:
            cache[key] = (
                np.zeros(self.mesh.n_vertices, dtype=bool),
                np.zeros(self.mesh.n_vertices, dtype=bool),
            )
        known, value = cache[key]
        if not known[idx].all():
            value[idx] = thin_vertices(self.mesh.vertices, self.normals, idx, thickness)
            known[idx] = True
        return value[idx]

    def profile(self, frame: FaceFrame) -> np.ndarray:
        """The section of the mesh by the face's mid-sagittal plane (the profile), ``(k, 3)``
        points in the face frame, in inter-ocular distances."""
        mesh = self.mesh
        cut = plane_section_points(
            mesh.vertices,
            mesh.faces,
            frame.axes[0],
            float(frame.axes[0] @ frame.origin),
            edge_list=self.edges,
        )
        return frame.point_to_frame(cut) / frame.scale

    def near(self, point, radius) -> np.ndarray:
        return np.asarray(self.mesh.kdtree.query_ball_point(point, radius), dtype=np.int64)

    def nearest_on_surface(self, point) -> np.ndarray:
        mesh = self.mesh
        return snap_points(
            mesh.vertices, mesh.faces, np.asarray(point, float)[None], mesh.surface_index
        )[0][0]


# --- the rules --------------------------------------------------------------------------------
# Each takes the surface, the frame, the code, the current positions (code -> point, the
# estimate of ``code`` among them) and the template's frame coordinates of ``code``, and returns
# a surface point or None.


def _outline(surf: _Surface, frame: FaceFrame, code, pos, local):
    if local is None:
        return None
    est = frame.point_to_frame(pos[code]) / frame.scale
    target = np.array([local[0], est[1], local[2]])
    axis = np.array([0.0, target[1], -HEAD_AXIS_DEPTH])
    direction = frame.to_model(target - axis) * frame.scale
    if np.linalg.norm(direction) < 1e-9:
        return None
    start = frame.point_to_model(axis * frame.scale)
    rebuilt = start + direction
    closest = surf.nearest_on_surface(rebuilt)
    s, _ = line_hits(surf.mesh.vertices, surf.mesh.faces, start, direction, surf.triangle_edges)
    s = s[s > 0]
    if len(s) == 0:  # the ray misses (e.g. under a cartoon's cranium): the nearest surface
        return closest
    hit = start + s[np.argmin(np.abs(s - 1.0))] * direction  # the hit nearest the rebuilt point
    gap = float(np.linalg.norm(closest - rebuilt))
    if np.linalg.norm(hit - rebuilt) > 2.0 * gap + 0.05 * frame.scale:
        return closest  # the ray grazes past the surface to another part of it
    return hit


def _lateral(surf: _Surface, frame: FaceFrame, code, pos, local):
    est = frame.point_to_frame(pos[code]) / frame.scale
    idx = surf.near(pos[code], LATERAL_RADIUS * frame.scale)
    if len(idx) < 3:
        return None
    lp = frame.point_to_frame(surf.mesh.vertices[idx]) / frame.scale
    ok = np.abs(lp[:, 1] - est[1]) < LATERAL_BAND
    tragion = "t" + code[2:]
    if tragion in pos:  # the zygomatic arch runs forward from in front of the ear
        ok &= lp[:, 2] >= (frame.point_to_frame(pos[tragion]) / frame.scale)[2] + LATERAL_AHEAD
    ok &= ~surf.thin(idx, EAR_THICKNESS * frame.scale)
    if ok.sum() < 3:
        return None
    side = np.sign(est[0]) if est[0] != 0 else (-1.0 if code.endswith("_r") else 1.0)
    j = np.flatnonzero(ok)[np.argmax(side * lp[ok, 0])]
    return surf.mesh.vertices[idx[j]].copy()


def _ear(surf: _Surface, frame: FaceFrame, code, pos, local):
    idx = surf.near(pos[code], EAR_RADIUS * frame.scale)
    if len(idx) < EAR_MIN_VERTICES:
        return None
    thin = surf.thin(idx, EAR_THICKNESS * frame.scale)
    if thin.sum() < EAR_MIN_VERTICES:
        return None
    is_thin = np.zeros(surf.mesh.n_vertices, dtype=bool)
    is_thin[idx[thin]] = True
    region = np.zeros(surf.mesh.n_vertices, dtype=bool)
    region[idx] = True
    a, b = surf.edges[:, 0], surf.edges[:, 1]
    root = np.zeros(surf.mesh.n_vertices, dtype=bool)
    m = is_thin[a] & ~is_thin[b] & region[b]
    root[b[m]] = True
    m = is_thin[b] & ~is_thin[a] & region[a]
    root[a[m]] = True
    cand = np.flatnonzero(root)
    if len(cand) == 0:
        return None
    d = np.linalg.norm(surf.mesh.vertices[cand] - pos[code], axis=1)
    return surf.mesh.vertices[cand[np.argmin(d)]].copy()


def _opening(surf: _Surface, frame: FaceFrame, code, pos, local):
    best = None
    for loop in surf.loops:
        lp = frame.point_to_frame(surf.mesh.vertices[loop]) / frame.scale
        if np.ptp(lp, axis=0).max() > OPENING_MAX_EXTENT:
            continue
        d = float(np.min(np.linalg.norm(surf.mesh.vertices[loop] - pos[code], axis=1)))
        if d < OPENING_NEAR * frame.scale and (best is None or d < best[0]):
            best = (d, loop, lp)
    if best is None:
        return None
    _, loop, lp = best
    axis, sign = _OPENING_EXTREME[code.split("_")[0]]
    side = -1.0 if code.endswith("_r") else 1.0
    if axis == 0:  # medial / lateral: relative to the midline, on the code's side
        return surf.mesh.vertices[loop[np.argmax(sign * side * lp[:, 0])]].copy()
    # the lid margins (Farkas): the highest / lowest point of the middle portion of the lid's
    # margin, the middle third of the chord between the opening's medial and lateral ends (a
    # slanted eye's highest point overall is its lateral corner)
    medial = lp[np.argmin(side * lp[:, 0]), :2]
    lateral = lp[np.argmax(side * lp[:, 0]), :2]
    chord = lateral - medial
    length = float(np.linalg.norm(chord))
    if length < 1e-12:
        return None
    normal = np.array([-chord[1], chord[0]]) / length
    if normal[1] < 0:
        normal = -normal
    rel = lp[:, :2] - medial
    along = rel @ chord / length**2
    lid = (np.abs(along - 0.5) <= LID_MIDDLE / 2) & (sign * (rel @ normal) > 0)
    if not lid.any():
        return None
    j = np.flatnonzero(lid)[np.argmax(sign * lp[lid, 1])]
    return surf.mesh.vertices[loop[j]].copy()


def _profile(surf: _Surface, frame: FaceFrame, code, pos, local, section=None):
    lo, hi, sign = _PROFILE[code]
    if lo not in pos or hi not in pos or section is None or len(section) == 0:
        return None
    a = frame.point_to_frame(pos[lo]) / frame.scale
    b = frame.point_to_frame(pos[hi]) / frame.scale
    y0, y1 = sorted((a[1], b[1]))
    span = y1 - y0
    if span <= 0:
        return None
    floor = min(a[2], b[2], (frame.point_to_frame(pos[code]) / frame.scale)[2]) - 0.3
    sel = section[(section[:, 1] > y0) & (section[:, 1] < y1) & (section[:, 2] > floor)]
    if len(sel) < 3:
        return None
    j = int(np.argmax(sign * sel[:, 2]))
    if min(sel[j, 1] - y0, y1 - sel[j, 1]) < PROFILE_MARGIN * span:
        return None  # no extremum inside the stretch: the profile is monotonic there
    return frame.point_to_model(sel[j] * frame.scale)


_RULE_FUNCTIONS = {
    "outline": _outline,
    "lateral": _lateral,
    "opening": _opening,
    "ear": _ear,
    "profile": _profile,
}


def _apply_rules(
    mesh: TriMesh,
    frame: FaceFrame,
    positions: dict[str, np.ndarray],
    movable,
    local: Mapping[str, np.ndarray],
):
    """Run the rules in order over the ``movable`` codes; returns code -> (point, rule)."""
    surf = _Surface(mesh)
    pos = {c: np.asarray(p, dtype=np.float64) for c, p in positions.items()}
    found: dict[str, tuple[np.ndarray, str]] = {}
    section = None
    for rule, codes in RULES.items():
        fn = _RULE_FUNCTIONS[rule]
        for code in codes:
            if code not in movable or code not in pos:
                continue
            if rule == "profile":
                if section is None:
                    section = surf.profile(frame)
                p = fn(surf, frame, code, pos, local.get(code), section=section)
            else:
                p = fn(surf, frame, code, pos, local.get(code))
            if p is None:
                continue
            pos[code] = np.asarray(p, dtype=np.float64)
            found[code] = (pos[code], rule)
    return found


def from_the_front(mesh: TriMesh, frame: FaceFrame, carried, closest) -> np.ndarray:
    """Put carried landmarks that are off the surface where a viewer facing the face sees them.

    A landmark carried from a template lands off the target's surface wherever the two shapes
    differ. Its closest surface point slides along the surface to wherever it is nearest: on a
    head whose side curves back steeply (a cat's), a brow end carried beside the eye went to the
    front of the brow, 0.4 inter-ocular distances (iod) from where it belongs. Landmarks are
    defined on a face seen from the front, so a point farther than :data:`FRONTAL_GAP` from the
    surface is moved along the face frame's depth axis (either way) to the nearest crossing,
    when that is within :data:`FRONTAL_REACH` and at most :data:`FRONTAL_RATIO` times as far as
    the closest point (a ray past the edge of a cartoon's nose meets the muzzle behind it);
    otherwise, and for nearer points, the closest point stands.

    Parameters
    ----------
    carried, closest : (k, 3) float
        The carried points and their closest surface points.

    Returns
    -------
    (k, 3) float
        The surface points chosen.
    """
    carried = np.asarray(carried, dtype=np.float64).reshape(-1, 3)
    out = np.array(closest, dtype=np.float64).reshape(-1, 3)
    far = np.linalg.norm(out - carried, axis=1) >= FRONTAL_GAP * frame.scale
    if not far.any():
        return out
    depth = frame.axes[2] * frame.scale
    reach = FRONTAL_REACH * frame.scale + mesh.longest_edge
    for i in np.flatnonzero(far):
        q = carried[i]
        # only the triangles the segment q -/+ FRONTAL_REACH * depth can cross: those with a
        # corner within the reach plus the longest edge (some listed twice: harmless here)
        near = mesh.faces_around(mesh.kdtree.query_ball_point(q, reach))
        if len(near) == 0:
            continue
        s, _ = line_hits(mesh.vertices, mesh.faces[near], q, depth)
        if len(s) and np.min(np.abs(s)) <= FRONTAL_REACH:
            hit = q + s[np.argmin(np.abs(s))] * depth
            if np.linalg.norm(hit - q) <= FRONTAL_RATIO * np.linalg.norm(out[i] - q):
                out[i] = hit
    return out


def trichion_by_norm(mesh: TriMesh, frame: FaceFrame, nasion) -> np.ndarray | None:
    """The hairline's midpoint on a human face: the point of the midline profile above the
    nasion at :data:`FOREHEAD_HEIGHT` from it, on the forehead (the front of the profile), or
    the top of the profile when the head (a mask) ends nearer; ``None`` without a profile
    above the nasion.

    A template cannot say where a bald head's hairline is, nor can a face mask that ends at its
    forehead (the bundled base face: its ``tr`` is on its top border, 0.57 iod from the
    nasion); the norm can, on a face known to be human (detected by MediaPipe).
    """
    local = _Surface(mesh).profile(frame)
    if len(local) == 0:
        return None
    n = frame.point_to_frame(np.asarray(nasion, dtype=np.float64)) / frame.scale
    up = local[(local[:, 1] > n[1]) & (local[:, 2] > -HEAD_AXIS_DEPTH)]
    if len(up) == 0:
        return None
    d = np.linalg.norm(up[:, 1:] - n[1:], axis=1)
    if d.max() < FOREHEAD_HEIGHT:
        best = up[np.argmax(d)]  # the profile ends before: its top
    else:
        near = np.abs(d - FOREHEAD_HEIGHT) <= 0.02
        best = (
            up[near][np.argmax(up[near, 2])]
            if near.any()
            else up[np.argmin(np.abs(d - FOREHEAD_HEIGHT))]
        )
    return frame.point_to_model(best * frame.scale)


def template_offsets(
    template_mesh: TriMesh, template: Mapping[str, np.ndarray]
) -> dict[str, tuple[str, np.ndarray]]:
    """Per code, the rule that places it on the template and the template landmark's offset
    from that rule's answer, in the template's face frame (iod).

    The rules are run on the template with its own landmarks as the estimates; cached on the
    template mesh per landmark set.
    """
    frame = frame_of(template)
    if frame is None:
        return {}
    key = tuple(sorted((c, tuple(np.round(np.asarray(p, float), 12))) for c, p in template.items()))
    cache = _OFFSETS.setdefault(template_mesh, {})
    if key in cache:
        return cache[key]
    local = {c: frame.point_to_frame(p) / frame.scale for c, p in template.items()}
    found = _apply_rules(template_mesh, frame, dict(template), set(template), local)
    out = {
        c: (rule, frame.to_frame(np.asarray(template[c], float) - p) / frame.scale)
        for c, (p, rule) in found.items()
    }
    cache[key] = out
    return out


def refine_landmarks(
    mesh: TriMesh,
    frame: FaceFrame,
    estimates: Mapping[str, np.ndarray],
    fixed: Mapping[str, np.ndarray],
    template_local: Mapping[str, np.ndarray],
    offsets: Mapping[str, tuple[str, np.ndarray]] | None = None,
) -> dict[str, Refined]:
    """Move carried landmarks to where their geometric definition puts them.

    Parameters
    ----------
    mesh : TriMesh
        The target.
    frame : FaceFrame
        The target's face frame (:func:`carried_frame`).
    estimates : mapping of code -> (3,) float
        The carried landmarks, on the surface; only these are moved.
    fixed : mapping of code -> (3,) float
        The picked landmarks (they bound the profile rule, they are never moved).
    template_local : mapping of code -> (3,) float
        The template's landmarks in its own face frame, in iod (the outline rule's lateral and
        depth coordinates).
    offsets : mapping of code -> (rule, (3,) float), optional
        :func:`template_offsets`: added where the same rule placed the code on the template;
        without them the rules' answers are used as they are.

    Returns
    -------
    dict of code -> Refined
        Only the landmarks a rule moved; ``point`` is not yet snapped onto the surface when an
        offset was added.
    """
    positions = {
        **{c: np.asarray(p, float) for c, p in fixed.items()},
        **{c: np.asarray(p, float) for c, p in estimates.items()},
    }
    found = _apply_rules(mesh, frame, positions, set(estimates), template_local)
    out = {}
    for code, (p, rule) in found.items():
        if offsets and code in offsets and offsets[code][0] == rule:
            offset = offsets[code][1]
            if np.linalg.norm(offset) > OFFSET_LIMIT:
                continue
            p = p + frame.to_model(offset) * frame.scale
        out[code] = Refined(p, rule, RULE_CONFIDENCE[rule])
    return out
