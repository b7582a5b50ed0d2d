"""The landmark and measures panels."""

from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest

from app.model.cloning import NeutralValues


def test_catalog_list_shows_confirmed_missing_and_mirror(window):
    panel = window.landmarks
    item = panel._items["ex_r"]
    assert item.text(2) == "confirmed" and item.text(3) == "ex_l"
    assert panel._items["os_r"].text(2) == "missing"
    assert panel._items["n"].text(3) == "—"
    window.doc.delete_landmark(window.doc.base, "ex_r")
    assert item.text(2) == "missing"
    window.doc.stack.undo()
    assert item.text(2) == "confirmed"


def test_next_unplaced_shortcut(window, qtbot):
    win = window
    win.landmarks.select("tr")
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    win.base_view.plotter.setFocus()
    QTest.keyClick(win, Qt.Key.Key_N)
    first = win.landmarks.selected()
    assert first not in win.doc.base.landmarks
    codes = list(win.doc.catalog.codes)
    assert all(c in win.doc.base.landmarks for c in codes[1 : codes.index(first)])
    QTest.keyClick(win, Qt.Key.Key_N)
    assert codes.index(win.landmarks.selected()) > codes.index(first)


def test_delete_key_removes_the_selected_landmark(window, qtbot):
    win = window
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    win.landmarks.select("chk_l")
    win.landmarks.tree.setFocus()
    QTest.keyClick(win.landmarks.tree, Qt.Key.Key_Delete)
    assert "chk_l" not in win.doc.base.landmarks
    win.doc.stack.undo()
    assert "chk_l" in win.doc.base.landmarks


def test_check_lists_expressions_that_cannot_be_cloned(window, qtbot):
    win = window
    # the model's findings are worked out a moment after the landmarks rest: the test face
    # (MediaPipe's canonical mesh, one sheet at the lips) has its mouth closed, so the jaw
    # cannot open although every landmark is placed
    qtbot.waitUntil(lambda: "Findings" in win.landmarks.findings_label.text())
    text = win.landmarks.check.text() + win.landmarks.findings_label.text()
    assert "Every expression can be cloned" not in text
    assert "mouth closed" in text and "would break:</span> jaw_open" in text
    assert win.landmarks.cure_button.isVisible()
    win.doc.delete_landmark(win.doc.base, "ch_l")
    blocked = dict(win.landmarks.cannot_clone())
    assert "smile" in blocked and "ch_l" in blocked["smile"]
    assert "brow_up_r" not in blocked
    assert "smile" in win.landmarks.check.text() and "ch_l" in win.landmarks.check.text()


def test_mirror_button_reflects_across_the_mid_plane(window):
    win = window
    base = win.doc.base
    for code in ("chk_l", "zy_l"):
        win.doc.delete_landmark(base, code)
    win.landmarks.mirror_rl.click()
    for right, left in (("chk_r", "chk_l"), ("zy_r", "zy_l")):
        assert left in base.landmarks
        fr = win.doc.character(base).frame
        a = fr.point_to_frame(base.landmarks[right].point)
        b = fr.point_to_frame(base.landmarks[left].point)
        assert abs(a[0] + b[0]) < 0.05 * fr.scale  # mirrored in x
        assert abs(a[1] - b[1]) < 0.05 * fr.scale
    win.doc.stack.undo()  # one step for the whole mirror
    assert "chk_l" not in base.landmarks


def test_clicking_the_target_view_makes_it_the_landmarked_model(window, qtbot):
    win = window
    assert win.active_entry is win.doc.base
    win.landmarks.model_box.setCurrentIndex(1)
    win.landmarks.model_box.activated.emit(1)
    assert win.active_entry is win.doc.target
    assert win.landmarks.entry is win.doc.target


def test_measures_table_values(window):
    win = window
    win.library.select("smile")
    panel = win.measures
    names = win.doc.library.measure_names()
    i = names.index("mouth_width")
    neutral = NeutralValues(win.doc.character(win.doc.base), win.doc.library)["mouth_width"]
    assert panel.table.item(i, 3).text() == f"{neutral:.4g}"
    prop = float(panel.table.item(i, 5).text())
    assert prop > 1.0  # a smile widens the mouth
    j = names.index("mouth_angle")
    assert panel.table.item(j, 3).text().endswith("°")
    assert math.isfinite(float(panel.table.item(j, 3).text()[:-1]))


def test_measure_edit_refused_inline_and_accepted(window):
    win = window
    panel = win.measures
    panel.select("mouth_width")
    panel.landmarks.setText("ch_r")
    assert not panel.apply()
    assert "takes 2 landmarks" in panel.error.text()
    panel.name.setText("nose_width")
    panel.kind.setCurrentText("distance")
    panel.landmarks.setText("al_r, al_l")
    assert panel.add()
    assert "nose_width" in win.doc.library.measure_names()
    assert panel.selected() == "nose_width"
    panel.select("mouth_width")
    assert not panel.delete()  # used by the smile's zones
    assert "mouth_width" in panel.error.text()
    win.doc.stack.undo()
    assert "nose_width" not in win.doc.library.measure_names()


def test_selected_measure_is_drawn(window):
    win = window
    win.measures.select("corner_path_r")
    win.flush()
    actor = win.base_view.plotter.actors["measure_sel"]
    pts = np.asarray(actor.mapper.dataset.points)
    assert len(pts) > 2  # a surface polyline, not one segment
    ch_r = win.doc.base.landmarks["ch_r"].point
    assert np.linalg.norm(pts - ch_r, axis=1).min() < 1e-6


def test_mirror_without_enough_landmarks_says_why(window):
    win = window
    base = win.doc.base
    for code in list(base.landmarks):
        if code not in ("ex_r",):
            win.doc.delete_landmark(base, code)
    n = win.doc.stack.count()
    win.landmarks.mirror_rl.click()
    assert "mirror plane" in win.landmarks.message.text()
    assert win.doc.stack.count() == n


def test_the_landmark_filter_ranks_and_selects_an_exact_code_first(window, qtbot):
    panel = window.landmarks
    panel.filter.clear()
    qtbot.keyClicks(panel.filter, "n")
    assert panel.selected() == "n"  # the nasion, not trichion (whose name has an n)
    first = next(
        panel.tree.topLevelItem(i)
        for i in range(panel.tree.topLevelItemCount())
        if not panel.tree.topLevelItem(i).isHidden()
    )
    assert first.text(0) == "n"
    panel.filter.setText("ch")
    visible = [
        panel.tree.topLevelItem(i).text(0)
        for i in range(panel.tree.topLevelItemCount())
        if not panel.tree.topLevelItem(i).isHidden()
    ]
    starts = [c.startswith("ch") for c in visible]
    assert starts[0] and starts == sorted(starts, reverse=True)  # code prefixes first
    panel.filter.clear()
    order = [panel.tree.topLevelItem(i).text(0) for i in range(panel.tree.topLevelItemCount())]
    assert order == list(window.doc.catalog.codes)


def test_long_header_and_state_texts_are_elided_with_the_full_text_as_tooltip(window):
    win = window
    view = win.target_view
    long = "happiness 100 % (clone), surprise 40 % (rules), anger 25 % (clone) " * 3
    view.status.setToolTip("")  # (the window sets its own, fuller one)
    view.status.setText(long)
    assert view.status.text() == long and view.status.toolTip() == long
    shown = view.status.shown()
    assert shown.endswith("…") and len(shown) < len(long)
    assert view.status.fontMetrics().horizontalAdvance(shown) <= view.status.width()
    row = win.library.row("smile")
    assert row.state.fontMetrics().horizontalAdvance(row.state.shown()) <= row.state.width()
