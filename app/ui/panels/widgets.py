"""Small widget builders the panels share."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QAbstractItemView,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QPushButton,
    QTableWidget,
)

ERROR_STYLE = "color: #b00000;"


def button_row(*buttons: tuple[str, object]) -> tuple[QHBoxLayout, list[QPushButton]]:
    """A row of push buttons, each ``(label, slot)``; returns the layout and the buttons."""
    row = QHBoxLayout()
    made = []
    for label, slot in buttons:
        b = QPushButton(label)
        b.clicked.connect(slot)
        row.addWidget(b)
        made.append(b)
    return row, made


def error_label() -> QLabel:
    """The inline error line under a form: red, wrapped, selectable (to copy the reason)."""
    label = QLabel("")
    label.setWordWrap(True)
    label.setStyleSheet(ERROR_STYLE)
    label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
    return label


def read_only_table(
    columns, rows: int = 0, select_rows: bool = True, fit_columns: bool = True
) -> QTableWidget:
    """A table the user reads but does not type into: no row numbers, whole-row single
    selection, columns sized to their contents with the last one stretched (or, without
    ``fit_columns``, left for the user to size)."""
    t = QTableWidget(rows, len(columns))
    t.setHorizontalHeaderLabels(list(columns))
    t.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
    t.verticalHeader().setVisible(False)
    if select_rows:
        t.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        t.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
    header = t.horizontalHeader()
    if fit_columns:
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setStretchLastSection(True)
    else:
        header.setSectionResizeMode(QHeaderView.ResizeMode.Interactive)
    return t


# A clone's verdict (app.model.cloning.verdicts) as the panels show it.
VERDICT_MARK = {"reads": "✓", "weak": "⚠", "broken": "✗"}
VERDICT_COLOUR = {"reads": "#006400", "weak": "#a05a00", "broken": "#b00000"}
