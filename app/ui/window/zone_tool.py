"""The Zones tool mode: handles on the selected zone of the selected expression, on the base.

Filled in by the zone handles (:mod:`app.ui.viewport.handles`)."""

from __future__ import annotations

from PySide6.QtCore import QObject


class ZoneTool(QObject):
    """What the Zones mode does with ``win``'s base view."""

    def __init__(self, win):
        super().__init__(win)
        self.win = win

    def surface_clicked(self, entry, hit) -> None:
        self.win.statusBar().showMessage("Select a zone in the Rule editor first.", 5000)
