"""Give a character with closed grooves for eyes and mouth real openings (a rigging step).

Zones cannot part a surface that is one sheet: on a character whose lids or lips were modelled
closed, the jaw only stretches the chin and a blink folds the groove. This module

1. cuts the surface along each groove (eye: ``en`` -> between ``ps``/``pi`` -> ``ex``; mouth:
   ``ch_r`` -> ``sto`` -> ``ch_l``) with :mod:`app.deform.cut`, keeping the faces' count and
   order so landmarks stay on their triangles, and puts ``ps``/``pi`` on the two lid margins and
   ``sto`` on the upper lip at the cut's middle;
2. or, for a scan whose closed lids (lips) meet at a pocket of skin folded into the head,
   deletes the faces there that are hidden from the front;
3. opens the eyes with the program's own lid zones (an arc of the upper lid about a pivot
   behind the eye, a small one of the lower lid, each restricted to its side), as an artist
   would sculpt the neutral; the mouth stays closed, its lips now two sheets.

``python main.py openings`` runs it; ``tools/open_features.py`` adds a preview picture.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.core.errors import InputError
from app.core.mesh import TriMesh
from app.deform.cut import cut_along, groove_path, smooth_curve
from app.deform.geometry import boundary_edges
from app.model.catalog import default_catalog
from app.model.character import Character
from app.model.cloning import apply_expression
from app.model.landmarks import (
    LandmarkSet,
    SurfacePoint,
    project_to_surface,
    reproject,
)
from app.model.library import library_from_dict
from app.model.opening_defaults import EYE_ANGLE, LOWER_ANGLE

#: The landmarks each opening needs.
NEEDS = {
    "eye": ("en_r", "ex_r", "ps_r", "pi_r", "en_l", "ex_l", "ps_l", "pi_l"),
    "mouth": ("ch_r", "ch_l", "sto"),
}
FRAME = ("ex_r", "ex_l", "n")
#: Fewest vertices along a slit for its lids or lips to bend smoothly; a coarser mesh is
#: Loop-subdivided first (``subdivisions=None``), at most :data:`MAX_AUTO_SUBDIVISIONS` times.
MIN_SLIT_VERTICES = 6
MAX_AUTO_SUBDIVISIONS = 2


def _vertex(mesh: TriMesh, p: np.ndarray) -> int:
    return int(mesh.kdtree.query(p)[1])


def slits(char: Character) -> dict[str, list[np.ndarray]]:
    """Waypoints (3D) of each slit, from the landmarks."""
    p = char.point
    out = {}
    for s in ("r", "l"):
        out[f"eye_{s}"] = [p(f"en_{s}"), 0.5 * (p(f"ps_{s}") + p(f"pi_{s}")), p(f"ex_{s}")]
    out["mouth"] = [p("ch_r"), p("sto"), p("ch_l")]
    return out


def _slit_path(mesh: TriMesh, points, groove_weight: float, guided: bool):
    """``(vertices, path)``: the vertex path a slit is cut along (``guided``: near a smooth
    curve through its landmarks laid on the surface, its vertices snapped onto the curve, in
    the copy of the vertices returned; else along the bottom of the mesh's own groove)."""
    ids = [_vertex(mesh, q) for q in points]
    guide = None
    if guided:
        curve = smooth_curve(points, 48)
        guide = np.array([sp.point for sp in project_to_surface(mesh, curve)])
    vertices = mesh.vertices.copy()
    return vertices, groove_path(vertices, mesh.faces, ids, groove_weight, guide=guide)


def cut_features(
    mesh: TriMesh,
    char: Character,
    which: list[str],
    groove_weight: float,
    follow_groove: tuple[str, ...] = (),
) -> tuple[TriMesh, dict[str, np.ndarray], dict[str, tuple[int, int]]]:
    """Cut the slits named in ``which`` ("eye", "mouth"). A slit follows a smooth curve
    through its landmarks (its vertices snapped onto it), or, for the kinds in
    ``follow_groove``, the bottom of the mesh's own groove (a scan's lip seam).

    Returns the cut mesh, each slit's vertex path, and for each slit the vertex of its
    middle on the upper side and its copy on the lower side (where the lid margins meet)."""
    v, f = mesh.vertices, mesh.faces
    down = -char.frame.axis("y")
    paths = {}
    middles = {}
    for name, points in slits(char).items():
        if name.split("_")[0] not in which:
            continue
        kind = name.split("_")[0]
        guided = kind not in follow_groove
        v, path = _slit_path(TriMesh(v, f, mesh.name), points, groove_weight, guided)
        v, f, copies = cut_along(v, f, path, down)
        paths[name] = path
        inner = path[1:-1]
        k = int(np.argmin(np.linalg.norm(v[inner] - points[1], axis=1)))
        middles[name] = (int(inner[k]), int(copies[k]))
    # the cut keeps the triangles in their order (it renumbers their corners at the slits)
    carried = None if mesh.attributes is None else mesh.attributes.carried(np.arange(len(f)), f)
    return TriMesh(v, f, mesh.name, carried), paths, middles


def _hidden_from_front(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """For points and triangles in a frame whose +z looks at the viewer: is each point
    behind some triangle (a ray towards +z hits it)?"""

    def cross2(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    a, b, c = tri[:, 0][None], tri[:, 1][None], tri[:, 2][None]
    hidden = np.zeros(len(points), dtype=bool)
    for k in range(0, len(points), 256):
        o = points[k : k + 256][:, None, :]
        d = cross2(a, b, c)
        d = np.where(np.abs(d) < 1e-300, 1e-300, d)
        w0, w1 = cross2(b, c, o) / d, cross2(c, a, o) / d
        w2 = 1.0 - w0 - w1
        inside = (w0 > 1e-9) & (w1 > 1e-9) & (w2 > 1e-9)
        z = w0 * a[..., 2] + w1 * b[..., 2] + w2 * c[..., 2]
        hidden[k : k + 256] = (inside & (z > o[..., 2] + 1e-6)).any(axis=1)
    return hidden


def remove_box_vertices(faces: np.ndarray, removed: np.ndarray) -> np.ndarray:
    """Vertices of the deleted faces: the new border runs through them."""
    return np.unique(faces[removed])


def _smooth_border(
    vertices: np.ndarray, faces: np.ndarray, allowed: np.ndarray, iterations: int
) -> np.ndarray:
    """Relax the border vertices in ``allowed`` along their border (each towards the mean of
    its two border neighbours): the teeth a deletion leaves on an opening's edge go."""
    border = np.array(sorted(_border_edges(faces)))
    v = vertices.copy()
    if not len(border):
        return v
    ok = np.isin(border, allowed).all(axis=1)
    border = border[ok]
    nbr: dict[int, list[int]] = {}
    for a, b in border.tolist():
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    ids = np.array([k for k, n in nbr.items() if len(n) == 2])
    if not len(ids):
        return v
    pairs = np.array([nbr[k] for k in ids])
    for _ in range(iterations):
        v[ids] = 0.5 * v[ids] + 0.25 * (v[pairs[:, 0]] + v[pairs[:, 1]])
    return v


def _border_edges(faces: np.ndarray) -> set:
    """The open edges as a set of ``(low, high)`` (membership tests per triangle side)."""
    return {tuple(x) for x in boundary_edges(faces).tolist()}


def _pocket_regions(char: Character, which) -> list[tuple[float, float, np.ndarray, float]]:
    """(x low, x high, middle, depth of the front) of each opening, in the face frame / iod."""
    fr = char.frame

    def f(code):
        return fr.point_to_frame(char.point(code)) / fr.scale

    out = []
    if "eye" in which:
        for s in ("r", "l"):
            lo, hi = sorted([f(f"en_{s}")[0], f(f"ex_{s}")[0]])
            mid = 0.5 * (f(f"ps_{s}") + f(f"pi_{s}"))
            out.append((lo, hi, mid, min(f(f"ps_{s}")[2], f(f"pi_{s}")[2])))
    if "mouth" in which:
        lo, hi = sorted([f("ch_r")[0], f("ch_l")[0]])
        out.append((lo, hi, f("sto"), f("sto")[2]))
    return out


def remove_pockets(
    mesh: TriMesh, char: Character, which=("eye",)
) -> tuple[TriMesh, LandmarkSet, int]:
    """A scan of closed eyes (or a closed mouth) joins the lids (lips) through a pocket of
    skin folded into the head. Delete, around each opening, the faces hidden from the front
    (seen through the face frame's z): the lids are then two sheets meeting at the corners,
    as on the base. Landmarks keep their faces (renumbered); one on a deleted face is put back
    on the surface. Returns the mesh, the landmarks and how many faces were deleted."""
    fr = char.frame
    v = fr.point_to_frame(mesh.vertices) / fr.scale
    f = mesh.faces
    centres = v[f].mean(axis=1)
    remove = np.zeros(len(f), dtype=bool)
    for lo, hi, mid, zref in _pocket_regions(char, which):
        box = (
            (centres[:, 0] > lo - 0.03)
            & (centres[:, 0] < hi + 0.03)
            & (np.abs(centres[:, 1] - mid[1]) < 0.15)
            & (centres[:, 2] > zref - 0.5)
        )
        idx = np.flatnonzero(box)
        near = np.linalg.norm(centres[:, :2] - mid[:2], axis=1) < 0.5 + 0.5 * (hi - lo)
        remove[idx[_hidden_from_front(centres[idx], v[f[near]])]] = True
        # Then trim the teeth the cut leaves: faces in the box with two edges on the border.
        for _ in range(6):
            border = _border_edges(f[~remove])
            e = np.sort(
                np.stack([f[idx][:, [0, 1]], f[idx][:, [1, 2]], f[idx][:, [2, 0]]], axis=1), axis=2
            )
            on = np.array([[tuple(x) in border for x in tri] for tri in e]).sum(axis=1)
            teeth = idx[(on >= 2) & ~remove[idx]]
            if not len(teeth):
                break
            remove[teeth] = True
    kept = np.flatnonzero(~remove)
    vertices = _smooth_border(mesh.vertices, f[kept], remove_box_vertices(f, remove), 12)
    mesh = TriMesh(vertices, mesh.faces, mesh.name, mesh.attributes)
    renumber = np.full(len(f), -1)
    renumber[kept] = np.arange(len(kept))
    carried = None if mesh.attributes is None else mesh.attributes.carried(kept, f[kept])
    out = TriMesh(mesh.vertices, f[kept], mesh.name, carried)
    lms = char.landmarks.copy()
    for code, sp in char.landmarks.items():
        if renumber[sp.triangle] >= 0:
            lms.set(code, SurfacePoint(sp.point, int(renumber[sp.triangle]), sp.barycentric))
        else:
            lms.set(code, project_to_surface(out, sp.point[None])[0])
    return out, lms, int(remove.sum())


def _on_vertex(mesh: TriMesh, vertex: int) -> SurfacePoint:
    """A surface point exactly on a vertex, on one of the faces that use it (so a vertex
    of one lip is not confused with its copy on the other)."""
    tri = int(np.flatnonzero((mesh.faces == vertex).any(axis=1))[0])
    bary = (mesh.faces[tri] == vertex).astype(np.float64)
    return SurfacePoint(mesh.vertices[vertex], tri, bary)


def put_lid_landmarks(mesh: TriMesh, landmarks, middles) -> LandmarkSet:
    """Palpebrale superius / inferius are the lid margins' midpoints: after a cut they sit
    on the two sides of the slit's middle, so the eye opening measures the gap itself. The
    stomion is where the lips meet: the middle of the mouth's cut, on the upper lip."""
    out = landmarks.copy()
    for name, (upper, lower) in middles.items():
        if name == "mouth":
            out.set("sto", _on_vertex(mesh, upper))
        elif name.startswith("eye_"):
            s = name[-1]
            out.set(f"ps_{s}", _on_vertex(mesh, upper))
            out.set(f"pi_{s}", _on_vertex(mesh, lower))
    return out


def subdivide(mesh: TriMesh, landmarks, times: int) -> tuple[TriMesh, LandmarkSet]:
    """Loop-subdivide ``times`` (trimesh) and put the landmarks back on the finer surface."""
    import trimesh

    v, f = mesh.vertices, mesh.faces
    for _ in range(times):
        v, f = trimesh.remesh.subdivide_loop(v, f)
    fine = TriMesh(np.asarray(v), np.asarray(f), mesh.name)
    codes = list(landmarks)
    out = landmarks.copy()
    for code, sp in zip(codes, project_to_surface(fine, landmarks.points(codes)), strict=True):
        out.set(code, sp)
    return fine, out


def _open_eyes_doc(angle: float, lower: float) -> dict:
    """The default library's measures with one expression that opens both eyes."""
    from app.core.resources import DEFAULT_LIBRARY

    doc = json.loads(Path(DEFAULT_LIBRARY).read_text())
    blink = {e["name"]: e for e in doc["expressions"]}
    zones = []
    for s, name in (("r", "eye_blink_right"), ("l", "eye_blink_left")):
        upper = copy.deepcopy(blink[name]["zones"][0])
        upper["id"] = f"open_upper_{s}"
        upper["motion"]["angle_deg"] = -angle
        lower_zone = copy.deepcopy(upper)
        lower_zone["id"] = f"open_lower_{s}"
        lower_zone["centre"] = {"landmark": f"pi_{s}"}
        lower_zone["motion"]["angle_deg"] = lower
        lower_zone["restriction"]["closer_to"] = f"pi_{s}"
        lower_zone["restriction"]["than"] = f"ps_{s}"
        zones += [upper, lower_zone]
    doc["expressions"] = [{"name": "open_eyes", "steps": 16, "zones": zones}]
    return doc


def open_eyes(mesh: TriMesh, landmarks, angle: float, lower: float) -> np.ndarray:
    char = Character(mesh, landmarks, mesh.name)
    lib = library_from_dict(_open_eyes_doc(angle, lower), "open_eyes", default_catalog())
    return apply_expression(lib.expression("open_eyes"), char, lib)


@dataclass
class Opened:
    """What :func:`open_character` made: the mesh, its landmarks, and what was done."""

    mesh: TriMesh
    landmarks: LandmarkSet
    cut_paths: dict = field(default_factory=dict)  # slit -> vertex ids of its cut
    removed_faces: int = 0
    closed_mesh: TriMesh | None = None  # after the cut, before the eyes were opened
    closed_landmarks: LandmarkSet | None = None
    subdivisions: int = 0  # Loop subdivisions made before the cut


def slit_vertices(mesh: TriMesh, landmarks: LandmarkSet, which) -> dict[str, int]:
    """How many vertices each slit of ``which`` ("eye", "mouth") would be cut along."""
    char = Character(mesh, landmarks, mesh.name)
    out = {}
    for name, points in slits(char).items():
        if name.split("_")[0] not in which:
            continue
        out[name] = len(_slit_path(mesh, points, 2.0, True)[1])
    return out


def auto_subdivisions(mesh: TriMesh, landmarks: LandmarkSet, which) -> int:
    """Loop subdivisions needed for every slit of ``which`` to have
    :data:`MIN_SLIT_VERTICES` (0 on a fine enough mesh; at most
    :data:`MAX_AUTO_SUBDIVISIONS`)."""
    times = 0
    while times < MAX_AUTO_SUBDIVISIONS:
        try:
            counts = slit_vertices(mesh, landmarks, which)
        except ValueError:  # no path at all: the cut itself says why, in one line
            break
        if not counts or min(counts.values()) >= MIN_SLIT_VERTICES:
            break
        mesh, landmarks = subdivide(mesh, landmarks, 1)
        times += 1
    return times


def open_character(
    mesh: TriMesh,
    landmarks: LandmarkSet,
    cut=("eye", "mouth"),
    pockets=(),
    eye_angle: float = EYE_ANGLE,
    lower_angle: float = LOWER_ANGLE,
    subdivisions: int | None = None,
    groove_weight: float = 2.0,
    follow_groove=(),
) -> Opened:
    """Cut (``cut``) or clear (``pockets``) the eye and mouth openings and open the eyes.

    ``subdivisions``: Loop subdivisions first; ``None`` (default) as many as a slit needs to
    have :data:`MIN_SLIT_VERTICES` (:func:`auto_subdivisions`: none on a fine mesh).

    Raises
    ------
    InputError
        A landmark an opening needs is missing (named), or a slit cannot be cut (named).
    """
    need = set(FRAME) | {c for k in set(cut) | set(pockets) for c in NEEDS[k]}
    missing = [c for c in sorted(need) if c not in landmarks]
    if missing:
        raise InputError(
            f"{mesh.name}: the openings need landmarks {', '.join(missing)}: place them first"
        )
    if subdivisions is None:
        subdivisions = auto_subdivisions(mesh, landmarks, tuple(cut)) if cut else 0
    if subdivisions:
        mesh, landmarks = subdivide(mesh, landmarks, subdivisions)
    char = Character(mesh, landmarks, mesh.name)
    removed = 0
    if pockets:
        mesh, landmarks, removed = remove_pockets(mesh, char, tuple(pockets))
        char = Character(mesh, landmarks, mesh.name)
    try:
        closed, paths, middles = cut_features(
            mesh, char, list(cut), groove_weight, tuple(follow_groove)
        )
    except ValueError as exc:
        raise InputError(f"{mesh.name}: cannot cut the openings: {exc}") from None
    lms_closed = put_lid_landmarks(closed, reproject(closed, landmarks), middles)
    vertices = closed.vertices
    if ("eye" in cut or "eye" in pockets) and eye_angle:
        vertices = open_eyes(closed, lms_closed, eye_angle, lower_angle)
    out = TriMesh(np.round(vertices, 6), closed.faces, mesh.name, closed.attributes)
    return Opened(out, reproject(out, lms_closed), paths, removed, closed, lms_closed, subdivisions)
