"""Import expressions from blendshapes (the library panel's capture): real captures of the
ICT-FaceKit fixture on the ICT base under Xvfb, with a fast fit so each test takes seconds."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QApplication, QDialogButtonBox, QPushButton

from app.deform import fit
from app.io.meshes import read_glb_targets, read_mesh, write_obj
from app.model.capture import CaptureOptions, check_examples, example_origins
from app.model.catalog import default_catalog
from app.model.character import Character
from app.model.cloning import apply_expression
from app.model.landmarks import load_landmarks
from app.model.library import library_from_dict
from app.model.project import ModelEntry, Project
from app.ui import capture_import, edits
from tests.ui.conftest import DATA, small_library_doc

FIXTURE = Path(__file__).resolve().parents[1] / "data" / "blendshapes"
ICT_GLB = FIXTURE / "ict_face.glb"
ICT_LANDMARKS = FIXTURE / "ict_face.landmarks.json"
# a coarse fit: the whole fixture (4 expressions) in well under a second
FAST = CaptureOptions(
    sample=400, iterations=20, max_zones=8, extra_zones=False, fit_radius=False, fit_centre=False
)


@pytest.fixture(scope="module")
def ict():
    neutral, targets = read_glb_targets(ICT_GLB)
    return neutral, dict(targets)


def ict_project() -> Project:
    """The ICT face as the base (the GLB's neutral), the test library with one expression
    renamed ``blink`` so that the fixture's ``blink`` clashes, no target."""
    mesh = read_mesh(ICT_GLB)
    base = ModelEntry("ict_face", ICT_GLB, mesh, load_landmarks(ICT_LANDMARKS, mesh=mesh))
    lib = library_from_dict(small_library_doc(), "test library", default_catalog())
    lib = edits.rename_expression(lib, "brow_up_r", "blink")
    return Project(base, [], lib, None, 0)


@pytest.fixture()
def win(window_factory):
    return window_factory(ict_project())


def finish(qtbot, job, timeout=60000):
    qtbot.waitUntil(lambda: job.done, timeout=timeout)
    return job


def test_glb_import_adds_every_expression_as_one_undo_step(win, qtbot, ict):
    doc, lib = win.doc, win.library
    before = doc.library.to_dict()
    old_blink = doc.library.expression("blink")
    count = doc.stack.count()
    job = finish(qtbot, lib.import_blendshapes(ICT_GLB, FAST))
    assert job.outcome == "ok", job.error
    # appended in the file's order; the clashing name got a number, nothing was overwritten
    assert lib.names() == ["smile", "jaw_open", "blink", "blink 2", "jawOpen", "smile_L", "browsUp"]
    assert doc.library.expression("blink") == old_blink
    assert doc.stack.count() == count + 1
    assert "Import 4 expressions from ict_face.glb" in doc.stack.text(count)
    after = doc.library.to_dict()

    # the report: one row per expression, with the figures of the expression that was added
    report = lib.report_dialog
    assert report is not None and report.isVisible()
    rows = report.rows()
    assert [r[0] for r in rows] == ["blink", "jawOpen", "smile_L", "browsUp"]
    assert [r[1] for r in rows] == ["blink 2", "jawOpen", "smile_L", "browsUp"]
    # the blink is its own mirror image and fitted so; the one-sided smile is not
    assert [r[-1] for r in rows] == ["yes", "yes", "no", "yes"]
    neutral, targets = ict
    char = doc.character(doc.base)
    iod = char.frame.scale
    for row in rows:
        expr = doc.library.expression(row[1])
        q = fit.quality(
            neutral.vertices, targets[row[0]], apply_expression(expr, char, doc.library), iod
        )
        assert row[3] == f"{q.share:.1%}"
        assert row[4] == f"{q.mean_error:.4f}" and row[5] == f"{q.max_error:.4f}"
        assert 0.3 < q.share <= 1.0  # a coarse fit, but a fit
        # kept on the panel's row while the zones are the captured ones, and saved with it
        state = lib.row(row[1]).state
        assert f"captured {q.share:.0%}" in state.text()
        assert f"{q.share:.1%}" in state.toolTip()
        assert f"{q.share:.1%}" in expr.description and "ict_face.glb" in expr.description
    assert lib.capture_quality("smile") is None  # not captured

    # undo removes them all at once, redo brings them back exactly
    doc.stack.undo()
    assert doc.library.to_dict() == before
    assert lib.names() == ["smile", "jaw_open", "blink"]
    doc.stack.redo()
    assert doc.library.to_dict() == after
    assert "captured" in lib.row("smile_L").state.text()

    # a rename keeps the quality, a rule edit drops it (it no longer describes the zones)
    doc.rename_expression("smile_L", "smile left")
    assert "captured" in lib.row("smile left").state.text()
    e = doc.library.expression("smile left")
    doc.edit_library(
        edits.replace_expression(doc.library, e.name, type(e)(e.name, e.zones[:-1], e.steps)),
        "drop a zone",
    )
    assert "captured" not in lib.row("smile left").state.text()
    report.close()


def test_the_button_dialog_and_progress_with_a_real_folder(win, qtbot, tmp_path, ict):
    """Click the panel's button, fill the dialog, watch the progress dialog name the
    expression being fitted, and get the expressions of a folder of meshes."""
    neutral, targets = ict
    folder = tmp_path / "shapes"
    write_obj(folder / "neutral.obj", neutral)
    for name in ("jawOpen", "smile_L"):
        write_obj(folder / f"{name}.obj", neutral.with_vertices(targets[name]))
    (folder / "notes.txt").write_text("not a mesh: ignored")
    lib = win.library
    seen = {}

    def fill():
        d = QApplication.activeModalWidget()
        assert isinstance(d, capture_import.ImportDialog)
        ok = d.buttons.button(QDialogButtonBox.StandardButton.Ok)
        assert not ok.isEnabled()  # nothing chosen yet
        d.path.setText(str(folder))
        d.quick.setChecked(True)
        d.max_zones.setValue(8)
        seen["options"] = d.options()
        qtbot.mouseClick(ok, Qt.MouseButton.LeftButton)

    labels = []
    QTimer.singleShot(0, fill)
    qtbot.mouseClick(lib.import_button, Qt.MouseButton.LeftButton)
    job = lib.import_job
    assert job is not None and not lib.import_button.isEnabled()
    assert job in win.jobs  # the window stops it if it closes first
    job.worker.progressed.connect(lambda _d, _t, text: labels.append(text))
    finish(qtbot, job)
    assert job.outcome == "ok", job.error
    assert seen["options"].sample == capture_import.QUICK["sample"]
    assert seen["options"].max_zones == 8
    assert lib.names()[-2:] == ["jawOpen", "smile_L"]
    assert any(t.startswith("Fitting smile_L (2 of 2)") for t in labels), labels
    assert lib.import_button.isEnabled() and job not in win.jobs
    assert lib.report_dialog.rows()[0][0] == "jawOpen"
    assert "jawOpen.obj" in win.doc.library.expression("jawOpen").description
    lib.report_dialog.close()


def test_cancel_leaves_the_library_untouched_and_the_window_responsive(win, qtbot):
    doc, lib = win.doc, win.library
    before = doc.library.to_dict()
    count = doc.stack.count()
    ticks = []
    timer = QTimer(win)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    timer.start(20)
    job = lib.import_blendshapes(ICT_GLB, CaptureOptions())  # the full fit: seconds each
    job.dialog.setMinimumDuration(0)
    qtbot.waitUntil(
        lambda: (
            job.dialog is not None
            and job.dialog.value() > 0
            and job.dialog.labelText().startswith("Fitting blink (1 of 4)")
        ),
        timeout=30000,
    )
    button = job.dialog.findChild(QPushButton)
    assert button.text() == "Cancel"
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    finish(qtbot, job, 30000)
    timer.stop()
    assert job.outcome == "cancelled"
    assert doc.library.to_dict() == before and doc.stack.count() == count
    assert lib.report_dialog is None and "cancelled" in lib.info.text()
    assert len(ticks) >= 5 and max(np.diff(ticks)) < 1.0  # repainting all along


def test_closing_the_window_stops_a_running_import(win, qtbot):
    before = win.doc.library.to_dict()
    job = win.library.import_blendshapes(ICT_GLB, CaptureOptions())
    qtbot.waitUntil(
        lambda: job.dialog is not None and job.dialog.labelText().startswith("Fitting"),
        timeout=30000,
    )
    win.shutdown()  # what closing the window does, after the save prompt
    assert job.thread.isFinished()
    finish(qtbot, job, 10000)
    assert job.outcome == "cancelled"
    assert win.doc.library.to_dict() == before


def _error_of(win, qtbot, source) -> str:
    lib = win.library
    before, count = win.doc.library.to_dict(), win.doc.stack.count()
    job = finish(qtbot, lib.import_blendshapes(source, FAST))
    assert job.outcome == "error"
    assert win.doc.library.to_dict() == before and win.doc.stack.count() == count
    box = lib.last_error
    assert box is not None and box.isVisible()
    text = box.text()
    box.close()
    assert "Traceback" not in text and "\n" not in text
    return text


def test_errors_name_the_file_at_fault(win, qtbot, tmp_path, ict):
    neutral, targets = ict
    # an unreadable mesh among good ones
    bad = tmp_path / "bad"
    write_obj(bad / "jawOpen.obj", neutral.with_vertices(targets["jawOpen"]))
    (bad / "broken.obj").write_text("v 0 0\nf 1 2 3\n")
    assert "broken.obj" in _error_of(win, qtbot, bad)
    # another topology (the MediaPipe face has 468 vertices, the base 8090)
    other = tmp_path / "other"
    write_obj(other / "jawOpen.obj", neutral.with_vertices(targets["jawOpen"]))
    write_obj(other / "smirk.obj", read_mesh(DATA / "mediapipe_canonical_face_model.obj"))
    text = _error_of(win, qtbot, other)
    assert "smirk.obj" in text and "468" in text and "8090" in text
    # a GLB of another mesh: its neutral is not the base
    glb = tmp_path / "mediapipe.glb"
    from app.io.meshes import write_glb

    mp = read_mesh(DATA / "mediapipe_canonical_face_model.obj")
    write_glb(glb, mp, [("wide", mp.vertices * 1.1)])
    text = _error_of(win, qtbot, glb)
    assert "mediapipe.glb" in text and "468" in text
    # a folder with no meshes, a file that is not a glTF
    (tmp_path / "empty").mkdir()
    assert "no mesh files" in _error_of(win, qtbot, tmp_path / "empty")
    (tmp_path / "notes.txt").write_text("not a mesh")
    assert "notes.txt" in _error_of(win, qtbot, tmp_path / "notes.txt")
    # the base lacks a landmark the face frame needs
    win.doc.delete_landmark(win.doc.base, "ex_l")
    text = _error_of(win, qtbot, ICT_GLB)
    assert "ex_l" in text and "ict_face" in text


def test_a_neutral_that_is_not_the_base_is_refused(ict):
    neutral, targets = ict
    mesh = read_mesh(ICT_GLB)
    lms = load_landmarks(ICT_LANDMARKS, mesh=mesh)
    base = Character(mesh, lms, "ict_face")
    examples = [("blink", targets["blink"])]
    origins = example_origins(ICT_GLB, ["blink"])
    check_examples(base, ICT_GLB, neutral, examples, origins)  # the same mesh
    moved = neutral.with_vertices(neutral.vertices * 1.01)
    with pytest.raises(ValueError, match="ict_face.glb: the neutral mesh differs"):
        check_examples(base, ICT_GLB, moved, examples, origins)
    with pytest.raises(ValueError, match=r"morph target 'blink': 10 vertices"):
        check_examples(base, ICT_GLB, None, [("blink", targets["blink"][:10])], origins)


def test_import_dialog_refuses_what_it_cannot_read(qtbot, tmp_path):
    d = capture_import.ImportDialog()
    qtbot.addWidget(d)
    ok = d.buttons.button(QDialogButtonBox.StandardButton.Ok)
    d.path.setText(str(tmp_path / "missing"))
    assert not ok.isEnabled() and "no such file" in d.problem.text()
    (tmp_path / "a.obj").write_text("")
    d.path.setText(str(tmp_path / "a.obj"))
    assert not ok.isEnabled() and "glb" in d.problem.text()
    d.path.setText(str(ICT_GLB))
    assert ok.isEnabled() and d.problem.text() == ""
    assert d.options() == CaptureOptions()
    d.steps.setValue(6)
    assert d.options().steps == 6
    assert d.symmetric.isChecked() and d.options().symmetry == "auto"
    d.symmetric.setChecked(False)
    assert d.options().symmetry == "off"


def test_a_kept_residual_is_previewed_exported_and_saved_only_when_asked(win, qtbot, ict, tmp_path):
    """With 'keep the residual', the import keeps what the zones leave over. The preview adds
    it only with 'Add captured residuals' on (the base then shows the example itself), a
    rename keeps it, a rule edit ends it, the project saves it beside its file, and the
    export adds it when asked."""
    import dataclasses

    from app.model.project import load_project, residuals_file, save_project

    doc, lib, preview = win.doc, win.library, win.preview
    assert not lib.residuals.isEnabled()  # nothing kept yet
    job = finish(qtbot, lib.import_blendshapes(ICT_GLB, dataclasses.replace(FAST, residual=True)))
    assert job.outcome == "ok", job.error
    store = doc.project.residuals
    assert store.names(doc.library) == ["blink 2", "jawOpen", "smile_L", "browsUp"]
    assert lib.residuals.isEnabled() and not lib.residuals.isChecked()
    assert "residual kept" in lib.row("jawOpen").state.text()

    neutral, targets = ict
    zones_only = preview.expression_vertices(doc.base, "jawOpen")
    assert preview.source(doc.base, "jawOpen") == "rules"
    lib.residuals.setChecked(True)
    assert preview.with_residuals and "+ residual" in lib.row("jawOpen").state.text()
    assert preview.source(doc.base, "jawOpen") == "rules + residual"
    completed = preview.expression_vertices(doc.base, "jawOpen")
    iod = doc.character(doc.base).frame.scale
    gap_zones = np.abs(zones_only - targets["jawOpen"]).max() / iod
    gap_completed = np.abs(completed - targets["jawOpen"]).max() / iod
    assert gap_completed < 0.2 * gap_zones  # zones + residual is (nearly) the example
    assert preview.source(doc.base, "smile") == "rules"  # not captured: nothing added

    doc.rename_expression("jawOpen", "jaw open captured")
    assert preview.source(doc.base, "jaw open captured") == "rules + residual"
    e = doc.library.expression("smile_L")
    doc.edit_library(
        edits.replace_expression(doc.library, e.name, type(e)(e.name, e.zones[:-1], e.steps)),
        "drop a zone",
    )
    assert preview.source(doc.base, "smile_L") == "rules"  # its zones are no longer captured
    doc.stack.undo()
    assert preview.source(doc.base, "smile_L") == "rules + residual"

    path = tmp_path / "proj" / "faces.json"
    path.parent.mkdir()
    save_project(path, doc.project)
    assert residuals_file(path).exists()
    back = load_project(path)
    assert back.residuals.names(back.library) == [
        "blink 2",
        "jaw open captured",
        "smile_L",
        "browsUp",
    ]
    got = back.residuals.of(back.library.expression("browsUp")).field
    want = store.of(doc.library.expression("browsUp")).field
    np.testing.assert_array_equal(got.points, want.points)
    np.testing.assert_array_equal(got.vectors, want.vectors)

    # the export adds it only when asked: a target that is the base itself
    doc.add_target(ModelEntry("copy", ICT_GLB, doc.base.mesh, doc.base.landmarks.copy()))
    for on in (False, True):
        job = win.export(
            ["copy"],
            ["browsUp"],
            tmp_path / f"out_{on}",
            glb=False,
            obj=True,
            library=False,
            residuals=on,
        )
        finish(qtbot, job)
        assert job.outcome == "ok", job.error
    plain = read_mesh(tmp_path / "out_False" / "copy_browsUp.obj").vertices
    added = read_mesh(tmp_path / "out_True" / "copy_browsUp.obj").vertices
    assert np.abs(added - targets["browsUp"]).max() < np.abs(plain - targets["browsUp"]).max()
