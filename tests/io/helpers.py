"""Shared helpers for the mesh I/O tests (no reads outside the repository, which is all CI has)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from app.core.errors import MeshError
from app.io.meshes import read_mesh

DATA = Path(__file__).resolve().parents[1] / "data" / "meshes"


def grid_mesh(nx: int = 4, ny: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A small open surface, (nx*ny, 3) vertices with full-precision random-looking values
    and (2*(nx-1)*(ny-1), 3) triangles, consistently oriented."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="xy")
    z = rng.random((ny, nx))
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    vertices[:, :2] += rng.random((nx * ny, 2)) * 1e-3  # digits beyond float32 / %.9g
    faces = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            faces += [(a, a + 1, a + nx + 1), (a, a + nx + 1, a + nx)]
    return vertices, np.array(faces, dtype=np.int64)


def expect_mesh_error(path: Path, *words: str, reader=read_mesh) -> str:
    """Reading ``path`` raises a MeshError with a one-line message naming the file and
    containing each of ``words`` (case-insensitive). Returns the message."""
    with pytest.raises(MeshError) as info:
        reader(path)
    message = str(info.value)
    assert "\n" not in message and "\r" not in message, message
    assert path.name in message, message
    for word in words:
        assert word.lower() in message.lower(), message
    return message


def components(n_vertices: int, faces: np.ndarray) -> int:
    """Connected pieces of the surface (edge-connected triangles), unused vertices ignored."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), (n_vertices,) * 2)
    used = np.unique(faces)
    labels = connected_components(graph, directed=False)[1]
    return len(np.unique(labels[used]))


def triangle_set(faces: np.ndarray) -> set[tuple[int, int, int]]:
    """Triangles up to rotation of their corners (orientation kept)."""
    out = set()
    for a, b, c in np.asarray(faces).tolist():
        k = [a, b, c].index(min(a, b, c))
        out.add(tuple([a, b, c][k:] + [a, b, c][:k]))
    return out


# ------------------------------------------------------------------------ file generators
# Written from the format specifications, independently of app.io, so a reader bug cannot
# hide behind a matching writer bug.


def obj_text(vertices, polygons) -> str:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, dtype=float).tolist()]
    lines += ["f " + " ".join(str(i + 1) for i in poly) for poly in polygons]
    return "\n".join(lines) + "\n"


def off_text(vertices, polygons) -> str:
    lines = ["OFF", f"{len(vertices)} {len(polygons)} 0"]
    lines += [f"{x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, dtype=float).tolist()]
    lines += [f"{len(p)} " + " ".join(map(str, p)) for p in polygons]
    return "\n".join(lines) + "\n"


def ply_ascii(vertices, polygons) -> str:
    head = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(vertices)}",
        "property double x",
        "property double y",
        "property double z",
        f"element face {len(polygons)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    body = [f"{x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, dtype=float).tolist()]
    body += [f"{len(p)} " + " ".join(map(str, p)) for p in polygons]
    return "\n".join(head + body) + "\n"


def stl_binary(triangles: np.ndarray, header: bytes = b"test") -> bytes:
    """Binary STL of (m, 3, 3) corner coordinates."""
    import struct

    out = [header.ljust(80, b" ")[:80], struct.pack("<I", len(triangles))]
    for tri in np.asarray(triangles, dtype=np.float32):
        normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        out.append(struct.pack("<3f", *normal) + tri.astype("<f4").tobytes() + b"\0\0")
    return b"".join(out)


def stl_ascii(triangles: np.ndarray) -> str:
    lines = ["solid test"]
    for tri in np.asarray(triangles, dtype=float):
        lines += ["  facet normal 0 0 1", "    outer loop"]
        lines += [f"      vertex {x!r} {y!r} {z!r}" for x, y, z in tri.tolist()]
        lines += ["    endloop", "  endfacet"]
    return "\n".join(lines + ["endsolid test"]) + "\n"


def legacy_vtk(
    vertices,
    polygons,
    *,
    binary=False,
    layout="classic",
    lines=None,
    strips=None,
    dataset="POLYDATA",
) -> bytes:
    """Legacy VTK POLYDATA (or UNSTRUCTURED_GRID with polygon cells), ASCII or BINARY,
    classic ``n i j k`` cell lists or the 5.1 OFFSETS/CONNECTIVITY layout."""
    version = "5.1" if layout == "offsets" else "4.2"
    out = [f"# vtk DataFile Version {version}\ngenerated by a test\n".encode()]
    out.append(b"BINARY\n" if binary else b"ASCII\n")
    out.append(f"DATASET {dataset}\n".encode())
    pts = np.asarray(vertices, dtype=float)
    out.append(f"POINTS {len(pts)} double\n".encode())
    out.append(
        pts.astype(">f8").tobytes() + b"\n"
        if binary
        else (" ".join(repr(v) for v in pts.ravel().tolist()) + "\n").encode()
    )

    def cells(keyword, cell_list):
        if layout == "offsets":
            offsets = np.concatenate([[0], np.cumsum([len(c) for c in cell_list])]).astype(int)
            conn = np.array([i for c in cell_list for i in c], dtype=int)
            out.append(f"{keyword} {len(offsets)} {len(conn)}\n".encode())
            for name, arr in (("OFFSETS", offsets), ("CONNECTIVITY", conn)):
                out.append(f"{name} vtktypeint64\n".encode())
                out.append(
                    arr.astype(">i8").tobytes() + b"\n"
                    if binary
                    else (" ".join(map(str, arr.tolist())) + "\n").encode()
                )
        else:
            flat = np.array([v for c in cell_list for v in [len(c), *c]], dtype=int)
            out.append(f"{keyword} {len(cell_list)} {len(flat)}\n".encode())
            out.append(
                flat.astype(">i4").tobytes() + b"\n"
                if binary
                else (" ".join(map(str, flat.tolist())) + "\n").encode()
            )

    if dataset == "UNSTRUCTURED_GRID":
        cells("CELLS", polygons)
        types = [{3: 5, 4: 9}.get(len(p), 7) for p in polygons]
        out.append(f"CELL_TYPES {len(types)}\n".encode())
        out.append(
            np.array(types, ">i4").tobytes() + b"\n"
            if binary
            else (" ".join(map(str, types)) + "\n").encode()
        )
    else:
        if lines:
            cells("LINES", lines)
        if polygons:
            cells("POLYGONS", polygons)
        if strips:
            cells("TRIANGLE_STRIPS", strips)
    out.append(f"POINT_DATA {len(pts)}\nSCALARS s float 1\nLOOKUP_TABLE default\n".encode())
    out.append(np.zeros(len(pts), ">f4").tobytes() if binary else b"0 " * len(pts))
    return b"".join(out)


def vtp(
    vertices,
    polygons,
    *,
    encoding="binary",
    header="UInt32",
    compressed=False,
    joint=True,
    lines=None,
    strips=None,
    pieces=1,
    block_size=64,
) -> bytes:
    """VTK XML PolyData. ``encoding``: ascii, binary (inline base64), raw or base64 (appended).
    ``joint``: base64 header and data as one stream (True) or as two (False)."""
    import base64
    import struct
    import zlib

    hfmt = "<I" if header == "UInt32" else "<Q"
    appended: list[bytes] = []

    def block(raw: bytes) -> tuple[bytes, bytes]:
        if not compressed:
            return struct.pack(hfmt, len(raw)), raw
        chunks = [raw[i : i + block_size] for i in range(0, len(raw), block_size)] or [b""]
        packed = [zlib.compress(c) for c in chunks]
        last = len(chunks[-1]) if len(chunks[-1]) != block_size else 0
        head = [len(chunks), block_size, last] + [len(p) for p in packed]
        return b"".join(struct.pack(hfmt, h) for h in head), b"".join(packed)

    def data_array(name, arr, vtk_type, n_comp=1):
        arr = np.asarray(arr)
        attrs = f'type="{vtk_type}" Name="{name}" NumberOfComponents="{n_comp}"'
        if encoding == "ascii":
            text = " ".join(
                repr(v) if isinstance(v, float) else str(v) for v in arr.ravel().tolist()
            )
            return f'<DataArray {attrs} format="ascii">{text}</DataArray>'
        head, body = block(arr.tobytes())
        if joint:
            text = base64.b64encode(head + body).decode()
        else:
            text = base64.b64encode(head).decode() + base64.b64encode(body).decode()
        if encoding == "binary":
            return f'<DataArray {attrs} format="binary">\n  {text}\n</DataArray>'
        offset = sum(len(a) for a in appended)
        appended.append(head + body if encoding == "raw" else text.encode())
        return f'<DataArray {attrs} format="appended" offset="{offset}"/>'

    def cells(tag, cell_list):
        if not cell_list:
            return f"<{tag}/>"
        conn = np.array([i for c in cell_list for i in c], dtype="<i8")
        ends = np.cumsum([len(c) for c in cell_list]).astype("<i8")
        return (
            f"<{tag}>"
            + data_array("connectivity", conn, "Int64")
            + data_array("offsets", ends, "Int64")
            + f"</{tag}>"
        )

    pts = np.asarray(vertices, dtype="<f8")
    piece_xml = []
    for _ in range(pieces):
        piece_xml.append(
            f'<Piece NumberOfPoints="{len(pts)}" NumberOfVerts="0" '
            f'NumberOfLines="{len(lines or [])}" NumberOfStrips="{len(strips or [])}" '
            f'NumberOfPolys="{len(polygons)}">'
            "<PointData/><CellData/>"
            "<Points>" + data_array("Points", pts, "Float64", 3) + "</Points>"
            "<Verts/>"
            + cells("Lines", lines)
            + cells("Strips", strips)
            + cells("Polys", polygons)
            + "</Piece>"
        )
    compressor = ' compressor="vtkZLibDataCompressor"' if compressed else ""
    head = (
        f'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" '
        f'byte_order="LittleEndian" header_type="{header}"{compressor}>\n'
        "<PolyData>" + "".join(piece_xml) + "</PolyData>\n"
    ).encode()
    if appended:
        kind = "raw" if encoding == "raw" else "base64"
        head += (
            f'<AppendedData encoding="{kind}">\n   _'.encode()
            + b"".join(appended)
            + b"\n</AppendedData>\n"
        )
    return head + b"</VTKFile>\n"
