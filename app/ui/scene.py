"""The geometry drawn over the models and the cameras' poses, from the model alone.

Plain numpy on model objects (no Qt, no VTK): the window's scene controller
(:mod:`app.ui.window.scene_controller`) gives these functions the model and the view's
displayed buffers, and turns what they return into the viewport's glyphs. Landmarks ride the
preview: their displayed positions are the barycentric mix of the *displayed* corners of
their triangle, so markers, measures and proposals follow a blended expression.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from app.core.errors import InputError
from app.model.cloning import NeutralValues, place_zones
from app.render.sheets import OPENING_PAIRS


def face_frame(char):
    """The character's face frame, or ``None`` while a frame landmark is missing."""
    try:
        return char.frame
    except InputError:
        return None


def frame_or_box(char) -> tuple[np.ndarray, np.ndarray, float]:
    """(origin, axes rows, scale) of the face frame, or of the mesh's bounding box."""
    try:
        fr = char.frame
        return fr.origin, fr.axes, fr.scale
    except InputError:
        v = char.mesh.vertices
        lo, hi = v.min(axis=0), v.max(axis=0)
        return (lo + hi) / 2, np.eye(3), float(np.linalg.norm(hi - lo)) * 0.3 or 1.0


def landmark_frame(
    landmarks: Mapping, faces: np.ndarray, vertices: np.ndarray, normals: np.ndarray
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Codes, displayed positions and displayed normals of ``landmarks``.

    Parameters
    ----------
    landmarks : mapping of code -> SurfacePoint
        On the mesh whose ``faces`` are given.
    faces : (m, 3) int
    vertices, normals : (n, 3) float
        The displayed (blended) vertex positions and normals.

    Returns
    -------
    codes : list of str
    points, normals : (k, 3) float
        A landmark off the surface (no triangle) keeps its point and gets a zero normal.
    """
    codes = list(landmarks)
    if not codes:
        return codes, np.zeros((0, 3)), np.zeros((0, 3))
    pts = np.empty((len(codes), 3))
    nrm = np.zeros((len(codes), 3))
    for i, c in enumerate(codes):
        sp = landmarks[c]
        if sp.triangle is not None and sp.triangle < len(faces):
            corners = faces[sp.triangle]
            pts[i] = sp.barycentric @ vertices[corners]
            nrm[i] = sp.barycentric @ normals[corners]
        else:
            pts[i] = sp.point
    return codes, pts, nrm


def unit_rows(vectors: np.ndarray) -> np.ndarray:
    """Each row scaled to unit length (zero rows stay zero)."""
    length = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors), where=length > 0)


def opening_key(mesh, landmarks) -> tuple:
    """What the mouth and eye opening lines depend on: the mesh and the triangles of the
    lips' and lids' landmarks (a cache key)."""
    return (id(mesh),) + tuple(
        (c, landmarks[c].triangle) if c in landmarks else (c, None)
        for pair in OPENING_PAIRS
        for c in pair
    )


def zone_shapes(char, library, expression, clone=None) -> list[tuple]:
    """``(centre, shape, path)`` of each zone of ``expression`` on ``char``.

    ``shape`` maps the unit sphere onto the zone's ellipsoid (rows), ``path`` is the centre's
    motion (24 points along an arc, else its end). With ``clone`` (a
    :class:`~app.model.cloning.CloneResult`), the zones are the clone's solved ones. They are
    placed as the clone places them (:func:`app.model.cloning.place_zones`).

    Raises
    ------
    InputError, ValueError, KeyError
        The zones cannot be built on this model (e.g. a landmark is missing).
    """
    values = NeutralValues(char, library)
    params = None if clone is None else clone.params
    out = []
    for z in place_zones(expression, library, char, values, params=params):
        shape = np.eye(3) * z.radius if z.metric is None else np.linalg.inv(z.metric).T
        out.append((z.center, shape, z.path(24 if z.motion == "arc" else 1)))
    return out


def measure_lines(
    measure,
    positions: Mapping[str, np.ndarray],
    frame,
    surface_line: Callable[[tuple], np.ndarray | None],
) -> list[np.ndarray]:
    """The polylines that draw one measure between the displayed landmark ``positions``.

    ``frame`` is the face frame (``None``: the axial and axis-angle measures draw nothing);
    ``surface_line(codes)`` gives a tangential measure's displayed surface path.
    """
    p = [positions[c] for c in measure.landmarks]
    lines = []
    if measure.kind == "distance":
        lines.append(np.array(p))
    elif measure.kind == "axial" and frame is not None:
        ax = frame.axis(measure.axis)
        foot = p[0] + ax * float(np.dot(p[1] - p[0], ax))
        lines += [np.array([p[0], foot]), np.array([foot, p[1]])]
    elif measure.kind == "tangential":
        lines.append(surface_line(measure.landmarks))
    elif measure.kind == "axis_angle" and frame is not None:
        ax = frame.axis(measure.axis)
        length = float(np.linalg.norm(p[1] - p[0]))
        lines += [
            np.array(p),
            np.array([p[0], p[0] + ax * length]),
            arc(p[0], p[1] - p[0], ax, 0.35 * length),
        ]
    elif measure.kind == "angle":
        a, b, c = p
        r = 0.3 * min(np.linalg.norm(a - b), np.linalg.norm(c - b))
        lines += [np.array([b, a]), np.array([b, c]), arc(b, a - b, c - b, r)]
    return [ln for ln in lines if ln is not None]


def surface_line(char, codes, displayed: np.ndarray) -> np.ndarray | None:
    """A tangential measure's surface path on ``char``, carried along by the displayed
    vertices (``None`` if there is no path)."""
    try:
        line = char.polyline(*codes)
    except (InputError, ValueError):
        return None
    mesh = char.mesh
    _, idx = mesh.kdtree.query(line)
    return line + (displayed[idx] - mesh.vertices[idx])


def arc(centre, u, v, radius: float, n: int = 16) -> np.ndarray | None:
    """An arc of ``radius`` about ``centre`` from direction ``u`` to ``v``."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu < 1e-12 or nv < 1e-12:
        return None
    u, v = u / nu, v / nv
    ang = float(np.arccos(np.clip(np.dot(u, v), -1, 1)))
    w = v - np.dot(v, u) * u
    if np.linalg.norm(w) < 1e-9:
        return None
    w /= np.linalg.norm(w)
    t = np.linspace(0, ang, n)
    return centre + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * w)


def front_camera(
    axes: np.ndarray, landmark_points: np.ndarray | None, vertices: np.ndarray
) -> tuple:
    """``(position, focal point, view up, view angle)`` looking at the face from the front
    (along the frame's third axis): at the landmarks' centre when at least three are given,
    else at the mesh's bounding box."""
    if landmark_points is not None and len(landmark_points) >= 3:
        centre = landmark_points.mean(axis=0)
        extent = float(np.linalg.norm(landmark_points - centre, axis=1).max())
    else:
        v = vertices
        centre = (v.min(axis=0) + v.max(axis=0)) / 2
        extent = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) / 2
    d = 4.0 * max(extent, 1e-9)
    return centre + axes[2] * d, centre, axes[1], 30.0


#: The standard views: per name, the direction from the face to the camera and the view up,
#: in the face frame (x across the face, y up, z out of the face).
STANDARD_VIEWS = {
    "front": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "right side": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "left side": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "top": ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
    "three-quarter": ((-0.7071067811865476, 0.0, 0.7071067811865476), (0.0, 1.0, 0.0)),
}


def standard_camera(
    name: str,
    axes: np.ndarray,
    landmark_points: np.ndarray | None,
    vertices: np.ndarray,
    focus: tuple[np.ndarray, float] | None = None,
) -> tuple:
    """``(position, focal point, view up, view angle)`` of a standard view (one of
    :data:`STANDARD_VIEWS`) in the model's own face frame (``axes`` rows x, y, z), whatever
    the mesh's axes: at the landmarks' centre when at least three are given, else at the
    mesh's bounding box; ``focus`` ``(point, extent)`` frames that instead (a selection)."""
    towards, up = STANDARD_VIEWS[name]
    if focus is not None:
        centre, extent = np.asarray(focus[0], dtype=np.float64), float(focus[1])
    else:
        _, centre, _, _ = front_camera(axes, landmark_points, vertices)
        if landmark_points is not None and len(landmark_points) >= 3:
            extent = float(np.linalg.norm(landmark_points - centre, axis=1).max())
        else:
            extent = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))) / 2
    d = 4.0 * max(extent, 1e-9)
    return centre + np.asarray(towards) @ axes * d, centre, np.asarray(up) @ axes, 30.0


def linked_camera(src_frame: tuple, dst_frame: tuple, state: tuple) -> tuple:
    """The camera ``state`` (position, focal point, view up, angle) of one model carried to
    the other, each in its own ``(origin, axes, scale)`` frame (:func:`frame_or_box`)."""
    o1, a1, s1 = src_frame
    o2, a2, s2 = dst_frame
    pos, foc, up, angle = state

    def point(p):
        return o2 + (((p - o1) @ a1.T) * (s2 / s1)) @ a2

    def vec(v):
        return (v @ a1.T) @ a2

    return point(pos), point(foc), vec(up), angle
