"""The examples of a capture: reading them (a folder of meshes or a GLB's morph targets) and
checking that they are shapes of the base."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.core.errors import InputError
from app.model.character import Character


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
        files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in SUPPORTED_READ)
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


def example_origins(source, names) -> dict[str, str]:
    """Where each example comes from, for messages: ``smile.obj`` in a folder, or
    ``faces.glb, morph target 'smile'``."""
    from app.io.meshes import SUPPORTED_READ

    source = Path(source)
    if source.is_dir():
        files = {
            f.stem: f.name
            for f in sorted(source.iterdir())
            if f.is_file() and f.suffix.lower() in SUPPORTED_READ
        }
        return {n: files.get(n, n) for n in names}
    return {n: f"{source.name}, morph target {n!r}" for n in names}


def check_examples(
    base: Character, source, neutral, examples, origins: dict[str, str] | None = None
) -> None:
    """Refuse examples that are not shapes of ``base`` (vertex count; the file's own neutral,
    when it has one, must be the base), naming the file at fault.

    Parameters
    ----------
    base : Character
    source : path
        The folder or GLB/glTF the examples were read from (:func:`read_examples`).
    neutral : TriMesh or None
        The source's own neutral mesh, if it has one.
    examples : list of (str, (n, 3) float)
    origins : dict, optional
        Where each example comes from (default :func:`example_origins`).
    """
    source = Path(source)
    if origins is None:
        origins = example_origins(source, [n for n, _ in examples])
    n = base.mesh.n_vertices
    if neutral is not None:
        where = source.name
        if source.is_dir():
            where = next(
                (
                    f.name
                    for f in sorted(source.iterdir())
                    if f.is_file() and f.stem.lower() == "neutral"
                ),
                "neutral",
            )
        if neutral.n_vertices != n:
            raise InputError(
                f"{where}: the neutral mesh has {neutral.n_vertices} vertices but "
                f"the base {base.name!r} has {n}: the blendshapes must be of the "
                "base's mesh (same vertices, same order)"
            )
        gap = float(np.abs(neutral.vertices - base.mesh.vertices).max())
        if gap > 1e-4 * base.frame.scale:
            raise InputError(
                f"{where}: the neutral mesh differs from the base {base.name!r} "
                f"(vertices up to {gap:.3g} apart): these are blendshapes of "
                "another mesh"
            )
    for name, verts in examples:
        if len(verts) != n:
            raise InputError(
                f"{origins.get(name, name)}: {len(verts)} vertices but the base "
                f"{base.name!r} has {n}: every example must have the base's "
                "vertices, in the same order"
            )
