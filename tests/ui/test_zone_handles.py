"""Zone handles in the base's view (Xvfb): real mouse drags on the centre, the arrow tip, the
ring and the arc, each checked against the document and its undo / redo round trip."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt

from app.deform.geometry import closest_points
from app.model.cloning import NeutralValues
from app.ui import zone_drag


def _zones_mode(win, expression: str):
    win.library.select(expression)
    win.modes.set_mode("zones")
    win.flush()
    win.base_view.render_now()


def _drag(qtbot, view, start: QPoint, delta: QPoint, steps: int = 8):
    plot = view.plotter
    qtbot.mousePress(plot, Qt.MouseButton.LeftButton, pos=start)
    for k in range(1, steps + 1):
        qtbot.mouseMove(plot, start + QPoint(delta.x() * k // steps, delta.y() * k // steps))
    qtbot.mouseRelease(plot, Qt.MouseButton.LeftButton, pos=start + delta)


def _round_trip(win, before, after_rule_of):
    """One undo step for the drag; undo gives the old library, redo the dragged one."""
    doc = win.doc
    after = doc.library
    assert doc.stack.count() == 1
    assert doc.stack.text(0).startswith("Drag the")
    doc.stack.undo()
    assert doc.library == before
    doc.stack.redo()
    assert doc.library == after
    return after_rule_of(after)


def _rule(lib, expression, row):
    return lib.expression(expression).zones[row]


@pytest.mark.parametrize("kind", ["ring", "tip"])
def test_dragging_the_ring_and_the_tip_edits_the_rule_in_one_step(window, qtbot, kind):
    win = window
    _zones_mode(win, "smile")
    view, tool = win.base_view, win.zone_tool
    assert set(view.handles.kinds()) == {"centre", "ring", "tip"}
    before = win.doc.library
    old = _rule(before, "smile", 0)
    start = view.to_widget(tool.handle_points()[kind])
    moves = []
    view.handle_dragged.connect(lambda k, p: moves.append((k, np.array(p))))
    _drag(qtbot, view, start, QPoint(24, -12))
    new = _round_trip(win, before, lambda lib: _rule(lib, "smile", 0))
    assert new != old
    assert moves and all(k == kind for k, _ in moves)
    dropped = moves[-1][1]
    end = start + QPoint(24, -12)
    at = view.to_widget(dropped)  # the handle followed the mouse
    assert abs(at.x() - end.x()) <= 2 and abs(at.y() - end.y()) <= 2
    char = win.doc.character(win.doc.base)
    values = NeutralValues(char, win.doc.library)
    c = char.resolve_point(new.centre, values)
    tol = 1e-3 * char.frame.scale
    if kind == "ring":  # the boundary passes where the ring was dropped
        r = new.radius.factor * values[new.radius.measure]
        assert abs(np.linalg.norm(dropped - c) - r) < tol
    else:  # the arrow ends where its tip was dropped
        assert np.linalg.norm(zone_drag.handle_points(char, values, new)["tip"] - dropped) < tol
    if kind == "ring":  # the rule keeps its form: the factor of the same measure changes
        assert new.radius.measure == old.radius.measure
        assert new.radius.factor > old.radius.factor
        assert new.centre == old.centre and new.amount == old.amount
    else:
        assert new.amount.measure == old.amount.measure
        assert new.direction.kind == "frame"
        assert new.radius == old.radius and new.centre == old.centre
    # the form follows
    if kind == "ring":
        assert float(win.rules.fields["radius_factor"].text()) == pytest.approx(new.radius.factor)
    else:
        assert float(win.rules.fields["amount_factor"].text()) == pytest.approx(new.amount.factor)


def test_dragging_the_centre_keeps_it_on_the_surface_near_a_landmark(window, qtbot):
    win = window
    _zones_mode(win, "smile")
    view, tool = win.base_view, win.zone_tool
    before = win.doc.library
    old = _rule(before, "smile", 0)
    start = view.to_widget(tool.handle_points()["centre"])
    moves = []
    view.handle_dragged.connect(lambda k, hit: moves.append(hit))
    _drag(qtbot, view, start, QPoint(-14, -20))
    new = _round_trip(win, before, lambda lib: _rule(lib, "smile", 0))
    assert new.centre != old.centre and new.radius == old.radius
    char = win.doc.character(win.doc.base)
    values = NeutralValues(char, win.doc.library)
    centre = char.resolve_point(new.centre, values)
    # the centre is the nearest landmark plus an offset, and it lies on the neutral surface
    code, _ = zone_drag.nearest_landmark(char, centre)
    assert new.centre.landmarks == (code,)
    m = char.mesh
    closest = closest_points(m.vertices, m.faces, centre[None], m.surface_index)[0][0]
    tol = 1e-3 * char.frame.scale
    assert np.linalg.norm(closest - centre) < tol
    # where it was dropped (the pick on the neutral surface), or snapped onto the landmark
    dropped = win.views.surface_point(win.doc.base, moves[-1]).point
    if any(new.centre.offset):
        assert np.linalg.norm(centre - dropped) < tol
    else:
        assert np.linalg.norm(char.point(code) - dropped) <= zone_drag.SNAP_IOD * char.frame.scale


def test_dragging_the_arc_end_sets_its_angle(window, qtbot):
    win = window
    _zones_mode(win, "jaw_open")
    view, tool = win.base_view, win.zone_tool
    assert set(view.handles.kinds()) == {"centre", "ring", "arc"}
    before = win.doc.library
    old = _rule(before, "jaw_open", 0)
    start = view.to_widget(tool.handle_points()["arc"])
    _drag(qtbot, view, start, QPoint(0, 25))
    new = _round_trip(win, before, lambda lib: _rule(lib, "jaw_open", 0))
    assert new.angle_deg != old.angle_deg
    assert (new.pivot, new.axis, new.centre, new.radius) == (
        old.pivot,
        old.axis,
        old.centre,
        old.radius,
    )
    # the jaw opens further when its end is pulled down
    assert abs(new.angle_deg) > abs(old.angle_deg)
    assert float(win.rules.fields["angle"].text()) == pytest.approx(new.angle_deg)


def test_handles_only_in_zones_mode_and_a_drag_elsewhere_turns_the_camera(window, qtbot):
    win = window
    win.library.select("smile")
    win.flush()
    assert win.base_view.handles.kinds() == []
    win.modes.set_mode("zones")
    assert win.base_view.handles.kinds()
    before = win.base_view.camera_state()[0].copy()
    _drag(qtbot, win.base_view, QPoint(20, 40), QPoint(50, 0), steps=5)
    assert win.doc.stack.count() == 0
    assert not np.allclose(win.base_view.camera_state()[0], before)
    win.modes.set_mode("view")
    assert win.base_view.handles.kinds() == []


def test_a_click_in_zones_mode_offers_centre_here(window, qtbot):
    from tests.ui.test_modes import free_spot

    win = window
    _zones_mode(win, "smile")
    view = win.base_view
    pos = free_spot(view, win.doc.base, "chk_r")
    qtbot.mouseClick(view.plotter, Qt.MouseButton.LeftButton, pos=pos)
    menu = win.zone_tool.centre_menu
    assert menu is not None
    (act,) = menu.actions()
    assert act.text().startswith("Centre corner_r here (")
    assert win.doc.stack.count() == 0  # offered, not done
    act.trigger()
    menu.close()
    assert win.doc.stack.count() == 1
    new = _rule(win.doc.library, "smile", 0)
    char = win.doc.character(win.doc.base)
    centre = char.resolve_point(new.centre, NeutralValues(char, win.doc.library))
    arrived = view.to_widget(centre)
    assert abs(arrived.x() - pos.x()) <= 2 and abs(arrived.y() - pos.y()) <= 2
    assert new.centre.landmarks[0] in act.text()
