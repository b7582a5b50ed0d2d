"""Rebuild the compact ICT-FaceKit data of the fidelity benchmark from the source OBJ files.

    .venv/bin/python benchmarks/data/ict/build.py SOURCE

``SOURCE`` holds ``ict_generic/`` (``neutral.obj`` + 17 expression OBJs of the generic
identity) and ``ict_dev/`` (``dev0.obj``, ``dev1.obj``, ``dev2.obj``: three more identities of
the same topology, and their ``coefficients.json``). Writes beside this script:

* ``ict_generic.glb``: the generic neutral (triangulated as ``app.io.meshes.read_mesh`` reads
  the OBJ, float32) with one morph target per expression (named after the file stem);
* ``ict_dev.glb``: the same neutral with one morph target per identity (``dev0`` ...), i.e.
  each identity's neutral as an offset from the generic one;
* ``ict_dev_coefficients.json``: the identity coefficients, copied.

Both GLBs keep the OBJ's vertex order (checked on read-back), so the generic landmarks
(``resources/blendshapes/ict_generic.landmarks.json``) apply to every mesh here.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
sys.path.insert(0, str(ROOT))

from app.io.meshes import read_glb_targets, read_mesh, write_glb  # noqa: E402

DEV = ("dev0", "dev1", "dev2")


def build(source: Path) -> list[Path]:
    gen = source / "ict_generic"
    neutral = read_mesh(gen / "neutral.obj")
    exprs = sorted(f for f in gen.glob("*.obj") if f.stem != "neutral")
    targets = [(f.stem, read_mesh(f).vertices) for f in exprs]
    devs = [(d, read_mesh(source / "ict_dev" / f"{d}.obj").vertices) for d in DEV]
    for name, v in targets + devs:
        if v.shape != neutral.vertices.shape:
            raise SystemExit(f"{name}: {v.shape} vertices, the neutral {neutral.vertices.shape}")
    neutral.name = "ict_generic"
    out = [HERE / "ict_generic.glb", HERE / "ict_dev.glb"]
    write_glb(out[0], neutral, targets)
    write_glb(out[1], neutral, devs)
    for path, want in zip(out, (targets, devs), strict=True):
        back, got = read_glb_targets(path)
        if back.n_vertices != neutral.n_vertices or not np.array_equal(back.faces, neutral.faces):
            raise SystemExit(f"{path.name}: the read-back mesh differs from the OBJ's topology")
        err = max(np.abs(g - w).max() for (_, g), (_, w) in zip(got, want, strict=True))
        print(f"{path.name}: {len(got)} targets, max |float32 - OBJ| = {err:.2e}")
    coeff = source / "ict_dev" / "coefficients.json"
    if coeff.exists():
        shutil.copyfile(coeff, HERE / "ict_dev_coefficients.json")
        out.append(HERE / "ict_dev_coefficients.json")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source", type=Path, help="folder holding ict_generic/ and ict_dev/")
    args = ap.parse_args(argv)
    for p in build(args.source):
        print(f"{p.relative_to(ROOT)}: {p.stat().st_size:,} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
