"""Fitted zones written as rules: landmark-relative centres, lengths in iod or feature units."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from app.core.errors import InputError
from app.deform import fit
from app.model.capture.candidates import SIDES
from app.model.capture.setup import CaptureSetup
from app.model.rules import Direction, PointRef, Scaled, ZoneRule


def _unique_ids(rules: list[ZoneRule]) -> list[ZoneRule]:
    """Number repeated zone ids (``extra_chk_l``, ``extra_chk_l_2``, ...)."""
    seen: dict[str, int] = {}
    out = []
    for r in rules:
        n = seen.get(r.id, 0) + 1
        seen[r.id] = n
        out.append(r if n == 1 else replace(r, id=f"{r.id}_{n}"))
    return out


#: Zone id prefixes (of :func:`candidate_rules`) -> the measure their lengths are written in:
#: a mouth a third as wide as the base's keeps its lip zones a third as large, where in iod
#: units they would cover the whole mouth and move it as one block (Suzanne: 69 -> 88 of 259
#: measure-expression pairs within tolerance, no more folds; the eyes stay in iod, the same
#: change there folded Suzanne's lids). A brow zone is written in its side's brow height
#: (``{s}``: the zone's side), on Suzanne 1.6 times the ICT face's in iod: her raised brows
#: no longer fold (12 folded triangles -> 0; reached pairs: the scan 176 -> 181, Suzanne 91 ->
#: 95).
FEATURE_UNITS = (
    (("lip_", "mouth_corner", "philtrum"), "mouth_width"),
    (("jaw_side", "jaw_arc", "jaw_lower", "chin"), "lower_face_height"),
    (("brow_",), "brow_height_{s}"),
    (("eyelid_",), "eye_width_{s}"),
)


#: Zone id prefixes whose direction the cloning solve may tilt (``ZoneRule.solve_direction``),
#: as in the default library: the mouth corners, whose way up and out differs most between
#: faces (the ICT library's reached pairs within tolerance: the scan 168 -> 176, Suzanne 88 ->
#: 91, the cat 95 -> 103; freeing the lips' and cheeks' zones too reached more, 187-192 on the
#: scan, but bent Suzanne's smile to one side).
FREE_DIRECTIONS = ("mouth_corner",)


def feature_unit(zone_id: str) -> str | None:
    """The measure :data:`FEATURE_UNITS` gives a zone id, or ``None`` (iod)."""
    for prefixes, measure in FEATURE_UNITS:
        if zone_id.startswith(prefixes):
            if "{s}" not in measure:
                return measure
            side = next((t for t in reversed(zone_id.split("_")) if t in SIDES), None)
            return measure.format(s=side) if side else None
    return None


def in_feature_units(rule: ZoneRule, values) -> ZoneRule:
    """``rule`` with its iod lengths (radius, amount, centre offset, restriction extent) written
    as factors of its feature's measure (:func:`feature_unit`), the same lengths on the base
    (``values``: the base's neutral measures). Unchanged when the zone has no feature unit or
    the library lacks its measure (or it is not positive on the base); pivots stay in iod (a
    jaw hinge is where the head's size puts it)."""
    measure = feature_unit(rule.id)
    if measure is None:
        return rule
    try:
        value = float(values[measure])
    except (InputError, KeyError):
        return rule
    if not np.isfinite(value) or value <= 1e-9 * float(values["iod"]):  # also a negative one
        return rule
    k = float(values["iod"]) / value

    def scaled(sc: Scaled | None) -> Scaled | None:
        if sc is None or sc.measure != "iod":
            return sc
        return Scaled(_round(sc.factor * k, 6), measure)

    def point(p: PointRef | None) -> PointRef | None:
        if p is None or p.offset_unit != "iod" or not any(p.offset):
            return p
        return replace(p, offset=tuple(_round(o * k) for o in p.offset), offset_unit=measure)

    res = rule.restriction
    if res is not None and res.within is not None:
        res = replace(res, within=scaled(res.within), centre=point(res.centre))
    return replace(
        rule,
        radius=scaled(rule.radius),
        amount=scaled(rule.amount),
        centre=point(rule.centre),
        restriction=res,
    )


def _round(v: float, digits: int = 5) -> float:
    return float(round(float(v), digits))


def _to_rule(setup: CaptureSetup, template: ZoneRule, p: np.ndarray) -> ZoneRule:
    """The rule of a fitted zone: template centre + offset, scaled radius, fitted motion."""
    frame = setup.base.frame
    iod = setup.iod
    off = frame.to_frame(p[fit.OFF]) / iod
    c = template.centre
    if c.offset_unit != "iod":
        raise InputError(f"candidate zone {template.id}: offsets must be in iod units")
    offset = tuple(_round(a + b) for a, b in zip(c.offset, off, strict=True))
    centre = PointRef(c.landmarks, offset, "iod")
    radius = Scaled(_round(template.radius.factor * np.exp(p[fit.RHO])), template.radius.measure)
    if template.motion == "arc":
        zs1 = fit.ZoneSet.from_zones([setup.base.build_zone(template, setup.values)])
        shift = frame.to_frame(p[1] * zs1.pivot_basis[0, 0] + p[2] * zs1.pivot_basis[0, 1])
        pv = template.pivot
        pivot = PointRef(
            pv.landmarks,
            tuple(_round(a + b / iod) for a, b in zip(pv.offset, shift, strict=True)),
            "iod",
        )
        return replace(
            template,
            centre=centre,
            radius=radius,
            pivot=pivot,
            angle_deg=_round(np.degrees(p[fit.ANGLE]), 4),
        )
    t = frame.to_frame(p[fit.T]) / iod
    amount = float(np.linalg.norm(t))
    direction = tuple(_round(v) for v in (t / amount if amount > 0 else np.array([0, 1.0, 0])))
    if not any(direction):
        direction = (0.0, 1.0, 0.0)
    return replace(
        template,
        centre=centre,
        radius=radius,
        direction=Direction("frame", direction),
        amount=Scaled(_round(amount, 6)),
    )
