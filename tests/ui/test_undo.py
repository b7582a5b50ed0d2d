"""Every undoable command: do, undo, redo restore the model (and the preview) exactly."""

from __future__ import annotations

import numpy as np
import pytest

from app.io.meshes import read_mesh
from app.model.landmarks import SurfacePoint, project_to_surface
from app.ui import edits
from app.ui.document import Document, entry_from_mesh
from app.ui.preview import Preview
from tests.ui.conftest import DATA


def snapshot(doc: Document, preview: Preview | None = None) -> dict:
    """Everything a command may change, as plain arrays and documents."""
    out = {
        "library": doc.library.to_dict(),
        "targets": [id(t) for t in doc.project.targets],
        "current": doc.project.current_target,
        "base": id(doc.base),
    }
    for k, e in enumerate(doc.entries()):
        lms = e.landmarks
        out[f"codes{k}"] = list(lms)
        out[f"points{k}"] = lms.points() if len(lms) else np.zeros((0, 3))
        out[f"bary{k}"] = np.array([lms[c].barycentric for c in lms]).reshape(-1, 3)
        out[f"tri{k}"] = np.array([lms[c].triangle for c in lms])
    if preview is not None:
        for k, e in enumerate([doc.base, doc.target]):
            if e is None:
                continue
            pts = np.empty_like(e.mesh.vertices)
            nrm = np.empty_like(e.mesh.vertices)
            preview.blend_into(e, pts, nrm)
            out[f"shape{k}"], out[f"normals{k}"] = pts, nrm
    return out


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], np.ndarray):
            assert a[k].shape == b[k].shape, k
            assert np.array_equal(a[k], b[k]), k  # exactly, not approximately
        else:
            assert a[k] == b[k], k


def round_trip(doc: Document, preview: Preview | None, do, steps: int = 1) -> tuple:
    """Do an edit; check undo gives back the state before and redo the state after."""
    before = snapshot(doc, preview)
    index = doc.stack.index()
    do()
    assert doc.stack.index() == index + steps, "the edit is not on the undo stack"
    after = snapshot(doc, preview)
    for _ in range(steps):
        doc.stack.undo()
    assert_same(snapshot(doc, preview), before)
    for _ in range(steps):
        doc.stack.redo()
    assert_same(snapshot(doc, preview), after)
    doc.stack.undo()
    doc.stack.redo()  # a second redo of the same command is harmless
    assert_same(snapshot(doc, preview), after)
    return before, after


@pytest.fixture()
def doc(qapp, project):
    return Document(project)


@pytest.fixture()
def preview(doc):
    p = Preview(doc)
    p.set_weights({"smile": 1.0, "brow_up_r": 0.5})
    return p


def surface_point(entry, near) -> SurfacePoint:
    return project_to_surface(entry.mesh, np.asarray(near, dtype=float)[None])[0]


def test_place_landmark(doc, preview):
    e = doc.base
    code = "ft_r"  # not placed by the fixture
    assert code not in e.landmarks
    sp = surface_point(e, e.landmarks["ex_r"].point + [0, 5, 0])
    before, after = round_trip(doc, preview, lambda: doc.place_landmark(e, code, sp))
    assert code in after["codes0"] and code not in before["codes0"]


def test_move_landmark_changes_the_preview(doc, preview):
    e = doc.base
    old = e.landmarks["ch_r"]
    sp = surface_point(e, old.point + [-1.0, 1.0, 0.0])
    before, after = round_trip(doc, preview, lambda: doc.place_landmark(e, "ch_r", sp))
    assert not np.array_equal(before["shape0"], after["shape0"])  # the smile follows ch_r


def test_delete_landmark(doc, preview):
    e = doc.target
    before, after = round_trip(doc, preview, lambda: doc.delete_landmark(e, "tr"))
    assert "tr" in before["codes1"] and "tr" not in after["codes1"]


def test_drag_merges_into_one_step_and_a_round_trip_is_obsolete(doc):
    e = doc.base
    start = e.landmarks["ch_r"]
    path = [surface_point(e, start.point + [-0.3 * k, 0.2 * k, 0]) for k in range(1, 6)]

    def drag():
        d = doc.begin_drag()
        for sp in path:
            doc.drag_landmark(e, "ch_r", sp, d)

    round_trip(doc, None, drag, steps=1)
    assert e.landmarks["ch_r"] == path[-1]
    n = doc.stack.count()
    d = doc.begin_drag()
    doc.drag_landmark(e, "ch_r", path[0], d)
    doc.drag_landmark(e, "ch_r", path[-1], d)  # back where this drag began
    assert doc.stack.count() == n  # obsolete: nothing to undo
    assert e.landmarks["ch_r"] == path[-1]


def test_mirror_is_one_step(doc, preview):
    e = doc.base
    for code in ("ch_l", "ex_l"):
        e.landmarks.remove(code)
    doc._versions[id(e)] = 99  # the fixture edited the set behind the document's back
    before, after = round_trip(doc, preview, lambda: doc.mirror_landmarks(e, "right"))
    codes = after["codes0"]
    assert "ch_l" in codes and "ex_l" in codes
    ex_r, ex_l = e.landmarks["ex_r"].point, e.landmarks["ex_l"].point
    assert ex_l[0] * ex_r[0] < 0  # the face is centred on x = 0: the other side


@pytest.mark.parametrize("op", ["add", "duplicate", "rename", "delete", "up", "down"])
def test_library_operations(doc, preview, op):
    actions = {
        "add": lambda: doc.add_expression(),
        "duplicate": lambda: doc.duplicate_expression("smile"),
        "rename": lambda: doc.rename_expression("smile", "grin"),
        "delete": lambda: doc.delete_expression("smile"),
        "up": lambda: doc.move_expression("jaw_open", -1),
        "down": lambda: doc.move_expression("smile", 1),
    }
    before, after = round_trip(doc, preview, actions[op])
    assert before["library"] != after["library"]


def test_adding_several_expressions_is_one_step_and_renames_clashes(doc, preview):
    from dataclasses import replace

    smile = doc.library.expression("smile")
    new = [
        replace(smile, name="smile", description="imported"),
        replace(smile, name="smile 2"),
        replace(smile, name="grin"),
    ]
    given = {}
    before, after = round_trip(
        doc, preview, lambda: given.update(doc.add_expressions(new, "Import 3"))
    )
    names = [e["name"] for e in after["library"]["expressions"]]
    # nothing overwritten: the first clash takes the next free number, past "smile 2"
    assert names == ["smile", "jaw_open", "brow_up_r", "smile 3", "smile 2", "grin"]
    assert given == {"smile": "smile 3", "smile 2": "smile 2", "grin": "grin"}
    assert doc.library.expression("smile") == smile
    assert doc.library.expression("smile 3").description == "imported"
    with pytest.raises(ValueError, match="two expressions"):
        edits.add_expressions(doc.library, [new[2], new[2]])
    with pytest.raises(ValueError, match="no expressions"):
        edits.add_expressions(doc.library, [])


def test_rename_keeps_the_slider(doc, preview):
    doc.rename_expression("smile", "grin")
    assert preview.weights.get("grin") == 1.0 and "smile" not in preview.weights
    doc.stack.undo()
    assert preview.weights.get("smile") == 1.0


def test_zone_edit(doc, preview):
    lib = doc.library
    expr = lib.expression("smile").to_dict()
    expr["zones"][0]["radius"]["factor"] = 0.6
    new = edits.replace_expression_dict(lib, "smile", expr)
    before, after = round_trip(doc, preview, lambda: doc.edit_library(new, "radius"))
    assert not np.array_equal(before["shape0"], after["shape0"])


@pytest.mark.parametrize("op", ["add", "edit", "rename", "delete"])
def test_measure_edits(doc, preview, op):
    from app.model.rules import MeasureDef

    lib = doc.library
    if op == "add":
        new = edits.add_measure(lib, MeasureDef("nose_width", "distance", ("al_r", "al_l")))
    elif op == "edit":
        new = edits.replace_measure(
            lib, "mouth_width", MeasureDef("mouth_width", "distance", ("cph_r", "cph_l"))
        )
    elif op == "rename":
        new = edits.replace_measure(
            lib, "mouth_width", MeasureDef("lip_width", "distance", ("ch_r", "ch_l"))
        )
        # the zones that used it follow the new name
        assert new.expression("smile").zones[0].radius.measure == "lip_width"
    else:
        new = edits.delete_measure(lib, "lip_tilt")
    round_trip(doc, preview, lambda: doc.edit_library(new, op))


def test_deleting_a_measure_a_rule_uses_is_refused(doc):
    from app.core.errors import DocumentError

    with pytest.raises(DocumentError) as err:
        edits.delete_measure(doc.library, "mouth_width")
    assert "mouth_width" in str(err.value) and "radius.measure" in err.value.path


def test_record_proportions(doc, preview):
    from app.model.cloning import record_library

    new, _ = record_library(doc.library, doc.character(doc.base))
    before, after = round_trip(doc, preview, lambda: doc.edit_library(new, "record"))
    assert all(e["proportions"] for e in after["library"]["expressions"])


def test_add_and_remove_target(doc, preview, tmp_path):
    mesh_path = DATA / "mediapipe_canonical_face_model.obj"
    entry = entry_from_mesh(mesh_path, read_mesh(mesh_path), name="third")
    before, after = round_trip(doc, preview, lambda: doc.add_target(entry))
    assert len(after["targets"]) == 2 and after["current"] == 1
    round_trip(doc, preview, lambda: doc.remove_target(0))


def test_replace_base(doc, preview):
    mesh_path = DATA / "mediapipe_canonical_face_model.obj"
    entry = entry_from_mesh(mesh_path, read_mesh(mesh_path), name="base")
    before, after = round_trip(doc, None, lambda: doc.replace_base(entry))
    assert before["base"] != after["base"]
