"""How far the cloning solve may move a zone: no farther than the feature it belongs to allows.

The solve scales each zone's amount (or arc angle) to reach the stored proportions, within
``CloneOptions.scale_bounds``. On a target far from the base (a goat's long head, a cartoon's
tiny mouth) a scale within those bounds can still carry the chin down through the neck. So each
zone also gets a reach on the target: how far its centre may travel (:func:`centre_travel`),
a stated fraction of the target's own measure of the feature the zone is centred on
(DESIGN-DECISIONS, "How far a zone may travel"):

* the mouth, the jaw and the cheeks: at most the lower face's height (``lower_face_height``);
* an eye, its lids and its brow: at most that eye's width (``eye_width_r`` / ``_l``);
* the nose: at most half its width (``nose_width``).

On the bundled bases the largest zone travels are 0.69 of the lower face (ARKit's
``mouthClose``, the ICT ``jawOpen`` 0.66), 0.48 of an eye's width (``surprise``) and 0.23 of the
nose's (``pucker``), so every bundled expression keeps at least 1.4x headroom on a target of
the base's shape. A zone centred on a landmark of no listed feature, or on a target whose
library lacks the measure, has no reach (only the scale bounds).
"""

from __future__ import annotations

import math

import numpy as np

from app.core.errors import InputError
from app.deform.warp import Zone
from app.model.rules import Expression

# The measure of each feature, as a share of which a zone there may travel.
FEATURE_REACH = {"lower_face_height": 1.0, "eye_width": 1.0, "nose_width": 0.5}

# Landmark code (without its side suffix) -> the feature it belongs to.
LANDMARK_FEATURE = {
    **dict.fromkeys(
        ("ch", "ls", "li", "sto", "cph", "lsl", "lil", "pg", "gn", "go", "sl"),
        "lower_face_height",
    ),
    **dict.fromkeys(("zy", "chk", "t", "ft", "tr"), "lower_face_height"),
    **dict.fromkeys(("en", "ex", "ps", "pi", "or", "os", "brl", "brm", "g", "sci"), "eye_width"),
    **dict.fromkeys(("prn", "al", "ac", "sn", "sbal", "n"), "nose_width"),
}


def feature_measure(code: str) -> str | None:
    """The measure of the feature landmark ``code`` belongs to (``None``: no feature)."""
    stem, _, side = code.partition("_")
    feature = LANDMARK_FEATURE.get(stem)
    if feature == "eye_width":
        return f"eye_width_{side or 'r'}"
    return feature


def zone_reach(code: str, values) -> float:
    """The largest travel a zone centred on landmark ``code`` may have on the target whose
    neutral measures are ``values`` (``inf`` when there is no feature or no measure)."""
    name = feature_measure(code)
    if name is None:
        return math.inf
    try:
        size = float(values[name])
    except (KeyError, InputError):
        return math.inf
    if not (np.isfinite(size) and size > 0):
        return math.inf
    return FEATURE_REACH[name.removesuffix("_r").removesuffix("_l")] * size


def centre_travel(zone: Zone) -> float:
    """How far a zone's centre travels: ``|v|`` for a line, ``|angle| rho`` for an arc about
    an axis ``rho`` from the centre."""
    if zone.motion == "line":
        return float(np.linalg.norm(zone.translation))
    assert zone.pivot is not None and zone.axis is not None
    axis = np.asarray(zone.axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    rel = zone.center - zone.pivot
    return abs(zone.angle) * float(np.linalg.norm(rel - np.dot(rel, axis) * axis))


def scale_limits(expr: Expression, zones: list[Zone], values) -> np.ndarray:
    """Per zone, the largest scale of its placed amount that keeps its travel within its
    reach (``inf`` where nothing limits it)."""
    out = np.full(len(zones), np.inf)
    for i, (rule, zone) in enumerate(zip(expr.zones, zones, strict=True)):
        if not rule.centre.landmarks:
            continue
        reach = zone_reach(rule.centre.landmarks[0], values)
        travel = centre_travel(zone)
        if np.isfinite(reach) and travel > 0:
            out[i] = reach / travel
    return out
