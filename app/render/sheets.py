"""Off-screen rendering of expressions: the contact sheet (one row per model).

Cameras come from each model's face frame, so every model is seen from the front whatever
its own orientation. Rendering uses VTK through pyvista off-screen (Mesa/EGL, no display).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

if not os.environ.get("DISPLAY"):  # no X server: render through EGL, without X warnings
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pyvista as pv  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from app.core.errors import InputError  # noqa: E402
from app.deform.geometry import face_normals  # noqa: E402
from app.model.character import Character  # noqa: E402
from app.model.cloning import apply_expression, clone_expression  # noqa: E402
from app.model.library import Library  # noqa: E402

SKIN = (0.86, 0.72, 0.62)
INSIDE = (0.22, 0.08, 0.08)
BACKGROUND = (0.13, 0.12, 0.13)
LIP_LINE = (0.30, 0.17, 0.15)
# The openings whose margins are drawn: where closed lips (lids) meet, a real render is dark
# (the mouth's inside, ambient occlusion); a plain shaded surface shows no line there.
OPENING_PAIRS = (("li", "ls"), ("pi_r", "ps_r"), ("pi_l", "ps_l"))


def opening_lines(char: Character) -> np.ndarray:
    """VTK line cells ``[2, a, b, 2, ...]`` along the margins of the character's mouth and eye
    openings (:meth:`Character.opening_margins`); empty when it has none."""
    cells = []
    for a, b in OPENING_PAIRS:
        if not (char.has(a) and char.has(b)):
            continue
        margins = char.opening_margins(a, b)
        for m in margins or ():
            cells.extend(np.column_stack([np.full(len(m) - 1, 2), m[:-1], m[1:]]))
    return np.asarray(cells, dtype=np.int64).ravel()


def _polydata(vertices: np.ndarray, faces: np.ndarray) -> pv.PolyData:
    cells = np.hstack([np.full((len(faces), 1), 3), faces]).astype(np.int64).ravel()
    return pv.PolyData(np.asarray(vertices, dtype=np.float64), cells)


def _face_normal(char: Character) -> np.ndarray:
    """The direction the face looks: the mean surface normal over the eyes, nose and mouth,
    made orthogonal to the eye line. On a long muzzle (a cat) the face frame's ``z`` leans
    with the snout; this is the direction an artist would look from. The region reaches the
    mouth, so a muzzle whose mouth faces down (the cat's, Suzanne's) is seen a little from
    below, where its mouth expressions show."""
    fr = char.frame
    v, f = char.mesh.vertices, char.mesh.faces
    normals = face_normals(v, f, unit=False)  # area-weighted
    centres = v[f].mean(axis=1)
    centre, radius = fr.origin, 0.9 * fr.scale
    if "sto" in char.landmarks:
        mouth = char.point("sto")
        centre = 0.5 * (fr.origin + mouth)
        radius = max(radius, 0.6 * float(np.linalg.norm(mouth - fr.origin)))
    near = np.linalg.norm(centres - centre, axis=1) < radius
    n = normals[near].sum(axis=0) if near.any() else fr.axis("z")
    x = fr.axis("x")
    n = n - np.dot(n, x) * x
    if np.linalg.norm(n) < 1e-12 or np.dot(n, fr.axis("z")) <= 0:
        return fr.axis("z")
    n /= np.linalg.norm(n)
    # Halfway between the surface's view and the frame's keeps masks and heads alike framed.
    d = n + fr.axis("z")
    return d / np.linalg.norm(d)


#: Close-up regions of :func:`face_camera`: the landmarks each frames (those the model has).
REGIONS = {
    "face": (),
    "mouth": ("ch_r", "ch_l", "sn", "sto", "ls", "li", "gn", "cph_r", "cph_l"),
    "eyes": (
        "ex_r",
        "ex_l",
        "en_r",
        "en_l",
        "ps_r",
        "ps_l",
        "pi_r",
        "pi_l",
        "sci_r",
        "sci_l",
        "brm_r",
        "brm_l",
    ),
}


def _region_camera(char: Character, region: str, front: np.ndarray, up: np.ndarray):
    """A close-up of ``region``'s landmarks, from the same direction as the face view: their
    box in the face frame, with a margin, at least half an inter-ocular distance wide."""
    fr = char.frame
    codes = [c for c in REGIONS[region] if c in char.landmarks]
    if len(codes) < 2:
        raise InputError(
            f"{char.name}: too few landmarks for a close-up of the {region} "
            f"(needs two of {', '.join(REGIONS[region])})"
        )
    local = fr.point_to_frame(np.array([char.point(c) for c in codes]))
    lo, hi = local.min(axis=0), local.max(axis=0)
    centre = fr.point_to_model(0.5 * (lo + hi))
    extent = max(0.6 * float(np.max((hi - lo)[:2])), 0.25 * fr.scale)
    distance = 4.2 * extent
    return [tuple(centre + distance * front), tuple(centre), tuple(up)]


def face_camera(char: Character, view: str = "front", zoom: float = 1.0, region: str = "face"):
    """Camera (position, focal point, view up) looking at the face from the front; with
    ``region`` ``"mouth"`` or ``"eyes"``, a close-up of that region (:data:`REGIONS`) from
    the same direction."""
    if region not in REGIONS:
        raise InputError(f"unknown region {region!r}; expected one of {', '.join(REGIONS)}")
    fr = char.frame
    front = _face_normal(char)
    if region != "face":
        return _region_camera(char, region, front, np.cross(front, fr.axis("x")))
    pts = np.array([char.point(c) for c in char.landmarks])
    # Frame the head's silhouette around the face: the box of the mesh near the landmarks,
    # seen from the front.
    v = char.mesh.vertices
    lm_centre = pts.mean(axis=0)
    near = v[np.linalg.norm(v - lm_centre, axis=1) < 1.6 * fr.scale]
    near = fr.point_to_frame(near if len(near) else pts)
    # The box is taken in the face frame, so the framing does not depend on the pose.
    centre = fr.point_to_model(0.5 * (near.min(axis=0) + near.max(axis=0)))
    extent = max(np.linalg.norm(pts - centre, axis=1).max(), 0.75 * fr.scale)
    x = fr.axis("x")
    up = np.cross(front, x)
    direction = {"front": front, "three_quarter": 0.8 * front - 0.6 * x, "side": -x}[view]
    direction = direction / np.linalg.norm(direction)
    distance = 4.2 * extent / zoom
    return [tuple(centre + distance * direction), tuple(centre), tuple(up)]


def _wound_away(char: Character, eye: np.ndarray) -> bool:
    """Do the triangles the camera at ``eye`` sees first (those within one iod of the
    landmarks' centre) face away from it, on the whole? A mesh wound inside out (the Fran
    scan) would show only its back faces."""
    mesh = char.mesh
    centres = mesh.vertices[mesh.faces].mean(axis=1)
    middle = np.mean([sp.point for sp in char.landmarks.values()], axis=0)
    near = np.linalg.norm(centres - middle, axis=1) <= char.frame.scale
    if not near.any():
        return False
    v = mesh.vertices[mesh.faces[near]]
    normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # area-weighted
    to_eye = eye - centres[near]
    return float(np.einsum("ij,ij->i", normals, to_eye).sum()) < 0.0


class Renderer:
    """One off-screen plotter reused for many images of one model."""

    def __init__(self, char: Character, size: int = 220, view: str = "front", region: str = "face"):
        self.char = char
        self.plotter = pv.Plotter(off_screen=True, window_size=(size, size))
        # A dark background: through the open eyes and mouth of a face mask one sees it, and
        # dark reads as the inside of a head.
        self.plotter.set_background(BACKGROUND)
        camera = face_camera(char, view, region=region)
        faces = char.mesh.faces
        if _wound_away(char, np.asarray(camera[0], dtype=np.float64)):
            faces = faces[:, ::-1]  # a scan wound inside out: shown as its skin, not its inside
        self.poly = _polydata(char.mesh.vertices, faces)
        self.poly.point_data["Normals"] = self.poly.compute_normals(
            auto_orient_normals=False, consistent_normals=False, split_vertices=False
        ).point_data["Normals"]
        # Back faces (seen through open eyes and mouth, or inside a mask) are dark, like the
        # inside of a mouth, so an opening reads as an opening.
        self.plotter.add_mesh(
            self.poly,
            color=SKIN,
            smooth_shading=True,
            specular=0.15,
            name="face",
            backface_params={"color": INSIDE},
        )
        lines = opening_lines(char)
        self.lines = None
        if len(lines):
            self.lines = pv.PolyData(np.asarray(char.mesh.vertices, dtype=np.float64), lines=lines)
            self.plotter.add_mesh(
                self.lines,
                color=LIP_LINE,
                line_width=max(1.5, size / 160),
                lighting=False,
                name="openings",
            )
        self.plotter.camera_position = camera
        self.plotter.camera.view_angle = 30.0
        if region == "face":
            self.plotter.enable_lightkit()
        else:  # a close-up is lit from the camera: a mouth under a muzzle faces down, away
            # from the light kit's key light, and its forms (a smile's corners) went grey
            self.plotter.remove_all_lights()
            self.plotter.add_light(pv.Light(light_type="headlight", intensity=1.0))

    def image(self, vertices: np.ndarray) -> np.ndarray:
        self.poly.points = np.asarray(vertices, dtype=np.float64)
        normals = self.poly.compute_normals(
            auto_orient_normals=False, consistent_normals=False, split_vertices=False
        ).point_data["Normals"]
        self.poly.point_data["Normals"] = normals
        if self.lines is not None:
            self.lines.points = self.poly.points
        self.plotter.render()
        return self.plotter.screenshot(return_img=True)

    def close(self) -> None:
        self.plotter.close()


def font(size: int, bold: bool = False):
    """A DejaVu Sans of ``size`` pixels (bold if asked and available), else Pillow's own."""
    names = ("DejaVuSans-Bold.ttf",) if bold else ()
    names += ("DejaVuSans.ttf", "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf")
    for name in names:
        try:
            return ImageFont.truetype(name, size)
        except OSError:
            continue
    return ImageFont.load_default()


def expression_images(
    library: Library,
    char: Character,
    names: list[str],
    is_base: bool,
    size: int,
    tick=None,
    region: str = "face",
    residuals=None,
) -> list[tuple[str, np.ndarray]]:
    """Neutral plus each expression on ``char`` (rules on the base, the clone on targets),
    the whole face or a close-up of ``region`` (:data:`REGIONS`); with ``residuals`` (``(base
    landmarks, fields)`` of :func:`app.model.capture.load_residuals`) an expression that has
    a field gets its per-vertex residual added after the zones."""
    r = Renderer(char, size, region=region)
    try:
        out = [("neutral", r.image(char.mesh.vertices))]
        for n in names:
            e = library.expression(n)
            if is_base or not e.proportions:
                v = apply_expression(e, char, library)
            else:
                v = clone_expression(e, library, char).vertices
            extra = None if residuals is None else residuals.displacement(e, char)
            if extra is not None:
                v = v + extra
            out.append((n, r.image(v)))
            if tick:
                tick()
    finally:
        r.close()
    return out


def compose(rows: list[tuple[str, list[tuple[str, np.ndarray]]]], size: int) -> Image.Image:
    """A grid: a header row of expression names, one row per model with its name."""
    label_w = 150
    head_h = 28
    cols = max(len(cells) for _, cells in rows)
    sheet = Image.new("RGB", (label_w + cols * size, head_h + len(rows) * size), "white")
    draw = ImageDraw.Draw(sheet)
    label_font = font(15)
    for j, (name, _) in enumerate(rows[0][1]):
        draw.text(
            (label_w + j * size + size // 2, head_h // 2),
            name.replace("_", " "),
            fill="black",
            font=label_font,
            anchor="mm",
        )
    for i, (model, cells) in enumerate(rows):
        y = head_h + i * size
        draw.text((8, y + size // 2), model, fill="black", font=label_font, anchor="lm")
        for j, (_, img) in enumerate(cells):
            sheet.paste(Image.fromarray(img[:, :, :3]), (label_w + j * size, y))
    return sheet


def render_contact_sheet(
    library: Library,
    base: Character,
    targets: list[Character],
    names: list[str],
    out: Path,
    per_model: bool = True,
    size: int = 220,
    quiet: bool = False,
    region: str = "face",
    residuals=None,
) -> list[Path]:
    """Render every expression on the base and each target; write the sheet (and, with
    ``per_model``, one image per model beside it). Returns the files written.

    ``region`` ``"mouth"`` or ``"eyes"`` frames every cell on that region instead of the whole
    face: on a character whose mouth is small in its face (a cat's under its muzzle) the
    face-sized cell shows little of what a mouth expression does. ``residuals``: as
    :func:`expression_images`; the rows say "+ residual" (it is not rules)."""
    for char in (base, *targets):  # a model lacking the region's landmarks fails before work
        face_camera(char, region=region)
    from tqdm import tqdm

    models = [(base, True)] + [(t, False) for t in targets]
    bar = tqdm(
        total=len(models) * len(names),
        desc="rendering",
        unit="img",
        file=sys.stderr,
        disable=quiet or not sys.stderr.isatty(),  # no \r lines in a log
        leave=False,
    )
    rows = []
    try:
        for char, is_base in models:
            label = f"{char.name}\n(base)" if is_base else char.name
            if residuals is not None and set(residuals.names(library)) & set(names):
                label += "\n+ residual"
            rows.append(
                (
                    label,
                    expression_images(
                        library,
                        char,
                        names,
                        is_base,
                        size,
                        tick=bar.update,
                        region=region,
                        residuals=residuals,
                    ),
                )
            )
    finally:
        bar.close()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    written = []
    _save(compose(rows, size), out)
    written.append(out)
    if per_model:
        for label, cells in rows:
            p = out.with_name(f"{out.stem}_{label.splitlines()[0]}{out.suffix}")
            _save(compose([(label, cells)], size), p)
            written.append(p)
    return written


def _save(img: Image.Image, path: Path) -> None:
    import io

    from app.io.atomic import atomic_write_bytes

    buf = io.BytesIO()
    img.save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
