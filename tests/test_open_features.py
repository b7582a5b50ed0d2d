"""The shipped targets are reproducible from their closed originals (tools/open_features.py).

Runs the commands of `resources/models/README.md` ("Openings") into a temporary folder and
compares the mesh and the landmarks with the shipped files; checks what each step promised.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "resources" / "models"
SOURCE = MODELS / "source"

COMMANDS = {
    "cat_head": ["--subdivide", "1", "--eye-angle", "30", "--lower-angle", "8"],
    "suzanne": ["--cut", "mouth"],
    "lee_perry_smith": [
        "--pockets",
        "eye",
        "mouth",
        "--cut",
        "--eye-angle",
        "25",
        "--lower-angle",
        "6",
    ],
}


def _tool():
    spec = importlib.util.spec_from_file_location(
        "open_features", ROOT / "tools" / "open_features.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_shipped_target_is_rebuilt_from_its_closed_original(name, tmp_path, capsys):
    out = tmp_path / f"{name}.obj"
    code = _tool().main(
        [
            str(SOURCE / f"{name}_closed.obj"),
            str(SOURCE / f"{name}_closed.landmarks.json"),
            "--out",
            str(out),
            *COMMANDS[name],
        ]
    )
    assert code == 0
    assert out.read_text() == (MODELS / f"{name}.obj").read_text()
    built = json.loads(out.with_name(f"{name}.landmarks.json").read_text())
    shipped = json.loads((MODELS / f"{name}.landmarks.json").read_text())
    assert built.keys() == shipped.keys()
    b, s = built["landmarks"], shipped["landmarks"]
    assert b.keys() == s.keys()
    for code_ in b:
        assert b[code_]["triangle"] == s[code_]["triangle"], code_
        np.testing.assert_allclose(b[code_]["point"], s[code_]["point"], atol=1e-9)


def test_cut_keeps_the_hand_placed_landmarks_where_they_were():
    """Cutting moves the lip landmark it puts on the slit (sto); the others stay within a
    hundredth of the inter-ocular distance (the mouth corners sit on triangles whose
    vertices are snapped onto the smooth cut curve)."""
    from app.io.meshes import read_mesh
    from app.model import openings as tool
    from app.model.character import Character
    from app.model.landmarks import load_landmarks, reproject

    mesh = read_mesh(SOURCE / "suzanne_closed.obj")
    lms = load_landmarks(SOURCE / "suzanne_closed.landmarks.json")
    char = Character(mesh, lms, "suzanne")
    cut, paths, middles = tool.cut_features(mesh, char, ["mouth"], 2.0)
    assert len(cut.faces) == len(mesh.faces)
    after = tool.put_lid_landmarks(cut, reproject(cut, lms), middles)
    iod = char.frame.scale
    moved = {c: float(np.linalg.norm(after[c].point - lms[c].point)) / iod for c in lms}
    assert max(d for c, d in moved.items() if c != "sto") < 0.01, moved
    assert sum(d > 1e-9 for d in moved.values()) <= 3  # sto and the two corners at most
    upper, lower = middles["mouth"]
    assert np.array_equal(cut.vertices[upper], cut.vertices[lower]) and upper != lower


def test_openings_command_writes_the_opened_mesh_and_its_landmarks(tmp_path, capsys):
    from app.cli import main
    from app.io.meshes import read_mesh
    from app.model.landmarks import load_landmarks

    out = tmp_path / "suz.obj"
    assert (
        main(
            [
                "openings",
                str(SOURCE / "suzanne_closed.obj"),
                str(SOURCE / "suzanne_closed.landmarks.json"),
                "--out",
                str(out),
                "--cut",
                "mouth",
            ]
        )
        == 0
    )
    assert "mouth: cut along" in capsys.readouterr().out
    mesh = read_mesh(out)
    lms = load_landmarks(out.with_name("suz.landmarks.json"), mesh=mesh)
    # The same geometry as the shipped Suzanne (the file names its own mesh in its header).
    assert np.array_equal(mesh.vertices, read_mesh(MODELS / "suzanne.obj").vertices)
    assert lms.mesh_name == "suz.obj"


def test_openings_command_names_the_missing_landmarks(tmp_path, capsys):
    from app.cli import main

    doc = json.loads((SOURCE / "suzanne_closed.landmarks.json").read_text())
    for code in ("sto", "ps_r"):
        del doc["landmarks"][code]
    bad = tmp_path / "bad.landmarks.json"
    bad.write_text(json.dumps(doc))
    assert (
        main(
            [
                "openings",
                str(SOURCE / "suzanne_closed.obj"),
                str(bad),
                "--out",
                str(tmp_path / "x.obj"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "ps_r" in err and "sto" in err and "Traceback" not in err
    assert not (tmp_path / "x.obj").exists()


def test_a_coarse_mesh_is_subdivided_before_its_openings_are_cut():
    """Spot (829 vertices) landmarked as a new user would (benchmarks/new_characters.py):
    its eye slits span fewer vertices than a cut needs, so the cure subdivides first
    (it failed with "a cut needs a path of at least three vertices" before)."""
    import sys

    sys.path.insert(0, str(ROOT))
    from benchmarks.new_characters import DATA, landmark_as_new_user

    doc = json.loads((DATA / "picks.json").read_text())
    char, steps = landmark_as_new_user("spot", doc["characters"]["spot"])
    assert steps["subdivisions"] >= 1
    assert "subdivided" in steps["cure"]
    assert char.mesh.n_vertices > 829 * 3
    assert not any("closed" in f for f in steps["after_cure"])
