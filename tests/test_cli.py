"""The command line as a technical artist runs it: files in, files out, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.mesh import TriMesh
from app.io.meshes import read_glb_targets, read_mesh, write_obj
from app.model.cloning import record_library
from app.model.landmarks import save_landmarks
from app.model.library import save_library

from .conftest import DATA as MESHES
from .conftest import (
    landmark_points,
    make_character,
    read_obj,
    similarity,
    small_library_doc,
)

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture()
def workspace(tmp_path):
    """A recorded library, and a landmarked target of another topology and pose."""
    from app.model.catalog import default_catalog
    from app.model.library import library_from_dict

    face = read_obj(MESHES / "mediapipe_canonical_face_model.obj")
    base = make_character(face, landmark_points(face), "base")
    lib, _ = record_library(library_from_dict(small_library_doc(), "t", default_catalog()), base)
    save_library(tmp_path / "library.json", lib)
    # Another topology: drop the face's vertex order by reversing it, and move it in space.
    order = np.arange(face.n_vertices)[::-1]
    inverse = np.argsort(order)
    verts = similarity(face.vertices[order])
    target = TriMesh(verts, inverse[face.faces], "target.obj")
    write_obj(tmp_path / "target.obj", target)
    pts = {c: similarity(p) for c, p in landmark_points(face).items()}
    char = make_character(target, pts, "target")
    save_landmarks(tmp_path / "target.landmarks.json", char.landmarks, "target.obj")
    return tmp_path


def test_clone_writes_glb_with_named_morph_targets_and_report(workspace, capsys):
    out = workspace / "out"
    rc = main(
        [
            "clone",
            "--library",
            str(workspace / "library.json"),
            "--mesh",
            str(workspace / "target.obj"),
            "--out",
            str(out),
            "--obj",
            "-q",
        ]
    )
    assert rc == 0
    neutral, targets = read_glb_targets(out / "target.glb")
    assert [name for name, _ in targets] == ["smile", "jaw_open", "brow_up_r"]
    mesh = read_mesh(workspace / "target.obj")
    np.testing.assert_allclose(neutral.vertices, mesh.vertices, atol=1e-5 * 30)
    # Each morph target is a real expression: it moves vertices.
    for _, pos in targets:
        assert np.abs(pos - neutral.vertices).max() > 0.05
    obj = read_mesh(out / "target_smile.obj")
    assert obj.n_vertices == mesh.n_vertices
    report = json.loads((out / "clone_report.json").read_text())
    exprs = report["targets"][0]["expressions"]
    assert [e["expression"] for e in exprs] == ["smile", "jaw_open", "brow_up_r"]
    smile = exprs[0]
    assert smile["ok"] and all(abs(m["error"]) < 1e-6 for m in smile["measures"])
    assert smile["verdict"] == "reads" and smile["reasons"] == []


def test_clone_prints_each_expression_s_verdict(workspace, capsys):
    rc = main(
        [
            "clone",
            "--library",
            str(workspace / "library.json"),
            "--mesh",
            str(workspace / "target.obj"),
            "--out",
            str(workspace / "out"),
            "--no-glb",
        ]
    )
    assert rc == 0
    lines = [ln.split() for ln in capsys.readouterr().out.splitlines() if "measures," in ln]
    assert [(ln[0], ln[2]) for ln in lines] == [
        ("reads", "smile"),
        ("reads", "jaw_open"),
        ("reads", "brow_up_r"),
    ]


def test_apply_intensity_and_measure(workspace, capsys):
    lib = str(workspace / "library.json")
    mesh = str(workspace / "target.obj")

    def apply_smile(out, *extra):
        return main(
            ["apply", "--library", lib, "--mesh", mesh, "--expression", "smile", *extra]
            + ["--out", str(workspace / out), "-q"]
        )

    assert apply_smile("half.obj", "--intensity", "0.5") == 0
    assert apply_smile("full.obj") == 0
    neutral = read_mesh(mesh).vertices
    half = read_mesh(workspace / "half.obj").vertices - neutral
    full = read_mesh(workspace / "full.obj").vertices - neutral
    assert 0.3 < np.abs(half).max() / np.abs(full).max() < 0.7
    capsys.readouterr()
    assert main(["measure", "--library", lib, "--mesh", mesh, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["measures"]["mouth_width"] > 0
    assert "corner_level" in doc["measures"]


# apply onto the workspace's target with its library ({ws} is the workspace folder)
_APPLY_SMALL = ["apply", "--mesh", "{ws}/target.obj", "--library", "{ws}/library.json"]


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["clone", "--mesh", "missing.obj", "--library", "{ws}/library.json"], "missing.obj"),
        (
            [*_APPLY_SMALL, "--expression", "nope", "--out", "{ws}/x.obj"],
            "no expression named 'nope'",
        ),
        (
            [*_APPLY_SMALL, "--expression", "smile", "--out", "{ws}/x.txt"],
            ".obj, .ply, .glb, .usda, .usdc or .usd",
        ),
        (
            ["measure", "--mesh", "{ws}/target.obj", "--library", "{ws}/broken.json"],
            "broken.json: $.expressions[0].zones[0].radius.factor",
        ),
        (["validate", "{ws}/broken.json"], "broken.json: $.expressions[0].zones[0].radius.factor"),
        (
            [
                "measure",
                "--mesh",
                "{ws}/target.obj",
                "--landmarks",
                "{ws}/nolm.json",
                "--library",
                "{ws}/library.json",
            ],
            "nolm.json",
        ),
    ],
)
def test_errors_are_one_line_with_exit_2(workspace, capsys, argv, needle):
    doc = small_library_doc()
    doc["expressions"][0]["zones"][0]["radius"]["factor"] = -0.4
    (workspace / "broken.json").write_text(json.dumps(doc))
    args = [a.format(ws=workspace) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_main_py_help_and_no_display_message():
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)}
    r = subprocess.run(
        [sys.executable, str(ROOT / "main.py"), "clone", "--help"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert r.returncode == 0 and "morph target" in r.stdout
    r = subprocess.run(
        [sys.executable, str(ROOT / "main.py")], capture_output=True, text=True, env=env, timeout=60
    )
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert "no display" in r.stderr and "clone" in r.stderr


def test_the_command_list_is_the_one_source_of_the_subcommands(capsys):
    """``--help`` lists exactly the commands of ``app.cli.COMMANDS``, in their order, and
    each is parsed to the ``run`` of its entry."""
    import argparse
    import re

    from app.cli import COMMANDS, build_parser

    names = [c.name for c in COMMANDS]
    assert names == [
        "clone",
        "apply",
        "measure",
        "record",
        "render",
        "validate",
        "capture",
        "landmarks",
        "openings",
        "perform",
        "ui",
    ]
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    listed = re.findall(r"^    (\S+)", capsys.readouterr().out, re.MULTILINE)
    assert listed == names
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == names
    for c in COMMANDS:
        assert sub.choices[c.name].get_default("func") is c.run


def test_main_py_project_opens_the_project_not_invalid_choice(tmp_path):
    from app.cli import _with_ui_for_a_project

    project = tmp_path / "face.json"
    project.write_text("{}")
    assert _with_ui_for_a_project([str(project)]) == ["ui", str(project)]
    assert _with_ui_for_a_project(["--debug", "new.json"]) == ["--debug", "ui", "new.json"]
    assert _with_ui_for_a_project(["clone", "--out", "x"]) == ["clone", "--out", "x"]
    assert _with_ui_for_a_project(["nonsense"]) == ["nonsense"]  # argparse says why
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)}
    r = subprocess.run(
        [sys.executable, str(ROOT / "main.py"), str(project)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert "invalid choice" not in r.stderr
    assert r.returncode == 2 and "cannot open the application window" in r.stderr
