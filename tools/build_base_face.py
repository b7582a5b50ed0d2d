"""Build the bundled base face from the MediaPipe canonical face model.

The canonical model (468 vertices, Apache-2.0) bridges the eye openings and the mouth slit
with triangles. An expression tool needs them open: a blink must close a real eye opening, a
jaw drop must part real lips. This script removes the bridging triangles (those whose three
corners all lie on one eye's lid contour, or on the inner lip contour), then applies two
levels of Loop subdivision so the face renders smooth, and re-projects a landmark file (placed
on the original model) onto the new surface.

    python tools/build_base_face.py SOURCE.obj LANDMARKS.json OUT.obj OUT_LANDMARKS.json
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.core.mesh import TriMesh  # noqa: E402
from app.io.meshes import read_mesh, write_obj  # noqa: E402
from app.model.landmarks import (  # noqa: E402
    LandmarkSet,
    load_landmarks,
    project_to_surface,
    save_landmarks,
)

# MediaPipe Face Mesh contour ids (vertex i of the canonical model is landmark i).
INNER_LIPS = (
    78,
    191,
    80,
    81,
    82,
    13,
    312,
    311,
    310,
    415,
    308,
    95,
    88,
    178,
    87,
    14,
    317,
    402,
    318,
    324,
)
EYE_RIGHT = (33, 246, 161, 160, 159, 158, 157, 173, 133, 7, 163, 144, 145, 153, 154, 155)
EYE_LEFT = (263, 466, 388, 387, 386, 385, 384, 398, 362, 249, 390, 373, 374, 380, 381, 382)


def open_face(mesh: TriMesh) -> TriMesh:
    """Remove the triangles that bridge the eye openings and the mouth slit."""
    keep = np.ones(len(mesh.faces), dtype=bool)
    for ring in (INNER_LIPS, EYE_RIGHT, EYE_LEFT):
        keep &= ~np.isin(mesh.faces, ring).all(axis=1)
    return TriMesh(mesh.vertices, mesh.faces[keep], mesh.name)


def build(source, landmarks, out_mesh, out_landmarks, levels: int = 2) -> TriMesh:
    src = read_mesh(source)
    opened = open_face(src)
    v, f = trimesh.remesh.subdivide_loop(opened.vertices, opened.faces, iterations=levels)
    mesh = TriMesh(np.asarray(v), np.asarray(f), Path(out_mesh).name)
    write_obj(out_mesh, mesh)
    old = load_landmarks(landmarks)
    codes = list(old)
    sps = project_to_surface(mesh, np.array([old[c].point for c in codes]))
    save_landmarks(out_landmarks, LandmarkSet(points=dict(zip(codes, sps, strict=True))), mesh.name)
    moved = max(
        float(np.linalg.norm(s.point - old[c].point)) for s, c in zip(sps, codes, strict=True)
    )
    print(
        f"{out_mesh}: {mesh.n_vertices} vertices, {len(mesh.faces)} triangles; landmarks "
        f"re-projected (largest move {moved:.3g})"
    )
    return mesh


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    build(*sys.argv[1:])
