"""Readers for VTK files: legacy ``.vtk`` (POLYDATA, UNSTRUCTURED_GRID), XML PolyData ``.vtp``
and, through meshio, XML UnstructuredGrid ``.vtu``.

meshio 5.3.5 reads neither VTK XML PolyData nor legacy POLYDATA (it says "only
UNSTRUCTURED_GRID, ... supported"), so those two are read here with the standard library and
numpy. Pure file parsing: nothing from the VTK library is imported (app/io may not).

Readers return ``(vertices (n, 3) float64, faces (m, 3) int64)`` or raise
:class:`FormatProblem`; vertex order is the file's.
"""

from __future__ import annotations

import base64
import binascii
import re
from xml.etree import ElementTree

import numpy as np

from app.io import limits
from app.io._polygons import FormatProblem, triangulate_polygons, triangulate_strips

_EMPTY_FACES = np.empty((0, 3), dtype=np.int64)

# ------------------------------------------------------------------------------ legacy .vtk

_LEGACY_TYPES = {
    "unsigned_char": "u1", "char": "i1", "unsigned_short": "u2", "short": "i2",
    "unsigned_int": "u4", "int": "i4", "unsigned_long": "u8", "long": "i8",
    "float": "f4", "double": "f8", "vtktypeint64": "i8", "vtktypeuint64": "u8",
    "vtkidtype": "i4",
}  # fmt: skip
_LEGACY_SECTIONS = {
    "POINTS", "VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS", "CELLS", "CELL_TYPES",
    "POINT_DATA", "CELL_DATA", "FIELD", "METADATA",
}  # fmt: skip
# VTK cell type ids that are surfaces: triangle, triangle strip, polygon, pixel, quad
_VTK_TRIANGLE, _VTK_STRIP, _VTK_POLYGON, _VTK_PIXEL, _VTK_QUAD = 5, 6, 7, 8, 9


def _legacy_dtype(name: str, big_endian: bool) -> np.dtype:
    code = _LEGACY_TYPES.get(name.lower())
    if code is None:
        raise FormatProblem(f"unsupported legacy VTK data type {name!r}")
    return np.dtype((">" if big_endian else "<") + code)


class _AsciiCursor:
    """Legacy ASCII body as one token stream (line breaks carry no meaning there)."""

    def __init__(self, body: bytes):
        self.tokens = body.decode("ascii", errors="replace").split()
        self.pos = 0

    def peek(self) -> str | None:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def words(self, k: int) -> list[str]:
        out = self.tokens[self.pos : self.pos + k]
        if len(out) < k:
            raise FormatProblem("truncated: the file ends inside a section header")
        self.pos += k
        return out

    def values(self, count: int, type_name: str, what: str) -> np.ndarray:
        dtype = _legacy_dtype(type_name, big_endian=False)
        chunk = self.tokens[self.pos : self.pos + count]
        if len(chunk) < count:
            raise FormatProblem(
                f"truncated: {what} needs {count} values, the file has {len(chunk)}"
            )
        self.pos += count
        try:
            return np.array(chunk, dtype=np.float64 if dtype.kind == "f" else np.int64)
        except ValueError:
            raise FormatProblem(f"bad number in {what}") from None

    def skip_metadata(self) -> None:
        # METADATA holds INFORMATION/COMPONENT_NAMES entries; skip to the next section.
        self.pos += 1
        while (word := self.peek()) is not None and word.upper() not in _LEGACY_SECTIONS:
            self.pos += 1


class _BinaryCursor:
    """Legacy BINARY body: text header lines, then big-endian raw arrays."""

    def __init__(self, data: bytes, pos: int):
        self.data = data
        self.pos = pos

    def _next_line(self, consume: bool) -> str | None:
        pos = self.pos
        while True:
            if pos >= len(self.data):
                return None
            end = self.data.find(b"\n", pos)
            end = len(self.data) if end < 0 else end
            line = self.data[pos:end].decode("ascii", errors="replace").strip()
            pos = end + 1
            if line:
                if consume:
                    self.pos = pos
                return line

    def peek(self) -> str | None:
        line = self._next_line(consume=False)
        return line.split()[0] if line else None

    def words(self, k: int) -> list[str]:
        line = self._next_line(consume=True)
        out = line.split() if line else []
        if len(out) < k:
            raise FormatProblem("truncated or malformed section header")
        return out[:k]

    def values(self, count: int, type_name: str, what: str) -> np.ndarray:
        dtype = _legacy_dtype(type_name, big_endian=True)
        size = count * dtype.itemsize
        if self.pos + size > len(self.data):
            raise FormatProblem(f"truncated: {what} needs {size} bytes of data")
        out = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos)
        self.pos += size
        return out.astype(np.float64 if dtype.kind == "f" else np.int64)

    def skip_metadata(self) -> None:
        self._next_line(consume=True)
        while self.pos < len(self.data):  # the block ends at an empty line
            end = self.data.find(b"\n", self.pos)
            end = len(self.data) if end < 0 else end
            line = self.data[self.pos : end].strip()
            self.pos = end + 1
            if not line:
                return


def _legacy_cells(cur, n_cells: int, size: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(connectivity, offsets) of a cell section, either the classic ``n i0 i1 ...`` layout
    or the VTK >= 5.1 ``OFFSETS`` / ``CONNECTIVITY`` pair."""
    nxt = cur.peek()
    if nxt is not None and nxt.upper() == "OFFSETS":
        # 5.1 layout: the header gives the number of offsets (cells + 1) and of indices
        offsets = cur.values(n_cells, cur.words(2)[1], f"{what} offsets")
        if cur.peek() is None or cur.peek().upper() != "CONNECTIVITY":
            raise FormatProblem(f"{what}: OFFSETS without CONNECTIVITY")
        conn = cur.values(size, cur.words(2)[1], f"{what} connectivity")
        if len(offsets) == 0:
            offsets = np.zeros(1, dtype=np.int64)
        if offsets[0] != 0 or (np.diff(offsets) < 0).any() or offsets[-1] != len(conn):
            raise FormatProblem(f"{what}: offsets do not match the connectivity")
        return conn, offsets
    flat = cur.values(size, "int", what)
    if n_cells == 0:
        return np.empty(0, dtype=np.int64), np.zeros(1, dtype=np.int64)
    k = int(flat[0]) if size else 0
    if k > 0 and size == n_cells * (k + 1) and (flat[:: k + 1] == k).all():
        table = flat.reshape(n_cells, k + 1)  # all cells the same size: no loop
        return table[:, 1:].reshape(-1), np.arange(0, n_cells * k + 1, k, dtype=np.int64)
    starts = np.empty(n_cells, dtype=np.int64)
    values = flat.tolist()
    p = 0
    for i in range(n_cells):
        if p >= size or values[p] < 0:
            raise FormatProblem(f"{what}: cell sizes do not add up to {size}")
        starts[i] = p
        p += values[p] + 1
    if p != size:
        raise FormatProblem(f"{what}: cell sizes do not add up to {size}")
    keep = np.ones(size, dtype=bool)
    keep[starts] = False
    offsets = np.concatenate([[0], np.cumsum(flat[starts])])
    return flat[keep], offsets


def _split_header(data: bytes) -> tuple[list[str], int]:
    """The three fixed header lines (version, title, ASCII/BINARY) and where the rest starts."""
    lines, pos = [], 0
    for _ in range(3):
        end = data.find(b"\n", pos)
        if end < 0:
            raise FormatProblem("truncated legacy VTK header")
        lines.append(data[pos:end].decode("ascii", errors="replace").strip())
        pos = end + 1
    return lines, pos


def read_vtk_legacy(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Read a legacy VTK file (ASCII or BINARY) with a POLYDATA or UNSTRUCTURED_GRID dataset.

    Polygons, quads, pixels and triangle strips become triangles; vertices and lines are
    ignored; point and cell data are not read.
    """
    if not data.startswith(b"# vtk DataFile"):
        raise FormatProblem("not a legacy VTK file (no '# vtk DataFile Version' line)")
    (_, _, encoding), pos = _split_header(data)
    cur: _AsciiCursor | _BinaryCursor
    if encoding.upper() == "ASCII":
        cur = _AsciiCursor(data[pos:])
    elif encoding.upper() == "BINARY":
        cur = _BinaryCursor(data, pos)
    else:
        raise FormatProblem(f"third line should be ASCII or BINARY, not {encoding[:20]!r}")
    head = cur.words(2)
    if head[0].upper() != "DATASET":
        raise FormatProblem(f"expected 'DATASET', found {head[0][:20]!r}")
    dataset = head[1].upper()
    if dataset not in ("POLYDATA", "UNSTRUCTURED_GRID"):
        raise FormatProblem(f"no triangles or polygons (a {dataset} dataset has no surface cells)")

    points = None
    polys: list[tuple[np.ndarray, np.ndarray]] = []
    strips: list[tuple[np.ndarray, np.ndarray]] = []
    cells = cell_types = None
    while (word := cur.peek()) is not None:
        key = word.upper()
        if key == "POINTS":
            _, n, type_name = cur.words(3)
            n_points = _count(n, "POINTS", limits.MAX_VERTICES)
            points = cur.values(3 * n_points, type_name, "POINTS").reshape(-1, 3)
        elif key in ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS", "CELLS"):
            _, n, size = cur.words(3)
            section = _legacy_cells(cur, _count(n), _count(size), key)
            if key == "POLYGONS":
                polys.append(section)
            elif key == "TRIANGLE_STRIPS":
                strips.append(section)
            elif key == "CELLS":
                cells = section
        elif key == "CELL_TYPES":
            _, n = cur.words(2)
            cell_types = cur.values(_count(n), "int", "CELL_TYPES")
        elif key in ("POINT_DATA", "CELL_DATA"):
            break  # attributes come after the geometry; none are needed
        elif key == "FIELD":
            _, _, n_arrays = cur.words(3)
            for _ in range(_count(n_arrays)):
                name, n_comp, n_tuples, type_name = cur.words(4)
                cur.values(_count(n_comp) * _count(n_tuples), type_name, f"field {name}")
        elif key == "METADATA":
            cur.skip_metadata()
        else:
            raise FormatProblem(f"unexpected {word[:30]!r} in the legacy VTK file")
    if points is None:
        raise FormatProblem("no POINTS section")

    faces = [triangulate_polygons(c, o) for c, o in polys]
    faces += [triangulate_strips(c, o) for c, o in strips]
    if cells is not None:
        if cell_types is None:
            raise FormatProblem("CELLS without CELL_TYPES")
        faces += _unstructured_faces(*cells, cell_types)
    return points, np.concatenate(faces) if faces else _EMPTY_FACES


def _count(token: str, what: str = "count", limit: int = 4 * limits.MAX_FACES) -> int:
    try:
        value = int(token)
    except ValueError:
        raise FormatProblem(f"bad count {token[:20]!r}") from None
    if value < 0:
        raise FormatProblem(f"negative count {value}")
    return limits.check_count(value, what, limit)


def _unstructured_faces(conn, offsets, types) -> list[np.ndarray]:
    if len(types) != len(offsets) - 1:
        raise FormatProblem(f"{len(offsets) - 1} CELLS but {len(types)} CELL_TYPES")
    starts, sizes = offsets[:-1], np.diff(offsets)
    out = []
    polygon = np.isin(types, (_VTK_TRIANGLE, _VTK_POLYGON, _VTK_QUAD, _VTK_PIXEL))
    if polygon.any():
        pieces = []
        for start, size, kind in zip(starts[polygon], sizes[polygon], types[polygon], strict=True):
            ids = conn[start : start + size]
            pieces.append(ids[[0, 1, 3, 2]] if kind == _VTK_PIXEL and size == 4 else ids)
        lens = np.array([len(p) for p in pieces])
        out.append(
            triangulate_polygons(np.concatenate(pieces), np.concatenate([[0], np.cumsum(lens)]))
        )
    strip = types == _VTK_STRIP
    if strip.any():
        pieces = [conn[s : s + k] for s, k in zip(starts[strip], sizes[strip], strict=True)]
        lens = np.array([len(p) for p in pieces])
        out.append(
            triangulate_strips(np.concatenate(pieces), np.concatenate([[0], np.cumsum(lens)]))
        )
    return out


# ----------------------------------------------------------------------------- XML .vtp

_XML_TYPES = {
    "Int8": "i1", "UInt8": "u1", "Int16": "i2", "UInt16": "u2", "Int32": "i4", "UInt32": "u4",
    "Int64": "i8", "UInt64": "u8", "Float32": "f4", "Float64": "f8",
}  # fmt: skip


def _b64len(n_bytes: int) -> int:
    return 4 * -(-n_bytes // 3)


def _b64decode(text: str, what: str) -> bytes:
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise FormatProblem(f"{what}: bad or truncated base64 data") from None


class _XmlArrays:
    """Decodes ``<DataArray>`` contents in every encoding VTK writes.

    Binary data is a header (UInt32 or UInt64 integers) followed by the data: for raw data the
    header is the byte count; for compressed data it is ``[blocks, block size, last block
    size, compressed size of each block]``. In base64 form VTK encodes the header and the data
    either as one base64 stream or as two, one after the other; both are accepted.
    """

    def __init__(self, root: ElementTree.Element, appended: bytes | None, appended_b64: bool):
        self.endian = ">" if root.get("byte_order") == "BigEndian" else "<"
        header_type = root.get("header_type", "UInt32")
        if header_type not in ("UInt32", "UInt64"):
            raise FormatProblem(f"unsupported header_type {header_type!r}")
        self.header = np.dtype(self.endian + _XML_TYPES[header_type])
        compressor = root.get("compressor") or None
        if compressor not in (None, "vtkZLibDataCompressor", "vtkLZMADataCompressor"):
            raise FormatProblem(
                f"data compressed with {compressor}, which is not supported "
                "(save with zlib compression or none)"
            )
        self.compressor = compressor
        self.inflater = limits.Inflater("lzma" if compressor == "vtkLZMADataCompressor" else "zlib")
        self.appended = appended
        self.appended_b64 = appended_b64

    def read(self, element: ElementTree.Element, what: str) -> np.ndarray:
        type_name = element.get("type", "")
        if type_name not in _XML_TYPES:
            raise FormatProblem(f"{what}: unsupported DataArray type {type_name!r}")
        dtype = np.dtype(self.endian + _XML_TYPES[type_name])
        fmt = element.get("format", "ascii")
        if fmt == "ascii":
            try:
                values = np.array((element.text or "").split(), dtype=np.float64)
            except ValueError:
                raise FormatProblem(f"{what}: bad number in ascii data") from None
            return values if dtype.kind == "f" else values.astype(np.int64)
        if fmt == "binary":
            raw = self._from_base64("".join((element.text or "").split()), what)
        elif fmt == "appended":
            if self.appended is None:
                raise FormatProblem(f"{what}: refers to <AppendedData>, which is missing")
            try:
                offset = int(element.get("offset", ""))
            except ValueError:
                raise FormatProblem(f"{what}: bad appended-data offset") from None
            if self.appended_b64:
                text = self.appended[offset:].decode("ascii", errors="replace")
                raw = self._from_base64(text, what)
            else:
                raw = self._from_raw(offset, what)
        else:
            raise FormatProblem(f"{what}: unknown DataArray format {fmt!r}")
        if len(raw) % dtype.itemsize:
            raise FormatProblem(f"{what}: {len(raw)} bytes is not a whole number of {type_name}")
        return np.frombuffer(raw, dtype=dtype).astype(dtype.newbyteorder("="))

    # header helpers -------------------------------------------------------------------
    def _ints(self, raw: bytes, count: int, what: str) -> list[int]:
        if len(raw) < count * self.header.itemsize:
            raise FormatProblem(f"{what}: truncated binary header")
        return np.frombuffer(raw, dtype=self.header, count=count).astype(np.int64).tolist()

    def _header_length(self, first: bytes, what: str) -> int:
        """Number of header integers, given (at least) the first one."""
        if self.compressor is None:
            return 1
        return 3 + self._ints(first, 1, what)[0]

    def _from_raw(self, offset: int, what: str) -> bytes:
        data = self.appended
        if data is None:
            raise FormatProblem(f"{what}: no appended data")
        h = self.header.itemsize
        n_header = self._header_length(data[offset : offset + h], what)
        header = self._ints(data[offset : offset + n_header * h], n_header, what)
        start = offset + n_header * h
        if self.compressor is None:
            body = data[start : start + header[0]]
            if len(body) < header[0]:
                raise FormatProblem(f"{what}: truncated data")
            return body
        return self._inflate(header, data[start : start + sum(header[3:])], what)

    def _from_base64(self, text: str, what: str) -> bytes:
        h = self.header.itemsize
        n_header = self._header_length(_b64decode(text[: _b64len(h)], what), what)
        header_bytes = n_header * h
        header_text = text[: _b64len(header_bytes)]
        header = self._ints(_b64decode(header_text, what), n_header, what)
        n_data = header[0] if self.compressor is None else sum(header[3:])
        separate = "=" in header_text
        if separate:
            # header and data encoded separately: the data's base64 starts after the padding
            start = len(header_text)
            body = _b64decode(text[start : start + _b64len(n_data)], what)[:n_data]
        if not separate or len(body) < n_data:
            # one stream; also when the header needs no padding (both layouts then agree) or
            # when a tiny array's single stream already ends inside the header's characters
            whole = _b64decode(text[: _b64len(header_bytes + n_data)], what)
            body = whole[header_bytes : header_bytes + n_data]
        if len(body) < n_data:
            raise FormatProblem(f"{what}: truncated data")
        return body if self.compressor is None else self._inflate(header, body, what)

    def _inflate(self, header: list[int], body: bytes, what: str) -> bytes:
        n_blocks, block_size, last_size = header[:3]
        sizes = header[3 : 3 + n_blocks]
        if sum(sizes) > len(body):
            raise FormatProblem(f"{what}: truncated compressed data")
        expected = block_size * n_blocks - (block_size - last_size if last_size else 0)
        self.inflater.declare(expected, what)  # the header's claim, before inflating
        out, pos = [], 0
        for k, size in enumerate(sizes):
            full = last_size if k == n_blocks - 1 and last_size else block_size
            out.append(self.inflater.block(body[pos : pos + size], full, what))
            pos += size
        return b"".join(out)


def _split_appended(data: bytes) -> tuple[bytes, bytes | None, bool]:
    """Cut raw ``<AppendedData>`` bytes out of the XML, which cannot hold binary data."""
    start = data.find(b"<AppendedData")
    if start < 0:
        return data, None, False
    tag_end = data.find(b">", start)
    if tag_end < 0:
        raise FormatProblem("truncated <AppendedData> element")
    tag = data[start : tag_end + 1]
    match = re.search(rb'encoding\s*=\s*"([^"]*)"', tag)
    base64_encoded = match is not None and match.group(1) == b"base64"
    if tag.endswith(b"/>"):
        return data, None, False
    underscore = data.find(b"_", tag_end)
    close = data.rfind(b"</AppendedData>")
    if underscore < 0 or close < underscore:
        raise FormatProblem("truncated <AppendedData> (no closing tag)")
    return data[: tag_end + 1] + data[close:], data[underscore + 1 : close], base64_encoded


def read_vtp(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Read a VTK XML PolyData file (``.vtp``): every Piece's Points, Polys and Strips.

    DataArrays may be ascii, inline binary (base64) or appended (raw or base64), with a UInt32
    or UInt64 header, uncompressed or zlib/LZMA-compressed. Pieces are merged in file order.
    """
    xml, appended, appended_b64 = _split_appended(data)
    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as err:
        raise FormatProblem(f"malformed or truncated XML ({err})") from None
    if root.tag != "VTKFile":
        raise FormatProblem(f"not a VTK XML file (root element <{root.tag[:30]}>)")
    if root.get("type") != "PolyData":
        raise FormatProblem(f"VTK XML file of type {root.get('type')!r}, expected 'PolyData'")
    arrays = _XmlArrays(root, appended, appended_b64)
    pieces = root.findall("./PolyData/Piece")
    if not pieces:
        raise FormatProblem("no <Piece> in <PolyData>")
    all_points, all_faces, base = [], [], 0
    for p, piece in enumerate(pieces):
        n_points = _count(piece.get("NumberOfPoints", "0"), "NumberOfPoints", limits.MAX_VERTICES)
        element = piece.find("./Points/DataArray")
        if element is None:
            if n_points:
                raise FormatProblem(f"piece {p}: no <Points> DataArray")
            continue
        points = arrays.read(element, f"piece {p} Points")
        if len(points) != 3 * n_points:
            raise FormatProblem(
                f"piece {p}: {len(points)} point coordinates, expected 3 x {n_points}"
            )
        all_points.append(points.reshape(-1, 3).astype(np.float64))
        for section, triangulate in (
            ("Polys", triangulate_polygons),
            ("Strips", triangulate_strips),
        ):
            n_cells = _count(piece.get(f"NumberOf{section}", "0"))
            block = piece.find(section)
            if block is None or n_cells == 0:
                continue
            parts = {}
            for name in ("connectivity", "offsets"):
                found = block.find(f"DataArray[@Name='{name}']")
                if found is None:
                    raise FormatProblem(f"piece {p} {section}: no {name} DataArray")
                parts[name] = arrays.read(found, f"piece {p} {section} {name}").astype(np.int64)
            conn, ends = parts["connectivity"], parts["offsets"]
            offsets = np.concatenate([[0], ends])  # the file stores where each cell ends
            if len(ends) != n_cells or (np.diff(offsets) < 0).any() or offsets[-1] != len(conn):
                raise FormatProblem(f"piece {p} {section}: offsets do not match connectivity")
            all_faces.append(triangulate(conn, offsets, section[:-1].lower()) + base)
        base += n_points
    if not all_points:
        raise FormatProblem("no points")
    faces = np.concatenate(all_faces) if all_faces else _EMPTY_FACES
    return np.concatenate(all_points), faces


# ----------------------------------------------------------------------------- .vtu (meshio)

_MESHIO_SURFACE = ("triangle", "quad", "polygon", "pixel")


def read_vtu(data: bytes, path: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Read a VTK XML UnstructuredGrid with meshio; returns also the non-surface cell types.

    The XML is checked here first because meshio's errors for a broken file are often empty.
    meshio is called on its reader module, not ``meshio.read``: the latter prints and calls
    ``sys.exit`` when a file cannot be read.
    """
    xml, appended, appended_b64 = _split_appended(data)
    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as err:
        raise FormatProblem(f"malformed or truncated XML ({err})") from None
    if root.tag != "VTKFile" or root.get("type") != "UnstructuredGrid":
        raise FormatProblem(
            f"not a VTK XML UnstructuredGrid (<{root.tag[:30]} type={root.get('type')!r}>)"
        )
    # meshio inflates without a limit: every array is decoded here first, within the limits
    # (app.io.limits), so meshio only ever sees data whose headers tell the truth
    arrays = _XmlArrays(root, appended, appended_b64)
    for k, element in enumerate(root.iter("DataArray")):
        arrays.read(element, f"DataArray {element.get('Name') or k}")
    from meshio import vtu  # deferred: meshio's import takes a while

    mesh = vtu.read(path)
    points = np.asarray(mesh.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise FormatProblem(f"points of shape {points.shape}")
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    faces, other = [], []
    for block in mesh.cells:
        cells = np.asarray(block.data, dtype=np.int64)
        if block.type not in _MESHIO_SURFACE:
            other.append(block.type)
            continue
        if block.type == "pixel":
            cells = cells[:, [0, 1, 3, 2]]
        k = cells.shape[1]
        offsets = np.arange(0, cells.size + 1, k, dtype=np.int64)
        faces.append(triangulate_polygons(cells.reshape(-1), offsets))
    return points, np.concatenate(faces) if faces else _EMPTY_FACES, other
