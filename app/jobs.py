"""Headless jobs shared by the command line and the application: load, clone, export.

Nothing here prints; progress is reported through an optional callback
``progress(done, total, label)`` that returns ``False`` to cancel.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from app.core.errors import InputError
from app.core.progress import Progress, report
from app.core.resources import DEFAULT_LIBRARY, landmarks_beside
from app.io.atomic import atomic_write_text
from app.io.meshes import read_mesh, write_glb, write_obj, write_ply
from app.model.capture.residuals import Residuals
from app.model.character import Character
from app.model.cloning import (
    CloneOptions,
    CloneResult,
    apply_expression,
    check_surface,
    clone_expression,
    guard_mixes,
    guard_squeeze,
)
from app.model.landmarks import load_landmarks
from app.model.library import Library, load_library


def load_character(
    mesh_path, landmarks_path=None, name: str | None = None, drop_unused: bool = False
) -> Character:
    """Read a mesh and its landmarks (default: ``<stem>.landmarks.json`` beside the mesh).

    The mesh keeps every vertex of the file, in its order, unless ``drop_unused``: then the
    vertices no face uses are dropped after the landmarks were checked against the file
    (they refer to triangles, which keep their order)."""
    mesh = read_mesh(mesh_path)
    lpath = Path(landmarks_path) if landmarks_path else landmarks_beside(mesh_path)
    if not lpath.exists():
        raise InputError(
            f"{mesh_path}: no landmark file (looked for {lpath}); pass one with "
            "--landmarks or place landmarks in the application"
        )
    lms = load_landmarks(lpath, mesh=mesh)
    if drop_unused:
        mesh = mesh.without_unused()
    return Character(mesh, lms, name or Path(mesh_path).stem)


def unused_note(mesh, dropped: bool = False) -> str | None:
    """One line about the vertices no face uses, or None when there are none."""
    if dropped:
        return None
    n = mesh.n_unused
    if not n:
        return None
    return (
        f"{mesh.name}: {n} of {mesh.n_vertices} vertices are on no face; kept, so vertex "
        "order and count stay the file's (Blender drops them on import; "
        "--drop-unused-vertices removes them)"
    )


def load_default_or(path) -> Library:
    """The library at ``path``, or the bundled one of that name (``arkit``, ``ict``,
    ``default``), or the default library when ``path`` is empty."""
    from app.core.resources import library_path

    return load_library(library_path(path) if path else DEFAULT_LIBRARY)


@dataclass
class TargetResult:
    character: Character
    clones: list[CloneResult]

    def report(self) -> dict:
        return {
            "target": self.character.name,
            "mesh": self.character.mesh.name,
            "vertices": self.character.mesh.n_vertices,
            "ok": all(c.ok for c in self.clones),
            "expressions": [c.to_dict() for c in self.clones],
        }


def clone_to_target(
    library: Library,
    target: Character,
    names: list[str] | None = None,
    progress: Progress | None = None,
    offset: int = 0,
    total: int | None = None,
    residuals: Residuals | None = None,
    options: CloneOptions | None = None,
) -> TargetResult:
    """Clone the named expressions (default: all) onto ``target``.

    ``residuals``: a capture's file (:func:`app.model.capture.load_residuals`, by expression
    name) or a project's :class:`app.model.capture.ResidualStore` (by zones); an expression
    with a residual gets it added after the zones (not rules: off unless asked for, and
    flagged in the result). ``options``: the solve's settings (default: the shipped solve).
    Each result carries its folded and intersecting triangles (``check_surface``).
    """
    exprs = [library.expression(n) for n in names] if names else list(library.expressions)
    total = total if total is not None else len(exprs)
    clones = []
    for i, e in enumerate(exprs):
        report(progress, offset + i, total, f"{target.name}: {e.name}")
        clone = clone_expression(e, library, target, options=options)
        extra = None if residuals is None else residuals.displacement(e, target)
        if extra is not None:
            clone = guard_squeeze(
                replace(clone, vertices=clone.vertices + extra, residual=True), target
            )
        clones.append(clone)
    # every pair mixed at full weight kept unbroken (app.model.cloning.mixing)
    clones = [check_surface(c, target) for c in guard_mixes(clones, target)]
    return TargetResult(target, clones)


def export_target(
    result: TargetResult,
    out_dir,
    glb: bool = True,
    obj: bool = False,
    ply: bool = False,
    usd: str | None = None,
    normal_deltas: bool = False,
) -> list[Path]:
    """Write ``<target>.glb`` (neutral + one morph target per expression), optionally
    ``<target>.usda``/``.usdc`` (``usd``: the extension's format, a UsdSkel blend shape per
    expression) and/or one OBJ/PLY per expression into ``out_dir``; return the files
    written. The meshes keep the target's UVs, normals, materials and polygons."""
    out = Path(out_dir)
    written = []
    char = result.character
    shapes = [(c.expression, c.vertices) for c in result.clones]
    if glb:
        p = out / f"{char.name}.glb"
        write_glb(p, char.mesh, shapes, normal_deltas=normal_deltas)
        written.append(p)
    if usd:
        from app.io.usd import write_usd

        p = out / f"{char.name}.{usd.lstrip('.')}"
        write_usd(p, char.mesh, shapes)
        written.append(p)
    for c in result.clones:
        mesh = char.mesh.with_vertices(c.vertices)
        if obj:
            p = out / f"{char.name}_{_safe(c.expression)}.obj"
            write_obj(p, mesh, mtl=f"{char.name}.mtl")  # one MTL for the character
            written.append(p)
        if ply:
            p = out / f"{char.name}_{_safe(c.expression)}.ply"
            write_ply(p, mesh)
            written.append(p)
    return written


def write_report(path, results: list[TargetResult], library: Library) -> None:
    write_report_doc(path, {"library": library.name, "targets": [r.report() for r in results]})


def write_report_doc(path, doc: dict) -> None:
    """Write a clone report document (``{"library", "targets"}``) atomically."""
    atomic_write_text(path, json.dumps(doc, indent=1, allow_nan=True) + "\n")


def apply_to(
    library: Library,
    char: Character,
    name: str,
    intensity: float,
    solve: bool,
    options: CloneOptions | None = None,
) -> np.ndarray:
    """One expression at ``intensity`` on ``char``: with the cloning solve (``options``: its
    settings, default the shipped ones), or rules only."""
    expr = library.expression(name)
    if not solve or not expr.proportions:
        return apply_expression(expr, char, library, intensity, options=options)
    res = clone_expression(expr, library, char, options=options)
    return apply_expression(expr, char, library, intensity, res.params, options)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


MOVING_WEIGHT = 1e-3  # below this all along, a track's shape is left out of the export


@dataclass
class PerformanceExport:
    """What :func:`export_performance` wrote: the clones, and which of the track's shapes
    drive which expression."""

    result: TargetResult
    names: list[str]  # the expressions the animation drives (its morph targets)
    unmatched: list[str]  # the track's shapes no expression of the library matches


def export_performance(
    library: Library,
    target: Character,
    perf,
    out,
    interpolation: str = "LINEAR",
    progress: Progress | None = None,
) -> PerformanceExport:
    """Clone the expressions a performance moves onto ``target`` and write one GLB: the
    neutral, one morph target per expression, and the performance as a weight animation
    (:mod:`app.io.animation`) at the performance's own frame times."""
    from app.io.animation import animate_glb_file
    from app.model.performance import library_weights

    names, weights, unmatched = library_weights(perf, library.expression_names())
    # A shape whose weight never reaches MOVING_WEIGHT moves nothing one could see (MediaPipe
    # scores every shape a little on every frame): it gets no morph target.
    moving = [n for j, n in enumerate(names) if np.abs(weights[:, j]).max() >= MOVING_WEIGHT]
    if not moving:
        raise InputError(
            f"{perf.source or 'the track'}: none of its shapes moves an expression of the "
            f"library {library.name!r} (its shapes: {', '.join(perf.names[:6])}...)"
        )
    cols = [names.index(n) for n in moving]
    result = clone_to_target(library, target, moving, progress)
    write_glb(out, target.mesh, [(c.expression, c.vertices) for c in result.clones])
    animate_glb_file(
        out, moving, perf.times, weights[:, cols], interpolation, "performance", perf.fps
    )
    return PerformanceExport(result, moving, unmatched)
