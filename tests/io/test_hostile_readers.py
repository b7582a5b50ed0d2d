"""Readers only read what they are given (issue 17): glTF URIs stay in the file's folder,
declared sizes are checked before reading, decompression is bounded by the header, counts and
coordinates by the limits of ``app.io.limits``, and every refusal is one line, no warning."""

from __future__ import annotations

import base64
import json
import os
import struct
import time
import warnings
import zlib

import numpy as np
import pytest

from app.core.errors import MeshError
from app.io import limits
from app.io.meshes import read_glb_targets, read_mesh
from tests.io.helpers import expect_mesh_error

V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4").tobytes()
I = np.array([0, 1, 2], dtype="<u4").tobytes()  # noqa: E741


def gltf(uri=None, byte_length=None, nodes=None) -> dict:
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(V + I) if byte_length is None else byte_length}],
        "bufferViews": [
            {"buffer": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 12},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5125, "count": 3, "type": "SCALAR"},
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "nodes": nodes or [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
    }
    if uri is not None:
        doc["buffers"][0]["uri"] = uri
    return doc


def glb(doc: dict, blob: bytes = V + I) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text
    body += struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def write(folder, doc, name="model.gltf"):
    path = folder / name
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture()
def folder(tmp_path):
    (tmp_path / "buffer.bin").write_bytes(V + I)
    sub = tmp_path / "scene"
    sub.mkdir()
    (sub / "buffer.bin").write_bytes(V + I)
    return sub


def test_a_buffer_beside_the_file_and_a_data_uri_are_read(folder):
    assert read_mesh(write(folder, gltf("buffer.bin"))).n_vertices == 3
    data = "data:application/octet-stream;base64," + base64.b64encode(V + I).decode()
    assert read_mesh(write(folder, gltf(data), "inline.gltf")).n_vertices == 3


@pytest.mark.parametrize(
    "uri, words",
    [
        ("/etc/passwd", ["absolute path"]),
        ("../../../../../../../etc/passwd", ["outside the glTF file's folder"]),
        ("%2E%2E/%2E%2E/%2E%2E/%2E%2E/etc/passwd", ["outside"]),
        ("..\\..\\..\\..\\etc\\passwd", ["outside"]),
        ("../buffer.bin", ["outside"]),  # a real file, one folder up: still refused
        ("/dev/zero", ["absolute path"]),
        ("http://example.com/b.bin", ["URL"]),
        ("file:///etc/passwd", ["URL"]),
        ("C:\\Windows\\win.ini", ["absolute path"]),
    ],
)
def test_a_buffer_uri_outside_the_folder_is_refused_unread(folder, uri, words):
    expect_mesh_error(write(folder, gltf(uri)), "buffer 0", *words)


def test_links_out_of_the_folder_and_devices_are_refused(folder):
    os.symlink("/etc/passwd", folder / "passwd.bin")
    expect_mesh_error(write(folder, gltf("passwd.bin")), "outside")
    os.symlink("/dev/zero", folder / "zero.bin")
    start = time.perf_counter()
    expect_mesh_error(write(folder, gltf("zero.bin", 1 << 20), "zero.gltf"), "outside")
    assert time.perf_counter() - start < 1.0
    os.mkfifo(folder / "pipe.bin")  # reading it would wait for ever
    expect_mesh_error(write(folder, gltf("pipe.bin", 36), "pipe.gltf"), "not a regular file")


def test_an_image_uri_outside_the_folder_is_refused(folder):
    doc = gltf("buffer.bin")
    doc["images"] = [{"uri": "../../../../etc/hostname"}]
    expect_mesh_error(write(folder, doc), "image 0", "outside")


def test_byte_length_is_checked_against_the_file_before_reading(folder):
    expect_mesh_error(write(folder, gltf("buffer.bin", 1 << 30)), "48 bytes", "declares")
    expect_mesh_error(write(folder, gltf("buffer.bin", 1 << 45), "big.gltf"), "limit")
    short = "data:application/octet-stream;base64," + base64.b64encode(V[:20]).decode()
    expect_mesh_error(write(folder, gltf(short), "short.gltf"), "data URI holds 20 bytes")


def test_a_large_data_uri_is_decoded_only_as_far_as_declared(folder):
    payload = base64.b64encode(V + I).decode() + "A" * (8 << 20)
    path = write(folder, gltf("data:application/octet-stream;base64," + payload))
    start = time.perf_counter()
    assert read_mesh(path).n_vertices == 3
    assert time.perf_counter() - start < 2.0
    expect_mesh_error(write(folder, gltf("data:;base64," + payload, 1 << 40), "x.gltf"), "limit")


def test_accessor_counts_are_limited_before_allocating(folder):
    doc = gltf("buffer.bin")
    doc["accessors"][0] = {"componentType": 5126, "count": 10**12, "type": "VEC3"}
    message = expect_mesh_error(write(folder, doc), "accessor 0 count", "limit")
    assert str(limits.MAX_VERTICES) in message


@pytest.mark.parametrize("key, value", [("matrix", [float("nan")] + [0.0] * 15),
                                        ("translation", [0, float("inf"), 0]),
                                        ("scale", [1e300, 1e300, 1e300])])  # fmt: skip
def test_a_broken_node_transform_is_one_line_and_no_warning(tmp_path, key, value):
    path = tmp_path / "node.glb"
    path.write_bytes(glb(gltf(nodes=[{"mesh": 0, key: value}])))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(MeshError) as info:
            read_mesh(path)
        with pytest.raises(MeshError):
            read_glb_targets(path)
    assert "\n" not in str(info.value) and not caught, [str(w.message) for w in caught]


# ------------------------------------------------------------------------ VTK XML bombs


def compressed(block: bytes, n_blocks: int, declared: int) -> bytes:
    header = struct.pack("<III", n_blocks, declared, 0)
    return header + struct.pack(f"<{n_blocks}I", *[len(block)] * n_blocks) + block * n_blocks


def vtp(appended: bytes, compressor: str = "vtkZLibDataCompressor") -> bytes:
    return (
        (
            '<?xml version="1.0"?><VTKFile type="PolyData" version="1.0" header_type="UInt32" '
            f'compressor="{compressor}"><PolyData><Piece NumberOfPoints="4" NumberOfPolys="1">'
            '<Points><DataArray type="Float32" NumberOfComponents="3" format="appended" '
            'offset="0"/>'
            '</Points><Polys><DataArray type="Int32" Name="connectivity" format="ascii">0 1 2'
            '</DataArray><DataArray type="Int32" Name="offsets" format="ascii">3</DataArray>'
            '</Polys></Piece></PolyData><AppendedData encoding="raw">_'
        ).encode()
        + appended
        + b"</AppendedData></VTKFile>"
    )


ZEROS = zlib.compress(bytes(1 << 20), 9)  # 1 MiB in about 1 KiB


def test_a_zlib_bomb_is_refused_by_its_header_before_inflating(tmp_path):
    path = tmp_path / "bomb.vtp"
    path.write_bytes(vtp(compressed(ZEROS, 2048, 1 << 20)))  # 2 GiB, honestly declared
    start = time.perf_counter()
    expect_mesh_error(path, "announces", "limit")
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize("method", ["zlib", "lzma"])
def test_a_block_that_inflates_beyond_its_header_is_stopped_there(tmp_path, method):
    import lzma

    block = ZEROS if method == "zlib" else lzma.compress(bytes(1 << 20), preset=1)
    compressor = "vtkZLibDataCompressor" if method == "zlib" else "vtkLZMADataCompressor"
    path = tmp_path / "lying.vtp"
    path.write_bytes(vtp(compressed(block, 2048, 48), compressor))  # claims 48 bytes a block
    start = time.perf_counter()
    expect_mesh_error(path, "beyond the 48 bytes")
    assert time.perf_counter() - start < 1.0


def test_inflater_stops_at_the_declared_size():
    inflater = limits.Inflater("zlib")
    assert inflater.block(zlib.compress(b"abc" * 10), 30, "x") == b"abc" * 10
    with pytest.raises(limits.FormatProblem, match="beyond the 5 bytes"):
        limits.Inflater("zlib").block(ZEROS, 5, "x")


def test_a_vtu_bomb_is_refused_before_meshio_inflates_it(tmp_path):
    body = (
        b'<?xml version="1.0"?><VTKFile type="UnstructuredGrid" version="1.0" '
        b'header_type="UInt32" compressor="vtkZLibDataCompressor"><UnstructuredGrid>'
        b'<Piece NumberOfPoints="4" NumberOfCells="1"><Points><DataArray type="Float32" '
        b'NumberOfComponents="3" format="appended" offset="0"/></Points></Piece>'
        b'</UnstructuredGrid><AppendedData encoding="raw">_'
    )
    path = tmp_path / "bomb.vtu"
    path.write_bytes(body + compressed(ZEROS, 2048, 48) + b"</AppendedData></VTKFile>")
    expect_mesh_error(path, "beyond")


# ---------------------------------------------------------------- files and coordinates


def test_devices_pipes_and_oversized_files_are_not_read(tmp_path):
    os.symlink("/dev/zero", tmp_path / "zero.obj")
    expect_mesh_error(tmp_path / "zero.obj", "not a regular file")
    os.mkfifo(tmp_path / "pipe.ply")
    expect_mesh_error(tmp_path / "pipe.ply", "not a regular file")
    with open(tmp_path / "sparse.stl", "wb") as f:
        f.truncate(limits.MAX_FILE_BYTES + 1)
    expect_mesh_error(tmp_path / "sparse.stl", "limit of 1 GiB")


@pytest.mark.parametrize("scale, words", [(1e300, ["beyond the limit"]),
                                          (1e-300, ["less than the limit"])])  # fmt: skip
def test_a_mesh_out_of_the_engines_range_is_refused(tmp_path, scale, words):
    path = tmp_path / "scaled.obj"
    path.write_text(f"v 0 0 0\nv {scale!r} 0 0\nv 0 {scale!r} 0\nf 1 2 3\n")
    expect_mesh_error(path, *words)


def test_header_counts_beyond_the_limits_are_refused(tmp_path):
    path = tmp_path / "count.ply"
    path.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n" + bytes(64)
    )
    expect_mesh_error(path, "limit")
    path = tmp_path / "count.vtk"
    path.write_text(
        "# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 10000000000000 float\n"
    )
    expect_mesh_error(path, "POINTS", "limit")
