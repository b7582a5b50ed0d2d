"""``main.py landmarks``: detection, proposals from picks, one-line errors."""

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.mesh import TriMesh
from app.io.meshes import write_obj
from app.model.landmarks import LandmarkSet, load_landmarks, save_landmarks
from tests.conftest import landmark_points, make_character, read_obj, similarity

MESHES = Path(__file__).parents[1] / "data" / "meshes"


@pytest.fixture()
def moved_face(tmp_path):
    """The canonical face moved by a similarity, its landmarks and five picks on it."""
    face = read_obj(MESHES / "mediapipe_canonical_face_model.obj")
    moved = TriMesh(similarity(face.vertices), face.faces, "moved.obj")
    pts = {c: similarity(p[None])[0] for c, p in landmark_points(face).items()}
    truth = make_character(moved, pts, "moved").landmarks
    path = tmp_path / "moved.obj"
    write_obj(path, moved)
    picks = tmp_path / "picks.json"
    five = ("ex_r", "ex_l", "prn", "ch_r", "ch_l")
    save_landmarks(picks, LandmarkSet(points={c: truth[c] for c in five}), path.name)
    return path, picks, truth


def _from_picks(mesh, picks, *extra) -> int:
    """``landmarks`` of ``mesh`` from the ``picks`` alone (no detection); the exit code."""
    return main(["landmarks", "--mesh", str(mesh), "--picks", str(picks), "--no-detect", *extra])


def test_proposals_from_picks_without_detection(moved_face, tmp_path, capsys):
    mesh, picks, truth = moved_face
    out, report = tmp_path / "out.json", tmp_path / "report.json"
    code = _from_picks(mesh, picks, "--out", str(out), "--report", str(report))
    assert code == 0
    got = load_landmarks(out)
    assert len(got) >= 40
    iod = np.linalg.norm(truth["ex_r"].point - truth["ex_l"].point)
    for c in ("sn", "n", "gn", "ls", "en_r"):
        assert np.linalg.norm(got[c].point - truth[c].point) / iod < 0.05, c
    for c in ("ex_r", "prn"):  # picks are kept exactly
        assert got[c] == load_landmarks(picks)[c]
    doc = json.loads(report.read_text())
    assert doc["landmarks"]["ex_r"] == {"source": "picked", "confidence": 1.0}
    assert doc["landmarks"]["sn"]["source"] == "picks"
    assert f"landmarks -> {out}" in capsys.readouterr().out


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_detection_on_a_human_face(tmp_path, capsys):
    pytest.importorskip("mediapipe")
    out = tmp_path / "face.json"
    code = main(
        [
            "landmarks",
            "--mesh",
            str(MESHES / "mediapipe_canonical_face_model.obj"),
            "--out",
            str(out),
            "--min-confidence",
            "0.5",
        ]
    )
    assert code == 0
    captured = capsys.readouterr()
    assert "detected" in captured.err and "confidence" in captured.err
    got = load_landmarks(out)
    assert {"ex_r", "ex_l", "prn", "ch_r", "ch_l"} <= set(got)
    assert "left out below 0.5" in captured.out or len(got) >= 40


def test_not_detected_without_picks_is_a_one_line_error(tmp_path, capsys):
    pytest.importorskip("mediapipe")
    code = main(
        ["landmarks", "--mesh", str(MESHES / "suzanne.obj"), "--out", str(tmp_path / "x.json")]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: suzanne.obj: the face was not detected")
    assert not (tmp_path / "x.json").exists()


def test_bad_arguments_are_one_line_errors(moved_face, tmp_path, capsys):
    mesh, picks, _ = moved_face
    assert (
        main(["landmarks", "--mesh", str(mesh), "--no-detect", "--out", str(tmp_path / "x.json")])
        == 2
    )
    assert "place at least 4 landmarks" in capsys.readouterr().err
    assert (
        main(["landmarks", "--mesh", str(tmp_path / "nope.obj"), "--out", str(tmp_path / "x.json")])
        == 2
    )
    assert _from_picks(mesh, picks, "--min-confidence", "2", "--out", str(tmp_path / "x.json")) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 2 and all(ln.startswith("error: ") for ln in lines)
