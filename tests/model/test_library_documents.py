"""Library and project documents: round trips, and faults reported at their JSON path."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from app.core.errors import DocumentError
from app.io.meshes import write_obj
from app.model.catalog import default_catalog
from app.model.library import library_from_dict, load_library, save_library
from app.model.project import MissingMeshError, ModelEntry, Project, load_project, save_project
from app.model.rules import Expression

from ..conftest import small_library_doc


def _lib(doc):
    return library_from_dict(doc, "lib.json", default_catalog())


def test_round_trip_is_exact(small_library, tmp_path):
    save_library(tmp_path / "lib.json", small_library)
    again = load_library(tmp_path / "lib.json")
    assert again == small_library
    assert again.to_dict() == small_library.to_dict()


def _set(doc, path, value):
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value


@pytest.mark.parametrize(
    "path, value, where, what",
    [
        (("measures", 0, "landmarks", 1), "xx_q", "$.measures[0].landmarks[1]", "unknown landmark"),
        (
            ("expressions", 0, "zones", 0, "radius", "measure"),
            "nose_len",
            "$.expressions[0].zones[0].radius.measure",
            "no measure named 'nose_len'",
        ),
        (
            ("expressions", 0, "zones", 0, "radius", "factor"),
            -0.2,
            "$.expressions[0].zones[0].radius.factor",
            "less than or equal to the minimum",
        ),
        (("expressions", 0, "steps"), "ten", "$.expressions[0].steps", "not of type 'integer'"),
        (("expressions", 0, "steps"), 0, "$.expressions[0].steps", "minimum"),
        (
            ("expressions", 1, "zones", 0, "motion", "angle_deg"),
            "15",
            "$.expressions[1].zones[0].motion.angle_deg",
            "not of type 'number'",
        ),
        (
            ("expressions", 0, "zones", 0, "centre", "landmark"),
            "chin",
            "$.expressions[0].zones[0].centre.landmark",
            "unknown landmark 'chin'",
        ),
        (
            ("expressions", 2, "zones", 0, "motion", "direction", "away_from"),
            "nope",
            "$.expressions[2].zones[0].motion.direction.away_from",
            "unknown landmark",
        ),
        (("measures", 2, "axis"), KeyError, "$.measures[2]", "an axis"),
        (("measures", 1, "name"), "mouth_width", "$.measures[1].name", "duplicate"),
        (("format",), "something/else", "$.format", ""),
        (("version",), 99, "$.version", ""),
        (
            ("expressions", 0, "zones", 0, "falloff"),
            "cubic",
            "$.expressions[0].zones[0].falloff",
            "",
        ),
    ],
)
def test_faults_name_their_json_path(path, value, where, what):
    doc = small_library_doc()
    _set(doc, path, value)
    with pytest.raises(DocumentError) as info:
        _lib(doc)
    assert info.value.path == where
    assert what in info.value.problem
    assert str(info.value).startswith("lib.json: " + where)
    assert "\n" not in str(info.value)


def test_nothing_is_half_loaded(tmp_path, small_library):
    """A bad file raises and leaves the caller's library as it was."""
    good = tmp_path / "lib.json"
    save_library(good, small_library)
    before = good.read_bytes()
    doc = small_library_doc()
    doc["expressions"][2]["zones"][0]["radius"]["factor"] = -1
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    current = small_library
    with pytest.raises(DocumentError):
        current = load_library(bad)
    assert current is small_library
    assert good.read_bytes() == before


def test_bad_json_and_missing_file_are_one_line(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{ not json")
    with pytest.raises(DocumentError, match=r"x.json: \$: not valid JSON \(line 1"):
        load_library(p)
    with pytest.raises(DocumentError, match="library file not found"):
        load_library(tmp_path / "none.json")


def test_recorded_proportions_must_name_measures():
    doc = small_library_doc()
    doc["expressions"][0]["proportions"] = {"mouth_widht": 1.2}
    with pytest.raises(DocumentError) as info:
        _lib(doc)
    assert info.value.path == "$.expressions[0].proportions.mouth_widht"


def test_with_expression_is_immutable(small_library):
    e = small_library.expression("smile")
    lib2 = small_library.with_expression(Expression("new", e.zones, 4))
    assert "new" in lib2.expression_names() and "new" not in small_library.expression_names()


def test_project_round_trip_and_missing_mesh(tmp_path, base, small_library, face_mesh):
    write_obj(tmp_path / "meshes" / "face.obj", face_mesh)
    entry = ModelEntry("face", tmp_path / "meshes" / "face.obj", face_mesh, base.landmarks)
    proj = Project(entry, [copy.copy(entry)], small_library)
    save_project(tmp_path / "p" / "project.json", proj)
    doc = json.loads((tmp_path / "p" / "project.json").read_text())
    assert doc["base"]["mesh"] == "../meshes/face.obj"  # relative to the project file
    again = load_project(tmp_path / "p" / "project.json")
    assert again.library == small_library
    assert again.base.landmarks == base.landmarks
    np.testing.assert_array_equal(again.base.mesh.vertices, face_mesh.vertices)
    # Move the mesh: the error names the entry and the path, and relocation recovers it.
    (tmp_path / "meshes" / "face.obj").rename(tmp_path / "face_moved.obj")
    with pytest.raises(MissingMeshError) as info:
        load_project(tmp_path / "p" / "project.json")
    assert info.value.json_path == "$.base.mesh"
    again = load_project(
        tmp_path / "p" / "project.json",
        relocated={
            "$.base.mesh": tmp_path / "face_moved.obj",
            "$.targets[0].mesh": tmp_path / "face_moved.obj",
        },
    )
    assert again.base.mesh_path == tmp_path / "face_moved.obj"


def test_project_reports_embedded_faults_at_project_path(tmp_path, base, small_library, face_mesh):
    write_obj(tmp_path / "face.obj", face_mesh)
    entry = ModelEntry("face", tmp_path / "face.obj", face_mesh, base.landmarks)
    save_project(tmp_path / "project.json", Project(entry, [], small_library))
    doc = json.loads((tmp_path / "project.json").read_text())
    doc["library"]["measures"][0]["landmarks"][0] = "zz"
    doc["base"]["landmarks"]["landmarks"]["ex_r"]["triangle"] = 10**6
    (tmp_path / "project.json").write_text(json.dumps(doc))
    with pytest.raises(DocumentError) as info:
        load_project(tmp_path / "project.json")
    assert info.value.path == "$.library.measures[0].landmarks[0]"
    doc["library"]["measures"][0]["landmarks"][0] = "ch_r"
    (tmp_path / "project.json").write_text(json.dumps(doc))
    with pytest.raises(DocumentError) as info:
        load_project(tmp_path / "project.json")
    assert info.value.path == "$.base.landmarks.landmarks.ex_r.triangle"


def test_project_keeps_proposals_apart_from_confirmed_landmarks(
    tmp_path, base, small_library, face_mesh
):
    from app.model.landmarks import LandmarkSet
    from app.model.proposals import Proposal, propose_from_picks

    write_obj(tmp_path / "face.obj", face_mesh)
    picks = LandmarkSet(
        points={c: base.landmarks[c] for c in ("ex_r", "ex_l", "prn", "ch_r", "ch_l", "gn")}
    )
    props = propose_from_picks(face_mesh, picks, base.landmarks)
    props["tr"] = Proposal("tr", props["tr"].point, 0.25, "detected")
    entry = ModelEntry("face", tmp_path / "face.obj", face_mesh, picks, props)
    plain = ModelEntry("plain", tmp_path / "face.obj", face_mesh, picks.copy())
    save_project(tmp_path / "project.json", Project(entry, [plain], small_library))
    doc = json.loads((tmp_path / "project.json").read_text())
    assert "proposals" not in doc["targets"][0]  # no proposals, nothing written
    again = load_project(tmp_path / "project.json")
    assert again.base.landmarks == picks  # confirmed only
    assert again.base.proposals == props  # bit-identical points, confidences, sources
    assert list(again.base.proposals) == [c for c in default_catalog().codes if c in props]
    assert again.targets[0].proposals == {}

    def refused(edit, path):
        bad = copy.deepcopy(doc)
        edit(bad["base"]["proposals"])
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        with pytest.raises(DocumentError) as info:
            load_project(tmp_path / "bad.json")
        assert info.value.path == path

    refused(lambda p: p.update(ex_r=p["sn"]), "$.base.proposals.ex_r")  # also confirmed
    refused(lambda p: p["sn"].update(confidence=1.5), "$.base.proposals.sn.confidence")
    refused(lambda p: p["sn"].update(source="guess"), "$.base.proposals.sn.source")
    refused(lambda p: p["sn"].update(triangle=10**6), "$.base.proposals.sn.triangle")
    refused(lambda p: p.update(zz=p["sn"]), "$.base.proposals.zz")
