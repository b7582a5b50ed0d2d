"""``clone`` over many targets: whole targets in the output folder, distinct names, a plan
checked before work, ``--keep-going``, plain progress in logs, ``--version``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.cli.clone import output_names
from app.core.mesh import TriMesh
from app.io.meshes import read_glb_targets, write_obj
from app.model.cloning import record_library
from app.model.landmarks import save_landmarks
from app.model.library import save_library

from .conftest import DATA as MESHES
from .conftest import landmark_points, make_character, read_obj, similarity, small_library_doc


def make_batch_workspace(root: Path) -> Path:
    """A recorded small library and two landmarked targets both named ``target.obj``
    (``one/`` moved in space, ``two/`` scaled differently), the files a studio would have."""
    from app.model.catalog import default_catalog
    from app.model.library import library_from_dict

    face = read_obj(MESHES / "mediapipe_canonical_face_model.obj")
    base = make_character(face, landmark_points(face), "base")
    lib, _ = record_library(library_from_dict(small_library_doc(), "t", default_catalog()), base)
    save_library(root / "library.json", lib)
    for sub, scale in (("one", 2.5), ("two", 1.7)):
        verts = similarity(face.vertices, scale=scale)
        target = TriMesh(verts, face.faces, "target.obj")
        (root / sub).mkdir(parents=True)
        write_obj(root / sub / "target.obj", target)
        pts = {c: similarity(p, scale=scale) for c, p in landmark_points(face).items()}
        char = make_character(target, pts, "target")
        save_landmarks(root / sub / "target.landmarks.json", char.landmarks, "target.obj")
    return root


@pytest.fixture()
def batch(tmp_path):
    return make_batch_workspace(tmp_path / "ws")


def _clone(ws: Path, out: Path, *extra: str, meshes=None, name="folder") -> int:
    """``clone`` of the workspace's two targets (``--name folder``: both are target.obj)."""
    meshes = meshes or [str(ws / "one" / "target.obj"), str(ws / "two" / "target.obj")]
    args = ["clone", "--library", str(ws / "library.json"), "--mesh", *meshes, "--name", name]
    return main([*args, "--out", str(out), *extra])


def test_two_targets_of_one_stem_are_refused_before_anything_is_written(batch, tmp_path, capsys):
    out = tmp_path / "out"
    assert _clone(batch, out, name="stem") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "two/target.obj: its outputs would be named 'target'" in err[0]
    assert "--name folder" in err[0]
    assert not out.exists()


def test_output_names_by_stem_or_folder_and_clashes_ignoring_case():
    from app.core.errors import InputError

    assert output_names(["a/suzanne.obj", "b/cat.obj"]) == ["suzanne", "cat"]
    assert output_names(["a/suzanne.obj", "b/suzanne.obj"], "folder") == [
        "a_suzanne",
        "b_suzanne",
    ]
    with pytest.raises(InputError, match="like those of x/a/Head.obj"):
        output_names(["x/a/Head.obj", "x/b/head.obj"])  # one name on Windows and macOS
    with pytest.raises(InputError, match="rename one"):
        output_names(["d/head.obj", "d/head.ply"], "folder")


def test_name_folder_gives_each_target_its_folder_s_name(batch, tmp_path, capsys):
    out = tmp_path / "out"
    assert _clone(batch, out, "--name", "folder") == 0
    out_text, err = capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == [
        "clone_report.json",
        "one_target.glb",
        "two_target.glb",
    ]
    (n1, one), (n2, two) = (read_glb_targets(out / f"{n}_target.glb") for n in ("one", "two"))
    assert [n for n, _ in one] == [n for n, _ in two] == ["smile", "jaw_open", "brow_up_r"]
    assert not np.allclose(n1.vertices, n2.vertices)  # each target's own mesh and clone
    assert np.abs(one[0][1] - n1.vertices).max() > 0.05
    report = json.loads((out / "clone_report.json").read_text())
    assert [(t["target"], t["files"]) for t in report["targets"]] == [
        ("one_target", ["one_target.glb"]),
        ("two_target", ["two_target.glb"]),
    ]
    # each expression's status line starts with the report's verdict
    words = [ln.split()[:3] for ln in out_text.splitlines() if "measures," in ln]
    assert words == [
        [e["verdict"], t["target"], e["expression"]]
        for t in report["targets"]
        for e in t["expressions"]
    ]
    # plain progress lines, no carriage returns, in what is not a terminal
    assert "\r" not in err
    assert "[1/2] one_target: 3 expressions ->" in err and "[2/2] two_target" in err


def test_a_target_without_landmarks_is_reported_before_any_work(batch, tmp_path, capsys):
    (batch / "two" / "target.landmarks.json").unlink()
    out = tmp_path / "out"
    assert _clone(batch, out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "two/target.obj: no landmark file" in err[0]
    assert not out.exists()  # nothing written, not even the folder


def test_the_same_target_twice_is_refused(batch, tmp_path, capsys):
    mesh = str(batch / "one" / "target.obj")
    assert _clone(batch, tmp_path / "out", meshes=[mesh, mesh]) == 2
    assert "given twice" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def _break_first_target(ws: Path) -> None:
    # A mesh that reads but does not fit its landmarks: found only when its job runs.
    (ws / "one" / "target.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")


def test_keep_going_clones_the_rest_and_ends_with_a_summary(batch, tmp_path, capsys):
    _break_first_target(batch)
    out = tmp_path / "out"
    assert _clone(batch, out, "--keep-going") == 2
    err = capsys.readouterr().err
    assert "cloned 1 of 2 targets; 1 failed:" in err
    assert "[1/2] one_target: failed: " in err and "[2/2] two_target: 3 expressions" in err
    assert "one/target.landmarks.json" in err.split("failed:")[1]
    assert sorted(p.name for p in out.iterdir()) == ["clone_report.json", "two_target.glb"]
    report = json.loads((out / "clone_report.json").read_text())
    assert [t["target"] for t in report["targets"]] == ["two_target"]


def test_without_keep_going_the_first_failure_stops_in_one_line(batch, tmp_path, capsys):
    _break_first_target(batch)
    out = tmp_path / "out"
    assert _clone(batch, out) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("error: ")
    assert "one/target.landmarks.json" in err[0] and "0 of 2 targets written" in err[0]
    assert not out.exists()  # nothing left behind: no staging folder, not even --out


def test_a_new_run_replaces_a_target_s_files_from_an_older_run(batch, tmp_path):
    out = tmp_path / "out"
    assert _clone(batch, out, "--obj", "-q") == 0
    assert (out / "one_target_smile.obj").exists()
    one = [str(batch / "one" / "target.obj")]
    assert _clone(batch, out, "-q", meshes=one) == 0
    names = sorted(p.name for p in out.iterdir())
    # one_target's OBJs came from the older run and this one wrote none: removed;
    # two_target's files stay, with their entry
    assert [n for n in names if n.startswith("one_")] == ["one_target.glb"]
    assert len([n for n in names if n.startswith("two_target_")]) == 3
    report = json.loads((out / "clone_report.json").read_text())
    by = {t["target"]: t["files"] for t in report["targets"]}
    assert by["one_target"] == ["one_target.glb"]
    assert set(by["two_target"]) == {n for n in names if n.startswith("two_")}


def test_a_second_run_into_a_folder_in_use_is_refused(batch, tmp_path, capsys):
    from app.io.staging import folder_lock

    out = tmp_path / "out"
    with folder_lock(out):
        assert _clone(batch, out) == 2
    assert "another run is writing into this folder" in capsys.readouterr().err
    assert not out.exists()  # the holder made it and, writing nothing, removed it


def test_version(capsys):
    from app import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"expression-cloning {__version__}"
    pyproject = (Path(__file__).resolve().parent.parent / "pyproject.toml").read_text()
    assert f'version = "{__version__}"' in pyproject


# -- parallel: the same bytes -------------------------------------------------------------

BUNDLED = Path(__file__).resolve().parent.parent / "resources" / "models"


def _outputs(folder: Path) -> dict[str, bytes]:
    """Every output's bytes; the report without its timings (the only thing that differs)."""
    files = {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}
    report = json.loads(files.pop("clone_report.json"))
    for t in report["targets"]:
        for e in t["expressions"]:
            e.pop("solve_seconds")
    files["clone_report.json"] = json.dumps(report, sort_keys=True).encode()
    return files


@pytest.fixture(scope="module")
def serial_bundled(tmp_path_factory):
    """Two bundled characters cloned in this process (two expressions, OBJ too)."""
    out = tmp_path_factory.mktemp("serial") / "out"
    assert main(_bundled_args(out)) == 0
    return out


def _bundled_args(out: Path, *extra: str) -> list[str]:
    meshes = [str(BUNDLED / "suzanne.obj"), str(BUNDLED / "lee_perry_smith.obj")]
    return ["clone", "--mesh", *meshes, "--expression", "smile", "jaw_open", "--obj", "-q"] + [
        "--out",
        str(out),
        *extra,
    ]


def test_jobs_2_writes_the_serial_run_s_bytes(serial_bundled, tmp_path):
    out = tmp_path / "out"
    assert main(_bundled_args(out, "--jobs", "2")) == 0
    serial, parallel = _outputs(serial_bundled), _outputs(out)
    assert (
        sorted(serial)
        == sorted(parallel)
        == [
            "clone_report.json",
            "lee_perry_smith.glb",
            "lee_perry_smith_jaw_open.obj",
            "lee_perry_smith_smile.obj",
            "suzanne.glb",
            "suzanne_jaw_open.obj",
            "suzanne_smile.obj",
        ]
    )
    assert [n for n in serial if serial[n] != parallel[n]] == []


def test_a_dask_cluster_writes_the_serial_run_s_bytes_when_a_worker_dies(serial_bundled, tmp_path):
    """``--scheduler`` on a 2-worker LocalCluster: the worker running a target is killed
    (SIGKILL) mid-task; Dask runs the task again on a worker that lives, and the folder is
    the serial run's, byte for byte, with nothing of the lost attempt left."""
    import os
    import signal
    import threading

    import distributed

    out = tmp_path / "out"
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        pids = client.run(os.getpid)
        rc = []
        run = threading.Thread(
            target=lambda: rc.append(
                main(_bundled_args(out, "--scheduler", cluster.scheduler_address))
            )
        )
        run.start()
        killed = None
        deadline = time.monotonic() + 60
        while killed is None and run.is_alive() and time.monotonic() < deadline:
            busy = [a for a, keys in client.processing().items() if keys]
            if busy:
                killed = busy[0]
                os.kill(pids[killed], signal.SIGKILL)
            time.sleep(0.05)
        run.join(120)
        assert killed not in client.scheduler_info()["workers"]  # it did die
    assert killed is not None, "no task was seen running"
    assert rc == [0]
    assert _outputs(out) == _outputs(serial_bundled)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_an_unreachable_scheduler_is_one_line(batch, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("app.cli.clone.CONNECT_TIMEOUT", "1s")
    assert _clone(batch, tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scheduler tcp://127.0.0.1:9: cannot reach it" in err[0]


def test_on_a_terminal_one_bar_counts_every_expression(batch, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("app.cli.common._is_terminal", lambda _stream: True)
    assert _clone(batch, tmp_path / "out") == 0
    err = capsys.readouterr().err
    assert "\r" in err and "cloning:" in err  # the bar is drawn
    assert "6/6" in err  # one bar over both targets' 3 expressions
    assert "[2/2] two_target" in err
