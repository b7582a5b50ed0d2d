"""A performance added to a written GLB as a morph-weight animation, read back by the spec."""

import numpy as np
import pytest

from app.core.errors import InputError
from app.core.mesh import TriMesh
from app.io.animation import add_weights_animation, animate_glb_file
from app.io.meshes import read_glb_targets, write_glb
from tests.io.helpers import grid_mesh
from tests.io.test_gltf import parse_glb


def _accessor(doc, blob, i):
    acc = doc["accessors"][i]
    view = doc["bufferViews"][acc["bufferView"]]
    assert acc["componentType"] == 5126 and view["byteOffset"] % 4 == 0
    start = view["byteOffset"] + acc.get("byteOffset", 0)
    width = {"SCALAR": 1, "VEC3": 3}[acc["type"]]
    return np.frombuffer(blob, np.float32, acc["count"] * width, start)


@pytest.fixture()
def glb(tmp_path):
    v, f = grid_mesh()
    mesh = TriMesh(v, f, "grid")
    targets = [(n, v + (k + 1) * 0.1) for k, n in enumerate(("jawOpen", "smile", "blink"))]
    path = tmp_path / "m.glb"
    write_glb(path, mesh, targets)
    return path


@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP"])
def test_the_track_becomes_one_weights_channel_of_every_target(glb, interpolation):
    times = np.array([0.0, 1 / 30, 2 / 30, 3 / 30])
    w = np.array([[0.0, 1.0], [0.5, 0.5], [1.0, 0.0], [0.25, 0.75]])
    data = add_weights_animation(
        glb.read_bytes(), ["blink", "jawOpen"], times, w, interpolation, "take", fps=30
    )
    doc, blob = parse_glb(data)
    assert doc["buffers"][0]["byteLength"] == len(blob)
    (anim,) = doc["animations"]
    assert anim["name"] == "take" and anim["extras"] == {"fps": 30.0}
    (ch,) = anim["channels"]
    assert ch["target"] == {"node": 0, "path": "weights"}
    sampler = anim["samplers"][ch["sampler"]]
    assert sampler["interpolation"] == interpolation
    t = _accessor(doc, blob, sampler["input"])
    np.testing.assert_allclose(t, times, atol=1e-7)
    assert doc["accessors"][sampler["input"]]["min"] == [0.0]
    assert doc["accessors"][sampler["input"]]["max"] == pytest.approx([0.1])
    out = _accessor(doc, blob, sampler["output"]).reshape(4, 3)  # all 3 targets per key
    np.testing.assert_allclose(out[:, 0], w[:, 1])  # jawOpen
    np.testing.assert_allclose(out[:, 1], 0.0)  # smile: not in the track
    np.testing.assert_allclose(out[:, 2], w[:, 0])  # blink
    # the writer's mesh and targets are untouched
    mesh, targets = read_glb_targets(glb)
    glb.write_bytes(data)
    mesh2, targets2 = read_glb_targets(glb)
    np.testing.assert_array_equal(mesh.vertices, mesh2.vertices)
    assert [n for n, _ in targets] == [n for n, _ in targets2]
    for (_, a), (_, b) in zip(targets, targets2, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_file_is_rewritten_in_place(glb):
    animate_glb_file(glb, ["smile"], np.array([0.0, 0.5]), np.array([[0.0], [1.0]]))
    doc, _ = parse_glb(glb.read_bytes())
    assert len(doc["animations"]) == 1


@pytest.mark.parametrize(
    ("names", "times", "weights", "needle"),
    [
        (["nope"], [0.0, 1.0], [[0.0], [1.0]], "no morph target named nope"),
        (["smile"], [0.0, 0.0], [[0.0], [1.0]], "strictly increasing"),
        (["smile"], [0.0, 1.0], [[0.0], [np.nan]], "finite"),
        (["smile"], [0.0, 1.0], [[0.0, 1.0], [1.0, 0.0]], "weights must be"),
    ],
)
def test_bad_tracks_are_refused_in_one_line(glb, names, times, weights, needle):
    with pytest.raises(InputError, match=needle):
        add_weights_animation(glb.read_bytes(), names, np.array(times), np.array(weights))
