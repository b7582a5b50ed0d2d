"""The expression library panel: sliders blend baked displacements, thumbnails, recording,
cloning with residuals."""

from __future__ import annotations

import numpy as np
from PySide6.QtGui import QImage


def test_slider_blends_baked_displacements_exactly(window):
    win = window
    lib = win.library
    lib.follow.setChecked(False)
    lib.row("smile").slider.setValue(50)
    lib.row("brow_up_r").slider.setValue(100)
    win.flush()
    mixer = win.preview.mixer(win.doc.base)
    expected = (
        mixer.neutral + 0.5 * mixer.displacement("smile") + 1.0 * mixer.displacement("brow_up_r")
    )
    assert np.array_equal(win.base_view.displayed_vertices(), expected)
    # the baked displacement is the expression itself
    full = win.preview.expression_vertices(win.doc.base, "smile")
    assert np.allclose(mixer.neutral + mixer.displacement("smile"), full, atol=1e-12)
    lib.row("smile").slider.setValue(0)
    lib.row("brow_up_r").slider.setValue(0)
    win.flush()
    assert np.array_equal(win.base_view.displayed_vertices(), mixer.neutral)
    assert win.doc.stack.count() == 0  # previewing is not an edit


def test_selection_solos_the_expression(window):
    win = window
    win.library.select("jaw_open")
    assert win.preview.active() == [("jaw_open", 1.0)]
    assert win.library.row("jaw_open").slider.value() == 100
    win.library.select("smile")
    assert win.preview.active() == [("smile", 1.0)]
    assert win.library.row("jaw_open").slider.value() == 0


def test_new_duplicate_rename_delete_reorder_are_undoable(window):
    win = window
    lib = win.library
    name = lib.new_expression()
    assert name in lib.names() and lib.selected() == name
    lib.select("smile")
    lib.duplicate()
    assert lib.names()[1] == "smile copy" and lib.selected() == "smile copy"
    lib.rename("grin")
    assert "grin" in lib.names() and lib.selected() == "grin"
    lib.move(-1)
    assert lib.names()[0] == "grin"
    lib.delete()
    assert "grin" not in lib.names()
    assert win.doc.stack.count() == 5
    for _ in range(5):
        win.doc.stack.undo()
    assert lib.names() == ["smile", "jaw_open", "brow_up_r"]


def test_renaming_to_an_existing_name_is_refused(window):
    lib = window.library
    lib.select("smile")
    lib.rename("jaw_open")
    assert "already exists" in lib.info.text()
    assert lib.names() == ["smile", "jaw_open", "brow_up_r"]


def test_thumbnails_are_rendered(window_factory, project, qtbot):
    win = window_factory(project, thumbnails=True)
    qtbot.waitUntil(lambda: not win.library.thumbnails_pending(), timeout=20000)
    img: QImage = win.library.row("smile").thumb.pixmap().toImage()
    arr = np.array(
        [
            [img.pixelColor(x, y).red() for x in range(0, img.width(), 4)]
            for y in range(0, img.height(), 4)
        ]
    )
    assert arr.std() > 10  # a rendered face, not a flat placeholder
    # the current target's beside it: rendered too, of the target (the moved face)
    row = win.library.row("smile")
    assert row.target_thumb.isVisible()
    assert row.target_thumb.toolTip() == "On moved (rules)"
    timg: QImage = row.target_thumb.pixmap().toImage()
    tarr = np.array(
        [
            [timg.pixelColor(x, y).red() for x in range(0, timg.width(), 4)]
            for y in range(0, timg.height(), 4)
        ]
    )
    assert tarr.std() > 10


def test_quick_start_fills_states_and_thumbnails_once_the_window_is_shown(
    window_factory, project, qtbot
):
    """What ``python main.py`` does: the library's states and thumbnails wait for the window
    to be on the screen, then fill in without being asked."""
    win = window_factory(project, thumbnails=True, show=False, quick_start=True)
    lib = win.library
    assert lib.row("smile").state.text() == "" and lib.thumbnails_pending()
    qtbot.wait(50)
    assert lib.thumbnails_pending()  # nothing happens before the window is shown
    win.show()
    qtbot.waitUntil(lambda: not lib.thumbnails_pending(), timeout=20000)
    assert lib.row("smile").state.text().startswith("not recorded")
    assert lib.row("smile").thumb.pixmap().toImage().width() > 0


def test_record_proportions_then_a_rule_edit_makes_them_out_of_date(window):
    win = window
    lib = win.library
    assert lib.record_state("smile") == "not recorded"
    lib.record_all()
    assert all(win.doc.library.expression(n).proportions for n in lib.names())
    assert lib.record_state("smile") == "recorded"
    assert "recorded" in lib.row("smile").state.text()
    lib.select("smile")
    assert win.rules.set_field("amount_factor", "0.2")
    assert lib.record_state("smile") == "out of date: rules changed since recorded"
    assert "out of date" in lib.row("smile").state.toolTip()
    win.doc.stack.undo()
    assert lib.record_state("smile") == "recorded"


def test_moving_a_base_landmark_says_the_base_moved_since_recorded(window):
    win = window
    lib = win.library
    lib.record_all()
    base = win.doc.base
    win.doc.place_landmark(base, "ch_r", base.landmarks["chk_r"])
    assert lib.record_state("smile") == "out of date: the base's landmarks moved since recorded"
    win.doc.stack.undo()
    assert lib.record_state("smile") == "recorded"


def test_clone_to_target_shows_residuals_and_previews_the_clone(window, qtbot):
    win = window
    win.library.record_all()
    win.library.select("smile")
    job = win.clone(["smile"])
    qtbot.waitUntil(lambda: job.done, timeout=30000)
    assert job.outcome == "ok"
    table = win.residuals.table
    assert table.rowCount() == len(
        win.doc.library.expression("smile").reached + win.doc.library.expression("smile").held
    )
    assert table.rowCount() > 0
    assert win.preview.source(win.doc.target, "smile") == "clone"
    win.flush()
    clone = win.preview.clone_of(win.doc.target, "smile")
    assert np.allclose(win.target_view.displayed_vertices(), clone.vertices, atol=1e-9)
    assert "clone" in win.target_view.status.text()
    # an edit of the rules makes the clone stale: the preview falls back to the rules
    assert win.rules.set_field("amount_factor", "0.2")
    assert win.preview.source(win.doc.target, "smile") == "rules"


def test_large_meshes_bake_in_a_worker_without_blocking(window, qtbot):
    win = window
    win.preview.async_min_vertices = 0  # every mesh counts as large here
    win.library.select("smile")
    win.flush()
    assert win.preview.busy()  # the bake is being computed, the window goes on
    qtbot.waitUntil(lambda: not win.preview.busy(), timeout=20000)
    win.flush()
    mixer = win.preview.mixer(win.doc.base)
    full = win.preview.expression_vertices(win.doc.base, "smile")
    assert np.allclose(win.base_view.displayed_vertices(), full, atol=1e-12)
    shown = win.base_view.displayed_vertices().copy()
    assert win.rules.set_field("amount_factor", "0.3")
    win.flush()
    assert np.array_equal(win.base_view.displayed_vertices(), shown)  # old bake meanwhile
    assert "updating" in win.base_view.status.text()
    qtbot.waitUntil(lambda: not win.preview.busy(), timeout=20000)
    win.flush()
    assert not np.array_equal(win.base_view.displayed_vertices(), shown)
    assert np.array_equal(
        win.base_view.displayed_vertices(), mixer.neutral + mixer.displacement("smile")
    )
    win.doc.stack.undo()  # the earlier bake is in the cache: back at once, exactly
    win.flush()
    assert not win.preview.busy()
    assert np.array_equal(win.base_view.displayed_vertices(), shown)


def _weak_clone(expression: str):
    from app.model.cloning import CloneResult, MeasureResidual

    m = MeasureResidual("mouth_width", "distance", 1.3, 1.3, 1.2, 0.01)  # 10 tolerances short
    return CloneResult(expression, np.zeros((1, 3)), [], [m], 0.01, 3)


def test_a_clone_s_verdict_in_words_in_the_rows_and_the_residuals(window, qtbot, monkeypatch):
    win = window
    win.library.record_all()
    job = win.clone(["smile"])
    qtbot.waitUntil(lambda: job.done, timeout=30000)
    assert job.outcome == "ok"
    assert "cloned: ✓ reads" in win.library.row("smile").state.text()
    table = win.residuals.table
    assert table.horizontalHeaderItem(1).text() == "Verdict"
    assert {table.item(i, 1).text() for i in range(table.rowCount())} == {"reads"}
    assert "reads" in win.residuals.summary.text()
    # a weak clone: the word in the row, its reasons in the tooltip and the table
    weak = _weak_clone("jaw_open")
    real = win.preview.clone_of
    monkeypatch.setattr(
        win.preview, "clone_of", lambda t, n: weak if n == "jaw_open" else real(t, n)
    )
    win.preview.clones_changed.emit()
    state = win.library.row("jaw_open").state
    assert "cloned: ⚠ weak" in state.text()
    assert "weak: mouth width 10.0x tolerance" in state.toolTip()
    win.residuals.show_results("target", [weak])
    assert table.item(0, 1).text() == "weak"
    assert table.item(0, 0).toolTip() == "weak: mouth width 10.0x tolerance"
    assert "mouth width 10.0x tolerance" in win.residuals.summary.text()
