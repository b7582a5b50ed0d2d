"""Finite or refused (issue 17): non-finite or out-of-range numbers in every document, and meshes
the engine's arithmetic cannot hold, are the user's input: one line naming the JSON path or
element, exit status 2, in ``validate`` and in every command and loader; never a warning beside
an error."""

from __future__ import annotations

import io
import json
import shutil
import zipfile

import numpy as np
import pytest

from app.cli import main
from app.core.errors import DocumentError, InputError
from app.core.mesh import TriMesh
from app.io.meshes import write_obj
from app.model.capture.residuals import STORE_FORMAT, read_residuals
from app.model.cloning import record_library
from app.model.landmarks import landmarks_to_dict, save_landmarks
from app.model.library import load_library, save_library
from app.model.project import load_project

from .conftest import DATA, landmark_points, make_character, read_obj, small_library_doc


@pytest.fixture()
def ws(tmp_path):
    from app.model.catalog import default_catalog
    from app.model.library import library_from_dict

    face = read_obj(DATA / "mediapipe_canonical_face_model.obj")
    char = make_character(face, landmark_points(face), "face")
    write_obj(tmp_path / "face.obj", face)
    save_landmarks(tmp_path / "face.landmarks.json", char.landmarks, "face.obj")
    lib, _ = record_library(library_from_dict(small_library_doc(), "t", default_catalog()), char)
    save_library(tmp_path / "library.json", lib)
    return tmp_path


def one_error(capsys, argv) -> str:
    """Run the command line; it must fail as the user's fault with exactly one line."""
    status = main([str(a) for a in argv])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert status == 2, err
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def edited_library(ws, *where, value):
    doc = json.loads((ws / "library.json").read_text())
    node = doc
    for key in where[:-1]:
        node = node[key]
    node[where[-1]] = value
    path = ws / "bad_library.json"
    path.write_text(json.dumps(doc))  # json writes NaN and Infinity as Python reads them
    return path


@pytest.mark.parametrize(
    "where, value, path",
    [
        (("expressions", 0, "zones", 0, "motion", "amount", "factor"), float("nan"),
         "$.expressions[0].zones[0].motion.amount.factor"),
        (("expressions", 0, "proportions", "mouth_width"), float("nan"),
         "$.expressions[0].proportions.mouth_width"),
        (("base", "neutral", "mouth_width"), float("nan"), "$.base.neutral.mouth_width"),
        (("expressions", 0, "zones", 0, "radius", "factor"), float("inf"),
         "$.expressions[0].zones[0].radius.factor"),
        (("expressions", 0, "zones", 0, "radius", "factor"), 1e300,
         "$.expressions[0].zones[0].radius.factor"),
    ],
)  # fmt: skip
def test_a_library_with_a_non_finite_number_is_refused_everywhere(ws, capsys, where, value, path):
    bad = edited_library(ws, *where, value=value)
    with pytest.raises(DocumentError) as info:
        load_library(bad)
    assert info.value.path == path
    assert path in one_error(capsys, ["validate", bad])
    face = ["--mesh", ws / "face.obj", "--library", bad]
    for argv in (
        ["clone", *face, "--out", ws / "out"],  # was "internal error", exit 1
        ["apply", *face, "--expression", "smile", "--out", ws / "out" / "a.obj"],
        ["measure", *face],
        ["record", *face, "--out", ws / "out" / "r.json"],
    ):
        assert path in one_error(capsys, argv)
    assert not (ws / "out").exists()


def test_landmarks_beyond_the_engines_range_are_refused(ws, capsys):
    doc = json.loads((ws / "face.landmarks.json").read_text())
    code = next(iter(doc["landmarks"]))
    doc["landmarks"][code]["point"][0] = 1e300
    bad = ws / "bad.landmarks.json"
    bad.write_text(json.dumps(doc))
    line = one_error(capsys, ["validate", bad])
    assert f"$.landmarks.{code}.point[0]" in line and "limit" in line
    one_error(capsys, ["measure", "--mesh", ws / "face.obj", "--landmarks", bad])


@pytest.mark.parametrize("command", ["measure", "landmarks", "clone", "apply", "openings"])
def test_a_mesh_scaled_by_1e300_is_the_users_input(ws, capsys, command):
    face = read_obj(DATA / "mediapipe_canonical_face_model.obj")
    write_obj(ws / "huge.obj", TriMesh(face.vertices * 1e300, face.faces, "huge"))
    doc = json.loads((ws / "face.landmarks.json").read_text())
    (ws / "huge.landmarks.json").write_text(json.dumps(doc))
    mesh = ["--mesh", ws / "huge.obj", "--library", ws / "library.json"]
    argv = {
        "measure": ["measure", *mesh],  # was internal error (IndexError)
        "landmarks": ["landmarks", "--mesh", ws / "huge.obj", "--picks",
                      ws / "face.landmarks.json", "--no-detect", "--out", ws / "l.json"],
        "clone": ["clone", *mesh, "--out", ws / "out"],
        "apply": ["apply", *mesh, "--expression", "smile", "--out", ws / "a.obj"],
        "openings": ["openings", ws / "huge.obj", ws / "huge.landmarks.json", "--out",
                     ws / "o.obj"],
    }[command]  # fmt: skip
    assert "beyond the limit" in one_error(capsys, argv)


def test_openings_on_degenerate_faces_prints_one_line(ws, capsys):
    face = read_obj(DATA / "mediapipe_canonical_face_model.obj")
    degenerate = np.vstack([face.faces, np.repeat([[0, 0, 1], [2, 2, 2], [5, 6, 5]], 40, 0)])
    write_obj(ws / "degen.obj", TriMesh(face.vertices, degenerate, "degen"))
    shutil.copy(ws / "face.landmarks.json", ws / "degen.landmarks.json")
    status = main([str(a) for a in ["openings", ws / "degen.obj", ws / "degen.landmarks.json",
                                    "--out", ws / "o.obj"]])  # fmt: skip
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert status in (0, 2)
    assert len(err) <= 1 and not any("Warning" in line for line in err), err


def project_doc(ws, **target):
    lms = json.loads((ws / "face.landmarks.json").read_text())
    entry = {"name": "t", "mesh": "face.obj", "landmarks": lms, **target}
    return {
        "format": "expression-cloning/project",
        "version": 1,
        "base": {"name": "base", "mesh": "face.obj", "landmarks": lms},
        "targets": [entry],
        "library": json.loads((ws / "library.json").read_text()),
    }


def test_a_project_with_a_nan_proposal_confidence_does_not_load(ws, capsys):
    doc = project_doc(ws)
    lms = doc["targets"][0]["landmarks"]
    code = next(iter(lms["landmarks"]))
    proposal = lms["landmarks"].pop(code)
    doc["targets"][0]["proposals"] = {
        code: {"point": proposal["point"], "confidence": float("nan"), "source": "detected"}
    }
    path = ws / "p.project.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(DocumentError) as info:
        load_project(path)
    assert info.value.path == f"$.targets[0].proposals.{code}.confidence"
    assert "confidence" in one_error(capsys, ["validate", path])


def npz(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def test_a_project_with_nan_residual_points_does_not_load(ws):
    (ws / "p.residuals.npz").write_bytes(npz({
        "format": np.array(STORE_FORMAT), "count": np.array(1),
        "key_0": np.array("k"), "points_0": np.full((2, 3), np.nan),
        "vectors_0": np.zeros((2, 3)), "codes_0": np.array(["ex_r"]),
        "landmarks_0": np.zeros((1, 3)),
    }))  # fmt: skip
    doc = project_doc(ws)
    doc["residuals"] = {"file": "p.residuals.npz"}
    path = ws / "p.project.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(DocumentError) as info:
        load_project(path)
    assert info.value.path == "$.residuals.file" and "points_0" in info.value.problem


def test_a_residual_archive_announcing_gigabytes_is_not_inflated(ws):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("points_0.npy", bytes(1000))
    data = bytearray(buf.getvalue())
    central = data.rfind(b"PK\x01\x02")
    data[central + 24 : central + 28] = (3 << 30).to_bytes(4, "little")
    (ws / "bomb.npz").write_bytes(bytes(data))
    with pytest.raises(InputError, match="limit"):
        read_residuals(ws / "bomb.npz")


def test_documents_that_are_devices_pipes_or_too_deep_are_refused(ws, capsys):
    import os

    os.symlink("/dev/zero", ws / "zero.json")
    assert "device" in one_error(capsys, ["validate", ws / "zero.json"])
    os.mkfifo(ws / "pipe.json")
    assert "device or pipe" in one_error(capsys, ["validate", ws / "pipe.json"])
    (ws / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    assert "nested" in one_error(capsys, ["validate", ws / "deep.json"])
    doc = {"format": "expression-cloning/landmarks", "version": 1, "x": [[[[[[[[[]]]]]]]]]}
    for _ in range(70):
        doc["x"] = [doc["x"]]
    (ws / "deep2.json").write_text(json.dumps(doc))
    assert "levels deep" in one_error(capsys, ["validate", ws / "deep2.json"])
    _ = landmarks_to_dict  # the writer's counterpart, for readers of this test
