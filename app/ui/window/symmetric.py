"""Symmetric editing: mirror a zone or an expression through the face's symmetry, and
"edit both sides" (mirror partners kept alike while either is dragged or typed).

The mirror images come from the model (:mod:`app.model.mirror`: landmarks swapped for their
partners, the face frame's ``x`` negated, measures mapped to their partners). Here they become
edits: each mirror is one undo step, and with **Edit both sides** on, every edit of a zone
(a handle drag, a typed field) also rewrites its partner, the zone of the same expression
whose id is its mirror name (``corner_r`` / ``corner_l``), in the same undo step.
"""

from __future__ import annotations

from dataclasses import replace

from PySide6.QtCore import QObject
from PySide6.QtGui import QAction

from app.core.errors import InputError
from app.model.cloning.symmetry import catalog_of, mirror_ref
from app.model.mirror import mirror_expression, mirror_name, mirror_zone
from app.ui import edits

MIRRORED = " mirrored"


def partner_id(zid: str) -> str | None:
    """The id of a zone's mirror partner: its mirror name (``corner_r`` / ``corner_l``), or
    for an id without a side, ``<id> mirrored`` (and back); ``None`` for neither."""
    other = mirror_name(zid)
    if other != zid:
        return other
    return zid[: -len(MIRRORED)] if zid.endswith(MIRRORED) else zid + MIRRORED


def partner_index(expr, row: int) -> int | None:
    """The index of zone ``row``'s mirror partner in ``expr`` (:func:`partner_id`), or
    ``None``."""
    other = partner_id(expr.zones[row].id)
    for i, z in enumerate(expr.zones):
        if i != row and z.id == other:
            return i
    return None


def on_midline(rule) -> bool:
    """Is the zone its own mirror image's place (its centre on the face's midline)?"""
    return mirror_ref(rule.centre, catalog_of()) == rule.centre and not rule.centre.offset[0]


class SymmetricEditing(QObject):
    """The mirror actions of ``win`` (``win.symmetric``): ``act_mirror_zone``,
    ``act_mirror_expression`` and the checkable ``act_both_sides``."""

    def __init__(self, win):
        super().__init__(win)
        self.win = win
        self.doc = win.doc
        self.act_mirror_zone = QAction("Mirror &zone (L ↔ R)", win)
        self.act_mirror_zone.setStatusTip(
            "Write the selected zone's mirror image onto its partner (corner_r -> corner_l), "
            "adding the partner if the expression has none; one undo step"
        )
        self.act_mirror_zone.triggered.connect(lambda: self.mirror_zone())
        self.act_mirror_expression = QAction("&Mirror expression (L ↔ R)", win)
        self.act_mirror_expression.setStatusTip(
            "Write the selected expression's mirror image (Left <-> Right) into the library, "
            "replacing the expression of that name; one undo step"
        )
        self.act_mirror_expression.triggered.connect(lambda: self.mirror_expression())
        self.act_both_sides = QAction("Edit &both sides", win)
        self.act_both_sides.setCheckable(True)
        self.act_both_sides.setToolTip(
            "Edit both sides: an edit of a zone also writes its mirror image onto its "
            "partner (corner_r / corner_l), in the same undo step"
        )
        self.act_both_sides.setStatusTip(self.act_both_sides.toolTip())
        self.doc.edit_filters.append(self._both_sides)

    # -- selection --------------------------------------------------------------------------
    def _selected(self):
        name = self.win.scene.selected_expression
        if not name:
            return None, -1
        try:
            expr = self.doc.library.expression(name)
        except (InputError, KeyError):
            return None, -1
        return expr, self.win.scene.selected_zone

    def _say(self, text: str) -> None:
        self.win.statusBar().showMessage(text, 6000)

    # -- one undo step each ---------------------------------------------------------------
    def mirror_zone(self) -> bool:
        """Mirror the selected zone onto its partner (:func:`partner_id`, added when
        missing); a zone centred on the midline without a partner is reflected in place."""
        expr, row = self._selected()
        if expr is None or not 0 <= row < len(expr.zones):
            self._say("Select a zone in the Rule editor first.")
            return False
        lib = self.doc.library
        rule = expr.zones[row]
        try:
            image = mirror_zone(rule, lib)
        except (KeyError, InputError) as exc:
            self._say(f"Cannot mirror {rule.id}: {exc}")
            return False
        zones = list(expr.zones)
        other = partner_index(expr, row)
        if other is None and image.id == rule.id and on_midline(rule):
            other = row  # a midline zone: reflected in place
        if other is None:
            zones.insert(row + 1, replace(image, id=partner_id(rule.id)))
            other = row + 1
        else:
            zones[other] = replace(image, id=zones[other].id)
        try:
            new = edits.replace_expression(lib, expr.name, replace(expr, zones=tuple(zones)))
        except InputError as exc:
            self._say(f"Cannot mirror {rule.id}: {exc}")
            return False
        self.doc.edit_library(
            new,
            f"Mirror zone {rule.id} to {zones[other].id} in {expr.name}",
            {"expression": expr.name, "zone": other},
            {"expression": expr.name, "zone": row},
        )
        return True

    def mirror_expression(self) -> str | None:
        """Write the selected expression's mirror image into the library (replacing an
        expression of that name); returns its name."""
        expr, _ = self._selected()
        if expr is None:
            self._say("Select an expression first.")
            return None
        lib = self.doc.library
        try:
            image = mirror_expression(expr, lib)
            new = edits.validated(image.library(lib))
        except (KeyError, InputError) as exc:
            self._say(f"Cannot mirror {expr.name}: {exc}")
            return None
        name = image.expression.name
        verb = "over" if name in lib.expression_names() else "as"
        self.doc.edit_library(
            new,
            f"Mirror expression {expr.name} {verb} {name}",
            {"expression": name},
            {"expression": expr.name},
        )
        return name

    # -- edit both sides ------------------------------------------------------------------
    def _both_sides(self, old, new, hint: dict):
        """With **Edit both sides** on: the zone ``hint`` names, if this edit changed it,
        has its mirror image written onto its partner too."""
        if not self.act_both_sides.isChecked():
            return new
        name, row = hint.get("expression"), hint.get("zone")
        if not name or row is None or row < 0:
            return new
        try:
            before, after = old.expression(name), new.expression(name)
        except (InputError, KeyError):
            return new
        if row >= len(after.zones) or len(before.zones) != len(after.zones):
            return new
        if before.zones[row] == after.zones[row]:
            return new
        other = partner_index(after, row)
        if other is None:
            return new
        try:
            image = mirror_zone(after.zones[row], new)
        except (KeyError, InputError) as exc:
            self._say(f"Both sides: cannot mirror {after.zones[row].id}: {exc}")
            return new
        zones = list(after.zones)
        zones[other] = replace(image, id=zones[other].id)
        try:
            return edits.replace_expression(new, name, replace(after, zones=tuple(zones)))
        except InputError as exc:
            self._say(f"Both sides: {exc}")
            return new
