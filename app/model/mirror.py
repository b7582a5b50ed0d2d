"""Mirror images of zones and expressions through the face's symmetry plane.

The face frame's ``x`` runs across the face, so the mirror image of a rule is the rule with
every landmark swapped for its catalog partner (:func:`~app.model.cloning.symmetry.mirror_code`),
the ``x`` of every face-frame vector negated, and every measure it scales by replaced with the
measure that plays the same part on the other side. Names follow: ``eyeBlinkLeft`` becomes
``eyeBlinkRight``, ``corner_r`` becomes ``corner_l``.

On a base that is its own mirror image, a mirrored expression moves the base into the mirror
image of what the original does (the tests check it vertex by vertex). Its proportions are the
original's, moved to the partner measures; on a base that is not quite symmetric, record the
mirrored expression on the base again for exact ones.

Pure model code: no Qt, no VTK.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

from app.deform.measures import is_length
from app.model.cloning.symmetry import catalog_of, mirror_code, mirror_ref
from app.model.library import Library
from app.model.rules import (
    Direction,
    Expression,
    MeasureDef,
    PointRef,
    Restriction,
    Scaled,
    ZoneRule,
)

# camelCase / capitalised words (eyeBlinkLeft, "Left"), not followed by a lower-case letter.
_CAPITAL = re.compile(r"(Left|Right|LEFT|RIGHT)(?![a-z])")
# lower-case words (``eye blink left``), not inside another word ("bright", "lefty").
_LOWER = re.compile(r"(?<![A-Za-z])(left|right)(?![a-z])")
# side suffixes or infixes after ``_`` or ``.`` (``ch_r``, ``brow_up_l``, Blender's ``.L``).
_SUFFIX = re.compile(r"(?<=[_.])([lrLR])(?![A-Za-z0-9])")

_SWAP = {
    "Left": "Right",
    "Right": "Left",
    "LEFT": "RIGHT",
    "RIGHT": "LEFT",
    "left": "right",
    "right": "left",
    "l": "r",
    "r": "l",
    "L": "R",
    "R": "L",
}


def mirror_name(text: str) -> str:
    """``text`` with its sides swapped: Left <-> Right (any case, camelCase too) and the
    ``_l`` / ``_r`` (or ``.L`` / ``.R``) suffixes; text without a side comes back as it is."""
    for pattern in (_CAPITAL, _LOWER, _SUFFIX):
        text = pattern.sub(lambda m: "\0" + _SWAP[m.group(1)] + "\0", text)
    return text.replace("\0", "")


def _mirror_vector(v: tuple[float, float, float]) -> tuple[float, float, float]:
    return (-v[0], v[1], v[2])


def _mirror_axis(axis):
    """A rotation axis under the reflection ``x -> -x``: a rotation by an angle about ``a``
    becomes the rotation by the same angle about ``-R a`` (an axis is a pseudovector), so the
    mirror image of a turn to the left is the same turn to the right."""
    return (axis[0], -axis[1], -axis[2])


class _MeasureMirror:
    """Which library measure plays a measure's part on the other side.

    For a measure on landmarks ``L`` the partner is a library measure of the same kind and
    axis on the mirrored landmarks ``L'`` (or ``L'`` reversed). On the mirror image of a
    configuration its value relates to the original's by a ``sign``: lengths ``v' = sign v``
    (an axial measure along ``x``, or reversed, flips), angles ``v' = v`` or ``pi - v``
    (``sign = -1``; an axis angle to ``x``, or reversed, flips). A measure without a partner
    in the library gets a new one (``new``), defined so that its sign is ``+1``.
    """

    def __init__(self, library: Library, catalog):
        self.library = library
        self.catalog = catalog
        self.by_key = {(m.kind, m.axis, m.landmarks): m for m in library.measures}
        self.names = {m.name for m in library.measures}
        self.new: dict[str, MeasureDef] = {}
        self.source: dict[str, str] = {}  # new measure -> the measure it mirrors
        self._cache: dict[tuple[str, bool], tuple[str, int]] = {}

    @staticmethod
    def _sign(kind: str, axis: str | None, reversed_: bool) -> int:
        if kind in ("axial", "axis_angle"):
            return -1 if (axis == "x") != reversed_ else 1
        return 1

    def existing(self, name: str) -> tuple[str, int] | None:
        """The partner if the library (or this mirror) already has one, else ``None``."""
        m = self.library.measure(name) if name not in self.new else self.new[name]
        mirrored = tuple(mirror_code(c, self.catalog) for c in m.landmarks)
        for rev, lms in ((False, mirrored), (True, mirrored[::-1])):
            other = self.by_key.get((m.kind, m.axis, lms))
            if other is not None:
                return other.name, self._sign(m.kind, m.axis, rev)
        return None

    def partner(self, name: str, exact: bool = False) -> tuple[str, int]:
        """``(partner name, sign)``; ``exact`` asks for a partner of sign ``+1`` when the
        measure is an angle (a scale cannot turn ``v`` into ``pi - v``)."""
        if name == "iod":
            return name, 1
        key = (name, exact)
        if key not in self._cache:
            self._cache[key] = self._find(name, exact)
        return self._cache[key]

    def _find(self, name: str, exact: bool) -> tuple[str, int]:
        m = self.library.measure(name) if name not in self.new else self.new[name]
        mirrored = tuple(mirror_code(c, self.catalog) for c in m.landmarks)
        found = []
        for rev, lms in ((False, mirrored), (True, mirrored[::-1])):
            other = self.by_key.get((m.kind, m.axis, lms))
            if other is not None:
                found.append((other.name, self._sign(m.kind, m.axis, rev)))
        found.sort(key=lambda f: -f[1])  # a partner of sign +1 first
        if found and (found[0][1] == 1 or is_length(m.kind) or not exact):
            return found[0]
        # None in the library: a new one, ordered so that its sign is +1.
        rev = self._sign(m.kind, m.axis, False) == -1
        lms = mirrored[::-1] if rev else mirrored
        new_name = mirror_name(m.name)
        if new_name in self.names or new_name in self.new:
            new_name = f"{m.name}_mirrored"
        k = 2
        while new_name in self.names or new_name in self.new:
            new_name = f"{m.name}_mirrored{k}"
            k += 1
        nm = MeasureDef(new_name, m.kind, lms, m.axis, mirror_name(m.description))
        self.new[new_name] = nm
        self.source[new_name] = m.name
        self.by_key[(nm.kind, nm.axis, nm.landmarks)] = nm
        return new_name, 1

    def scaled(self, s: Scaled) -> Scaled:
        name, sign = self.partner(s.measure, exact=True)
        kind = "distance" if name == "iod" else self._kind(name)
        return Scaled(s.factor * sign if is_length(kind) else s.factor, name)

    def unit(self, unit: str) -> tuple[str, int]:
        name, sign = self.partner(unit, exact=True)
        return name, sign

    def _kind(self, name: str) -> str:
        return self.new[name].kind if name in self.new else self.library.measure(name).kind


def _mirror_point(ref: PointRef, catalog, measures: _MeasureMirror) -> PointRef:
    out = mirror_ref(ref, catalog)
    unit, sign = measures.unit(ref.offset_unit)
    if unit == ref.offset_unit and sign == 1:
        return out
    x, y, z = out.offset
    return PointRef(out.landmarks, (sign * x, sign * y, sign * z), unit)


def _mirror_direction(d: Direction | None, catalog) -> Direction | None:
    if d is None:
        return None
    if d.kind == "frame" and d.vector is not None:
        return Direction("frame", _mirror_vector(d.vector))
    return Direction(d.kind, landmark=mirror_code(d.landmark or "", catalog))


def _mirror_restriction(
    res: Restriction | None, catalog, measures: _MeasureMirror
) -> Restriction | None:
    # A plane restriction keeps the side named along the face frame's y, which a reflection
    # across x leaves alone; a surface restriction's sides are its landmarks.
    if res is None:
        return None
    return replace(
        res,
        landmarks=tuple(mirror_code(c, catalog) for c in res.landmarks),
        within=None if res.within is None else measures.scaled(res.within),
        centre=None if res.centre is None else _mirror_point(res.centre, catalog, measures),
    )


def _zone(rule: ZoneRule, catalog, measures: _MeasureMirror) -> ZoneRule:
    return replace(
        rule,
        id=mirror_name(rule.id),
        centre=_mirror_point(rule.centre, catalog, measures),
        radius=measures.scaled(rule.radius),
        direction=_mirror_direction(rule.direction, catalog),
        amount=None if rule.amount is None else measures.scaled(rule.amount),
        pivot=None if rule.pivot is None else _mirror_point(rule.pivot, catalog, measures),
        axis=None if rule.axis is None else _mirror_axis(rule.axis),
        restriction=_mirror_restriction(rule.restriction, catalog, measures),
    )


def mirror_zone(rule: ZoneRule, library: Library, catalog=None) -> ZoneRule:
    """The mirror image of one zone rule.

    Its landmarks are swapped for their partners, face-frame vectors reflected (``x``
    negated; an arc's axis as a pseudovector), the measures it scales by replaced by their
    mirror partners in ``library`` (a scale's factor negated where the partner's value is),
    and its id's side swapped. A partner measure the library lacks is an error here; use
    :func:`mirror_expression`, which adds it.
    """
    catalog = catalog or catalog_of()
    measures = _MeasureMirror(library, catalog)
    out = _zone(rule, catalog, measures)
    if measures.new:
        raise KeyError(
            f"zone {rule.id!r}: no mirror partner in the library for the measures "
            f"{', '.join(measures.source.values())}"
        )
    return out


@dataclass(frozen=True)
class Mirrored:
    """An expression's mirror image and the measures the library needs for it.

    ``measures`` are partners the library did not have (e.g. ``brow_height_l`` for a library
    with only ``brow_height_r``); ``base_neutral`` their neutral values on the library's base,
    taken from the original measures (a symmetric base has the same value on both sides).
    """

    expression: Expression
    measures: tuple[MeasureDef, ...] = ()
    base_neutral: dict | None = None

    def library(self, library: Library) -> Library:
        """``library`` with the new measures added and the mirrored expression in it
        (replacing an expression of the same name)."""
        lib = library
        if self.measures:
            neutral = dict(lib.base_neutral)
            neutral.update(self.base_neutral or {})
            lib = replace(
                lib,
                measures=lib.measures + self.measures,
                base_neutral=neutral if lib.base_neutral else lib.base_neutral,
            )
        return lib.with_expression(self.expression)


def mirror_expression(
    expr: Expression, library: Library, catalog=None, name: str | None = None
) -> Mirrored:
    """The mirror image of a whole expression (Left -> Right and Right -> Left).

    Every zone is mirrored (:func:`mirror_zone`); the name, the description and the zone ids
    have their sides swapped (``name`` overrides the new name; a name without a side gets
    `` mirrored``); the recorded proportions, ``reached`` and ``held`` move to the partner
    measures (an angle that becomes ``pi - v`` has its difference negated). Mirroring twice
    gives the original back.
    """
    catalog = catalog or catalog_of()
    measures = _MeasureMirror(library, catalog)
    zones = tuple(_zone(z, catalog, measures) for z in expr.zones)
    # The measures the expression must reach or hold get a partner, new if need be; any
    # other proportion moves to a partner the library has, or is dropped (nothing asks it).
    reached = tuple(measures.partner(m)[0] for m in expr.reached)
    held = tuple(measures.partner(m)[0] for m in expr.held)
    props = {}
    for m, p in expr.proportions.items():
        found = measures.existing(m)
        if found is None:
            continue
        partner, sign = found
        props[partner] = p if is_length(measures._kind(partner)) or sign == 1 else -p

    new_name = name or mirror_name(expr.name)
    if new_name == expr.name and name is None:
        new_name = f"{expr.name} mirrored"
    out = replace(
        expr,
        name=new_name,
        zones=zones,
        description=mirror_name(expr.description),
        proportions=props,
        reached=reached,
        held=held,
    )
    neutral = {
        new: library.base_neutral[src]
        for new, src in measures.source.items()
        if src in library.base_neutral
    }
    return Mirrored(out, tuple(measures.new.values()), neutral)
