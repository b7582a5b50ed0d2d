"""The Zones tool mode: handles on the selected zone of the selected expression, on the base.

In the Zones mode (:mod:`app.ui.window.modes`) the zone selected in the Rule editor gets its
handles in the base's view (:class:`app.ui.viewport.handles.ZoneHandles`): the centre, the
arrow tip (line motion) or the arc's end (arc motion), and a point on its ring. A drag turns
each move into the rule it implies (:mod:`app.ui.zone_drag`) and pushes it on the undo stack
with one merge key per drag, so the whole drag is one undo step; the preview, the overlays
and the Rule editor's form follow every move through the document's signals, as they do for
a typed edit. A click on the base's surface offers "centre here" (the nearest landmark and
the offset from it).

Authoring happens on the base: the rules are measured there, the targets receive them by
cloning, so the handles are only on the base's view.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
from PySide6.QtCore import QObject, QPoint
from PySide6.QtGui import QAction
from PySide6.QtWidgets import QMenu

from app.core.errors import InputError
from app.model.cloning import NeutralValues
from app.ui import edits, zone_drag


def _finite(rule) -> bool:
    """Are all the numbers a drag writes into ``rule`` finite (and its radius positive)?"""
    nums = [rule.radius.factor, rule.angle_deg, *rule.centre.offset]
    if rule.amount is not None:
        nums.append(rule.amount.factor)
    if rule.direction is not None and rule.direction.vector is not None:
        nums.extend(rule.direction.vector)
    return bool(np.all(np.isfinite(nums))) and rule.radius.factor > 0


HANDLE_WORDS = {
    "centre": "centre",
    "tip": "direction and amount",
    "ring": "radius",
    "arc": "arc angle",
}


class ZoneTool(QObject):
    """What the Zones mode does with ``win``'s base view (``win.zone_tool``)."""

    def __init__(self, win):
        super().__init__(win)
        self.win = win
        self.doc = win.doc
        self._drag: tuple[int, str, int] | None = None  # drag id, expression, zone
        self._values: tuple[tuple, NeutralValues] | None = None
        self.centre_menu: QMenu | None = None
        view = win.base_view
        view.handle_pressed.connect(self._pressed)
        view.handle_dragged.connect(self._dragged)
        view.handle_released.connect(self._released)
        win.modes.changed.connect(lambda _m: self.refresh())
        self.doc.library_changed.connect(lambda _h: self.refresh())
        self.doc.landmarks_changed.connect(lambda _e, _c: self.refresh())
        self.doc.project_replaced.connect(self.refresh)

    # -- what is being edited -------------------------------------------------------------
    def current(self):
        """(expression, zone index, rule) the handles edit, or ``None``."""
        name = self.win.scene.selected_expression
        if not name:
            return None
        try:
            expr = self.doc.library.expression(name)
        except (InputError, KeyError):
            return None
        row = self.win.scene.selected_zone
        if not 0 <= row < len(expr.zones):
            return None
        return expr, row, expr.zones[row]

    def values(self) -> NeutralValues:
        """The base's neutral measures (cached until the base or the measures change)."""
        lib = self.doc.library
        key = (
            id(self.doc.base.mesh),
            self.doc.version(self.doc.base),
            json.dumps([m.to_dict() for m in lib.measures], sort_keys=True),
        )
        if self._values is None or self._values[0] != key:
            self._values = (key, NeutralValues(self.doc.character(self.doc.base), lib))
        return self._values[1]

    def handle_points(self) -> dict[str, np.ndarray]:
        """Where the handles of the selected zone sit now (empty when there are none)."""
        now = self.current()
        if now is None or self.win.modes.mode != "zones" or not self.win.act_zones.isChecked():
            return {}
        try:
            return zone_drag.handle_points(self.doc.character(self.doc.base), self.values(), now[2])
        except (InputError, ValueError, KeyError):
            return {}

    def refresh(self) -> None:
        """Put the handles where the selected zone's rule says (or hide them)."""
        view = self.win.base_view
        if not view.has_mesh():
            return
        view.handles.show(self.handle_points())
        self.win.scene.mark([view], "handles")  # rendered with the next coalesced redraw

    # -- drags ----------------------------------------------------------------------------
    def _pressed(self, kind: str) -> None:
        now = self.current()
        if now is None:
            self._drag = None
            return
        self._drag = (self.doc.begin_drag(), now[0].name, now[1])

    def _dragged(self, kind: str, where) -> None:
        if self._drag is None:
            return
        point = (
            self.win.views.surface_point(self.doc.base, where).point
            if kind == "centre"
            else np.asarray(where, dtype=np.float64)
        )
        self.move(kind, point, merge=f"handle {self._drag[0]}")

    def _released(self, kind: str) -> None:
        drag, self._drag = self._drag, None
        if drag is not None and self.doc.stack.count():
            # the moves skipped the library's schema (see move); the dropped rule gets it
            try:
                edits.validated(self.doc.library)
            except InputError as exc:
                self.win.statusBar().showMessage(f"Drag undone: {exc}", 8000)
                self.doc.stack.undo()
        self.refresh()

    def move(self, kind: str, point: np.ndarray, merge: str | None = None) -> bool:
        """Set the selected zone's ``kind`` handle to ``point`` (on the neutral base): one
        edit, merged with the others of the same ``merge`` key (one drag). Returns whether
        the rule changed."""
        now = self.current()
        if now is None:
            return False
        expr, row, rule = now
        char = self.doc.character(self.doc.base)
        try:
            new_rule = zone_drag.MOVES[kind](char, self.values(), rule, point)
        except (InputError, ValueError, KeyError) as exc:
            self.win.statusBar().showMessage(f"{rule.id}: {exc}", 6000)
            return False
        if new_rule == rule:
            return False
        if not _finite(new_rule):
            return False
        zones = list(expr.zones)
        zones[row] = new_rule
        new_expr = replace(expr, zones=tuple(zones))
        if merge is None:
            try:
                lib = edits.replace_expression(self.doc.library, expr.name, new_expr)
            except InputError as exc:
                self.win.statusBar().showMessage(f"{rule.id}: {exc}", 6000)
                return False
        else:
            # While dragging, the library's schema (a third of a second on the default
            # library) is left for the drop: a drag only writes finite numbers into the
            # rule's existing form; the dropped rule is validated at release.
            lib = self.doc.library.with_expression(new_expr)
        self.doc.edit_library(
            lib,
            f"Drag the {HANDLE_WORDS[kind]} of {rule.id} in {expr.name}",
            {"expression": expr.name, "zone": row},
            merge_key=merge,
        )
        self.win.scene.rule_edited(expr.name)
        self._say(expr, new_rule)
        return True

    def _say(self, expr, rule) -> None:
        if expr.proportions:
            self.win.statusBar().showMessage(
                f"{expr.name} is out of date: rules changed since recorded (Ctrl+R records again)",
                6000,
            )

    # -- centre here ----------------------------------------------------------------------
    def centre_here_text(self, point: np.ndarray) -> str | None:
        now = self.current()
        if now is None:
            return None
        ref = zone_drag.centre_ref(
            self.doc.character(self.doc.base), self.values(), point, now[2].centre.offset_unit
        )
        where = ref.landmarks[0]
        if any(ref.offset):
            off = ", ".join(f"{v:+.3g}" for v in ref.offset)
            where += f" + ({off}) {ref.offset_unit}"
        return f"Centre {now[2].id} here ({where})"

    def surface_clicked(self, entry, hit) -> None:
        """A click on a model in the Zones mode: on the base with a zone selected, a menu
        offers "centre here" (it pops up; it does not block)."""
        if entry is not self.doc.base:
            self.win.statusBar().showMessage(
                "Zones are authored on the base: click on the base's view.", 5000
            )
            return
        point = self.win.views.surface_point(entry, hit).point
        text = self.centre_here_text(point)
        if text is None:
            self.win.statusBar().showMessage(
                "Select an expression and a zone in the Rule editor first.", 5000
            )
            return
        menu = QMenu(self.win)
        act = QAction(text, menu)
        act.triggered.connect(lambda: self.move("centre", point))
        menu.addAction(act)
        self.centre_menu = menu
        view = self.win.base_view
        h = view.plotter.renderer.GetSize()[1]
        ratio = view.plotter.devicePixelRatioF() or 1.0
        x, y = hit.display
        menu.popup(view.plotter.mapToGlobal(QPoint(round(x / ratio), round((h - 1 - y) / ratio))))
