"""Which model each viewport shows, the active one, picking and dragging landmarks on them,
and their cameras (linked: both turn together, each in its own face frame)."""

from __future__ import annotations

from PySide6.QtCore import QObject

from app.model.landmarks import SurfacePoint
from app.model.project import ModelEntry
from app.ui import scene
from app.ui.viewport import ModelView, PickResult


class ViewController(QObject):
    """The two viewports of ``win`` (``win.base_view``, ``win.target_view``) and the model
    the Landmarks panel edits (:attr:`active_entry`)."""

    def __init__(self, win, active: ModelEntry):
        super().__init__(win)
        self.win = win
        self.doc = win.doc
        self.active_entry: ModelEntry = active
        self._drag_id: int | None = None
        self._syncing = False  # a camera moved by the link must not move the other back
        self._shown_meshes: dict[str, object] = {}
        self._shown_entries: dict[int, ModelEntry] = {}  # view id -> the model it shows

    def all_views(self) -> tuple[ModelView, ModelView]:
        """The base's view and the current target's."""
        return self.win.base_view, self.win.target_view

    def entry_of(self, view: ModelView) -> ModelEntry | None:
        return self.doc.base if view is self.win.base_view else self.doc.target

    def view_of(self, entry: ModelEntry | None) -> ModelView | None:
        if entry is None:
            return None
        if entry is self.doc.base:
            return self.win.base_view
        if entry is self.doc.target:
            return self.win.target_view
        return None

    def frame_or_box(self, entry: ModelEntry):
        """(origin, axes rows, scale) of the entry's face frame, or of its bounding box."""
        return scene.frame_or_box(self.doc.character(entry))

    # -- models ---------------------------------------------------------------------------
    def load_models(self, reset_cameras: bool = False) -> None:
        """Put the base and the current target into the views (only what changed)."""
        win, doc = self.win, self.doc
        box = win.target_box
        box.blockSignals(True)
        box.clear()
        for t in doc.project.targets:
            box.addItem(t.name)
        box.setCurrentIndex(doc.project.current_target)
        box.setEnabled(bool(doc.project.targets))
        box.blockSignals(False)
        win.act_remove_target.setEnabled(bool(doc.project.targets))
        for key, view, entry in (
            ("base", win.base_view, doc.base),
            ("target", win.target_view, doc.target),
        ):
            view.title.setText(
                ("Base: " if key == "base" else "Target: ")
                + (entry.name if entry else "none — File ▸ Import mesh as target")
            )
            if entry is None:
                self._shown_meshes.pop(key, None)
                view.setEnabled(False)
                continue
            view.setEnabled(True)
            left = self._shown_entries.get(id(view))
            if left is not None and left is not entry and view.has_mesh():
                self.store_camera(view, left)  # back where it was when it is shown again
            self._shown_entries[id(view)] = entry
            if self._shown_meshes.get(key) is not entry.mesh:
                mixer = win.preview.mixer(entry)
                view.set_mesh(mixer.neutral, entry.mesh.faces, mixer.neutral_normals)
                self._shown_meshes[key] = entry.mesh
                view.set_scale(self.frame_or_box(entry)[2])
                self.place_camera(view, entry)
            elif reset_cameras:
                self.place_camera(view, entry)
        if not any(self.active_entry is e for e in (doc.base, doc.target)):
            self.active_entry = doc.base
        win.landmarks.set_entry(self.active_entry)
        self.mark_active()
        win.scene.refresh_all()

    def preview_mesh(self, entry: ModelEntry, mesh) -> None:
        """Show ``mesh`` in ``entry``'s view instead of its own (a preview of an edit not
        made yet, e.g. cut openings); ``None`` shows the entry's own mesh again."""
        view = self.view_of(entry)
        if view is None:
            return
        key = "base" if view is self.win.base_view else "target"
        if mesh is None:
            self._shown_meshes.pop(key, None)
            self.load_models()
            return
        view.set_mesh(mesh.vertices, mesh.faces, mesh.vertex_normals)
        self._shown_meshes[key] = mesh

    def project_replaced(self) -> None:
        """A new project: every mesh is shown afresh, the base is active."""
        self._shown_meshes.clear()
        self._shown_entries.clear()
        self.active_entry = self.doc.base

    def set_active(self, entry: ModelEntry) -> None:
        """Make ``entry`` the model the Landmarks panel edits."""
        self.active_entry = entry
        self.win.landmarks.set_entry(entry)
        self.mark_active()

    def mark_active(self) -> None:
        for view in self.all_views():
            active = self.entry_of(view) is self.active_entry
            view.header.setStyleSheet("background: #cfe3ff;" if active else "")

    def activate_view(self, view: ModelView) -> None:
        """The user turned to ``view`` (clicked it): its model becomes the active one."""
        entry = self.entry_of(view)
        if entry is not None and entry is not self.active_entry:
            self.set_active(entry)
            self.win.scene.schedule_overlays(zones=False, measures=False, markers=True)

    def entry_chosen(self, index: int) -> None:
        """The Landmarks panel chose ``doc.entries()[index]``."""
        entries = self.doc.entries()
        if not 0 <= index < len(entries):
            return
        if index > 0 and index - 1 != self.doc.project.current_target:
            self.active_entry = entries[index]
            self.doc.set_current_target(index - 1)
        else:
            self.activate_view(self.win.base_view if index == 0 else self.win.target_view)

    # -- picking --------------------------------------------------------------------------
    def surface_point(self, entry: ModelEntry, hit: PickResult) -> SurfacePoint:
        """The hit as a point of the *neutral* surface (the view may show an expression)."""
        point = hit.on(entry.mesh.vertices, entry.mesh.faces)
        return SurfacePoint(point, hit.triangle, hit.barycentric)

    def surface_clicked(self, view: ModelView, hit: PickResult) -> None:
        entry = self.entry_of(view)
        if entry is None:
            return
        self.activate_view(view)
        if self.win.modes.mode == "zones":
            self.win.zone_tool.surface_clicked(entry, hit)
            return
        if self.win.modes.mode != "landmarks":
            return
        code = self.win.landmarks.selected()
        status = self.win.statusBar()
        if not code:
            status.showMessage(
                "Select a landmark in the Landmarks panel, then click on the model.", 6000
            )
            return
        if entry is self.doc.base and not self.win.modes.confirm_base_edit(
            f"Placing {code} on the base", code
        ):
            return
        self.doc.place_landmark(entry, code, self.surface_point(entry, hit))
        status.showMessage(f"Placed {code} on {entry.name} (triangle {hit.triangle})", 4000)

    def marker_hovered(self, view: ModelView, code: str, at) -> None:
        """The marker or ring under the mouse: its code, name and state as a tooltip."""
        from PySide6.QtWidgets import QToolTip

        entry = self.entry_of(view)
        if not code or entry is None:
            QToolTip.hideText()
            return
        try:
            name = self.doc.catalog[code].name
        except (KeyError, TypeError):
            name = ""
        if code in entry.proposals and code not in entry.landmarks:
            state = f"proposed {entry.proposals[code].confidence:.2f}: drag to confirm"
        else:
            state = "confirmed"
        QToolTip.showText(at, f"{code} — {name} ({state})" if name else f"{code} ({state})", view)

    def marker_pressed(self, view: ModelView, code: str) -> None:
        self.activate_view(view)
        self.win.landmarks.select(code)
        if self.entry_of(view) is self.doc.base and not self.win.modes.confirm_base_edit(
            f"Moving {code} on the base", code
        ):
            self._drag_id = None
            return
        self._drag_id = self.doc.begin_drag()

    def marker_dragged(self, view: ModelView, code: str, hit: PickResult) -> None:
        entry = self.entry_of(view)
        if entry is None or self._drag_id is None:
            return
        self.doc.drag_landmark(entry, code, self.surface_point(entry, hit), self._drag_id)

    def marker_released(self) -> None:
        self._drag_id = None

    # -- cameras --------------------------------------------------------------------------
    def place_camera(self, view: ModelView, entry: ModelEntry, saved: bool = True) -> None:
        """Look at the model where the project's saved camera did (``saved``), else from
        the front of its face."""
        cam = entry.camera if saved else None
        if cam is not None:
            pose = (cam["position"], cam["focal_point"], cam["view_up"], cam.get("view_angle"))
        else:
            _, axes, _ = self.frame_or_box(entry)
            lms = entry.landmarks
            pose = scene.front_camera(
                axes, lms.points() if len(lms) >= 3 else None, entry.mesh.vertices
            )
        self._syncing = True
        try:
            view.set_camera_state(*pose)
        finally:
            self._syncing = False

    def set_camera(self, view: ModelView, pose: tuple) -> None:
        """Put ``view``'s camera at ``pose`` (position, focal point, up, angle) and render;
        a linked other view follows."""
        view.set_camera_state(*pose)
        view.render()

    def reset_cameras(self) -> None:
        for view in self.all_views():
            entry = self.entry_of(view)
            if entry is not None:
                self.place_camera(view, entry, saved=False)
                view.render()

    def store_cameras(self) -> None:
        """Write each shown model's camera into its entry (saved with the project)."""
        for view in self.all_views():
            entry = self._shown_entries.get(id(view))
            if entry is not None and view.has_mesh():
                self.store_camera(view, entry)

    def store_camera(self, view: ModelView, entry: ModelEntry) -> None:
        pos, foc, up, angle = view.camera_state()
        entry.camera = {
            "position": [float(x) for x in pos],
            "focal_point": [float(x) for x in foc],
            "view_up": [float(x) for x in up],
            "view_angle": float(angle),
        }

    def link_toggled(self, on: bool) -> None:
        self.win.cameras.link_shown(on)
        if on:
            self.camera_moved(self.win.base_view)

    def camera_moved(self, src: ModelView) -> None:
        """With the cameras linked, turn the other view the same way in its own frame."""
        if self._syncing or not self.win.act_link.isChecked():
            return
        dst = self.win.target_view if src is self.win.base_view else self.win.base_view
        a, b = self.entry_of(src), self.entry_of(dst)
        if a is None or b is None or not dst.has_mesh():
            return
        state = scene.linked_camera(self.frame_or_box(a), self.frame_or_box(b), src.camera_state())
        self._syncing = True
        try:
            dst.set_camera_state(*state)
            dst.render()
        finally:
            self._syncing = False
