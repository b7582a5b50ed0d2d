"""The expression library panel: thumbnails, intensity sliders, library edits.

Each row shows an expression's thumbnail (the base with the expression, rendered off-screen),
its name and state, and an intensity slider. The preview is the mix of all sliders, blended
from baked displacements; with *Preview follows selection* on, selecting an expression shows
it alone at full intensity.

*Import from blendshapes…* captures a blendshape set of the base as rule-based expressions
(:mod:`app.ui.capture_import`): in a worker thread, one undo step for all of them, and the
quality of each fit shown after the import and on the rows of the captured expressions.
"""

from __future__ import annotations

import html
import json
import sys
from pathlib import Path

from PySide6.QtCore import QSize, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QColor, QPainter, QPixmap
from PySide6.QtWidgets import (
    QCheckBox,
    QDialog,
    QGridLayout,
    QHBoxLayout,
    QInputDialog,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QMessageBox,
    QPushButton,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from app.core.errors import InputError
from app.model.capture import CaptureOptions, CaptureQuality
from app.model.character import Character
from app.model.cloning import (
    apply_expression,
    base_landmarks,
    record_expression,
    record_library,
)
from app.ui import capture_import
from app.ui.document import Document
from app.ui.elided import ElidedLabel
from app.ui.modal import run_loop
from app.ui.panels.widgets import VERDICT_COLOUR, VERDICT_MARK
from app.ui.preview import Preview
from app.ui.workers import Job

THUMB = 76
SLIDER_MAX = 150  # percent
#: The bundled libraries the Expression menu offers (keys of ``BUNDLED_LIBRARIES``).
BUNDLED_LABELS = (
    ("default", "&Default library (13 expressions)"),
    ("arkit", "&ARKit 52 library (captured from ICT-FaceKit)"),
    ("ict", "&ICT captured library (17 expressions)"),
)


#: The mark before a clone's verdict in a row.


def placeholder(text: str = "…", size: int = THUMB) -> QPixmap:
    pm = QPixmap(size, size)
    pm.fill(QColor("#eeeeee"))
    p = QPainter(pm)
    p.setPen(QColor("#888888"))
    p.drawText(pm.rect(), Qt.AlignmentFlag.AlignCenter, text)
    p.end()
    return pm


class ExpressionRow(QWidget):
    """One expression: thumbnail, name, state and intensity slider."""

    def __init__(self, name: str, on_weight, parent: QWidget | None = None):
        super().__init__(parent)
        self.name = name
        g = QGridLayout(self)
        g.setContentsMargins(3, 3, 3, 3)
        g.setHorizontalSpacing(6)
        g.setVerticalSpacing(1)
        self.thumb = QLabel()
        self.thumb.setFixedSize(THUMB, THUMB)
        self.thumb.setPixmap(placeholder())
        self.thumb.setToolTip("On the base")
        g.addWidget(self.thumb, 0, 0, 3, 1)
        # the current target's thumbnail, beside the base's
        self.target_thumb = QLabel()
        self.target_thumb.setFixedSize(THUMB, THUMB)
        self.target_thumb.setPixmap(placeholder())
        self.target_thumb.setVisible(False)
        g.addWidget(self.target_thumb, 0, 3, 3, 1)
        self.label = ElidedLabel(name)
        self.label.setStyleSheet("font-weight: bold;")
        g.addWidget(self.label, 0, 1, 1, 2)
        self.state = ElidedLabel("")  # fits the row; the full text (and more) is the tooltip
        self.state.setStyleSheet("color: #555; font-size: 11px;")
        g.addWidget(self.state, 1, 1, 1, 2)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setRange(0, SLIDER_MAX)
        self.slider.setToolTip("Intensity in the preview (0 to 150 %)")
        self.value = QLabel("0 %")
        self.value.setFixedWidth(44)
        self.value.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        g.addWidget(self.slider, 2, 1)
        g.addWidget(self.value, 2, 2)
        g.setColumnStretch(1, 1)
        self._on_weight = on_weight
        self.slider.valueChanged.connect(self._moved)

    def _moved(self, v: int) -> None:
        self.value.setText(f"{v} %")
        self._on_weight(self.name, v / 100.0)

    def set_weight(self, w: float) -> None:
        self.slider.blockSignals(True)
        self.slider.setValue(round(w * 100))
        self.slider.blockSignals(False)
        self.value.setText(f"{round(w * 100)} %")


class LibraryPanel(QWidget):
    """The expression list and its operations."""

    selection_changed = Signal(str)  # expression name ("" for none)
    clone_requested = Signal(list)  # names
    message = Signal(str)
    job_started = Signal(object)  # a Job the window keeps (and stops when it closes)

    def __init__(
        self,
        doc: Document,
        preview: Preview,
        thumbnails=None,
        parent: QWidget | None = None,
        deferred: bool = False,
    ):
        super().__init__(parent)
        self.doc = doc
        self.preview = preview
        self.thumbnails = thumbnails  # a ThumbnailRenderer, or None for no thumbnails
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        self.follow = QCheckBox("Preview follows selection")
        self.follow.setToolTip(
            "Selecting an expression shows it alone at 100 %; untick to mix "
            "several with their sliders"
        )
        self.follow.setChecked(True)
        lay.addWidget(self.follow)
        self.residuals = QCheckBox("Add captured residuals (not rules)")
        self.residuals.setToolTip(
            "Adds to the previews the per-vertex residual an import kept for an expression "
            "(what its zones leave over of the example), carried through the landmarks. Not "
            "rules; off by default. An expression whose zones were edited since has none."
        )
        self.residuals.toggled.connect(self.preview.set_with_residuals)
        self.residuals.toggled.connect(lambda _on: self._update_states())
        lay.addWidget(self.residuals)
        self.list = QListWidget()
        self.list.setIconSize(QSize(THUMB, THUMB))
        self.list.setSpacing(1)
        self.list.currentItemChanged.connect(self._current_changed)
        self.list.itemDoubleClicked.connect(lambda _i: self.rename_dialog())
        lay.addWidget(self.list, 1)

        def button(text, tip, slot):
            b = QPushButton(text)
            b.setToolTip(tip)
            b.clicked.connect(slot)
            return b

        g = QGridLayout()
        g.setSpacing(3)
        self.new_button = button("New", "Add an expression with one zone", self.new_expression)
        self.dup_button = button("Duplicate", "Copy the selected expression", self.duplicate)
        self.rename_button = button("Rename…", "Rename the selected expression", self.rename_dialog)
        self.delete_button = button("Delete", "Delete the selected expression", self.delete)
        self.up_button = button("Up", "Move the selected expression up", lambda: self.move(-1))
        self.down_button = button("Down", "Move the selected expression down", lambda: self.move(1))
        for k, b in enumerate(
            (
                self.new_button,
                self.dup_button,
                self.rename_button,
                self.delete_button,
                self.up_button,
                self.down_button,
            )
        ):
            g.addWidget(b, k // 3, k % 3)
        self.import_action = QAction("Import expressions from &blendshapes…", self)
        self.import_action.setStatusTip(
            "Capture a folder of meshes or a GLB's morph targets "
            "of the base as rule-based expressions"
        )
        self.import_action.triggered.connect(self.import_blendshapes_dialog)
        self.mirror_action = QAction("&Mirror expression (Left ↔ Right)", self)
        self.mirror_action.setStatusTip(
            "Add the mirror image of the selected expression (eyeBlinkLeft -> "
            "eyeBlinkRight), replacing one of that name; one undo step"
        )
        self.mirror_action.triggered.connect(self.mirror)
        self.library_actions = []
        for key, label in BUNDLED_LABELS:
            a = QAction(label, self)
            a.setStatusTip(f"Replace the library with the bundled {key!r} library (undoable)")
            a.triggered.connect(lambda _c=False, k=key: self.use_bundled(k))
            self.library_actions.append(a)
        self.list.setContextMenuPolicy(Qt.ContextMenuPolicy.ActionsContextMenu)
        self.list.addAction(self.mirror_action)
        self.import_button = button(
            "Import from blendshapes…",
            "Capture a folder of meshes "
            "(one per expression) or a GLB/glTF's morph targets of the "
            "base as rule-based expressions",
            self.import_blendshapes_dialog,
        )
        g.addWidget(self.import_button, 2, 0, 1, 3)
        lay.addLayout(g)
        row = QHBoxLayout()
        self.record_button = button(
            "Record proportions",
            "Apply every expression to the base and store the proportion of every measure",
            self.record_all,
        )
        self.clone_button = button(
            "Clone to target",
            "Solve the selected expression on the current target and show its residuals",
            lambda: self.clone_requested.emit(self.clone_names()),
        )
        self.reset_button = button(
            "Neutral", "Set every slider to 0", lambda: self.preview.solo(None)
        )
        row.addWidget(self.record_button)
        row.addWidget(self.clone_button)
        row.addWidget(self.reset_button)
        lay.addLayout(row)
        self.info = QLabel("")
        self.info.setWordWrap(True)
        lay.addWidget(self.info)

        self._rows: dict[str, ExpressionRow] = {}
        self._thumb_cache: dict[tuple, QPixmap] = {}
        self._thumb_queue: list[tuple[str, str]] = []  # (base | target, expression)
        self._target_thumbnails = None
        self._thumb_busy = False
        self._thumb_timer = QTimer(self)
        self._thumb_timer.setInterval(0)
        self._thumb_timer.timeout.connect(self._render_one_thumbnail)
        self._record_cache: dict[tuple, dict] = {}
        # capture_key -> the quality of a captured expression (while its zones are unedited)
        self.captured: dict[tuple, CaptureQuality] = {}
        self.import_job: Job | None = None
        self.report_dialog: capture_import.CaptureReportDialog | None = None
        self.last_error: QMessageBox | None = None
        self._import_dir = ""
        self._thumbs_later = False
        self._later = QTimer(self)
        self._later.setSingleShot(True)
        self._later.setInterval(250)
        self._later.timeout.connect(self._rested)

        doc.library_changed.connect(self._library_changed)
        doc.project_replaced.connect(lambda: self.rebuild())
        doc.landmarks_changed.connect(self._landmarks_changed)
        doc.models_changed.connect(lambda: self.rebuild(keep=True))
        preview.weights_changed.connect(self._sync_sliders)
        preview.clones_changed.connect(self._update_states)
        # the target's thumbnails follow the target shown and its clones
        doc.current_target_changed.connect(self._queue_thumbnails)
        preview.clones_changed.connect(self._queue_thumbnails)
        # With ``deferred`` (the application's start) the rows' states (a recording of each
        # expression on the base) and the thumbnails wait for :meth:`start`, once the window
        # is on the screen.
        self._started = not deferred
        self.rebuild()

    def start(self) -> None:
        """Fill in what the deferred start left out: the rows' states and the thumbnails."""
        if self._started:
            return
        self._started = True
        self._update_states()
        self._queue_thumbnails()

    # -- list ---------------------------------------------------------------------------------
    def names(self) -> list[str]:
        return self.doc.library.expression_names()

    def selected(self) -> str:
        item = self.list.currentItem()
        return item.data(Qt.ItemDataRole.UserRole) if item is not None else ""

    def select(self, name: str) -> None:
        for i in range(self.list.count()):
            if self.list.item(i).data(Qt.ItemDataRole.UserRole) == name:
                self.list.setCurrentRow(i)
                return
        self.list.setCurrentRow(-1)

    def row(self, name: str) -> ExpressionRow:
        return self._rows[name]

    def rebuild(self, keep: bool = True, select: str | None = None) -> None:
        """Rebuild the rows; keep (or move to ``select``) the selection without re-soloing."""
        prev = self.selected()
        want = select if select is not None else (prev if keep else "")
        self.list.blockSignals(True)
        same = list(self._rows) == self.names()  # an edit of one (a drag): keep the rows
        if not same:
            self.list.clear()
            self._rows.clear()
        for name in self.names() if not same else ():
            item = QListWidgetItem()
            item.setData(Qt.ItemDataRole.UserRole, name)
            row = ExpressionRow(name, self._weight_moved)
            row.label.setToolTip(self.doc.library.expression(name).description)
            item.setSizeHint(row.sizeHint())
            self.list.addItem(item)
            self.list.setItemWidget(item, row)
            self._rows[name] = row
        for name, row in self._rows.items():
            row.label.setToolTip(self.doc.library.expression(name).description)
        if want in self._rows:
            self.select(want)
        else:
            self.list.setCurrentRow(-1)
        self.list.blockSignals(False)
        self._sync_sliders()
        if self._started:
            self._update_states()
            self._queue_thumbnails()
        if self.selected() != prev:
            self._current_changed()

    def _library_changed(self, hint: dict) -> None:
        focus = hint.get("expression") if hint else None
        self.rebuild(select=focus if focus else None)

    def _landmarks_changed(self, entry, _code) -> None:
        # during a drag this fires many times a second: refresh once the landmark rests
        if entry is self.doc.base or entry is self.doc.target:
            self._thumbs_later = True
        self._later.start()

    def _rested(self) -> None:
        if self._thumbs_later:
            self._thumbs_later = False
            self._queue_thumbnails()
        self._update_states()

    def _current_changed(self, *_):
        name = self.selected()
        if self.follow.isChecked():
            self.preview.solo(name if name else None)
        self.selection_changed.emit(name)

    # -- sliders ------------------------------------------------------------------------------
    def _weight_moved(self, name: str, w: float) -> None:
        self.preview.set_weight(name, w)

    def _sync_sliders(self) -> None:
        for name, row in self._rows.items():
            row.set_weight(self.preview.weights.get(name, 0.0))

    # -- states -------------------------------------------------------------------------------
    #: What each recording state means, in words (the state's tooltip).
    STATE_MEANING = {
        "not recorded": "not recorded: no proportions stored yet; cloning uses the rules "
        "as they are (Record, Ctrl+R, measures them on the base)",
        "recorded": "recorded: the stored proportions are what the rules give on the base now",
        "out of date": "out of date: the stored proportions are no longer what the rules give "
        "on the base; record again (Ctrl+R) before cloning",
    }

    def record_state(self, name: str) -> str:
        """ "not recorded", "recorded", or "out of date: ..." naming what changed since the
        proportions were recorded: "rules changed since recorded" or "the base's landmarks
        moved since recorded" (see :attr:`STATE_MEANING`)."""
        lib = self.doc.library
        expr = lib.expression(name)
        if not expr.proportions:
            return "not recorded"
        key = (
            self.doc.version(self.doc.base),
            json.dumps(expr.to_dict(), sort_keys=True),
            json.dumps([m.to_dict() for m in lib.measures], sort_keys=True),
        )
        if key not in self._record_cache:
            try:
                rec = record_expression(expr, self.doc.character(self.doc.base), lib)
                self._record_cache[key] = rec.expression.proportions
            except (InputError, ValueError):
                self._record_cache[key] = None
        fresh = self._record_cache[key]
        if fresh is None:
            return "recorded"
        same = set(fresh) == set(expr.proportions) and all(
            abs(fresh[k] - expr.proportions[k]) <= 1e-9 * max(1.0, abs(fresh[k])) for k in fresh
        )
        if same:
            return "recorded"
        return "out of date: " + (
            "the base's landmarks moved since recorded"
            if self._base_moved()
            else "rules changed since recorded"
        )

    def _base_moved(self) -> bool:
        """Are the base's landmarks other than where the library says they were recorded?"""
        stored = self.doc.library.base_landmarks
        if not stored:
            return False
        key = (id(self.doc.base), self.doc.version(self.doc.base), json.dumps(stored))
        cached = getattr(self, "_moved_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        moved = self._base_moved_now(stored)
        self._moved_cache = (key, moved)
        return moved

    def _base_moved_now(self, stored) -> bool:
        try:
            now = base_landmarks(self.doc.character(self.doc.base))
        except (InputError, ValueError):
            return True
        if set(now) != set(stored):
            return True
        return any(
            max(abs(a - b) for a, b in zip(now[c], stored[c], strict=True)) > 1e-6 for c in now
        )

    def _update_states(self) -> None:
        if not self._started:
            return
        target = self.doc.target
        kept = set(self.doc.project.residuals.names(self.doc.library))
        self.residuals.setEnabled(bool(kept) or self.residuals.isChecked())
        for name, row in self._rows.items():
            parts = [self.record_state(name)]
            problem = self.preview.problem(self.doc.base, name)
            if problem:
                parts = ["cannot apply on the base"]
            judged = None
            if target is not None:
                clone = self.preview.clone_of(target, name)
                if clone is not None:
                    judged = clone.verdict
                    parts.append(f"cloned: {VERDICT_MARK[judged.word]} {judged.word}")
            quality = self.capture_quality(name)
            if quality is not None:
                parts.append(capture_import.short_quality(quality))
            if name in kept:
                parts.append("+ residual" if self.residuals.isChecked() else "residual kept")
            text = " · ".join(parts)
            row.state.setText(text)
            meaning = self.STATE_MEANING.get(parts[0].split(":")[0], "")
            tip = problem or (f"{meaning}\n{text}" if meaning else text)
            if quality is not None and not problem:
                tip = f"{text}\n{self.doc.library.expression(name).description}"
            if judged is not None and judged.reasons:
                tip += (
                    f"\nOn {target.name if target else 'the target'}, {judged.word}: "
                    + "; ".join(judged.reasons)
                )
            row.state.setToolTip(tip)
            colour = "#555"
            if judged is not None and judged.word != "reads":
                colour = VERDICT_COLOUR[judged.word]
            elif "out of date" in text:
                colour = VERDICT_COLOUR["weak"]
            row.state.setStyleSheet(f"color: {colour}; font-size: 11px;")

    # -- thumbnails ---------------------------------------------------------------------------
    def _thumb_key(self, name: str, which: str = "base") -> tuple:
        lib = self.doc.library
        entry = self.doc.base if which == "base" else self.doc.target
        return (
            which,
            id(entry.mesh),
            self.doc.version(entry),
            json.dumps(lib.expression(name).to_dict(), sort_keys=True),
            json.dumps([m.to_dict() for m in lib.measures], sort_keys=True),
            "" if which == "base" else self.preview.source(entry, name),
        )

    def _thumb_label(self, row, which: str):
        return row.thumb if which == "base" else row.target_thumb

    def _queue_thumbnails(self) -> None:
        if self.thumbnails is None or not self._started:
            return
        self._thumb_queue = []
        target = self.doc.target
        sides = ["base"] + (["target"] if target is not None else [])
        for name, row in self._rows.items():
            row.target_thumb.setVisible(target is not None)
            if target is not None:
                row.target_thumb.setToolTip(
                    f"On {target.name} ({self.preview.source(target, name)})"
                )
            for which in sides:
                pm = self._thumb_cache.get(self._thumb_key(name, which))
                if pm is not None:
                    self._thumb_label(row, which).setPixmap(pm)
                else:
                    self._thumb_queue.append((which, name))
        if self._thumb_queue:
            self._thumb_timer.start()

    def _renderer_for(self, which: str):
        """One off-screen renderer per side (base, target), so they do not take turns."""
        if which == "base":
            return self.thumbnails
        if self._target_thumbnails is None:
            self._target_thumbnails = type(self.thumbnails)(self.thumbnails.size)
        return self._target_thumbnails

    def _render_one_thumbnail(self) -> None:
        """One thumbnail per event-loop turn, so the window stays responsive; on a large
        model the expression is computed in the worker thread first."""
        if self._thumb_busy:
            return
        while self._thumb_queue:
            which, name = self._thumb_queue.pop(0)
            entry = self.doc.base if which == "base" else self.doc.target
            if name not in self._rows or entry is None:
                continue
            key = self._thumb_key(name, which)
            char = self.doc.character(entry)
            if which == "base" and entry.mesh.n_vertices >= self.preview.async_min_vertices:
                lib = self.doc.library
                expr = lib.expression(name)
                self._thumb_busy = True
                self._thumb_timer.stop()
                self.preview.run_async(
                    lambda e=expr, c=char, lb=lib: apply_expression(e, c, lb),
                    lambda out, n=name, k=key, c=char: self._thumbnail_ready(n, k, c, out),
                )
                return
            try:
                verts = self.preview.expression_vertices(entry, name)
            except (InputError, ValueError) as exc:
                verts = exc
            self._thumbnail_ready(name, key, char, verts, resume=False)
            break
        if not self._thumb_queue:
            self._thumb_timer.stop()

    def _thumbnail_ready(self, name: str, key: tuple, char, verts, resume: bool = True) -> None:
        self._thumb_busy = False
        which = key[0]
        if self.thumbnails is not None:
            if isinstance(verts, BaseException):
                pm = placeholder("?")
            else:
                pm = self._renderer_for(which).render(char, verts)
            self._thumb_cache[key] = pm
            if name in self._rows and self._thumb_key(name, which) == key:
                self._thumb_label(self._rows[name], which).setPixmap(pm)
        if resume and self._thumb_queue:
            self._thumb_timer.start()

    def thumbnails_pending(self) -> bool:
        return bool(self._thumb_queue) or self._thumb_busy or not self._started

    def stop_thumbnails(self) -> None:
        """Render no more thumbnails (the window is shutting down)."""
        self._thumb_timer.stop()
        self._thumb_queue = []
        if self._target_thumbnails is not None:
            self._target_thumbnails.close()
            self._target_thumbnails = None

    # -- operations ---------------------------------------------------------------------------
    def _try(self, fn, *args):
        try:
            return fn(*args)
        except InputError as exc:
            self.info.setText(f"<span style='color:#a00'>{exc}</span>")
            self.message.emit(str(exc))
            return None

    def new_expression(self) -> str | None:
        return self._try(self.doc.add_expression)

    def duplicate(self) -> str | None:
        if self.selected():
            return self._try(self.doc.duplicate_expression, self.selected())
        return None

    def rename(self, new: str) -> None:
        if self.selected():
            self._try(self.doc.rename_expression, self.selected(), new)

    def rename_dialog(self) -> None:
        old = self.selected()
        if not old:
            return
        new, ok = QInputDialog.getText(self, "Rename expression", "New name:", text=old)
        if ok and new.strip() and new.strip() != old:
            self.rename(new)

    def delete(self) -> None:
        if self.selected():
            self._try(self.doc.delete_expression, self.selected())

    def move(self, delta: int) -> None:
        if self.selected():
            self._try(self.doc.move_expression, self.selected(), delta)

    def mirror(self) -> str | None:
        """Mirror the selected expression (one undo step); returns the new name."""
        if not self.selected():
            return None
        new = self._try(self.doc.mirror_expression, self.selected())
        if new:
            self.select(new)
            self.message.emit(f"Mirrored {new}")
        return new

    def use_bundled(self, key: str) -> None:
        """Replace the library by a bundled one (:data:`BUNDLED_LIBRARIES`), one undo step."""
        from app.core.resources import BUNDLED_LIBRARIES
        from app.model.library import load_library

        try:
            lib = load_library(BUNDLED_LIBRARIES[key])
        except InputError as exc:
            self._error(str(exc))
            return
        label = dict(BUNDLED_LABELS)[key].replace("&", "")
        self.doc.use_library(lib, f"Use the {label}")
        self.message.emit(f"{label}: {len(lib.expressions)} expressions")

    def clone_names(self) -> list[str]:
        return [self.selected()] if self.selected() else self.names()

    def record_all(self) -> None:
        """Record every expression's proportions on the base (one undo step)."""
        lib = self.doc.library
        if not lib.expressions:
            return
        try:
            new, refused = record_library(lib, self.doc.character(self.doc.base))
        except InputError as exc:
            self.info.setText(f"<span style='color:#a00'>Cannot record: {exc}</span>")
            return
        self.doc.edit_library(
            new, "Record proportions on the base", {"expression": self.selected()}
        )
        text = f"Recorded {len(new.expressions)} expressions on {self.doc.base.name}."
        if refused:
            text += " Refused: " + "; ".join(f"{k}: {v}" for k, v in refused.items())
        self.info.setText(text)
        self.message.emit(text)

    # -- import from blendshapes --------------------------------------------------------------
    def capture_quality(self, name: str):
        """The capture quality of expression ``name`` if it was captured on the current base
        in this session and its zones are still the captured ones, else ``None``."""
        expr = self.doc.library.expression(name)
        return self.captured.get(capture_import.capture_key(self.doc.base.mesh, expr))

    def import_blendshapes_dialog(self) -> Job | None:
        """Ask for the blendshapes and the fit, then :meth:`import_blendshapes`."""
        if self.import_job is not None:
            return None
        d = capture_import.ImportDialog(self._import_dir, self)
        if run_loop(d) != QDialog.DialogCode.Accepted:
            return None
        source = d.source()
        self._import_dir = str(source if source.is_dir() else source.parent)
        return self.import_blendshapes(source, d.options())

    def import_blendshapes(self, source, options: CaptureOptions | None = None) -> Job | None:
        """Capture the blendshapes at ``source`` (a folder of meshes or a GLB/glTF) on the
        base, in a worker thread; on success every captured expression is added in one undo
        step and the report is shown. Returns the job (``None`` while another import runs)."""
        if self.import_job is not None:
            return None
        source = Path(source)
        options = options or CaptureOptions()
        entry = self.doc.base
        # a snapshot the worker owns: the landmarks may be edited while it runs, and the
        # document's cached character is used by the GUI thread
        base = Character(entry.mesh, entry.landmarks.copy(), entry.name)
        measures = self.doc.library
        title = "Import expressions from blendshapes"
        job = Job(
            self,
            title,
            lambda progress: capture_import.run_capture(source, base, measures, options, progress),
            self._imported,
            on_error=self._import_failed,
            on_cancel=self._import_cancelled,
        )
        self.import_job = job
        self.import_button.setEnabled(False)
        self.import_action.setEnabled(False)
        job.finished.connect(self._import_finished)
        self.info.setText(f"Capturing the blendshapes of {source.name}…")
        self.job_started.emit(job)
        return job

    def _import_finished(self) -> None:
        self.import_job = None
        self.import_button.setEnabled(True)
        self.import_action.setEnabled(True)

    def _imported(self, outcome: capture_import.CaptureOutcome) -> None:
        if self.doc.base.mesh is not outcome.base_mesh:
            self._error(
                f"The base was replaced while {outcome.source.name} was being "
                "captured; nothing was added. Import again on the new base."
            )
            return
        exprs = [r.expression for r in outcome.results]
        if outcome.landmarks is not None:  # tied to the zones, so undo needs nothing here
            for r in outcome.results:
                if r.residual is not None:
                    self.doc.project.residuals.add(r.expression, r.residual, outcome.landmarks)
        try:
            given = self.doc.add_expressions(
                exprs,
                f"Import {len(exprs)} expression{'s' if len(exprs) != 1 else ''} from "
                f"{outcome.source.name}",
            )
        except InputError as exc:
            self._error(f"{outcome.source.name}: the captured expressions cannot be added: {exc}")
            return
        for r in outcome.results:
            self.captured[capture_import.capture_key(outcome.base_mesh, r.expression)] = r.quality
        self._update_states()
        renamed = [f"{a} → {b}" for a, b in given.items() if a != b]
        text = f"Imported {len(given)} expression(s) from {outcome.source.name}."
        if renamed:
            text += " Renamed (name taken): " + ", ".join(renamed) + "."
        self.info.setText(text)
        self.message.emit(text)
        if self.report_dialog is not None:
            self.report_dialog.close()
        self.report_dialog = capture_import.CaptureReportDialog(outcome, given, self)
        self.report_dialog.show()

    def _import_failed(self, exc: BaseException, tb: str) -> None:
        if isinstance(exc, InputError):
            text = str(exc)
        else:  # a bug: the traceback goes to the terminal, the dialog says what it was
            print(tb, file=sys.stderr)
            text = f"internal error ({type(exc).__name__}: {exc})"
        self._error(f"Nothing was imported. {text}")

    def _import_cancelled(self) -> None:
        text = "Import from blendshapes cancelled: the library is unchanged."
        self.info.setText(text)
        self.message.emit(text)

    def _error(self, text: str) -> None:
        self.info.setText(f"<span style='color:#a00'>{html.escape(text)}</span>")
        self.message.emit(text)
        box = QMessageBox(
            QMessageBox.Icon.Critical,
            "Import expressions from blendshapes",
            text,
            QMessageBox.StandardButton.Ok,
            self,
        )
        box.setObjectName("capture_error")
        box.setTextFormat(Qt.TextFormat.PlainText)
        box.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        box.open()  # not a modal loop
        self.last_error = box
