"""Expression thumbnails, rendered off-screen with the contact-sheet renderer."""

from __future__ import annotations

import numpy as np
from PySide6.QtGui import QImage, QPixmap

from app.model.character import Character
from app.render.sheets import Renderer, face_camera


def to_pixmap(rgb: np.ndarray) -> QPixmap:
    """An ``(h, w, 3|4)`` uint8 image as a QPixmap (copied)."""
    img = np.ascontiguousarray(rgb[:, :, :3])
    h, w, _ = img.shape
    q = QImage(img.data, w, h, 3 * w, QImage.Format.Format_RGB888)
    return QPixmap.fromImage(q.copy())


class ThumbnailRenderer:
    """One off-screen plotter per mesh, reused for every thumbnail of that mesh."""

    def __init__(self, size: int = 88):
        self.size = size
        self._renderer: Renderer | None = None
        self._mesh_id = None

    def render(self, char: Character, vertices: np.ndarray) -> QPixmap:
        """A front view of ``char``'s mesh with the given vertex positions."""
        if self._renderer is None or self._mesh_id != id(char.mesh):
            self.close()
            self._renderer = Renderer(char, self.size)
            self._mesh_id = id(char.mesh)
        else:
            self._renderer.plotter.camera_position = face_camera(char)
        return to_pixmap(self._renderer.image(vertices))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
