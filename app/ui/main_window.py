"""The main window: the base and the current target side by side, with the panels as docks.

The window is a view of :class:`~app.ui.document.Document`: every change goes through the
document's undo stack, and the window redraws from the document's signals. It composes the
parts of :mod:`app.ui.window` (layout, actions, views, scene, tasks, files, export) and wires
the signals between them; ``run()`` is what ``python main.py`` starts.
"""

from __future__ import annotations

import sys
from pathlib import Path

from PySide6.QtCore import QSettings, Qt, QTimer
from PySide6.QtGui import QCloseEvent, QDragEnterEvent, QDropEvent
from PySide6.QtWidgets import QApplication, QFileDialog, QLabel, QMainWindow, QMessageBox

from app.core.errors import InputError
from app.model.project import MissingMeshError, ModelEntry, Project, load_project
from app.ui.document import Document, default_project, entry_from_mesh
from app.ui.modal import run_loop
from app.ui.preview import Preview
from app.ui.viewport import ModelView
from app.ui.window import APP_NAME, ORG_NAME, actions, drops, layout
from app.ui.window.cameras import Cameras
from app.ui.window.export import Exporter
from app.ui.window.files import ProjectFiles, default_recovery_dir, mesh_filter
from app.ui.window.modes import ToolModes
from app.ui.window.scene_controller import SceneController
from app.ui.window.symmetric import SymmetricEditing
from app.ui.window.tasks import Tasks
from app.ui.window.views import ViewController
from app.ui.window.zone_tool import ZoneTool
from app.ui.workers import Job

AUTOSAVE_MS = 60_000


class MainWindow(QMainWindow):
    """The authoring application's window.

    Its parts: :attr:`tasks` (jobs, error dialogs), :attr:`views` (the models in the
    viewports, picking, cameras), :attr:`scene` (redraws and overlays), :attr:`files`
    (projects on disk, autosave) and :attr:`exporter` (clone, export); the widgets are
    attributes (``base_view``, ``landmarks``, ``landmarks_dock``, ``act_*``, ...).
    """

    def __init__(
        self,
        project: Project,
        settings: QSettings | None = None,
        recovery_dir: Path | None = None,
        thumbnails: bool = True,
        autosave_ms: int = AUTOSAVE_MS,
        quick_start: bool = False,
    ):
        super().__init__()
        self.settings = settings if settings is not None else QSettings(ORG_NAME, "app")
        self.recovery_dir = Path(recovery_dir) if recovery_dir else default_recovery_dir()
        self.doc = Document(project, self)
        self.preview = Preview(self.doc, self)
        self._shut_down = False
        self._thumbnails = None
        self.setWindowTitle(APP_NAME)
        self.setDockNestingEnabled(True)
        self.setAcceptDrops(True)  # projects and meshes dropped on the window
        if thumbnails:
            from app.ui.viewport.thumbnails import ThumbnailRenderer

            self._thumbnails = ThumbnailRenderer()

        self.tasks = Tasks(self)
        self.views = ViewController(self, project.base)
        self.scene = SceneController(self)
        self.files = ProjectFiles(self, self.settings, self.recovery_dir)
        self.exporter = Exporter(self, self.settings)
        layout.build_views(self)
        self.modes = ToolModes(self)
        self.zone_tool = ZoneTool(self)
        self.symmetric = SymmetricEditing(self)
        self.cameras = Cameras(self)
        # quick_start (python main.py): what the first window can do without (the library's
        # states and thumbnails) waits until it is on the screen (see showEvent)
        self._quick_start = quick_start
        self._default_state = layout.build_docks(self, self._thumbnails, deferred=quick_start)
        actions.build_actions(self)
        actions.build_menus(self)
        layout.build_toolbar(self)
        self.status_label = QLabel("")
        self.statusBar().addPermanentWidget(self.status_label)
        self.statusBar().addPermanentWidget(self.modes.label)
        self._connect()
        self.views.load_models(reset_cameras=True)
        self.resize(1560, 960)
        layout.restore_layout(self, self.settings)
        self.cameras.link_shown(self.act_link.isChecked())
        self.files.update_title()
        self.files.start_autosave(autosave_ms)

    def showEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        super().showEvent(event)
        if self._quick_start:
            self._quick_start = False
            self._when_exposed(self.library.start)

    def _when_exposed(self, then, tries: int = 100) -> None:
        """Run ``then`` once the native window is mapped and painted (or after a second)."""
        handle = self.windowHandle()
        if tries <= 0 or (handle is not None and handle.isExposed()):
            QTimer.singleShot(0, then)
        else:
            QTimer.singleShot(10, lambda: self._when_exposed(then, tries - 1))

    def _connect(self) -> None:
        d, views, scene, files = self.doc, self.views, self.scene, self.files
        d.stack.cleanChanged.connect(lambda _c: files.update_title())
        d.stack.indexChanged.connect(lambda _i: files.update_title())
        d.models_changed.connect(lambda: views.load_models())
        d.current_target_changed.connect(lambda: views.load_models())
        d.project_replaced.connect(self._project_replaced)
        d.library_changed.connect(lambda _h: scene.refresh_overlays())
        d.landmarks_changed.connect(scene.landmarks_changed)
        d.proposals_changed.connect(
            lambda e: scene.mark([v for v in [views.view_of(e)] if v is not None], "markers")
        )
        self.preview.changed.connect(scene.schedule_refresh)
        self.preview.clones_changed.connect(scene.refresh_overlays)
        self.library.selection_changed.connect(scene.expression_selected)
        self.library.clone_requested.connect(self.exporter.clone)
        self.library.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
        self.library.job_started.connect(self.tasks.keep_job)
        self.timeline.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
        self.rules.zone_selected.connect(scene.zone_selected)
        self.rules.zone_selected.connect(lambda _r: self.zone_tool.refresh())
        self.library.selection_changed.connect(lambda _n: self.zone_tool.refresh())
        self.act_zones.toggled.connect(lambda _on: self.zone_tool.refresh())
        self.rules.edited.connect(scene.rule_edited)
        self.measures.measure_selected.connect(scene.measure_selected)
        self.landmarks.selected_changed.connect(
            lambda _c: scene.schedule_overlays(zones=False, measures=False, markers=True)
        )
        self.landmarks.entry_chosen.connect(views.entry_chosen)
        self.landmarks.labels_toggled.connect(scene.labels_toggled)
        self.landmarks.cure_requested.connect(lambda _cure: self.cut_openings())
        self.target_box.activated.connect(self.doc.set_current_target)
        # a target of an opened project that had clones gets them again when it is shown
        d.current_target_changed.connect(self._clone_again_if_needed)
        for view in views.all_views():
            view.surface_clicked.connect(lambda hit, v=view: views.surface_clicked(v, hit))
            view.marker_pressed.connect(lambda code, v=view: views.marker_pressed(v, code))
            view.marker_dragged.connect(
                lambda code, hit, v=view: views.marker_dragged(v, code, hit)
            )
            view.marker_released.connect(lambda _c: views.marker_released())
            view.marker_hovered.connect(lambda code, at, v=view: views.marker_hovered(v, code, at))
            view.activated.connect(lambda v=view: views.activate_view(v))
            view.camera_moved.connect(lambda v=view: views.camera_moved(v))

    def _clone_again_if_needed(self) -> None:
        t = self.doc.target
        if (
            t is not None
            and t.cloned
            and not any(self.preview.clone_of(t, n) is not None for n in t.cloned)
        ):
            self.files.clone_again()

    def _project_replaced(self) -> None:
        self.views.project_replaced()
        self.scene.selected_expression = ""
        self.views.load_models(reset_cameras=True)
        self.residuals.clear()
        self.files.update_title()

    # -- the window's public face (tests, tools, the excepthook) --------------------------
    @property
    def jobs(self) -> list[Job]:
        return self.tasks.jobs

    @property
    def active_entry(self) -> ModelEntry:
        return self.views.active_entry

    @property
    def last_export(self) -> list[Path] | None:
        return self.exporter.last_export

    @property
    def last_error(self) -> QMessageBox | None:
        return self.tasks.last_error

    def error_dialog(self, title: str, text: str) -> None:
        self.tasks.error_dialog(title, text)

    def activate_view(self, view: ModelView) -> None:
        self.views.activate_view(view)

    def flush(self) -> None:
        """Apply pending redraws now (tests, screenshots)."""
        self.scene.flush()

    def refresh_markers(self, view: ModelView | None = None, render: bool = True) -> None:
        self.scene.refresh_markers(view, render)

    def reset_cameras(self) -> None:
        self.views.reset_cameras()

    def clone(self, names: list[str]) -> Job | None:
        return self.exporter.clone(names)

    def export(self, *args, **kw) -> Job | None:
        """See :meth:`app.ui.window.export.Exporter.export`."""
        return self.exporter.export(*args, **kw)

    def import_target_path(self, path: Path) -> Job:
        return self.files.import_target_path(path)

    def new_from_mesh(self, path: Path) -> Job:
        return self.files.new_from_mesh(path)

    def cut_openings(self, entry: ModelEntry | None = None):
        """Open **Cut openings…** on ``entry`` (default: the model the Landmarks panel shows)
        and start its first preview; returns the dialog (shown, not modal-looped)."""
        from app.ui.openings_dialog import CutOpeningsDialog

        entry = entry or self.landmarks.entry or self.doc.target
        if entry is None:
            return None
        closed = self.landmarks.closed_openings()
        dialog = CutOpeningsDialog(
            self.doc,
            entry,
            preview=lambda mesh: self.views.preview_mesh(entry, mesh),
            closed=closed if entry is self.landmarks.entry else (),
            parent=self,
            keep_job=self.tasks.keep_job,
        )
        self.cut_dialog = dialog
        dialog.setWindowModality(Qt.WindowModality.WindowModal)
        dialog.show()
        dialog.run_preview()
        return dialog

    def save(self) -> bool:
        return self.files.save()

    def save_to(self, path: Path) -> bool:
        return self.files.save_to(path)

    def load(self, path: Path, ask=None) -> bool:
        return self.files.load(path, ask)

    def recent(self) -> list[str]:
        return self.files.recent()

    def write_recovery(self) -> bool:
        return self.files.write_recovery()

    def recovery_available(self) -> dict | None:
        return self.files.recovery_available()

    def offer_recovery(self, answer=None) -> bool:
        return self.files.offer_recovery(answer)

    def save_layout(self) -> None:
        layout.save_layout(self, self.settings)

    def reset_layout(self) -> None:
        layout.reset_layout(self, self._default_state)

    # -- lifetime -------------------------------------------------------------------------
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
        self.files.stop_autosave()
        self.scene.stop()
        self.library.stop_thumbnails()
        self.timeline.close_timeline()
        self.tasks.stop()
        self.preview.close()
        if self._thumbnails is not None:
            self._thumbnails.close()
            self._thumbnails = None
        self.base_view.close_plotter()
        self.target_view.close_plotter()

    def dragEnterEvent(self, event: QDragEnterEvent) -> None:  # noqa: N802
        drops.drag_enter(self, event)

    def dropEvent(self, event: QDropEvent) -> None:  # noqa: N802
        drops.drop(self, event)

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802
        if not self.files.maybe_save():
            event.ignore()
            return
        self.save_layout()
        self.files.clear_recovery()
        self.shutdown()
        event.accept()


def open_startup_project(path: str | None, parent=None) -> Project | None:
    """The project to start with: ``path``, else the bundled default."""
    if path:
        try:
            return load_project(path)
        except MissingMeshError:
            return None  # the window asks for the mesh (see ProjectFiles.load)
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
            win.error_dialog(
                "Internal error",
                f"{kind.__name__}: {value} — please report it (the details are on the terminal)",
            )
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
        mesh, _ = QFileDialog.getOpenFileName(
            None, "Choose a base mesh", str(Path.home()), mesh_filter()
        )
        if not mesh:
            return 1
        from app.io.meshes import read_mesh

        try:
            project = Project(entry_from_mesh(mesh, read_mesh(mesh), name="base"))
        except InputError as exc:
            QMessageBox.critical(None, APP_NAME, str(exc))
            return 1
    win = MainWindow(project, quick_start=True)
    _install_excepthook(win)
    win.show()
    if missing_mesh_path is not None:
        win.load(missing_mesh_path)
    win.offer_recovery()
    return run_loop(app)
