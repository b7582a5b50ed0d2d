"""The main window: the base and the current target side by side, with the panels as docks.

Layout (restored from the last session by ``QSettings``): the base viewport on the left and
the current target on the right; landmarks docked on the left; the expression library on
the right; the rule editor, the measures, the clone residuals and the undo history tabbed
along the bottom.

The window is a view of :class:`~app.ui.document.Document`: every change goes through the
document's undo stack, and the window redraws from the document's signals.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QByteArray, QEventLoop, QSettings, QStandardPaths, Qt, QTimer
from PySide6.QtGui import QAction, QCloseEvent, QKeySequence
from PySide6.QtWidgets import (
    QApplication,
    QComboBox,
    QDockWidget,
    QFileDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QSplitter,
    QUndoView,
    QWidget,
)

from app.core.errors import InputError
from app.model.cloning import NeutralValues
from app.model.landmarks import SurfacePoint
from app.model.project import MissingMeshError, ModelEntry, Project, load_project, save_project
from app.render.sheets import OPENING_PAIRS, opening_lines
from app.ui import edits
from app.ui.dialogs import ExportDialog
from app.ui.document import Document, default_project, entry_from_mesh
from app.ui.modal import run_loop
from app.ui.panels.landmarks import LandmarkPanel
from app.ui.panels.library import LibraryPanel
from app.ui.panels.measures import MeasuresPanel
from app.ui.panels.residuals import ResidualsPanel
from app.ui.panels.rules import RuleEditor
from app.ui.preview import Preview
from app.ui.viewport import MeasureGlyph, ModelView, PickResult, ZoneGlyph
from app.ui.viewport.overlays import (
    SIDE_COLOURS,
    ZONE_COLOURS,
    ProposalGlyphs,
    confidence_colour,
)
from app.ui.workers import Job

APP_NAME = "Expression Cloning"
ORG_NAME = "expression-cloning"
AUTOSAVE_MS = 60_000
MAX_RECENT = 8
LAYOUT_VERSION = 2
MEASURE_COLOUR = (0.35, 0.35, 0.4)
MEASURE_SELECTED = (0.85, 0.0, 0.75)


def mesh_filter() -> str:
    from app.io.meshes import SUPPORTED_READ

    pats = " ".join(f"*{e}" for e in SUPPORTED_READ)
    return f"Meshes ({pats});;All files (*)"


def default_recovery_dir() -> Path:
    base = QStandardPaths.writableLocation(QStandardPaths.StandardLocation.AppDataLocation)
    return Path(base or Path.home() / ".expression-cloning") / "recovery"


def _frame_or_box(doc: Document, entry: ModelEntry):
    """(origin, axes rows, scale) of the face frame, or of the mesh's bounding box."""
    try:
        fr = doc.character(entry).frame
        return fr.origin, fr.axes, fr.scale
    except InputError:
        v = entry.mesh.vertices
        lo, hi = v.min(axis=0), v.max(axis=0)
        return (lo + hi) / 2, np.eye(3), float(np.linalg.norm(hi - lo)) * 0.3 or 1.0


class MainWindow(QMainWindow):
    """The authoring application's window."""

    def __init__(self, project: Project, settings: QSettings | None = None,
                 recovery_dir: Path | None = None, thumbnails: bool = True,
                 autosave_ms: int = AUTOSAVE_MS):
        super().__init__()
        self.settings = settings if settings is not None else QSettings(ORG_NAME, "app")
        self.recovery_dir = Path(recovery_dir) if recovery_dir else default_recovery_dir()
        self.doc = Document(project, self)
        self.preview = Preview(self.doc, self)
        self.jobs: list[Job] = []
        self.active_entry: ModelEntry = project.base
        self.selected_expression = ""
        self.selected_zone = 0
        self.selected_measure = ""
        self._drag_id: int | None = None
        self._syncing = False
        self._dirty_without_undo = False  # e.g. a recovered project
        self._dirty: dict[int, set[str]] = {}
        self._shut_down = False
        self._thumbnails = None
        self._shown_meshes: dict[str, object] = {}
        self._openings: dict[int, tuple] = {}  # entry id -> (key, line cells)
        self._frames: dict[str, tuple] = {}
        self.setWindowTitle(APP_NAME)
        self.setDockNestingEnabled(True)
        if thumbnails:
            from app.ui.viewport.thumbnails import ThumbnailRenderer
            self._thumbnails = ThumbnailRenderer()

        self._refresh_timer = QTimer(self)
        self._refresh_timer.setSingleShot(True)
        self._refresh_timer.setInterval(0)
        self._refresh_timer.timeout.connect(self._flush_refresh)
        self._build_views()
        self._build_docks()
        self._build_actions()
        self._build_menus()
        self._build_toolbar()
        self.status_label = QLabel("")
        self.statusBar().addPermanentWidget(self.status_label)
        self._connect()
        self._load_models(reset_cameras=True)
        self.resize(1560, 960)
        self._restore_layout()
        self._update_title()
        self._autosave = QTimer(self)
        self._autosave.setInterval(autosave_ms)
        self._autosave.timeout.connect(self.write_recovery)
        self._autosave.start()

    # ------------------------------------------------------------------------- construction
    def _build_views(self) -> None:
        self.base_view = ModelView("Base")
        self.target_view = ModelView("Target")
        self.target_box = QComboBox()
        self.target_box.setToolTip("The target shown on the right")
        self.target_box.setMinimumWidth(160)
        self.target_view.extra.insertWidget(1, self.target_box)
        self.split = QSplitter(Qt.Orientation.Horizontal)
        self.split.addWidget(self.base_view)
        self.split.addWidget(self.target_view)
        self.split.setChildrenCollapsible(False)
        self.split.setStretchFactor(0, 1)
        self.split.setStretchFactor(1, 1)
        self.setCentralWidget(self.split)

    def _dock(self, title: str, name: str, widget: QWidget, area) -> QDockWidget:
        d = QDockWidget(title, self)
        d.setObjectName(name)
        d.setWidget(widget)
        d.setAllowedAreas(Qt.DockWidgetArea.AllDockWidgetAreas)
        self.addDockWidget(area, d)
        return d

    def _build_docks(self) -> None:
        L, R, B = (Qt.DockWidgetArea.LeftDockWidgetArea, Qt.DockWidgetArea.RightDockWidgetArea,
                   Qt.DockWidgetArea.BottomDockWidgetArea)
        self.landmarks = LandmarkPanel(self.doc, start_job=self._start_job)
        self.library = LibraryPanel(self.doc, self.preview, self._thumbnails)
        self.rules = RuleEditor(self.doc)
        self.measures = MeasuresPanel(self.doc)
        self.residuals = ResidualsPanel()
        self.history = QUndoView(self.doc.stack)
        self.history.setEmptyLabel("Opened project")
        self.landmarks_dock = self._dock("Landmarks", "landmarks", self.landmarks, L)
        self.history_dock = self._dock("History", "history", self.history, B)
        self.library_dock = self._dock("Expression library", "library", self.library, R)
        self.rules_dock = self._dock("Rule editor", "rules", self.rules, B)
        self.measures_dock = self._dock("Measures", "measures", self.measures, B)
        self.residuals_dock = self._dock("Clone residuals", "residuals", self.residuals, B)
        self.tabifyDockWidget(self.rules_dock, self.measures_dock)
        self.tabifyDockWidget(self.measures_dock, self.residuals_dock)
        self.tabifyDockWidget(self.residuals_dock, self.history_dock)
        self.rules_dock.raise_()
        self.resizeDocks([self.landmarks_dock, self.library_dock], [330, 330],
                         Qt.Orientation.Horizontal)
        self.resizeDocks([self.rules_dock], [250], Qt.Orientation.Vertical)
        self._default_state = self.saveState(LAYOUT_VERSION)

    def _action(self, text: str, slot, shortcut=None, tip: str = "", checkable: bool = False,
                checked: bool = False) -> QAction:
        a = QAction(text, self)
        if shortcut is not None:
            a.setShortcut(QKeySequence(shortcut))
        if tip:
            a.setStatusTip(tip)
            a.setToolTip(tip)
        if checkable:
            a.setCheckable(True)
            a.setChecked(checked)
            a.toggled.connect(slot)
        else:
            a.triggered.connect(slot)
        return a

    def _build_actions(self) -> None:
        K = QKeySequence.StandardKey
        self.act_new = self._action("&New project…", self.new_project, K.New,
                                    "Start a project from a base mesh")
        self.act_open = self._action("&Open project…", self.open_dialog, K.Open)
        self.act_save = self._action("&Save", self.save, K.Save)
        self.act_save_as = self._action("Save &as…", self.save_as, K.SaveAs)
        self.act_import_target = self._action("&Import mesh as target…", self.import_target,
                                              "Ctrl+I", "Add a mesh (any readable format) as "
                                              "a target")
        self.act_import_base = self._action("Replace &base mesh…", self.import_base, None,
                                            "Use another mesh as the base")
        self.act_remove_target = self._action("Remove current target", self.remove_target)
        self.act_export = self._action("&Export…", self.export_dialog, "Ctrl+E",
                                       "Export targets × expressions to GLB / OBJ")
        self.act_quit = self._action("&Quit", self.close, K.Quit)
        self.act_undo = self.doc.stack.createUndoAction(self, "&Undo")
        self.act_undo.setShortcut(K.Undo)
        self.act_redo = self.doc.stack.createRedoAction(self, "&Redo")
        self.act_redo.setShortcut(K.Redo)
        self.act_next = self._action("&Next unplaced landmark", self.landmarks.select_next_unplaced,
                                     "N", "Select the next landmark that is not placed")
        self.act_delete_lm = self._action("&Delete landmark", self.landmarks.delete_selected,
                                          K.Delete)
        self.act_mirror_rl = self._action("Mirror landmarks right → left",
                                          lambda: self.landmarks.mirror("right"))
        self.act_mirror_lr = self._action("Mirror landmarks left → right",
                                          lambda: self.landmarks.mirror("left"))
        self.act_link = self._action("&Link cameras", self._link_toggled, "Ctrl+L",
                                     "Turn both views together (in each face's own frame)",
                                     checkable=True, checked=True)
        self.act_markers = self._action(
            "Landmar&ks", lambda _v: self.schedule_overlays(zones=False, measures=False,
                                                            markers=True),
            "Ctrl+M", "Show the landmark markers", checkable=True, checked=True)
        self.act_labels = self._action("Landmark &labels", self.landmarks.labels.setChecked,
                                       None, "Show landmark codes in the viewports",
                                       checkable=True, checked=True)
        self.act_zones = self._action("&Zones", lambda _v: self.schedule_overlays(measures=False),
                                      None,
                                      "Draw the selected expression's zones", checkable=True,
                                      checked=True)
        self.act_measures = self._action("All &measures",
                                         lambda _v: self.schedule_overlays(zones=False),
                                         None, "Draw every measure (else only the selected)",
                                         checkable=True, checked=False)
        self.act_reset_cam = self._action("&Reset cameras", lambda: self.reset_cameras(),
                                          "Ctrl+0")
        self.act_reset_layout = self._action("Reset &layout", self.reset_layout)
        self.act_new_expr = self._action("&New expression", self.library.new_expression)
        self.act_dup_expr = self._action("&Duplicate expression", self.library.duplicate)
        self.act_rename_expr = self._action("&Rename expression…", self.library.rename_dialog,
                                            "F2")
        self.act_delete_expr = self._action("De&lete expression", self.library.delete)
        self.act_record = self._action("Record &proportions on the base",
                                       self.library.record_all, "Ctrl+R")
        self.act_clone = self._action("&Clone selected to target",
                                      lambda: self.clone(self.library.clone_names()),
                                      "Ctrl+K")
        self.act_clone_all = self._action("Clone &all to target",
                                          lambda: self.clone(self.library.names()),
                                          "Ctrl+Shift+K")
        self.act_tool = self._action("Landmark &tool", self._tool_toggled, "L",
                                     "Click places the selected landmark; drag a marker to "
                                     "move it", checkable=True, checked=True)

    def _build_menus(self) -> None:
        mb = self.menuBar()
        f = mb.addMenu("&File")
        for a in (self.act_new, self.act_open):
            f.addAction(a)
        self.recent_menu = f.addMenu("Open &recent")
        self._fill_recent()
        f.addSeparator()
        for a in (self.act_save, self.act_save_as):
            f.addAction(a)
        f.addSeparator()
        for a in (self.act_import_target, self.act_import_base, self.act_remove_target):
            f.addAction(a)
        f.addSeparator()
        f.addAction(self.act_export)
        f.addSeparator()
        f.addAction(self.act_quit)
        e = mb.addMenu("&Edit")
        e.addAction(self.act_undo)
        e.addAction(self.act_redo)
        e.addSeparator()
        for a in (self.act_tool, self.act_next, self.act_delete_lm, self.act_mirror_rl,
                  self.act_mirror_lr):
            e.addAction(a)
        x = mb.addMenu("E&xpression")
        for a in (self.act_new_expr, self.act_dup_expr, self.act_rename_expr,
                  self.act_delete_expr):
            x.addAction(a)
        x.addAction(self.library.import_action)
        x.addSeparator()
        for a in (self.act_record, self.act_clone, self.act_clone_all):
            x.addAction(a)
        v = mb.addMenu("&View")
        for a in (self.act_link, self.act_markers, self.act_labels, self.act_zones,
                  self.act_measures, self.act_reset_cam):
            v.addAction(a)
        v.addSeparator()
        for d in (self.landmarks_dock, self.history_dock, self.library_dock, self.rules_dock,
                  self.measures_dock, self.residuals_dock):
            v.addAction(d.toggleViewAction())
        v.addSeparator()
        v.addAction(self.act_reset_layout)
        h = mb.addMenu("&Help")
        h.addAction(self._action("&Keyboard and mouse", self._help_keys, "F1"))
        h.addAction(self._action("&About", self._about))

    def _build_toolbar(self) -> None:
        tb = self.addToolBar("Main")
        tb.setObjectName("main_toolbar")
        tb.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
        # the Edit menu's undo/redo say what they undo; the toolbar's keep a fixed width
        self.tb_undo = self._action("Undo", self.doc.stack.undo)
        self.tb_redo = self._action("Redo", self.doc.stack.redo)
        for a, can, text in ((self.tb_undo, self.doc.stack.canUndoChanged,
                              self.doc.stack.undoTextChanged),
                             (self.tb_redo, self.doc.stack.canRedoChanged,
                              self.doc.stack.redoTextChanged)):
            a.setEnabled(False)
            can.connect(a.setEnabled)
            text.connect(lambda t, a=a: a.setToolTip(f"{a.text()} {t}".strip()))
        for a in (self.act_open, self.act_save, None, self.tb_undo, self.tb_redo, None,
                  self.act_tool, self.act_next, None, self.act_link, self.act_markers,
                  self.act_labels,
                  self.act_zones, self.act_measures, None, self.act_record, self.act_clone,
                  self.act_export):
            if a is None:
                tb.addSeparator()
            else:
                tb.addAction(a)

    def _connect(self) -> None:
        d = self.doc
        d.stack.cleanChanged.connect(lambda _c: self._update_title())
        d.stack.indexChanged.connect(lambda _i: self._update_title())
        d.models_changed.connect(lambda: self._load_models())
        d.current_target_changed.connect(lambda: self._load_models())
        d.project_replaced.connect(self._project_replaced)
        d.library_changed.connect(lambda _h: self.refresh_overlays())
        d.landmarks_changed.connect(self._landmarks_changed)
        d.proposals_changed.connect(
            lambda e: self._mark([v for v in [self.view_of(e)] if v is not None], "markers"))
        self.preview.changed.connect(self._schedule_refresh)
        self.preview.clones_changed.connect(self.refresh_overlays)
        self.library.selection_changed.connect(self._expression_selected)
        self.library.clone_requested.connect(self.clone)
        self.library.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
        self.library.job_started.connect(self._keep_job)
        self.rules.zone_selected.connect(self._zone_selected)
        self.rules.edited.connect(self._rule_edited)
        self.measures.measure_selected.connect(self._measure_selected)
        self.landmarks.selected_changed.connect(
            lambda _c: self.schedule_overlays(zones=False, measures=False, markers=True))
        self.landmarks.entry_chosen.connect(self._entry_chosen)
        self.landmarks.labels_toggled.connect(self._labels_toggled)
        self.target_box.activated.connect(self.doc.set_current_target)
        for view in (self.base_view, self.target_view):
            view.surface_clicked.connect(lambda hit, v=view: self._surface_clicked(v, hit))
            view.marker_pressed.connect(lambda code, v=view: self._marker_pressed(v, code))
            view.marker_dragged.connect(lambda code, hit, v=view: self._marker_dragged(v, code,
                                                                                        hit))
            view.marker_released.connect(lambda _c: self._marker_released())
            view.activated.connect(lambda v=view: self._view_activated(v))
            view.camera_moved.connect(lambda v=view: self._camera_moved(v))

    # --------------------------------------------------------------------------------- models
    def entry_of(self, view: ModelView) -> ModelEntry | None:
        return self.doc.base if view is self.base_view else self.doc.target

    def view_of(self, entry: ModelEntry | None) -> ModelView | None:
        if entry is None:
            return None
        if entry is self.doc.base:
            return self.base_view
        if entry is self.doc.target:
            return self.target_view
        return None

    def _load_models(self, reset_cameras: bool = False) -> None:
        """Put the base and the current target into the views (only what changed)."""
        self.target_box.blockSignals(True)
        self.target_box.clear()
        for t in self.doc.project.targets:
            self.target_box.addItem(t.name)
        self.target_box.setCurrentIndex(self.doc.project.current_target)
        self.target_box.setEnabled(bool(self.doc.project.targets))
        self.target_box.blockSignals(False)
        self.act_remove_target.setEnabled(bool(self.doc.project.targets))
        for key, view, entry in (("base", self.base_view, self.doc.base),
                                 ("target", self.target_view, self.doc.target)):
            view.title.setText(("Base: " if key == "base" else "Target: ")
                               + (entry.name if entry else "none — File ▸ Import mesh as "
                                  "target"))
            if entry is None:
                self._shown_meshes.pop(key, None)
                view.setEnabled(False)
                continue
            view.setEnabled(True)
            if self._shown_meshes.get(key) is not entry.mesh:
                mixer = self.preview.mixer(entry)
                view.set_mesh(mixer.neutral, entry.mesh.faces, mixer.neutral_normals)
                self._shown_meshes[key] = entry.mesh
                view.set_scale(_frame_or_box(self.doc, entry)[2])
                self._place_camera(view, entry)
            elif reset_cameras:
                self._place_camera(view, entry)
        if not any(self.active_entry is e for e in (self.doc.base, self.doc.target)):
            self.active_entry = self.doc.base
        self.landmarks.set_entry(self.active_entry)
        self._mark_active()
        self.refresh_all()

    def _project_replaced(self) -> None:
        self._shown_meshes.clear()
        self.active_entry = self.doc.base
        self.selected_expression = ""
        self._load_models(reset_cameras=True)
        self.residuals.clear()
        self._update_title()

    def _mark_active(self) -> None:
        for view in (self.base_view, self.target_view):
            active = self.entry_of(view) is self.active_entry
            view.header.setStyleSheet("background: #cfe3ff;" if active else "")

    def _view_activated(self, view: ModelView) -> None:
        entry = self.entry_of(view)
        if entry is not None and entry is not self.active_entry:
            self.active_entry = entry
            self.landmarks.set_entry(entry)
            self._mark_active()
            self.schedule_overlays(zones=False, measures=False, markers=True)

    def _entry_chosen(self, index: int) -> None:
        entries = self.doc.entries()
        if not 0 <= index < len(entries):
            return
        if index > 0 and index - 1 != self.doc.project.current_target:
            self.active_entry = entries[index]
            self.doc.set_current_target(index - 1)
        else:
            self._view_activated(self.base_view if index == 0 else self.target_view)

    # ------------------------------------------------------------------------------ refreshing
    # Redraws are coalesced: signals mark what is stale ("shape", "markers", "zones",
    # "measures") per view, and one zero-delay timer redraws it and renders each view once,
    # so a burst of slider moves or a macro of edits costs one frame.
    def _mark(self, views, *what: str) -> None:
        for v in views:
            self._dirty.setdefault(id(v), set()).update(what)
        self._refresh_timer.start()

    def _schedule_refresh(self, entry) -> None:
        view = self.view_of(entry)
        if view is not None:
            self._mark([view], "shape", "markers", "measures")

    def schedule_overlays(self, zones: bool = True, measures: bool = True,
                          markers: bool = False) -> None:
        what = [w for w, on in (("zones", zones), ("measures", measures),
                                ("markers", markers)) if on]
        self._mark([self.base_view, self.target_view], *what)

    def _flush_refresh(self) -> None:
        dirty, self._dirty = self._dirty, {}
        for view in (self.base_view, self.target_view):
            what = dirty.get(id(view))
            entry = self.entry_of(view)
            if not what or entry is None or not view.has_mesh():
                continue
            if "shape" in what:
                self._blend(view, entry)
            if "markers" in what:
                self.refresh_markers(view, render=False)
            if "zones" in what:
                view.set_zones(self._zone_glyphs(entry))
            if "measures" in what:
                view.set_measures(self._measure_glyphs(entry, view))
            view.render()

    def flush(self) -> None:
        """Apply pending redraws now (tests, screenshots)."""
        self._refresh_timer.stop()
        self._flush_refresh()

    def refresh_all(self) -> None:
        self._mark([self.base_view, self.target_view], "shape", "markers", "zones", "measures")

    def refresh_overlays(self) -> None:
        self.schedule_overlays()

    def _blend(self, view: ModelView, entry: ModelEntry) -> None:
        """Blend the preview mix into the view's own point and normal buffers."""
        pts, nrm = view.shape_buffers()
        if len(pts) != entry.mesh.n_vertices:
            return
        self.preview.blend_into(entry, pts, nrm)
        view.shape_modified()
        self._update_view_status(view, entry)

    def _update_view_status(self, view: ModelView, entry: ModelEntry) -> None:
        parts, problems = [], []
        for name, w in self.preview.active():
            p = self.preview.problem(entry, name)
            if p:
                problems.append(f"{name}: {p}")
                continue
            src = "" if entry is self.doc.base else f" ({self.preview.source(entry, name)})"
            if self.preview.busy(entry, name):
                src += " (updating…)"
            parts.append(f"{name} {round(w * 100)} %{src}")
        text = ", ".join(parts) if parts else "neutral"
        if problems:
            text += "  ⚠ " + problems[0]
        view.status.setText(text)
        view.status.setToolTip("\n".join([", ".join(parts) or "neutral", *problems]))

    def _landmark_positions(self, entry: ModelEntry, view: ModelView):
        """Codes and displayed positions of the entry's landmarks (they ride the preview)."""
        codes, pts, _ = self._landmark_frame(entry, view)
        return codes, pts

    def _landmark_frame(self, entry: ModelEntry, view: ModelView, lms=None):
        """Codes, displayed positions and displayed normals of the entry's landmarks (or of
        ``lms``, a code -> SurfacePoint mapping on that mesh)."""
        lms = entry.landmarks if lms is None else lms
        codes = list(lms)
        if not codes:
            return codes, np.zeros((0, 3)), np.zeros((0, 3))
        verts, normals = view.shape_buffers()
        faces = entry.mesh.faces
        pts = np.empty((len(codes), 3))
        nrm = np.zeros((len(codes), 3))
        for i, c in enumerate(codes):
            sp = lms[c]
            if sp.triangle is not None and sp.triangle < len(faces):
                corners = faces[sp.triangle]
                pts[i] = sp.barycentric @ verts[corners]
                nrm[i] = sp.barycentric @ normals[corners]
            else:
                pts[i] = sp.point
        return codes, pts, nrm

    def refresh_markers(self, view: ModelView | None = None, render: bool = True) -> None:
        views = [view] if view is not None else [self.base_view, self.target_view]
        selected = self.landmarks.selected()
        labels = self.landmarks.labels.isChecked()
        for v in views:
            entry = self.entry_of(v)
            if entry is None or not v.has_mesh():
                continue
            codes, pts, nrm = self._landmark_frame(entry, v)
            if not self.act_markers.isChecked():
                codes, pts, nrm = [], np.zeros((0, 3)), np.zeros((0, 3))
            cols = np.array([SIDE_COLOURS[self.doc.catalog[c].side] for c in codes]
                            ).reshape(-1, 3)
            sel = selected  # on the other model too: where the landmark is there
            v.set_landmarks(codes, pts, cols, sel, codes if labels else None, nrm,
                            self._proposal_glyphs(entry, v))
            v.set_opening_lines(self._opening_lines(entry))
            if render:
                v.render()

    def _opening_lines(self, entry: ModelEntry) -> np.ndarray:
        """The margins of the entry's mouth and eye openings, found again only when the mesh
        or the landmarks that decide them (lips' and lids' triangles) change."""
        key = (id(entry.mesh),) + tuple(
            (c, entry.landmarks[c].triangle) if c in entry.landmarks else (c, None)
            for pair in OPENING_PAIRS for c in pair)
        cached = self._openings.get(id(entry))
        if cached is None or cached[0] != key:
            try:
                cells = opening_lines(self.doc.character(entry))
            except InputError:  # e.g. a frame landmark missing: no lines yet
                cells = np.zeros(0, dtype=np.int64)
            cached = self._openings[id(entry)] = (key, cells)
        return cached[1]

    def _proposal_glyphs(self, entry: ModelEntry, view: ModelView) -> ProposalGlyphs | None:
        """The entry's proposed landmarks as drawn (riding the preview like the others)."""
        props = entry.proposals
        if not props or not self.act_markers.isChecked():
            return None
        order = [c for c in self.doc.catalog.codes if c in props]
        codes, pts, nrm = self._landmark_frame(entry, view, {c: props[c].point for c in order})
        length = np.linalg.norm(nrm, axis=1, keepdims=True)
        nrm = np.divide(nrm, length, out=np.zeros_like(nrm), where=length > 0)
        cols = np.array([confidence_colour(props[c].confidence) for c in codes]).reshape(-1, 3)
        return ProposalGlyphs(codes, pts, nrm, cols)

    def _zone_glyphs(self, entry: ModelEntry) -> list[ZoneGlyph]:
        name = self.selected_expression
        if not name or not self.act_zones.isChecked():
            return []
        lib = self.doc.library
        try:
            expr = lib.expression(name)
            char = self.doc.character(entry)
            values = NeutralValues(char, lib)
            clone = None if entry is self.doc.base else self.preview.clone_of(entry, name)
            out = []
            for k, rule in enumerate(expr.zones):
                scale, tilt = (1.0, (0.0, 0.0)) if clone is None else clone.params[k]
                z = char.build_zone(rule, values, scale, tilt)
                shape = (np.eye(3) * z.radius if z.metric is None
                         else np.linalg.inv(z.metric).T)
                path = z.path(24 if z.motion == "arc" else 1)
                out.append(ZoneGlyph(z.center, shape, path, ZONE_COLOURS[k % len(ZONE_COLOURS)],
                                     k == self.selected_zone))
            return out
        except (InputError, ValueError, KeyError):
            return []

    def _measure_glyphs(self, entry: ModelEntry, view: ModelView) -> list[MeasureGlyph]:
        lib = self.doc.library
        show_all = self.act_measures.isChecked()
        codes, pts = self._landmark_positions(entry, view)
        pos = dict(zip(codes, pts, strict=True))
        out = []
        try:
            fr = self.doc.character(entry).frame
        except InputError:
            fr = None
        for m in lib.measures:
            selected = m.name == self.selected_measure
            if not (show_all or selected) or any(c not in pos for c in m.landmarks):
                continue
            p = [pos[c] for c in m.landmarks]
            lines = []
            if m.kind == "distance":
                lines.append(np.array(p))
            elif m.kind == "axial" and fr is not None:
                ax = fr.axis(m.axis)
                foot = p[0] + ax * float(np.dot(p[1] - p[0], ax))
                lines += [np.array([p[0], foot]), np.array([foot, p[1]])]
            elif m.kind == "tangential":
                lines.append(self._surface_line(entry, view, m.landmarks))
            elif m.kind == "axis_angle" and fr is not None:
                ax = fr.axis(m.axis)
                length = float(np.linalg.norm(p[1] - p[0]))
                lines += [np.array(p), np.array([p[0], p[0] + ax * length]),
                          _arc(p[0], p[1] - p[0], ax, 0.35 * length)]
            elif m.kind == "angle":
                a, b, c = p
                r = 0.3 * min(np.linalg.norm(a - b), np.linalg.norm(c - b))
                lines += [np.array([b, a]), np.array([b, c]), _arc(b, a - b, c - b, r)]
            lines = [ln for ln in lines if ln is not None]
            out.append(MeasureGlyph(lines, MEASURE_SELECTED if selected else MEASURE_COLOUR,
                                    selected))
        return out

    def _surface_line(self, entry: ModelEntry, view: ModelView, codes) -> np.ndarray | None:
        """A tangential measure's surface path, carried along by the preview."""
        try:
            line = self.doc.character(entry).polyline(*codes)
        except (InputError, ValueError):
            return None
        _, idx = entry.mesh.kdtree.query(line)
        disp = view.displayed_vertices()[idx] - entry.mesh.vertices[idx]
        return line + disp

    def _landmarks_changed(self, entry, _code) -> None:
        view = self.view_of(entry)
        if view is not None:
            view.set_scale(_frame_or_box(self.doc, entry)[2])
            self._mark([view], "zones")

    # ------------------------------------------------------------------------------ selection
    def _expression_selected(self, name: str) -> None:
        self.selected_expression = name
        self.selected_zone = 0
        self.rules.set_expression(name)
        self.measures.set_expression(name)
        self.refresh_overlays()

    def _zone_selected(self, row: int) -> None:
        self.selected_zone = row
        self.schedule_overlays(measures=False)

    def _rule_edited(self, name: str) -> None:
        if self.preview.weights.get(name, 0.0) == 0.0:
            self.preview.set_weight(name, 1.0)

    def _measure_selected(self, name: str) -> None:
        self.selected_measure = name
        self.schedule_overlays(zones=False)

    def _labels_toggled(self, on: bool) -> None:
        self.act_labels.blockSignals(True)
        self.act_labels.setChecked(on)
        self.act_labels.blockSignals(False)
        self.schedule_overlays(zones=False, measures=False, markers=True)

    def _tool_toggled(self, on: bool) -> None:
        self.base_view.landmark_tool = on
        self.target_view.landmark_tool = on

    # -------------------------------------------------------------------------------- picking
    def _surface_point(self, entry: ModelEntry, hit: PickResult) -> SurfacePoint:
        """The hit as a point of the *neutral* surface (the view may show an expression)."""
        point = hit.on(entry.mesh.vertices, entry.mesh.faces)
        return SurfacePoint(point, hit.triangle, hit.barycentric)

    def _surface_clicked(self, view: ModelView, hit: PickResult) -> None:
        entry = self.entry_of(view)
        if entry is None:
            return
        self._view_activated(view)
        code = self.landmarks.selected()
        if not code:
            self.statusBar().showMessage("Select a landmark in the Landmarks panel, then click "
                                         "on the model.", 6000)
            return
        self.doc.place_landmark(entry, code, self._surface_point(entry, hit))
        self.statusBar().showMessage(f"Placed {code} on {entry.name} (triangle {hit.triangle})",
                                     4000)

    def _marker_pressed(self, view: ModelView, code: str) -> None:
        self._view_activated(view)
        self.landmarks.select(code)
        self._drag_id = self.doc.begin_drag()

    def _marker_dragged(self, view: ModelView, code: str, hit: PickResult) -> None:
        entry = self.entry_of(view)
        if entry is None or self._drag_id is None:
            return
        self.doc.drag_landmark(entry, code, self._surface_point(entry, hit), self._drag_id)

    def _marker_released(self) -> None:
        self._drag_id = None

    # -------------------------------------------------------------------------------- cameras
    def _place_camera(self, view: ModelView, entry: ModelEntry) -> None:
        origin, axes, scale = _frame_or_box(self.doc, entry)
        lms = entry.landmarks
        if len(lms) >= 3:
            pts = lms.points()
            centre = pts.mean(axis=0)
            extent = float(np.linalg.norm(pts - centre, axis=1).max())
        else:
            v = entry.mesh.vertices
            centre = (v.min(axis=0) + v.max(axis=0)) / 2
            extent = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) / 2
        d = 4.0 * max(extent, 1e-9)
        self._syncing = True
        try:
            view.set_camera_state(centre + axes[2] * d, centre, axes[1], 30.0)
        finally:
            self._syncing = False

    def reset_cameras(self) -> None:
        for view in (self.base_view, self.target_view):
            entry = self.entry_of(view)
            if entry is not None:
                self._place_camera(view, entry)
                view.render()

    def _link_toggled(self, on: bool) -> None:
        if on:
            self._camera_moved(self.base_view)

    def _camera_moved(self, src: ModelView) -> None:
        if self._syncing or not self.act_link.isChecked():
            return
        dst = self.target_view if src is self.base_view else self.base_view
        a, b = self.entry_of(src), self.entry_of(dst)
        if a is None or b is None or not dst.has_mesh():
            return
        o1, A1, s1 = _frame_or_box(self.doc, a)
        o2, A2, s2 = _frame_or_box(self.doc, b)
        pos, foc, up, angle = src.camera_state()

        def point(p):
            return o2 + (((p - o1) @ A1.T) * (s2 / s1)) @ A2

        def vec(v):
            return (v @ A1.T) @ A2

        self._syncing = True
        try:
            dst.set_camera_state(point(pos), point(foc), vec(up), angle)
            dst.render()
        finally:
            self._syncing = False

    # -------------------------------------------------------------------------------- cloning
    def _start_job(self, title: str, fn, on_done, dialog: bool = True) -> Job:
        job = Job(self, title, fn, on_done, on_error=lambda e, tb: self._job_failed(title, e, tb),
                  on_cancel=lambda: self.statusBar().showMessage(f"{title}: cancelled", 5000),
                  dialog=dialog)
        self.jobs.append(job)
        job.finished.connect(lambda j=job: self.jobs.remove(j) if j in self.jobs else None)
        return job

    def _keep_job(self, job: Job) -> None:
        """Hold a panel's job until it ends (and cancel it at shutdown)."""
        if job.done:
            return
        self.jobs.append(job)
        job.finished.connect(lambda j=job: self.jobs.remove(j) if j in self.jobs else None)

    def _job_failed(self, title: str, exc: BaseException, tb: str) -> None:
        if isinstance(exc, InputError):
            text = str(exc)
        else:
            text = f"internal error ({type(exc).__name__}: {exc})"
            print(tb, file=sys.stderr)
        self.error_dialog(title, text)

    def error_dialog(self, title: str, text: str) -> None:
        self.statusBar().showMessage(f"{title}: {text}", 10000)
        box = QMessageBox(QMessageBox.Icon.Critical, title, text, QMessageBox.StandardButton.Ok,
                          self)
        box.setObjectName("error_dialog")
        box.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        box.open()  # not a modal loop: it would block tests and the autosave
        self._last_error = box

    def wait_for(self, title: str, fn) -> dict:
        """Run ``fn()`` in a worker while the window keeps running (a local event loop, as a
        modal dialog has); returns ``{"result": ...}``, ``{"error": exc}`` or ``{}``."""
        got: dict = {}
        loop = QEventLoop(self)

        def finish(**kw):
            got.update(kw)
            loop.quit()

        job = Job(self, title, lambda _p: fn(), on_done=lambda r: finish(result=r),
                  on_error=lambda e, _tb: finish(error=e), on_cancel=lambda: finish(),
                  min_duration_ms=500)
        self.jobs.append(job)
        job.finished.connect(lambda j=job: self.jobs.remove(j) if j in self.jobs else None)
        if not job.done:
            run_loop(loop)
        return got

    def clone(self, names: list[str]) -> Job | None:
        """Clone the named expressions onto the current target, in a worker thread."""
        target = self.doc.target
        if target is None:
            self.error_dialog("Clone", "There is no target: import a mesh as a target first.")
            return None
        lib = self.doc.library
        names = [n for n in names if n in lib.expression_names()]
        if not names:
            return None
        char = self.doc.character(target)
        keys = {n: self.preview.clone_key(target, n) for n in names}
        from app.jobs import clone_to_target

        def work(progress):
            return clone_to_target(lib, char, names, progress)

        def done(result):
            live = any(t is target for t in self.doc.project.targets)
            for c in result.clones:
                if live:
                    self.preview.store_clone(target, keys[c.expression], c)
            self.residuals.show_results(target.name, result.clones)
            self.residuals_dock.raise_()
            ok = sum(c.ok for c in result.clones)
            self.statusBar().showMessage(f"Cloned {len(result.clones)} expression(s) onto "
                                         f"{target.name}: {ok} within tolerance", 8000)

        return self._start_job(f"Cloning onto {target.name}", work, done)

    # -------------------------------------------------------------------------------- projects
    def project_name(self) -> str:
        p = self.doc.project.path
        return Path(p).name if p else "untitled"

    def is_modified(self) -> bool:
        return self._dirty_without_undo or not self.doc.stack.isClean()

    def _update_title(self) -> None:
        self.setWindowTitle(f"{self.project_name()}[*] — {APP_NAME}")
        self.setWindowModified(self.is_modified())
        self.status_label.setText(f"{len(self.doc.project.targets)} target(s), "
                                  f"{len(self.doc.library.expressions)} expressions")

    def maybe_save(self) -> bool:
        """Ask about unsaved changes; False if the user cancels."""
        if not self.is_modified():
            return True
        answer = QMessageBox.question(
            self, APP_NAME, f"Save the changes to {self.project_name()}?",
            QMessageBox.StandardButton.Save | QMessageBox.StandardButton.Discard
            | QMessageBox.StandardButton.Cancel, QMessageBox.StandardButton.Save)
        if answer == QMessageBox.StandardButton.Cancel:
            return False
        if answer == QMessageBox.StandardButton.Save:
            return self.save()
        return True

    def save(self) -> bool:
        if self.doc.project.path is None:
            return self.save_as()
        return self.save_to(Path(self.doc.project.path))

    def save_as(self) -> bool:
        start = str(self.doc.project.path or Path.home() / "project.json")
        path, _ = QFileDialog.getSaveFileName(self, "Save project", start,
                                              "Projects (*.json);;All files (*)")
        if not path:
            return False
        if not path.endswith(".json"):
            path += ".json"
        return self.save_to(Path(path))

    def save_to(self, path: Path) -> bool:
        try:
            save_project(path, self.doc.project)
        except (InputError, OSError) as exc:
            self.error_dialog("Save failed", f"{path}: {exc}")
            return False
        self.doc.stack.setClean()
        self._dirty_without_undo = False
        self.clear_recovery()
        self.add_recent(path)
        self._update_title()
        self.statusBar().showMessage(f"Saved {path}", 5000)
        return True

    def load(self, path: Path, ask=None) -> bool:
        """Open a project; a mesh that has moved is asked for (``ask(mesh_path) -> path``)."""
        ask = ask or self._ask_for_mesh
        relocated: dict = {}
        while True:
            got = self.wait_for(f"Opening {Path(path).name}",
                                lambda r=dict(relocated): load_project(path, relocated=r))
            if "result" in got:
                project = got["result"]
                break
            exc = got.get("error")
            if isinstance(exc, MissingMeshError):
                new = ask(exc.mesh_path)
                if not new:
                    return False
                relocated[exc.json_path] = Path(new)
            elif exc is None:  # cancelled
                return False
            else:
                self.error_dialog("Cannot open project", str(exc) if isinstance(
                    exc, InputError) else f"{path}: {type(exc).__name__}: {exc}")
                return False
        self.doc.set_project(project)
        self._dirty_without_undo = bool(relocated)  # the new mesh locations are unsaved
        self.add_recent(path)
        self._update_title()
        return True

    def _ask_for_mesh(self, missing: Path) -> str:
        QMessageBox.information(self, "Mesh not found",
                                f"The mesh {missing} is not where the project says. "
                                "Please show where it is now.")
        path, _ = QFileDialog.getOpenFileName(self, f"Where is {Path(missing).name}?",
                                              str(Path(missing).parent), mesh_filter())
        return path

    def open_dialog(self) -> None:
        if not self.maybe_save():
            return
        path, _ = QFileDialog.getOpenFileName(self, "Open project", str(Path.home()),
                                              "Projects (*.json);;All files (*)")
        if path:
            self.load(Path(path))

    def new_project(self) -> None:
        if not self.maybe_save():
            return
        path, _ = QFileDialog.getOpenFileName(self, "New project: choose the base mesh",
                                              str(Path.home()), mesh_filter())
        if path:
            self.new_from_mesh(Path(path))

    def new_from_mesh(self, path: Path) -> Job:
        from app.io.meshes import read_mesh

        lib = self.doc.library

        def done(entry):
            self.doc.set_project(Project(entry, [], lib, None, 0))
            self._update_title()

        return self._start_job(f"Reading {path.name}",
                               lambda _p: entry_from_mesh(path, read_mesh(path), name="base"),
                               done)

    # recent files
    def recent(self) -> list[str]:
        v = self.settings.value("recent", [])
        if isinstance(v, str):
            v = [v]
        return [p for p in (v or []) if p]

    def add_recent(self, path: Path) -> None:
        p = str(Path(path).resolve())
        items = [p] + [q for q in self.recent() if q != p]
        self.settings.setValue("recent", items[:MAX_RECENT])
        self._fill_recent()

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        items = self.recent()
        for p in items:
            a = self.recent_menu.addAction(p)
            a.triggered.connect(lambda _c=False, p=p: self._open_recent(p))
        self.recent_menu.setEnabled(bool(items))

    def _open_recent(self, path: str) -> None:
        if self.maybe_save():
            self.load(Path(path))

    # autosave / recovery
    def recovery_file(self) -> Path:
        return self.recovery_dir / "recovery.json"

    def write_recovery(self) -> bool:
        """Write the unsaved state beside the settings (not over the user's file)."""
        if not self.is_modified():
            return False
        from app.io.atomic import atomic_write_text
        from app.model.project import write_project

        f = self.recovery_file()
        try:
            f.parent.mkdir(parents=True, exist_ok=True)
            write_project(f, self.doc.project)
            meta = {"project_path": str(self.doc.project.path) if self.doc.project.path
                    else None, "time": time.strftime("%Y-%m-%d %H:%M:%S")}
            atomic_write_text(f.with_suffix(".meta.json"), json.dumps(meta) + "\n")
        except (InputError, OSError) as exc:
            self.statusBar().showMessage(f"Autosave failed: {exc}", 8000)
            return False
        return True

    def clear_recovery(self) -> None:
        for f in (self.recovery_file(), self.recovery_file().with_suffix(".meta.json")):
            f.unlink(missing_ok=True)

    def recovery_available(self) -> dict | None:
        f = self.recovery_file()
        if not f.exists():
            return None
        try:
            meta = json.loads(f.with_suffix(".meta.json").read_text())
        except (OSError, ValueError):
            meta = {"project_path": None, "time": "?"}
        return meta

    def offer_recovery(self, answer=None) -> bool:
        """After a crash: offer the autosaved state. ``answer`` skips the question (tests)."""
        meta = self.recovery_available()
        if meta is None:
            return False
        if answer is None:
            name = Path(meta["project_path"]).name if meta.get("project_path") else "untitled"
            answer = QMessageBox.question(
                self, "Recover unsaved work",
                f"{APP_NAME} did not close normally. Recover the unsaved changes to {name} "
                f"from {meta.get('time', '?')}?") == QMessageBox.StandardButton.Yes
        if not answer:
            self.clear_recovery()
            return False
        got = self.wait_for("Recovering", lambda: load_project(self.recovery_file()))
        if "result" not in got:
            if got.get("error") is not None:
                self.error_dialog("Recovery failed", str(got["error"]))
            return False
        project = got["result"]
        project.path = Path(meta["project_path"]) if meta.get("project_path") else None
        self.doc.set_project(project)
        self._dirty_without_undo = True
        self._update_title()
        return True

    # ---------------------------------------------------------------------- import and export
    def _read_entry_job(self, path: Path, done) -> Job:
        from app.io.meshes import read_mesh

        return self._start_job(f"Reading {path.name}",
                               lambda _p: entry_from_mesh(path, read_mesh(path)), done)

    def import_target(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Import mesh as target", str(Path.home()),
                                              mesh_filter())
        if path:
            self.import_target_path(Path(path))

    def import_target_path(self, path: Path) -> Job:
        def done(entry):
            names = {t.name for t in self.doc.project.targets} | {self.doc.base.name}
            entry.name = edits.unique_name(names, entry.name)
            self.doc.add_target(entry)
            self.active_entry = entry
            self.landmarks.set_entry(entry)
            self._mark_active()

        return self._read_entry_job(path, done)

    def import_base(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Replace base mesh", str(Path.home()),
                                              mesh_filter())
        if path:
            self.import_base_path(Path(path))

    def import_base_path(self, path: Path) -> Job:
        def done(entry):
            entry.name = "base"
            self.doc.replace_base(entry)

        return self._read_entry_job(path, done)

    def remove_target(self) -> None:
        if self.doc.project.targets:
            self.doc.remove_target(self.doc.project.current_target)

    def export_dialog(self) -> None:
        if not self.doc.project.targets:
            self.error_dialog("Export", "There is no target to export: import a mesh as a "
                              "target first.")
            return
        folder = self.settings.value("export_folder", str(Path.home() / "exports"))
        d = ExportDialog([t.name for t in self.doc.project.targets],
                         self.doc.target.name if self.doc.target else None,
                         self.doc.library.expression_names(), str(folder), self,
                         with_residuals=self.doc.project.residuals.names(self.doc.library),
                         residuals_on=self.preview.with_residuals)
        if run_loop(d):
            c = d.choices()
            self.settings.setValue("export_folder", str(c["folder"]))
            self.export(c["targets"], c["expressions"], c["folder"], glb=c["glb"], obj=c["obj"],
                        ply=c["ply"], library=c["library"], residuals=c["residuals"])

    def export(self, targets: list[str], expressions: list[str], folder: Path,
               glb: bool = True, obj: bool = False, ply: bool = False,
               library: bool = True, residuals: bool = False) -> Job | None:
        """Clone and write the chosen targets × expressions, in a worker thread; with
        ``residuals``, the project's kept per-vertex residuals are added (not rules)."""
        from app.core.errors import MeshError
        from app.jobs import clone_to_target, export_target
        from app.model.library import save_library

        lib = self.doc.library
        chars = [self.doc.character(t) for t in self.doc.project.targets if t.name in targets]
        names = [n for n in lib.expression_names() if n in expressions]
        if not chars or not (names or library):
            return None
        folder = Path(folder)
        store = self.doc.project.residuals if residuals else None

        def work(progress):
            written = []
            total = len(chars) * len(names)
            if library:
                p = folder / "library.json"
                save_library(p, lib)
                written.append(p)
            for i, char in enumerate(chars):
                if not names:
                    break
                try:
                    res = clone_to_target(lib, char, names, progress, offset=i * len(names),
                                          total=total, residuals=store)
                except InputError as exc:
                    raise InputError(f"{char.name}: {exc}") from None
                try:
                    written += export_target(res, folder, glb=glb, obj=obj, ply=ply)
                except MeshError:
                    raise
                except OSError as exc:
                    raise InputError(f"{folder}: {exc}") from None
            progress(total, total, "done")
            return written

        def done(written):
            self.last_export = written
            self.statusBar().showMessage(f"Exported {len(written)} file(s) to {folder}", 10000)

        return self._start_job("Exporting", work, done)

    # ---------------------------------------------------------------------------- lifetime
    def _restore_layout(self) -> None:
        geo = self.settings.value("geometry")
        state = self.settings.value("state")
        if isinstance(geo, QByteArray | bytes):
            self.restoreGeometry(geo)
        if isinstance(state, QByteArray | bytes):
            self.restoreState(state, LAYOUT_VERSION)
        split = self.settings.value("split")
        if isinstance(split, QByteArray | bytes):
            self.split.restoreState(split)
        link = self.settings.value("link_cameras")
        if link is not None:
            self.act_link.setChecked(str(link).lower() in ("true", "1"))

    def save_layout(self) -> None:
        self.settings.setValue("geometry", self.saveGeometry())
        self.settings.setValue("state", self.saveState(LAYOUT_VERSION))
        self.settings.setValue("split", self.split.saveState())
        self.settings.setValue("link_cameras", self.act_link.isChecked())
        self.settings.sync()

    def reset_layout(self) -> None:
        self.restoreState(self._default_state, LAYOUT_VERSION)
        for d in (self.landmarks_dock, self.history_dock, self.library_dock, self.rules_dock,
                  self.measures_dock, self.residuals_dock):
            d.show()

    def _help_keys(self) -> None:
        rows = [
            ("Click on a model", "place the landmark selected in the Landmarks panel there"),
            ("Drag a landmark marker", "move it along the surface (one undo step); a proposed "
             "one (a ring) is confirmed where it is dropped"),
            ("A", "accept the selected proposed landmark (Landmarks panel: accept or reject "
             "one or all, detect, propose from picks)"),
            ("Drag elsewhere", "turn the camera; wheel: zoom; middle drag: pan"),
            ("N", "next landmark that is not placed"),
            ("Delete", "remove the selected landmark"),
            ("L", "landmark tool on / off (off: clicks only turn the camera)"),
            ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo (the History tab lists every step)"),
            ("Ctrl+L", "link the two cameras (each in its own face frame)"),
            ("Ctrl+M", "landmark markers on / off"),
            ("Ctrl+0", "reset the cameras to the front views"),
            ("Ctrl+R", "record the proportions of every expression on the base"),
            ("Ctrl+K / Ctrl+Shift+K", "clone the selected / every expression onto the target"),
            ("Ctrl+E", "export targets × expressions (GLB morph targets, OBJ, PLY)"),
            ("F2", "rename the selected expression"),
        ]
        text = "<table cellspacing='6'>" + "".join(
            f"<tr><td><b>{k}</b></td><td>{v}</td></tr>" for k, v in rows) + "</table>"
        QMessageBox.information(self, "Keyboard and mouse", text)

    def _about(self) -> None:
        QMessageBox.about(self, APP_NAME, f"<b>{APP_NAME}</b><p>Expression cloning by "
                          "anthropometric proportions and moving spherical influence zones.</p>")

    def shutdown(self) -> None:
        """Stop jobs and timers and release the GL resources (before the window dies)."""
        if self._shut_down:
            return
        self._shut_down = True
        for sig in (self.doc.stack.cleanChanged, self.doc.stack.indexChanged):
            try:  # the stack outlives the window's C++ side while it is destroyed
                sig.disconnect()
            except (RuntimeError, TypeError):
                pass
        self._autosave.stop()
        self._refresh_timer.stop()
        self.library.stop_thumbnails()
        for job in list(self.jobs):
            job.cancel()
            job.thread.quit()
            job.thread.wait(10000)
        self.preview.close()
        if self._thumbnails is not None:
            self._thumbnails.close()
            self._thumbnails = None
        self.base_view.close_plotter()
        self.target_view.close_plotter()

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802
        if not self.maybe_save():
            event.ignore()
            return
        self.save_layout()
        self.clear_recovery()
        self.shutdown()
        event.accept()


def _arc(centre, u, v, radius: float, n: int = 16) -> np.ndarray | None:
    """An arc of ``radius`` about ``centre`` from direction ``u`` to ``v``."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu < 1e-12 or nv < 1e-12:
        return None
    u, v = u / nu, v / nv
    ang = float(np.arccos(np.clip(np.dot(u, v), -1, 1)))
    w = v - np.dot(v, u) * u
    if np.linalg.norm(w) < 1e-9:
        return None
    w /= np.linalg.norm(w)
    t = np.linspace(0, ang, n)
    return centre + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * w)


def open_startup_project(path: str | None, parent=None) -> Project | None:
    """The project to start with: ``path``, else the bundled default."""
    if path:
        try:
            return load_project(path)
        except MissingMeshError:
            return None  # the window asks for the mesh (see MainWindow.load)
        except InputError as exc:
            QMessageBox.critical(parent, APP_NAME, f"Cannot open project: {exc}")
    try:
        return default_project()
    except InputError as exc:
        QMessageBox.critical(parent, APP_NAME, f"Cannot open the default project: {exc}")
        return None


def _install_excepthook(win: MainWindow) -> None:
    """A bug in a slot is reported in one line in the status bar and a dialog (the
    traceback goes to stderr) instead of passing unnoticed; the window keeps working."""
    import traceback

    def hook(kind, value, tb):
        traceback.print_exception(kind, value, tb)
        try:
            win.error_dialog("Internal error", f"{kind.__name__}: {value} — please report it "
                             "(the details are on the terminal)")
        except RuntimeError:  # the window is gone
            pass

    sys.excepthook = hook


def run(project_path: str | None = None) -> int:
    """Start the application (``python main.py [PROJECT]``)."""
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setOrganizationName(ORG_NAME)
    app.setApplicationName(APP_NAME)
    project = open_startup_project(project_path)
    missing_mesh_path = None
    if project is None and project_path:
        missing_mesh_path = Path(project_path)
        try:
            project = default_project()
        except InputError:
            project = None
    if project is None:
        mesh, _ = QFileDialog.getOpenFileName(None, "Choose a base mesh", str(Path.home()),
                                              mesh_filter())
        if not mesh:
            return 1
        from app.io.meshes import read_mesh
        try:
            project = Project(entry_from_mesh(mesh, read_mesh(mesh), name="base"))
        except InputError as exc:
            QMessageBox.critical(None, APP_NAME, str(exc))
            return 1
    win = MainWindow(project)
    _install_excepthook(win)
    win.show()
    if missing_mesh_path is not None:
        win.load(missing_mesh_path)
    win.offer_recovery()
    return run_loop(app)
