"""Symmetric editing in the window: mirror a zone, mirror an expression, edit both sides
(real handle drags and typed fields), each one undo step."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint

from app.model.cloning import NeutralValues
from app.model.mirror import mirror_zone
from tests.ui.test_zone_handles import _drag, _zones_mode


def _zone(lib, expr, zid):
    return next(z for z in lib.expression(expr).zones if z.id == zid)


def test_mirror_zone_writes_its_image_onto_the_partner_in_one_step(window):
    win = window
    win.library.select("smile")
    win.flush()
    assert win.rules.set_field("radius_factor", "0.7")  # corner_r, the first zone
    assert _zone(win.doc.library, "smile", "corner_l").radius.factor == 0.45
    count = win.doc.stack.count()
    before = win.doc.library
    assert win.symmetric.mirror_zone()
    assert win.doc.stack.count() == count + 1
    assert "Mirror zone corner_r to corner_l" in win.doc.stack.text(count)
    lib = win.doc.library
    left = _zone(lib, "smile", "corner_l")
    assert left == mirror_zone(_zone(lib, "smile", "corner_r"), lib)
    assert left.radius.factor == 0.7
    win.doc.stack.undo()
    assert win.doc.library == before
    win.doc.stack.redo()
    assert win.doc.library == lib


def test_mirror_expression_adds_the_other_side_in_one_step(window):
    win = window
    win.library.select("brow_up_r")
    win.flush()
    before = win.doc.library
    assert win.symmetric.mirror_expression() == "brow_up_l"
    lib = win.doc.library
    assert "brow_up_l" in lib.expression_names()
    zone = lib.expression("brow_up_l").zones[0]
    assert "sci_l" in zone.landmarks_used() and "sci_r" not in zone.landmarks_used()
    assert win.doc.stack.count() == 1
    # on the (symmetric) base the image's centre is the original's mirrored across the face
    char = win.doc.character(win.doc.base)
    values = NeutralValues(char, lib)
    a = char.frame.point_to_frame(
        char.resolve_point(lib.expression("brow_up_r").zones[0].centre, values)
    )
    b = char.frame.point_to_frame(char.resolve_point(zone.centre, values))
    assert np.allclose(a * [-1, 1, 1], b, atol=0.05 * char.frame.scale)
    win.doc.stack.undo()
    assert win.doc.library == before


def test_edit_both_sides_follows_a_ring_drag_and_a_typed_field(window, qtbot):
    win = window
    win.symmetric.act_both_sides.setChecked(True)
    _zones_mode(win, "smile")
    view = win.base_view
    before = win.doc.library
    start = view.to_widget(win.zone_tool.handle_points()["ring"])
    _drag(qtbot, view, start, QPoint(20, 0))
    lib = win.doc.library
    right, left = _zone(lib, "smile", "corner_r"), _zone(lib, "smile", "corner_l")
    assert right.radius.factor != 0.45
    assert left == mirror_zone(right, lib)  # the partner follows the drag
    assert win.doc.stack.count() == 1  # one step for both sides
    win.doc.stack.undo()
    assert win.doc.library == before
    win.doc.stack.redo()
    # typed into the other side's form
    win.rules.table.selectRow(1)
    assert win.rules.current_zone() == 1
    assert win.rules.set_field("amount_factor", "0.2")
    lib = win.doc.library
    left = _zone(lib, "smile", "corner_l")
    assert left.amount.factor == pytest.approx(0.2)
    assert _zone(lib, "smile", "corner_r") == mirror_zone(left, lib)
    assert win.doc.stack.count() == 2
    # off: the partner stays
    win.symmetric.act_both_sides.setChecked(False)
    assert win.rules.set_field("amount_factor", "0.3")
    assert _zone(win.doc.library, "smile", "corner_r").amount.factor == pytest.approx(0.2)
