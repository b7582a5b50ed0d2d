"""Clone residuals: per measure, the stored proportion and what the clone achieved."""

from __future__ import annotations

import math
from html import escape

from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (
    QLabel,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.model.cloning import CloneResult
from app.ui.panels.widgets import VERDICT_COLOUR, read_only_table

COLUMNS = [
    "Expression",
    "Verdict",
    "Measure",
    "Kind",
    "Role",
    "Stored",
    "Rules only",
    "Clone",
    "Error",
    "Tolerance",
    "OK",
]


#: The colour of each verdict's word.


def _fmt(v: float, kind: str) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    if kind in ("axis_angle", "angle"):
        return f"{math.degrees(v):+.2f}°"
    return f"{v:.4f}"


class ResidualsPanel(QWidget):
    """A table of the last clone's residuals on one target."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        self.summary = QLabel("Clone an expression to see how well each measure is reproduced.")
        self.summary.setWordWrap(True)
        lay.addWidget(self.summary)
        self.table = read_only_table(COLUMNS, select_rows=False)
        self.table.setAlternatingRowColors(True)
        lay.addWidget(self.table, 1)

    def show_results(self, target: str, results: list[CloneResult]) -> None:
        rows = [(c, r) for c in results for r in c.residuals]
        self.table.setRowCount(len(rows))
        bad = QBrush(QColor("#ffd6d6"))
        verdicts = {id(c): c.verdict for c in results}
        for i, (c, r) in enumerate(rows):
            judged = verdicts[id(c)]
            # angles: stored/achieved are differences in radians, shown in degrees
            cells = [
                c.expression,
                judged.word,
                r.measure,
                r.kind,
                r.role,
                _fmt(r.stored, r.kind),
                _fmt(r.initial, r.kind),
                _fmt(r.achieved, r.kind),
                _fmt(r.error, r.kind),
                _fmt(r.tolerance, r.kind),
                "yes" if r.ok else ("refused" if r.refused else "no"),
            ]
            for j, text in enumerate(cells):
                item = QTableWidgetItem(text)
                if r.refused:
                    item.setToolTip(r.refused)
                elif j < 2:
                    item.setToolTip(judged.text())
                if j == 1:
                    item.setForeground(QBrush(QColor(VERDICT_COLOUR[judged.word])))
                if not r.ok and r.role == "reached":
                    item.setBackground(bad)
                self.table.setItem(i, j, item)
        ok = sum(c.ok for c in results)
        secs = sum(c.solve_seconds for c in results)
        lines = []
        for word in ("broken", "weak", "reads"):
            judged = [(c.expression, verdicts[id(c)]) for c in results]
            these = [(n, v) for n, v in judged if v.word == word]
            if not these:
                continue
            colour = VERDICT_COLOUR[word]
            items = "".join(
                f"<li><b>{escape(n)}</b>"
                + (f": {escape('; '.join(v.reasons))}" if v.reasons else "")
                + "</li>"
                for n, v in these
            )
            if word == "reads":
                items = "<li>" + ", ".join(escape(n) for n, _ in these) + "</li>"
            lines.append(
                f"<span style='color:{colour}'><b>{word}</b> ({len(these)})</span>"
                f"<ul style='margin:0'>{items}</ul>"
            )
        self.summary.setText(
            f"<b>{escape(target)}</b>: {ok} of {len(results)} expressions within "
            f"tolerance on every measure they reach (solve {secs:.2f} s). "
            "Stored = proportion on the base; lengths are ratios, angles "
            "differences.<br>" + "".join(lines)
        )

    def clear(self) -> None:
        self.table.setRowCount(0)
