"""Project files: new, open (asking for meshes that moved), save, recent files, the window's
title, autosave and crash recovery; and meshes read into the project (a target, the base).

The autosave writes the unsaved state beside the settings (never over the user's file) every
minute; after a crash the next start offers it back.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from PySide6.QtCore import QObject, QStandardPaths, QTimer
from PySide6.QtWidgets import QFileDialog, QMessageBox

from app.core.errors import InputError
from app.io.atomic import remove_stale_temporaries
from app.model.project import (
    MissingMeshError,
    Project,
    load_project,
    residuals_file,
    save_project,
)
from app.ui import edits
from app.ui.document import entry_from_mesh
from app.ui.window import APP_NAME
from app.ui.workers import Job

MAX_RECENT = 8


def mesh_filter() -> str:
    from app.io.meshes import SUPPORTED_READ

    pats = " ".join(f"*{e}" for e in SUPPORTED_READ)
    return f"Meshes ({pats});;All files (*)"


def default_recovery_dir() -> Path:
    base = QStandardPaths.writableLocation(QStandardPaths.StandardLocation.AppDataLocation)
    return Path(base or Path.home() / ".expression-cloning") / "recovery"


class ProjectFiles(QObject):
    """The project of ``win`` on disk.

    Attributes
    ----------
    dirty_without_undo : bool
        Changed without an undo step (a recovered project, relocated meshes): unsaved even
        where the undo stack is clean.
    """

    def __init__(self, win, settings, recovery_dir: Path):
        super().__init__(win)
        self.win = win
        self.doc = win.doc
        self.settings = settings
        self.recovery_dir = Path(recovery_dir)
        self.dirty_without_undo = False
        self._autosave = QTimer(self)
        self._autosave.timeout.connect(self.write_recovery)
        # An autosave killed mid-write leaves its temporaries (.recovery*.tmp): swept at start.
        remove_stale_temporaries(self.recovery_dir)

    def start_autosave(self, interval_ms: int) -> None:
        self._autosave.setInterval(interval_ms)
        self._autosave.start()

    def stop_autosave(self) -> None:
        self._autosave.stop()

    # -- state ----------------------------------------------------------------------------
    def project_name(self) -> str:
        p = self.doc.project.path
        return Path(p).name if p else "untitled"

    def is_modified(self) -> bool:
        return self.dirty_without_undo or not self.doc.stack.isClean()

    def update_title(self) -> None:
        win = self.win
        win.setWindowTitle(f"{self.project_name()}[*] — {APP_NAME}")
        win.setWindowModified(self.is_modified())
        win.status_label.setText(
            f"{len(self.doc.project.targets)} target(s), "
            f"{len(self.doc.library.expressions)} expressions"
        )

    def _status(self, text: str, ms: int) -> None:
        self.win.statusBar().showMessage(text, ms)

    # -- saving ---------------------------------------------------------------------------
    def maybe_save(self) -> bool:
        """Ask about unsaved changes; False if the user cancels."""
        if not self.is_modified():
            return True
        answer = QMessageBox.question(
            self.win,
            APP_NAME,
            f"Save the changes to {self.project_name()}?",
            QMessageBox.StandardButton.Save
            | QMessageBox.StandardButton.Discard
            | QMessageBox.StandardButton.Cancel,
            QMessageBox.StandardButton.Save,
        )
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
        path, _ = QFileDialog.getSaveFileName(
            self.win, "Save project", start, "Projects (*.json);;All files (*)"
        )
        if not path:
            return False
        if not path.endswith(".json"):
            path += ".json"
        return self.save_to(Path(path))

    def store_view_state(self) -> None:
        """What the project keeps besides its edits: each model's camera and which
        expressions were cloned onto it (cloned again on open)."""
        self.win.views.store_cameras()
        preview, lib = self.win.preview, self.doc.library
        for t in self.doc.project.targets:
            t.cloned = [n for n in lib.expression_names() if preview.clone_of(t, n) is not None]

    def save_to(self, path: Path) -> bool:
        self.store_view_state()
        try:
            save_project(path, self.doc.project)
        except (InputError, OSError) as exc:
            self.win.tasks.error_dialog("Save failed", f"{path}: {exc}")
            return False
        self.doc.stack.setClean()
        self.dirty_without_undo = False
        self.clear_recovery()
        self.add_recent(path)
        self.update_title()
        self._status(f"Saved {path}", 5000)
        return True

    # -- opening --------------------------------------------------------------------------
    def load(self, path: Path, ask=None) -> bool:
        """Open a project; a mesh that has moved is asked for (``ask(mesh_path) -> path``)."""
        ask = ask or self._ask_for_mesh
        relocated: dict = {}
        while True:
            got = self.win.tasks.wait_for(
                f"Opening {Path(path).name}",
                lambda r=dict(relocated): load_project(path, relocated=r),
            )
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
                self.win.tasks.error_dialog(
                    "Cannot open project",
                    str(exc)
                    if isinstance(exc, InputError)
                    else f"{path}: {type(exc).__name__}: {exc}",
                )
                return False
        self.doc.set_project(project)
        self.dirty_without_undo = bool(relocated)  # the new mesh locations are unsaved
        for name in (Path(path).name, residuals_file(Path(path)).name):  # a save killed earlier
            remove_stale_temporaries(Path(path).parent, name)
        self.add_recent(path)
        self.update_title()
        self.clone_again()
        return True

    def clone_again(self):
        """Clone again, in the background with its progress, what the opened project had
        cloned onto its current target; returns the job (``None``: nothing to clone)."""
        target = self.doc.target
        if target is None or not target.cloned:
            return None
        return self.win.exporter.clone(list(target.cloned))

    def _ask_for_mesh(self, missing: Path) -> str:
        QMessageBox.information(
            self.win,
            "Mesh not found",
            f"The mesh {missing} is not where the project says. Please show where it is now.",
        )
        path, _ = QFileDialog.getOpenFileName(
            self.win, f"Where is {Path(missing).name}?", str(Path(missing).parent), mesh_filter()
        )
        return path

    def open_dialog(self) -> None:
        if not self.maybe_save():
            return
        path, _ = QFileDialog.getOpenFileName(
            self.win, "Open project", str(Path.home()), "Projects (*.json);;All files (*)"
        )
        if path:
            self.load(Path(path))

    def new_project(self) -> None:
        if not self.maybe_save():
            return
        path, _ = QFileDialog.getOpenFileName(
            self.win, "New project: choose the base mesh", str(Path.home()), mesh_filter()
        )
        if path:
            self.new_from_mesh(Path(path))

    def new_from_mesh(self, path: Path) -> Job:
        from app.io.meshes import read_mesh

        lib = self.doc.library

        def done(entry):
            self.doc.set_project(Project(entry, [], lib, None, 0))
            self.update_title()

        return self.win.tasks.start_job(
            f"Reading {path.name}",
            lambda _p: entry_from_mesh(path, read_mesh(path), name="base"),
            done,
        )

    # -- recent files ---------------------------------------------------------------------
    def recent(self) -> list[str]:
        v = self.settings.value("recent", [])
        if isinstance(v, str):
            v = [v]
        return [p for p in (v or []) if p]

    def add_recent(self, path: Path) -> None:
        p = str(Path(path).resolve())
        items = [p] + [q for q in self.recent() if q != p]
        self.settings.setValue("recent", items[:MAX_RECENT])
        self.fill_recent()

    def fill_recent(self) -> None:
        """Fill the File ▸ Open recent menu (``win.recent_menu``)."""
        menu = self.win.recent_menu
        menu.clear()
        items = self.recent()
        for p in items:
            a = menu.addAction(p)
            a.triggered.connect(lambda _c=False, p=p: self._open_recent(p))
        menu.setEnabled(bool(items))

    def _open_recent(self, path: str) -> None:
        if self.maybe_save():
            self.load(Path(path))

    # -- autosave and recovery ------------------------------------------------------------
    def recovery_file(self) -> Path:
        return self.recovery_dir / "recovery.json"

    def write_recovery(self) -> bool:
        """Write the unsaved state beside the settings (not over the user's file)."""
        if not self.is_modified():
            return False
        from app.io.atomic import atomic_write_text
        from app.model.project import write_project

        self.store_view_state()
        f = self.recovery_file()
        try:
            f.parent.mkdir(parents=True, exist_ok=True)
            write_project(f, self.doc.project)
            meta = {
                "project_path": str(self.doc.project.path) if self.doc.project.path else None,
                "time": time.strftime("%Y-%m-%d %H:%M:%S"),
            }
            atomic_write_text(f.with_suffix(".meta.json"), json.dumps(meta) + "\n")
        except (InputError, OSError) as exc:
            self._status(f"Autosave failed: {exc}", 8000)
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
            answer = (
                QMessageBox.question(
                    self.win,
                    "Recover unsaved work",
                    f"{APP_NAME} did not close normally. Recover the unsaved changes to {name} "
                    f"from {meta.get('time', '?')}?",
                )
                == QMessageBox.StandardButton.Yes
            )
        if not answer:
            self.clear_recovery()
            return False
        got = self.win.tasks.wait_for("Recovering", lambda: load_project(self.recovery_file()))
        if "result" not in got:
            if got.get("error") is not None:
                self.win.tasks.error_dialog("Recovery failed", str(got["error"]))
            return False
        project = got["result"]
        project.path = Path(meta["project_path"]) if meta.get("project_path") else None
        self.doc.set_project(project)
        self.dirty_without_undo = True
        self.update_title()
        return True

    # -- meshes read into the project -----------------------------------------------------
    def _read_entry_job(self, path: Path, done) -> Job:
        from app.io.meshes import read_mesh

        return self.win.tasks.start_job(
            f"Reading {path.name}", lambda _p: entry_from_mesh(path, read_mesh(path)), done
        )

    def import_target(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self.win, "Import mesh as target", str(Path.home()), mesh_filter()
        )
        if path:
            self.import_target_path(Path(path))

    def import_target_path(self, path: Path) -> Job:
        def done(entry):
            names = {t.name for t in self.doc.project.targets} | {self.doc.base.name}
            entry.name = edits.unique_name(names, entry.name)
            self.doc.add_target(entry)
            self.win.views.set_active(entry)

        return self._read_entry_job(path, done)

    def import_base(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self.win, "Replace base mesh", str(Path.home()), mesh_filter()
        )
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
