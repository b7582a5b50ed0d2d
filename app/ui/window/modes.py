"""The viewports' tool modes: what a click or a drag on a model does.

Three modes, one at a time (an exclusive action group in the toolbar and the Edit menu,
named in the status bar):

- **View** (the default, and the mode every start begins in): clicks and drags only turn
  the camera; nothing in the project can change by accident.
- **Landmarks**: a click places the landmark selected in the Landmarks panel, a drag on a
  marker moves it along the surface.
- **Zones**: the selected zone of the selected expression gets handles on the base (centre,
  arrow tip, ring, arc); a click on the surface offers "centre here".

The mode is never saved: a session that ended in Landmarks mode starts the next one in View,
so a first click never moves the base's landmarks. Moving a base landmark makes every
recorded expression out of date (its proportions were measured with the old one); the first
such edit of a session asks first (:meth:`ToolModes.confirm_base_edit`).
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QAction, QActionGroup, QKeySequence
from PySide6.QtWidgets import QLabel, QMessageBox

from app.model.character import FRAME_LANDMARKS

VIEW, LANDMARKS, ZONES = "view", "landmarks", "zones"

#: Per mode: the action's text, its shortcut, and what the status bar says it does.
MODES = {
    VIEW: ("&View mode", "V", "View: drag turns the camera; nothing changes the project"),
    LANDMARKS: (
        "&Landmarks mode",
        "L",
        "Landmarks: a click places the selected landmark; drag a marker to move it",
    ),
    ZONES: (
        "&Zones mode",
        "Z",
        "Zones: drag a handle of the selected zone (centre, arrow tip, ring, arc); "
        "a click on the base offers 'centre here'",
    ),
}


class ToolModes(QObject):
    """The mode of ``win``'s viewports (``win.modes``)."""

    changed = Signal(str)

    def __init__(self, win):
        super().__init__(win)
        self.win = win
        self.mode = VIEW
        self.group = QActionGroup(win)
        self.group.setExclusive(True)
        self.actions: dict[str, QAction] = {}
        for key, (text, shortcut, tip) in MODES.items():
            act = QAction(text, win)
            act.setCheckable(True)
            act.setShortcut(QKeySequence(shortcut))
            act.setToolTip(f"{tip} ({shortcut})")
            act.setStatusTip(tip)
            act.setChecked(key == VIEW)
            act.triggered.connect(lambda _c=False, k=key: self.set_mode(k))
            self.group.addAction(act)
            self.actions[key] = act
        self.label = QLabel()
        self.label.setToolTip("The tool mode: what a click or a drag on a model does")
        self._asked_base_edit = False
        #: Asks the user a yes/no question (tests replace it).
        self.ask: Callable[[str, str], bool] = self._ask_dialog
        self._show()

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown tool mode {mode!r}")
        self.actions[mode].setChecked(True)
        if mode == self.mode:
            return
        self.mode = mode
        self._show()
        self.changed.emit(mode)

    def _show(self) -> None:
        text = MODES[self.mode][2]
        self.label.setText(f"Mode: {text.split(':')[0]}")
        self.label.setToolTip(text)
        for view in self.win.views.all_views() if hasattr(self.win, "base_view") else ():
            view.tool = self.mode

    # -- the warning before recorded expressions go out of date --------------------------
    def stale_after(self, code: str) -> list[str]:
        """The recorded expressions that moving the base's landmark ``code`` makes out of
        date: all of them for a landmark of the face frame, else those whose zones or
        recorded measures use it."""
        lib = self.win.doc.library
        recorded = [e for e in lib.expressions if e.proportions]
        if code in (*FRAME_LANDMARKS, "gn"):
            return [e.name for e in recorded]
        measures = {m.name for m in lib.measures if code in m.landmarks}
        return [
            e.name
            for e in recorded
            if any(code in z.landmarks_used() for z in e.zones) or measures & set(e.proportions)
        ]

    def confirm_base_edit(self, what: str, code: str) -> bool:
        """May ``what`` (moving the base's landmark ``code``) go ahead? The first time in a
        session that recorded expressions would go out of date, ask; later, go ahead."""
        names = self.stale_after(code)
        if not names or self._asked_base_edit:
            return True
        shown = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
        ok = self.ask(
            "Recorded expressions go out of date",
            f"{what} changes the base's landmarks. The proportions of {len(names)} recorded "
            f"expression(s) ({shown}) were measured with the old ones: they will be "
            "'out of date: the base's landmarks moved since recorded' until you record again "
            "(Expression ▸ Record proportions, Ctrl+R).\n\nGo ahead? (You will not be asked "
            "again in this session.)",
        )
        if ok:
            self._asked_base_edit = True
        return ok

    def _ask_dialog(self, title: str, text: str) -> bool:
        answer = QMessageBox.question(
            self.win,
            title,
            text,
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.Cancel,
            QMessageBox.StandardButton.Cancel,
        )
        return answer == QMessageBox.StandardButton.Yes
