"""Exports from the command line keep the target's file: vertex order and count (unused
vertices said in one line, dropped only when asked), UVs, and a USD beside the GLB."""

from __future__ import annotations

import numpy as np

from app.cli import main
from app.core.mesh import TriMesh
from app.core.surface import fan_attributes
from app.io.meshes import read_glb_targets, read_mesh, write_obj
from app.model.landmarks import load_landmarks, save_landmarks

from .test_cli import workspace  # noqa: F401  (the fixture)


def _with_uvs_and_a_loose_vertex(ws):
    """The workspace's target with a UV per corner and one vertex no face uses, at the end."""
    mesh = read_mesh(ws / "target.obj")
    conn = mesh.faces.reshape(-1)
    uv = np.stack([np.arange(len(conn)) % 7 / 7.0, np.arange(len(conn)) % 5 / 5.0], axis=1)
    attrs = fan_attributes(
        conn, np.arange(0, len(conn) + 1, 3), uv=uv, uv_index=np.arange(len(conn))
    )
    loose = np.vstack([mesh.vertices, [[9.0, 9.0, 9.0]]])
    write_obj(ws / "target.obj", TriMesh(loose, mesh.faces, "target.obj", attrs))
    lms = load_landmarks(ws / "target.landmarks.json")
    save_landmarks(ws / "target.landmarks.json", lms, "target.obj", read_mesh(ws / "target.obj"))
    return read_mesh(ws / "target.obj")


def _clone(ws, out, *extra):
    return main(["clone", "--library", str(ws / "library.json"), "--mesh", str(ws / "target.obj"),
                 "--out", str(out), *extra])  # fmt: skip


def test_clone_keeps_unused_vertices_says_so_and_writes_usd(workspace, capsys):  # noqa: F811
    mesh = _with_uvs_and_a_loose_vertex(workspace)
    assert _clone(workspace, workspace / "out", "--usd") == 0
    err = capsys.readouterr().err
    notes = [line for line in err.splitlines() if "on no face" in line]
    assert len(notes) == 1 and "1 of" in notes[0] and "--drop-unused-vertices" in notes[0]
    neutral, targets = read_glb_targets(workspace / "out" / "target.glb")
    assert neutral.n_vertices == mesh.n_vertices  # the loose vertex is still there, last
    np.testing.assert_allclose(neutral.vertices, mesh.vertices, atol=1e-4)
    a, b = neutral.attributes, mesh.attributes
    np.testing.assert_allclose(
        a.corner_uv()[a.triangle_corners], b.corner_uv()[b.triangle_corners], atol=1e-6
    )
    from app.io.usd import read_usd_shapes

    points, _, _, uv, shapes = read_usd_shapes(workspace / "out" / "target.usda")
    assert len(points) == mesh.n_vertices and uv.shape == (len(b.corner_vertex), 2)
    assert [s[0] for s in shapes] == [name for name, _ in targets]


def test_clone_drops_unused_vertices_when_asked(workspace, capsys):  # noqa: F811
    mesh = _with_uvs_and_a_loose_vertex(workspace)
    assert _clone(workspace, workspace / "out", "--drop-unused-vertices", "--obj") == 0
    assert "on no face" not in capsys.readouterr().err
    neutral, _ = read_glb_targets(workspace / "out" / "target.glb")
    assert neutral.n_vertices == mesh.n_vertices - 1
    obj = read_mesh(workspace / "out" / "target_smile.obj")
    assert obj.n_vertices == mesh.n_vertices - 1 and obj.attributes.has_uv


def test_landmarks_of_another_mesh_are_one_line_and_exit_2(workspace, capsys):  # noqa: F811
    _with_uvs_and_a_loose_vertex(workspace)
    mesh = read_mesh(workspace / "target.obj")
    write_obj(workspace / "target.obj", mesh.without_unused())  # the file changed since
    assert _clone(workspace, workspace / "out") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "target.landmarks.json" in err[0] and "vertices" in err[0]
