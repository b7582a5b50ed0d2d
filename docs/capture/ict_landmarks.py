"""How resources/blendshapes/ict_generic.landmarks.json was placed (kept for reproducibility).

    .venv/bin/python docs/capture/ict_landmarks.py ICT_DIR OUT.json

The points were picked by eye on off-screen orthographic renders of the ICT generic neutral
(front view: x, y in cm; side view from the subject's right: z, y) with a coordinate grid, then
cast onto the mesh along the view direction (first hit) and projected with
``app.model.landmarks.project_to_surface``. Paired landmarks are picked on the subject's right
and mirrored (the mesh is symmetric in x to 0.005 cm); ``sto`` is the upper lip's inner edge
vertex at the midline, ``gn`` is cast from below. The result was checked by rendering the labelled
landmarks (``tools/landmark_preview.py``) and close-ups of the eyes and mouth.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from app.io.meshes import read_mesh  # noqa: E402
from app.model.landmarks import LandmarkSet, project_to_surface, save_landmarks  # noqa: E402

FRONT = {  # (x, y) on the front view; subject's right side (x < 0)
    "ex_r": (-4.62, 3.47),
    "en_r": (-1.98, 3.36),
    "ps_r": (-3.25, 4.01),
    "pi_r": (-3.1, 3.0),
    "or_r": (-3.2, 2.55),
    "os_r": (-3.3, 5.0),
    "sci_r": (-3.5, 5.85),
    "brm_r": (-1.55, 5.3),
    "brl_r": (-5.55, 5.15),
    "ft_r": (-4.9, 7.4),
    "al_r": (-1.85, -0.3),
    "ac_r": (-1.65, -0.75),
    "sbal_r": (-1.05, -1.02),
    "cph_r": (-0.45, -2.42),
    "lsl_r": (-1.4, -2.85),
    "lil_r": (-1.25, -4.15),
    "ch_r": (-2.33, -3.45),
    "chk_r": (-3.9, 1.0),
    "tr": (0, 10.9),
    "g": (0, 5.73),
    "n": (0, 4.17),
    "prn": (0, 0.09),
    "sn": (0, -1.35),
    "ls": (0, -2.45),
    "li": (0, -4.4),
    "sl": (0, -5.34),
    "pg": (0, -6.3),
}
SIDE = {"t_r": (1.35, 0.45), "go_r": (2.3, -5.6), "zy_r": (4.5, 1.7)}  # (z, y), from the right


def first_hit(vertices, faces, origin, direction) -> np.ndarray:
    """Where a ray first meets the mesh (Moller-Trumbore over every triangle)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    e1, e2 = b - a, c - a
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = origin - a
    u = np.einsum("ij,ij->i", tv, p) * inv
    q = np.cross(tv, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not hit.any():
        raise ValueError(f"no hit from {origin}")
    return origin + direction * t[hit].min()


def main(ict: Path, out: Path) -> None:
    m = read_mesh(ict / "neutral.obj")
    v, f = m.vertices, m.faces
    pts = {
        c: first_hit(v, f, np.array([x, y, 60.0]), np.array([0.0, 0.0, -1.0]))
        for c, (x, y) in FRONT.items()
    }
    for c, (z, y) in SIDE.items():
        pts[c] = first_hit(v, f, np.array([-60.0, y, z]), np.array([1.0, 0.0, 0.0]))
    pts["gn"] = first_hit(v, f, np.array([0.0, -60.0, 9.9]), np.array([0.0, 1.0, 0.0]))
    mid = np.flatnonzero(
        (np.abs(v[:, 0]) < 1e-4) & (np.abs(v[:, 1] + 3.324) < 0.01) & (v[:, 2] > 11.2)
    )
    pts["sto"] = v[mid[0]]
    for c in [c for c in pts if c.endswith("_r")]:
        pts[c[:-2] + "_l"] = pts[c] * [-1, 1, 1]
    codes = list(pts)
    sps = project_to_surface(m, np.array([pts[c] for c in codes]))
    save_landmarks(out, LandmarkSet(points=dict(zip(codes, sps, strict=True))), "neutral.obj")
    print(f"{len(codes)} landmarks -> {out}")


if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) != 2:
        sys.exit("usage: python docs/capture/ict_landmarks.py ICT_DIR OUT.json")
    main(Path(args[0]), Path(args[1]))
