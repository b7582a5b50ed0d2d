"""Reading and writing triangle meshes.

``read_mesh`` turns OBJ, PLY, STL, OFF, legacy VTK, VTU, VTP, glTF and GLB files into a
:class:`~app.core.mesh.TriMesh`: polygons are fan-triangulated, parts and cell blocks merged,
coordinates kept exactly as stored (no centring, no scaling). Vertex order is the file's for
every format that has shared vertices, because landmarks refer to vertices by index. Only
glTF/GLB (whose exporters split vertices per face) and STL (which has no shared vertices at
all) are welded, merging exactly coincident vertices in first-occurrence order.

Every failure is a ``MeshError`` whose message is one line, ``<file>: <problem>``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from app.core.errors import InputError, MeshError
from app.core.mesh import TriMesh
from app.core.surface import SurfaceAttributes
from app.io import _gltf, _obj
from app.io._obj import read_obj
from app.io._plainformats import read_off, read_ply, read_stl
from app.io._polygons import FormatProblem
from app.io._vtkformats import read_vtk_legacy, read_vtp, read_vtu
from app.io.atomic import atomic_write_bytes, atomic_write_text
from app.io.limits import coordinate_problem, mesh_problem, regular_file_size

SUPPORTED_READ = (".obj", ".ply", ".stl", ".off", ".vtk", ".vtp", ".vtu", ".gltf", ".glb")
"""File extensions :func:`read_mesh` understands (lower case; matching ignores case)."""

_FORMAT_NAMES = {
    ".obj": "OBJ", ".ply": "PLY", ".stl": "STL", ".off": "OFF", ".vtk": "legacy VTK",
    ".vtp": "VTK PolyData", ".vtu": "VTK UnstructuredGrid", ".gltf": "glTF", ".glb": "GLB",
}  # fmt: skip
_MAX_MESSAGE = 300


def _one_line(message: str) -> str:
    text = " ".join(message.split())
    return text if len(text) <= _MAX_MESSAGE else text[: _MAX_MESSAGE - 3] + "..."


def _gltf_geometry(data: bytes, path: Path):
    doc = _gltf.load(data, path)
    parts = _gltf.scene_parts(doc, with_targets=False)
    vertices, faces, _, attributes = _gltf.merge_with_attributes(parts, doc, path.parent)
    return vertices, faces, attributes


def _vtu_geometry(data: bytes, path: Path):
    vertices, faces, others = read_vtu(data, str(path))
    if len(faces) == 0 and others:
        raise FormatProblem(
            f"no triangles or polygons (only {', '.join(sorted(set(others)))} cells)"
        )
    return vertices, faces


_READERS = {
    ".obj": lambda data, path: read_obj(data, path.parent),
    ".ply": lambda data, path: read_ply(data),
    ".stl": lambda data, path: read_stl(data),
    ".off": lambda data, path: read_off(data),
    ".vtk": lambda data, path: read_vtk_legacy(data),
    ".vtp": lambda data, path: read_vtp(data),
    ".vtu": _vtu_geometry,
    ".gltf": _gltf_geometry,
    ".glb": _gltf_geometry,
}


def _file_bytes(path: Path) -> bytes:
    if path.exists() and not path.is_dir():
        try:
            regular_file_size(path, "the file")  # no device, pipe or oversized file
        except FormatProblem as problem:
            raise MeshError(_one_line(f"{path}: {problem}")) from None
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MeshError(_one_line(f"{path}: no such file")) from None
    except IsADirectoryError:
        raise MeshError(_one_line(f"{path}: is a folder, not a mesh file")) from None
    except PermissionError:
        raise MeshError(_one_line(f"{path}: permission denied")) from None
    except OSError as err:
        raise MeshError(_one_line(f"{path}: cannot read ({err.strerror or err})")) from None
    if not data or data.isspace():  # (no copy of a big file, as strip() would make)
        raise MeshError(f"{path.name}: the file is empty")
    return data


def _parse(path: str | os.PathLike, parse) -> tuple[Path, Any]:
    """Open ``path``, run ``parse(data, path)`` and turn every failure into a one-line
    ``MeshError`` naming the file."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in _READERS:
        shown = f"'{path.suffix}'" if path.suffix else "no extension"
        raise MeshError(
            _one_line(
                f"{path.name}: unknown mesh format ({shown}); "
                f"supported: {', '.join(SUPPORTED_READ)}"
            )
        )
    data = _file_bytes(path)
    try:
        return path, parse(data, path)
    except FormatProblem as problem:
        raise MeshError(_one_line(f"{path.name}: {problem}")) from None
    except MeshError:
        raise
    except Exception as err:  # a library's own exception: rephrase, keep it chained for debugging
        detail = " ".join(str(err).split()) or type(err).__name__
        raise MeshError(
            _one_line(f"{path.name}: cannot read as {_FORMAT_NAMES[ext]} ({detail})")
        ) from err


def _to_trimesh(
    vertices: np.ndarray, faces: np.ndarray, name: str, attributes: SurfaceAttributes | None = None
) -> TriMesh:
    if len(faces) == 0:
        raise MeshError(f"{name}: no triangles or polygons")
    if beyond := mesh_problem(vertices, faces):  # the limits of app.io.limits
        raise MeshError(_one_line(f"{name}: {beyond}"))
    if len(vertices) == 0:
        raise MeshError(f"{name}: no vertices")
    try:
        return TriMesh(vertices, faces, name, attributes)
    except MeshError as err:
        raise MeshError(_one_line(str(err))) from None


def read_mesh(path: str | os.PathLike) -> TriMesh:
    """Read a surface mesh file.

    Parameters
    ----------
    path : str or path-like
        A file whose extension (any case) is one of :data:`SUPPORTED_READ`.

    Returns
    -------
    TriMesh
        ``vertices (n, 3) float64`` exactly as stored, ``faces (m, 3) int64``, ``name`` the
        file's basename. Unreferenced vertices are kept. For glTF/GLB the default scene's
        triangle primitives (also strips and fans) are merged with their node transforms
        applied; point and line primitives, which have their own vertex arrays, are skipped.

    Raises
    ------
    MeshError
        The file is missing, empty, truncated or malformed, has non-finite coordinates or an
        out-of-range face index, has no triangles or polygons, or an unknown extension. The
        message is one line naming the file.
    """
    path, parsed = _parse(path, lambda data, p: _READERS[p.suffix.lower()](data, p))
    attributes = parsed[2] if len(parsed) > 2 else None
    return _to_trimesh(parsed[0], parsed[1], path.name, attributes)


def read_glb_targets(path: str | os.PathLike) -> tuple[TriMesh, list[tuple[str, np.ndarray]]]:
    """Read a glTF/GLB with morph targets (blendshapes), e.g. one written by :func:`write_glb`.

    Parameters
    ----------
    path : str or path-like
        A ``.glb`` or ``.gltf`` file.

    Returns
    -------
    neutral : TriMesh
        The base shape, as :func:`read_mesh` would give it (node transforms applied), except
        that vertices are welded only where they coincide in every target as well.
    targets : list of (str, (n, 3) float64)
        Each morph target's name (from ``mesh.extras.targetNames``, else
        ``primitive.extras.targetNames``, else ``target_<i>``) and absolute positions
        (neutral + deltas). Targets of several primitives or meshes are matched by name.

    Raises
    ------
    MeshError
        As for :func:`read_mesh`, and when the file is not glTF/GLB.
    """
    if Path(path).suffix.lower() not in (".glb", ".gltf"):
        raise MeshError(
            _one_line(f"{Path(path).name}: morph targets can only be read from .glb or .gltf files")
        )

    def parse(data: bytes, p: Path):
        doc = _gltf.load(data, p)
        parts = _gltf.scene_parts(doc, with_targets=True)
        return _gltf.merge_with_attributes(parts, doc, p.parent)

    path, (vertices, faces, targets, attributes) = _parse(path, parse)
    neutral = _to_trimesh(vertices, faces, path.name, attributes)
    for name, positions in targets:
        if not np.isfinite(positions).all():
            raise MeshError(_one_line(f"{path.name}: morph target {name!r} is not finite"))
        problem = coordinate_problem(positions)
        if problem:
            raise MeshError(_one_line(f"{path.name}: morph target {name!r}: {problem}"))
    return neutral, targets


# ---------------------------------------------------------------------------------- writing


def _write(path: str | os.PathLike, data: bytes | str) -> None:
    try:
        if isinstance(data, str):
            atomic_write_text(path, data)
        else:
            atomic_write_bytes(path, data)
    except MeshError:
        raise
    except InputError as err:
        raise MeshError(str(err)) from err


def write_obj(
    path: str | os.PathLike, mesh: TriMesh, materials: bool = True, mtl: str | None = None
) -> list[str]:
    """Write ``mesh`` as a Wavefront OBJ, atomically.

    Parameters
    ----------
    path : str or path-like
        Target file; parent folders are created, an existing file is replaced only once the
        new one is complete.
    mesh : TriMesh
        Written with full double precision (coordinates read back bit-for-bit), every
        vertex in its order (also those no face uses). With ``mesh.attributes`` the original
        polygons are written with their ``vt``/``vn`` tables, ``g`` groups and ``usemtl``.
    materials : bool
        With materials in the attributes: also write ``<stem>.mtl`` beside the OBJ (each
        material's own MTL statements, image paths renamed) and copy (or, for images
        embedded in a glTF, write) its images there.
    mtl : str, optional
        The MTL's file name (default ``<stem>.mtl``): several OBJs of one character can
        share one.

    Returns
    -------
    list of str
        Notes for the user (a texture that could not be found), usually empty.

    Raises
    ------
    MeshError
        If the file cannot be written (the message names it).
    """
    path = Path(path)
    attrs = mesh.attributes
    with_mtl = bool(materials and attrs is not None and attrs.materials)
    mtl_name = (mtl or path.with_suffix(".mtl").name) if with_mtl else None
    notes: list[str] = []
    if with_mtl:
        assert attrs is not None
        stem = Path(str(mtl_name)).stem
        names, todo = _obj.material_files(attrs.materials, path.parent, stem)
        notes = _obj.copy_images(todo, _write)
        _write(path.parent / str(mtl_name), _obj.mtl_text(attrs.materials, names))
    _write(path, _obj.obj_text(mesh.vertices, mesh.faces, mesh.name, attrs, mtl_name))
    return notes


def _per_vertex(index, table, corner_vertex, n: int):
    """(n, w) values per vertex if every corner of a vertex has the same one, else None."""
    if index is None or table is None or (index < 0).any():
        return None
    values = table[index]
    out = np.zeros((n, values.shape[1]))
    out[corner_vertex] = values
    if not np.array_equal(out[corner_vertex], values):
        return None
    return out


def _ply_bytes(mesh: TriMesh) -> bytes:
    a = mesh.attributes
    n = mesh.n_vertices
    columns = [("x", mesh.vertices[:, 0]), ("y", mesh.vertices[:, 1]), ("z", mesh.vertices[:, 2])]
    corner_uv = None
    if a is not None:
        uv = _per_vertex(a.uv_index, a.uv, a.corner_vertex, n) if a.has_uv else None
        if uv is not None:
            columns += [("s", uv[:, 0]), ("t", uv[:, 1])]
        elif a.has_uv:
            corner_uv = a.corner_uv()
        nrm = _per_vertex(a.normal_index, a.normal, a.corner_vertex, n) if a.has_normals else None
        if nrm is not None:
            columns += [("nx", nrm[:, 0]), ("ny", nrm[:, 1]), ("nz", nrm[:, 2])]
        sizes, conn = a.sizes, a.corner_vertex
    else:
        sizes, conn = np.full(len(mesh.faces), 3), mesh.faces.reshape(-1)
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment {' '.join(mesh.name.split()) or 'mesh'}\n"
        f"element vertex {n}\n"
        + "".join(f"property double {name}\n" for name, _ in columns)
        + f"element face {len(sizes)}\n"
        "property list uchar int vertex_indices\n"
        + ("property list uchar float texcoord\n" if corner_uv is not None else "")
        + "end_header\n"
    )
    vertex = np.empty(n, dtype=[(name, "<f8") for name, _ in columns])
    for name, values in columns:
        vertex[name] = values
    parts = [header.encode("ascii"), vertex.tobytes()]
    k0 = int(sizes[0]) if len(sizes) else 3
    if (sizes == k0).all() and corner_uv is None:  # one polygon size: one numpy record array
        faces = np.empty(len(sizes), dtype=[("n", "u1"), ("i", "<i4", (k0,))])
        faces["n"] = k0
        faces["i"] = conn.reshape(-1, k0)
        parts.append(faces.tobytes())
    else:
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        conn32 = conn.astype("<i4")
        uv32 = None if corner_uv is None else np.nan_to_num(corner_uv).astype("<f4")
        for p, k in enumerate(sizes.tolist()):
            s, e = offsets[p], offsets[p + 1]
            parts.append(bytes([k]) + conn32[s:e].tobytes())
            if uv32 is not None:
                parts.append(bytes([2 * k]) + uv32[s:e].tobytes())
    return b"".join(parts)


def write_ply(path: str | os.PathLike, mesh: TriMesh) -> None:
    """Write ``mesh`` as a binary little-endian PLY with double coordinates, atomically.

    Parameters
    ----------
    path : str or path-like
        Target file (parent folders are created).
    mesh : TriMesh
        Every vertex in its order. With ``mesh.attributes``: the original polygons, and the
        UVs (``s t``) and normals (``nx ny nz``) per vertex where each vertex has one, else
        the UVs per corner as MeshLab's face ``texcoord`` list.

    Raises
    ------
    MeshError
        If the file cannot be written, the mesh has 2**31 vertices or more, or a polygon
        more than 127 corners.
    """
    if mesh.n_vertices >= 2**31:
        raise MeshError(f"{Path(path).name}: too many vertices for PLY int indices")
    if mesh.attributes is not None and mesh.attributes.sizes.max(initial=3) > 127:
        raise MeshError(f"{Path(path).name}: a polygon has more than 127 corners (PLY uchar)")
    _write(path, _ply_bytes(mesh))


def write_glb(
    path: str | os.PathLike,
    neutral: TriMesh,
    targets: list[tuple[str, np.ndarray]],
    *,
    normal_deltas: bool = False,
) -> None:
    """Write a blendshape GLB: the neutral mesh plus one morph target per expression.

    Parameters
    ----------
    path : str or path-like
        Target ``.glb`` file, written atomically.
    neutral : TriMesh
        Stored as POSITION (float32), NORMAL (float32; the authored normals when
        ``neutral.attributes`` has them, else area-weighted) and uint32 indices. With
        attributes: TEXCOORD_0, one primitive per material with its base colour and its
        base-colour image embedded; glTF vertices split where a vertex has several UVs or
        normals, the mesh's own vertices first in their order (each seam copy after them).
    targets : list of (str, (n, 3) float array)
        Name and absolute vertex positions of each expression. Stored as float32 POSITION
        deltas (``positions - neutral``, computed in double precision) with accessor min/max,
        sparse when at most half the vertices move. The names go to
        ``mesh.extras.targetNames`` (what Blender and three.js use as shape-key names) and
        ``primitive.extras.targetNames``; all ``mesh.weights`` are 0.
    normal_deltas : bool
        Also store each target's NORMAL deltas (the change of the area-weighted normals).

    Raises
    ------
    MeshError
        If a name is empty or repeated, positions have the wrong shape or are not finite,
        a value does not fit float32, or the file cannot be written.
    """
    file = Path(path).name
    seen: set[str] = set()
    checked = []
    for i, entry in enumerate(targets):
        try:
            name, positions = entry
        except (TypeError, ValueError):
            raise MeshError(f"{file}: target {i} is not a (name, positions) pair") from None
        if not isinstance(name, str) or not name.strip():
            raise MeshError(f"{file}: target {i} has an empty name")
        if name in seen:
            raise MeshError(_one_line(f"{file}: target name {name!r} is used twice"))
        seen.add(name)
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != neutral.vertices.shape:
            raise MeshError(
                _one_line(
                    f"{file}: target {name!r} has shape {positions.shape}, "
                    f"the neutral mesh {neutral.vertices.shape}"
                )
            )
        if not np.isfinite(positions).all():
            raise MeshError(_one_line(f"{file}: target {name!r} has non-finite positions"))
        checked.append((name, positions))
    limit = float(np.finfo(np.float32).max)
    if np.abs(neutral.vertices).max() > limit or any(
        np.abs(p - neutral.vertices).max() > limit for _, p in checked
    ):
        raise MeshError(f"{file}: coordinates too large for glTF's float32")
    mesh_name = Path(neutral.name).stem or "mesh"
    _write(
        path,
        _gltf.build_glb(
            neutral.vertices,
            neutral.faces,
            checked,
            mesh_name,
            attributes=neutral.attributes,
            normal_deltas=normal_deltas,
        ),
    )
