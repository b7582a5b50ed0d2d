"""Small dialogs: export choices."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QCheckBox,
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QVBoxLayout,
    QWidget,
)


def _checklist(names: list[str], checked: set[str]) -> QListWidget:
    w = QListWidget()
    for n in names:
        item = QListWidgetItem(n)
        item.setFlags(item.flags() | Qt.ItemFlag.ItemIsUserCheckable)
        item.setCheckState(Qt.CheckState.Checked if n in checked else Qt.CheckState.Unchecked)
        w.addItem(item)
    return w


def checked(w: QListWidget) -> list[str]:
    return [
        w.item(i).text()
        for i in range(w.count())
        if w.item(i).checkState() == Qt.CheckState.Checked
    ]


class ExportDialog(QDialog):
    """Choose targets, expressions, formats and a folder."""

    def __init__(
        self,
        targets: list[str],
        current: str | None,
        expressions: list[str],
        folder: str,
        parent: QWidget | None = None,
        with_residuals: list[str] = (),
        residuals_on: bool = False,
    ):
        super().__init__(parent)
        self.setWindowTitle("Export clones")
        lay = QVBoxLayout(self)
        g = QGridLayout()
        g.addWidget(QLabel("Targets"), 0, 0)
        g.addWidget(QLabel("Expressions"), 0, 1)
        self.targets = _checklist(targets, {current} if current else set(targets))
        self.expressions = _checklist(expressions, set(expressions))
        g.addWidget(self.targets, 1, 0)
        g.addWidget(self.expressions, 1, 1)
        lay.addLayout(g)
        box = QGroupBox("Formats")
        bl = QHBoxLayout(box)
        self.glb = QCheckBox("GLB with one morph target per expression")
        self.glb.setChecked(True)
        self.obj = QCheckBox("OBJ per expression")
        self.ply = QCheckBox("PLY per expression")
        self.usd = QCheckBox("USD (UsdSkel blend shapes)")
        self.library = QCheckBox("the library (JSON)")
        self.library.setChecked(True)
        for b in (self.glb, self.obj, self.ply, self.usd, self.library):
            bl.addWidget(b)
        lay.addWidget(box)
        self.residuals = QCheckBox("Add the captured per-vertex residuals (not rules)")
        self.residuals.setToolTip(
            "Expressions with a residual kept by an import: "
            + (", ".join(with_residuals) if with_residuals else "none")
        )
        self.residuals.setEnabled(bool(with_residuals))
        self.residuals.setChecked(bool(with_residuals) and residuals_on)
        lay.addWidget(self.residuals)
        row = QHBoxLayout()
        row.addWidget(QLabel("Folder"))
        self.folder = QLineEdit(folder)
        row.addWidget(self.folder, 1)
        browse = QPushButton("Browse…")
        browse.clicked.connect(self._browse)
        row.addWidget(browse)
        lay.addLayout(row)
        bb = QDialogButtonBox(
            QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel
        )
        bb.button(QDialogButtonBox.StandardButton.Ok).setText("Export")
        bb.accepted.connect(self.accept)
        bb.rejected.connect(self.reject)
        lay.addWidget(bb)
        self.resize(640, 420)

    def _browse(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Export to", self.folder.text())
        if d:
            self.folder.setText(d)

    def choices(self) -> dict:
        return {
            "targets": checked(self.targets),
            "expressions": checked(self.expressions),
            "glb": self.glb.isChecked(),
            "obj": self.obj.isChecked(),
            "ply": self.ply.isChecked(),
            "usd": self.usd.isChecked(),
            "library": self.library.isChecked(),
            "residuals": self.residuals.isChecked(),
            "folder": Path(self.folder.text().strip() or "."),
        }
