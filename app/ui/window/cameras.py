"""The View menu's cameras and display: standard views from each model's own face frame,
shaded / wireframe / both, frame the selection, and the camera link made obvious.

Every standard view (front, right side, left side, top, three-quarter) is computed for each
model in its own face frame (:func:`app.ui.scene.standard_camera`), so a face looks along
its own axis whatever its mesh's axes are, and both views get it at once. The link between
the two cameras is off by default; when on, each view's header says so.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QObject
from PySide6.QtGui import QAction, QActionGroup, QKeySequence

from app.ui import scene

VIEW_KEYS = {
    "front": "1",
    "right side": "3",
    "left side": "Ctrl+3",
    "top": "7",
    "three-quarter": "5",
}
DISPLAY = {
    "shaded": "&Shaded",
    "wireframe": "&Wireframe",
    "both": "Shaded with &edges",
}


class Cameras(QObject):
    """``win.cameras``: the standard-view actions (:attr:`view_actions`), the display
    group (:attr:`display_actions`) and :attr:`act_frame`."""

    def __init__(self, win):
        super().__init__(win)
        self.win = win
        self.view_actions: dict[str, QAction] = {}
        for name, key in VIEW_KEYS.items():
            act = QAction(name.capitalize(), win)
            act.setShortcut(QKeySequence(key))
            act.setStatusTip(f"Both views from the {name}, each in its own face frame")
            act.triggered.connect(lambda _c=False, n=name: self.standard_view(n))
            self.view_actions[name] = act
        self.display_group = QActionGroup(win)
        self.display_actions: dict[str, QAction] = {}
        for key, text in DISPLAY.items():
            act = QAction(text, win)
            act.setCheckable(True)
            act.setChecked(key == "shaded")
            act.triggered.connect(lambda _c=False, k=key: self.set_display(k))
            self.display_group.addAction(act)
            self.display_actions[key] = act
        self.act_frame = QAction("&Frame selection", win)
        self.act_frame.setShortcut(QKeySequence("F"))
        self.act_frame.setStatusTip(
            "Turn the active view to the selected zone (Zones mode) or landmark, else the model"
        )
        self.act_frame.triggered.connect(lambda: self.frame_selection())
        self.display = "shaded"

    # -- standard views -------------------------------------------------------------------
    def _pose(self, entry, name: str, focus=None) -> tuple:
        _, axes, _ = self.win.views.frame_or_box(entry)
        lms = entry.landmarks
        return scene.standard_camera(
            name, axes, lms.points() if len(lms) >= 3 else None, entry.mesh.vertices, focus
        )

    def standard_view(self, name: str) -> None:
        """Both views from ``name`` (:data:`app.ui.scene.STANDARD_VIEWS`)."""
        views = self.win.views
        for view in views.all_views():
            entry = views.entry_of(view)
            if entry is None or not view.has_mesh():
                continue
            views.set_camera(view, self._pose(entry, name))
        self.win.statusBar().showMessage(f"View: {name}", 3000)

    def frame_selection(self) -> str:
        """Turn the active view to what is selected; returns what was framed."""
        views, win = self.win.views, self.win
        entry = views.active_entry
        view = views.view_of(entry)
        if view is None:
            return ""
        focus, what = None, entry.name
        points = win.zone_tool.handle_points() if entry is win.doc.base else {}
        code = win.landmarks.selected()
        if points:
            rule = win.zone_tool.current()[2]
            focus = (points["centre"], float(np.linalg.norm(points["ring"] - points["centre"])))
            what = f"zone {rule.id}"
        elif code and code in entry.landmarks:
            scale = views.frame_or_box(entry)[2]
            focus = (entry.landmarks[code].point, 0.4 * scale)
            what = f"landmark {code}"
        pos, foc, _, angle = view.camera_state()
        if focus is None:
            views.set_camera(view, self._pose(entry, "front"))
        else:
            # keep the direction the camera looks from, come closer to the selection
            d = pos - foc
            d = d / (np.linalg.norm(d) or 1.0)
            dist = 4.0 * max(focus[1], 1e-9)
            views.set_camera(view, (focus[0] + d * dist, focus[0], view.camera_state()[2], angle))
        win.statusBar().showMessage(f"Framed {what}", 3000)
        return what

    # -- display --------------------------------------------------------------------------
    def set_display(self, style: str) -> None:
        """Shaded, wireframe or both, in both views."""
        self.display = style
        self.display_actions[style].setChecked(True)
        for view in self.win.views.all_views():
            view.set_display(style)
            view.render()

    # -- the link, made obvious -----------------------------------------------------------
    def link_shown(self, on: bool) -> None:
        for view in self.win.views.all_views():
            view.linked.setVisible(on)
