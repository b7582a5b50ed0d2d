"""Tool modes: View by default, landmarks change only in Landmarks mode, a warning before
recorded expressions go out of date."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPoint, Qt


def free_spot(view, entry, near: str) -> QPoint:
    """A widget position on the surface near landmark ``near`` but on no marker."""
    v, f = entry.mesh.vertices, entry.mesh.faces
    centres = v[f].mean(axis=1)
    order = np.argsort(np.linalg.norm(centres - entry.landmarks[near].point, axis=1))
    h = view.plotter.renderer.GetSize()[1]
    for k in order[:400]:
        x, y, _ = view.project(centres[k][None])[0]
        x, y = int(round(x)), int(round(y))
        hit = view.pick(x, y)
        if hit is not None and hit.triangle == k and view.marker_at(x, y) is None:
            ratio = view.plotter.devicePixelRatioF() or 1.0
            return QPoint(round(x / ratio), round((h - 1 - y) / ratio))
    raise AssertionError(f"no free spot near {near}")


def _click_on_base(win, qtbot, near: str):
    view = win.base_view
    pos = free_spot(view, win.doc.base, near)
    qtbot.mouseClick(view.plotter, Qt.MouseButton.LeftButton, pos=pos)


def _points(entry):
    return {c: entry.landmarks[c].point.copy() for c in entry.landmarks}


def test_the_window_starts_in_view_mode_and_says_so(window):
    win = window
    assert win.modes.mode == "view"
    assert win.modes.actions["view"].isChecked()
    assert win.modes.label.text() == "Mode: View"
    assert all(v.tool == "view" for v in win.views.all_views())


def test_clicking_the_base_in_view_and_zones_modes_leaves_its_landmarks(window, qtbot):
    win = window
    base = win.doc.base
    win.library.select("smile")
    before = _points(base)
    for mode in ("view", "zones"):
        win.modes.actions[mode].trigger()
        assert win.modes.label.text() == f"Mode: {mode.capitalize()}"
        win.landmarks.select("os_r")
        _click_on_base(win, qtbot, "sci_r")
        # a marker pressed and dragged in these modes turns the camera instead
        start = win.base_view.to_widget(base.landmarks["chk_r"].point)
        qtbot.mousePress(win.base_view.plotter, Qt.MouseButton.LeftButton, pos=start)
        qtbot.mouseMove(win.base_view.plotter, start + QPoint(15, 10))
        qtbot.mouseRelease(
            win.base_view.plotter, Qt.MouseButton.LeftButton, pos=start + QPoint(15, 10)
        )
        after = _points(base)
        assert after.keys() == before.keys()
        assert all(np.array_equal(after[c], before[c]) for c in before)
        assert win.doc.stack.count() == 0


def test_landmarks_mode_places_and_warns_once_before_recorded_expressions_go_stale(window, qtbot):
    win = window
    win.library.record_all()
    recorded = win.doc.stack.count()
    asked = []
    win.modes.ask = lambda title, text: asked.append(text) or False
    win.modes.actions["landmarks"].trigger()
    assert all(v.tool == "landmarks" for v in win.views.all_views())
    win.landmarks.select("os_r")  # no rule and no measure uses it: no question
    _click_on_base(win, qtbot, "sci_r")
    assert not asked and "os_r" in win.doc.base.landmarks
    assert win.library.record_state("smile") == "recorded"
    recorded = win.doc.stack.count()
    win.landmarks.select("ch_r")  # smile's corner
    old = win.doc.base.landmarks["ch_r"]
    _click_on_base(win, qtbot, "chk_r")
    assert len(asked) == 1 and "out of date" in asked[0] and "smile" in asked[0]
    assert win.doc.base.landmarks["ch_r"] == old  # refused: nothing changed
    assert win.doc.stack.count() == recorded
    win.modes.ask = lambda title, text: asked.append(text) or True
    _click_on_base(win, qtbot, "al_r")  # elsewhere: two clicks on one spot are a double click
    assert win.doc.base.landmarks["ch_r"] != old
    assert len(asked) == 2
    win.landmarks.select("ch_l")
    _click_on_base(win, qtbot, "chk_l")
    assert len(asked) == 2  # asked once a session
    assert win.library.record_state("smile").startswith("out of date")


def test_the_mode_is_not_kept_to_the_next_start(window_factory, project):
    win = window_factory(project)
    win.modes.set_mode("landmarks")
    win.save_layout()
    again = window_factory(project)
    assert again.modes.mode == "view"
