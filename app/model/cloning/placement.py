"""Where an expression's zones go on a target: the rules evaluated on the target, or the rules
evaluated on the base and carried to the target by the landmark map (DESIGN-DECISIONS,
"Zones carried by the landmark map").

The motion is still stored as rules and proportions. What the placement decides is only
where each zone's geometry (centre, shape, direction, pivot, axis) lands on a target:

* ``"rules"``: each rule evaluated on the target itself (one landmark or a midpoint, plus an
  offset in the target's face frame, radii and amounts in the target's measures);
* ``"landmark_map"``: each rule evaluated on the base as the library recorded it (its
  landmarks, ``Library.base_landmarks``, and its neutral measures, ``Library.base_neutral``),
  then carried through a smooth map of space fitted from the base's landmarks to the
  target's (:class:`app.deform.landmark_fit.LandmarkMap`): centre ``T(c)``, shape metric
  ``M J^-1`` (``J`` the map's Jacobian at ``c``), line translation ``J v``, arc pivot
  ``T(p)``, axis ``J a`` (normalised), angle kept. An offset from a landmark then lands where
  all the landmarks around it say, not at one landmark plus a rigid frame offset. On the base
  itself the map is the identity (a similarity on a moved copy), so recording is unchanged.

Restriction weights are evaluated on the target in both (they follow the target's own
surface and openings). The solve's scale multiplies the placed amount (or angle) and its tilt
turns the placed direction, as for the rules.
"""

from __future__ import annotations

import numpy as np

from app.core.errors import InputError
from app.deform.landmark_fit import LandmarkMap, similarity_fit
from app.deform.measures import is_length
from app.deform.warp import Zone
from app.model.character import Character, _normal_basis
from app.model.cloning.options import DEFAULT_OPTIONS, CloneOptions
from app.model.cloning.symmetry import catalog_of, mirror_ref, mirrored_centres
from app.model.landmarks import SurfacePoint
from app.model.library import Library
from app.model.rules import Expression

PLACEMENTS = ("landmark_map", "rules")
# The map is used when the target has at least this share of the base's landmarks ...
MIN_SHARED = 0.75
# ... and at least this many.
MIN_POINTS = 8


class LibraryBase:
    """The base as the library remembers it: its landmarks in its face frame (iod units) and
    its neutral measure values in the same units. Enough to evaluate every zone rule (centres,
    offsets, radii, amounts, directions, pivots, axes); not restrictions, which need a mesh
    and are evaluated on the target."""

    def __init__(self, library: Library):
        self.character = Character(
            None,  # type: ignore[arg-type]  # no mesh: rules only need points and measures
            {
                c: SurfacePoint(np.asarray(p, dtype=np.float64))
                for c, p in library.base_landmarks.items()
            },
            name=f"{library.base_name or 'base'} (as recorded)",
        )
        self.values = _values_in_iod(library, self.character)

    @property
    def landmarks(self):
        return self.character.landmarks


def _values_in_iod(library: Library, char: Character) -> dict | None:
    """``library.base_neutral`` in iod units (lengths divided by the base's iod), with
    ``"iod" = 1``; ``None`` when no measure says what the base's iod was.

    The base's iod in its own units is the ratio of a stored length to the same length
    measured on the stored landmarks (any measure but a tangential one, which needs the
    mesh); the median over them.
    """
    from app.model.character import measure_value

    pos = {c: char.point(c) for c in char.landmarks}
    ratios = []
    for m in library.measures:
        stored = library.base_neutral.get(m.name)
        if (
            stored is None
            or not is_length(m.kind)
            or m.kind == "tangential"
            or any(c not in pos for c in m.landmarks)
        ):
            continue
        here = measure_value(m, pos, char.frame)
        if abs(here) > 1e-3:
            ratios.append(stored / here)
    if not ratios:
        return None
    iod = float(np.median(ratios))
    if not iod > 0:
        return None
    values = {
        n: (v / iod if is_length(library.measure(n).kind) else v)
        for n, v in library.base_neutral.items()
        if n in library.measure_names()
    }
    values["iod"] = 1.0
    return values


def landmark_map(
    library: Library, target: Character, options: CloneOptions | None = None
) -> tuple[LibraryBase, LandmarkMap] | None:
    """The library's base and the map from it onto ``target``, or ``None`` for the rules.

    ``None`` when ``options.placement`` is ``"rules"``, when the library does not know its
    base's landmarks (older libraries) or neutral measures, when the target has fewer than
    :data:`MIN_SHARED` of them (or :data:`MIN_POINTS`), or when its landmarks are farther
    than ``options.map_within`` (root mean square, target iod) from the base's brought onto
    them by a similarity (:func:`shape_misfit`).
    """
    opt = options or DEFAULT_OPTIONS
    if opt.placement == "rules" or not library.base_landmarks or not library.base_neutral:
        return None
    if opt.placement != "landmark_map":
        raise ValueError(f"placement must be one of {PLACEMENTS}, got {opt.placement!r}")
    shared = [c for c in library.base_landmarks if target.has(c)]
    if len(shared) < max(MIN_POINTS, MIN_SHARED * len(library.base_landmarks)):
        return None
    base = LibraryBase(library)
    if base.values is None:
        return None
    src = np.array([base.character.point(c) for c in shared])
    dst = np.array([target.point(c) for c in shared])
    if np.isfinite(opt.map_within) and shape_misfit(src, dst) > opt.map_within * target.frame.scale:
        return None
    try:
        return base, LandmarkMap.fit(src, dst, smoothing=opt.map_smoothing, spline=opt.map_spline)
    except ValueError:
        return None


def shape_misfit(src: np.ndarray, dst: np.ndarray) -> float:
    """Root-mean-square distance of ``dst`` from ``src`` brought onto it by a similarity."""
    sim = similarity_fit(src, dst)
    return float(np.sqrt(np.mean(np.sum((sim.apply(src) - dst) ** 2, axis=1))))


def carry_zone(zone: Zone, tmap: LandmarkMap) -> Zone:
    """A zone carried through the map: centre ``T(c)``, metric ``M J^-1``, translation ``J v``,
    pivot ``T(p)``, axis ``J a`` normalised, angle kept (``J`` the Jacobian at the centre)."""
    centre = tmap.apply(zone.center)
    jac = tmap.jacobian(zone.center)
    metric = (zone.metric if zone.metric is not None else np.eye(3) / zone.radius) @ np.linalg.inv(
        jac
    )
    radius = 1.0 / float(np.linalg.svd(metric, compute_uv=False).min())
    if zone.motion == "line":
        return Zone(
            center=centre,
            radius=radius,
            translation=jac @ zone.translation,
            falloff=zone.falloff,
            metric=metric,
        )
    assert zone.pivot is not None and zone.axis is not None
    return Zone(
        center=centre,
        radius=radius,
        motion="arc",
        pivot=tmap.apply(zone.pivot),
        axis=jac @ zone.axis,
        angle=zone.angle,
        falloff=zone.falloff,
        metric=metric,
    )


def scaled_zone(zone: Zone, scale: float, tilt=(0.0, 0.0)) -> Zone:
    """``scale`` times a placed zone's amount (or angle), its line direction turned by ``tilt``
    in the plane normal to it, as :meth:`Character.build_zone` does to a rule's."""
    if zone.motion == "arc":
        return Zone(
            center=zone.center,
            radius=zone.radius,
            motion="arc",
            pivot=zone.pivot,
            axis=zone.axis,
            angle=zone.angle * scale,
            falloff=zone.falloff,
            metric=zone.metric,
        )
    t = zone.translation
    amount = float(np.linalg.norm(t))
    if (tilt[0] or tilt[1]) and amount > 0:
        d = t / amount
        e1, e2 = _normal_basis(d)
        d = d + tilt[0] * e1 + tilt[1] * e2
        t = d / np.linalg.norm(d) * amount
    return Zone(
        center=zone.center,
        radius=zone.radius,
        translation=t * scale,
        falloff=zone.falloff,
        metric=zone.metric,
    )


def place_zones(
    expr: Expression,
    library: Library,
    target: Character,
    values: dict,
    options: CloneOptions | None = None,
    params=None,
    intensity: float = 1.0,
) -> list[Zone]:
    """The zones of ``expr`` on ``target`` by ``options.placement`` (see the module).

    ``values`` are the target's neutral measures (for the rules). ``params`` are the solve's
    per-zone ``(scale, tilt)``; ``intensity`` multiplies every scale. An expression not
    recorded, or whose zones use a landmark the library's base lacks, is placed by its rules.
    """
    found = _map_for(expr, library, target, options)
    zones = []
    for i, rule in enumerate(expr.zones):
        scale, tilt = intensity, (0.0, 0.0)
        if params is not None:
            scale *= params[i][0]
            tilt = params[i][1]
        if found is None:
            zones.append(target.build_zone(rule, values, scale, tilt))
        else:
            base, tmap = found
            zone = carry_zone(base.character.build_zone(rule, base.values), tmap)
            zones.append(scaled_zone(zone, scale, tilt))
    return zones


def placed_mirrored_centres(
    expr: Expression,
    library: Library,
    target: Character,
    values: dict,
    options: CloneOptions | None = None,
) -> np.ndarray:
    """:func:`app.model.cloning.symmetry.mirrored_centres` placed as :func:`place_zones`
    places the zones: with the map, each mirrored centre is evaluated on the library's base
    and carried, so it is compared with carried centres."""
    found = _map_for(expr, library, target, options)
    if found is None:
        return mirrored_centres(expr, target, values)
    base, tmap = found
    catalog = catalog_of(target)
    out = np.full((len(expr.zones), 3), np.nan)
    for i, rule in enumerate(expr.zones):
        try:
            out[i] = tmap.apply(
                base.character.resolve_point(mirror_ref(rule.centre, catalog), base.values)
            )
        except (InputError, KeyError):
            pass
    return out


def _map_for(expr: Expression, library: Library, target: Character, options):
    """:func:`landmark_map` for one expression: ``None`` (its rules) for an expression that
    was never recorded (the library's base landmarks say where its recorded expressions
    were authored, not a new rule's), or whose zones use a landmark that base lacks."""
    if not expr.proportions:
        return None
    found = landmark_map(library, target, options)
    if found is not None and not all(found[0].character.has(c) for c in _codes(expr)):
        return None
    return found


def _codes(expr: Expression) -> set[str]:
    """The landmarks an expression's zone geometry needs (restrictions are the target's)."""
    out: set[str] = set()
    for z in expr.zones:
        out |= set(z.centre.landmarks)
        if z.direction is not None and z.direction.landmark:
            out.add(z.direction.landmark)
        if z.pivot is not None:
            out |= set(z.pivot.landmarks)
    return out
