"""Handles on a zone in the 3D view: one ``vtkHandleWidget`` per handle.

The widgets do the hit test and the drag (a sphere representation, moved in the plane
facing the camera, sized in pixels so it stays grabbable at any zoom); they are drawn in a
layer over the view (same camera), so a handle is seen and grabbed even where the skin or a
landmark marker would hide it. This module only places them and reports their moves. The
``centre`` handle is kept on the surface: at every move it is put where the ray under the
cursor meets the displayed surface.

Nothing here knows about rules: :class:`ZoneHandles` reports ``(kind, point)`` to the
callbacks it is given and the window turns that into an edit (:mod:`app.ui.zone_drag`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from vtkmodules.vtkInteractionWidgets import vtkHandleWidget, vtkSphereHandleRepresentation
from vtkmodules.vtkRenderingCore import vtkRenderer

#: Per handle kind, its colour (none of the landmark markers' red, blue and green).
HANDLE_COLOURS = {
    "centre": (1.0, 0.85, 0.0),
    "tip": (1.0, 0.45, 0.0),
    "ring": (0.0, 0.8, 0.9),
    "arc": (0.55, 0.9, 0.1),
}
HANDLE_PIXELS = 14  # the handles' size on screen


class ZoneHandles:
    """The handles of one zone in one view (``view``: a :class:`~app.ui.viewport.ModelView`).

    ``on_start(kind)``, ``on_move(kind, point)`` and ``on_end(kind)`` are called for each
    drag; ``point`` is a ``(3,)`` world point (on the displayed surface for ``centre``).
    """

    def __init__(
        self,
        view,
        on_start: Callable[[str], None],
        on_move: Callable[[str, np.ndarray], None],
        on_end: Callable[[str], None],
    ):
        self._view = view
        self._on_start, self._on_move, self._on_end = on_start, on_move, on_end
        self._widgets: dict[str, tuple[vtkHandleWidget, vtkSphereHandleRepresentation]] = {}
        self.dragging: str | None = None
        self._layer: vtkRenderer | None = None

    def layer(self) -> vtkRenderer:
        """The renderer the handles are drawn in: a layer over the view's own, sharing its
        camera, so a handle under the skin or behind a marker is still seen and grabbed."""
        if self._layer is None:
            main = self._view.plotter.renderer
            win = self._view.plotter.ren_win
            win.SetNumberOfLayers(max(2, win.GetNumberOfLayers()))
            layer = vtkRenderer()
            layer.SetLayer(1)
            layer.SetActiveCamera(main.GetActiveCamera())
            layer.InteractiveOff()
            layer.SetViewport(main.GetViewport())
            win.AddRenderer(layer)
            self._layer = layer
        return self._layer

    def kinds(self) -> list[str]:
        """The handles shown now."""
        return list(self._widgets)

    def show(self, points: dict[str, np.ndarray]) -> None:
        """Show a handle at each ``points[kind]`` (others are removed); the one being dragged
        is left where the mouse has it."""
        for kind in [k for k in self._widgets if k not in points]:
            widget, _ = self._widgets.pop(kind)
            widget.Off()
        for kind, p in points.items():
            if kind not in self._widgets:
                self._widgets[kind] = self._make(kind)
            if kind != self.dragging:
                self._widgets[kind][1].SetWorldPosition([float(x) for x in p])

    def hide(self) -> None:
        self.show({})

    def position(self, kind: str) -> np.ndarray:
        return np.array(self._widgets[kind][1].GetWorldPosition(), dtype=np.float64)

    def _make(self, kind: str):
        rep = vtkSphereHandleRepresentation()
        rep.SetHandleSize(HANDLE_PIXELS)
        rep.GetProperty().SetColor(*HANDLE_COLOURS[kind])
        rep.GetSelectedProperty().SetColor(1.0, 1.0, 1.0)
        rep.GetProperty().SetAmbient(0.4)
        widget = vtkHandleWidget()
        widget.SetInteractor(self._view.plotter.iren.interactor)
        widget.SetCurrentRenderer(self.layer())
        widget.SetRepresentation(rep)
        widget.EnableAxisConstraintOff()
        widget.SetPriority(1.0)  # before the view's own style (markers, camera)
        widget.AddObserver("StartInteractionEvent", lambda *_: self._start(kind))
        widget.AddObserver("InteractionEvent", lambda *_: self._move(kind))
        widget.AddObserver("EndInteractionEvent", lambda *_: self._end(kind))
        widget.On()
        return widget, rep

    def _start(self, kind: str) -> None:
        self.dragging = kind
        self._on_start(kind)

    def _move(self, kind: str) -> None:
        rep = self._widgets[kind][1]
        if kind == "centre":
            x, y = self._view.plotter.iren.interactor.GetEventPosition()
            hit = self._view.pick(int(x), int(y))
            if hit is None:
                return
            rep.SetWorldPosition([float(x) for x in hit.point])
            self._on_move(kind, hit)
            return
        self._on_move(kind, np.array(rep.GetWorldPosition(), dtype=np.float64))

    def _end(self, kind: str) -> None:
        self.dragging = None
        self._on_end(kind)
