"""The five measure kinds of the paper (Sec. III, Fig. 3) and proportions (DESIGN section 3).

All functions take positions as arrays; axes are unit vectors in model coordinates (take them
from the model's neutral face frame).
"""

from __future__ import annotations

import numpy as np

from app.deform import geodesic
from app.deform._checks import as_points

KINDS = ("distance", "axial", "tangential", "axis_angle", "angle")
LENGTH_KINDS = ("distance", "axial", "tangential")
ARITY = {"distance": 2, "axial": 2, "tangential": 2, "axis_angle": 2, "angle": 3}
NEEDS_AXIS = ("axial", "axis_angle")


def distance(a, b) -> float:
    """Euclidean distance ``|b - a|``."""
    return float(np.linalg.norm(np.asarray(b, float) - np.asarray(a, float)))


def axial(a, b, axis) -> float:
    """Signed component of ``b - a`` along the unit ``axis``."""
    return float(np.dot(np.asarray(b, float) - np.asarray(a, float), axis))


def polyline_length(points) -> float:
    """Length of a polyline ``(k >= 2, 3)``: the tangential measure of a surface path."""
    p = as_points(points, "polyline")
    if len(p) < 2:
        raise ValueError(f"a polyline needs at least 2 points, got {len(p)}")
    return geodesic.polyline_length(p)


def _angle_between(u, v) -> float:
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu == 0.0 or nv == 0.0:
        raise ValueError("an angle is undefined for a zero-length vector")
    # atan2 of cross and dot stays accurate near 0 and pi, unlike arccos.
    return float(np.arctan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v)))


def axis_angle(a, b, axis) -> float:
    """Angle (radians, in [0, pi]) between ``b - a`` and the unit ``axis``."""
    return _angle_between(np.asarray(b, float) - np.asarray(a, float), np.asarray(axis, float))


def angle(a, b, c) -> float:
    """Angle (radians, in [0, pi]) at ``b`` between ``a - b`` and ``c - b``."""
    b = np.asarray(b, float)
    return _angle_between(np.asarray(a, float) - b, np.asarray(c, float) - b)


def is_length(kind: str) -> bool:
    if kind not in KINDS:
        raise ValueError(f"unknown measure kind {kind!r}; expected one of {KINDS}")
    return kind in LENGTH_KINDS


class MeasureRefused(ValueError):
    """A measure that cannot give a proportion (its neutral length is about zero)."""


def check_proportionable(
    kind: str, neutral: float, scale: float, name: str = "measure", rel_tol: float = 1e-3
) -> None:
    """Refuse a length measure whose neutral value is below ``rel_tol * scale``."""
    if is_length(kind) and abs(neutral) < rel_tol * scale:
        raise MeasureRefused(
            f"measure {name!r}: its neutral length {neutral:.3g} is about zero (less than "
            f"{rel_tol:g} of the face scale {scale:.3g}), so a proportion of it is meaningless"
        )


def proportion(
    kind: str, neutral: float, value: float, scale: float, name: str = "measure"
) -> float:
    """Expression value relative to neutral: a ratio for lengths, a difference for angles."""
    check_proportionable(kind, neutral, scale, name)
    if is_length(kind):
        return float(value / neutral)
    return float(value - neutral)


def apply_proportion(kind: str, neutral: float, prop: float) -> float:
    """The expression value a proportion asks for on a model with this neutral value."""
    return float(neutral * prop) if is_length(kind) else float(neutral + prop)
