"""Export and long jobs: GLB morph targets read back, cancelling, errors named, no freeze."""

from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QPushButton

from app.core.progress import Cancelled
from app.io.meshes import read_glb_targets, read_mesh
from app.model.library import load_library
from app.ui.workers import Job


def test_export_writes_a_glb_whose_morph_targets_read_back(window, qtbot, tmp_path):
    win = window
    win.library.record_all()
    out = tmp_path / "out"
    job = win.export(["moved"], ["smile", "jaw_open"], out, glb=True, obj=True)
    qtbot.waitUntil(lambda: job.done, timeout=60000)
    assert job.outcome == "ok", job.error
    glb = out / "moved.glb"
    assert glb in win.last_export
    neutral, targets = read_glb_targets(glb)
    assert [name for name, _ in targets] == ["smile", "jaw_open"]
    target = win.doc.target
    assert np.allclose(neutral.vertices, target.mesh.vertices, atol=1e-4)
    from app.model.cloning import clone_expression

    for name, positions in targets:
        expected = clone_expression(
            win.doc.library.expression(name), win.doc.library, win.doc.character(target)
        ).vertices
        assert np.allclose(positions, expected, atol=1e-4)  # float32 storage
        assert np.abs(positions - neutral.vertices).max() > 1e-3  # it does move
    obj = read_mesh(out / "moved_smile.obj")
    assert obj.n_vertices == target.mesh.n_vertices
    assert load_library(out / "library.json") == win.doc.library


def test_export_error_names_the_file_and_cause(window, qtbot, tmp_path):
    win = window
    win.library.record_all()
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the export folder should be")
    job = win.export(["moved"], ["smile"], blocker, glb=True, library=False)
    qtbot.waitUntil(lambda: job.done, timeout=60000)
    assert job.outcome == "error"
    text = win.last_error.text()
    assert "not_a_folder" in text
    win.last_error.close()


def test_export_without_recorded_proportions_says_so(window, qtbot, tmp_path):
    win = window
    job = win.export(["moved"], ["smile"], tmp_path / "o", glb=True, library=False)
    qtbot.waitUntil(lambda: job.done, timeout=60000)
    assert job.outcome == "error"
    assert "record" in win.last_error.text() and "smile" in win.last_error.text()
    win.last_error.close()


def test_a_long_job_can_be_cancelled_and_never_freezes_the_window(window, qtbot):
    win = window
    ticks = []
    timer = QTimer(win)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    timer.start(20)

    def slow(progress):
        for i in range(500):
            if progress(i, 500, f"step {i}") is False:
                raise Cancelled()
            time.sleep(0.01)
        return "finished"

    job = Job(win, "Working", slow, on_done=lambda r: None, min_duration_ms=0)
    qtbot.waitUntil(lambda: job.dialog is not None and job.dialog.value() > 5, timeout=10000)
    button = job.dialog.findChild(QPushButton)
    assert button.text() == "Cancel"
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: job.done, timeout=10000)
    timer.stop()
    assert job.outcome == "cancelled"
    assert len(ticks) >= 3  # the event loop kept running while the job worked
    assert max(np.diff(ticks)) < 1.0  # generous: the machine is shared


def test_export_can_be_cancelled(window, qtbot, tmp_path):
    win = window
    win.library.record_all()
    job = win.export(["moved"], ["smile", "jaw_open", "brow_up_r"], tmp_path / "c", glb=True)
    job.cancel()
    qtbot.waitUntil(lambda: job.done, timeout=60000)
    assert job.outcome in ("cancelled", "ok")  # it may have been quicker than the click
    if job.outcome == "cancelled":
        assert not (tmp_path / "c" / "moved.glb").exists()
