"""What an artist's mesh has survives reading and writing: polygons, UVs, normals, materials
with their textures, groups, vertex order and count, through OBJ, GLB and USD."""

from __future__ import annotations

import json
import re
import struct

import numpy as np
import pytest
from PIL import Image

from app.core.errors import DocumentError, MeshError
from app.core.mesh import TriMesh
from app.core.surface import topology_hash
from app.io._obj import _read_fast, _Unusual, read_obj_reference
from app.io.meshes import read_glb_targets, read_mesh, write_glb, write_obj
from app.model.landmarks import LandmarkSet, SurfacePoint, load_landmarks, save_landmarks

FIELDS = ("offsets", "corner_vertex", "triangle_corners", "uv", "uv_index", "normal",
          "normal_index", "polygon_material", "polygon_group")  # fmt: skip

# a cube-ish patch: a quad, a pentagon and a triangle, one unused vertex (7), two materials,
# two groups, UV seams (vertex 1 has two UVs)
OBJ = """mtllib mats.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 2 0 0
v 2 1 0.5
v 1.5 2 0.25
v 9 9 9
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vt 0.5 0.5
vt 0.25 0.75
vt 0.75 0.25
vt 0.1 0.9
vn 0 0 1
vn 0 0.6 0.8
g front
usemtl skin
f 1/1/1 2/2/1 3/3/1 4/4/1
g side
usemtl cloth
f 2/5/2 5/6/2 6/7/2 7/8/2 3/3/2
f 4/4/1 3/3/1 7/8/2
"""
MTL = (
    "newmtl skin\nKd 0.9 0.7 0.6\nmap_Kd -bm 1.0 skin.png\n\nnewmtl cloth\nKd 0.1 0.2 0.3\nd 0.5\n"
)


def _same_attributes(a, b) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.fixture
def patch(tmp_path):
    (tmp_path / "patch.obj").write_text(OBJ)
    (tmp_path / "mats.mtl").write_text(MTL)
    texture = np.zeros((8, 8, 3), dtype=np.uint8)
    texture[:4] = (200, 40, 40)
    Image.fromarray(texture).save(tmp_path / "skin.png")
    return tmp_path / "patch.obj"


def test_obj_polygons_uvs_normals_materials_and_groups_are_read(patch):
    mesh = read_mesh(patch)
    a = mesh.attributes
    assert mesh.n_vertices == 8 and mesh.n_unused == 1  # the unused vertex is kept
    assert a.sizes.tolist() == [4, 5, 3]
    assert len(mesh.faces) == 2 + 3 + 1
    assert [m.name for m in a.materials] == ["skin", "cloth"]
    assert a.polygon_material.tolist() == [0, 1, 1] and a.groups == ["front", "side"]
    assert a.materials[0].texture == (patch.parent / "skin.png").resolve()
    assert a.materials[1].base_color == (0.1, 0.2, 0.3, 0.5)
    # a triangle's corners carry the UVs of the polygon corners they came from
    np.testing.assert_array_equal(a.corner_vertex[a.triangle_corners], mesh.faces)
    assert a.corner_uv()[a.triangle_corners[2]].tolist() == [[0.5, 0.5], [0.25, 0.75], [0.75, 0.25]]
    assert a.corner_uv()[a.triangle_corners[0]].tolist() == [[0, 0], [1, 0], [1, 1]]


@pytest.mark.parametrize(
    "variant",
    [
        OBJ,
        re.sub(r"/[0-9]+/", "//", OBJ),  # positions and normals
        re.sub(r"/[0-9]*/[0-9]+", "", OBJ),  # positions only
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf -4 -3 -2\nf 2 4 3\n",  # relative indices
        "v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nvt 0 0 0\r\nvt 1 0 0\r\nvt 0 1 0\r\nf 1/1 2/2 3/3\r\n",
        "# header\nv 0 0 0\nv 1 0 0\n\nv 0 1 0\nf 1 2 3\n\nf 3 2 1\n",
    ],
)
def test_the_fast_obj_reader_agrees_with_the_line_by_line_reference(variant, tmp_path):
    data = variant.encode()
    reference = read_obj_reference(data, tmp_path)
    try:
        fast = _read_fast(data, tmp_path)
    except _Unusual:
        pytest.fail("the fast reader should handle this common layout")
    np.testing.assert_array_equal(fast[0], reference[0])
    np.testing.assert_array_equal(fast[1], reference[1])
    _same_attributes(fast[2], reference[2])


def test_mixed_corner_formats_and_comments_after_data_read_as_the_reference_does(tmp_path):
    data = b"v 0 0 0 # a comment\nv 1 0 0\nv 0 1 0\nf 1 2/1 3 # tri\nvt 0 0\nf 1/1 -2 -1/1\n"
    fast, reference = _read_fast(data, tmp_path), read_obj_reference(data, tmp_path)
    for a, b in zip(fast[:2], reference[:2], strict=True):
        np.testing.assert_array_equal(a, b)
    _same_attributes(fast[2], reference[2])
    assert fast[2].uv_index.tolist() == [-1, 0, -1, 0, -1, 0]


def test_unusual_obj_layouts_fall_back_to_the_reference(tmp_path):
    data = b"v 0 0 0\nv 1 0 \\\n 0\nv 0 1 0\nf 1 +2 3\n"  # a continuation, a '+' index
    with pytest.raises(_Unusual):
        _read_fast(data, tmp_path)
    (tmp_path / "odd.obj").write_bytes(data)
    mesh = read_mesh(tmp_path / "odd.obj")
    assert mesh.faces.tolist() == [[0, 1, 2]] and mesh.vertices[1].tolist() == [1, 0, 0]


def test_numbers_outside_the_fast_path_are_parsed_as_float_does(tmp_path):
    values = [
        "0.1",
        "-0.0",
        "1e-05",
        "3.141592653589793238",
        "12345678901234567890",
        "2.5E+3",
        "-.5",
        "7.",
        "1e300",
        "4.9406564584124654e-324",
        "0.30000000000000004",
    ]
    text = "".join(
        f"v {a} {b} {c}\n" for a, b, c in zip(values, values[1:], values[2:], strict=False)
    )
    text += "f 1 2 3\n"
    vertices = _read_fast(text.encode(), tmp_path)[0]
    expected = [
        [float(a), float(b), float(c)]
        for a, b, c in zip(values, values[1:], values[2:], strict=False)
    ]
    assert vertices.tolist() == expected
    assert np.signbit(vertices[1, 0])  # -0.0 keeps its sign


def test_obj_round_trip_keeps_everything_and_copies_mtl_and_texture(patch, tmp_path):
    mesh = read_mesh(patch)
    out = tmp_path / "out" / "clone.obj"
    moved = mesh.with_vertices(mesh.vertices + 0.125)
    assert write_obj(out, moved) == []
    text = out.read_text()
    assert "mtllib clone.mtl" in text and "usemtl cloth" in text and "g side" in text
    assert "f 2/5/2 5/6/2 6/7/2 7/8/2 3/3/2" in text  # the pentagon, as it was
    mtl = (out.parent / "clone.mtl").read_text()
    assert "map_Kd -bm 1.0 skin.png" in mtl and "d 0.5" in mtl
    assert (out.parent / "skin.png").read_bytes() == (patch.parent / "skin.png").read_bytes()
    back = read_mesh(out)
    np.testing.assert_array_equal(back.vertices, moved.vertices)  # order and count
    np.testing.assert_array_equal(back.faces, mesh.faces)
    _same_attributes(back.attributes, mesh.attributes)


@pytest.mark.parametrize("seams", [True, False])
def test_ply_round_trip_keeps_polygons_uvs_normals_and_vertex_order(patch, tmp_path, seams):
    from app.io.meshes import write_ply

    mesh = read_mesh(patch)
    a = mesh.attributes
    if not seams:  # one UV and one normal per vertex: written as vertex properties
        a.uv_index = a.corner_vertex.copy()
        a.uv = np.arange(16.0).reshape(8, 2) / 16
        a.normal_index = a.corner_vertex.copy()
        a.normal = np.tile([0.0, 0.0, 1.0], (8, 1))
    write_ply(tmp_path / "patch.ply", mesh)
    back = read_mesh(tmp_path / "patch.ply")
    b = back.attributes
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    assert b.sizes.tolist() == [4, 5, 3]
    np.testing.assert_allclose(b.corner_uv(), a.corner_uv(), atol=1e-7)  # float32 per corner
    assert b.has_normals == (not seams)


def _glb_json(path):
    data = path.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20 : 20 + length])


def test_glb_carries_uvs_normals_materials_texture_and_sparse_targets(patch, tmp_path):
    mesh = read_mesh(patch)
    smile = mesh.vertices.copy()
    smile[2] += (0.0, 0.25, 0.0)  # one vertex moves: a sparse target
    out = tmp_path / "patch.glb"
    write_glb(out, mesh, [("smile", smile), ("all", mesh.vertices + 0.5)], normal_deltas=True)
    doc = _glb_json(out)
    prims = doc["meshes"][0]["primitives"]
    assert len(prims) == 2  # one per material
    assert all(set(p["attributes"]) == {"POSITION", "NORMAL", "TEXCOORD_0"} for p in prims)
    smile_acc = doc["accessors"][prims[0]["targets"][0]["POSITION"]]
    # vertex 2 is two glTF vertices (its normal differs between the quad and the pentagon)
    assert "bufferView" not in smile_acc and smile_acc["sparse"]["count"] == 2
    assert "bufferView" in doc["accessors"][prims[0]["targets"][1]["POSITION"]]
    assert set(prims[0]["targets"][0]) == {"POSITION", "NORMAL"}
    skin = doc["materials"][prims[0]["material"]]
    assert skin["pbrMetallicRoughness"]["baseColorTexture"]["index"] == 0
    assert doc["images"][0]["mimeType"] == "image/png"
    # glTF vertices: the mesh's own first, in order, then one copy per seam
    n_gl = doc["accessors"][prims[0]["attributes"]["POSITION"]]["count"]
    assert n_gl > mesh.n_vertices

    neutral, targets = read_glb_targets(out)
    assert neutral.n_vertices == mesh.n_vertices  # the seam copies weld back
    np.testing.assert_allclose(neutral.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(neutral.faces, mesh.faces)
    np.testing.assert_allclose(targets[0][1], smile, atol=1e-6)
    a, b = neutral.attributes, mesh.attributes
    np.testing.assert_allclose(
        a.corner_uv()[a.triangle_corners], b.corner_uv()[b.triangle_corners], atol=1e-7
    )
    assert [m.name for m in a.materials] == ["skin", "cloth"]
    assert a.materials[0].texture_bytes == (patch.parent / "skin.png").read_bytes()
    # and back out as OBJ: the embedded texture is written beside it
    write_obj(tmp_path / "again.obj", neutral)
    assert "map_Kd again_skin.png" in (tmp_path / "again.mtl").read_text()
    assert (tmp_path / "again_skin.png").read_bytes() == a.materials[0].texture_bytes


def test_usd_export_validates_and_reads_back_points_and_offsets(patch, tmp_path):
    from pxr import Usd, UsdValidation  # usd-core, pinned in requirements.txt

    from app.io.usd import read_usd_shapes, write_usd

    mesh = read_mesh(patch)
    smile = mesh.vertices.copy()
    smile[[2, 5]] += 0.25
    out = tmp_path / "patch.usda"
    write_usd(out, mesh, [("mouth smile", smile), ("jawOpen", mesh.vertices - 0.5)])
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(out)))
    assert [e.GetMessage() for e in errors] == []
    points, counts, indices, uv, shapes = read_usd_shapes(out)
    np.testing.assert_array_equal(points, mesh.vertices.astype(np.float32))
    assert counts.tolist() == [4, 5, 3]
    np.testing.assert_array_equal(indices, mesh.attributes.corner_vertex)
    np.testing.assert_allclose(uv, mesh.attributes.corner_uv(), atol=1e-7)
    assert [s[0] for s in shapes] == ["mouth smile", "jawOpen"]
    assert shapes[0][1].tolist() == [2, 5]
    np.testing.assert_allclose(shapes[0][2], 0.25)
    assert len(shapes[1][1]) == mesh.n_vertices
    assert (tmp_path / "patch_skin.png").is_file()


def test_landmarks_record_their_mesh_and_refuse_another(patch, tmp_path):
    mesh = read_mesh(patch)
    lms = LandmarkSet(points={"prn": SurfacePoint((0.5, 0.5, 0.0), 0, (1 / 3, 1 / 3, 1 / 3))})
    path = tmp_path / "patch.landmarks.json"
    save_landmarks(path, lms, "patch.obj", mesh)
    doc = json.loads(path.read_text())
    assert doc["mesh_vertices"] == 8
    assert doc["mesh_hash"] == topology_hash(mesh.faces, 8)
    assert load_landmarks(path, mesh=mesh)["prn"].triangle == 0
    other = mesh.without_unused()  # same triangles, one vertex fewer
    with pytest.raises(DocumentError) as err:
        load_landmarks(path, mesh=other)
    message = str(err.value)
    assert "\n" not in message and "8 vertices" in message and "7 vertices" in message
    del doc["mesh_vertices"], doc["mesh_hash"]  # an older file still loads
    path.write_text(json.dumps(doc))
    assert "prn" in load_landmarks(path, mesh=other)


def test_unused_vertices_are_kept_unless_dropped(patch):
    mesh = read_mesh(patch)
    dropped = mesh.without_unused()
    assert (mesh.n_vertices, dropped.n_vertices, dropped.n_unused) == (8, 7, 0)
    np.testing.assert_array_equal(dropped.vertices, mesh.vertices[:7])
    np.testing.assert_array_equal(dropped.faces, mesh.faces)  # vertex 7 was the last
    dropped.attributes.check(dropped.faces, 7)


def test_a_cut_along_a_quads_diagonal_splits_it_and_keeps_the_rest():
    # two quads side by side; the second loses a triangle, the first is cut on its diagonal
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0]])
    from app.core.surface import fan_attributes

    conn = np.array([0, 1, 2, 3, 1, 4, 5, 2])
    attrs = fan_attributes(
        conn, np.array([0, 4, 8]), uv=np.arange(16.0).reshape(8, 2), uv_index=np.arange(8)
    )
    mesh = TriMesh(v[:6], conn[attrs.triangle_corners], "q", attrs)
    kept = np.array([0, 1, 2])  # the second quad's second triangle is deleted
    faces = mesh.faces[kept].copy()
    faces[1, 1] = 6  # the first quad's second triangle gets a copy of vertex 2
    carried = attrs.carried(kept, faces)
    carried.check(faces, 7)
    assert carried.sizes.tolist() == [3, 3, 3]
    np.testing.assert_array_equal(
        carried.corner_uv()[carried.triangle_corners],
        attrs.corner_uv()[attrs.triangle_corners[kept]],
    )
    whole = attrs.carried(np.arange(4), mesh.faces)
    assert whole.sizes.tolist() == [4, 4]


@pytest.mark.parametrize("uri, found", [("skin.png", True), ("../skin.png", False)])
def test_a_gltf_texture_file_is_found_beside_it_and_only_there(patch, tmp_path, uri, found):
    import pygltflib

    mesh = read_mesh(patch)
    write_glb(tmp_path / "patch.glb", mesh, [])
    doc = pygltflib.GLTF2().load(str(tmp_path / "patch.glb"))
    doc.images[0].bufferView = None
    doc.images[0].uri = uri
    doc.convert_buffers(pygltflib.BufferFormat.DATAURI)
    folder = tmp_path / "scene"
    folder.mkdir()
    doc.save(str(folder / "patch.gltf"))
    (folder / "skin.png").write_bytes((patch.parent / "skin.png").read_bytes())
    (tmp_path / "skin.png").write_bytes(b"not this one")
    if not found:  # a uri out of the glTF's folder refuses the file (issue 17), in one line
        with pytest.raises(MeshError, match="outside the glTF file's folder"):
            read_mesh(folder / "patch.gltf")
        return
    skin = read_mesh(folder / "patch.gltf").attributes.materials[0]
    assert skin.texture == (folder / "skin.png").resolve()
