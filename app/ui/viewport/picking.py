"""The picking adapter: a click in a viewport becomes ``(triangle, barycentric, point)``.

It never writes the model: the view hands the result to the controller, which pushes an
undoable command. The ray is intersected with the exact triangles (``vtkCellPicker`` with
zero tolerance and a static cell locator), then the barycentric weights of the hit inside
its triangle are computed here, so a landmark is stored at the surface point under the
cursor rather than at the nearest vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkStaticCellLocator
from vtkmodules.vtkRenderingCore import vtkCellPicker

from app.deform.geometry import closest_points_on_triangles


@dataclass(frozen=True, eq=False)
class PickResult:
    """Where a ray from the cursor first meets the displayed surface.

    Attributes
    ----------
    triangle : int
        Face index (the mesh's own numbering).
    barycentric : (3,) float
        Weights of the face's corners; non-negative, summing to 1.
    point : (3,) float
        The hit on the *displayed* surface (which may show an expression).
    display : (int, int)
        VTK display coordinates of the click (origin bottom left).
    """

    triangle: int
    barycentric: np.ndarray
    point: np.ndarray
    display: tuple[int, int]

    def on(self, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """The same surface point on another shape of the mesh (e.g. the neutral one)."""
        return self.barycentric @ np.asarray(vertices)[np.asarray(faces)[self.triangle]]


def barycentric_in_triangle(point: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Barycentric weights of the point of a triangle closest to ``point``.

    Parameters
    ----------
    point : (3,) float
    corners : (3, 3) float
        The triangle's corners (rows).

    Returns
    -------
    (3,) float
        Non-negative, summing to 1.
    """
    c = np.asarray(corners, dtype=np.float64)
    p = np.asarray(point, dtype=np.float64)[None, :]
    return closest_points_on_triangles(p, c[None, 0], c[None, 1], c[None, 2])[0]


class SurfacePicker:
    """Ray picks against one surface actor of one renderer."""

    def __init__(self, renderer):
        self._renderer = renderer
        self._picker = vtkCellPicker()
        self._picker.SetTolerance(0.0)
        self._picker.PickFromListOn()
        self._locator = vtkStaticCellLocator()
        self._actor = None
        self._dataset = None
        self._built_for = -1

    def set_surface(self, actor, dataset) -> None:
        """The actor to pick and its polydata (the locator is rebuilt lazily)."""
        self._picker.InitializePickList()
        self._picker.AddPickList(actor)
        self._picker.RemoveAllLocators()
        self._locator = vtkStaticCellLocator()
        self._locator.SetDataSet(dataset)
        self._picker.AddLocator(self._locator)
        self._actor = actor
        self._dataset = dataset
        self._built_for = -1

    def pick(self, x: int, y: int, vertices: np.ndarray, faces: np.ndarray) -> PickResult | None:
        """Pick at VTK display coordinates ``(x, y)``.

        ``vertices`` are the displayed positions, ``faces`` the triangles. ``None`` when the
        ray misses the surface.
        """
        if self._actor is None:
            return None
        mtime = self._dataset.GetPoints().GetMTime()
        if mtime != self._built_for:  # the shape changed (a preview): rebuild the locator
            self._locator.SetDataSet(self._dataset)
            self._locator.BuildLocator()
            self._built_for = mtime
        if not self._picker.Pick(float(x), float(y), 0.0, self._renderer):
            return None
        if self._picker.GetActor() is not self._actor:
            return None
        tri = int(self._picker.GetCellId())
        if tri < 0 or tri >= len(faces):
            return None
        hit = np.array(self._picker.GetPickPosition(), dtype=np.float64)
        bary = barycentric_in_triangle(hit, vertices[faces[tri]])
        point = bary @ vertices[faces[tri]]
        return PickResult(tri, bary, point, (int(x), int(y)))
