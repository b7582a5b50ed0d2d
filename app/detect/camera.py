"""A pinhole camera, as VTK sets one up, and the maths of going from pixels back to 3D.

The off-screen renderer (:mod:`app.render.detection`) is told a :class:`Camera` and hands back
an image; everything here is pure numpy so it can be tested without rendering.

Pixel coordinates are continuous: ``u`` grows to the right from the left edge, ``v`` down from
the top edge, so pixel ``(row i, column j)`` covers ``[j, j + 1) x [i, i + 1)`` and MediaPipe's
normalised ``(x, y)`` is ``(u / width, v / height)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if not np.isfinite(v).all() or n == 0:
        raise ValueError(f"expected a finite non-zero vector, got {v.tolist()}")
    return v / n


@dataclass(frozen=True)
class Camera:
    """A perspective camera.

    Parameters
    ----------
    position : (3,) float
        The eye.
    focal_point : (3,) float
        The point looked at (centre of the image).
    view_up : (3,) float
        Up in the image (made orthogonal to the viewing direction).
    view_angle : float
        Vertical field of view in degrees (VTK's ``ViewAngle``).
    width, height : int
        Image size in pixels.
    """

    position: np.ndarray
    focal_point: np.ndarray
    view_up: np.ndarray
    view_angle: float
    width: int
    height: int

    @staticmethod
    def look_at(
        target, direction, up, distance: float, view_angle: float = 30.0, size: int = 384
    ) -> Camera:
        """A camera ``distance`` away from ``target`` along ``direction`` (pointing at the eye).

        ``up`` is projected onto the image plane; it must not be parallel to ``direction``.
        """
        d = _unit(direction)
        u = np.asarray(up, dtype=np.float64)
        u = u - (u @ d) * d
        u = _unit(u)
        t = np.asarray(target, dtype=np.float64)
        return Camera(t + distance * d, t, u, float(view_angle), int(size), int(size))

    # -- frame ---------------------------------------------------------------------------------
    @property
    def forward(self) -> np.ndarray:
        return _unit(np.asarray(self.focal_point) - np.asarray(self.position))

    @property
    def up(self) -> np.ndarray:
        f = self.forward
        u = np.asarray(self.view_up, dtype=np.float64)
        return _unit(u - (u @ f) * f)

    @property
    def right(self) -> np.ndarray:
        return np.cross(self.forward, self.up)

    @property
    def focal_pixels(self) -> float:
        """Focal length in pixels (from the vertical field of view)."""
        return 0.5 * self.height / np.tan(np.radians(self.view_angle) / 2.0)

    def rolled(self, degrees: float) -> Camera:
        """The same camera turned about its viewing axis (the image turns the other way)."""
        a = np.radians(degrees)
        up = np.cos(a) * self.up + np.sin(a) * self.right
        return Camera(self.position, self.focal_point, up, self.view_angle, self.width, self.height)

    # -- mapping -------------------------------------------------------------------------------
    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(n, 2)`` (u, v) and depths ``(n,)`` (distance along the viewing axis)."""
        p = np.asarray(points, dtype=np.float64) - np.asarray(self.position)
        z = p @ self.forward
        f = self.focal_pixels
        x = p @ self.right
        y = p @ self.up
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.width / 2.0 + f * x / z
            v = self.height / 2.0 - f * y / z
        return np.column_stack([u, v]), z

    def rays(self, pixels) -> np.ndarray:
        """Unit ray directions ``(n, 3)`` through pixels ``(n, 2)`` (from :attr:`position`)."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        f = self.focal_pixels
        x = (px[:, 0] - self.width / 2.0) / f
        y = (self.height / 2.0 - px[:, 1]) / f
        d = self.forward + x[:, None] * self.right + y[:, None] * self.up
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def unproject(self, pixels, depth) -> np.ndarray:
        """3D points ``(n, 3)`` at pixels ``(n, 2)`` and depths ``(n,)`` along the view axis."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        z = np.asarray(depth, dtype=np.float64).reshape(-1)
        f = self.focal_pixels
        x = (px[:, 0] - self.width / 2.0) / f * z
        y = (self.height / 2.0 - px[:, 1]) / f * z
        return (
            np.asarray(self.position)
            + z[:, None] * self.forward
            + x[:, None] * self.right
            + y[:, None] * self.up
        )


def rotate_image(image: np.ndarray, quarter_turns: int) -> np.ndarray:
    """The image turned counter-clockwise by ``quarter_turns`` x 90 degrees (a contiguous copy)."""
    return np.ascontiguousarray(np.rot90(image, quarter_turns % 4))


def unrotate_pixels(pixels, quarter_turns: int, width: int, height: int) -> np.ndarray:
    """Map continuous pixels found in :func:`rotate_image`'s output back to the original image.

    Parameters
    ----------
    pixels : (n, 2) float
        ``(u, v)`` in the rotated image.
    quarter_turns : int
    width, height : int
        Size of the *original* image.
    """
    p = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    u, v = p[:, 0], p[:, 1]
    k = quarter_turns % 4
    if k == 0:
        return np.column_stack([u, v])
    if k == 1:  # rot90 CCW: new[r, c] = old[c, W - 1 - r]; rotated image is H wide, W tall
        return np.column_stack([width - v, u])
    if k == 2:
        return np.column_stack([width - u, height - v])
    return np.column_stack([v, height - u])
