"""Left and right in the library and on a target: mirrored landmark codes, rules and measures,
how symmetric an expression or a target is, and which zones are mirror partners."""

from __future__ import annotations

import numpy as np

from app.core.errors import InputError
from app.deform.measures import (
    is_length,
)
from app.model.character import Character
from app.model.cloning.options import (
    DEFAULT_OPTIONS,
    CloneOptions,
    tolerance,
)
from app.model.library import Library
from app.model.rules import Expression, PointRef


def catalog_of(char: Character | None = None):
    cat = getattr(getattr(char, "landmarks", None), "catalog", None)
    if cat is None:
        from app.model.catalog import default_catalog

        cat = default_catalog()
    return cat


def mirror_code(code: str, catalog) -> str:
    """The catalog's mirror partner of a landmark (itself on the midline).

    A code the catalog does not know is mirrored by its ``_r`` / ``_l`` suffix.
    """
    try:
        partner = catalog.mirror_of(code)
    except KeyError:
        partner = None
        if code.endswith(("_r", "_l")):
            partner = code[:-1] + ("l" if code[-1] == "r" else "r")
    return partner or code


def mirror_ref(ref: PointRef, catalog) -> PointRef:
    """A point reference's mirror image: landmarks swapped for their partners
    (:func:`mirror_code`), the face-frame ``x`` of its offset negated."""
    return PointRef(
        tuple(mirror_code(c, catalog) for c in ref.landmarks),
        (-ref.offset[0], ref.offset[1], ref.offset[2]),
        ref.offset_unit,
    )


def measure_mirrors(library: Library, catalog=None) -> dict[str, str]:
    """Measure name -> the name of its mirror image, for measures with a distinct partner.

    Two measures are mirror images when they are of the same kind (and axis) and the landmarks
    of one are the catalog's mirror partners of the other's (in order, or reversed for a
    distance or a surface path): ``eye_opening_r`` and ``eye_opening_l``. A midline measure
    (``mouth_width``) is its own mirror and is not listed.
    """
    catalog = catalog or catalog_of()
    by_key: dict[tuple, str] = {}
    for m in library.measures:
        by_key[(m.kind, m.axis, m.landmarks)] = m.name
    out = {}
    for m in library.measures:
        lm = tuple(mirror_code(c, catalog) for c in m.landmarks)
        keys = [lm] + ([lm[::-1]] if m.kind in ("distance", "tangential") else [])
        for k in keys:
            partner = by_key.get((m.kind, m.axis, k))
            if partner is not None and partner != m.name:
                out[m.name] = partner
                break
    return out


def asymmetry(expr: Expression, library: Library, catalog=None) -> float:
    """How far the expression is from left/right symmetric on the base, in tolerances.

    The largest difference between the recorded proportions of a pair of mirror-image
    measures (:func:`measure_mirrors`), divided by the measure's tolerance; ``inf`` when the
    expression has no such pair (nothing says it is symmetric).
    """
    pairs = measure_mirrors(library, catalog)
    worst = -1.0
    for a, b in pairs.items():
        if a in expr.proportions and b in expr.proportions:
            worst = max(
                worst,
                abs(expr.proportions[a] - expr.proportions[b]) / tolerance(library.measure(a).kind),
            )
    return worst if worst >= 0 else float("inf")


def is_symmetric(expr: Expression, library: Library, catalog=None, within: float = 1.0) -> bool:
    """Whether every pair of mirror-image proportions agrees within ``within`` tolerances."""
    return asymmetry(expr, library, catalog) <= within * (1 + 1e-9)


def target_asymmetry(values: dict, library: Library, catalog=None) -> float:
    """How far a model is from left/right symmetric, in tolerances: the largest difference
    between the neutral values of a pair of mirror-image measures (relative, for lengths),
    over the pairs ``values`` can give; ``inf`` when there is none."""
    worst = -1.0
    for a, b in measure_mirrors(library, catalog).items():
        m = library.measure(a)
        try:
            va, vb = values[a], values[b]
        except InputError:
            continue
        diff = (
            abs(va - vb) / max(0.5 * (abs(va) + abs(vb)), 1e-300)
            if is_length(m.kind)
            else abs(va - vb)
        )
        worst = max(worst, diff / tolerance(m.kind))
    return worst if worst >= 0 else float("inf")


def mirrored_centres(expr: Expression, target: Character, values: dict) -> np.ndarray:
    """Per zone, where its rule's centre lands once mirrored, on ``target`` (NaN if it cannot).

    The mirrored rule has its landmarks replaced by their catalog partners and the ``x`` of
    its face-frame offset negated; it is evaluated on the target's own landmarks, so an
    asymmetric target gets the point that plays the mirrored part on it.
    """
    catalog = catalog_of(target)
    out = np.full((len(expr.zones), 3), np.nan)
    for i, rule in enumerate(expr.zones):
        try:
            out[i] = target.resolve_point(mirror_ref(rule.centre, catalog), values)
        except (InputError, KeyError):
            pass
    return out


def mirror_partners(
    expr: Expression,
    centres: np.ndarray,
    radii: np.ndarray,
    mirrored: np.ndarray,
    catalog=None,
    options: CloneOptions | None = None,
) -> list[int | None]:
    """Per zone, the index of the zone that is its mirror image, or ``None``.

    Zone ``j`` mirrors zone ``i`` when both move alike (line or arc), their radii differ by
    less than ``mirror_radius_ratio``, their restrictions are mirror images (or both absent),
    and ``j``'s centre lies within ``mirror_match`` x their mean radius of ``i``'s mirrored
    centre (:func:`mirrored_centres`), nearer than ``i`` itself is. The relation is kept only
    where it is mutual, so a zone has at most one partner, and zones on the midline
    (``glabella``, ``lip_upper``) have none. Rules fitted one by one (captured expressions)
    pair up by where they act, whatever their ids. The two settings are those of ``options``
    (:class:`CloneOptions`, default :data:`DEFAULT_OPTIONS`).
    """
    opt = options or DEFAULT_OPTIONS
    catalog = catalog or catalog_of()
    rules = list(expr.zones)
    best: list[int | None] = [None] * len(rules)
    for i, rule in enumerate(rules):
        at = mirrored[i]
        if not np.isfinite(at).all():
            continue
        res = rule.restriction
        mres = (
            None
            if res is None
            else (res.kind, tuple(mirror_code(k, catalog) for k in res.landmarks))
        )
        found, nearest = None, np.linalg.norm(centres[i] - at) / radii[i]
        for j, other in enumerate(rules):
            if j == i or other.motion != rule.motion:
                continue
            ores = other.restriction
            if (None if ores is None else (ores.kind, ores.landmarks)) != mres:
                continue
            ratio = radii[j] / radii[i]
            if not 1 / opt.mirror_radius_ratio <= ratio <= opt.mirror_radius_ratio:
                continue
            d = np.linalg.norm(centres[j] - at) / (0.5 * (radii[i] + radii[j]))
            if d < opt.mirror_match and d < nearest:
                found, nearest = j, d
        best[i] = found
    return [j if j is not None and best[j] == i else None for i, j in enumerate(best)]
