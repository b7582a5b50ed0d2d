"""The model's findings in the Landmarks panel and **Cut openings…**: the dialog's preview,
OK as one undo step (undo restores exactly), Cancel and errors."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.resources import DEFAULT_LIBRARY, MODELS
from app.io.meshes import read_mesh
from app.model.library import load_library
from app.model.project import ModelEntry
from app.ui.document import entry_from_mesh


@pytest.fixture()
def closed_window(window_factory, project, tmp_path):
    """The test project with the closed cat as its target and the default library."""
    path = MODELS / "source" / "cat_head_closed.obj"
    project.targets = [entry_from_mesh(path, read_mesh(path))]
    project.library = load_library(DEFAULT_LIBRARY)
    project.path = tmp_path / "project.json"
    win = window_factory(project)
    win.views.set_active(win.doc.target)
    return win


def _state(entry: ModelEntry):
    codes = list(entry.landmarks)
    return (
        entry.mesh.vertices.copy(),
        entry.mesh.faces.copy(),
        codes,
        np.array([entry.landmarks[c].point for c in codes]),
        [entry.landmarks[c].triangle for c in codes],
        np.array([entry.landmarks[c].barycentric for c in codes]),
        entry.mesh_path,
    )


def _same(a, b) -> bool:
    return (
        np.array_equal(a[0], b[0])
        and np.array_equal(a[1], b[1])
        and a[2] == b[2]
        and np.array_equal(a[3], b[3])
        and a[4] == b[4]
        and np.array_equal(a[5], b[5])
        and a[6] == b[6]
    )


def test_the_panel_shows_the_findings_and_offers_the_cure(closed_window, qtbot):
    win = closed_window
    panel = win.landmarks
    qtbot.waitUntil(lambda: "Findings" in panel.findings_label.text(), timeout=10000)
    text = panel.check.text() + panel.findings_label.text()
    assert "right eye closed" in text and "mouth closed" in text
    assert "Every expression can be cloned" not in text
    assert "would break" in text and "eye_blink_right" in text
    assert panel.cure_button.isVisible() and panel.cure_button.text() == "Cut openings…"
    assert panel.closed_openings() == ["eye", "mouth"]


def test_cut_openings_previews_then_replaces_mesh_and_landmarks_as_one_undo_step(
    closed_window, qtbot
):
    win = closed_window
    entry = win.doc.target
    before = _state(entry)
    n_steps = win.doc.stack.count()
    with qtbot.waitSignal(win.landmarks.cure_requested, timeout=2000):
        win.landmarks.cure_button.click()
    dialog = win.cut_dialog
    assert dialog.options()["cut"] == ["eye", "mouth"]
    qtbot.waitUntil(lambda: dialog.opened is not None, timeout=60000)
    # the preview is in the viewport, the model unchanged
    shown = win.target_view.displayed_vertices()
    assert len(shown) == dialog.opened.mesh.n_vertices != entry.mesh.n_vertices
    assert _same(_state(entry), before) and win.doc.stack.count() == n_steps
    dialog.before.setChecked(True)
    assert np.array_equal(win.target_view.displayed_vertices(), entry.mesh.vertices)
    dialog.after.setChecked(True)
    opened = dialog.opened
    dialog.accept()
    assert win.doc.stack.count() == n_steps + 1
    after = _state(entry)
    assert np.array_equal(after[0], opened.mesh.vertices)
    assert after[6].exists() and after[6].name == "cat_head_closed_opened.obj"
    assert np.array_equal(win.target_view.displayed_vertices(), entry.mesh.vertices)
    qtbot.waitUntil(
        lambda: "Every expression can be cloned" in win.landmarks.check.text(), timeout=10000
    )
    assert "closed" not in win.landmarks.findings_label.text()
    win.doc.stack.undo()
    assert _same(_state(entry), before)
    assert np.array_equal(win.target_view.displayed_vertices(), before[0])
    win.doc.stack.redo()
    assert _same(_state(entry), after)
    assert win.doc.stack.undoText() == f"Cut openings in {entry.name}"


def test_cancel_changes_nothing_and_an_error_is_one_line(closed_window, qtbot):
    win = closed_window
    entry = win.doc.target
    before = _state(entry)
    dialog = win.cut_openings()
    qtbot.waitUntil(lambda: dialog.opened is not None, timeout=60000)
    dialog.reject()
    assert _same(_state(entry), before) and win.doc.stack.count() == 0
    assert np.array_equal(win.target_view.displayed_vertices(), before[0])
    # a landmark the cut needs is missing: one line in a message box, nothing changed
    win.doc.delete_landmark(entry, "ch_l")
    dialog = win.cut_openings()
    qtbot.waitUntil(lambda: dialog.last_error is not None, timeout=60000)
    assert "ch_l" in dialog.last_error.text() and "\n" not in dialog.last_error.text()
    assert dialog.opened is None
    dialog.reject()
    assert np.array_equal(entry.mesh.vertices, before[0])
