"""Wavefront OBJ (+ MTL): reading with UVs, normals, materials, groups and the original
polygons kept; writing them back, with the MTL and its images copied beside the OBJ.

Two readers give the same result: a vectorised one (:func:`_read_fast`: the file split into
lines with numpy, each record kind's numbers parsed at once by numpy's C parser) for files
written the usual way (one format of face corner throughout, no comments after data, no line
continuations), and a line-by-line one (:func:`read_obj_reference`) for everything else and
for the precise message about a bad line. Vertex order is always the file's.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from app.core.surface import Material, SurfaceAttributes, fan_attributes
from app.io._polygons import FormatProblem, float_rows, triangulate_polygons

Result = tuple[np.ndarray, np.ndarray, SurfaceAttributes]


# ------------------------------------------------------------------------------ MTL


def read_mtl(path: Path) -> list[Material]:
    """The materials of an MTL file (an unreadable file gives none: the OBJ still loads)."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return []
    out: list[Material] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip() if not raw.lstrip().startswith("map") else raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        key = parts[0]
        if key == "newmtl":
            out.append(Material(" ".join(parts[1:]) or "material"))
            continue
        if not out:
            continue
        m = out[-1]
        m.mtl_lines.append(line)
        try:
            if key == "Kd" and len(parts) >= 4:
                m.base_color = (float(parts[1]), float(parts[2]), float(parts[3]), m.base_color[3])
            elif key == "d" and len(parts) >= 2:
                m.base_color = (*m.base_color[:3], float(parts[1]))
            elif key == "Tr" and len(parts) >= 2:
                m.base_color = (*m.base_color[:3], 1.0 - float(parts[1]))
        except ValueError:
            pass
        if key.lower().startswith("map_") or key.lower() in ("bump", "disp", "decal", "refl"):
            image = _map_file(parts[1:], path.parent)
            if image is not None:
                m.maps[len(m.mtl_lines) - 1] = image
                if key == "map_Kd":
                    m.texture = image
    return out


def _map_file(args: list[str], folder: Path) -> Path | None:
    """The image a map statement names: its last argument(s) after the options."""
    if not args:
        return None
    name = args[-1]
    for k in range(len(args)):  # file names with spaces: the longest tail that exists
        candidate = folder / " ".join(args[k:])
        if candidate.is_file():
            return candidate.resolve()
    return (folder / name).resolve()


def _materials(libs: list[str], folder: Path) -> list[Material]:
    out: list[Material] = []
    for lib in libs:
        out += read_mtl(folder / lib)
    return out


# --------------------------------------------------------------------- reference reader


def read_obj_reference(data: bytes, folder: Path | None = None) -> Result:
    """Read an OBJ line by line (any valid file; the reference for the fast reader).

    Records: ``v`` (x y z; a 4th value, w or a colour, ignored), ``vt`` (u v), ``vn``,
    ``f``/``fo`` with ``i``, ``i/t``, ``i//n`` or ``i/t/n`` corners (negative indices are
    relative), ``usemtl``, ``mtllib``, ``g``/``o``; others are ignored.
    """
    text = data.decode("utf-8", errors="replace")
    if "\\\n" in text or "\\\r\n" in text:
        text = text.replace("\\\r\n", " ").replace("\\\n", " ")
    coords: list[list[str]] = []
    coord_lines: list[int] = []
    uvs: list[list[str]] = []
    uv_lines: list[int] = []
    normals: list[list[str]] = []
    normal_lines: list[int] = []
    conn: list[int] = []
    conn_uv: list[int] = []
    conn_n: list[int] = []
    sizes: list[int] = []
    face_lines: list[int] = []
    face_mat: list[int] = []
    face_group: list[int] = []
    libs: list[str] = []
    mat_names: list[str] = []
    groups: list[str] = []
    current_mat, current_group = -1, -1
    for lineno, line in enumerate(text.splitlines(), 1):
        if "#" in line:
            line = line[: line.index("#")]
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "v":
            if len(parts) < 4:
                raise FormatProblem(f"line {lineno}: a vertex needs 3 coordinates")
            coords.append(parts[1:4])
            coord_lines.append(lineno)
        elif key == "vt":
            if len(parts) < 2:
                raise FormatProblem(f"line {lineno}: a texture coordinate needs a value")
            uvs.append((parts[1:3] + ["0"])[:2])
            uv_lines.append(lineno)
        elif key == "vn":
            if len(parts) < 4:
                raise FormatProblem(f"line {lineno}: a normal needs 3 coordinates")
            normals.append(parts[1:4])
            normal_lines.append(lineno)
        elif key in ("f", "fo"):
            if len(parts) < 4:
                raise FormatProblem(
                    f"line {lineno}: a face needs at least 3 vertices, got {len(parts) - 1}"
                )
            counts = (len(coords), len(uvs), len(normals))
            for tok in parts[1:]:
                fields = tok.split("/")
                if len(fields) > 3:
                    raise FormatProblem(f"line {lineno}: bad vertex index {tok!r}")
                out = []
                for k, (target, count) in enumerate(
                    zip((conn, conn_uv, conn_n), counts, strict=True)
                ):
                    value = fields[k] if k < len(fields) else ""
                    if value == "":
                        if k == 0:
                            raise FormatProblem(f"line {lineno}: bad vertex index {tok!r}")
                        out.append((target, -1))
                        continue
                    try:
                        index = int(value)
                    except ValueError:
                        raise FormatProblem(f"line {lineno}: bad vertex index {tok!r}") from None
                    if index == 0:
                        raise FormatProblem(f"line {lineno}: vertex index 0 (OBJ counts from 1)")
                    out.append((target, index - 1 if index > 0 else count + index))
                for target, index in out:
                    target.append(index)
            sizes.append(len(parts) - 1)
            face_lines.append(lineno)
            face_mat.append(current_mat)
            face_group.append(current_group)
        elif key == "usemtl":
            name = " ".join(parts[1:])
            if name not in mat_names:
                mat_names.append(name)
            current_mat = mat_names.index(name)
        elif key == "mtllib":
            libs.append(" ".join(parts[1:]))
        elif key in ("g", "o"):
            name = " ".join(parts[1:]) or "default"
            if name not in groups:
                groups.append(name)
            current_group = groups.index(name)
    vertices = float_rows(coords, 3, lambda i: f"line {coord_lines[i]}")
    uv = float_rows(uvs, 2, lambda i: f"line {uv_lines[i]}") if uvs else None
    nrm = float_rows(normals, 3, lambda i: f"line {normal_lines[i]}") if normals else None
    offsets = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])
    conn_arr = np.asarray(conn, dtype=np.int64)
    where = _face_line(face_lines)
    _check_range(conn_arr, offsets, len(vertices), where, "vertex", "vertices")
    uv_arr = np.asarray(conn_uv, dtype=np.int64)
    n_arr = np.asarray(conn_n, dtype=np.int64)
    _check_range(uv_arr, offsets, len(uvs), where, "texture coordinate", "texture coordinates", -1)
    _check_range(n_arr, offsets, len(normals), where, "normal", "normals", -1)
    return _result(
        vertices, conn_arr, offsets, uv, uv_arr, nrm, n_arr,
        np.asarray(face_mat, dtype=np.int64), mat_names, libs,
        np.asarray(face_group, dtype=np.int64), groups, folder,
    )  # fmt: skip


def _face_line(face_lines):
    return lambda i: f"line {face_lines[i]}"


def _check_range(conn, offsets, n, where, what, plural, allow=None) -> None:
    bad = (conn < 0) | (conn >= n)
    if allow is not None:
        bad &= conn != allow
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        face = int(np.searchsorted(offsets, first, side="right")) - 1
        raise FormatProblem(
            f"{where(face)}: face refers to {what} {int(conn[first]) + 1} "
            f"but the file has {n} {plural}"
        )


def _result(
    vertices, conn, offsets, uv, uv_index, normal, normal_index,
    face_mat, mat_names, libs, face_group, groups, folder,
) -> Result:  # fmt: skip
    faces = triangulate_polygons(conn, offsets, "face")
    materials = _materials(libs, folder) if folder is not None and libs else []
    by_name = {m.name: i for i, m in enumerate(materials)}
    for name in mat_names:
        if name not in by_name:
            by_name[name] = len(materials)
            materials.append(Material(name))
    if mat_names:
        lookup = np.array([by_name[n] for n in mat_names] + [-1], dtype=np.int64)
        polygon_material = lookup[face_mat]  # -1 indexes the trailing -1
    else:
        polygon_material = None
    has_uv = uv is not None and len(uv_index) and (uv_index >= 0).any()
    has_n = normal is not None and len(normal_index) and (normal_index >= 0).any()
    attrs = fan_attributes(
        conn,
        offsets,
        uv=uv if has_uv else None,
        uv_index=uv_index if has_uv else None,
        normal=normal if has_n else None,
        normal_index=normal_index if has_n else None,
        materials=materials,
        polygon_material=polygon_material,
        groups=list(groups),
        polygon_group=face_group if groups else None,
        mtllib=list(libs),
    )
    return vertices, faces, attrs


# -------------------------------------------------------------------------- fast reader


class _Unusual(Exception):
    """The file needs the line-by-line reader."""


def _float_records(data: bytes, buf, starts, ends, skip: int, width: int) -> np.ndarray:
    """The numbers of records (``v``, ``vt``, ``vn`` lines) as (n, width) float64."""
    from app.io import _obj_kernel as _kernel

    out = np.empty((len(starts), width))
    slow = np.zeros((len(starts), width), dtype=bool)
    if _kernel.parse_float_lines(buf, starts, ends, skip, width, out, slow, _kernel.POW10) >= 0:
        raise _Unusual
    for i, k in zip(*np.nonzero(slow), strict=True):  # beyond the fast path: float() itself
        out[i, k] = float(data[starts[i] : ends[i]].split()[k + 1])
    return out


def _read_fast(data: bytes, folder: Path | None) -> Result:
    from app.io import _obj_kernel as _kernel  # numba: loaded at the first OBJ read

    if b"\\\n" in data or b"\\\r\n" in data:
        raise _Unusual
    buf = np.frombuffer(data, dtype=np.uint8)
    n_lines = data.count(b"\n") + 1
    starts = np.empty(n_lines, dtype=np.int64)
    ends = np.empty(n_lines, dtype=np.int64)
    kinds = np.empty(n_lines, dtype=np.int8)
    n_lines = _kernel.split_lines(buf, starts, ends, kinds)
    starts, ends, kinds = starts[:n_lines], ends[:n_lines], kinds[:n_lines]
    if (kinds == _kernel.INDENTED).any():
        raise _Unusual  # text after leading spaces: the reference reader
    is_v, is_vt = kinds == _kernel.V, kinds == _kernel.VT
    is_vn, is_f = kinds == _kernel.VN, kinds == _kernel.F
    other = kinds == _kernel.OTHER
    libs: list[str] = []
    mat_names: list[str] = []
    groups: list[str] = []
    events: list[tuple[int, str, int]] = []  # (line rank, kind, index)
    for rank in np.flatnonzero(other).tolist():
        text = data[starts[rank] : ends[rank]].decode("utf-8", errors="replace")
        parts = text.split("#", 1)[0].split()
        if not parts:
            continue
        key = parts[0]
        if key == "fo" or key.startswith(("v", "f")) and key not in ("vp",):
            raise _Unusual  # e.g. "fo", or a record glued to its numbers
        if key == "mtllib":
            libs.append(" ".join(parts[1:]))
        elif key == "usemtl":
            name = " ".join(parts[1:])
            if name not in mat_names:
                mat_names.append(name)
            events.append((rank, "m", mat_names.index(name)))
        elif key in ("g", "o"):
            name = " ".join(parts[1:]) or "default"
            if name not in groups:
                groups.append(name)
            events.append((rank, "g", groups.index(name)))

    n_v, n_vt, n_vn, n_f = (int(m.sum()) for m in (is_v, is_vt, is_vn, is_f))
    vertices = _float_records(data, buf, starts[is_v], ends[is_v], 1, 3)
    uv = _float_records(data, buf, starts[is_vt], ends[is_vt], 2, 2) if n_vt else None
    normal = _float_records(data, buf, starts[is_vn], ends[is_vn], 2, 3) if n_vn else None
    if not np.isfinite(vertices).all() or (uv is not None and not np.isfinite(uv).all()):
        raise _Unusual
    if normal is not None and not np.isfinite(normal).all():
        raise _Unusual
    fs, fe = starts[is_f], ends[is_f]
    sizes = np.empty(n_f, dtype=np.int64)
    n_corners = int(_kernel.count_corners(buf, fs, fe, sizes))
    if n_f and sizes.min() < 3:
        raise _Unusual
    conn = np.empty(n_corners, dtype=np.int64)
    uv_col = np.empty(n_corners, dtype=np.int64)
    n_col = np.empty(n_corners, dtype=np.int64)
    if _kernel.parse_face_lines(buf, fs, fe, conn, uv_col, n_col) >= 0:
        raise _Unusual
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    face_rank = np.flatnonzero(is_f)
    if (conn < 0).any() or (uv_col < 0).any() or (n_col < 0).any():
        # relative indices: counts of each record kind before each face line
        before = [np.searchsorted(np.flatnonzero(m), face_rank) for m in (is_v, is_vt, is_vn)]
        for col, b in zip((conn, uv_col, n_col), before, strict=True):
            rel = col < 0
            col[rel] += np.repeat(b, sizes)[rel] + 1
    conn -= 1
    uv_index = uv_col - 1  # absent (0) becomes -1
    n_index = n_col - 1
    for index, n in ((conn, n_v), (uv_index, n_vt), (n_index, n_vn)):
        if len(index) and (index.max() >= n or index.min() < (0 if index is conn else -1)):
            raise _Unusual  # the reference reader names the line
    face_mat = np.full(n_f, -1, dtype=np.int64)
    face_group = np.full(n_f, -1, dtype=np.int64)
    for kind, target in (("m", face_mat), ("g", face_group)):
        ranks = np.array([r for r, k, _ in events if k == kind], dtype=np.int64)
        if len(ranks):
            which = np.searchsorted(ranks, face_rank) - 1
            ids = np.array([i for _, k, i in events if k == kind], dtype=np.int64)
            target[:] = np.where(which >= 0, ids[np.maximum(which, 0)], -1)
    return _result(
        vertices, conn, offsets, uv, uv_index, normal, n_index,
        face_mat, mat_names, libs, face_group, groups, folder,
    )  # fmt: skip


def read_obj(data: bytes, folder: Path | None = None) -> Result:
    """Read an OBJ (see the module docstring): ``(vertices, faces, attributes)``."""
    try:
        return _read_fast(data, folder)
    except _Unusual:
        return read_obj_reference(data, folder)


# ------------------------------------------------------------------------------ writing


def _fmt(values: np.ndarray) -> list[str]:
    # repr() of a Python float is the shortest string that reads back to the same double
    return [" ".join(map(repr, row)) for row in values.tolist()]


def obj_text(
    vertices: np.ndarray,
    faces: np.ndarray,
    name: str,
    attributes: SurfaceAttributes | None,
    mtl_name: str | None,
) -> str:
    """The OBJ text: the original polygons with ``vt``/``vn``/``usemtl``/``g`` when the
    attributes have them, else the triangles."""
    head = f"# {name}: {len(vertices)} vertices"
    lines = []
    if attributes is None:
        lines.append(f"{head}, {len(faces)} triangles")
        lines += ["v " + r for r in _fmt(vertices)]
        lines += [f"f {a} {b} {c}" for a, b, c in (faces + 1).tolist()]
        return "\n".join(lines) + "\n"
    a = attributes
    lines.append(f"{head}, {a.n_polygons} polygons, {len(faces)} triangles")
    if mtl_name and a.materials and a.polygon_material is not None:
        lines.append(f"mtllib {mtl_name}")
    lines += ["v " + r for r in _fmt(vertices)]
    uv_i = a.uv_index if a.has_uv else None
    n_i = a.normal_index if a.has_normals else None
    if uv_i is not None:
        assert a.uv is not None
        lines += ["vt " + r for r in _fmt(a.uv)]
    if n_i is not None:
        assert a.normal is not None
        lines += ["vn " + r for r in _fmt(a.normal)]
    v1 = (a.corner_vertex + 1).astype(str)
    if uv_i is not None and n_i is not None:
        corner = np.char.add(np.char.add(np.char.add(v1, "/"), (uv_i + 1).astype(str)), "/")
        corner = np.char.add(corner, (n_i + 1).astype(str))
        corner = np.where(
            uv_i < 0, np.char.add(np.char.add(v1, "//"), (n_i + 1).astype(str)), corner
        )
        corner = np.where(
            n_i < 0, np.char.add(np.char.add(v1, "/"), (uv_i + 1).astype(str)), corner
        )
        corner = np.where((uv_i < 0) & (n_i < 0), v1, corner)
    elif uv_i is not None:
        corner = np.where(uv_i < 0, v1, np.char.add(np.char.add(v1, "/"), (uv_i + 1).astype(str)))
    elif n_i is not None:
        corner = np.where(n_i < 0, v1, np.char.add(np.char.add(v1, "//"), (n_i + 1).astype(str)))
    else:
        corner = v1
    corners = corner.tolist()
    mat = a.polygon_material if (mtl_name and a.materials) else None
    grp = a.polygon_group if a.groups else None
    cur_m, cur_g = -2, -2
    offsets = a.offsets.tolist()
    mat_l = mat.tolist() if mat is not None else None
    grp_l = grp.tolist() if grp is not None else None
    for p in range(a.n_polygons):
        if grp_l is not None and grp_l[p] != cur_g:
            cur_g = grp_l[p]
            lines.append(f"g {a.groups[cur_g]}" if cur_g >= 0 else "g default")
        if mat_l is not None and mat_l[p] != cur_m:
            cur_m = mat_l[p]
            if cur_m >= 0:
                lines.append(f"usemtl {a.materials[cur_m].name}")
        lines.append("f " + " ".join(corners[offsets[p] : offsets[p + 1]]))
    return "\n".join(lines) + "\n"


def mtl_text(materials: list[Material], images: dict[int, str]) -> str:
    """An MTL of ``materials``: each one's own statements, its image paths replaced by the
    names in ``images`` (keyed by ``id`` of the source path), else Kd / d / map_Kd."""
    out = ["# materials written by expression-cloning"]
    for m in materials:
        out.append(f"newmtl {m.name}")
        if m.mtl_lines:
            for k, line in enumerate(m.mtl_lines):
                if k in m.maps:
                    head = line.split()[0]
                    opts = _map_options(line)
                    out.append(" ".join([head, *opts, images[id(m.maps[k])]]))
                else:
                    out.append(line)
        else:
            r, g, b, d = m.base_color
            out.append(f"Kd {r!r} {g!r} {b!r}")
            if d < 1.0:
                out.append(f"d {d!r}")
            if id(m) in images:
                out.append(f"map_Kd {images[id(m)]}")
        out.append("")
    return "\n".join(out)


def _map_options(line: str) -> list[str]:
    """The options of a map statement (everything between the keyword and the file)."""
    parts = line.split()[1:]
    opts: list[str] = []
    i = 0
    while i < len(parts) - 1 and parts[i].startswith("-"):
        j = i + 1
        while j < len(parts) - 1 and not parts[j].startswith("-"):
            try:
                float(parts[j])
            except ValueError:
                if parts[i] not in ("-imfchan", "-type", "-clamp", "-blendu", "-blendv"):
                    break
            j += 1
            if parts[i] in ("-imfchan", "-type", "-clamp", "-blendu", "-blendv", "-bm"):
                break
        opts += parts[i:j]
        i = j
    return opts


def material_files(
    materials: list[Material], folder: Path, stem: str
) -> tuple[dict[int, str], list[tuple[Path | bytes, Path]]]:
    """The names the MTL gives each image and what to copy (or write) where."""
    names: dict[int, str] = {}
    todo: list[tuple[Path | bytes, Path]] = []
    used: dict[str, object] = {}

    def claim(wanted: str, source) -> str:
        name, k = wanted, 1
        while name in used and used[name] != source:
            base, ext = os.path.splitext(wanted)
            name = f"{base}_{k}{ext}"
            k += 1
        used[name] = source
        return name

    for m in materials:
        sources = list(m.maps.values()) if m.mtl_lines else []
        for src in sources:
            names[id(src)] = claim(src.name, src)
            todo.append((src, folder / names[id(src)]))
        if not m.mtl_lines and (m.texture is not None or m.texture_bytes is not None):
            image = m.image()
            if image is not None and m.texture is None:
                ext = ".jpg" if image[1] == "image/jpeg" else ".png"
                safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in m.name)
                names[id(m)] = claim(f"{stem}_{safe}{ext}", image[0])
                todo.append((image[0], folder / names[id(m)]))
            elif m.texture is not None:
                names[id(m)] = claim(m.texture.name, m.texture)
                todo.append((m.texture, folder / names[id(m)]))
    return names, todo


def copy_images(todo: list[tuple[Path | bytes, Path]], write_bytes) -> list[str]:
    """Copy (or write) the images; an image file that is missing is named in the returned
    notes rather than failing the export."""
    notes = []
    for source, dest in todo:
        if isinstance(source, bytes):
            if not (dest.is_file() and dest.read_bytes() == source):
                write_bytes(dest, source)
            continue
        if not source.is_file():
            notes.append(f"texture {source} is missing: not copied")
            continue
        if dest.resolve() == source.resolve():
            continue
        if dest.is_file() and dest.stat().st_size == source.stat().st_size:
            if dest.read_bytes() == source.read_bytes():
                continue
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, dest)
    return notes
