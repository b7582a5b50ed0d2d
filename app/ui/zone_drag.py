"""What dragging a zone's handle does to its rule: plain functions, no Qt, no VTK.

A zone has up to four handles on the base (:func:`handle_points`):

- ``centre``: the zone's start centre. Dropped on the surface, the centre becomes the
  nearest landmark, snapped onto it when the drop is within :data:`SNAP_IOD` of it, else with
  the offset from it in the face frame (in the rule's own offset unit).
- ``tip``: the end of a line motion's arrow. Its direction becomes a face-frame vector, its
  amount the arrow's length, as a factor of the amount's own measure (the rule keeps its
  form: ``factor × measure`` with the same measure).
- ``ring``: a point on the zone's boundary along the face frame's ``x`` axis. Its distance
  from the centre is the radius (the factor of the radius's measure changes).
- ``arc``: on the ray from an arc's pivot through the arc's end, a little beyond it (a
  lever, so it stays apart from the centre's handle). The angle about the arc's axis from
  the start centre to the handle (seen along the axis) is the arc's angle.

Each function returns a new :class:`~app.model.rules.ZoneRule`; the caller validates and
pushes it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from app.model.rules import Direction, PointRef, Scaled, ZoneRule

#: A centre dropped within this many inter-ocular distances of a landmark snaps onto it.
SNAP_IOD = 0.04
#: How far beyond the arc's end its handle sits, along the ray from the pivot (iod).
ARC_LEVER = 0.3
#: Decimals kept in the values a drag writes (the rule stays readable in the form).
DECIMALS = 4


def _r(v: float) -> float:
    return float(round(float(v), DECIMALS)) + 0.0  # no "-0"


def handle_points(char, values, rule: ZoneRule) -> dict[str, np.ndarray]:
    """Where each handle of ``rule`` sits on ``char`` (``values``: its neutral measures):
    ``centre``, ``ring``, and ``tip`` (line motion) or ``arc`` (arc motion)."""
    zone = char.build_zone(rule, values)
    frame = char.frame
    c = np.asarray(zone.center, dtype=np.float64)
    stretch = 1.0 if rule.shape is None else float(rule.shape[0])
    radius = rule.radius.factor * values[rule.radius.measure]
    out = {"centre": c, "ring": c + frame.axes[0] * radius * stretch}
    end = np.asarray(zone.path(24 if rule.motion == "arc" else 1)[-1], dtype=np.float64)
    if rule.motion == "arc":
        # on the ray from the pivot through the arc's end, ARC_LEVER iod beyond it: at the
        # same angle (what the handle sets) but apart from the centre's handle however
        # small the angle
        pivot = np.asarray(zone.pivot, dtype=np.float64)
        ray = end - pivot
        length = float(np.linalg.norm(ray))
        if length > 0:
            end = end + ray / length * ARC_LEVER * frame.scale
        out["arc"] = end
    else:
        out["tip"] = end
    return out


def nearest_landmark(char, point: np.ndarray) -> tuple[str, float]:
    """The landmark of ``char`` closest to ``point`` and its distance."""
    codes = list(char.landmarks)
    pts = np.array([char.point(c) for c in codes])
    d = np.linalg.norm(pts - np.asarray(point), axis=1)
    k = int(np.argmin(d))
    return codes[k], float(d[k])


def centre_ref(char, values, point: np.ndarray, unit: str = "iod") -> PointRef:
    """The centre rule for a point: the nearest landmark, snapped onto it within
    :data:`SNAP_IOD`, else with its face-frame offset in ``unit``."""
    code, dist = nearest_landmark(char, point)
    if dist <= SNAP_IOD * char.frame.scale:
        return PointRef((code,))
    local = char.frame.to_frame(np.asarray(point) - char.point(code)) / values[unit]
    return PointRef((code,), tuple(_r(v) for v in local), unit)


def centre_moved(char, values, rule: ZoneRule, point: np.ndarray) -> ZoneRule:
    """``rule`` with its centre at ``point`` (on the neutral surface)."""
    return replace(rule, centre=centre_ref(char, values, point, rule.centre.offset_unit))


def tip_moved(char, values, rule: ZoneRule, point: np.ndarray) -> ZoneRule:
    """``rule`` (a line motion) whose arrow ends at ``point``."""
    if rule.motion != "line":
        raise ValueError(f"zone {rule.id!r} moves on an arc: it has no arrow tip")
    c = char.resolve_point(rule.centre, values)
    v = np.asarray(point, dtype=np.float64) - c
    length = float(np.linalg.norm(v))
    if length < 1e-9 * char.frame.scale:
        return rule
    local = char.frame.to_frame(v / length)
    measure = rule.amount.measure if rule.amount is not None else "iod"
    return replace(
        rule,
        direction=Direction("frame", tuple(_r(x) for x in local)),
        amount=Scaled(_r(length / values[measure]), measure),
    )


def ring_moved(char, values, rule: ZoneRule, point: np.ndarray) -> ZoneRule:
    """``rule`` whose boundary (along the frame's ``x``) passes through ``point``: the
    radius's factor changes, its measure stays."""
    c = char.resolve_point(rule.centre, values)
    stretch = 1.0 if rule.shape is None else float(rule.shape[0])
    radius = float(np.linalg.norm(np.asarray(point) - c)) / stretch
    factor = _r(radius / values[rule.radius.measure])
    if factor <= 0:
        return rule
    return replace(rule, radius=Scaled(factor, rule.radius.measure))


def arc_moved(char, values, rule: ZoneRule, point: np.ndarray) -> ZoneRule:
    """``rule`` (an arc motion) whose centre ends at ``point`` seen along the arc's axis:
    the signed angle from the start centre to it about the axis through the pivot."""
    if rule.motion != "arc":
        raise ValueError(f"zone {rule.id!r} moves on a line: it has no arc")
    zone = char.build_zone(rule, values)
    pivot = np.asarray(zone.pivot, dtype=np.float64)
    axis = char.frame.to_model(rule.axis)
    axis = axis / np.linalg.norm(axis)
    a = np.asarray(zone.center) - pivot
    b = np.asarray(point) - pivot
    a -= axis * (a @ axis)
    b -= axis * (b @ axis)
    if np.linalg.norm(a) < 1e-12 or np.linalg.norm(b) < 1e-12:
        return rule
    angle = np.degrees(np.arctan2(np.cross(a, b) @ axis, a @ b))
    # the zone's own sign convention: compare with where the rule's angle puts the end
    probe = replace(rule, angle_deg=1.0)
    end = np.asarray(char.build_zone(probe, values).path(1)[-1]) - pivot
    end -= axis * (end @ axis)
    if np.cross(a, end) @ axis < 0:
        angle = -angle
    return replace(rule, angle_deg=_r(angle))


MOVES = {"centre": centre_moved, "tip": tip_moved, "ring": ring_moved, "arc": arc_moved}
