"""A corpus of hostile and broken inputs, written into a folder (issue 17).

:func:`build` writes a small valid workspace (a landmarked face, a recorded library, picks, an
example blendshape, a residual file) and, beside it, every bad input: meshes of each format,
glTF files pointing outside their folder or at devices, decompression bombs, documents with
``NaN``, infinities and numbers beyond the limits, projects, residual archives. Each
:class:`Case` says which finding of the issue it covers. :mod:`tests.hostile.runner` runs every
case through every command and loader that reads its kind.

Nothing here reads outside the repository; devices are reached only through links and paths
the readers must refuse (``/dev/zero``, ``/etc/passwd``), never opened by the corpus itself.
"""

from __future__ import annotations

import base64
import io
import json
import lzma
import os
import shutil
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
FACE = ROOT / "tests" / "data" / "meshes" / "mediapipe_canonical_face_model.obj"

# the findings of issue 17 a case can cover
FINDINGS = {
    "read-outside": "a glTF buffer or image uri outside the file's folder, a URL or a device",
    "byte-length": "a buffer's byteLength beyond its file or data URI",
    "bomb": "a decompression bomb (VTP/VTU zlib or lzma blocks, residual archives)",
    "allocation": "a header count that would allocate beyond the limits",
    "non-finite": "NaN or infinity in a document or a mesh",
    "overflow": "sizes that overflow the engine (a mesh scaled by 1e300, numbers beyond 1e12)",
    "one-line": "warnings or several lines beside an error",
    "malformed": "truncated, malformed or mistyped files",
    "not-a-file": "devices, pipes, folders and links where a file is expected",
}


@dataclass
class Case:
    """One bad input.

    Attributes
    ----------
    name : str
        ``kind/what``, unique.
    kind : str
        ``mesh``, ``library``, ``landmarks``, ``project`` or ``residuals``: what reads it.
    path : Path
        The file (or link, pipe, folder) to give the command.
    finding : str
        The key of :data:`FINDINGS` it covers.
    valid : bool
        A hard but valid input: success is right as well (never a traceback or exit 1, and
        a refusal is still one line).
    doc : object, optional
        For JSON kinds: the parsed document, so a project can embed it.
    """

    name: str
    kind: str
    path: Path
    finding: str
    valid: bool = False
    doc: object = None
    fmt: str = ""  # mesh format (extension), "" for the other kinds
    ok_for: tuple = ()  # commands that may accept it (they cannot tell it is bad)
    extra: dict = field(default_factory=dict)


@dataclass
class Workspace:
    """The valid files the bad ones are combined with."""

    folder: Path
    face: Path
    landmarks: Path
    landmarks_doc: dict
    library: Path
    library_doc: dict
    picks: Path
    examples: Path
    residuals: Path
    store: Path
    out: Path


# ------------------------------------------------------------------------------ workspace


def _workspace(folder: Path) -> Workspace:
    from app.core.mesh import TriMesh
    from app.io.meshes import read_mesh, write_obj
    from app.model.capture.residuals import CaptureResiduals, ResidualField
    from app.model.catalog import default_catalog
    from app.model.cloning import record_library
    from app.model.landmarks import landmarks_to_dict, save_landmarks
    from app.model.library import library_from_dict, save_library
    from tests.conftest import landmark_points, make_character, small_library_doc

    good = folder / "good"
    good.mkdir(parents=True)
    face = good / "face.obj"
    shutil.copy(FACE, face)
    mesh = read_mesh(face)
    char = make_character(mesh, landmark_points(mesh), "face")
    lpath = good / "face.landmarks.json"
    save_landmarks(lpath, char.landmarks, face.name)
    lib, _ = record_library(library_from_dict(small_library_doc(), "t", default_catalog()), char)
    libpath = good / "library.json"
    save_library(libpath, lib)
    picks = good / "picks.landmarks.json"
    some = {c: char.landmarks[c] for c in ("ex_r", "ex_l", "prn", "ch_r", "ch_l", "gn")}
    from app.model.landmarks import LandmarkSet

    save_landmarks(picks, LandmarkSet(points=some), face.name)
    examples = good / "examples"
    examples.mkdir()
    moved = mesh.vertices.copy()
    moved[:, 1] += 0.01 * np.sin(moved[:, 0])
    write_obj(examples / "smile.obj", TriMesh(moved, mesh.faces, "smile.obj"))
    residuals = good / "library.residuals.npz"
    lms = {c: np.asarray(sp.point, dtype=float) for c, sp in char.landmarks.items()}
    f = ResidualField(np.zeros((4, 3)) + np.arange(4)[:, None], np.full((4, 3), 0.01))
    residuals.write_bytes(CaptureResiduals(lms, {"smile": f}).to_bytes())
    from app.model.capture.residuals import STORE_FORMAT, KeptResidual, residuals_to_bytes

    store = good / "store.residuals.npz"
    store.write_bytes(residuals_to_bytes(STORE_FORMAT, {"k": KeptResidual(f, lms)}))
    out = folder / "out"
    out.mkdir()
    return Workspace(
        folder,
        face,
        lpath,
        landmarks_to_dict(char.landmarks, face.name),
        libpath,
        json.loads(libpath.read_text()),
        picks,
        examples,
        residuals,
        store,
        out,
    )


# ---------------------------------------------------------------------------------- meshes


def _tri_bytes() -> tuple[bytes, bytes]:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5]], dtype="<f4")
    i = np.array([0, 1, 2, 1, 3, 2], dtype="<u4")
    return v.tobytes(), i.tobytes()


def _gltf(uri=None, byte_length=None, **over) -> dict:
    v, i = _tri_bytes()
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(v) + len(i) if byte_length is None else byte_length}],
        "bufferViews": [
            {"buffer": 0, "byteLength": len(v)},
            {"buffer": 0, "byteOffset": len(v), "byteLength": len(i)},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5125, "count": 6, "type": "SCALAR"},
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }
    if uri is not None:
        doc["buffers"][0]["uri"] = uri
    for key, value in over.items():
        doc[key] = value
    return doc


def _glb(doc: dict, blob: bytes, length: int | None = None) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(blob), b"BIN\0")
    body += blob
    total = 12 + len(body)
    return struct.pack("<4sII", b"glTF", 2, total if length is None else length) + body


def _vtp(points_element: str, polys: str = "", appended: bytes | None = None, **root) -> bytes:
    n_points = root.pop("_n", 4)
    attrs = " ".join(f'{k}="{v}"' for k, v in root.items())
    text = (
        f'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" {attrs}>\n'
        f'<PolyData><Piece NumberOfPoints="{n_points}" NumberOfPolys="2">'
        f"<Points>{points_element}</Points><Polys>{polys or _POLYS}</Polys></Piece></PolyData>"
    )
    if appended is not None:
        return (
            text.encode()
            + b'\n<AppendedData encoding="raw">_'
            + appended
            + b"</AppendedData></VTKFile>\n"
        )
    return (text + "</VTKFile>\n").encode()


_POLYS = (
    '<DataArray type="Int32" Name="connectivity" format="ascii">0 1 2 1 3 2</DataArray>'
    '<DataArray type="Int32" Name="offsets" format="ascii">3 6</DataArray>'
)


def _compressed_array(block: bytes, n_blocks: int, declared_block: int, last: int = 0) -> bytes:
    """A VTK compressed binary array, raw (appended): a UInt32 header of ``n_blocks`` blocks of
    ``declared_block`` bytes, each the same compressed ``block``."""
    header = struct.pack("<III", n_blocks, declared_block, last)
    header += struct.pack(f"<{n_blocks}I", *([len(block)] * n_blocks))
    return header + block * n_blocks


def _write(path: Path, data: bytes | str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        path.write_text(data)
    else:
        path.write_bytes(data)
    return path


def _mesh_cases(ws: Workspace, d: Path) -> list[Case]:
    from app.io.meshes import read_mesh

    cases: list[Case] = []
    v, i = _tri_bytes()
    blob = v + i

    def add(name, path, finding, valid=False, **extra):
        lm = path.with_name(path.name.split(".")[0] + ".landmarks.json")
        if not lm.exists() and not lm.is_symlink():
            shutil.copy(ws.landmarks, lm)
        cases.append(
            Case(f"mesh/{name}", "mesh", path, finding, valid, fmt=path.suffix, extra=extra)
        )

    def gl(name, doc, finding, **files):
        folder = d / "gltf" / name
        folder.mkdir(parents=True)
        for fname, data in files.items():
            _write(folder / fname.replace("__", "."), data)
        add(name, _write(folder / "model.gltf", json.dumps(doc)), finding)

    # --- glTF reading outside its folder (the first finding)
    gl("uri-absolute", _gltf("/etc/passwd"), "read-outside")
    gl("uri-parent", _gltf("../../../../../../../../etc/passwd"), "read-outside")
    gl("uri-parent-encoded", _gltf("%2E%2E/%2E%2E/%2E%2E/%2E%2E/etc/passwd"), "read-outside")
    gl("uri-dev-zero", _gltf("/dev/zero", 1 << 20), "read-outside")
    gl("uri-proc", _gltf("/proc/self/environ"), "read-outside")
    gl("uri-http", _gltf("http://example.com/buffer.bin"), "read-outside")
    gl("uri-file-url", _gltf("file:///etc/passwd"), "read-outside")
    gl("uri-windows-drive", _gltf("C:\\Windows\\win.ini", 36), "read-outside")
    gl("uri-unc", _gltf("\\\\server\\share\\b.bin", 36), "read-outside")
    gl("uri-backslash-parent", _gltf("..\\..\\..\\etc\\passwd", 36), "read-outside")
    gl("uri-nul", _gltf("buffer.bin%00.png"), "read-outside", buffer__bin=blob)
    gl("uri-empty", _gltf(""), "read-outside")
    gl("uri-not-string", _gltf(12), "read-outside")
    gl("uri-folder", _gltf("sub"), "not-a-file", sub__keep=b"")
    folder = d / "gltf" / "uri-link-out"
    folder.mkdir(parents=True)
    os.symlink("/etc/passwd", folder / "buffer.bin")
    add(
        "uri-link-out",
        _write(folder / "model.gltf", json.dumps(_gltf("buffer.bin"))),
        "read-outside",
    )
    folder = d / "gltf" / "uri-link-dev"
    folder.mkdir(parents=True)
    os.symlink("/dev/zero", folder / "zero.bin")
    add(
        "uri-link-dev",
        _write(folder / "model.gltf", json.dumps(_gltf("zero.bin", 1 << 20))),
        "read-outside",
    )
    folder = d / "gltf" / "uri-fifo"
    folder.mkdir(parents=True)
    os.mkfifo(folder / "pipe.bin")
    add("uri-fifo", _write(folder / "model.gltf", json.dumps(_gltf("pipe.bin", 36))), "not-a-file")
    image_doc = _gltf("buffer.bin", images=[{"uri": "/etc/passwd"}])
    gl("image-absolute", image_doc, "read-outside", buffer__bin=blob)
    image_doc = _gltf("buffer.bin", images=[{"uri": "../../../../../etc/hostname"}])
    gl("image-parent", image_doc, "read-outside", buffer__bin=blob)
    # --- byteLength against the file and the data URI
    gl("byte-length-beyond-file", _gltf("buffer.bin", 1 << 30), "byte-length", buffer__bin=blob)
    gl("byte-length-huge", _gltf("buffer.bin", 1 << 45), "byte-length", buffer__bin=blob)
    gl("byte-length-negative", _gltf("buffer.bin", -5), "byte-length", buffer__bin=blob)
    gl("byte-length-text", _gltf("buffer.bin", "lots"), "byte-length", buffer__bin=blob)
    short = "data:application/octet-stream;base64," + base64.b64encode(blob[:20]).decode()
    gl("data-uri-short", _gltf(short), "byte-length")
    big = "data:application/octet-stream;base64," + "A" * (8 << 20)
    gl("data-uri-8mb-declares-1tb", _gltf(big, 1 << 40), "byte-length")
    gl("data-uri-not-base64", _gltf("data:application/octet-stream;base64,@@@@" * 20), "malformed")
    # --- allocation by counts
    doc = _gltf("buffer.bin")
    doc["accessors"][0] = {"componentType": 5126, "count": 10**12, "type": "VEC3"}
    gl("accessor-count-no-view", doc, "allocation", buffer__bin=blob)
    doc = _gltf("buffer.bin")
    doc["accessors"][0]["count"] = 2**62
    gl("accessor-count-huge", doc, "allocation", buffer__bin=blob)
    doc = _gltf("buffer.bin")
    doc["accessors"][0]["sparse"] = {
        "count": 10**11,
        "indices": {"bufferView": 1, "componentType": 5125},
        "values": {"bufferView": 0},
    }
    gl("sparse-count-huge", doc, "allocation", buffer__bin=blob)
    # --- non-finite transforms and positions (numpy's warnings beside the error)
    for key, value in (
        ("matrix", [float("nan")] + [0.0] * 15),
        ("rotation", [0.0, 0.0, float("inf"), 1.0]),
        ("scale", [1e308, 1e308, float("nan")]),
        ("translation", [0.0, float("-inf"), 0.0]),
    ):
        doc = _gltf()
        doc["nodes"] = [{"mesh": 0, key: value}]
        name = f"glb-node-{key}-non-finite"
        add(name, _write(d / "glb" / f"{name}.glb", _glb(doc, blob)), "one-line")
    doc = _gltf()
    doc["nodes"] = [{"mesh": 0, "scale": [1e300, 1e300, 1e300]}]
    add("glb-node-scale-1e300", _write(d / "glb" / "scale300.glb", _glb(doc, blob)), "overflow")
    nan_v = np.frombuffer(v, dtype="<f4").copy()
    nan_v[4] = np.nan
    add(
        "glb-nan-position",
        _write(d / "glb" / "nanpos.glb", _glb(_gltf(), nan_v.tobytes() + i)),
        "non-finite",
    )
    doc = _gltf()
    doc["nodes"] = [{"mesh": 0, "children": [1]}, {"children": [0]}]
    add("glb-node-cycle", _write(d / "glb" / "cycle.glb", _glb(doc, blob)), "malformed")
    add("glb-truncated", _write(d / "glb" / "trunc.glb", _glb(_gltf(), blob)[:-20]), "malformed")
    add(
        "glb-length-lies",
        _write(d / "glb" / "lies.glb", _glb(_gltf(), blob, length=1 << 31)),
        "malformed",
    )
    add(
        "glb-bad-json",
        _write(
            d / "glb" / "badjson.glb",
            b"glTF" + struct.pack("<II", 2, 40) + struct.pack("<I4s", 20, b"JSON") + b"{" * 20,
        ),
        "malformed",
    )
    add("glb-header-only", _write(d / "glb" / "short.glb", b"glTF\x02\x00"), "malformed")
    doc = _gltf()
    doc["extensionsUsed"] = ["KHR_draco_mesh_compression"]
    add("glb-draco", _write(d / "glb" / "draco.glb", _glb(doc, blob)), "malformed")
    doc = _gltf()
    doc["accessors"][1]["count"] = 5
    add("glb-index-count", _write(d / "glb" / "indexcount.glb", _glb(doc, blob)), "malformed")
    bad_i = np.array([0, 1, 2, 1, 3, 99], dtype="<u4").tobytes()
    add(
        "glb-index-range",
        _write(d / "glb" / "indexrange.glb", _glb(_gltf(), v + bad_i)),
        "malformed",
    )
    # --- VTP bombs and lies (checked against the header before inflating, and while)
    zeros = zlib.compress(bytes(1 << 20), 9)  # 1 MiB of zeros in about 1 KiB
    pts = '<DataArray type="Float32" NumberOfComponents="3" format="appended" offset="0"/>'
    zlib_root = {"header_type": "UInt32", "compressor": "vtkZLibDataCompressor"}
    lzma_root = {"header_type": "UInt32", "compressor": "vtkLZMADataCompressor"}
    honest = _compressed_array(zeros, 2048, 1 << 20)  # declares 2 GiB, honestly
    add(
        "vtp-zlib-bomb-2gib",
        _write(d / "vtp" / "bomb.vtp", _vtp(pts, appended=honest, **zlib_root)),
        "bomb",
    )
    lying = _compressed_array(zeros, 2048, 48)  # declares 48 bytes a block, inflates to 1 MiB
    add(
        "vtp-zlib-bomb-lying",
        _write(d / "vtp" / "lying.vtp", _vtp(pts, appended=lying, **zlib_root)),
        "bomb",
    )
    lz = lzma.compress(bytes(1 << 20), preset=1)
    honest = _compressed_array(lz, 3200, 1 << 20)
    add(
        "vtp-lzma-bomb-3gib",
        _write(d / "vtp" / "lzma.vtp", _vtp(pts, appended=honest, **lzma_root)),
        "bomb",
    )
    lying = _compressed_array(lz, 3200, 48)
    add(
        "vtp-lzma-bomb-lying",
        _write(d / "vtp" / "lzmalying.vtp", _vtp(pts, appended=lying, **lzma_root)),
        "bomb",
    )
    b64 = base64.b64encode(_compressed_array(zeros, 64, 16)).decode()
    inline = f'<DataArray type="Float32" NumberOfComponents="3" format="binary">{b64}</DataArray>'
    add(
        "vtp-zlib-inline-lying", _write(d / "vtp" / "inline.vtp", _vtp(inline, **zlib_root)), "bomb"
    )
    add(
        "vtp-corrupt-block",
        _write(
            d / "vtp" / "corrupt.vtp",
            _vtp(pts, appended=_compressed_array(b"notzlib!", 1, 48), **zlib_root),
        ),
        "malformed",
    )
    ascii_pts = (
        '<DataArray type="Float32" NumberOfComponents="3" format="ascii">'
        "0 0 0 1 0 0 0 1 0 1 1 nan</DataArray>"
    )
    add("vtp-nan-point", _write(d / "vtp" / "nan.vtp", _vtp(ascii_pts)), "non-finite")
    add(
        "vtp-points-count-huge",
        _write(d / "vtp" / "count.vtp", _vtp(ascii_pts, _n=10**13)),
        "allocation",
    )
    add("vtp-truncated-xml", _write(d / "vtp" / "trunc.vtp", _vtp(ascii_pts)[:150]), "malformed")
    add(
        "vtp-compressor-unknown",
        _write(d / "vtp" / "unknown.vtp", _vtp(ascii_pts, compressor="vtkLZ4DataCompressor")),
        "malformed",
    )
    # --- VTU through meshio: the same bombs must be refused before meshio inflates them
    vtu = (
        b'<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" '
        b'header_type="UInt32" compressor="vtkZLibDataCompressor">\n<UnstructuredGrid>'
        b'<Piece NumberOfPoints="4" NumberOfCells="1"><Points>'
        b'<DataArray type="Float32" NumberOfComponents="3" format="appended" offset="0"/>'
        b"</Points><Cells>"
        b'<DataArray type="Int32" Name="connectivity" format="ascii">0 1 2</DataArray>'
        b'<DataArray type="Int32" Name="offsets" format="ascii">3</DataArray>'
        b'<DataArray type="UInt8" Name="types" format="ascii">5</DataArray>'
        b"</Cells></Piece></UnstructuredGrid>\n"
    )
    for name, data in (
        ("vtu-zlib-bomb-2gib", _compressed_array(zeros, 2048, 1 << 20)),
        ("vtu-zlib-bomb-lying", _compressed_array(zeros, 2048, 48)),
    ):
        body = vtu + b'<AppendedData encoding="raw">_' + data + b"</AppendedData></VTKFile>\n"
        add(name, _write(d / "vtu" / f"{name}.vtu", body), "bomb")
    # --- legacy VTK
    legacy = "# vtk DataFile Version 3.0\nx\n{enc}\nDATASET POLYDATA\n"
    add(
        "vtk-points-count-huge",
        _write(
            d / "vtk" / "count.vtk",
            legacy.format(enc="ASCII") + "POINTS 100000000000 float\n0 0 0\n",
        ),
        "allocation",
    )
    add(
        "vtk-polygons-count-huge",
        _write(
            d / "vtk" / "polys.vtk",
            legacy.format(enc="ASCII")
            + "POINTS 3 float\n0 0 0 1 0 0 0 1 0\nPOLYGONS 99999999999 4\n3 0 1 2\n",
        ),
        "allocation",
    )
    add(
        "vtk-nan",
        _write(
            d / "vtk" / "nan.vtk",
            legacy.format(enc="ASCII")
            + "POINTS 3 float\n0 0 0 1 nan 0 0 1 0\nPOLYGONS 1 4\n3 0 1 2\n",
        ),
        "non-finite",
    )
    add(
        "vtk-binary-truncated",
        _write(
            d / "vtk" / "bin.vtk",
            legacy.format(enc="BINARY").encode() + b"POINTS 3 float\n" + b"\0" * 10,
        ),
        "malformed",
    )
    add(
        "vtk-1e300",
        _write(
            d / "vtk" / "big.vtk",
            legacy.format(enc="ASCII")
            + "POINTS 3 double\n0 0 0 1e300 0 0 0 1e300 0\nPOLYGONS 1 4\n3 0 1 2\n",
        ),
        "overflow",
    )
    # --- OBJ: the face scaled far beyond and below the engine's range, non-finite, broken
    face = read_mesh(ws.face)

    def face_obj(name, vertices, finding, faces=None, valid=False):
        path = d / "obj" / name / "face.obj"
        path.parent.mkdir(parents=True)
        text = "\n".join(f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist())
        f = face.faces if faces is None else faces
        text += "\n" + "\n".join(f"f {a} {b} {c}" for a, b, c in (f + 1).tolist()) + "\n"
        path.write_text(text)
        lm = json.loads(ws.landmarks.read_text())
        scale = float(np.abs(vertices).max() / max(np.abs(face.vertices).max(), 1e-300))
        if np.isfinite(scale) and 0 < scale and faces is None:
            for entry in lm["landmarks"].values():
                entry["point"] = [p * scale for p in entry["point"]]
        path.with_name("face.landmarks.json").write_text(json.dumps(lm))
        add(name, path, finding, valid)

    face_obj("scaled-1e300", face.vertices * 1e300, "overflow")
    face_obj("scaled-1e200", face.vertices * 1e200, "overflow")
    face_obj("scaled-1e15", face.vertices * 1e15, "overflow")
    face_obj("scaled-1e-300", face.vertices * 1e-300, "overflow")
    face_obj("scaled-1e-320", face.vertices * 1e-320, "overflow")
    moved = face.vertices.copy()
    moved[:, 0] += 1e13
    face_obj("far-away", moved, "overflow")
    nan = face.vertices.copy()
    nan[10, 1] = np.nan
    face_obj("nan-vertex", nan, "non-finite")
    inf = face.vertices.copy()
    inf[3, 2] = np.inf
    face_obj("inf-vertex", inf, "non-finite")
    # duplicate vertices (every triangle its own corners) and degenerate faces: valid meshes,
    # but commands on them printed numpy's warnings beside (or instead of) their one line
    corners = face.vertices[face.faces.reshape(-1)]
    face_obj(
        "duplicate-vertices", corners, "one-line", np.arange(len(corners)).reshape(-1, 3), True
    )
    degenerate = np.vstack([face.faces, np.repeat([[0, 0, 1], [2, 2, 2], [5, 6, 5]], 40, axis=0)])
    face_obj("degenerate-faces", face.vertices, "one-line", degenerate, True)
    collapsed = np.zeros_like(face.vertices)
    face_obj("all-vertices-coincide", collapsed, "overflow")
    obj = d / "obj" / "misc"
    add(
        "obj-index-range",
        _write(obj / "range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
        "malformed",
    )
    add(
        "obj-index-zero",
        _write(obj / "zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"),
        "malformed",
    )
    add(
        "obj-index-huge",
        _write(obj / "huge.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n"),
        "malformed",
    )
    add(
        "obj-text-coordinate",
        _write(obj / "text.obj", "v 0 zero 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
        "malformed",
    )
    add(
        "obj-1e400",
        _write(obj / "e400.obj", "v 0 0 1e400\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
        "non-finite",
    )
    add("obj-no-faces", _write(obj / "nofaces.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"), "malformed")
    add("obj-binary-junk", _write(obj / "junk.obj", bytes(range(256)) * 40), "malformed")
    add("obj-empty", _write(obj / "empty.obj", ""), "malformed")
    add("obj-whitespace", _write(obj / "blank.obj", "  \n\n \t\n"), "malformed")
    # --- PLY
    ply = d / "ply"
    head = (
        "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\n"
        "property float y\nproperty float z\nelement face {m}\n"
        "property list uchar int vertex_indices\nend_header\n"
    )
    add(
        "ply-vertex-count-huge",
        _write(ply / "count.ply", head.format(n=10**12, m=1).encode() + b"\0" * 64),
        "allocation",
    )
    add(
        "ply-face-count-huge",
        _write(
            ply / "faces.ply",
            head.format(n=3, m=10**12).encode() + np.zeros(9, "<f4").tobytes() + b"\3" + b"\0" * 12,
        ),
        "allocation",
    )
    add(
        "ply-truncated",
        _write(ply / "trunc.ply", head.format(n=3, m=1).encode() + b"\0" * 20),
        "malformed",
    )
    nanply = (
        np.array([0, 0, 0, 1, np.nan, 0, 0, 1, 0], "<f4").tobytes()
        + b"\3"
        + np.array([0, 1, 2], "<i4").tobytes()
    )
    add("ply-nan", _write(ply / "nan.ply", head.format(n=3, m=1).encode() + nanply), "non-finite")
    add(
        "ply-bad-format",
        _write(ply / "fmt.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n"),
        "malformed",
    )
    add(
        "ply-bad-count",
        _write(ply / "badcount.ply", "ply\nformat ascii 1.0\nelement vertex lots\nend_header\n"),
        "malformed",
    )
    # --- STL and OFF
    stl = d / "stl"
    add(
        "stl-truncated",
        _write(stl / "trunc.stl", b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 100),
        "malformed",
    )
    add(
        "stl-count-huge",
        _write(stl / "count.stl", b"\0" * 80 + struct.pack("<I", 2**32 - 1) + b"\0" * 50),
        "allocation",
    )
    rec = np.zeros(1, dtype=[("n", "<f4", 3), ("c", "<f4", (3, 3)), ("a", "<u2")])
    rec["c"] = [[0, 0, 0], [1, 0, 0], [0, np.inf, 0]]
    add(
        "stl-inf",
        _write(stl / "inf.stl", b"\0" * 80 + struct.pack("<I", 1) + rec.tobytes()),
        "non-finite",
    )
    add(
        "stl-ascii-broken",
        _write(
            stl / "ascii.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\nendsolid\n"
        ),
        "malformed",
    )
    off = d / "off"
    add("off-count-huge", _write(off / "count.off", "OFF\n100000000000 1 0\n0 0 0\n"), "allocation")
    add(
        "off-nan",
        _write(off / "nan.off", "OFF\n3 1 0\n0 0 0\n1 0 nan\n0 1 0\n3 0 1 2\n"),
        "non-finite",
    )
    add("off-truncated", _write(off / "trunc.off", "OFF\n3 1 0\n0 0 0\n"), "malformed")
    # --- not a file where a mesh file is expected
    nf = d / "notfile"
    nf.mkdir(parents=True)
    os.symlink("/dev/zero", nf / "zero.obj")
    add("link-to-dev-zero", nf / "zero.obj", "not-a-file")
    os.symlink("/dev/urandom", nf / "random.stl")
    add("link-to-dev-urandom", nf / "random.stl", "not-a-file")
    os.mkfifo(nf / "pipe.ply")
    add("fifo", nf / "pipe.ply", "not-a-file")
    (nf / "folder.obj").mkdir()
    add("folder", nf / "folder.obj", "not-a-file")
    add("missing", nf / "missing.glb", "not-a-file")
    add("unknown-extension", _write(nf / "mesh.xyz", "0 0 0\n"), "malformed")
    sparse = nf / "sparse.obj"
    with open(sparse, "wb") as f:
        f.truncate((1 << 30) + 1)  # 1 GiB of nothing on disk: refused by its size alone
    add("sparse-file-beyond-limit", sparse, "allocation")
    return cases


# -------------------------------------------------------------------------------- documents


def _doc_cases(ws: Workspace, d: Path) -> list[Case]:
    cases: list[Case] = []
    nan, inf = float("nan"), float("inf")

    def add(kind, name, finding, doc=None, text=None, path=None, ok_for=()):
        folder = d / kind
        folder.mkdir(parents=True, exist_ok=True)
        if path is None:
            path = folder / f"{name}.json"
            path.write_text(text if text is not None else json.dumps(doc))
        cases.append(Case(f"{kind}/{name}", kind, path, finding, doc=doc, ok_for=ok_for))

    def edited(base: dict, *where, value):
        doc = json.loads(json.dumps(base))
        node = doc
        for key in where[:-1]:
            node = node[key]
        node[where[-1]] = value
        return doc

    lib = ws.library_doc
    smile = next(i for i, e in enumerate(lib["expressions"]) if e["name"] == "smile")
    zone = ["expressions", smile, "zones", 0]
    prop = next(iter(lib["expressions"][smile]["proportions"]))
    neutral = next(iter(lib["base"]["neutral"]))
    lm = next(iter(lib["base"]["landmarks"]))
    for name, where, value, finding in (
        ("amount-nan", [*zone, "motion", "amount", "factor"], nan, "non-finite"),
        ("amount-inf", [*zone, "motion", "amount", "factor"], inf, "non-finite"),
        ("amount-1e300", [*zone, "motion", "amount", "factor"], 1e300, "overflow"),
        ("radius-nan", [*zone, "radius", "factor"], nan, "non-finite"),
        ("radius-1e200", [*zone, "radius", "factor"], 1e200, "overflow"),
        ("proportion-nan", ["expressions", smile, "proportions", prop], nan, "non-finite"),
        ("proportion-neg-inf", ["expressions", smile, "proportions", prop], -inf, "non-finite"),
        ("neutral-nan", ["base", "neutral", neutral], nan, "non-finite"),
        ("neutral-1e300", ["base", "neutral", neutral], 1e300, "overflow"),
        ("base-landmark-nan", ["base", "landmarks", lm, 1], nan, "non-finite"),
        ("offset-inf", [*zone, "centre", "offset"], [0.0, inf, 0.0], "non-finite"),
        ("shape-nan", [*zone, "shape"], [1.0, nan, 1.0], "non-finite"),
        ("huge-integer", [*zone, "radius", "factor"], 10**400, "overflow"),
    ):
        add("library", name, finding, edited(lib, *where, value=value))
    add(
        "library",
        "literal-1e400",
        "non-finite",
        text=json.dumps(lib).replace('"version": 1', '"version": 1e400', 1),
    )
    add(
        "library",
        "nested-deeply",
        "malformed",
        text='{"format": "expression-cloning/library", "x": ' + "[" * 5000 + "]" * 5000 + "}",
    )
    add("library", "nested-100k", "malformed", text="[" * 100_000 + "]" * 100_000)
    add("library", "not-json", "malformed", text="{format: library}")
    add("library", "empty", "malformed", text="")
    add(
        "library",
        "binary",
        "malformed",
        text=None,
        path=_write(d / "library" / "binary.json", bytes(range(256))),
    )
    add("library", "newer-version", "malformed", edited(lib, "version", value=99))
    add("library", "wrong-type", "malformed", edited(lib, "expressions", value={"a": 1}))
    add(
        "library",
        "unknown-landmark",
        "malformed",
        edited(lib, *zone, "centre", value={"landmark": "nope"}),
    )
    nf = d / "library"
    os.symlink("/dev/zero", nf / "zero.json")
    add("library", "link-to-dev-zero", "not-a-file", path=nf / "zero.json")
    os.mkfifo(nf / "pipe.json")
    add("library", "fifo", "not-a-file", path=nf / "pipe.json")
    with open(nf / "sparse.json", "wb") as f:
        f.truncate(300 << 20)
    add("library", "sparse-300mib", "allocation", path=nf / "sparse.json")

    lms = ws.landmarks_doc
    code = next(iter(lms["landmarks"]))
    for name, where, value, finding in (
        ("point-nan", ["landmarks", code, "point", 1], nan, "non-finite"),
        ("point-inf", ["landmarks", code, "point", 0], inf, "non-finite"),
        ("point-1e300", ["landmarks", code, "point", 2], 1e300, "overflow"),
        ("barycentric-nan", ["landmarks", code, "barycentric", 0], nan, "non-finite"),
        ("triangle-huge", ["landmarks", code, "triangle"], 10**30, "overflow"),
        ("barycentric-sum", ["landmarks", code, "barycentric"], [0.5, 0.5, 0.5], "malformed"),
        ("unknown-code", ["landmarks", "zz_top"], {"point": [0, 0, 0]}, "malformed"),
    ):
        add("landmarks", name, finding, edited(lms, *where, value=value))
    # validate has no mesh to check the triangle against: only the commands can refuse it
    doc = edited(lms, "landmarks", code, "triangle", value=10**6)
    add("landmarks", "triangle-out-of-range", "malformed", doc, ok_for=("validate",))
    add(
        "landmarks",
        "nested-deeply",
        "malformed",
        text='{"format": "expression-cloning/landmarks", "landmarks": '
        + "[" * 3000
        + "]" * 3000
        + "}",
    )
    add("landmarks", "not-json", "malformed", text="landmarks: yes")
    os.symlink("/dev/zero", d / "landmarks" / "zero.json")
    add("landmarks", "link-to-dev-zero", "not-a-file", path=d / "landmarks" / "zero.json")

    # --- projects (the base and a target on the good face, the library embedded)
    rel = os.path.relpath(ws.face, d / "project")
    project = {
        "format": "expression-cloning/project",
        "version": 1,
        "base": {"name": "base", "mesh": rel, "landmarks": lms},
        "targets": [{"name": "t", "mesh": rel, "landmarks": lms}],
        "library": lib,
    }
    proposal = {"point": lms["landmarks"][code]["point"], "confidence": 0.5, "source": "detected"}
    spare = "sto" if "sto" not in lms["landmarks"] else "tr"
    first = {k: v for k, v in lms["landmarks"].items() if k != spare}
    lms_minus = dict(lms, landmarks=first)
    for name, doc, finding in (
        (
            "proposal-confidence-nan",
            edited(
                project,
                "targets",
                0,
                value={
                    "name": "t",
                    "mesh": rel,
                    "landmarks": lms_minus,
                    "proposals": {spare: dict(proposal, confidence=nan)},
                },
            ),
            "non-finite",
        ),
        (
            "proposal-point-inf",
            edited(
                project,
                "targets",
                0,
                value={
                    "name": "t",
                    "mesh": rel,
                    "landmarks": lms_minus,
                    "proposals": {spare: dict(proposal, point=[0, inf, 0])},
                },
            ),
            "non-finite",
        ),
        (
            "library-amount-nan",
            edited(project, "library", *zone, "motion", "amount", "factor", value=nan),
            "non-finite",
        ),
        (
            "landmark-point-nan",
            edited(project, "base", "landmarks", "landmarks", code, "point", 0, value=nan),
            "non-finite",
        ),
        ("current-target-1e400", edited(project, "current_target", value=inf), "non-finite"),
        ("mesh-missing", edited(project, "base", "mesh", value="nowhere.obj"), "malformed"),
        ("mesh-is-dev-zero", edited(project, "base", "mesh", value="/dev/zero"), "not-a-file"),
    ):
        add("project", name, finding, doc)
    for name, npz, finding in (
        ("residuals-nan", "nan_store.npz", "non-finite"),
        ("residuals-bomb", "bomb_store.npz", "bomb"),
    ):
        add("project", name, finding, dict(project, residuals={"file": f"../residuals/{npz}"}))
    return cases


def _npz(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _zip_claiming(member: str, declared: int) -> bytes:
    """A zip whose one member announces ``declared`` uncompressed bytes (the headers' claim)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(member, b"\0" * 1000)
    data = bytearray(buf.getvalue())
    # local header: uncompressed size at offset 22; central directory entry: at offset 24
    struct.pack_into("<I", data, 22, min(declared, 0xFFFFFFFF))
    central = data.rfind(b"PK\x01\x02")
    struct.pack_into("<I", data, central + 24, min(declared, 0xFFFFFFFF))
    return bytes(data)


def _residual_cases(ws: Workspace, d: Path) -> list[Case]:
    from app.model.capture.residuals import RESIDUAL_FORMAT, STORE_FORMAT

    folder = d / "residuals"
    folder.mkdir(parents=True)
    cases = []
    lms = np.zeros((3, 3))
    good = {
        "format": np.array(RESIDUAL_FORMAT),
        "landmark_codes": np.array(["ex_r", "ex_l", "prn"]),
        "landmark_points": lms + np.eye(3),
        "name_0": np.array("smile"),
        "points_0": np.zeros((4, 3)),
        "vectors_0": np.full((4, 3), 0.01),
    }
    for name, key, value, finding in (
        ("points-nan", "points_0", np.array([[0, np.nan, 0]] * 4), "non-finite"),
        ("vectors-inf", "vectors_0", np.array([[0, 0, np.inf]] * 4), "non-finite"),
        ("landmarks-1e300", "landmark_points", np.full((3, 3), 1e300), "overflow"),
        ("landmarks-nan", "landmark_points", np.full((3, 3), np.nan), "non-finite"),
        ("shape-mismatch", "vectors_0", np.zeros((5, 3)), "malformed"),
    ):
        arrays = dict(good, **{key: value})
        path = _write(folder / f"{name}.npz", _npz(arrays))
        cases.append(Case(f"residuals/{name}", "residuals", path, finding))
    store = {
        "format": np.array(STORE_FORMAT),
        "count": np.array(1),
        "key_0": np.array("k"),
        "points_0": np.zeros((4, 3)),
        "vectors_0": np.full((4, 3), np.nan),
        "codes_0": np.array(["ex_r"]),
        "landmarks_0": np.zeros((1, 3)),
    }
    _write(folder / "nan_store.npz", _npz(store))
    _write(folder / "bomb_store.npz", _zip_claiming("points_0.npy", 3 << 30))
    path = _write(folder / "bomb.npz", _zip_claiming("points_0.npy", 3 << 30))
    cases.append(Case("residuals/zip-claims-3gib", "residuals", path, "bomb"))
    path = _write(folder / "pickle.npz", _npz({"format": np.array([object()], dtype=object)}))
    cases.append(Case("residuals/pickled-object", "residuals", path, "malformed"))
    path = _write(folder / "not-zip.npz", b"PK\x03\x04 this is not a zip at all")
    cases.append(Case("residuals/not-a-zip", "residuals", path, "malformed"))
    os.symlink("/dev/zero", folder / "zero.npz")
    cases.append(Case("residuals/link-to-dev-zero", "residuals", folder / "zero.npz", "not-a-file"))
    os.mkfifo(folder / "pipe.npz")
    cases.append(Case("residuals/fifo", "residuals", folder / "pipe.npz", "not-a-file"))
    return cases


def build(folder: Path) -> tuple[Workspace, list[Case]]:
    """Write the workspace and every bad input into ``folder`` (empty or missing)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ws = _workspace(folder)
    bad = folder / "bad"
    cases = _mesh_cases(ws, bad) + _doc_cases(ws, bad) + _residual_cases(ws, bad)
    names = [c.name for c in cases]
    assert len(names) == len(set(names)), "case names must be unique"
    return ws, cases
