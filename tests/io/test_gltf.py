"""glTF/GLB: the blendshape writer checked by an independent reader, and scene reading."""

import base64
import json
import shutil
import struct

import numpy as np
import pytest

from app.core.errors import MeshError
from app.core.mesh import TriMesh
from app.io.meshes import read_glb_targets, read_mesh, write_glb
from tests.io.helpers import DATA, components, expect_mesh_error, grid_mesh, triangle_set

# ------------------------------------------------------------ independent GLB reading


def parse_glb(data: bytes) -> tuple[dict, bytes]:
    """GLB container by the spec: 12-byte header, JSON chunk, BIN chunk (all 4-byte aligned)."""
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    json_length, json_type = struct.unpack_from("<I4s", data, 12)
    assert json_type == b"JSON" and json_length % 4 == 0
    doc = json.loads(data[20 : 20 + json_length])
    at = 20 + json_length
    bin_length, bin_type = struct.unpack_from("<I4s", data, at)
    assert bin_type == b"BIN\0" and bin_length % 4 == 0 and (at + 8) % 4 == 0
    assert at + 8 + bin_length == len(data)
    return doc, data[at + 8 : at + 8 + bin_length]


def read_accessor(doc: dict, blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    dtype = {5126: "<f4", 5125: "<u4"}[acc["componentType"]]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[acc["type"]]
    if "bufferView" not in acc:  # sparse over zeros (morph targets that move few vertices)
        out = np.zeros((acc["count"], width), dtype=dtype)
        sparse = acc.get("sparse")
        if sparse:
            n = sparse["count"]
            ind = sparse["indices"]
            ind_dtype = {5121: "<u1", 5123: "<u2", 5125: "<u4"}[ind["componentType"]]
            iv = doc["bufferViews"][ind["bufferView"]]
            where = np.frombuffer(blob, ind_dtype, n, iv.get("byteOffset", 0))
            assert (np.diff(where.astype(np.int64)) > 0).all()  # strictly increasing
            vv = doc["bufferViews"][sparse["values"]["bufferView"]]
            values = np.frombuffer(blob, dtype, n * width, vv.get("byteOffset", 0))
            out[where] = values.reshape(n, width)
        return out
    view = doc["bufferViews"][acc["bufferView"]]
    assert view.get("byteStride", 4 * width) == 4 * width  # tightly packed
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    assert start % 4 == 0
    assert acc["count"] * width * 4 <= view["byteLength"]
    flat = np.frombuffer(blob, dtype=dtype, count=acc["count"] * width, offset=start)
    return flat.reshape(acc["count"], width)


def reference_normals(vertices, faces):
    """Area-weighted vertex normals, one face at a time."""
    sums = np.zeros_like(vertices)
    for a, b, c in faces:
        n = np.cross(vertices[b] - vertices[a], vertices[c] - vertices[a])  # |n| = 2 * area
        sums[[a, b, c]] += n
    return sums / np.linalg.norm(sums, axis=1, keepdims=True)


@pytest.fixture
def blendshapes():
    vertices, faces = grid_mesh(6, 5, seed=7)
    neutral = TriMesh(vertices, faces, "face.obj")
    rng = np.random.default_rng(1)
    smile = vertices + rng.normal(scale=0.01, size=vertices.shape)
    blink = vertices.copy()
    blink[:4] += [0.0, 0.0, -0.25]  # only four vertices move: the rest must be exactly zero
    jaw = vertices + [0.0, -0.5, 0.125]
    return neutral, [("smile", smile), ("eyeBlink_L", blink), ("jawOpen", jaw)]


def test_glb_written_as_glTF_requires(tmp_path, blendshapes):
    neutral, targets = blendshapes
    path = tmp_path / "out" / "face.glb"
    write_glb(path, neutral, targets)
    doc, blob = parse_glb(path.read_bytes())
    names = [name for name, _ in targets]

    assert doc["asset"]["version"] == "2.0"
    assert doc["scenes"][doc["scene"]]["nodes"] == [0] and doc["nodes"][0]["mesh"] == 0
    (mesh,) = doc["meshes"]
    (primitive,) = mesh["primitives"]
    assert mesh["extras"]["targetNames"] == names  # Blender / three.js shape-key names
    assert primitive["extras"]["targetNames"] == names
    assert mesh["weights"] == [0, 0, 0]
    assert primitive.get("mode", 4) == 4

    position = doc["accessors"][primitive["attributes"]["POSITION"]]
    assert position["componentType"] == 5126 and position["type"] == "VEC3"
    stored = read_accessor(doc, blob, primitive["attributes"]["POSITION"])
    np.testing.assert_array_equal(stored, neutral.vertices.astype(np.float32))
    assert position["min"] == stored.min(axis=0).tolist()
    assert position["max"] == stored.max(axis=0).tolist()

    normals = read_accessor(doc, blob, primitive["attributes"]["NORMAL"]).astype(float)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(
        normals, reference_normals(neutral.vertices, neutral.faces), atol=1e-6
    )

    assert doc["accessors"][primitive["indices"]]["componentType"] == 5125  # uint32
    indices = read_accessor(doc, blob, primitive["indices"]).reshape(-1, 3)
    np.testing.assert_array_equal(indices, neutral.faces)

    assert len(primitive["targets"]) == 3
    for (name, positions), target in zip(targets, primitive["targets"], strict=True):
        assert set(target) == {"POSITION"}  # no normal deltas
        accessor = doc["accessors"][target["POSITION"]]
        delta = read_accessor(doc, blob, target["POSITION"])
        assert delta.dtype == np.float32
        expected = positions - neutral.vertices
        np.testing.assert_allclose(delta, expected, rtol=1e-6, atol=1e-7, err_msg=name)
        assert accessor["min"] == delta.min(axis=0).tolist()  # required for POSITION
        assert accessor["max"] == delta.max(axis=0).tolist()
    blink_delta = read_accessor(doc, blob, primitive["targets"][1]["POSITION"])
    assert np.count_nonzero(blink_delta[4:]) == 0  # unmoved vertices: exactly zero


def test_glb_is_read_by_trimesh_too(tmp_path, blendshapes):
    import trimesh

    neutral, targets = blendshapes
    write_glb(tmp_path / "face.glb", neutral, targets)
    loaded = trimesh.load(tmp_path / "face.glb", force="mesh", process=False)
    np.testing.assert_allclose(loaded.vertices, neutral.vertices, atol=1e-6)
    np.testing.assert_array_equal(loaded.faces, neutral.faces)


def test_read_glb_targets_round_trip(tmp_path, blendshapes):
    neutral, targets = blendshapes
    write_glb(tmp_path / "face.glb", neutral, targets)
    back, back_targets = read_glb_targets(tmp_path / "face.glb")
    assert back.name == "face.glb"
    np.testing.assert_array_equal(back.faces, neutral.faces)  # same order: no reordering
    np.testing.assert_allclose(back.vertices, neutral.vertices, rtol=1e-7, atol=1e-7)
    assert [name for name, _ in back_targets] == [name for name, _ in targets]
    for (_, expected), (_, got) in zip(targets, back_targets, strict=True):
        np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(read_mesh(tmp_path / "face.glb").vertices, back.vertices)


def test_glb_without_targets(tmp_path, blendshapes):
    neutral, _ = blendshapes
    write_glb(tmp_path / "plain.glb", neutral, [])
    doc, _ = parse_glb((tmp_path / "plain.glb").read_bytes())
    assert "targets" not in doc["meshes"][0]["primitives"][0]
    back, targets = read_glb_targets(tmp_path / "plain.glb")
    assert targets == [] and back.n_vertices == neutral.n_vertices


@pytest.mark.parametrize(
    ("bad", "words"),
    [
        (lambda v: [("a", v), ("a", v)], ["'a'", "twice"]),
        (lambda v: [("", v)], ["empty name"]),
        (lambda v: [("  ", v)], ["empty name"]),
        (lambda v: [(None, v)], ["empty name"]),
        (lambda v: [("a", v[:-1])], ["shape"]),
        (lambda v: [("a", np.where(np.arange(len(v))[:, None] == 2, np.nan, v))], ["finite"]),
        (lambda v: [("a", v * 1e300)], ["float32"]),
        (lambda v: [("a",)], ["pair"]),
    ],
)
def test_write_glb_validates_targets(tmp_path, blendshapes, bad, words):
    neutral, _ = blendshapes
    path = tmp_path / "bad.glb"
    with pytest.raises(MeshError) as info:
        write_glb(path, neutral, bad(neutral.vertices))
    message = str(info.value)
    assert "bad.glb" in message and "\n" not in message
    for word in words:
        assert word in message
    assert not path.exists()


# --------------------------------------------------------------- stored glTF sample


def test_suzanne_gltf_is_welded_connected_and_transformed():
    path = DATA / "suzanne_gltf" / "monkey_gold.gltf"
    mesh = read_mesh(path)
    assert mesh.name == "monkey_gold.gltf"
    assert mesh.n_vertices == 505  # 1968 split vertices in the file
    reference = read_mesh(DATA / "suzanne.obj")  # same mesh, welded, mesh-local coordinates
    # node: scale 2 and a 180 degree turn about Y, (x, y, z) -> (-2x, 2y, -2z)
    expected = reference.vertices * [-2.0, 2.0, -2.0]
    from scipy.spatial import cKDTree

    distance, match = cKDTree(expected).query(mesh.vertices)
    assert distance.max() < 5e-6 and len(set(match.tolist())) == 505  # one-to-one
    assert triangle_set(match[mesh.faces]) == triangle_set(reference.faces)
    assert components(mesh.n_vertices, mesh.faces) == components(505, reference.faces)


def test_suzanne_gltf_agrees_with_trimesh():
    import trimesh

    path = DATA / "suzanne_gltf" / "monkey_gold.gltf"
    theirs = trimesh.load(path, force="mesh", process=False)  # unwelded, transforms applied
    ours = read_mesh(path)
    assert len(theirs.vertices) == 1968
    # trimesh's quaternion matrix carries ~1e-15 rounding; ours is exact for this rotation
    np.testing.assert_allclose(
        np.unique(theirs.vertices.round(9), axis=0), np.unique(ours.vertices, axis=0), atol=1e-12
    )
    assert np.unique(ours.vertices, axis=0).shape == (505, 3)
    np.testing.assert_allclose(ours.vertices[ours.faces], theirs.vertices[theirs.faces])


def test_gltf_with_missing_external_buffer(tmp_path):
    shutil.copy(DATA / "suzanne_gltf" / "monkey_gold.gltf", tmp_path / "alone.gltf")
    expect_mesh_error(tmp_path / "alone.gltf", "monkey.bin")


# --------------------------------------------------------------- hand-built scenes


class Builder:
    """Writes glTF files from the spec, independently of app.io."""

    def __init__(self):
        self.blob = bytearray()
        self.doc = {
            "asset": {"version": "2.0"},
            "scene": 0,
            "scenes": [{"nodes": []}],
            "nodes": [],
            "meshes": [],
            "accessors": [],
            "bufferViews": [],
        }

    def view(self, array: np.ndarray) -> int:
        data = np.ascontiguousarray(array).tobytes()
        self.doc["bufferViews"].append(
            {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        )
        self.blob += data + b"\0" * (-len(data) % 4)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, array, kind="VEC3", **extra) -> int:
        array = np.asarray(array)
        component = {"float32": 5126, "uint16": 5123, "uint32": 5125, "uint8": 5121}[
            array.dtype.name
        ]
        acc = {
            "bufferView": self.view(array),
            "componentType": component,
            "count": len(array),
            "type": kind,
            **extra,
        }
        if kind == "VEC3":
            acc["min"], acc["max"] = array.min(0).tolist(), array.max(0).tolist()
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def primitive(self, positions, indices=None, mode=None, targets=None, extras=None) -> dict:
        prim = {"attributes": {"POSITION": self.accessor(np.asarray(positions, "float32"))}}
        if indices is not None:
            prim["indices"] = self.accessor(np.asarray(indices, "uint16").ravel(), "SCALAR")
        if mode is not None:
            prim["mode"] = mode
        if targets is not None:
            prim["targets"] = targets
        if extras is not None:
            prim["extras"] = extras
        return prim

    def mesh(self, primitives, **extra) -> int:
        self.doc["meshes"].append({"primitives": primitives, **extra})
        return len(self.doc["meshes"]) - 1

    def node(self, root=True, **fields) -> int:
        self.doc["nodes"].append(fields)
        if root:
            self.doc["scenes"][0]["nodes"].append(len(self.doc["nodes"]) - 1)
        return len(self.doc["nodes"]) - 1

    def gltf(self) -> bytes:
        doc = dict(self.doc)
        uri = "data:application/octet-stream;base64," + base64.b64encode(self.blob).decode()
        doc["buffers"] = [{"byteLength": len(self.blob), "uri": uri}]
        return json.dumps(doc).encode()

    def glb(self) -> bytes:
        doc = dict(self.doc)
        doc["buffers"] = [{"byteLength": len(self.blob)}]
        text = json.dumps(doc).encode()
        text += b" " * (-len(text) % 4)
        total = 12 + 8 + len(text) + 8 + len(self.blob)
        return (
            struct.pack("<4sII", b"glTF", 2, total)
            + struct.pack("<I4s", len(text), b"JSON")
            + text
            + struct.pack("<I4s", len(self.blob), b"BIN\0")
            + bytes(self.blob)
        )


TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)
SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float32)


@pytest.mark.parametrize("container", ["gltf", "glb"])
def test_scene_nodes_transforms_and_parts_merged(tmp_path, container):
    b = Builder()
    first = b.mesh([b.primitive(TRIANGLE, [0, 1, 2])])
    second = b.mesh([b.primitive(SQUARE, [0, 1, 2, 0, 2, 3]), b.primitive(TRIANGLE)])
    b.node(mesh=first, translation=[10, 0, 0])
    # a parent with a column-major matrix (translate z by 5), its child rotated 90 deg about
    # z and scaled by 2
    child = b.node(
        root=False, mesh=second, rotation=[0, 0, np.sqrt(0.5), np.sqrt(0.5)], scale=[2, 2, 2]
    )
    b.node(children=[child], matrix=[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 5, 1])
    path = tmp_path / f"scene.{container}"
    path.write_bytes(b.gltf() if container == "gltf" else b.glb())
    mesh = read_mesh(path)

    def placed(p):  # R_z(90) then scale 2 then +5 in z, written out by hand
        return np.array([[-2 * y, 2 * x, 2 * z + 5] for x, y, z in p])

    expected = np.vstack([TRIANGLE + [10, 0, 0], placed(SQUARE), placed(TRIANGLE)])
    # the square and the non-indexed triangle share three exact positions: welded
    distinct = np.unique(expected.round(6), axis=0)
    assert mesh.n_vertices == len(distinct) == 7
    corner_sets = {
        tuple(sorted(map(tuple, mesh.vertices[f].round(6).tolist()))) for f in mesh.faces
    }
    expected_faces = [
        expected[[0, 1, 2]],
        expected[[3, 4, 5]],
        expected[[3, 5, 6]],
        expected[[7, 8, 9]],
    ]
    assert corner_sets == {tuple(sorted(map(tuple, f.round(6).tolist()))) for f in expected_faces}


def test_strips_fans_and_lines(tmp_path):
    b = Builder()
    strip = b.primitive(SQUARE[[0, 1, 3, 2]], mode=5)  # 0-1-3-2 strip = the square
    fan = b.primitive(SQUARE + [0, 0, 1], mode=6)
    lines = b.primitive(SQUARE + [0, 0, 2], [0, 1, 1, 2], mode=1)
    b.node(mesh=b.mesh([strip, fan, lines]))
    path = tmp_path / "modes.gltf"
    path.write_bytes(b.gltf())
    mesh = read_mesh(path)
    assert len(mesh.faces) == 4
    a, c, d = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    assert (np.cross(c - a, d - a)[:, 2] > 0).all()  # strip and fan keep CCW orientation
    assert mesh.n_vertices == 8  # the line primitive (own vertex arrays) is skipped whole


def test_mirror_transform_keeps_triangles_facing_out(tmp_path):
    b = Builder()
    b.node(mesh=b.mesh([b.primitive(TRIANGLE, [0, 1, 2])]), scale=[-1, 1, 1])
    path = tmp_path / "mirror.glb"
    path.write_bytes(b.glb())
    mesh = read_mesh(path)
    a, c, d = mesh.vertices[mesh.faces[0]]
    assert mesh.vertices[:, 0].min() == -1
    assert np.cross(c - a, d - a)[2] > 0  # the mirrored surface still faces +z


def test_blender_style_sparse_targets_and_names(tmp_path):
    b = Builder()
    # sparse target without a bufferView: only vertex 2 moves (Blender's "sparse" shape keys)
    idx = b.view(np.array([2], dtype=np.uint32))
    val = b.view(np.array([[0, 0, 0.5]], dtype=np.float32))
    b.doc["accessors"].append(
        {
            "componentType": 5126,
            "count": 3,
            "type": "VEC3",
            "min": [0, 0, 0],
            "max": [0, 0, 0.5],
            "sparse": {
                "count": 1,
                "indices": {"bufferView": idx, "componentType": 5125},
                "values": {"bufferView": val},
            },
        }
    )
    sparse = len(b.doc["accessors"]) - 1
    dense = b.accessor(np.full((3, 3), 0.25, dtype=np.float32))
    prim = b.primitive(
        TRIANGLE,
        [0, 1, 2],
        targets=[{"POSITION": sparse}, {"POSITION": dense}],
        extras={"targetNames": ["pucker", "up"]},
    )
    b.node(mesh=b.mesh([prim]), translation=[0, 0, 1])
    path = tmp_path / "sparse.glb"
    path.write_bytes(b.glb())
    neutral, targets = read_glb_targets(path)
    assert [n for n, _ in targets] == ["pucker", "up"]  # from primitive.extras
    np.testing.assert_allclose(neutral.vertices, TRIANGLE + [0, 0, 1])
    np.testing.assert_allclose(targets[0][1], TRIANGLE + [[0, 0, 1], [0, 0, 1], [0, 0, 1.5]])
    np.testing.assert_allclose(targets[1][1], TRIANGLE + 0.25 + [0, 0, 1])

    del b.doc["meshes"][0]["primitives"][0]["extras"]
    path.write_bytes(b.glb())
    assert [n for n, _ in read_glb_targets(path)[1]] == ["target_0", "target_1"]


def test_targets_matched_by_name_across_parts_and_not_welded_apart(tmp_path):
    b = Builder()
    moved = b.accessor(np.array([[0, 0, 0], [0, 0, 0], [0, 0, 1]], dtype=np.float32))
    # two triangles sharing the edge 1-2 at rest; only the second part opens in "open"
    left = b.primitive(TRIANGLE, [0, 1, 2])
    right = b.primitive(
        np.array([[1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32),
        [0, 1, 2],
        targets=[{"POSITION": moved}],
    )
    b.node(mesh=b.mesh([left, right], extras={"targetNames": ["open"]}))
    path = tmp_path / "lips.glb"
    path.write_bytes(b.glb())
    plain = read_mesh(path)
    assert plain.n_vertices == 4  # neutral only: (1,0,0) and (0,1,0) are shared
    neutral, targets = read_glb_targets(path)
    # (0,1,0) moves in "open" for the right part only: it must stay two vertices
    assert neutral.n_vertices == 5
    ((name, positions),) = targets
    assert name == "open"
    np.testing.assert_allclose(positions[neutral.faces[0]], TRIANGLE)  # left part unmoved
    assert positions[neutral.faces[1]][2].tolist() == [0, 1, 1]


# ------------------------------------------------------------------- bad glTF files


def _simple() -> Builder:
    b = Builder()
    b.node(mesh=b.mesh([b.primitive(SQUARE, [0, 1, 2, 0, 2, 3])]))
    return b


def test_truncated_glb(tmp_path, blendshapes):
    neutral, targets = blendshapes
    write_glb(tmp_path / "full.glb", neutral, targets)
    data = (tmp_path / "full.glb").read_bytes()
    for cut in (8, 100, len(data) // 2, len(data) - 4):
        path = tmp_path / f"cut{cut}.glb"
        path.write_bytes(data[:cut])
        expect_mesh_error(path, "truncated")


def test_glb_whose_buffer_is_shorter_than_its_accessors(tmp_path):
    b = _simple()
    b.doc["accessors"][0]["count"] = 400
    path = tmp_path / "short.glb"
    path.write_bytes(b.glb())
    expect_mesh_error(path, "accessor 0")


def test_gltf_out_of_range_index(tmp_path):
    b = Builder()
    b.node(mesh=b.mesh([b.primitive(TRIANGLE, [0, 1, 7])]))
    path = tmp_path / "range.gltf"
    path.write_bytes(b.gltf())
    expect_mesh_error(path, "index 7", "3 vertices")


def test_gltf_with_only_lines_or_points(tmp_path):
    b = Builder()
    b.node(mesh=b.mesh([b.primitive(SQUARE, [0, 1, 2, 3], mode=1), b.primitive(SQUARE, mode=0)]))
    path = tmp_path / "lines.glb"
    path.write_bytes(b.glb())
    expect_mesh_error(path, "no triangles or polygons")


def test_gltf_nan_position(tmp_path):
    b = Builder()
    b.node(mesh=b.mesh([b.primitive(np.array([[0, 0, 0], [1, np.nan, 0], [0, 1, 0]]), [0, 1, 2])]))
    path = tmp_path / "nan.glb"
    path.write_bytes(b.glb())
    expect_mesh_error(path, "non-finite")
    expect_mesh_error(path, "non-finite", reader=read_glb_targets)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda d: d.update(extensionsUsed=["KHR_draco_mesh_compression"]), ["draco"]),
        (lambda d: d["asset"].update(version="1.0"), ["version"]),
        (lambda d: d.pop("asset"), ["asset"]),
        (
            lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(POSITION=9),
            ["accessor 9"],
        ),
        (lambda d: d["nodes"][0].update(mesh=4), ["malformed"]),
    ],
)
def test_unsupported_or_broken_gltf(tmp_path, change, words):
    b = _simple()
    change(b.doc)
    path = tmp_path / "broken.gltf"
    path.write_bytes(b.gltf())
    expect_mesh_error(path, *words)


def test_not_json_and_not_glb(tmp_path):
    path = tmp_path / "text.gltf"
    path.write_text('{"asset": {"version": "2.0"}, "meshes": [')
    expect_mesh_error(path, "json")
    path = tmp_path / "text.glb"
    path.write_text("hello, I am not binary")
    expect_mesh_error(path)


def test_read_glb_targets_refuses_other_formats(tmp_path):
    path = tmp_path / "face.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    expect_mesh_error(path, ".glb", reader=read_glb_targets)
