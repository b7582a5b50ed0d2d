"""The face frame: a coordinate frame built from landmarks (DESIGN section 2).

Origin between the eyes, ``x`` from the subject's right outer eye corner to the left one, ``y``
up (from a lower midline landmark towards the nasion, made orthogonal to ``x``), ``z = x × y``
out of the face. Rules are written in this frame, so they apply to a model with any position,
orientation and size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}


class DegenerateFrameError(ValueError):
    """The landmarks do not span a frame; ``codes`` names the landmarks at fault."""

    def __init__(self, message: str, codes: tuple[str, ...]):
        self.codes = codes
        super().__init__(message)


@dataclass(frozen=True)
class FaceFrame:
    """An orthonormal frame.

    Attributes
    ----------
    origin : (3,) float
    axes : (3, 3) float
        Rows are the unit ``x``, ``y``, ``z`` axes in model coordinates.
    scale : float
        The inter-ocular distance ``|ex_l - ex_r|``, the natural length unit of the face.
    """

    origin: np.ndarray
    axes: np.ndarray
    scale: float

    def axis(self, name: str) -> np.ndarray:
        """The unit axis ``"x"``, ``"y"`` or ``"z"`` in model coordinates."""
        try:
            return self.axes[AXES[name]]
        except KeyError:
            raise ValueError(f"unknown face-frame axis {name!r}; expected x, y or z") from None

    def to_model(self, vector) -> np.ndarray:
        """A direction given in the frame, ``(3,)`` or ``(k, 3)``, in model coordinates."""
        return np.asarray(vector, dtype=np.float64) @ self.axes

    def to_frame(self, vector) -> np.ndarray:
        """A model-space direction, ``(3,)`` or ``(k, 3)``, in frame coordinates."""
        return np.asarray(vector, dtype=np.float64) @ self.axes.T

    def point_to_model(self, local) -> np.ndarray:
        """A point in frame coordinates to model coordinates."""
        return self.origin + self.to_model(local)

    def point_to_frame(self, points) -> np.ndarray:
        """Model points ``(3,)`` or ``(k, 3)`` to frame coordinates."""
        return self.to_frame(np.asarray(points, dtype=np.float64) - self.origin)


def face_frame(
    ex_r, ex_l, lower, upper, names=("ex_r", "ex_l", "sn", "n"), rel_tol: float = 1e-3
) -> FaceFrame:
    """Build the face frame from four landmark positions.

    Parameters
    ----------
    ex_r, ex_l : (3,) float
        Outer eye corners, subject's right and left.
    lower, upper : (3,) float
        A lower midline landmark (``sn`` or ``gn``) and the nasion ``n``: ``y`` points from
        ``lower`` to ``upper``.
    names : tuple of 4 str
        The landmark codes, used in the error message.
    rel_tol : float
        Lengths below ``rel_tol`` times the face size count as zero.

    Raises
    ------
    DegenerateFrameError
        When the eye corners coincide, or the vertical is (nearly) parallel to the eye line.
    """
    pts = np.asarray([ex_r, ex_l, lower, upper], dtype=np.float64)
    if pts.shape != (4, 3) or not np.isfinite(pts).all():
        raise ValueError("face frame landmarks must be four finite 3-vectors")
    size = max(np.ptp(pts, axis=0).max(), np.finfo(float).tiny)
    x = pts[1] - pts[0]
    iod = float(np.linalg.norm(x))
    if iod <= rel_tol * size or iod == 0.0:
        raise DegenerateFrameError(
            f"degenerate face frame: {names[0]} and {names[1]} coincide", names[:2]
        )
    x /= iod
    up = pts[3] - pts[2]
    y = up - np.dot(up, x) * x
    ny = float(np.linalg.norm(y))
    if ny <= rel_tol * max(size, np.linalg.norm(up)) or ny == 0.0:
        raise DegenerateFrameError(
            f"degenerate face frame: {names[2]}-{names[3]} is parallel to {names[0]}-{names[1]} "
            f"(or {names[2]} and {names[3]} coincide)",
            names,
        )
    y /= ny
    z = np.cross(x, y)
    origin = 0.5 * (pts[0] + pts[1])
    return FaceFrame(origin=origin, axes=np.stack([x, y, z]), scale=iod)
