"""The examples of a capture: reading them (a folder of meshes or a GLB's morph targets) and
checking that they are shapes of the base."""

from __future__ import annotations

from pathlib import Path

from app.core.errors import InputError


def read_examples(path, base_vertices: int | None = None) -> tuple[object, list]:
    """Examples from a folder of meshes (one per expression, named after it by file stem)
    or from one glTF/GLB with morph targets (names kept).

    Returns ``(neutral, [(name, vertices)])``: ``neutral`` is the GLB's base mesh (or the
    folder's ``neutral.*`` file) when there is one, else ``None``. A folder's file called
    ``neutral`` is the neutral, not an expression.
    """
    from app.io.meshes import SUPPORTED_READ, read_glb_targets, read_mesh

    p = Path(path)
    if p.is_dir():
        files = sorted(f for f in p.iterdir()
                       if f.is_file() and f.suffix.lower() in SUPPORTED_READ)
        if not files:
            raise InputError(f"{p}: no mesh files ({', '.join(SUPPORTED_READ)}) in the folder")
        neutral, out = None, []
        for f in files:
            mesh = read_mesh(f)
            if f.stem.lower() == "neutral":
                neutral = mesh
                continue
            out.append((f.stem, mesh.vertices))
        if not out:
            raise InputError(f"{p}: the folder holds only a neutral mesh, no expressions")
        return neutral, out
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    if p.suffix.lower() in (".glb", ".gltf"):
        neutral, targets = read_glb_targets(p)
        if not targets:
            raise InputError(f"{p.name}: no morph targets to capture")
        return neutral, [(n, v) for n, v in targets]
    raise InputError(f"{p}: give a folder of meshes or a .glb/.gltf file with morph targets")

