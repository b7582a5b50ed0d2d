"""The landmark panel: the catalog with what is confirmed or proposed on the model being
landmarked, the tools that place and propose landmarks, and the clone checklist.

Choose a landmark in the list, then click the surface in that model's viewport to place it
there; drag a marker to move it along the surface. ``N`` jumps to the next landmark that is
not confirmed yet.

Review: "Detect landmarks" (human-like faces, in a worker thread) and "Propose from picks"
(once 4 or more landmarks that are not all in one plane are confirmed) add *proposed*
landmarks, each with a confidence; they never replace confirmed ones. Proposals are listed
as "proposed 0.82" and drawn as rings coloured by confidence; accept the selected one (``A``)
or all of them, reject one or all, or drag a ring to confirm it where it is dropped. Every one
of these is one undo step.

The clone checklist at the bottom lists the expressions that cannot be cloned onto this
model yet: the landmarks they need that are missing, and those that are only proposed.
Only confirmed landmarks count. Below it, the model's findings
(:func:`app.model.diagnosis.diagnose`: closed eyes or mouth, landmarks off the surface or on
the wrong side, strong asymmetry, loose vertices, separate parts), each one line, worked out
a moment after the landmarks rest; a finding that breaks an expression keeps the checklist
from saying it can be cloned, and one with a cure has its button (**Cut openings…**, which
asks the window through :attr:`LandmarksPanel.cure_requested`).
"""

from __future__ import annotations

from collections.abc import Callable
from html import escape

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QBrush, QColor, QFont, QKeySequence
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QFrame,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QPushButton,
    QScrollArea,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.core.errors import InputError
from app.model.diagnosis import CURES, Finding, diagnose
from app.model.project import ModelEntry
from app.model.proposals import checklist
from app.ui.document import Document
from app.ui.panels.widgets import ERROR_STYLE, button_row
from app.ui.viewport.overlays import PROPOSAL_RAMP, confidence_colour

CONFIRMED = "confirmed"
MISSING = "missing"
PROPOSED = "proposed"
INFO_STYLE = "color: #333;"
SOURCE_TEXT = {
    "picks": "carried from the confirmed landmarks (propose from picks)",
    "detected": "detected on the rendered face (MediaPipe)",
    "mirrored": "mirrored from the other side",
    "midline": "snapped to the midline",
}


def _hex(rgb, darken: float = 1.0) -> str:
    return QColor.fromRgbF(*(min(1.0, c * darken) for c in rgb)).name()


class LandmarkPanel(QWidget):
    """Catalog list, landmark tools, the review of proposals and the clone checklist for
    one model.

    Parameters
    ----------
    doc : Document
    start_job : callable, optional
        ``start_job(title, fn, on_done) -> Job`` runs detection in a worker thread (the
        window's, so it shows errors and stops the job when closing); default: a plain
        :class:`app.ui.workers.Job`.
    """

    selected_changed = Signal(str)  # code ("" for none)
    entry_chosen = Signal(int)  # index into doc.entries()
    labels_toggled = Signal(bool)
    cure_requested = Signal(str)  # a key of app.model.diagnosis.CURES ("cut_openings")

    def __init__(
        self, doc: Document, parent: QWidget | None = None, start_job: Callable | None = None
    ):
        super().__init__(parent)
        self.doc = doc
        self.entry: ModelEntry | None = None
        self._start_job = start_job or self._plain_job
        self._detecting: ModelEntry | None = None
        self.detection_job = None
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)

        top = QHBoxLayout()
        top.addWidget(QLabel("Model:"))
        self.model_box = QComboBox()
        self.model_box.setToolTip("The model whose landmarks you edit (or click its viewport)")
        self.model_box.activated.connect(self.entry_chosen.emit)
        top.addWidget(self.model_box, 1)
        lay.addLayout(top)

        self.filter = QLineEdit()
        self.filter.setPlaceholderText("Filter by code, name or region")
        self.filter.setClearButtonEnabled(True)
        self.filter.textChanged.connect(self._apply_filter)
        self.labels = QCheckBox("Labels")
        self.labels.setToolTip("Show landmark labels in the viewports")
        self.labels.setChecked(True)
        self.labels.toggled.connect(self.labels_toggled.emit)
        row = QHBoxLayout()
        row.addWidget(self.filter, 1)
        row.addWidget(self.labels)
        lay.addLayout(row)

        self.tree = QTreeWidget()
        self.tree.setColumnCount(4)
        self.tree.setHeaderLabels(["Code", "Name", "State", "Mirror"])
        self.tree.setRootIsDecorated(False)
        self.tree.setUniformRowHeights(True)
        self.tree.setAlternatingRowColors(True)
        hdr = self.tree.header()
        hdr.setSectionResizeMode(0, QHeaderView.ResizeMode.ResizeToContents)
        hdr.setSectionResizeMode(1, QHeaderView.ResizeMode.Stretch)
        hdr.setSectionResizeMode(2, QHeaderView.ResizeMode.ResizeToContents)
        hdr.setSectionResizeMode(3, QHeaderView.ResizeMode.ResizeToContents)
        self.tree.currentItemChanged.connect(self._current_changed)
        lay.addWidget(self.tree, 1)

        self.description = QLabel("")
        self.description.setWordWrap(True)
        self.description.setStyleSheet("color: #333;")
        self.description.setMinimumHeight(34)
        self.description.setMaximumHeight(48)
        lay.addWidget(self.description)

        row, (self.next_button, self.delete_button, self.mirror_rl, self.mirror_lr) = button_row(
            ("Next unplaced", self.select_next_unplaced),
            ("Delete", self.delete_selected),
            ("Mirror R→L", lambda: self.mirror("right")),
            ("Mirror L→R", lambda: self.mirror("left")),
        )
        self.next_button.setToolTip("Select the next landmark that is not confirmed (N)")
        self.delete_button.setToolTip(
            "Remove the selected landmark from the model (a proposed one is rejected)"
        )
        self.mirror_rl.setToolTip(
            "Copy the subject's right-side landmarks onto the left, "
            "reflected across the face's mid-plane"
        )
        self.mirror_lr.setToolTip("Copy the subject's left-side landmarks onto the right")
        lay.addLayout(row)

        # -- review of proposals
        row, (self.detect_button, self.propose_button) = button_row(
            ("Detect landmarks", self.detect), ("Propose from picks", self.propose)
        )
        self.detect_button.setToolTip(
            "Find the landmarks on a human-like face (MediaPipe on "
            "renders of the model); they are proposed, not confirmed"
        )
        lay.addLayout(row)
        (
            row,
            (
                self.accept_button,
                self.accept_all_button,
                self.reject_button,
                self.reject_all_button,
            ),
        ) = button_row(
            ("Accept", self.accept_selected),
            ("Accept all", self.accept_all),
            ("Reject", self.reject_selected),
            ("Reject all", self.reject_all),
        )
        self.accept_button.setShortcut(QKeySequence("A"))
        self.accept_button.setToolTip("Confirm the selected proposed landmark where it is (A)")
        self.accept_all_button.setToolTip("Confirm every proposed landmark (one undo step)")
        self.reject_button.setToolTip("Drop the selected proposal")
        self.reject_all_button.setToolTip("Drop every proposal of this model")
        lay.addLayout(row)
        self.review = QLabel("")
        self.review.setWordWrap(True)
        self.review.setTextFormat(Qt.TextFormat.RichText)
        self.review.setToolTip(
            "Accept a proposal (A), reject it, or drag its ring on the model "
            "to confirm it where you drop it"
        )
        lay.addWidget(self.review)

        self.count = QLabel("")
        self.count.setWordWrap(True)
        lay.addWidget(self.count)
        lay.addWidget(QLabel("<b>Clone checklist</b> (counts confirmed landmarks only)"))
        self.check = QLabel("")
        self.check.setWordWrap(True)
        self.check.setTextFormat(Qt.TextFormat.RichText)
        self.check.setAlignment(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignLeft)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QFrame.Shape.NoFrame)
        scroll.setWidget(self.check)
        scroll.setMaximumHeight(110)
        scroll.setMinimumHeight(48)
        lay.addWidget(scroll)
        self.findings_label = QLabel("")
        self.findings_label.setWordWrap(True)
        self.findings_label.setTextFormat(Qt.TextFormat.RichText)
        self.findings_label.setAlignment(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignLeft)
        self.findings_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.findings_scroll = QScrollArea()
        self.findings_scroll.setWidgetResizable(True)
        self.findings_scroll.setFrameShape(QFrame.Shape.NoFrame)
        self.findings_scroll.setWidget(self.findings_label)
        self.findings_scroll.setMinimumHeight(120)
        self.findings_scroll.setMaximumHeight(220)
        self.findings_scroll.setVisible(False)
        lay.addWidget(self.findings_scroll)
        self.cure_button = QPushButton(CURES["cut_openings"])
        self.cure_button.setToolTip(
            "Cut the closed eyes and mouth open (or delete a scan's skin pockets), with a "
            "preview; one undo step"
        )
        self.cure_button.clicked.connect(lambda: self.cure_requested.emit("cut_openings"))
        self.cure_button.setVisible(False)
        lay.addWidget(self.cure_button)
        self._findings: tuple | None = None  # (key, findings)
        self._diagnose_later = QTimer(self)
        self._diagnose_later.setSingleShot(True)
        self._diagnose_later.setInterval(250)
        self._diagnose_later.timeout.connect(self._diagnosed)
        self.message = QLabel("")
        self.message.setWordWrap(True)
        self.message.setStyleSheet(ERROR_STYLE)
        self.message.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        lay.addWidget(self.message)

        self._items: dict[str, QTreeWidgetItem] = {}
        self._build_items()
        doc.landmarks_changed.connect(self._landmarks_changed)
        doc.proposals_changed.connect(lambda e: self._landmarks_changed(e, ""))
        doc.library_changed.connect(lambda _h: self._update_check())
        doc.models_changed.connect(self.refresh_models)
        doc.project_replaced.connect(self.refresh_models)

    # -- building -----------------------------------------------------------------------------
    def _build_items(self) -> None:
        for lm in self.doc.catalog:
            item = QTreeWidgetItem([lm.code, lm.name, "", lm.mirror or "—"])
            item.setToolTip(1, lm.description)
            item.setData(0, Qt.ItemDataRole.UserRole, lm.code)
            self.tree.addTopLevelItem(item)
            self._items[lm.code] = item

    def refresh_models(self) -> None:
        entries = self.doc.entries()
        self.model_box.blockSignals(True)
        self.model_box.clear()
        for i, e in enumerate(entries):
            self.model_box.addItem(("Base: " if i == 0 else "Target: ") + e.name)
        if self.entry is not None and any(e is self.entry for e in entries):
            self.model_box.setCurrentIndex([id(e) for e in entries].index(id(self.entry)))
        self.model_box.blockSignals(False)

    def set_entry(self, entry: ModelEntry) -> None:
        if entry is not self.entry:
            self.say("")
        self.entry = entry
        self.refresh_models()
        self._refresh_states()

    # -- state --------------------------------------------------------------------------------
    def state_text(self, code: str) -> str:
        """What the list says about ``code``: confirmed, "proposed 0.82" or missing."""
        if self.entry is None:
            return ""
        if code in self.entry.landmarks:
            return CONFIRMED
        p = self.entry.proposals.get(code)
        return f"{PROPOSED} {p.confidence:.2f}" if p is not None else MISSING

    def _refresh_states(self) -> None:
        if self.entry is None:
            return
        placed = self.entry.landmarks
        props = self.entry.proposals
        missing_brush = QBrush(QColor("#b00000"))
        ok_brush = QBrush(QColor("#006400"))
        plain, italic = QFont(self.tree.font()), QFont(self.tree.font())
        italic.setItalic(True)
        for code, item in self._items.items():
            item.setText(2, self.state_text(code))
            p = None if code in placed else props.get(code)
            if p is not None:
                brush = QBrush(QColor(_hex(confidence_colour(p.confidence), 0.8)))
                item.setForeground(2, brush)
                item.setForeground(0, brush)
                item.setToolTip(
                    2,
                    f"Proposed, confidence {p.confidence:.2f}: "
                    f"{SOURCE_TEXT.get(p.source, p.source)}. Accept (A), reject, or "
                    "drag its ring to confirm it elsewhere.",
                )
                item.setFont(0, italic)
            else:
                item.setForeground(2, ok_brush if code in placed else missing_brush)
                item.setForeground(0, QBrush(self.tree.palette().text().color()))
                item.setToolTip(2, "")
                item.setFont(0, plain)
        n = len(self.doc.catalog)
        low = sum(p.confidence < 0.5 for p in props.values())
        self.count.setText(
            f"{len(placed)} of {n} landmarks confirmed on {self.entry.name}"
            + (f", {len(props)} proposed" if props else "")
            + (f" ({low} below 0.5)" if low else "")
        )
        self._update_review()
        self._update_check()
        self._update_description()
        self._update_buttons()

    def _landmarks_changed(self, entry, _code) -> None:
        if entry is self.entry:
            self._refresh_states()

    def _update_review(self) -> None:
        stops = "".join(f"<span style='color:{_hex(c)}'>◯</span>" for _, c in PROPOSAL_RAMP)
        self.review.setText(
            f"<span style='color:#444'>● confirmed (colour: side) &nbsp; "
            f"{stops} proposed, confidence low → high; drag a ring to confirm "
            "it</span>"
        )

    def _update_buttons(self) -> None:
        entry = self.entry
        props = entry.proposals if entry is not None else {}
        code = self.selected()
        self.detect_button.setEnabled(entry is not None and self._detecting is None)
        self.detect_button.setText(
            "Detecting…" if self._detecting is not None else "Detect landmarks"
        )
        why = self.doc.propose_problem(entry) if entry is not None else "no model"
        self.propose_button.setEnabled(why is None)
        self.propose_button.setToolTip(
            "Carry the template's landmarks (the base face) through the confirmed ones onto "
            "this model; they are proposed, not confirmed" + (f".\nNot now: {why}" if why else "")
        )
        self.accept_button.setEnabled(code in props)
        self.reject_button.setEnabled(code in props)
        self.accept_all_button.setEnabled(bool(props))
        self.reject_all_button.setEnabled(bool(props))

    def cannot_clone(self) -> list[tuple[str, list[str]]]:
        """Expressions that cannot be applied to the model, with the landmarks they need that
        are not confirmed (missing or only proposed)."""
        if self.entry is None:
            return []
        items = checklist(self.doc.library, self.entry.landmarks)
        return [(i.expression, sorted(i.missing)) for i in items if not i.ready]

    def _findings_key(self) -> tuple:
        e = self.entry
        return (id(e), self.doc.version(e), id(e.mesh), id(self.doc.library))

    def findings(self) -> list[Finding]:
        """What will go wrong when cloning the library onto the panel's model
        (:func:`app.model.diagnosis.diagnose`), worked out now if the landmarks, the mesh or
        the library changed since."""
        if self.entry is None:
            return []
        key = self._findings_key()
        if self._findings is None or self._findings[0] != key:
            try:
                found = diagnose(self.doc.character(self.entry), self.doc.library)
            except InputError as exc:
                found = [Finding("diagnosis", "warning", f"cannot check the model: {exc}")]
            self._findings = (key, found)
        return list(self._findings[1])

    def _diagnosed(self) -> None:
        if self.entry is not None:
            self.findings()
        self._update_check()

    def closed_openings(self) -> list[str]:
        """The openings (``"eye"``, ``"mouth"``) the findings say are closed."""
        found = [f for f in self.findings() if f.cure == "cut_openings"]
        return [k for k in ("eye", "mouth") if any(f.opening == k for f in found)]

    def _update_check(self) -> None:
        if self.entry is None or not self.doc.library.expressions:
            self.check.setText("")
            self.cure_button.setVisible(False)
            return
        current = self._findings is not None and self._findings[0] == self._findings_key()
        if not current:
            self._diagnose_later.start()  # after the landmarks rest (a drag moves them often)
        found = self.findings() if current else None
        # While a recount is pending, the model's last findings stay on screen (no jumping box).
        shown = found
        if shown is None and self._findings is not None and self._findings[0][0] == id(self.entry):
            shown = self._findings[1]
        items = [
            i
            for i in checklist(
                self.doc.library, self.entry.landmarks, self.entry.proposals, found or ()
            )
            if not i.sound
        ]
        lacking = [i for i in items if not i.ready]
        broken = [i for i in items if i.ready]
        total = len(self.doc.library.expressions)
        text = ""
        if lacking:
            rows = []
            for i in lacking:
                parts = []
                if i.missing:
                    parts.append(f"missing {', '.join(i.missing)}")
                if i.proposed:
                    parts.append(f"<i>proposed, not accepted:</i> {', '.join(i.proposed)}")
                rows.append(f"<li><b>{i.expression}</b>: {'; '.join(parts)}</li>")
            text += (
                f"<span style='color:#a00'>{len(lacking)} of {total} expressions "
                f"cannot be cloned yet:</span><ul style='margin:0'>{''.join(rows)}</ul>"
            )
        if broken:
            names = ", ".join(i.expression for i in broken)
            text += (
                f"<span style='color:#a00'>{len(broken)} of {total} expressions would "
                f"break:</span> {escape(names)} (see the findings)"
            )
        if not items and found is not None:
            text += (
                "<span style='color:#006400'>Every expression can be cloned onto this model.</span>"
            )
        elif not items:
            text += (
                "<span style='color:#555'>Every needed landmark is confirmed; "
                "checking the model…</span>"
            )
        self.check.setText(text)
        rows = "".join(
            f"<li><span style='color:{'#b00000' if f.breaks else '#a05a00'}'>"
            f"{'✗' if f.breaks else '⚠'}</span> {escape(f.message)}</li>"
            for f in shown or ()
        )
        self.findings_label.setText(
            f"<b>Findings</b> (what will go wrong when cloning)<ul style='margin:0'>{rows}</ul>"
            if rows
            else ""
        )
        self.findings_scroll.setVisible(bool(rows))
        self.cure_button.setVisible(any(f.cure for f in shown or ()))

    def _update_description(self) -> None:
        code = self.selected()
        if not code:
            self.description.setText("Select a landmark, then click on the model.")
            return
        lm = self.doc.catalog[code]
        self.description.setText(f"<b>{lm.code}</b> — {lm.name}: {lm.description}")
        self.description.setToolTip(lm.description)

    def say(self, text: str, error: bool = False) -> None:
        """One line under the panel: an error (red) or what an action did."""
        self.message.setStyleSheet(ERROR_STYLE if error else INFO_STYLE)
        self.message.setText(text)

    # -- selection ----------------------------------------------------------------------------
    def selected(self) -> str:
        item = self.tree.currentItem()
        return item.data(0, Qt.ItemDataRole.UserRole) if item is not None else ""

    def select(self, code: str) -> None:
        item = self._items.get(code)
        if item is not None:
            self.tree.setCurrentItem(item)
            self.tree.scrollToItem(item)

    def _current_changed(self, *_):
        self._update_description()
        self.say("")
        self._update_buttons()
        self.selected_changed.emit(self.selected())

    def select_next_unplaced(self) -> str:
        """Select the first landmark after the current one (wrapping) that is not confirmed
        (missing or proposed)."""
        if self.entry is None:
            return ""
        codes = list(self.doc.catalog.codes)
        cur = self.selected()
        start = codes.index(cur) + 1 if cur in codes else 0
        for k in range(len(codes)):
            code = codes[(start + k) % len(codes)]
            if code not in self.entry.landmarks and not self._items[code].isHidden():
                self.select(code)
                return code
        self.say("Every landmark is confirmed.")
        return ""

    def delete_selected(self) -> None:
        code = self.selected()
        if self.entry is None or not code:
            return
        if code in self.entry.landmarks:
            self.doc.delete_landmark(self.entry, code)
        elif code in self.entry.proposals:
            self.doc.reject_proposals(self.entry, [code])

    def mirror(self, side: str) -> None:
        """Mirror the shown model's ``side`` ("right"/"left") landmarks onto the other side
        (one undo step); a problem is said in the panel."""
        if self.entry is None:
            return
        try:
            n = self.doc.mirror_landmarks(self.entry, side)
        except Exception as exc:  # an InputError naming the missing landmarks
            self.say(str(exc), error=True)
            return
        self.say("" if n else f"No {side}-side landmarks to mirror.", error=not n)

    def _apply_filter(self, text: str) -> None:
        """Show the landmarks matching ``text``, best first: the exact code (selected, so
        typing ``n`` gives the nasion), then codes starting with it, then names starting
        with it, then any other match; an empty filter gives the catalog's order back."""
        t = text.strip().lower()
        ranked = []
        for k, lm in enumerate(self.doc.catalog):
            code, name = lm.code.lower(), lm.name.lower()
            hay = f"{code} {name} {lm.region}".lower()
            if t and t not in hay:
                rank = None
            elif not t:
                rank = 0
            elif code == t:
                rank = 0
            elif code.startswith(t):
                rank = 1
            elif name.startswith(t) or f" {t}" in f" {name}":
                rank = 2
            else:
                rank = 3
            ranked.append((4 if rank is None else rank, k, lm.code, rank is None))
        current = self.tree.currentItem()
        self.tree.blockSignals(True)
        for _ in range(self.tree.topLevelItemCount()):
            self.tree.takeTopLevelItem(0)
        for _, _, code, hidden in sorted(ranked):
            item = self._items[code]
            self.tree.addTopLevelItem(item)
            item.setHidden(hidden)
        self.tree.blockSignals(False)
        exact = next((c for r, _, c, _h in sorted(ranked) if r == 0 and c.lower() == t), None)
        if exact is not None:
            self.select(exact)
        elif current is not None and not current.isHidden():
            self.tree.setCurrentItem(current)
        else:  # the selection was filtered away
            self._current_changed()

    # -- proposals ----------------------------------------------------------------------------
    def _plain_job(self, title: str, fn, on_done):
        from app.ui.workers import Job

        return Job(self, title, fn, on_done)

    def detect(self):
        """Detect the landmarks of the current model in a worker thread; returns the job
        (``None`` if one is already running). The result is added as proposals."""
        entry = self.entry
        if entry is None or self._detecting is not None:
            return None
        from app.ui.detection_job import GuiThreadRenderer, detection_work

        mesh = entry.mesh
        self._detecting = entry
        self.say(f"Detecting landmarks on {entry.name}…")
        renderer = GuiThreadRenderer(mesh.vertices, mesh.faces, self)
        job = self._start_job(
            f"Detecting landmarks on {entry.name}",
            detection_work(mesh, renderer),
            lambda det: self._detected(entry, mesh, det),
        )
        job.finished.connect(renderer.close)
        job.finished.connect(renderer.deleteLater)
        job.finished.connect(self._detection_finished)
        self.detection_job = job
        self._update_buttons()
        return job

    def _detection_finished(self) -> None:
        job, self._detecting = self.detection_job, None
        if job is not None and job.outcome != "ok":
            self.say(
                "Detection was cancelled."
                if job.outcome == "cancelled"
                else f"Detection failed: {job.error}",
                error=job.outcome == "error",
            )
        self._update_buttons()

    def _detected(self, entry: ModelEntry, mesh, det) -> None:
        if not any(e is entry for e in self.doc.entries()) or entry.mesh is not mesh:
            self.say(
                f"{entry.name} changed while its landmarks were detected: nothing proposed.",
                error=True,
            )
            return
        if not det.detected:
            reason = det.message.removeprefix("not detected: ")
            self.say(
                f"Landmarks not detected on {entry.name} ({reason}): nothing proposed. "
                "Confirm 4 or more landmarks (eye corners, nose tip, mouth corners), "
                "then Propose from picks.",
                error=True,
            )
            return
        n = self.doc.add_detection(entry, det)
        kept = sum(c in entry.landmarks for c in det.points)
        text = (
            f"Detected {len(det.points)} landmarks on {entry.name} in {det.seconds:.1f} s: "
            f"{n} proposed"
        )
        if kept:
            text += f" ({kept} already confirmed, left as they are)"
        self.say(text + ".")

    def propose(self) -> int:
        """Propose every landmark that is not confirmed from the confirmed ones (inline: it
        takes about 10 ms). Returns how many were proposed."""
        if self.entry is None:
            return 0
        try:
            n = self.doc.propose_from_picks(self.entry)
        except InputError as exc:
            self.say(str(exc), error=True)
            return 0
        self.say(
            f"{n} landmarks proposed from the {len(self.entry.landmarks)} confirmed "
            f"on {self.entry.name}."
            if n
            else "Nothing new to propose."
        )
        return n

    def accept_selected(self) -> None:
        code = self.selected()
        if self.entry is not None and code in self.entry.proposals:
            self.doc.accept_proposals(self.entry, [code])

    def accept_all(self) -> None:
        if self.entry is not None:
            n = self.doc.accept_all(self.entry)
            if n:
                self.say(f"Accepted {n} proposed landmarks on {self.entry.name}.")

    def reject_selected(self) -> None:
        code = self.selected()
        if self.entry is not None and code in self.entry.proposals:
            self.doc.reject_proposals(self.entry, [code])

    def reject_all(self) -> None:
        if self.entry is not None:
            n = self.doc.reject_all(self.entry)
            if n:
                self.say(f"Rejected {n} proposed landmarks on {self.entry.name}.")
