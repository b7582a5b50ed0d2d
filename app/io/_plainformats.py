"""Readers for the simple surface formats: OBJ, OFF, STL and PLY.

Written here rather than taken from meshio because these readers must keep the file's vertex
order and report truncated or malformed files precisely; meshio 5.3.5 reads only triangular
OFF, misreads a truncated binary STL as text, and gives messages such as "list index out of
range" for a truncated PLY.

Every reader takes the file's bytes and returns ``(vertices (n, 3) float64, faces (m, 3)
int64)`` or raises :class:`FormatProblem`. Faces may be empty (the caller reports "no
triangles or polygons"); index range and finiteness are checked by the caller.
"""

from __future__ import annotations

import struct

import numpy as np

from app.core.surface import fan_attributes
from app.io._polygons import FormatProblem, float_rows, triangulate_polygons, weld_exact
from app.io.limits import MAX_FACES, MAX_VERTICES, check_count

# --------------------------------------------------------------------------------------- OBJ


def _check_face_range(conn: np.ndarray, offsets: np.ndarray, n_vertices: int, where) -> None:
    """Raise naming the first face whose vertex index is outside ``[0, n_vertices)``."""
    bad = np.flatnonzero((conn < 0) | (conn >= n_vertices))
    if len(bad):
        face = int(np.searchsorted(offsets, bad[0], side="right")) - 1
        raise FormatProblem(
            f"{where(face)}: face refers to vertex {int(conn[bad[0]]) + 1} "
            f"but the file has {n_vertices} vertices"
        )


def read_off(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Read an ASCII OFF (also COFF, NOFF, STOFF...: extra per-vertex/per-face columns ignored).

    The counts may follow ``OFF`` on the same line. Polygons are fan-triangulated.
    """
    lines: list[tuple[int, list[str]]] = []
    for lineno, line in enumerate(data.decode("utf-8", errors="replace").splitlines(), 1):
        tokens = line.split("#", 1)[0].split()
        if tokens:
            lines.append((lineno, tokens))
    if not lines:
        raise FormatProblem("the file is empty")
    keyword = lines[0][1][0]
    if not keyword.upper().endswith("OFF"):
        raise FormatProblem(f"not an OFF file (it starts with {keyword[:20]!r}, not 'OFF')")
    if "4" in keyword[:-3] or "n" in keyword[:-3]:
        # [ST][C][N][4][n]OFF: "4" and lower-case "n" mean 4-D / n-D coordinates
        raise FormatProblem(f"{keyword} (non-3-D coordinates) is not supported")
    rest = lines[0][1][1:]
    if rest and rest[0].upper() == "BINARY":
        raise FormatProblem("binary OFF is not supported; save it as ASCII OFF")
    cursor = 1
    if len(rest) < 2:
        if len(lines) < 2:
            raise FormatProblem("truncated: no vertex and face counts after 'OFF'")
        rest = lines[1][1]
        cursor = 2
    try:
        n_vertices, n_faces = int(rest[0]), int(rest[1])
    except (ValueError, IndexError):
        raise FormatProblem(f"bad vertex/face counts {' '.join(rest)!r}") from None
    if n_vertices < 0 or n_faces < 0:
        raise FormatProblem("negative vertex or face count")

    vertex_lines = lines[cursor : cursor + n_vertices]
    if len(vertex_lines) < n_vertices:
        raise FormatProblem(
            f"truncated: the header announces {n_vertices} vertices, the file has "
            f"{len(vertex_lines)}"
        )
    for lineno, tokens in vertex_lines:
        if len(tokens) < 3:
            raise FormatProblem(f"line {lineno}: a vertex needs 3 coordinates")
    vertices = float_rows(
        [t[:3] for _, t in vertex_lines], 3, lambda i: f"line {vertex_lines[i][0]}"
    )
    cursor += n_vertices

    face_lines = lines[cursor : cursor + n_faces]
    if len(face_lines) < n_faces:
        raise FormatProblem(
            f"truncated: the header announces {n_faces} faces, the file has {len(face_lines)}"
        )
    conn: list[int] = []
    sizes: list[int] = []
    for lineno, tokens in face_lines:
        try:
            k = int(tokens[0])
            if k < 0 or len(tokens) < 1 + k:
                raise ValueError
            conn.extend(int(t) for t in tokens[1 : 1 + k])
        except ValueError:
            raise FormatProblem(f"line {lineno}: bad face {' '.join(tokens[:12])!r}") from None
        sizes.append(k)
    conn_arr = np.asarray(conn, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])
    _check_face_range(conn_arr, offsets, n_vertices, lambda i: f"line {face_lines[i][0]}")
    return vertices, triangulate_polygons(conn_arr, offsets, "face")


# --------------------------------------------------------------------------------------- STL

_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attr", "<u2")])


def read_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Read a binary or ASCII STL and weld its exactly coincident corners.

    STL stores every triangle with its own three corners, so there is no vertex order to keep;
    welding exact duplicates (first-occurrence order) gives back a connected surface.
    """
    corners = None
    n_binary = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else -1
    if n_binary >= 0 and 84 + 50 * n_binary == len(data):
        corners = np.frombuffer(data, dtype=_STL_RECORD, count=n_binary, offset=84)["corners"]
        corners = corners.reshape(-1, 3).astype(np.float64)
    elif data.lstrip()[:5].lower() == b"solid" and _looks_like_text(data):
        corners = _read_stl_ascii(data)
    elif n_binary >= 0:
        raise FormatProblem(
            f"truncated or malformed binary STL: the header announces {n_binary} triangles "
            f"({84 + 50 * n_binary} bytes) but the file has {len(data)} bytes"
        )
    else:
        raise FormatProblem("not an STL file (too short for binary STL, no 'solid' header)")
    kept, remap = weld_exact(corners)
    return corners[kept], remap.reshape(-1, 3)


def _looks_like_text(data: bytes) -> bool:
    # Binary STL headers often start with "solid" too; real text has no NUL or control bytes.
    sample = data[:4096]
    return b"\0" not in sample and all(b >= 9 for b in sample)


def _read_stl_ascii(data: bytes) -> np.ndarray:
    tokens = data.decode("ascii", errors="replace").split()
    lower = [t.lower() for t in tokens]
    if "endsolid" not in lower:
        raise FormatProblem("truncated ASCII STL (no 'endsolid')")
    at = [i for i, t in enumerate(lower) if t == "vertex"]
    n_facets = lower.count("facet")
    if len(at) != 3 * n_facets:
        raise FormatProblem(
            f"malformed ASCII STL: {n_facets} facets but {len(at)} vertices (3 per facet)"
        )
    rows = [tokens[i + 1 : i + 4] for i in at]
    if any(len(r) < 3 for r in rows):
        raise FormatProblem("truncated ASCII STL (a vertex has fewer than 3 coordinates)")
    return float_rows(rows, 3, lambda i: f"facet {i // 3 + 1}")


# --------------------------------------------------------------------------------------- PLY

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_STRUCT_CODES = {
    "i1": "b",
    "u1": "B",
    "i2": "h",
    "u2": "H",
    "i4": "i",
    "u4": "I",
    "f4": "f",
    "f8": "d",
}


class _PlyElement:
    def __init__(self, name: str, count: int):
        self.name = name
        self.count = count
        # (name, type) for scalars, (name, count type, item type) for lists
        self.props: list[tuple[str, ...]] = []

    @property
    def scalar_only(self) -> bool:
        return all(len(p) == 2 for p in self.props)


def _ply_type(name: str) -> str:
    try:
        return _PLY_TYPES[name]
    except KeyError:
        raise FormatProblem(f"unknown PLY property type {name!r}") from None


def _parse_ply_header(data: bytes) -> tuple[str, list[_PlyElement], int]:
    if not data.startswith(b"ply"):
        raise FormatProblem("not a PLY file (it should start with 'ply')")
    end = data.find(b"end_header")
    if end < 0:
        raise FormatProblem("truncated or malformed PLY header (no 'end_header')")
    newline = data.find(b"\n", end)
    body = len(data) if newline < 0 else newline + 1
    fmt = None
    elements: list[_PlyElement] = []
    for line in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        t = line.split()
        if not t or t[0] in ("comment", "obj_info"):
            continue
        try:
            if t[0] == "format":
                fmt = t[1]
            elif t[0] == "element":
                limit = MAX_VERTICES if t[1] == "vertex" else MAX_FACES
                elements.append(_PlyElement(t[1], check_count(t[2], f"element {t[1]!r}", limit)))
            elif t[0] == "property" and elements:
                if t[1] == "list":
                    elements[-1].props.append((t[4], _ply_type(t[2]), _ply_type(t[3])))
                else:
                    elements[-1].props.append((t[2], _ply_type(t[1])))
            else:
                raise ValueError
        except (ValueError, IndexError):
            raise FormatProblem(f"malformed PLY header line {line.strip()[:60]!r}") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise FormatProblem(f"unknown PLY format {fmt!r}")
    return fmt, elements, body


def _face_list_name(element: _PlyElement) -> str | None:
    lists = [p[0] for p in element.props if len(p) == 3]
    for name in ("vertex_indices", "vertex_index"):
        if name in lists:
            return name
    return lists[0] if lists else None


_UV_NAMES = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))


def read_ply(data: bytes):
    """Read an ASCII or binary (either endianness) PLY: element ``vertex`` (x, y, z; and
    ``s t`` / ``u v`` / ``texture_u texture_v`` UVs and ``nx ny nz`` normals when present) and
    element ``face`` (a list property, normally ``vertex_indices``; MeshLab's per-corner
    ``texcoord`` list too); other properties and elements are skipped. Polygons are
    fan-triangulated and kept as the attributes' polygons.
    """
    fmt, elements, body = _parse_ply_header(data)
    names = [e.name for e in elements]
    if "vertex" not in names:
        raise FormatProblem("PLY file without a 'vertex' element")
    wanted = {"vertex", "face"} & set(names)
    vertex_props: dict[str, np.ndarray] = {}
    face_lists: tuple[np.ndarray, np.ndarray] | None = None
    reader = _PlyAscii(data, body) if fmt == "ascii" else _PlyBinary(data, body, fmt)
    for element in elements:
        if not wanted:
            break  # trailing elements (edges, materials) are not needed
        wanted.discard(element.name)
        list_name = _face_list_name(element) if element.name == "face" else None
        columns, lists = reader.element(element, list_name)
        if element.name == "vertex":
            vertex_props = columns
        elif element.name == "face":
            face_lists = lists
    missing = [axis for axis in "xyz" if axis not in vertex_props]
    if missing:
        raise FormatProblem(f"the PLY vertex element has no {', '.join(missing)} property")
    vertices = np.stack([vertex_props[a].astype(np.float64) for a in "xyz"], axis=1)
    if face_lists is None:
        return vertices, np.empty((0, 3), dtype=np.int64)
    conn, offsets = face_lists
    faces = triangulate_polygons(conn, offsets, "face")
    uv = uv_index = normal = normal_index = None
    for a, b in _UV_NAMES:
        if a in vertex_props and b in vertex_props:
            uv = np.stack([vertex_props[a], vertex_props[b]], axis=1).astype(np.float64)
            uv_index = conn.copy()
            break
    corner_uv = reader.texcoord
    if corner_uv and len(corner_uv) == len(offsets) - 1:
        sizes = np.diff(offsets)
        if all(len(t) == 2 * k for t, k in zip(corner_uv, sizes.tolist(), strict=True)):
            uv = np.asarray([x for t in corner_uv for x in t], dtype=np.float64).reshape(-1, 2)
            uv_index = np.arange(len(uv))
    if all(k in vertex_props for k in ("nx", "ny", "nz")):
        normal = np.stack([vertex_props[k] for k in ("nx", "ny", "nz")], axis=1).astype(float)
        normal_index = conn.copy()
    if uv is not None and not np.isfinite(uv).all():
        uv = uv_index = None
    if normal is not None and not np.isfinite(normal).all():
        normal = normal_index = None
    attributes = fan_attributes(
        conn, offsets, uv=uv, uv_index=uv_index, normal=normal, normal_index=normal_index
    )
    return vertices, faces, attributes


def _truncated(element: _PlyElement) -> FormatProblem:
    return FormatProblem(
        f"truncated: element '{element.name}' announces {element.count} records "
        "but the file ends before them"
    )


class _PlyAscii:
    def __init__(self, data: bytes, body: int):
        self.tokens = data[body:].decode("ascii", errors="replace").split()
        self.pos = 0
        self.texcoord: list = []

    def element(self, element: _PlyElement, list_name: str | None):
        tokens, n = self.tokens, element.count
        if element.scalar_only:
            width = len(element.props)
            chunk = tokens[self.pos : self.pos + n * width]
            if len(chunk) < n * width:
                raise _truncated(element)
            self.pos += n * width
            try:
                table = np.array(chunk, dtype=np.float64).reshape(n, width)
            except ValueError:
                raise FormatProblem(f"bad number in PLY element '{element.name}'") from None
            return {p[0]: table[:, i] for i, p in enumerate(element.props)}, None
        conn: list[int] = []
        sizes: list[int] = []
        try:
            for _ in range(n):
                for prop in element.props:
                    if len(prop) == 2:
                        self.pos += 1
                        continue
                    k = int(tokens[self.pos])
                    items = tokens[self.pos + 1 : self.pos + 1 + k]
                    if len(items) < k:
                        raise IndexError
                    if prop[0] == list_name:
                        conn.extend(int(t) for t in items)
                        sizes.append(k)
                    elif prop[0] == "texcoord":  # MeshLab's per-corner UVs
                        self.texcoord.append([float(t) for t in items])
                    self.pos += 1 + k
        except IndexError:
            raise _truncated(element) from None
        except ValueError:
            raise FormatProblem(f"bad number in PLY element '{element.name}'") from None
        if self.pos > len(tokens):
            raise _truncated(element)
        offsets = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])
        return {}, (np.asarray(conn, dtype=np.int64), offsets)


class _PlyBinary:
    def __init__(self, data: bytes, body: int, fmt: str):
        self.data = data
        self.pos = body
        self.endian = "<" if fmt == "binary_little_endian" else ">"
        self.texcoord: list = []

    def element(self, element: _PlyElement, list_name: str | None):
        e, n = self.endian, element.count
        if element.scalar_only:
            dtype = np.dtype([(p[0], e + p[1]) for p in element.props])
            if self.pos + n * dtype.itemsize > len(self.data):
                raise _truncated(element)
            table = np.frombuffer(self.data, dtype=dtype, count=n, offset=self.pos)
            self.pos += n * dtype.itemsize
            return {name: table[name] for name in dtype.names or ()}, None
        if len(element.props) == 1 and n > 0:
            fast = self._uniform_lists(element)
            if fast is not None:
                return {}, fast
        return {}, self._lists(element, list_name)

    def _uniform_lists(self, element: _PlyElement):
        """All lists the same length (the usual all-triangle mesh): one numpy view."""
        _, count_type, item_type = element.props[0]
        e = self.endian
        if self.pos + np.dtype(count_type).itemsize > len(self.data):
            raise _truncated(element)
        k = int(np.frombuffer(self.data, dtype=e + count_type, count=1, offset=self.pos)[0])
        if k < 1:
            return None
        record = np.dtype([("n", e + count_type), ("items", e + item_type, (k,))])
        if self.pos + element.count * record.itemsize > len(self.data):
            return None  # maybe mixed sizes; the slow path tells truncation apart
        table = np.frombuffer(self.data, dtype=record, count=element.count, offset=self.pos)
        if not (table["n"] == k).all():
            return None
        self.pos += element.count * record.itemsize
        conn = table["items"].astype(np.int64).reshape(-1)
        return conn, np.arange(0, len(conn) + 1, k, dtype=np.int64)

    def _lists(self, element: _PlyElement, list_name: str | None):
        e, data, pos = self.endian, self.data, self.pos
        codes: list[tuple[struct.Struct, str | None, str]] = []
        for prop in element.props:
            if len(prop) == 2:
                codes.append((struct.Struct(e + _STRUCT_CODES[prop[1]]), None, prop[0]))
            else:
                codes.append(
                    (struct.Struct(e + _STRUCT_CODES[prop[1]]), _STRUCT_CODES[prop[2]], prop[0])
                )
        conn: list[int] = []
        sizes: list[int] = []
        try:
            for _ in range(element.count):
                for head, item_code, name in codes:
                    value = head.unpack_from(data, pos)[0]
                    pos += head.size
                    if item_code is None:
                        continue
                    k = int(value)
                    items = struct.unpack_from(f"{e}{k}{item_code}", data, pos)
                    pos += struct.calcsize(f"{e}{k}{item_code}")
                    if name == list_name:
                        conn.extend(items)
                        sizes.append(k)
                    elif name == "texcoord":  # MeshLab's per-corner UVs
                        self.texcoord.append(items)
        except struct.error:
            raise _truncated(element) from None
        self.pos = pos
        offsets = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])
        return np.asarray(conn, dtype=np.int64), offsets
