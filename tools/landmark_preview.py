"""Render a model with its labelled landmarks, off-screen, to one PNG.

Usage::

    python tools/landmark_preview.py MESH LANDMARKS OUT.png [--views front,threequarter,side]
                                     [--size 800] [--front X,Y,Z --up X,Y,Z] [--no-labels]

The camera follows the face: the views are set up in the face frame built from the landmarks
(``x`` from ``ex_r`` to ``ex_l``, ``y`` from ``sn`` (or ``gn``) up to ``n``, ``z`` out of the
face), so a model in any orientation is shown from its front. ``--front`` (the direction the face
looks, in model coordinates) and ``--up`` override that, e.g. for a model without eye landmarks.

Views: ``front`` (looking at the face), ``threequarter`` (from 45 degrees to the subject's right),
``side`` (the subject's right profile), ``left`` (the left profile), ``back``, ``top``, ``below``.
Landmarks are coloured by side: red = subject's right, blue = subject's left, green = midline.
Labels are drawn only for landmarks the camera sees (read from the depth buffer), so the profile
does not show the far side's names on top of the near side.

Parallel projection; each panel is framed on the landmarks (with a margin), or on the whole mesh
when there are fewer than two landmarks.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

COLOURS = {"right": (220, 30, 30), "left": (30, 70, 230), "midline": (20, 150, 40)}
VIEWS = ("front", "threequarter", "side", "left", "back", "top", "below")


def read_model(path: str):
    """The mesh as a TriMesh, read with the project's reader (OBJ fallback if it is missing)."""
    try:
        from app.io.meshes import read_mesh
    except ImportError:  # the project reader is not there yet: plain OBJ, file vertex order
        return _read_obj(path)
    return read_mesh(path)


def _read_obj(path: str):
    from app.core.mesh import TriMesh

    vertices, faces = [], []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                vertices.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = []
                for tok in line.split()[1:]:
                    i = int(tok.split("/")[0])
                    idx.append(i - 1 if i > 0 else len(vertices) + i)
                faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return TriMesh(np.array(vertices), np.array(faces), os.path.basename(path))


def face_axes(landmarks, front=None, up=None) -> np.ndarray:
    """Rows x (subject's right to left), y (up), z (out of the face) in model coordinates."""
    if front is not None:
        z = np.asarray(front, float)
        y = np.asarray(up if up is not None else (0.0, 1.0, 0.0), float)
    else:
        lower = "sn" if "sn" in landmarks else "gn"
        need = ("ex_r", "ex_l", "n", lower)
        if all(c in landmarks for c in need):
            x = landmarks["ex_l"].point - landmarks["ex_r"].point
            y = landmarks["n"].point - landmarks[lower].point
            x = x / np.linalg.norm(x)
            y = y - x * (y @ x)
            y = y / np.linalg.norm(y)
            z = np.cross(x, y)
            if up is not None:  # an explicit up wins, keeping the face direction
                y = np.asarray(up, float)
        else:
            z = np.array([0.0, 0.0, 1.0])
            y = np.asarray(up if up is not None else (0.0, 1.0, 0.0), float)
    z = z / np.linalg.norm(z)
    y = y - z * (y @ z)
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return np.array([x, y, z])


def view_basis(axes: np.ndarray, view: str) -> tuple[np.ndarray, np.ndarray]:
    """(direction the camera looks, camera up) for a named view."""
    x, y, z = axes
    if view == "front":
        return -z, y
    if view == "threequarter":
        d = -(z - x) / np.sqrt(2.0)  # from the subject's front-right
        return d, y
    if view == "side":
        return x, y  # camera on the subject's right, looking towards the left
    if view == "left":
        return -x, y
    if view == "back":
        return z, y
    if view == "top":
        return -y, z
    if view == "below":
        return y, z
    raise ValueError(f"unknown view {view!r}; expected one of {', '.join(VIEWS)}")


def render_panel(mesh, landmarks, catalog, axes, view, size, labels=True, title=None):
    """One view as a PIL image."""
    import pyvista as pv
    from PIL import Image, ImageDraw

    d, up = view_basis(axes, view)
    d = d / np.linalg.norm(d)
    up = up - d * (up @ d)
    up = up / np.linalg.norm(up)
    right = np.cross(d, up)

    codes = list(landmarks)
    pts = landmarks.points(codes) if codes else np.empty((0, 3))
    frame_pts = pts if len(pts) >= 2 else mesh.vertices
    lo, hi = frame_pts.min(axis=0), frame_pts.max(axis=0)
    centre = (lo + hi) / 2
    rel = frame_pts - centre
    half = max(np.abs(rel @ right).max(), np.abs(rel @ up).max())
    half = max(half * 1.25, 1e-3 * mesh.bbox_diagonal)
    if "ex_r" in landmarks and "ex_l" in landmarks:
        iod = float(np.linalg.norm(landmarks["ex_l"].point - landmarks["ex_r"].point))
    else:
        iod = 0.25 * mesh.bbox_diagonal
    radius = 0.028 * iod

    cells = np.hstack([np.full((len(mesh.faces), 1), 3), mesh.faces]).ravel()
    surface = pv.PolyData(mesh.vertices, cells)
    pl = pv.Plotter(off_screen=True, window_size=(size, size))
    pl.set_background("white")
    pl.add_mesh(surface, color="#d9d4cc", smooth_shading=True, specular=0.15)
    sides = {code: catalog[code].side if code in catalog else "midline" for code in codes}
    for code, p in zip(codes, pts, strict=True):
        rgb = np.array(COLOURS[sides[code]]) / 255.0
        pl.add_mesh(pv.Sphere(radius=radius, center=p), color=rgb, smooth_shading=True)
    pl.enable_parallel_projection()
    distance = 10.0 * mesh.bbox_diagonal
    cam = pl.camera
    cam.focal_point = centre
    cam.position = centre - d * distance
    cam.up = up
    cam.parallel_scale = half
    cam.clipping_range = (distance * 0.5, distance * 1.5 + mesh.bbox_diagonal)
    cam_position = np.asarray(cam.position)
    image = Image.fromarray(pl.screenshot(return_img=True)).convert("RGB")
    # depth of the nearest surface per pixel (negative distance from the camera), same rows
    # as the screenshot; a landmark is labelled when its own sphere is the nearest thing there
    depth = -np.asarray(pl.get_image_depth(fill_value=np.inf, reset_camera_clipping_range=False))
    pl.close()

    draw = ImageDraw.Draw(image)
    font = _font(max(11, size // 60))
    if labels and codes:
        k = size / (2 * half)
        px = (pts - centre) @ right * k + size / 2
        py = size / 2 - (pts - centre) @ up * k
        along = (pts - cam_position) @ d
        for code, x, y, dist in zip(codes, px, py, along, strict=True):
            col, row = int(round(x)), int(round(y))
            if not (0 <= col < size and 0 <= row < size):
                continue
            if depth[row, col] < dist - 1.5 * radius:  # something is in front of the sphere
                continue
            _text(draw, (x + radius * k + 2, y - font.size * 0.6), code, COLOURS[sides[code]], font)
    heading = f"{title}  [{view}]" if title else view
    _text(draw, (8, 6), heading, (0, 0, 0), _font(max(13, size // 45)))
    if title:  # the first panel carries the colour legend
        small = _font(max(11, size // 65))
        y0 = size - 3 * (small.size + 4) - 6
        for i, (side, label) in enumerate(
            (
                ("right", "subject's right (_r)"),
                ("left", "subject's left (_l)"),
                ("midline", "midline"),
            )
        ):
            _text(draw, (8, y0 + i * (small.size + 4)), f"● {label}", COLOURS[side], small)
    return image


def _font(px: int):
    from app.render.sheets import font

    return font(px, bold=True)


def _text(draw, xy, text, fill, font):
    x, y = xy
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx or dy:
                draw.text((x + dx, y + dy), text, fill=(255, 255, 255), font=font)
    draw.text((x, y), text, fill=fill, font=font)


def preview(
    mesh_path,
    landmarks_path,
    out_path,
    views=("front", "threequarter", "side"),
    size=800,
    front=None,
    up=None,
    labels=True,
) -> Path:
    """Render ``views`` side by side into ``out_path``; returns the path."""
    from PIL import Image

    from app.model.catalog import default_catalog
    from app.model.landmarks import load_landmarks

    mesh = read_model(str(mesh_path))
    catalog = default_catalog()
    landmarks = load_landmarks(landmarks_path, catalog, mesh)
    axes = face_axes(landmarks, front, up)
    title = f"{Path(mesh_path).name}: {len(landmarks)} landmarks"
    panels = [
        render_panel(mesh, landmarks, catalog, axes, v, size, labels, title if i == 0 else None)
        for i, v in enumerate(views)
    ]
    sheet = Image.new("RGB", (size * len(panels), size), "white")
    for i, panel in enumerate(panels):
        sheet.paste(panel, (i * size, 0))
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out


def _vector(text: str) -> np.ndarray:
    values = [float(v) for v in text.split(",")]
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z, got {text!r}")
    return np.array(values)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mesh")
    parser.add_argument("landmarks")
    parser.add_argument("out")
    parser.add_argument(
        "--views",
        default="front,threequarter,side",
        help=f"comma-separated, from: {', '.join(VIEWS)}",
    )
    parser.add_argument("--size", type=int, default=800, help="panel size in pixels")
    parser.add_argument("--front", type=_vector, help="direction the face looks (model coords)")
    parser.add_argument("--up", type=_vector, help="up direction (model coords)")
    parser.add_argument("--no-labels", action="store_true")
    args = parser.parse_args(argv)
    views = tuple(v.strip() for v in args.views.split(",") if v.strip())
    for v in views:
        if v not in VIEWS:
            parser.error(f"unknown view {v!r}; expected one of {', '.join(VIEWS)}")
    out = preview(
        args.mesh,
        args.landmarks,
        args.out,
        views,
        args.size,
        args.front,
        args.up,
        not args.no_labels,
    )
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
