"""Loop-subdivide a bundled model and re-project its landmarks onto the smoother surface.

Low-polygon characters (Suzanne) are shown smooth the way their authors show them (Blender's
subdivision-surface modifier); the landmarks move onto the new surface by closest point.

    python tools/subdivide_model.py MESH.obj LANDMARKS.json LEVELS OUT.obj OUT_LANDMARKS.json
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


def subdivide(mesh_path, landmarks_path, levels, out_mesh, out_landmarks) -> None:
    src = read_mesh(mesh_path)
    v, f = trimesh.remesh.subdivide_loop(src.vertices, src.faces, iterations=int(levels))
    mesh = TriMesh(np.asarray(v), np.asarray(f), Path(out_mesh).name)
    old = load_landmarks(landmarks_path, mesh=src)
    codes = list(old)
    sps = project_to_surface(mesh, np.array([old[c].point for c in codes]))
    write_obj(out_mesh, mesh)
    save_landmarks(out_landmarks, LandmarkSet(points=dict(zip(codes, sps, strict=True))), mesh.name)
    print(f"{out_mesh}: {mesh.n_vertices} vertices")


if __name__ == "__main__":
    if len(sys.argv) != 6:
        sys.exit(__doc__)
    subdivide(*sys.argv[1:])
