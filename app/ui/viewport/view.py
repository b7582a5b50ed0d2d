"""One model in one viewport: a pyvistaqt ``QtInteractor`` with the surface and overlays.

The view owns no model state. It shows what it is given (a shape, landmark markers, zones,
measures), turns mouse input into pick results and hands those to whoever listens
(signals). The surface's points and normals live in VTK arrays that numpy writes into in
place (:meth:`ModelView.shape_buffers`), so a slider can reshape a large mesh without
allocating anything.

Confirmed landmarks are solid spheres coloured by side; proposed ones (awaiting review) are
hollow rings lying on the surface, coloured by their confidence
(:func:`app.ui.viewport.overlays.confidence_colour`), with their labels in italics.

Mouse, in the Landmarks tool mode (:attr:`ModelView.tool`): a click (press and release
without moving) on the surface emits :attr:`ModelView.surface_clicked`; pressing on a landmark
marker (confirmed or proposed) selects it and dragging moves it along the surface
(:attr:`marker_dragged` for every move, :attr:`marker_released` at the end); dragging anywhere
else turns the camera as usual. In the Zones mode clicks are reported too; the zone handles
(:mod:`app.ui.viewport.handles`) take their own drags.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from PySide6.QtCore import QPoint, Qt, Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QSizePolicy, QVBoxLayout, QWidget
from pyvistaqt import QtInteractor
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkStringArray
from vtkmodules.vtkCommonTransforms import vtkTransform
from vtkmodules.vtkFiltersCore import vtkGlyph3D
from vtkmodules.vtkFiltersGeneral import vtkTransformFilter
from vtkmodules.vtkFiltersSources import vtkDiskSource, vtkSphereSource
from vtkmodules.vtkInteractionStyle import vtkInteractorStyleTrackballCamera
from vtkmodules.vtkRenderingCore import (
    vtkActor,
    vtkActor2D,
    vtkPolyDataMapper,
    vtkSelectVisiblePoints,
)
from vtkmodules.vtkRenderingLabel import vtkLabelPlacementMapper, vtkPointSetToLabelHierarchy

from app.render.sheets import LIP_LINE
from app.ui.elided import ElidedLabel  # where closed lips and lids meet, as in the sheets
from app.ui.viewport import overlays
from app.ui.viewport.handles import ZoneHandles
from app.ui.viewport.picking import PickResult, SurfacePicker

SKIN = (0.86, 0.72, 0.62)
CLICK_SLOP = 4  # pixels a click may move and still be a click, not a camera drag
MARKER_HIT = 9  # pixels around a marker's centre that grab it
RING_OUTER, RING_INNER = 1.2, 0.7  # a proposal's ring, in confirmed-marker radii
RING_LIFT = 0.35  # rings float this many marker radii above the surface, not in it
PROPOSAL_TEXT = (0.33, 0.0, 0.45)


def _cells(faces: np.ndarray) -> np.ndarray:
    f = np.asarray(faces, dtype=np.int64)
    return np.hstack([np.full((len(f), 1), 3, dtype=np.int64), f]).ravel()


class _ToolStyle(vtkInteractorStyleTrackballCamera):
    """Trackball camera, plus clicks and marker drags for the landmark tool.

    An observer on the style replaces its default handler for that event, so the camera
    only turns when we forward the event.
    """

    def __init__(self, view: ModelView):
        super().__init__()
        self._view = view
        self._press: tuple[int, int] | None = None
        self._drag: str | None = None
        self.AddObserver("LeftButtonPressEvent", self._on_press)
        self.AddObserver("LeftButtonReleaseEvent", self._on_release)
        self.AddObserver("MouseMoveEvent", self._on_move)
        self.AddObserver("CharEvent", lambda *_: None)  # no VTK key shortcuts (q quits, w...)

    def _pos(self) -> tuple[int, int]:
        x, y = self.GetInteractor().GetEventPosition()
        return int(x), int(y)

    def _on_press(self, *_):
        view = self._view
        pos = self._pos()
        view.activated.emit()
        code = view.marker_at(*pos) if view.tool == "landmarks" else None
        if code is not None:
            self._drag = code
            view.marker_pressed.emit(code)
            return
        self._press = pos
        self.OnLeftButtonDown()

    def _on_move(self, *_):
        if self._drag is not None:
            hit = self._view.pick(*self._pos())
            if hit is not None:
                self._view.marker_dragged.emit(self._drag, hit)
            return
        if self._press is None:  # no button held: say which marker is under the cursor
            self._view.hover(*self._pos())
        self.OnMouseMove()

    def _on_release(self, *_):
        view = self._view
        if self._drag is not None:
            code, self._drag = self._drag, None
            view.marker_released.emit(code)
            return
        self.OnLeftButtonUp()
        press, self._press = self._press, None
        pos = self._pos()
        if press is None or view.tool == "view":
            return
        if abs(pos[0] - press[0]) <= CLICK_SLOP and abs(pos[1] - press[1]) <= CLICK_SLOP:
            hit = view.pick(*pos)
            if hit is not None:
                view.surface_clicked.emit(hit)


def _add_labels(
    plotter, renderer, pts, labels, name: str, colour=(0, 0, 0), italic: bool = False
) -> pv.PolyData:
    """Text labels at ``pts`` (hidden where the surface covers them), as actor ``name``;
    returns the polydata whose points place them."""
    lab = pv.PolyData(np.asarray(pts, dtype=np.float64).copy())
    arr = vtkStringArray()
    arr.SetName("labels")
    for text in labels:
        arr.InsertNextValue(str(text))
    lab.GetPointData().AddArray(arr)
    vis = vtkSelectVisiblePoints()
    vis.SetInputData(lab)
    vis.SetRenderer(renderer)
    hier = vtkPointSetToLabelHierarchy()
    hier.SetInputConnection(vis.GetOutputPort())
    hier.SetLabelArrayName("labels")
    tp = hier.GetTextProperty()
    tp.SetFontSize(11)
    tp.SetColor(*colour)
    tp.SetItalic(italic)
    lm = vtkLabelPlacementMapper()
    lm.SetInputConnection(hier.GetOutputPort())
    lm.SetShapeToRoundedRect()
    lm.SetStyleToFilled()
    lm.SetBackgroundColor(1, 1, 1)
    lm.SetBackgroundOpacity(0.55)
    lm.SetMargin(1)
    a2 = vtkActor2D()
    a2.SetMapper(lm)
    plotter.add_actor(a2, name=name, reset_camera=False, render=False)
    return lab


class _MarkerLayer:
    """Landmark spheres, the selection halo and the labels, as persistent VTK pipelines whose
    point coordinates are overwritten in place when only positions change."""

    def __init__(self, renderer):
        self.renderer = renderer
        self.src = None
        self.label_src = None
        self.halo = None
        self.halo_radius = None

    def rebuild(self, plotter, pts, colours, radius: float, labels) -> None:
        for name in ("landmarks", "labels"):
            plotter.remove_actor(name, render=False)
        self.src = self.label_src = None
        if len(pts) == 0:
            return
        src = pv.PolyData(pts.copy())
        src.point_data["rgb"] = (np.asarray(colours) * 255).astype(np.uint8)
        src.point_data.active_scalars_name = "rgb"
        sphere = vtkSphereSource()
        sphere.SetRadius(radius)
        sphere.SetThetaResolution(12)
        sphere.SetPhiResolution(12)
        actor = _glyph_actor(src, sphere, orient=False)
        plotter.add_actor(actor, name="landmarks", reset_camera=False, render=False)
        self.src = src
        if labels:
            self.label_src = _add_labels(plotter, self.renderer, pts, labels, "labels")

    def move(self, pts, label_pts) -> None:
        if self.src is not None:
            np.copyto(vtk_to_numpy(self.src.GetPoints().GetData()), pts)
            self.src.GetPoints().Modified()
            self.src.Modified()
        if self.label_src is not None:
            np.copyto(
                vtk_to_numpy(self.label_src.GetPoints().GetData()),
                pts if label_pts is None else label_pts,
            )
            self.label_src.GetPoints().Modified()
            self.label_src.Modified()

    def select(self, plotter, point, radius: float) -> None:
        if point is None:
            if self.halo is not None:
                self.halo.VisibilityOff()
            return
        if self.halo is None or self.halo_radius != radius:
            plotter.remove_actor("selected", render=False)
            sphere = vtkSphereSource()
            sphere.SetRadius(radius * 1.9)
            sphere.SetThetaResolution(16)
            sphere.SetPhiResolution(16)
            mapper = vtkPolyDataMapper()
            mapper.SetInputConnection(sphere.GetOutputPort())
            self.halo = vtkActor()
            self.halo.SetMapper(mapper)
            self.halo.GetProperty().SetColor(*overlays.SELECTED_COLOUR)
            self.halo.GetProperty().SetOpacity(0.85)
            self.halo.PickableOff()
            self.halo_radius = radius
            plotter.add_actor(self.halo, name="selected", reset_camera=False, render=False)
        self.halo.SetPosition(*map(float, point))
        self.halo.VisibilityOn()


def _glyph_actor(src, source, orient: bool, scaled: bool = False) -> vtkActor:
    """One copy of ``source`` at each point of ``src``, coloured by its ``rgb`` (uint8) and,
    with ``orient``, turned to its normal; with ``scaled``, sized by its ``scale`` array; not
    pickable (picks go to the mesh)."""
    glyph = vtkGlyph3D()
    glyph.SetInputData(src)
    glyph.SetSourceConnection(source.GetOutputPort())
    if scaled:
        glyph.ScalingOn()
        glyph.SetScaleModeToScaleByScalar()
        glyph.SetScaleFactor(1.0)
        glyph.SetInputArrayToProcess(0, 0, 0, 0, "scale")  # the size
        glyph.SetInputArrayToProcess(3, 0, 0, 0, "rgb")  # the colour
    else:
        glyph.ScalingOff()
    if orient:
        glyph.OrientOn()
        glyph.SetVectorModeToUseNormal()
    else:
        glyph.OrientOff()
    glyph.SetColorModeToColorByScalar()
    mapper = vtkPolyDataMapper()
    mapper.SetInputConnection(glyph.GetOutputPort())
    mapper.SetColorModeToDirectScalars()
    mapper.ScalarVisibilityOn()
    actor = vtkActor()
    actor.SetMapper(mapper)
    actor.PickableOff()
    return actor


#: A proposal's ring never shrinks below this share of its size, however close its neighbour.
RING_MIN_SCALE = 0.35


def ring_scales(points, radius: float) -> np.ndarray:
    """Each proposal ring's size (a share of its full size): rings closer to a neighbour than
    their full width shrink so that neighbours do not overlap into one cluster (down to
    :data:`RING_MIN_SCALE`); the names come on hover."""
    pts = np.asarray(points, dtype=np.float64)
    out = np.ones(len(pts))
    if len(pts) > 1 and radius > 0:
        from scipy.spatial import cKDTree

        nearest = cKDTree(pts).query(pts, k=2)[0][:, 1]
        out = np.clip(0.5 * nearest / (RING_OUTER * radius), RING_MIN_SCALE, 1.0)
    return out


class _ProposalLayer:
    """Proposed landmarks: hollow rings on the surface (oriented by its normals), coloured by
    confidence, with italic labels; positions and normals are overwritten in place."""

    def __init__(self, renderer):
        self.renderer = renderer
        self.src = None
        self.label_src = None

    def rebuild(self, plotter, glyphs, radius: float, labels: bool) -> None:
        for name in ("proposals", "proposal_labels"):
            plotter.remove_actor(name, render=False)
        self.src = self.label_src = None
        if glyphs is None or not len(glyphs.codes):
            return
        src = pv.PolyData(np.asarray(glyphs.points, dtype=np.float64).copy())
        src.point_data["rgb"] = (np.asarray(glyphs.colours) * 255).astype(np.uint8)
        src.point_data.active_scalars_name = "rgb"
        src.point_data["Normals"] = np.asarray(glyphs.normals, dtype=np.float64).copy()
        src.point_data.active_normals_name = "Normals"
        src.point_data["scale"] = ring_scales(glyphs.points, radius)
        disk = vtkDiskSource()
        disk.SetInnerRadius(RING_INNER * radius)
        disk.SetOuterRadius(RING_OUTER * radius)
        disk.SetCircumferentialResolution(28)
        turn = vtkTransform()
        turn.RotateY(90.0)  # the disk's axis (z) onto x, which vtkGlyph3D aligns with normals
        axis_x = vtkTransformFilter()
        axis_x.SetTransform(turn)
        axis_x.SetInputConnection(disk.GetOutputPort())
        actor = _glyph_actor(src, axis_x, orient=True, scaled=True)
        actor.GetProperty().LightingOff()  # flat: the colour is the confidence, not shading
        plotter.add_actor(actor, name="proposals", reset_camera=False, render=False)
        self.src = src
        if labels:
            self.label_src = _add_labels(
                plotter,
                self.renderer,
                glyphs.points,
                glyphs.codes,
                "proposal_labels",
                PROPOSAL_TEXT,
                italic=True,
            )

    def move(self, glyphs, lifted, label_pts) -> None:
        if self.src is not None:
            np.copyto(vtk_to_numpy(self.src.GetPoints().GetData()), lifted)
            np.copyto(vtk_to_numpy(self.src.GetPointData().GetNormals()), glyphs.normals)
            self.src.GetPoints().Modified()
            self.src.GetPointData().GetNormals().Modified()
            self.src.Modified()
        if self.label_src is not None:
            np.copyto(vtk_to_numpy(self.label_src.GetPoints().GetData()), label_pts)
            self.label_src.GetPoints().Modified()
            self.label_src.Modified()


class ModelView(QWidget):
    """A titled viewport showing one model."""

    surface_clicked = Signal(object)  # PickResult
    marker_pressed = Signal(str)
    marker_dragged = Signal(str, object)  # code, PickResult
    marker_released = Signal(str)
    activated = Signal()
    camera_moved = Signal()
    marker_hovered = Signal(str, object)  # code ("" when none), QPoint (global)
    handle_pressed = Signal(str)  # zone handle kind
    handle_dragged = Signal(str, object)  # kind, PickResult (centre) or (3,) point
    handle_released = Signal(str)

    def __init__(self, title: str = "", parent: QWidget | None = None):
        super().__init__(parent)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        head = QWidget(self)
        hl = QHBoxLayout(head)
        hl.setContentsMargins(6, 3, 6, 3)
        self.title = QLabel(title, head)
        self.title.setStyleSheet("font-weight: bold;")
        self.title.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Fixed)
        # long texts must not widen the view: elided ("…"), the full text is the tooltip
        self.status = ElidedLabel("", head)
        self.status.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        self.linked = QLabel("linked", head)
        self.linked.setToolTip(
            "The cameras are linked: turning one view turns the other (View ▸ Link cameras)"
        )
        self.linked.setStyleSheet(
            "color: white; background: #1f6fd1; border-radius: 3px; padding: 0 4px;"
        )
        self.linked.setVisible(False)
        hl.addWidget(self.title)
        hl.addWidget(self.linked)
        hl.addWidget(self.status, 1)
        self.header = head
        self.extra = hl  # a place for a header widget (the target chooser)
        lay.addWidget(head)
        self.plotter = QtInteractor(self, auto_update=False, multi_samples=0)
        self.plotter.set_background("white", top="#dfe6ee")
        self.plotter.iren.clear_key_event_callbacks()  # pyvista's 'q' closes the plotter
        self.plotter.enable_lightkit()
        lay.addWidget(self.plotter, 1)
        self._style = _ToolStyle(self)
        self.plotter.iren.interactor.SetInteractorStyle(self._style)
        self._picker = SurfacePicker(self.plotter.renderer)
        self._camera_obs = None
        self._watch_camera()
        #: The tool mode (:mod:`app.ui.window.modes`): "view" (clicks only turn the camera),
        #: "landmarks" (markers can be grabbed, clicks are reported) or "zones" (clicks are
        #: reported; the zone handles take their own drags).
        self.tool = "view"
        self._poly: pv.PolyData | None = None
        self._actor = None
        self._faces = np.zeros((0, 3), dtype=np.int64)
        self._marker_points = np.zeros((0, 3))
        self._marker_codes: list[str] = []
        self._marker_key = None
        self._markers = _MarkerLayer(self.plotter.renderer)
        self._proposals = _ProposalLayer(self.plotter.renderer)
        self._proposal_key = None
        self._proposal_codes: list[str] = []
        self.size = 1.0
        self.scale = 1.0
        self._closed = False
        self._lines_key = None
        self.display = "shaded"
        self._hovered: str | None = None
        self.handles = ZoneHandles(
            self, self.handle_pressed.emit, self.handle_dragged.emit, self.handle_released.emit
        )

    # -- surface -------------------------------------------------------------------------------
    def set_mesh(self, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> None:
        """Show a new mesh (replacing the previous one)."""
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        self._faces = np.asarray(faces, dtype=np.int64)
        poly = pv.PolyData(v.copy(), _cells(self._faces))
        poly.point_data["Normals"] = np.ascontiguousarray(normals, dtype=np.float64)
        poly.point_data.active_normals_name = "Normals"
        mapper = vtkPolyDataMapper()
        mapper.SetInputData(poly)
        mapper.ScalarVisibilityOff()
        actor = vtkActor()
        actor.SetMapper(mapper)
        prop = actor.GetProperty()
        prop.SetColor(*SKIN)
        prop.SetInterpolationToPhong()
        prop.SetSpecular(0.15)
        prop.SetSpecularPower(20)
        self.plotter.add_actor(actor, name="surface", reset_camera=False, render=False)
        self._poly, self._actor = poly, actor
        self.set_display(self.display)
        self._picker.set_surface(actor, poly)
        self.size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) or 1.0
        self.scale = 0.15 * self.size

    def set_display(self, style: str) -> None:
        """Draw the surface "shaded", as a "wireframe", or "both" (shaded with its edges)."""
        self.display = style
        if self._actor is None:
            return
        prop = self._actor.GetProperty()
        if style == "wireframe":
            prop.SetRepresentationToWireframe()
            prop.EdgeVisibilityOff()
        else:
            prop.SetRepresentationToSurface()
            prop.SetEdgeVisibility(style == "both")
            prop.SetEdgeColor(0.35, 0.27, 0.22)

    def set_opening_lines(self, cells: np.ndarray) -> None:
        """Draw the margins of the mouth and eye openings (:func:`app.render.sheets.opening_lines`:
        VTK line cells over the mesh's vertex ids) as a thin dark line. The lines share the
        surface's points, so they ride every preview like the surface does."""
        key = (id(self._poly), id(cells))
        if key == self._lines_key:
            return
        self._lines_key = key
        if self._poly is None or len(cells) == 0:
            self.plotter.remove_actor("openings", render=False)
            return
        lines = pv.PolyData()
        lines.SetPoints(self._poly.GetPoints())
        lines.lines = np.asarray(cells, dtype=np.int64)
        self.plotter.add_mesh(
            lines,
            color=LIP_LINE,
            line_width=2.0,
            lighting=False,
            name="openings",
            reset_camera=False,
            pickable=False,
            render=False,
        )

    def set_scale(self, length: float) -> None:
        """The face's natural length (its inter-ocular distance): markers and arrows are
        sized from it, so a whole head shows them as small as a face mask does."""
        if length > 0:
            self.scale = float(length)

    def has_mesh(self) -> bool:
        return self._poly is not None

    def shape_buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """numpy views of the displayed points and normals (VTK memory): write, then
        call :meth:`shape_modified`."""
        pts = vtk_to_numpy(self._poly.GetPoints().GetData())
        nrm = vtk_to_numpy(self._poly.GetPointData().GetNormals())
        return pts, nrm

    def shape_modified(self) -> None:
        self._poly.GetPoints().Modified()
        self._poly.GetPointData().GetNormals().Modified()
        self._poly.Modified()

    def displayed_vertices(self) -> np.ndarray:
        return self.shape_buffers()[0]

    @property
    def faces(self) -> np.ndarray:
        return self._faces

    # -- overlays -----------------------------------------------------------------------------
    def set_landmarks(
        self,
        codes: list[str],
        points: np.ndarray,
        colours: np.ndarray,
        selected: str | None,
        labels: list[str] | None,
        normals: np.ndarray | None = None,
        proposed: overlays.ProposalGlyphs | None = None,
    ) -> None:
        """Markers (one per code), the selected one highlighted, optional text labels.

        ``normals`` (one per point) lift the label anchors off the surface, or the
        visibility test would hide them. ``proposed`` are the landmarks awaiting review,
        drawn as rings (their codes never repeat confirmed ones); they can be grabbed like
        the others. When only the positions change (a slider move, a drag), the existing VTK
        pipelines are updated in place.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        r = self.marker_radius()
        key = (tuple(codes), np.asarray(colours).tobytes(), r, bool(labels))
        if key != self._marker_key:
            self._marker_key = key
            self._markers.rebuild(self.plotter, pts, colours, r, labels)
        self._markers.move(pts, None if normals is None else pts + normals * (2.5 * r))
        if proposed is not None and not len(proposed.codes):
            proposed = None
        pkey = (
            None
            if proposed is None
            else (tuple(proposed.codes), np.asarray(proposed.colours).tobytes(), r, bool(labels))
        )
        if pkey != self._proposal_key:
            self._proposal_key = pkey
            self._proposals.rebuild(self.plotter, proposed, r, bool(labels))
        self._proposal_codes = [] if proposed is None else list(proposed.codes)
        if proposed is not None:
            ppts = np.asarray(proposed.points, dtype=np.float64).reshape(-1, 3)
            pn = np.asarray(proposed.normals, dtype=np.float64).reshape(-1, 3)
            self._proposals.move(proposed, ppts + pn * (RING_LIFT * r), ppts + pn * (2.5 * r))
            pts = np.vstack([pts, ppts])
        self._marker_codes = list(codes) + self._proposal_codes
        self._marker_points = pts
        if selected in self._marker_codes:
            self._markers.select(self.plotter, pts[self._marker_codes.index(selected)], r)
        else:
            self._markers.select(self.plotter, None, r)

    def proposal_codes(self) -> list[str]:
        """The proposed landmarks drawn now (rings)."""
        return list(self._proposal_codes)

    def marker_radius(self) -> float:
        return 0.035 * self.scale

    def set_zones(self, zones: list[overlays.ZoneGlyph]) -> None:
        self._replace(
            "zones",
            overlays.zone_shells(zones),
            scalars="rgba",
            rgba=True,
            smooth_shading=False,
        )
        self._replace(
            "zone_arrows",
            overlays.zone_arrows(zones, self.marker_radius()),
            scalars="rgb",
            rgb=True,
        )
        self._replace(
            "zone_outline",
            overlays.zone_outline(zones),
            scalars="rgb",
            rgb=True,
            line_width=2.5,
            lighting=False,
        )

    def set_measures(self, measures: list[overlays.MeasureGlyph]) -> None:
        rest, chosen = overlays.measure_lines(measures)
        for name, mesh, width in (("measures", rest, 2.5), ("measure_sel", chosen, 5.0)):
            self._replace(
                name,
                mesh,
                scalars="rgb",
                rgb=True,
                line_width=width,
                render_lines_as_tubes=True,
                lighting=False,
            )

    def _replace(self, name: str, mesh, **style) -> None:
        """Show ``mesh`` as the overlay actor ``name`` (not pickable, no scalar bar, drawn at
        the next render) with the ``add_mesh`` options ``style``; remove it if ``mesh`` is
        None."""
        if mesh is None:
            self.plotter.remove_actor(name, render=False)
            return
        self.plotter.add_mesh(
            mesh,
            name=name,
            reset_camera=False,
            pickable=False,
            render=False,
            show_scalar_bar=False,
            **style,
        )

    # -- picking ------------------------------------------------------------------------------
    def pick(self, x: int, y: int) -> PickResult | None:
        """The surface point under VTK display coordinates ``(x, y)``."""
        if self._poly is None:
            return None
        return self._picker.pick(x, y, self.displayed_vertices(), self._faces)

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points ``(k, 3)`` to VTK display coordinates ``(k, 3)`` (x, y, depth)."""
        ren = self.plotter.renderer
        w, h = ren.GetSize()
        cam = ren.GetActiveCamera()
        m = cam.GetCompositeProjectionTransformMatrix(w / max(h, 1), -1, 1)
        mat = np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])
        p = np.c_[np.asarray(points, dtype=np.float64).reshape(-1, 3), np.ones(len(points))]
        q = p @ mat.T
        q = q[:, :3] / q[:, 3:4]
        ox, oy = ren.GetOrigin()
        return np.c_[(q[:, 0] + 1) * 0.5 * w + ox, (q[:, 1] + 1) * 0.5 * h + oy, q[:, 2]]

    def to_widget(self, point: np.ndarray) -> QPoint:
        """Qt widget coordinates (of the interactor) of a world point."""
        x, y, _ = self.project(np.asarray(point)[None, :])[0]
        h = self.plotter.renderer.GetSize()[1]
        ratio = self.plotter.devicePixelRatioF() or 1.0
        return QPoint(round(x / ratio), round((h - 1 - y) / ratio))

    def hover(self, x: int, y: int) -> None:
        """The mouse rests at display ``(x, y)`` with no button held: report the marker or
        ring under it (its label on hover, where labels would crowd)."""
        code = self.marker_at(x, y) if len(self._marker_points) else None
        if code == self._hovered:
            return
        self._hovered = code
        h = self.plotter.renderer.GetSize()[1]
        ratio = self.plotter.devicePixelRatioF() or 1.0
        at = self.plotter.mapToGlobal(QPoint(round(x / ratio), round((h - 1 - y) / ratio)))
        self.marker_hovered.emit(code or "", at)

    def marker_at(self, x: int, y: int) -> str | None:
        """The visible landmark marker under display coordinates ``(x, y)``, if any."""
        if not len(self._marker_points):
            return None
        d = self.project(self._marker_points)
        dist = np.hypot(d[:, 0] - x, d[:, 1] - y)
        for i in np.argsort(dist):
            if dist[i] > MARKER_HIT:
                break
            hit = self.pick(int(round(d[i, 0])), int(round(d[i, 1])))
            # Visible: the surface at the marker's pixel is the marker's own neighbourhood.
            if (
                hit is None
                or np.linalg.norm(hit.point - self._marker_points[i]) < 4 * self.marker_radius()
            ):
                return self._marker_codes[i]
        return None

    # -- camera -------------------------------------------------------------------------------
    def _watch_camera(self) -> None:
        cam = self.plotter.renderer.GetActiveCamera()
        self._camera_obs = cam.AddObserver("ModifiedEvent", lambda *_: self.camera_moved.emit())

    def camera_state(self) -> tuple:
        cam = self.plotter.renderer.GetActiveCamera()
        return (
            np.array(cam.GetPosition()),
            np.array(cam.GetFocalPoint()),
            np.array(cam.GetViewUp()),
            cam.GetViewAngle(),
        )

    def set_camera_state(self, position, focal, up, view_angle=None) -> None:
        cam = self.plotter.renderer.GetActiveCamera()
        cam.SetPosition(*map(float, position))
        cam.SetFocalPoint(*map(float, focal))
        cam.SetViewUp(*map(float, up))
        if view_angle is not None:
            cam.SetViewAngle(float(view_angle))
        self.plotter.renderer.ResetCameraClippingRange()

    # -- rendering and lifetime ---------------------------------------------------------------
    def render(self) -> None:
        if not self._closed:
            self.plotter.render()

    def render_now(self) -> None:
        """Render synchronously (benchmarks, screenshots)."""
        if not self._closed:
            self.plotter.ren_win.Render()

    def close_plotter(self) -> None:
        """Release the GL resources; call before the window holding this view is destroyed."""
        if not self._closed:
            self._closed = True
            self.handles.hide()
            self.plotter.close()
