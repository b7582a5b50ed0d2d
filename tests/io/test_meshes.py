"""read_mesh / write_obj / write_ply: formats, round trips and every kind of bad file."""

import struct

import numpy as np
import pytest

from app.core.errors import InputError, MeshError
from app.core.mesh import TriMesh
from app.io.meshes import SUPPORTED_READ, read_mesh, write_obj, write_ply
from tests.io.helpers import (
    DATA,
    components,
    expect_mesh_error,
    grid_mesh,
    legacy_vtk,
    obj_text,
    off_text,
    ply_ascii,
    stl_ascii,
    stl_binary,
    triangle_set,
    vtp,
)

QUAD_PENTAGON = (
    np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2.5, 0.5, 0], [2, 1, 0.0]]),
    [[0, 1, 2, 3], [1, 4, 5, 6, 2]],
)
# fan triangulation from each polygon's first corner, orientation kept
QUAD_PENTAGON_TRIANGLES = {(0, 1, 2), (0, 2, 3), (1, 4, 5), (1, 5, 6), (1, 6, 2)}


def parse_obj_vertices(path) -> np.ndarray:
    """The 'v' lines of an OBJ, in order: the plainest possible reference."""
    rows = [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("v ")]
    return np.array(rows, dtype=float)


# ------------------------------------------------------------------------ stored samples


def test_suzanne_obj_keeps_file_vertex_order():
    mesh = read_mesh(DATA / "suzanne.obj")
    assert mesh.name == "suzanne.obj"
    assert (mesh.n_vertices, len(mesh.faces)) == (505, 968)
    np.testing.assert_array_equal(mesh.vertices, parse_obj_vertices(DATA / "suzanne.obj"))


def test_mediapipe_obj_with_uv_faces_keeps_landmark_vertex_ids():
    path = DATA / "mediapipe_canonical_face_model.obj"
    mesh = read_mesh(path)
    assert (mesh.n_vertices, len(mesh.faces)) == (468, 898)  # 468 = Face Mesh landmark ids
    np.testing.assert_array_equal(mesh.vertices, parse_obj_vertices(path))
    first_face = next(line for line in path.read_text().splitlines() if line.startswith("f "))
    expected = [int(tok.split("/")[0]) - 1 for tok in first_face.split()[1:]]
    assert mesh.faces[0].tolist() == expected


def test_vtp_sample_matches_its_obj_conversion():
    # cow_head.vtp: inline binary arrays, UInt32 headers, 7944 triangles + 50 quads
    vtp_mesh = read_mesh(DATA / "cow_head.vtp")
    obj_mesh = read_mesh(DATA / "cow_head.obj")
    assert vtp_mesh.n_vertices == 4074
    assert len(vtp_mesh.faces) == 7944 + 2 * 50
    np.testing.assert_allclose(vtp_mesh.vertices, obj_mesh.vertices, atol=6e-7)  # OBJ: 6 dp
    np.testing.assert_array_equal(vtp_mesh.faces, obj_mesh.faces)


def test_legacy_vtk_sample_matches_its_obj_conversion():
    vtk_mesh = read_mesh(DATA / "fran_cut.vtk")
    obj_mesh = read_mesh(DATA / "fran_cut.obj")
    assert (vtk_mesh.n_vertices, len(vtk_mesh.faces)) == (2205, 4224)
    np.testing.assert_allclose(vtk_mesh.vertices, obj_mesh.vertices, atol=6e-7)
    np.testing.assert_array_equal(vtk_mesh.faces, obj_mesh.faces)


# ----------------------------------------------------------------------------- OBJ


def test_obj_round_trip_is_bit_exact(tmp_path):
    vertices, faces = grid_mesh(6, 5)
    vertices[3] = [1e6 + 1 / 3, -2e-9 / 7, np.pi * 1e-300]  # far from the origin, tiny, subnormal
    mesh = TriMesh(vertices, faces, "grid")
    write_obj(tmp_path / "out.obj", mesh)
    back = read_mesh(tmp_path / "out.obj")
    np.testing.assert_array_equal(back.vertices, vertices)  # also: no centring or scaling
    np.testing.assert_array_equal(back.faces, faces)
    # 9 significant digits would not have been enough for these values
    assert not np.array_equal(
        np.array([float(f"{v:.9g}") for v in vertices.ravel()]), vertices.ravel()
    )


def test_obj_quads_and_ngons_are_fan_triangulated(tmp_path):
    path = tmp_path / "polys.obj"
    path.write_text(obj_text(*QUAD_PENTAGON))
    mesh = read_mesh(path)
    assert triangle_set(mesh.faces) == QUAD_PENTAGON_TRIANGLES
    assert len(mesh.faces) == 5


def test_obj_features_parts_relative_indices_unreferenced_vertices(tmp_path):
    path = tmp_path / "parts.obj"
    path.write_text(
        "# two objects, CRLF endings, colours, texture/normal indices\r\n"
        "mtllib x.mtl\r\no first\r\n"
        "v 0 0 0 1 0 0\r\nv 1 0 0\r\nv 0 1 0\r\n"
        "v 9 9 9\r\n"  # unreferenced, in the middle: must stay vertex 3
        "vt 0 0\r\nvn 0 0 1\r\n"
        "f 1/1/1 2/1/1 3/1/1\r\n"
        "o second\r\ng g1\r\nusemtl m\r\ns 1\r\n"
        "v 5 0 0\r\nv 6 0 0\r\nv 5 1 0  # trailing comment\r\n"
        "f -3//1 -2//1 -1//1\r\n"
        "l 1 2\r\n"
        "v 7 7 7\r\n"  # unreferenced, at the end
    )
    mesh = read_mesh(path)
    assert mesh.n_vertices == 8
    np.testing.assert_array_equal(mesh.vertices[3], [9, 9, 9])
    np.testing.assert_array_equal(mesh.vertices[7], [7, 7, 7])
    assert mesh.faces.tolist() == [[0, 1, 2], [4, 5, 6]]


def test_upper_case_extension_is_accepted(tmp_path):
    path = tmp_path / "HEAD.OBJ"
    path.write_text(obj_text(*QUAD_PENTAGON))
    assert read_mesh(path).name == "HEAD.OBJ"


# ----------------------------------------------------------------------------- PLY


def test_ply_round_trip_is_bit_exact(tmp_path):
    vertices, faces = grid_mesh(5, 4)
    write_ply(tmp_path / "out.ply", TriMesh(vertices, faces, "grid"))
    assert (tmp_path / "out.ply").read_bytes().startswith(b"ply\nformat binary_little_endian")
    back = read_mesh(tmp_path / "out.ply")
    np.testing.assert_array_equal(back.vertices, vertices)
    np.testing.assert_array_equal(back.faces, faces)
    assert back.name == "out.ply"


def test_ply_ascii_quads_and_ngons(tmp_path):
    path = tmp_path / "polys.ply"
    path.write_text(ply_ascii(*QUAD_PENTAGON))
    mesh = read_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, QUAD_PENTAGON[0])
    assert triangle_set(mesh.faces) == QUAD_PENTAGON_TRIANGLES


@pytest.mark.parametrize("endian", ["<", ">"])
def test_ply_binary_mixed_lists_and_extra_properties(tmp_path, endian):
    vertices, polygons = QUAD_PENTAGON
    name = "binary_little_endian" if endian == "<" else "binary_big_endian"
    header = (
        f"ply\nformat {name} 1.0\ncomment extra properties around the ones we need\n"
        f"element vertex {len(vertices)}\nproperty float x\nproperty float y\n"
        "property uchar red\nproperty float z\nproperty float nx\n"
        f"element face {len(polygons)}\nproperty uchar flags\n"
        "property list uchar uint vertex_indices\n"
        "element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n"
    ).encode()
    body = b"".join(struct.pack(f"{endian}ffBff", x, y, 200, z, 0.5) for x, y, z in vertices)
    for poly in polygons:
        body += struct.pack(f"{endian}BB{len(poly)}I", 7, len(poly), *poly)
    body += struct.pack(f"{endian}ii", 0, 1)
    path = tmp_path / "mixed.ply"
    path.write_bytes(header + body)
    mesh = read_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, vertices.astype(np.float32))
    assert triangle_set(mesh.faces) == QUAD_PENTAGON_TRIANGLES


# ----------------------------------------------------------------------------- STL


def _corners(vertices, faces):
    return np.asarray(vertices)[np.asarray(faces)]


@pytest.mark.parametrize("kind", ["binary", "binary_solid_header", "ascii"])
def test_stl_is_welded_into_a_connected_surface(tmp_path, kind):
    vertices, faces = grid_mesh(5, 4)
    tris = _corners(vertices, faces)
    path = tmp_path / "grid.stl"
    if kind == "ascii":
        path.write_text(stl_ascii(tris))
    else:  # many exporters start the binary header with "solid" too
        path.write_bytes(stl_binary(tris, b"solid trap" if kind.endswith("header") else b"x"))
    mesh = read_mesh(path)
    assert mesh.n_vertices == len(vertices)  # welded: one vertex per grid point
    assert components(mesh.n_vertices, mesh.faces) == 1
    atol = 1e-12 if kind == "ascii" else 1e-6  # binary STL is float32
    np.testing.assert_allclose(_corners(mesh.vertices, mesh.faces), tris, atol=atol)


# ----------------------------------------------------------------------------- OFF


def test_off_polygons_colours_comments_and_inline_counts(tmp_path):
    vertices, polygons = QUAD_PENTAGON
    path = tmp_path / "polys.off"
    lines = [f"COFF {len(vertices)} {len(polygons)} 0", "# a comment"]
    lines += [f"{x} {y} {z} 255 0 0 255" for x, y, z in vertices.tolist()]
    lines += [f"{len(p)} " + " ".join(map(str, p)) + " 0.1 0.2 0.3" for p in polygons]
    path.write_text("\n".join(lines) + "\n")
    mesh = read_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, vertices)
    assert triangle_set(mesh.faces) == QUAD_PENTAGON_TRIANGLES


def test_off_round_trip_of_generated_mesh(tmp_path):
    vertices, faces = grid_mesh()
    (tmp_path / "g.off").write_text(off_text(vertices, faces.tolist()))
    mesh = read_mesh(tmp_path / "g.off")
    np.testing.assert_array_equal(mesh.vertices, vertices)
    np.testing.assert_array_equal(mesh.faces, faces)


# ------------------------------------------------------------------------ VTU (meshio)


def test_vtu_mixed_cells(tmp_path):
    import meshio

    vertices, polygons = QUAD_PENTAGON
    cells = [
        ("triangle", np.array([[0, 1, 2]])),
        ("quad", np.array(polygons[:1])),
        ("line", np.array([[0, 4]])),
    ]
    meshio.write(tmp_path / "m.vtu", meshio.Mesh(vertices, cells))
    mesh = read_mesh(tmp_path / "m.vtu")
    np.testing.assert_array_equal(mesh.vertices, vertices)
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 1, 2], [0, 2, 3]]


# ---------------------------------------------------------------------- bad input files

GOOD_V, GOOD_F = grid_mesh()
GOOD_POLYS = GOOD_F.tolist()


def good_file(ext: str) -> bytes:
    """A valid small file of each format, to truncate or corrupt."""
    if ext == ".obj":
        return obj_text(GOOD_V, GOOD_POLYS).encode()
    if ext == ".off":
        return off_text(GOOD_V, GOOD_POLYS).encode()
    if ext == ".ply":
        return ply_ascii(GOOD_V, GOOD_POLYS).encode()
    if ext == ".stl":
        return stl_binary(_corners(GOOD_V, GOOD_F))
    if ext == ".vtk":
        return legacy_vtk(GOOD_V, GOOD_POLYS)
    if ext == ".vtp":
        return vtp(GOOD_V, GOOD_POLYS)
    raise AssertionError(ext)


@pytest.mark.parametrize("ext", SUPPORTED_READ)
def test_empty_file(tmp_path, ext):
    path = tmp_path / f"empty{ext}"
    path.write_bytes(b"")
    expect_mesh_error(path, "empty")
    path.write_bytes(b"  \n\n ")
    expect_mesh_error(path, "empty")


@pytest.mark.parametrize("ext", SUPPORTED_READ)
def test_missing_file(tmp_path, ext):
    expect_mesh_error(tmp_path / f"nowhere{ext}", "no such file")


def test_folder_instead_of_file(tmp_path):
    (tmp_path / "folder.obj").mkdir()
    expect_mesh_error(tmp_path / "folder.obj", "folder")


@pytest.mark.parametrize("name", ["mesh.xyz", "mesh", "mesh.obj.bak"])
def test_unknown_extension(tmp_path, name):
    path = tmp_path / name
    path.write_text(obj_text(*QUAD_PENTAGON))
    message = expect_mesh_error(path, "unknown mesh format")
    assert ".obj" in message  # tells what would work


def test_errors_are_input_errors():
    assert issubclass(MeshError, InputError)


@pytest.mark.parametrize(
    ("ext", "cut"),
    [
        (".obj", "f 2 3"),  # cut inside the face list
        (".off", None),
        (".ply", None),
        (".stl", None),
        (".vtk", None),
        (".vtp", None),
    ],
)
def test_truncated_file(tmp_path, ext, cut):
    data = good_file(ext)
    if cut is not None:
        text = data.decode()
        data = text[: text.index(cut) + len(cut)].encode()  # "f 2 3" + missing third index
    else:
        data = data[: len(data) * 2 // 3]
    path = tmp_path / f"cut{ext}"
    path.write_bytes(data)
    expect_mesh_error(path)


def test_truncated_binary_ply_and_ascii_stl(tmp_path):
    path = tmp_path / "cut.ply"
    write_ply(path, TriMesh(GOOD_V, GOOD_F, "g"))
    path.write_bytes(path.read_bytes()[:-5])
    expect_mesh_error(path, "truncated")
    path = tmp_path / "cut.stl"
    text = stl_ascii(_corners(GOOD_V, GOOD_F))
    path.write_text(text[: len(text) // 2])
    expect_mesh_error(path, "truncated")
    path.write_bytes(stl_binary(_corners(GOOD_V, GOOD_F))[:-20])
    expect_mesh_error(path, "truncated")


def _nan_file(ext: str) -> bytes:
    vertices = GOOD_V.copy()
    vertices[2, 1] = np.nan
    if ext == ".obj":
        return obj_text(vertices, GOOD_POLYS).encode()
    if ext == ".off":
        return off_text(vertices, GOOD_POLYS).encode()
    if ext == ".ply":
        return ply_ascii(vertices, GOOD_POLYS).encode()
    if ext == ".stl":
        return stl_ascii(_corners(vertices, GOOD_F)).encode()
    if ext == ".vtk":
        return legacy_vtk(vertices, GOOD_POLYS, binary=True)
    if ext == ".vtp":
        return vtp(vertices, GOOD_POLYS, encoding="ascii")
    raise AssertionError(ext)


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply", ".stl", ".vtk", ".vtp"])
def test_nan_coordinate(tmp_path, ext):
    path = tmp_path / f"nan{ext}"
    path.write_bytes(_nan_file(ext))
    expect_mesh_error(path, "non-finite")


def _out_of_range_file(ext: str) -> bytes:
    polys = [list(p) for p in GOOD_POLYS]
    polys[1][2] = len(GOOD_V) + 5
    return {
        ".obj": lambda: obj_text(GOOD_V, polys).encode(),
        ".off": lambda: off_text(GOOD_V, polys).encode(),
        ".ply": lambda: ply_ascii(GOOD_V, polys).encode(),
        ".vtk": lambda: legacy_vtk(GOOD_V, polys),
        ".vtp": lambda: vtp(GOOD_V, polys, compressed=True),
    }[ext]()


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply", ".vtk", ".vtp"])
def test_face_index_out_of_range(tmp_path, ext):
    path = tmp_path / f"range{ext}"
    path.write_bytes(_out_of_range_file(ext))
    expect_mesh_error(path, str(len(GOOD_V) + (6 if ext in (".obj", ".off") else 5)))


def test_text_formats_name_the_line_of_a_nan(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("# header\nv 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n")
    expect_mesh_error(path, "line 3", "non-finite")
    path = tmp_path / "nan.off"
    path.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 inf 0\n3 0 1 2\n")
    expect_mesh_error(path, "line 5", "non-finite")


def test_obj_out_of_range_names_the_line(tmp_path):
    path = tmp_path / "range.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n")
    expect_mesh_error(path, "line 5", "vertex 4", "3 vertices")


def test_obj_zero_and_bad_indices(tmp_path):
    path = tmp_path / "zero.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
    expect_mesh_error(path, "line 4", "index 0")
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n")
    expect_mesh_error(path, "line 4", "'x'")
    path.write_text("v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n")
    expect_mesh_error(path, "line 2", "'zero'")


def _lines_only(ext: str) -> bytes:
    v = GOOD_V
    return {
        ".obj": lambda: (obj_text(v, []) + "l 1 2 3\nl 3 4\n").encode(),
        ".off": lambda: off_text(v, []).encode(),
        ".ply": lambda: (
            ply_ascii(v, [])
            .encode()
            .replace(b"element face 0\n", b"")
            .replace(b"property list uchar int vertex_indices\n", b"")
        ),
        ".vtk": lambda: legacy_vtk(v, [], lines=[[0, 1, 2], [2, 3]]),
        ".vtp": lambda: vtp(v, [], lines=[[0, 1, 2], [2, 3]]),
        ".stl": lambda: stl_binary(np.zeros((0, 3, 3))),
    }[ext]()


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply", ".vtk", ".vtp", ".stl"])
def test_lines_or_points_only(tmp_path, ext):
    path = tmp_path / f"lines{ext}"
    path.write_bytes(_lines_only(ext))
    expect_mesh_error(path, "no triangles or polygons")


def test_points_only_obj_and_line_only_vtu(tmp_path):
    import meshio

    path = tmp_path / "cloud.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\np 1 2 3\n")
    expect_mesh_error(path, "no triangles or polygons")
    meshio.write(tmp_path / "lines.vtu", meshio.Mesh(GOOD_V, [("line", np.array([[0, 1]]))]))
    expect_mesh_error(tmp_path / "lines.vtu", "no triangles or polygons", "line")


@pytest.mark.parametrize(
    ("name", "content", "words"),
    [
        ("short.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n", ["end_header"]),
        ("fake.ply", b"hello world\n", ["not a ply"]),
        ("fake.off", b"hello\n1 2 3\n", ["not an off"]),
        ("fake.vtk", b"hello\n", ["legacy vtk"]),
        ("fake.vtp", b"<html><body/></html>", ["not a vtk xml"]),
        ("bad.vtp", b"<VTKFile type='PolyData'><PolyData><Piece", ["xml"]),
        ("grid.vtp", b"<VTKFile type='ImageData'><ImageData/></VTKFile>", ["imagedata"]),
        ("fake.stl", b"hello", ["not an stl"]),
        ("fake.vtu", b"<VTKFile type='Unstructured", ["truncated xml"]),
        ("grid.vtu", b"<VTKFile type='PolyData'><PolyData/></VTKFile>", ["unstructuredgrid"]),
        ("two.obj", b"v 0 0 0\nv 1 0 0\nf 1 2\n", ["line 3", "at least 3"]),
        ("nofour.off", b"4OFF\n1 0 0\n0 0 0 0\n", ["not supported"]),
        ("bin.off", b"OFF BINARY\n1 0 0\n", ["binary off"]),
    ],
)
def test_malformed_files(tmp_path, name, content, words):
    path = tmp_path / name
    path.write_bytes(content)
    expect_mesh_error(path, *words)


def test_supported_read_lists_every_format():
    assert set(SUPPORTED_READ) == {
        ".obj",
        ".ply",
        ".stl",
        ".off",
        ".vtk",
        ".vtp",
        ".vtu",
        ".gltf",
        ".glb",
    }
    assert all(ext == ext.lower() and ext.startswith(".") for ext in SUPPORTED_READ)
