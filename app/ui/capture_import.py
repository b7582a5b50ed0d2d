"""Importing expressions from blendshapes: :mod:`app.model.capture` from the application.

The library panel asks for a source (:class:`ImportDialog`: a folder of meshes named after
their expressions, or one GLB/glTF with morph targets), runs :func:`run_capture` in a worker
thread (:class:`app.ui.workers.Job`, with a progress dialog naming the expression being
fitted and a Cancel button), adds every captured expression to the library as one undo step
and shows :class:`CaptureReportDialog`, the quality of each fit.

Decisions:

- The base is the project's base as it is when the import starts (a snapshot: mesh and
  landmarks); the measures are the project library's. If the base mesh is replaced while
  the capture runs, nothing is added (the fits belong to the old mesh).
- A name the library already has is never overwritten: the captured expression gets a
  number (``smile`` -> ``smile 2``) and the report says so.
- The quality figures are written into each captured expression's description (so they are
  saved with the project) and kept by the panel for as long as the expression's zones are the
  captured ones (see :func:`capture_key`).
- With "keep the per-vertex residual" (off by default), each expression's residual goes into
  the project's :class:`app.model.capture.ResidualStore`, tied to its zones rather
  than to the undo stack (see that module): previews and exports add it only when asked.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (
    QCheckBox,
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QPushButton,
    QSpinBox,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.core.errors import InputError
from app.core.progress import Cancelled
from app.model.capture import (
    CaptureOptions,
    CaptureQuality,
    CaptureResult,
    candidate_rules,
    capture_library,
    check_examples,
    example_origins,
    landmarks_in_frame,
    read_examples,
)
from app.model.character import Character
from app.model.library import Library
from app.ui.panels.widgets import read_only_table

# A first look at a large set: a smaller vertex sample, a shorter fit, only the built-in
# candidate zones (about ten times faster, shares some points lower).
QUICK = {"sample": 600, "iterations": 30, "extra_zones": False}
LOW_SHARE = 0.8  # shares below this are marked in the report


# ------------------------------------------------------------------------------------------
# The job (no widgets: runs in the worker thread)
# ------------------------------------------------------------------------------------------


@dataclass
class CaptureOutcome:
    """What a finished import brings back to the GUI thread."""

    source: Path
    base_name: str
    base_mesh: object  # the mesh fitted on (compared by identity when the result arrives)
    vertices: int
    iod: float
    options: CaptureOptions
    results: list[CaptureResult]
    origins: dict[str, str]  # expression -> the file (and morph target) it came from
    missing_landmarks: list[str]  # not placed on the base: their candidate zones were left out
    landmarks: dict | None = None  # the base's landmarks (frame / iod), with kept residuals


def run_capture(
    source, base: Character, measures: Library, options: CaptureOptions, progress
) -> CaptureOutcome:
    """Read the examples at ``source`` and capture them on ``base`` (a worker-thread job).

    ``progress(done, total, label)`` returning ``False`` cancels
    (:class:`app.core.progress.Cancelled`).
    Errors a user can fix are :class:`~app.core.errors.InputError` s naming the file at fault.
    """
    source = Path(source)
    try:  # a clear error for missing frame landmarks, before any work
        _ = base.frame
    except InputError as exc:
        raise InputError(f"{exc}: place them on the base first (Landmarks panel)") from None
    if progress(0, 1, f"Reading {source.name}…") is False:
        raise Cancelled()
    neutral, examples = read_examples(source)
    origins = example_origins(source, [n for n, _ in examples])
    check_examples(base, source, neutral, examples, origins)
    order = {n: i for i, (n, _) in enumerate(examples)}
    count = len(examples)

    def relay(done, total, label):
        if label in order:
            text = f"Fitting {label} ({order[label] + 1} of {count}) from {source.name}…"
        else:
            text = "Finishing…"
        return progress(done, total, text)

    if progress(0, 1, f"Preparing the candidate zones on {base.name}…") is False:
        raise Cancelled()
    _lib, results = capture_library(base, examples, measures, options, relay)
    results = [
        replace(
            r,
            expression=replace(
                r.expression, description=describe(r.quality, origins[r.quality.expression])
            ),
        )
        for r in results
    ]
    missing = sorted({c for r in candidate_rules() for c in base.missing(r.landmarks_used())})
    landmarks = landmarks_in_frame(base) if options.residual else None
    return CaptureOutcome(
        source,
        base.name,
        base.mesh,
        base.mesh.n_vertices,
        base.frame.scale,
        options,
        results,
        origins,
        missing,
        landmarks,
    )


def describe(q: CaptureQuality, origin: str) -> str:
    """The captured expression's description: where it came from and how well it fits."""
    return (
        f"Captured from {origin} ({q.zones} zones): reproduces {q.share:.1%} of the "
        f"example's displacement; vertex error / inter-ocular distance: mean "
        f"{q.mean_error:.4f}, max {q.max_error:.4f}."
    )


def capture_key(mesh, expr) -> tuple:
    """Identifies a captured expression's fit: the base mesh it was fitted on and its zones
    and step count (a rename or a re-recording keeps it, a rule edit does not)."""
    return (
        id(mesh),
        json.dumps(
            {"steps": expr.steps, "zones": [z.to_dict() for z in expr.zones]}, sort_keys=True
        ),
    )


def short_quality(q: CaptureQuality) -> str:
    """The few characters a library row has room for."""
    return f"captured {q.share:.0%}, max {q.max_error:.3f} iod"


# ------------------------------------------------------------------------------------------
# Dialogs
# ------------------------------------------------------------------------------------------


class ImportDialog(QDialog):
    """Choose the blendshapes (a folder of meshes or a GLB/glTF file) and the fit."""

    def __init__(self, start: str = "", parent: QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("Import expressions from blendshapes")
        lay = QVBoxLayout(self)
        intro = QLabel(
            "Fits moving influence zones to each blendshape of the base and adds "
            "them to the library as rule-based expressions. Give a folder with one "
            "mesh per expression (named after it; a <i>neutral</i> file is "
            "skipped) or one GLB/glTF whose morph targets are the expressions. "
            "Every shape must have the base's vertices, in the same order."
        )
        intro.setWordWrap(True)
        lay.addWidget(intro)
        row = QHBoxLayout()
        self.path = QLineEdit(start)
        self.path.setPlaceholderText("a folder of meshes, or a .glb / .gltf file")
        self.path.textChanged.connect(self._validate)
        row.addWidget(self.path, 1)
        self.folder_button = QPushButton("Folder…")
        self.folder_button.clicked.connect(self._browse_folder)
        self.file_button = QPushButton("GLB / glTF…")
        self.file_button.clicked.connect(self._browse_file)
        row.addWidget(self.folder_button)
        row.addWidget(self.file_button)
        lay.addLayout(row)
        form = QFormLayout()
        self.steps = QSpinBox()
        self.steps.setRange(1, 100)
        self.steps.setValue(CaptureOptions().steps)
        self.steps.setToolTip("The step count N the expressions are played back with")
        form.addRow("Playback steps", self.steps)
        self.max_zones = QSpinBox()
        self.max_zones.setRange(1, 200)
        self.max_zones.setValue(CaptureOptions().max_zones)
        form.addRow("At most zones per expression", self.max_zones)
        self.quick = QCheckBox("Quick fit (about ten times faster, a little less accurate)")
        form.addRow("", self.quick)
        self.residual = QCheckBox("Also keep what the zones leave over, as a per-vertex residual")
        self.residual.setToolTip(
            "Not rules: an optional correction carried onto targets through the landmarks, "
            "kept beside the project and added to previews and exports only when "
            "'Add captured residuals' is on. It applies while the expression's zones are the "
            "captured ones."
        )
        form.addRow("", self.residual)
        self.symmetric = QCheckBox("Capture symmetric examples with mirror-image zones")
        self.symmetric.setChecked(CaptureOptions().symmetry == "auto")
        self.symmetric.setToolTip(
            "An example that is its own mirror image (on a symmetric base) is fitted with "
            "left and right zones tied, so the expression stays symmetric to edit and on "
            "every character it is cloned to. Off: every zone is fitted on its own."
        )
        form.addRow("", self.symmetric)
        lay.addLayout(form)
        self.problem = QLabel("")
        self.problem.setStyleSheet("color: #b00000;")
        lay.addWidget(self.problem)
        self.buttons = QDialogButtonBox(
            QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel
        )
        self.buttons.button(QDialogButtonBox.StandardButton.Ok).setText("Import")
        self.buttons.accepted.connect(self.accept)
        self.buttons.rejected.connect(self.reject)
        lay.addWidget(self.buttons)
        self.resize(620, 260)
        self._validate()

    def _start_dir(self) -> str:
        p = Path(self.path.text().strip()).expanduser()
        return str(p if p.is_dir() else p.parent) if self.path.text().strip() else str(Path.home())

    def _browse_folder(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Folder of blendshape meshes", self._start_dir())
        if d:
            self.path.setText(d)

    def _browse_file(self) -> None:
        f, _ = QFileDialog.getOpenFileName(
            self,
            "GLB / glTF with morph targets",
            self._start_dir(),
            "glTF (*.glb *.gltf);;All files (*)",
        )
        if f:
            self.path.setText(f)

    def _validate(self) -> None:
        text = self.path.text().strip()
        p = Path(text).expanduser()
        if not text:
            why = ""
        elif not p.exists():
            why = f"{p.name}: no such file or folder"
        elif p.is_file() and p.suffix.lower() not in (".glb", ".gltf"):
            why = f"{p.name}: give a folder of meshes or a .glb / .gltf file"
        else:
            why = ""
        self.problem.setText(why)
        self.buttons.button(QDialogButtonBox.StandardButton.Ok).setEnabled(bool(text) and not why)

    def source(self) -> Path:
        return Path(self.path.text().strip()).expanduser()

    def options(self) -> CaptureOptions:
        extra = QUICK if self.quick.isChecked() else {}
        return CaptureOptions(
            steps=self.steps.value(),
            max_zones=self.max_zones.value(),
            residual=self.residual.isChecked(),
            symmetry="auto" if self.symmetric.isChecked() else "off",
            **extra,
        )


COLUMNS = (
    "expression",
    "added as",
    "zones",
    "share reproduced",
    "mean error (iod)",
    "max error (iod)",
    "time (s)",
    "symmetric",
)


class CaptureReportDialog(QDialog):
    """The quality of every captured expression (not modal: the library stays usable)."""

    def __init__(
        self, outcome: CaptureOutcome, given: dict[str, str], parent: QWidget | None = None
    ):
        super().__init__(parent)
        self.setObjectName("capture_report")
        self.setWindowTitle("Captured expressions")
        lay = QVBoxLayout(self)
        res = outcome.results
        shares = [r.quality.share for r in res]
        renamed = {a: b for a, b in given.items() if a != b}
        head = (
            f"<b>{len(res)} expression{'s' if len(res) != 1 else ''}</b> captured from "
            f"<b>{outcome.source.name}</b> on the base <b>{outcome.base_name}</b> "
            f"({outcome.vertices} vertices) and added to the library as one undo step. "
            f"Mean share reproduced: <b>{sum(shares) / len(shares):.1%}</b> (lowest "
            f"{min(shares):.1%})."
        )
        if renamed:
            head += (
                f" {len(renamed)} name{'s were' if len(renamed) > 1 else ' was'} taken "
                "already, so the captured one got a number."
            )
        if outcome.missing_landmarks:
            head += (
                " Landmarks not placed on the base (the zones around them were not "
                f"offered): {', '.join(outcome.missing_landmarks)}."
            )
        self.summary = QLabel(head)
        self.summary.setWordWrap(True)
        lay.addWidget(self.summary)
        t = read_only_table([c[0].upper() + c[1:] for c in COLUMNS], len(res), fit_columns=False)
        for i, r in enumerate(res):
            q = r.quality
            cells = (
                q.expression,
                given.get(q.expression, q.expression),
                f"{q.zones}",
                f"{q.share:.1%}",
                f"{q.mean_error:.4f}",
                f"{q.max_error:.4f}",
                f"{q.seconds:.1f}",
                "yes" if r.symmetric else "no",
            )
            for j, text in enumerate(cells):
                item = QTableWidgetItem(text)
                if j >= 2:
                    item.setTextAlignment(
                        Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter
                    )
                if j == 1 and q.expression in renamed:
                    item.setForeground(QColor("#a05a00"))
                    item.setToolTip(f"{q.expression!r} was taken: added as {text!r}")
                if j == 3 and q.share < LOW_SHARE:
                    item.setForeground(QColor("#b00000"))
                    item.setToolTip(
                        "The zones reproduce little of this example: look at it before using it"
                    )
                if j == 0:
                    item.setToolTip(outcome.origins.get(q.expression, q.expression))
                if j == len(COLUMNS) - 1:
                    item.setToolTip(
                        "Left and right zones fitted as mirror images (the "
                        "example is its own mirror image)"
                        if r.symmetric
                        else "Every zone fitted on its own"
                    )
                t.setItem(i, j, item)
        hh = t.horizontalHeader()
        hh.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        hh.setStretchLastSection(True)
        self.table = t
        lay.addWidget(t, 1)
        note = QLabel(
            f"Errors are per vertex, divided by the base's inter-ocular distance "
            f"|ex_r − ex_l| = {outcome.iod:.4g}; share = 1 − |fit − example| / "
            "|example − neutral| over all vertices. Each expression's description "
            "keeps its figures; the library rows show them while the zones are the "
            "captured ones."
        )
        note.setWordWrap(True)
        note.setStyleSheet("color: #555;")
        lay.addWidget(note)
        bb = QDialogButtonBox(QDialogButtonBox.StandardButton.Close)
        bb.rejected.connect(self.close)
        bb.accepted.connect(self.close)
        lay.addWidget(bb)
        self.resize(780, min(560, 190 + 30 * len(res)))

    def rows(self) -> list[list[str]]:
        """The table's text, row by row (for tests and copying)."""
        t = self.table
        return [[t.item(i, j).text() for j in range(t.columnCount())] for i in range(t.rowCount())]
