"""Projects: save and reopen, the unsaved marker and close prompt, a moved mesh, autosave
recovery, recent files, import, layout."""

from __future__ import annotations

import json
import shutil

import numpy as np
from PySide6.QtWidgets import QMessageBox

from app.model.project import load_project
from tests.ui.conftest import DATA


def same_project(a, b) -> None:
    assert a.library == b.library
    for ea, eb in zip([a.base, *a.targets], [b.base, *b.targets], strict=True):
        assert ea.name == eb.name
        assert ea.mesh_path.resolve() == eb.mesh_path.resolve()
        assert np.array_equal(ea.mesh.vertices, eb.mesh.vertices)
        assert np.array_equal(ea.mesh.faces, eb.mesh.faces)
        assert ea.landmarks == eb.landmarks  # bit-identical points and barycentrics
        assert ea.proposals == eb.proposals
    assert a.current_target == b.current_target


def edit_something(win):
    win.library.select("smile")
    assert win.rules.set_field("radius_factor", "0.5")
    lm = win.doc.base.landmarks
    win.doc.delete_landmark(win.doc.base, "tr")
    assert "tr" not in lm


def test_save_and_reopen_gives_the_same_project(window, tmp_path):
    win = window
    edit_something(win)
    assert win.isWindowModified() and "[*]" in win.windowTitle()
    path = tmp_path / "work" / "face.json"
    assert win.save_to(path)
    assert not win.isWindowModified()
    assert win.windowTitle().startswith("face.json")
    reopened = load_project(path)
    same_project(win.doc.project, reopened)
    assert win.load(path)
    same_project(win.doc.project, reopened)
    assert win.doc.stack.count() == 0 and not win.isWindowModified()
    assert str(path.resolve()) == win.recent()[0]
    assert win.recent_menu.actions()[0].text() == str(path.resolve())


def test_close_prompt_cancel_keeps_the_window(window, monkeypatch):
    win = window
    edit_something(win)
    monkeypatch.setattr(QMessageBox, "question", lambda *a, **k: QMessageBox.StandardButton.Cancel)
    assert not win.close()
    assert win.isVisible()
    monkeypatch.setattr(QMessageBox, "question", lambda *a, **k: QMessageBox.StandardButton.Discard)
    assert win.close()


def test_a_moved_mesh_is_asked_for(window, tmp_path):
    win = window
    path = tmp_path / "p.json"
    assert win.save_to(path)
    target_mesh = win.doc.target.mesh_path
    moved = tmp_path / "elsewhere" / target_mesh.name
    moved.parent.mkdir()
    shutil.move(target_mesh, moved)
    asked = []

    def ask(missing):
        asked.append(missing)
        return str(moved)

    assert win.load(path, ask=ask)
    assert asked == [target_mesh]
    assert win.doc.target.mesh_path == moved
    assert win.isWindowModified()  # the new location is not saved yet
    assert not win.load(path, ask=lambda missing: "")  # cancelled: nothing changes
    assert win.doc.target.mesh_path == moved


def test_a_broken_project_file_is_an_error_dialog(window, tmp_path):
    win = window
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "expression-cloning/project", "version": 1}')
    assert not win.load(bad)
    assert "bad.json" in win.last_error.text()
    win.last_error.close()


def test_autosave_is_offered_at_the_next_start(window_factory, project, tmp_path):
    win = window_factory(project)
    path = tmp_path / "p.json"
    win.save_to(path)
    edit_something(win)
    assert win.write_recovery()
    edited = win.doc.project
    # the process dies here: no closeEvent; a new window starts on the saved file
    fresh = window_factory(load_project(path))
    assert fresh.recovery_available() is not None
    assert fresh.offer_recovery(answer=True)
    same_project(fresh.doc.project, edited)
    assert fresh.doc.project.path == path
    assert fresh.isWindowModified()
    assert fresh.save()
    assert fresh.recovery_available() is None  # saved: the recovery file is gone


def test_declined_recovery_is_discarded(window):
    win = window
    edit_something(win)
    win.write_recovery()
    assert not win.offer_recovery(answer=False)
    assert win.recovery_available() is None


def test_import_a_mesh_as_target_in_any_format(window, qtbot, tmp_path):
    win = window
    src = DATA / "cow_head.vtp"
    job = win.import_target_path(src)
    qtbot.waitUntil(lambda: job.done, timeout=20000)
    assert job.outcome == "ok"
    assert win.doc.target.name == "cow_head" and len(win.doc.project.targets) == 2
    assert win.target_view.displayed_vertices().shape == win.doc.target.mesh.vertices.shape
    assert win.active_entry is win.doc.target
    assert win.landmarks.count.text().startswith("0 of")  # nothing placed yet
    blocked = dict(win.landmarks.cannot_clone())
    assert set(blocked) == {"smile", "jaw_open", "brow_up_r"}
    win.doc.stack.undo()
    assert len(win.doc.project.targets) == 1


def test_import_error_names_the_file(window, qtbot, tmp_path):
    win = window
    bad = tmp_path / "broken.obj"
    bad.write_text("v 0 0\nf 1 2 3\n")
    job = win.import_target_path(bad)
    qtbot.waitUntil(lambda: job.done, timeout=20000)
    assert job.outcome == "error"
    assert "broken.obj" in win.last_error.text()
    win.last_error.close()


def test_layout_is_saved_and_restored(window_factory, project):
    win = window_factory(project)
    win.history_dock.hide()
    win.act_link.setChecked(False)
    win.save_layout()
    again = window_factory(project)
    assert again.history_dock.isHidden()
    assert not again.act_link.isChecked()
    again.reset_layout()
    assert not again.history_dock.isHidden()


def test_new_project_from_a_mesh_keeps_the_library(window, qtbot):
    win = window
    lib = win.doc.library
    job = win.new_from_mesh(DATA / "suzanne.obj")
    qtbot.waitUntil(lambda: job.done, timeout=20000)
    assert job.outcome == "ok"
    assert win.doc.project.targets == [] and win.doc.library is lib
    assert win.doc.base.mesh.name == "suzanne.obj" and len(win.doc.base.landmarks) == 0
    win.flush()
    assert not win.target_view.isEnabled()
    assert "Import mesh as target" in win.target_view.title.text()
    assert win.windowTitle().startswith("untitled")
    # nothing can be applied yet: the view says why instead of failing
    win.library.select("smile")
    win.flush()
    assert "⚠" in win.base_view.status.text()
    assert "not placed" in win.base_view.status.toolTip()


def _drop(win, paths):
    from PySide6.QtCore import QMimeData, QPointF, Qt, QUrl
    from PySide6.QtGui import QDragEnterEvent, QDropEvent
    from PySide6.QtWidgets import QApplication

    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(p)) for p in paths])
    pos = win.rect().center()
    enter = QDragEnterEvent(
        pos,
        Qt.DropAction.CopyAction,
        mime,
        Qt.MouseButton.LeftButton,
        Qt.KeyboardModifier.NoModifier,
    )
    QApplication.sendEvent(win, enter)
    drop = QDropEvent(
        QPointF(pos),
        Qt.DropAction.CopyAction,
        mime,
        Qt.MouseButton.LeftButton,
        Qt.KeyboardModifier.NoModifier,
    )
    QApplication.sendEvent(win, drop)
    return enter.isAccepted()


def test_dropping_a_mesh_imports_it_and_a_project_opens_it(
    window_factory, project, tmp_path, qtbot
):
    win = window_factory(project)
    n = len(win.doc.project.targets)
    mesh = project.targets[0].mesh_path
    assert _drop(win, [mesh])
    qtbot.waitUntil(lambda: len(win.doc.project.targets) == n + 1, timeout=20000)
    assert win.doc.target.mesh.n_vertices == project.targets[0].mesh.n_vertices
    # a project file dropped opens that project
    saved = tmp_path / "dropped.json"
    assert win.save_to(saved)
    other = window_factory(project)
    assert _drop(other, [saved])
    assert other.doc.project.path == saved
    assert len(other.doc.project.targets) == n + 1
    # something else is refused in one line
    junk = tmp_path / "notes.txt"
    junk.write_text("x")
    assert not _drop(other, [junk])


def test_clone_results_come_back_when_the_project_is_opened(
    window_factory, project, tmp_path, qtbot
):
    win = window_factory(project)
    win.library.record_all()
    job = win.clone(["smile"])
    qtbot.waitUntil(lambda: job.done, timeout=60000)
    target = win.doc.target
    first = win.preview.clone_of(target, "smile")
    assert first is not None
    path = tmp_path / "cloned.json"
    assert win.save_to(path)
    assert json.loads(path.read_text())["targets"][0]["cloned"] == ["smile"]
    other = window_factory(project)
    assert other.load(path)
    assert other.jobs  # cloning again, in the background, with its progress
    qtbot.waitUntil(lambda: not other.jobs or all(j.done for j in other.jobs), timeout=60000)
    again = other.preview.clone_of(other.doc.target, "smile")
    assert again is not None
    assert np.array_equal(again.vertices, first.vertices)
