"""The measures panel: define and edit measures, and see their values.

The table gives, on the base, each measure's neutral value, its value with the selected
expression applied and the proportion (expression / neutral for lengths, the difference for
angles), beside the proportion stored in the library. The selected measure is highlighted in
the viewports.
"""

from __future__ import annotations

import json
import math

from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.core.errors import DocumentError, InputError
from app.deform.measures import is_length
from app.model.cloning import NeutralValues, record_expression
from app.model.rules import MeasureDef
from app.ui import edits
from app.ui.document import Document
from app.ui.panels.widgets import button_row, error_label, read_only_table

KINDS = ["distance", "axial", "tangential", "axis_angle", "angle"]
COLUMNS = ["Measure", "Kind", "Landmarks", "Neutral", "Expression", "Proportion", "Stored"]


def _value(v: float | None, kind: str) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    return f"{math.degrees(v):.2f}°" if not is_length(kind) else f"{v:.4g}"


def _prop(v: float | None, kind: str) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    return f"{math.degrees(v):+.2f}°" if not is_length(kind) else f"{v:.4f}"


class MeasuresPanel(QWidget):
    measure_selected = Signal(str)

    def __init__(self, doc: Document, parent: QWidget | None = None):
        super().__init__(parent)
        self.doc = doc
        self.expression = ""
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        self.caption = QLabel("")
        lay.addWidget(self.caption)
        row = QHBoxLayout()
        self.table = read_only_table(COLUMNS, fit_columns=False)
        self.table.setAlternatingRowColors(True)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.currentCellChanged.connect(lambda r, *_: self._row_changed(r))
        row.addWidget(self.table, 3)

        box = QWidget()
        form = QFormLayout(box)
        form.setContentsMargins(4, 0, 0, 0)
        self.name = QLineEdit()
        self.kind = QComboBox()
        self.kind.addItems(KINDS)
        self.kind.setToolTip(
            "distance |b-a| · axial (b-a)·axis · tangential: length over the "
            "surface · axis_angle: angle of b-a to an axis · angle at b"
        )
        self.landmarks = QLineEdit()
        self.landmarks.setToolTip("Landmark codes: two (three for an angle, the vertex second)")
        self.axis = QComboBox()
        self.axis.addItems(["—", "x", "y", "z"])
        self.axis.setToolTip("Face-frame axis, for axial and axis_angle measures")
        self.description = QLineEdit()
        form.addRow("Name", self.name)
        form.addRow("Kind", self.kind)
        form.addRow("Landmarks", self.landmarks)
        form.addRow("Axis", self.axis)
        form.addRow("Description", self.description)
        buttons, (self.add_button, self.apply_button, self.delete_button) = button_row(
            ("Add", self.add), ("Apply", self.apply), ("Delete", self.delete)
        )
        form.addRow(buttons)
        self.error = error_label()
        form.addRow(self.error)
        row.addWidget(box, 2)
        lay.addLayout(row, 1)
        self._cache: dict[tuple, tuple] = {}
        self._sized = False
        doc.library_changed.connect(self._library_changed)
        # a drag moves a landmark many times a second: recompute the values once it rests
        self._later = QTimer(self)
        self._later.setSingleShot(True)
        self._later.setInterval(250)
        self._later.timeout.connect(self.refresh)
        doc.landmarks_changed.connect(lambda e, _c: self._later.start() if e is doc.base else None)
        doc.project_replaced.connect(self.refresh)
        doc.models_changed.connect(self.refresh)
        self.refresh()

    # -- values -------------------------------------------------------------------------------
    def values(self) -> tuple[dict, dict, dict, str]:
        """(neutral, expression value, proportion, problem) per measure name on the base."""
        lib = self.doc.library
        base = self.doc.base
        key = (
            id(base.mesh),
            self.doc.version(base),
            self.expression,
            json.dumps(lib.to_dict(), sort_keys=True),
        )
        if key in self._cache:
            return self._cache[key]
        neutral, value, prop, problem = {}, {}, {}, ""
        char = self.doc.character(base)
        nv = NeutralValues(char, lib)
        for m in lib.measures:
            try:
                neutral[m.name] = nv[m.name]
            except (InputError, ValueError) as exc:
                problem = problem or str(exc)
        if self.expression and self.expression in lib.expression_names():
            try:
                rep = record_expression(lib.expression(self.expression), char, lib)
                prop = dict(rep.expression.proportions)
                for m in lib.measures:
                    if m.name in prop and m.name in neutral:
                        value[m.name] = (
                            neutral[m.name] * prop[m.name]
                            if is_length(m.kind)
                            else neutral[m.name] + prop[m.name]
                        )
            except (InputError, ValueError) as exc:
                problem = str(exc)
        out = (neutral, value, prop, problem)
        self._cache = {key: out}
        return out

    def set_expression(self, name: str) -> None:
        self.expression = name
        self.refresh()

    def _library_changed(self, hint) -> None:
        self.refresh(select=(hint or {}).get("measure"))

    def refresh(self, select: str | None = None) -> None:
        lib = self.doc.library
        current = select or self.selected()
        neutral, value, prop, problem = self.values()
        expr = (
            lib.expression(self.expression) if self.expression in lib.expression_names() else None
        )
        stored = expr.proportions if expr is not None else {}
        self.caption.setText(
            f"On the base ({self.doc.base.name})"
            + (
                f", with “{self.expression}”"
                if expr is not None
                else ": select an expression for its values"
            )
            + (f" — {problem}" if problem else "")
        )
        self._later.stop()
        t = self.table
        t.blockSignals(True)
        t.setUpdatesEnabled(False)
        t.setRowCount(len(lib.measures))
        for i, m in enumerate(lib.measures):
            lms = ", ".join(m.landmarks) + (f" ({m.axis})" if m.axis else "")
            cells = [
                m.name,
                m.kind,
                lms,
                _value(neutral.get(m.name), m.kind),
                _value(value.get(m.name), m.kind),
                _prop(prop.get(m.name), m.kind),
                _prop(stored.get(m.name), m.kind),
            ]
            for j, text in enumerate(cells):
                item = t.item(i, j)
                if item is None:  # items are reused: creating them is what costs
                    item = QTableWidgetItem(text)
                    t.setItem(i, j, item)
                elif item.text() != text:
                    item.setText(text)
                if j == 0:
                    item.setToolTip(m.description)
        names = lib.measure_names()
        t.setUpdatesEnabled(True)
        t.blockSignals(False)
        if current in names:
            self.table.setCurrentCell(names.index(current), 0)
        if not self._sized and lib.measures:
            self.table.resizeColumnsToContents()
            self._sized = True
        self._fill_form()

    def selected(self) -> str:
        r = self.table.currentRow()
        names = self.doc.library.measure_names()
        return names[r] if 0 <= r < len(names) else ""

    def select(self, name: str) -> None:
        names = self.doc.library.measure_names()
        if name in names:
            self.table.setCurrentCell(names.index(name), 0)

    def _row_changed(self, _row: int) -> None:
        self._fill_form()
        self.error.setText("")
        self.measure_selected.emit(self.selected())

    def _fill_form(self) -> None:
        name = self.selected()
        if not name:
            return
        m = self.doc.library.measure(name)
        self.name.setText(m.name)
        self.kind.setCurrentText(m.kind)
        self.landmarks.setText(", ".join(m.landmarks))
        self.axis.setCurrentText(m.axis or "—")
        self.description.setText(m.description)

    # -- edits --------------------------------------------------------------------------------
    def _form_measure(self) -> MeasureDef:
        name = self.name.text().strip()
        if not name:
            raise InputError("a measure needs a name")
        codes = [
            c for c in self.landmarks.text().replace(";", ",").replace(" ", ",").split(",") if c
        ]
        axis = None if self.axis.currentText() == "—" else self.axis.currentText()
        m = MeasureDef(
            name, self.kind.currentText(), tuple(codes), axis, self.description.text().strip()
        )
        if not m.arity_ok():
            from app.deform.measures import ARITY, NEEDS_AXIS

            need_axis = m.kind in NEEDS_AXIS
            raise InputError(
                f"a {m.kind} measure takes {ARITY[m.kind]} landmarks and "
                f"{'an axis' if need_axis else 'no axis'}"
            )
        return m

    def _run(self, fn, text: str, select: str) -> bool:
        try:
            new = fn()
        except DocumentError as exc:
            self.error.setText(f"Refused: {exc.path}: {exc.problem}")
            return False
        except InputError as exc:
            self.error.setText(f"Refused: {exc}")
            return False
        self.error.setText("")
        self.doc.edit_library(
            new,
            text,
            {"measure": select, "expression": self.expression},
            {"measure": self.selected(), "expression": self.expression},
        )
        return True

    def add(self) -> bool:
        def fn():
            m = self._form_measure()
            return edits.add_measure(self.doc.library, m)

        return self._run(fn, f"Add measure {self.name.text().strip()}", self.name.text().strip())

    def apply(self) -> bool:
        old = self.selected()
        if not old:
            return self.add()

        def fn():
            return edits.replace_measure(self.doc.library, old, self._form_measure())

        return self._run(fn, f"Edit measure {old}", self.name.text().strip())

    def delete(self) -> bool:
        name = self.selected()
        if not name:
            return False
        return self._run(
            lambda: edits.delete_measure(self.doc.library, name), f"Delete measure {name}", ""
        )
