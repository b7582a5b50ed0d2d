"""Rebuild the ICT-FaceKit test fixture from the full set (not shipped, not run by tests).

    python tests/data/blendshapes/build_fixture.py ICT_GENERIC_DIR

``ICT_GENERIC_DIR`` holds the ICT generic face's ``neutral.obj`` and one OBJ per expression.

Crops the ICT generic face to the front of the head (every face whose three vertices have
z > 1 cm and y > -10 cm: face, ears' front, upper neck), keeps four expressions and writes
``ict_face.glb`` (neutral + morph targets, float32) and ``ict_face.landmarks.json`` (the
landmarks of ``resources/blendshapes/ict_generic.landmarks.json`` projected onto the crop).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
sys.path.insert(0, str(ROOT))

from app.core.mesh import TriMesh  # noqa: E402
from app.io.meshes import read_mesh, write_glb  # noqa: E402
from app.model import landmarks as lm  # noqa: E402

EXPRESSIONS = ("blink", "jawOpen", "smile_L", "browsUp")


def main(src: Path) -> None:
    neutral = read_mesh(src / "neutral.obj")
    v, f = neutral.vertices, neutral.faces
    keep = ((v[f][:, :, 2] > 1.0) & (v[f][:, :, 1] > -10.0)).all(axis=1)
    used = np.unique(f[keep])
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    crop = TriMesh(v[used], remap[f[keep]], "ict_face.glb")
    targets = [(n, read_mesh(src / f"{n}.obj").vertices[used]) for n in EXPRESSIONS]
    write_glb(HERE / "ict_face.glb", crop, targets)
    full = lm.load_landmarks(ROOT / "resources" / "blendshapes" / "ict_generic.landmarks.json")
    codes = list(full)
    sps = lm.project_to_surface(crop, full.points(codes))
    lm.save_landmarks(
        HERE / "ict_face.landmarks.json",
        lm.LandmarkSet(points=dict(zip(codes, sps, strict=True))),
        "ict_face.glb",
    )
    print(f"{crop.n_vertices} vertices, {len(crop.faces)} triangles, {len(targets)} targets")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(f"usage: python {Path(__file__).relative_to(ROOT)} ICT_GENERIC_DIR")
    main(Path(sys.argv[1]))
