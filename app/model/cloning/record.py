"""Applying an expression to a model and recording its proportions on the base (Sec. V of the
paper)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.core.errors import InputError
from app.deform.measures import (
    MeasureRefused,
    is_length,
    proportion,
)
from app.deform.warp import LazyWeights, warp
from app.model.character import Character
from app.model.cloning.options import (
    CloneOptions,
    tolerance,
)
from app.model.cloning.placement import place_zones
from app.model.cloning.probe import NeutralValues, Probe
from app.model.library import Library
from app.model.rules import Expression


def _check_landmarks(expr: Expression, char: Character, library: Library) -> None:
    missing = char.missing(library.landmarks_needed(expr))
    if missing:
        raise InputError(
            f"{char.name}: expression {expr.name!r} needs landmarks that are not "
            f"placed: {', '.join(missing)}"
        )


def apply_expression(
    expr: Expression,
    char: Character,
    library: Library,
    intensity: float = 1.0,
    params=None,
    options: CloneOptions | None = None,
) -> np.ndarray:
    """Warp the character's mesh with the expression's zones placed on it
    (:mod:`.placement`: by default carried from the library's base by the landmark map,
    else the rules evaluated on the character).

    Parameters
    ----------
    intensity : float
        Multiplies every zone's amount (and arc angle): 0 is neutral, 1 the expression.
    params : list of (scale, (tilt_a, tilt_b)), optional
        Per-zone solve parameters (from :func:`clone_expression`); default: the rules as-is.
    options : CloneOptions, optional
        Its ``placement`` says where the zones go (default :data:`DEFAULT_OPTIONS`).

    Returns
    -------
    (n, 3) float
        The expressive vertex positions.
    """
    if not np.isfinite(intensity):
        raise InputError(f"intensity must be a finite number, got {intensity!r}")
    _check_landmarks(expr, char, library)
    values = NeutralValues(char, library)
    verts = char.mesh.vertices
    zones = place_zones(expr, library, char, values, options, params, intensity)
    # restriction weights evaluated only where the warp asks (its candidates): the same
    # values, at the cost of the points near each restricted zone rather than of the mesh
    weights = [
        None
        if z.restriction is None
        else LazyWeights(
            len(verts),
            lambda ids, res=z.restriction: char.restriction_weight(res, verts[ids], values, ids),
        )
        for z in expr.zones
    ]
    return warp(verts, zones, expr.steps, weights, tree=char.mesh.warp_index)


@dataclass
class RecordReport:
    expression: Expression
    refused: dict = field(default_factory=dict)  # measure -> reason


def record_expression(expr: Expression, base: Character, library: Library) -> RecordReport:
    """Apply ``expr`` to the base and store every library measure's proportion.

    Measures whose neutral length is about zero are refused (listed in the report, never
    divided by); measures whose landmarks the base lacks are an error.
    """
    _check_landmarks(expr, base, library)
    values = NeutralValues(base, library)
    probe = Probe(base, list(library.measures))
    zones, weights = base.zones_and_weights(expr, values, probe.points)
    moved_pts = warp(probe.points, zones, expr.steps, weights)
    neutral = probe.values(probe.points)
    after = probe.values(moved_pts)
    props, refused = {}, {}
    for m in library.measures:
        try:
            props[m.name] = proportion(
                m.kind, neutral[m.name], after[m.name], base.frame.scale, m.name
            )
        except MeasureRefused as exc:
            refused[m.name] = str(exc)
    moved = probe.moved(moved_pts, 1e-7 * base.frame.scale)
    reached, held = [], []
    for m in library.measures:
        if m.name in moved and m.name in props:
            change = props[m.name] - (1.0 if is_length(m.kind) else 0.0)
            (reached if abs(change) > tolerance(m.kind) else held).append(m.name)
    return RecordReport(expr.with_proportions(props, reached, held), refused)


def base_landmarks(base: Character) -> dict[str, tuple[float, float, float]]:
    """The base's landmarks as a library stores them (``Library.base_landmarks``): per code,
    the point in the base's face frame in iod units, so independent of where the base stood
    and how large it was."""
    frame = base.frame
    return {
        c: tuple(float(v) for v in frame.point_to_frame(base.point(c)) / frame.scale)
        for c in base.landmarks
    }


def record_library(library: Library, base: Character) -> tuple[Library, dict]:
    """Record every expression; returns the new library (with the base's neutral measures and
    landmarks, :func:`base_landmarks`) and the refused measures."""
    lib = library
    refused: dict = {}
    for e in library.expressions:
        rep = record_expression(e, base, lib)
        lib = lib.with_expression(rep.expression)
        refused.update(rep.refused)
    values = NeutralValues(base, lib)
    neutral = {m.name: values[m.name] for m in lib.measures}
    from dataclasses import replace

    return (
        replace(
            lib, base_name=base.name, base_neutral=neutral, base_landmarks=base_landmarks(base)
        ),
        refused,
    )
