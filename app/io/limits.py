"""What a mesh reader may read and allocate, and which files a glTF may point at.

The readers take untrusted files: a glTF's buffer ``uri`` names another file, a header announces
counts, a compressed block says how large it inflates to. Every such claim is checked here
against the real file and against the limits below *before* anything is read, allocated or
decompressed, and decompression stops at the size the header declared. A refusal is a
:class:`~app.io._polygons.FormatProblem` naming the limit (the reader adds the file name).

The limits (also in the README, "Hostile input"):

- a mesh file, or a file a glTF buffer points at, of at most :data:`MAX_FILE_BYTES`;
- at most :data:`MAX_VERTICES` vertices and :data:`MAX_FACES` triangles (also per glTF
  accessor and per header count);
- at most :data:`MAX_DECOMPRESSED` bytes inflated from one file's compressed blocks;
- coordinates of magnitude at most :data:`MAX_COORDINATE` and a mesh at least
  :data:`MIN_EXTENT` across (squared distances of larger or smaller values overflow or underflow
  the engine's float64 arithmetic).

glTF URIs (:func:`resolve_uri`): a ``data:`` URI, or a relative path that stays inside the
glTF file's folder once symbolic links are followed and names a regular file; absolute paths,
``..`` out of the folder, URLs (any ``scheme:``), devices and links out are refused.
"""

from __future__ import annotations

import base64
import binascii
import lzma
import os
import re
import stat
import zlib
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from app.io._polygons import FormatProblem

MAX_FILE_BYTES = 1 << 30
"""Largest mesh file (or glTF buffer file) read: 1 GiB."""
MAX_VERTICES = 10_000_000
"""Most vertices a mesh (or any one glTF accessor or header count) may have."""
MAX_FACES = 20_000_000
"""Most triangles (or polygon corners, per header count) a mesh may have."""
MAX_DECOMPRESSED = 1 << 30
"""Most bytes inflated from the compressed blocks of one file: 1 GiB."""
MAX_COORDINATE = 1e12
"""Largest magnitude of a coordinate (any unit): squares and cross products stay finite."""
MIN_EXTENT = 1e-9
"""Smallest diagonal of a mesh's bounding box: below, squared lengths underflow."""


def _size(n: int | float) -> str:
    if n >= 1 << 30:
        return f"{n / (1 << 30):.3g} GiB"
    if n >= 1 << 20:
        return f"{n / (1 << 20):.3g} MiB"
    return f"{int(n)} bytes"


def check_file_size(n_bytes: int, what: str = "the file") -> None:
    """Refuse a file larger than :data:`MAX_FILE_BYTES`."""
    if n_bytes > MAX_FILE_BYTES:
        raise FormatProblem(
            f"{what} has {_size(n_bytes)}, more than the reader's limit of "
            f"{_size(MAX_FILE_BYTES)} per file"
        )


def check_count(n: str | int | float, what: str, limit: int | None = None) -> int:
    """``n`` as an int if it is a count within ``limit`` (default :data:`MAX_VERTICES`)."""
    limit = MAX_VERTICES if limit is None else limit
    try:
        value = int(n)
    except (TypeError, ValueError, OverflowError):
        raise FormatProblem(f"{what}: bad count {str(n)[:20]!r}") from None
    if value < 0:
        raise FormatProblem(f"{what}: negative count {value}")
    if value > limit:
        raise FormatProblem(f"{what}: {value} is more than the reader's limit of {limit}")
    return value


def check_mesh_size(n_vertices: int, n_faces: int) -> None:
    """Refuse a mesh beyond :data:`MAX_VERTICES` / :data:`MAX_FACES`."""
    check_count(n_vertices, "vertices", MAX_VERTICES)
    check_count(n_faces, "triangles", MAX_FACES)


def coordinate_problem(vertices: np.ndarray) -> str | None:
    """Why finite ``(n, 3)`` coordinates are out of the engine's range, or ``None``."""
    if len(vertices) == 0 or vertices.ndim != 2 or not np.isfinite(vertices).all():
        return None  # empty, misshapen or non-finite: the mesh's own checks say so
    big = np.abs(vertices).max(axis=1)
    worst = int(np.argmax(big))
    if big[worst] > MAX_COORDINATE:
        return (
            f"vertex {worst} has a coordinate of {big[worst]:.3g}, beyond the limit of "
            f"{MAX_COORDINATE:.0e} (scale the mesh down)"
        )
    extent = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    if extent < MIN_EXTENT:
        return (
            f"the mesh is {extent:.3g} across, less than the limit of {MIN_EXTENT:.0e} "
            "(scale the mesh up)"
        )
    return None


def mesh_problem(vertices, faces) -> str | None:
    """Why a mesh is beyond the limits (counts, then coordinates), or ``None``."""
    try:
        check_mesh_size(len(vertices), len(faces))
    except FormatProblem as problem:
        return str(problem)
    return coordinate_problem(np.asarray(vertices, dtype=np.float64))


# ------------------------------------------------------------------------------- reading


def regular_file_size(path: Path, what: str) -> int:
    """The size of ``path`` if it is a regular file within :data:`MAX_FILE_BYTES`."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise FormatProblem(f"{what} does not exist") from None
    except OSError as err:
        raise FormatProblem(f"{what} cannot be read ({err.strerror or err})") from None
    if stat.S_ISDIR(info.st_mode):
        raise FormatProblem(f"{what} is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise FormatProblem(f"{what} is not a regular file (a device or pipe)")
    check_file_size(info.st_size, what)
    return info.st_size


def read_prefix(path: Path, n_bytes: int, what: str) -> bytes:
    """The first ``n_bytes`` of the regular file ``path`` (never more), checked to exist."""
    size = regular_file_size(path, what)
    if size < n_bytes:
        raise FormatProblem(f"{what} has {size} bytes but the buffer declares {n_bytes}")
    try:
        with open(path, "rb") as f:
            data = f.read(n_bytes)
    except OSError as err:
        raise FormatProblem(f"{what} cannot be read ({err.strerror or err})") from None
    if len(data) < n_bytes:
        raise FormatProblem(f"{what} has {len(data)} bytes but the buffer declares {n_bytes}")
    return data


_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def resolve_uri(uri: object, folder: Path, what: str) -> Path:
    """The file a glTF ``uri`` (not a ``data:`` URI) names inside ``folder``.

    Refused: a non-string, an empty URI, a URL or any other ``scheme:``, an absolute path (also
    a Windows drive or UNC path), a path that leaves ``folder`` (by ``..`` or by a symbolic
    link), and anything that is not a regular file (devices, pipes, folders).
    """
    if not isinstance(uri, str) or not uri.strip():
        raise FormatProblem(f"{what}: the uri is not a non-empty string")
    shown = uri if len(uri) <= 60 else uri[:57] + "..."
    if _SCHEME.match(uri) and not re.match(r"^[A-Za-z]:[\\/]", uri):
        raise FormatProblem(
            f"{what}: uri {shown!r} is a URL; only data: URIs and files beside the glTF are read"
        )
    name = unquote(uri)
    if "\0" in name:
        raise FormatProblem(f"{what}: uri {shown!r} contains a NUL byte")
    if name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", name) or Path(name).is_absolute():
        raise FormatProblem(
            f"{what}: uri {shown!r} is an absolute path; only files beside the glTF are read"
        )
    root = folder.resolve()
    target = (root / name.replace("\\", "/")).resolve()
    if target != root and root not in target.parents:
        raise FormatProblem(
            f"{what}: uri {shown!r} points outside the glTF file's folder; only files beside "
            "it are read"
        )
    regular_file_size(target, f"{what}: uri {shown!r}")
    return target


def data_uri_bytes(uri: str, declared: int, what: str) -> bytes:
    """The first ``declared`` bytes of a base64 ``data:`` URI, decoding no more than that.

    The payload's decoded size is computed from its length first: shorter than ``declared`` is
    refused as truncated, without decoding anything.
    """
    head, sep, payload = uri.partition(",")
    if not sep or ";base64" not in head:
        raise FormatProblem(f"{what}: a data URI without ;base64 payload")
    payload = "".join(payload.split()) if any(c.isspace() for c in payload[:4096]) else payload
    padding = len(payload) - len(payload.rstrip("="))
    decoded = len(payload) * 3 // 4 - min(padding, 2)
    if decoded < declared:
        raise FormatProblem(
            f"{what}: the data URI holds {decoded} bytes but the buffer declares {declared}"
        )
    needed = -(-declared // 3) * 4
    try:
        data = base64.b64decode(payload[:needed], validate=True)
    except (binascii.Error, ValueError):
        raise FormatProblem(f"{what}: bad base64 data URI") from None
    return data[:declared]


# ------------------------------------------------------------------------------- inflating


class Inflater:
    """Decompresses the blocks of one file, within :data:`MAX_DECOMPRESSED` in total.

    Parameters
    ----------
    method : {"zlib", "lzma"}
    """

    def __init__(self, method: str):
        if method not in ("zlib", "lzma"):
            raise ValueError(method)
        self.method = method
        self.total = 0

    def declare(self, n_bytes: int, what: str) -> None:
        """Check a header's announced uncompressed size before decompressing anything."""
        if n_bytes < 0:
            raise FormatProblem(f"{what}: negative uncompressed size in the header")
        if self.total + n_bytes > MAX_DECOMPRESSED:
            raise FormatProblem(
                f"{what}: the header announces {_size(self.total + n_bytes)} uncompressed, "
                f"more than the reader's limit of {_size(MAX_DECOMPRESSED)}"
            )

    def block(self, data: bytes, size: int, what: str) -> bytes:
        """Inflate one block that must give exactly ``size`` bytes; stops after ``size + 1``."""
        self.declare(size, what)
        try:
            if self.method == "zlib":
                z = zlib.decompressobj()
                out = z.decompress(data, size + 1)
            else:
                x = lzma.LZMADecompressor()
                out = x.decompress(data, max_length=size + 1)
        except (zlib.error, lzma.LZMAError):
            raise FormatProblem(f"{what}: corrupt compressed data") from None
        if len(out) > size:
            raise FormatProblem(
                f"{what}: a compressed block inflates beyond the {size} bytes its header "
                "declares (stopped there)"
            )
        if len(out) < size:
            raise FormatProblem(
                f"{what}: a compressed block inflates to {len(out)} bytes, its header "
                f"declares {size}"
            )
        self.total += size
        return out
