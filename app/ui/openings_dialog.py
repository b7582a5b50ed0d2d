"""**Cut openings…**: give a model modelled with closed eyes or mouth real openings, in the
application (what ``python main.py openings`` does, :mod:`app.model.openings`).

The dialog offers the command's options (which grooves to cut, which skin pockets to delete
instead, how far the upper and lower lids are opened), runs the work in a worker
(:mod:`app.ui.workers`) whenever they change, and shows the result in the model's viewport
(*Before* / *After*). **OK** replaces the model's mesh and landmarks as one undo step
(:meth:`app.ui.document.Document.replace_model`; the new mesh is written as an OBJ beside the
project, or in the temporary folder for a project not saved yet). An error is one line in
a message box; **Cancel** changes nothing.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QButtonGroup,
    QCheckBox,
    QDialog,
    QDialogButtonBox,
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QMessageBox,
    QRadioButton,
    QVBoxLayout,
    QWidget,
)

from app.core.errors import InputError
from app.core.progress import Cancelled
from app.model.openings import EYE_ANGLE, LOWER_ANGLE
from app.model.project import ModelEntry


def opened_mesh_path(project_path: Path | None, entry: ModelEntry) -> Path:
    """Where the opened mesh is written: ``<stem>_opened.obj`` beside the project (numbered
    if taken), or in the temporary folder's ``expression-cloning`` for an unsaved project."""
    folder = (
        Path(project_path).resolve().parent
        if project_path is not None
        else Path(tempfile.gettempdir()) / "expression-cloning"
    )
    stem = Path(entry.mesh_path).stem
    path = folder / f"{stem}_opened.obj"
    k = 2
    while path.exists():
        path = folder / f"{stem}_opened_{k}.obj"
        k += 1
    return path


def openings_work(mesh, landmarks, options: dict) -> Callable:
    """The worker's function: ``fn(progress) -> Opened`` (immutable inputs: copies)."""
    from app.model.openings import open_character

    lms = landmarks.copy()

    def fn(progress):
        if progress(0, 1, f"Cutting openings in {mesh.name}…") is False:
            raise Cancelled()
        opened = open_character(mesh, lms, **options)
        if progress(1, 1, "done") is False:
            raise Cancelled()
        return opened

    return fn


class CutOpeningsDialog(QDialog):
    """The dialog for one model (``entry``) of ``doc``.

    Parameters
    ----------
    doc : Document
    entry : ModelEntry
    preview : callable, optional
        ``preview(mesh_or_None)`` shows a mesh in the entry's viewport (``None``: its own).
    closed : iterable of str
        The openings found closed (``"eye"``, ``"mouth"``): cut by default. Default: both.
    """

    def __init__(
        self,
        doc,
        entry: ModelEntry,
        preview=None,
        closed=("eye", "mouth"),
        parent=None,
        keep_job=None,
    ):
        super().__init__(parent)
        self.setWindowTitle(f"Cut openings — {entry.name}")
        self.setObjectName("cut_openings_dialog")
        self.doc, self.entry, self._show = doc, entry, preview
        self._keep_job = keep_job  # the window's job list, so closing the window waits for it
        self.opened = None  # the last preview's result (app.model.openings.Opened)
        self.job = None
        self.last_error: QMessageBox | None = None
        self._stale = False
        closed = set(closed) or {"eye", "mouth"}
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel(f"<b>Cut openings in {entry.name}</b>"))
        intro = QLabel(
            "Zones cannot part a surface that is one sheet. This cuts each closed groove "
            "along a smooth curve through its landmarks (or, for a scan whose lids or lips "
            "meet at a pocket of skin, deletes the faces hidden there), puts ps / pi / sto "
            "on the new margins and opens the eyes with lid zones."
        )
        intro.setWordWrap(True)
        lay.addWidget(intro)
        form = QFormLayout()
        self.cut_eye = QCheckBox("eyes")
        self.cut_mouth = QCheckBox("mouth")
        self.cut_eye.setChecked("eye" in closed)
        self.cut_mouth.setChecked("mouth" in closed)
        form.addRow("Cut grooves:", _row(self.cut_eye, self.cut_mouth))
        self.pocket_eye = QCheckBox("eyes")
        self.pocket_mouth = QCheckBox("mouth")
        self.pocket_eye.setToolTip("A scan's closed lids join through a fold of skin: delete it")
        form.addRow("Delete skin pockets:", _row(self.pocket_eye, self.pocket_mouth))
        self.eye_angle = _spin(
            EYE_ANGLE, 0.0, 45.0, "degrees the upper lids are raised (0: closed)"
        )
        self.lower_angle = _spin(LOWER_ANGLE, 0.0, 20.0, "degrees the lower lids are lowered")
        form.addRow("Raise upper lids:", self.eye_angle)
        form.addRow("Lower lower lids:", self.lower_angle)
        lay.addLayout(form)
        self.before = QRadioButton("Before")
        self.after = QRadioButton("After")
        self.after.setChecked(True)
        group = QButtonGroup(self)
        group.addButton(self.before)
        group.addButton(self.after)
        lay.addWidget(_row(QLabel("Viewport shows:"), self.before, self.after))
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.status.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        lay.addWidget(self.status)
        self.buttons = QDialogButtonBox(
            QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel
        )
        self.buttons.accepted.connect(self.accept)
        self.buttons.rejected.connect(self.reject)
        lay.addWidget(self.buttons)
        for box in (self.cut_eye, self.cut_mouth, self.pocket_eye, self.pocket_mouth):
            box.toggled.connect(self._changed)
        for spin in (self.eye_angle, self.lower_angle):
            spin.valueChanged.connect(self._changed)
        self.before.toggled.connect(self._show_choice)
        self.setMinimumWidth(460)
        self._set_ok(False)

    # -- options ----------------------------------------------------------------------------
    def options(self) -> dict:
        """The keyword arguments of :func:`app.model.openings.open_character`."""
        pick = lambda eye, mouth: [k for k, b in (("eye", eye), ("mouth", mouth)) if b.isChecked()]  # noqa: E731
        return {
            "cut": pick(self.cut_eye, self.cut_mouth),
            "pockets": pick(self.pocket_eye, self.pocket_mouth),
            "eye_angle": float(self.eye_angle.value()),
            "lower_angle": float(self.lower_angle.value()),
        }

    def _set_ok(self, on: bool) -> None:
        self.buttons.button(QDialogButtonBox.StandardButton.Ok).setEnabled(on)

    def _changed(self, *_):
        self.opened = None
        self._set_ok(False)
        if self.job is not None and not self.job.done:
            self._stale = True  # the running preview is for the old options: run again after
            return
        self.run_preview()

    # -- the work ---------------------------------------------------------------------------
    def run_preview(self):
        """Cut with the current options in a worker; returns the job."""
        from app.ui.workers import Job

        opts = self.options()
        if not opts["cut"] and not opts["pockets"]:
            self.status.setText("Choose a groove to cut or a pocket to delete.")
            self._preview(None)
            return None
        self.status.setText("Cutting…")
        self._stale = False
        self.job = Job(
            self,
            f"Cutting openings in {self.entry.name}",
            openings_work(self.entry.mesh, self.entry.landmarks, opts),
            self._done,
            on_error=lambda exc, _tb: self._failed(exc),
            on_cancel=lambda: self.status.setText("Cancelled."),
            dialog=False,
        )
        if self._keep_job is not None:
            self._keep_job(self.job)
        return self.job

    def _done(self, opened) -> None:
        if self._stale:
            self.run_preview()
            return
        self.opened = opened
        cuts = ", ".join(f"{k} ({len(v)} vertices)" for k, v in opened.cut_paths.items())
        removed = f"; {opened.removed_faces} hidden faces deleted" if opened.removed_faces else ""
        added = opened.mesh.n_vertices - self.entry.mesh.n_vertices
        finer = (
            f"Subdivided {opened.subdivisions}x first (too coarse to cut). "
            if opened.subdivisions
            else ""
        )
        self.status.setText(
            f"{finer}Cut along {cuts or 'nothing'}{removed}: {opened.mesh.n_vertices} vertices "
            f"({added:+d}), {len(opened.mesh.faces)} faces. OK replaces the model's mesh and "
            "landmarks (one undo step)."
        )
        self._set_ok(True)
        self._show_choice()

    def _failed(self, exc: BaseException) -> None:
        if self._stale:  # the failed run was for options changed since: try the new ones
            self.run_preview()
            return
        text = str(exc) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
        text = text.splitlines()[0] if text else type(exc).__name__
        self.status.setText(f"Cannot cut: {text}")
        self._preview(None)
        box = QMessageBox(
            QMessageBox.Icon.Critical, "Cut openings", text, QMessageBox.StandardButton.Ok, self
        )
        box.setObjectName("error_dialog")
        box.open()
        self.last_error = box

    # -- preview and the answer -------------------------------------------------------------
    def _preview(self, mesh) -> None:
        if self._show is not None:
            self._show(mesh)

    def _show_choice(self, *_):
        self._preview(
            self.opened.mesh if self.opened is not None and self.after.isChecked() else None
        )

    def accept(self) -> None:
        if self.opened is None:
            return
        from app.core.mesh import TriMesh
        from app.io.meshes import write_obj

        path = opened_mesh_path(self.doc.project.path, self.entry)
        opened = self.opened.mesh
        mesh = TriMesh(opened.vertices, opened.faces, path.name, opened.attributes)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_obj(path, mesh)
        except (OSError, InputError) as exc:
            self._failed(InputError(f"cannot write {path}: {exc}"))
            return
        self._preview(None)
        self.doc.replace_model(
            self.entry,
            mesh,
            self.opened.landmarks,
            f"Cut openings in {self.entry.name}",
            path,
        )
        super().accept()

    def reject(self) -> None:
        if self.job is not None and not self.job.done:
            self.job.cancel()
        self._preview(None)
        super().reject()


def _row(*widgets) -> QWidget:
    w = QWidget()
    lay = QHBoxLayout(w)
    lay.setContentsMargins(0, 0, 0, 0)
    for x in widgets:
        lay.addWidget(x)
    lay.addStretch(1)
    return w


def _spin(value: float, lo: float, hi: float, tip: str) -> QDoubleSpinBox:
    s = QDoubleSpinBox()
    s.setRange(lo, hi)
    s.setDecimals(1)
    s.setSingleStep(1.0)
    s.setSuffix(" °")
    s.setValue(value)
    s.setToolTip(tip)
    return s
