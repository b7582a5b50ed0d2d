"""glTF 2.0 / GLB: reading scenes (with morph targets) and writing a blendshape GLB.

Reading parses the GLB container and the JSON directly and decodes accessors with numpy:
pygltflib's loader does not notice a truncated file (it slices short chunks silently) and hands
morph targets back as plain dicts next to typed objects, and trimesh drops morph targets. Writing
uses pygltflib's typed objects and its GLB serialiser.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.core.surface import Material, SurfaceAttributes
from app.deform.geometry import vertex_normals
from app.io import limits
from app.io._polygons import FormatProblem, triangulate_polygons, triangulate_strips, weld_exact

_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
# glTF's normalized-integer decoding divisors (spec 3.11, "Animations"/"Meshes" tables)
_NORMALIZE = {"i1": 127.0, "u1": 255.0, "i2": 32767.0, "u2": 65535.0, "u4": 4294967295.0}
_UNSUPPORTED_EXTENSIONS = ("KHR_draco_mesh_compression", "EXT_meshopt_compression")
_TRIANGLES, _STRIP, _FAN = 4, 5, 6
_GLB_MAGIC = b"glTF"


# ---------------------------------------------------------------------------------- loading


@dataclass
class Document:
    """A parsed glTF: the JSON and every buffer's bytes."""

    json: dict
    buffers: list[bytes]


def load(data: bytes, path: Path) -> Document:
    """Parse a ``.glb`` (by its magic) or ``.gltf`` file; external buffers are read next to it."""
    if data[:4] == _GLB_MAGIC:
        doc, blob = _parse_glb(data)
    else:
        try:
            doc = json.loads(data.decode("utf-8-sig"))
        except (UnicodeDecodeError, ValueError) as err:
            raise FormatProblem(f"not valid glTF JSON ({_short(err)})") from None
        blob = None
    if not isinstance(doc, dict) or "asset" not in doc:
        raise FormatProblem("not a glTF document (no 'asset')")
    version = str(doc["asset"].get("version", ""))
    if not version.startswith("2"):
        raise FormatProblem(f"glTF version {version!r}; only 2.0 is supported")
    used = [e for e in _UNSUPPORTED_EXTENSIONS if e in doc.get("extensionsUsed", [])]
    if used:
        raise FormatProblem(f"uses {used[0]}, which is not supported; export uncompressed")
    _check_image_uris(doc, path)
    buffers = []
    for i, buf in enumerate(doc.get("buffers", [])):
        buffers.append(_load_buffer(i, buf, blob, path))
    return Document(doc, buffers)


def _short(err: Exception) -> str:
    return " ".join(str(err).split())[:120]


def _parse_glb(data: bytes) -> tuple[dict, bytes | None]:
    if len(data) < 12:
        raise FormatProblem("truncated GLB (no 12-byte header)")
    _, version, length = struct.unpack_from("<4sII", data)
    if version != 2:
        raise FormatProblem(f"GLB container version {version}; only 2 is supported")
    if length > len(data):
        raise FormatProblem(
            f"truncated: the GLB header announces {length} bytes, the file has {len(data)}"
        )
    pos, doc_bytes, blob = 12, None, None
    while pos + 8 <= length:
        chunk_length, chunk_type = struct.unpack_from("<I4s", data, pos)
        pos += 8
        if pos + chunk_length > length:
            raise FormatProblem("truncated GLB chunk")
        chunk = data[pos : pos + chunk_length]
        pos += chunk_length
        if chunk_type == b"JSON" and doc_bytes is None:
            doc_bytes = chunk
        elif chunk_type == b"BIN\0" and blob is None:
            blob = chunk
    if doc_bytes is None:
        raise FormatProblem("GLB without a JSON chunk")
    try:
        return json.loads(doc_bytes.decode("utf-8")), blob
    except (UnicodeDecodeError, ValueError) as err:
        raise FormatProblem(f"bad JSON chunk ({_short(err)})") from None


def _load_buffer(i: int, buf: dict, blob: bytes | None, path: Path) -> bytes:
    uri = buf.get("uri")
    declared = limits.check_count(
        buf.get("byteLength", 0), f"buffer {i} byteLength", limits.MAX_FILE_BYTES
    )
    if uri is None:
        if i != 0 or blob is None:
            raise FormatProblem(f"buffer {i} has no uri and there is no GLB binary chunk")
        data = blob
    elif isinstance(uri, str) and uri.startswith("data:"):
        data = limits.data_uri_bytes(uri, declared, f"buffer {i}")
    else:
        data = limits.read_prefix(
            limits.resolve_uri(uri, path.parent, f"buffer {i}"),
            declared,
            f"buffer {i} file {str(uri)[:60]!r}",
        )
    if len(data) < declared:
        raise FormatProblem(
            f"buffer {i} has {len(data)} bytes but declares {declared} (truncated?)"
        )
    return data


def _check_image_uris(doc: dict, path: Path) -> None:
    """Images are not read, but a file that points at one outside its folder is refused."""
    for k, image in enumerate(doc.get("images", []) or []):
        uri = image.get("uri") if isinstance(image, dict) else None
        if uri is not None and not (isinstance(uri, str) and uri.startswith("data:")):
            limits.resolve_uri(uri, path.parent, f"image {k}")


# -------------------------------------------------------------------------------- accessors


def _accessor(doc: Document, index: int) -> np.ndarray:
    """Accessor ``index`` as a (count, width) array (float64 for float/normalized data)."""
    accessors = doc.json.get("accessors", [])
    if not isinstance(index, int) or not 0 <= index < len(accessors):
        raise FormatProblem(f"accessor {index} does not exist ({len(accessors)} accessors)")
    acc = accessors[index]
    code = _COMPONENTS.get(acc.get("componentType"))
    width = _WIDTH.get(acc.get("type"))
    if code is None or width is None:
        raise FormatProblem(f"accessor {index}: unsupported component or element type")
    count = limits.check_count(acc["count"], f"accessor {index} count")
    dtype = np.dtype("<" + code)
    if "bufferView" in acc:
        values = _strided(doc, acc, count, width, dtype, f"accessor {index}")
    else:
        values = np.zeros((count, width), dtype=dtype)  # all zeros unless sparse says otherwise
    sparse = acc.get("sparse")
    if sparse:
        n = limits.check_count(sparse["count"], f"accessor {index} sparse count")
        ind_code = _COMPONENTS.get(sparse["indices"].get("componentType"))
        if ind_code is None:
            raise FormatProblem(f"accessor {index}: bad sparse index type")
        index_type = np.dtype("<" + ind_code)
        what = f"accessor {index} sparse indices"
        where = _strided(doc, sparse["indices"], n, 1, index_type, what).reshape(-1)
        where = where.astype(np.int64)
        if len(where) and (where.min() < 0 or where.max() >= count):
            raise FormatProblem(f"accessor {index}: sparse index out of range")
        values = values.copy()
        values[where] = _strided(
            doc, sparse["values"], n, width, dtype, f"accessor {index} sparse values"
        )
    if acc.get("normalized") and code in _NORMALIZE:
        return np.maximum(values.astype(np.float64) / _NORMALIZE[code], -1.0)
    return values.astype(np.float64) if dtype.kind == "f" else values.astype(np.int64)


def _strided(doc: Document, ref: dict, count: int, width: int, dtype: np.dtype, what: str):
    """(count, width) elements that ``ref`` (its ``bufferView`` and ``byteOffset``) points at,
    honouring the view's byteStride."""
    views = doc.json.get("bufferViews", [])
    if not isinstance(ref["bufferView"], int) or not 0 <= ref["bufferView"] < len(views):
        raise FormatProblem(f"{what}: bufferView {ref['bufferView']} does not exist")
    view = views[ref["bufferView"]]
    buffer = doc.buffers[view["buffer"]]
    start = int(view.get("byteOffset", 0)) + int(ref.get("byteOffset", 0))
    element = dtype.itemsize * width
    stride = int(view.get("byteStride") or element)
    if count == 0:
        return np.zeros((0, width), dtype=dtype)
    end = start + stride * (count - 1) + element
    view_end = int(view.get("byteOffset", 0)) + int(view["byteLength"])
    if end > view_end or end > len(buffer):
        raise FormatProblem(f"{what} reads past the end of its buffer (truncated?)")
    array = np.ndarray(
        (count, width), dtype=dtype, buffer=buffer, offset=start, strides=(stride, dtype.itemsize)
    )
    return array.copy()


# ------------------------------------------------------------------------------------ scene


def _node_matrix(node: dict, index: int = 0) -> np.ndarray:
    for key in ("matrix", "rotation", "scale", "translation"):
        if key in node and not np.isfinite(np.asarray(node[key], dtype=np.float64)).all():
            raise FormatProblem(f"node {index}: its {key} is not finite")
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    norm = np.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    matrix = np.eye(4)
    matrix[:3, :3] = rotation * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=float)
    matrix[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return matrix


def _mesh_instances(doc: dict) -> list[tuple[int, np.ndarray]]:
    """(mesh index, world matrix) for every node of the default scene that holds a mesh."""
    nodes = doc.get("nodes", [])
    scenes = doc.get("scenes", [])
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
    elif nodes:
        children = {c for node in nodes for c in node.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    else:
        return [(i, np.eye(4)) for i in range(len(doc.get("meshes", [])))]
    out = []
    stack = [(r, np.eye(4), 0) for r in reversed(roots)]
    while stack:
        index, parent, depth = stack.pop()
        if depth > len(nodes):
            raise FormatProblem("the node hierarchy has a cycle")
        node = nodes[index]
        world = parent @ _node_matrix(node, index)
        if "mesh" in node:
            out.append((node["mesh"], world))
        stack.extend((c, world, depth + 1) for c in reversed(node.get("children", [])))
    return out


@dataclass
class Part:
    """One primitive placed in the world: positions, triangles and morph-target positions."""

    positions: np.ndarray
    faces: np.ndarray
    targets: list[tuple[str, np.ndarray]] = field(default_factory=list)
    uv: np.ndarray | None = None  # (n, 2) TEXCOORD_0, OBJ convention (origin bottom left)
    normals: np.ndarray | None = None  # (n, 3) NORMAL, world frame
    material: int | None = None
    group: str = ""


def _target_names(mesh: dict, primitive: dict, count: int) -> list[str]:
    for holder in (mesh, primitive):
        names = (holder.get("extras") or {}).get("targetNames")
        if isinstance(names, list) and len(names) == count:
            return [str(n) for n in names]
    return [f"target_{i}" for i in range(count)]


def _primitive_faces(doc: Document, primitive: dict, n: int, what: str) -> np.ndarray | None:
    mode = primitive.get("mode", _TRIANGLES)
    if mode not in (_TRIANGLES, _STRIP, _FAN):
        return None  # points and lines
    if "indices" in primitive:
        indices = _accessor(doc, primitive["indices"]).reshape(-1)
    else:
        indices = np.arange(n, dtype=np.int64)
    if len(indices) and (indices.min() < 0 or indices.max() >= n):
        raise FormatProblem(f"{what}: index {int(indices.max())} out of range ({n} vertices)")
    if mode == _TRIANGLES:
        if len(indices) % 3:
            raise FormatProblem(f"{what}: {len(indices)} triangle indices, not a multiple of 3")
        return indices.reshape(-1, 3)
    if len(indices) < 3:
        return np.empty((0, 3), dtype=np.int64)
    bounds = np.array([0, len(indices)])
    if mode == _STRIP:
        return triangulate_strips(indices, bounds)
    return triangulate_polygons(indices, bounds)


def scene_parts(doc: Document, with_targets: bool) -> list[Part]:
    """Every triangle primitive of the default scene, node transforms applied.

    A transform with a negative determinant (a mirror) reverses the winding, as the glTF spec
    asks, so normals keep pointing outwards.
    """
    try:
        with np.errstate(all="ignore"):  # an overflowing transform gives coordinates that
            return _scene_parts(doc, with_targets)  # the mesh's checks refuse, without warnings
    except FormatProblem:
        raise
    except (KeyError, IndexError, TypeError, ValueError, AttributeError) as err:
        raise FormatProblem(f"malformed glTF ({type(err).__name__}: {_short(err)})") from None


def _scene_parts(doc: Document, with_targets: bool) -> list[Part]:
    meshes = doc.json.get("meshes", [])
    parts = []
    for mesh_index, world in _mesh_instances(doc.json):
        mesh = meshes[mesh_index]
        for p, primitive in enumerate(mesh.get("primitives", [])):
            what = f"mesh {mesh_index} primitive {p}"
            if "POSITION" not in primitive.get("attributes", {}):
                continue
            local = _accessor(doc, primitive["attributes"]["POSITION"])
            if local.shape[1] != 3:
                raise FormatProblem(f"{what}: POSITION is not VEC3")
            faces = _primitive_faces(doc, primitive, len(local), what)
            if faces is None:
                continue
            linear, shift = world[:3, :3], world[:3, 3]
            if np.linalg.det(linear) < 0:
                faces = faces[:, [0, 2, 1]]
            part = Part(local @ linear.T + shift, faces)
            _part_attributes(doc, primitive, part, linear, mesh.get("name") or f"mesh {mesh_index}")
            if with_targets:
                targets = primitive.get("targets", [])
                names = _target_names(mesh, primitive, len(targets))
                for name, target in zip(names, targets, strict=True):
                    moved = local.copy()
                    if "POSITION" in target:
                        delta = _accessor(doc, target["POSITION"])
                        if delta.shape != local.shape:
                            raise FormatProblem(f"{what}: target {name!r} has a wrong size")
                        moved += delta
                    part.targets.append((name, moved @ linear.T + shift))
            parts.append(part)
    return parts


def _part_attributes(doc: Document, primitive: dict, part: Part, linear, group: str) -> None:
    attributes = primitive.get("attributes", {})
    n = len(part.positions)
    if "TEXCOORD_0" in attributes:
        uv = _accessor(doc, attributes["TEXCOORD_0"])
        if uv.shape == (n, 2) and np.isfinite(uv).all():
            part.uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
    if "NORMAL" in attributes:
        normals = _accessor(doc, attributes["NORMAL"])
        if normals.shape == (n, 3) and np.isfinite(normals).all():
            world = normals @ np.linalg.inv(linear)  # the inverse transpose, row vectors
            length = np.linalg.norm(world, axis=1, keepdims=True)
            part.normals = world / np.where(length > 0, length, 1.0)
    material = primitive.get("material")
    part.material = material if isinstance(material, int) else None
    part.group = str(group)


def _image_bytes(doc: Document, image: dict) -> tuple[bytes, str] | None:
    """An embedded image (a bufferView or a data URI) and its MIME type, or None."""
    try:
        if "bufferView" in image:
            v = doc.json["bufferViews"][image["bufferView"]]
            start = int(v.get("byteOffset", 0))
            data = doc.buffers[v["buffer"]][start : start + int(v["byteLength"])]
            return bytes(data), str(image.get("mimeType", "image/png"))
        uri = image.get("uri", "")
        if isinstance(uri, str) and uri.startswith("data:"):
            head = uri.split(",", 1)[0]
            data = limits.data_uri_bytes(uri, _data_uri_size(uri), "an image's data URI")
            return data, head[5:].split(";")[0] or "image/png"
    except (KeyError, IndexError, TypeError, ValueError, FormatProblem):
        return None
    return None


def _data_uri_size(uri: str) -> int:
    """The decoded size of a base64 data URI's payload, from its length alone."""
    payload = uri.partition(",")[2].strip()
    return max(len(payload) * 3 // 4 - min(len(payload) - len(payload.rstrip("=")), 2), 0)


def _image_file(image: dict, folder: Path | None) -> Path | None:
    """An image file a relative ``uri`` names inside the glTF's own folder, or None."""
    uri = image.get("uri")
    if folder is None or not isinstance(uri, str) or uri.startswith("data:"):
        return None
    try:  # the same rule as the buffers: inside the glTF's folder, a regular file
        return limits.resolve_uri(uri, folder, "an image")
    except FormatProblem:
        return None


def _materials(doc: Document, folder: Path | None = None) -> list[Material]:
    out = []
    for i, m in enumerate(doc.json.get("materials", [])):
        pbr = m.get("pbrMetallicRoughness", {}) if isinstance(m, dict) else {}
        colour = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
        r, g, b, a = (float(c) for c in (list(colour) + [1.0] * 4)[:4])
        mat = Material(str(m.get("name") or f"material_{i}"), (r, g, b, a))
        tex = pbr.get("baseColorTexture")
        if isinstance(tex, dict):
            try:
                image = doc.json["images"][doc.json["textures"][tex["index"]]["source"]]
            except (KeyError, IndexError, TypeError):
                image = None
            found = _image_bytes(doc, image) if isinstance(image, dict) else None
            if found is not None:
                mat.texture_bytes, mat.texture_mime = found
            elif isinstance(image, dict):
                mat.texture = _image_file(image, folder)
        out.append(mat)
    return out


def merge_with_attributes(parts: list[Part], doc: Document, folder: Path | None = None):
    """:func:`merge`, and the parts' UVs, normals, materials and mesh names as
    :class:`SurfaceAttributes` (each triangle a polygon; a corner's UV and normal are its
    glTF vertex's, keyed to the welded vertices). An image in a file is taken from
    ``folder`` (the glTF's), and only from inside it."""
    vertices, faces, targets, kept, remap, raw_faces = _merge(parts)
    m = len(raw_faces)
    materials = _materials(doc, folder)
    used_materials = [p.material for p in parts if p.material is not None]
    if any(not 0 <= k < len(materials) for k in used_materials):
        raise FormatProblem("a primitive's material does not exist")
    tri_part = (
        np.concatenate([np.full(len(p.faces), i, dtype=np.int64) for i, p in enumerate(parts)])
        if parts
        else np.empty(0, dtype=np.int64)
    )

    def table(get, width):
        if not any(get(p) is not None for p in parts):
            return None, None
        values = np.concatenate(
            [get(p) if get(p) is not None else np.zeros((len(p.positions), width)) for p in parts]
        )
        has = np.concatenate([np.full(len(p.positions), get(p) is not None) for p in parts])
        corner = raw_faces.reshape(-1)
        return values, np.where(has[corner], corner, -1)

    uv, uv_index = table(lambda p: p.uv, 2)
    normal, normal_index = table(lambda p: p.normals, 3)
    groups = list(dict.fromkeys(p.group for p in parts))
    part_group = np.array([groups.index(p.group) for p in parts] or [0], dtype=np.int64)
    part_mat = np.array(
        [p.material if p.material is not None else -1 for p in parts] or [-1], dtype=np.int64
    )
    attributes = SurfaceAttributes(
        offsets=np.arange(0, 3 * m + 1, 3, dtype=np.int64),
        corner_vertex=faces.reshape(-1).copy(),
        triangle_corners=np.arange(3 * m, dtype=np.int64).reshape(m, 3),
        uv=uv,
        uv_index=uv_index,
        normal=normal,
        normal_index=normal_index,
        materials=materials,
        polygon_material=part_mat[tri_part] if used_materials else None,
        groups=groups,
        polygon_group=part_group[tri_part],
    )
    return vertices, faces, targets, attributes


def merge(parts: list[Part]) -> tuple[np.ndarray, np.ndarray, list[tuple[str, np.ndarray]]]:
    """Concatenate parts and weld exactly coincident vertices.

    glTF exporters split vertices wherever a normal or UV changes, which would cut the surface
    into pieces; welding restores the connectivity. Two vertices are merged only if they
    coincide in the neutral shape *and* in every morph target (lips that touch at rest but part
    in a target stay apart). Targets are matched by name across parts; a part without a target
    keeps its neutral positions there.
    """
    vertices, faces, targets, _, _, _ = _merge(parts)
    return vertices, faces, targets


def _merge(parts: list[Part]):
    names: list[str] = []
    for part in parts:
        for name, _ in part.targets:
            if name not in names:
                names.append(name)
    positions: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    moved: dict[str, list[np.ndarray]] = {name: [] for name in names}
    base = 0
    for part in parts:
        own = dict(part.targets)
        if len(own) != len(part.targets):
            raise FormatProblem("two morph targets of one primitive have the same name")
        positions.append(part.positions)
        faces.append(part.faces + base)
        for name in names:
            moved[name].append(own.get(name, part.positions))
        base += len(part.positions)
    vertices = np.concatenate(positions) if positions else np.empty((0, 3))
    all_faces = np.concatenate(faces) if faces else np.empty((0, 3), dtype=np.int64)
    targets = [(name, np.concatenate(moved[name])) for name in names]
    if not np.isfinite(vertices).all() or not all(np.isfinite(t).all() for _, t in targets):
        # leave the non-finite report to TriMesh
        everything = np.arange(len(vertices))
        return vertices, all_faces, targets, everything, everything, all_faces
    kept, remap = weld_exact(np.hstack([vertices] + [t for _, t in targets]))
    welded = [(n, t[kept]) for n, t in targets]
    return vertices[kept], remap[all_faces], welded, kept, remap, all_faces


# ---------------------------------------------------------------------------------- writing


def gltf_layout(
    n_vertices: int, attributes: SurfaceAttributes | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """How a mesh's vertices become glTF vertices, which carry one UV and one normal each.

    Returns ``source`` ((g,) int: the mesh vertex of each glTF vertex; the first ``n`` are
    the mesh's vertices in their order, then a copy for each further (UV, normal) pair a
    vertex has at a seam) and ``corner`` ((k,) int: the glTF vertex of each attribute
    corner), or ``(arange(n), None)`` without attributes.
    """
    if attributes is None or not (attributes.has_uv or attributes.has_normals):
        source = np.arange(n_vertices)
        corner = None if attributes is None else attributes.corner_vertex.copy()
        return source, corner
    a = attributes
    k = len(a.corner_vertex)
    # split by value, not by table entry: files often give every corner its own entry
    uv_i = np.full(k, -1, dtype=np.int64)
    n_i = np.full(k, -1, dtype=np.int64)
    for table, index, out in ((a.uv, a.uv_index, uv_i), (a.normal, a.normal_index, n_i)):
        if table is not None and index is not None and len(table):
            _, canonical = np.unique(table, axis=0, return_inverse=True)
            canonical = canonical.reshape(-1)
            has = index >= 0
            out[has] = canonical[index[has]]
    keys = np.stack([a.corner_vertex, uv_i, n_i], axis=1)
    uniq, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # each vertex's first corner (by corner order) keeps the vertex's own index
    vertex_of = uniq[:, 0]
    earliest = np.full(n_vertices, k, dtype=np.int64)
    np.minimum.at(earliest, vertex_of, first)
    owns = first == earliest[vertex_of]
    gl = np.full(len(uniq), -1, dtype=np.int64)
    gl[owns] = vertex_of[owns]
    extra = np.flatnonzero(gl < 0)
    extra = extra[np.argsort(first[extra], kind="stable")]
    gl[extra] = n_vertices + np.arange(len(extra))
    source = np.concatenate([np.arange(n_vertices), vertex_of[extra]])
    return source, gl[inverse]


def _gl_values(table, index, corner, count, width):
    """(count, width) per-glTF-vertex values from a per-corner indexed table (0 if none)."""
    out = np.zeros((count, width))
    has = index >= 0
    out[corner[has]] = table[index[has]]
    return out, np.bincount(corner[has], minlength=count) > 0


def build_glb(
    vertices: np.ndarray,
    faces: np.ndarray,
    targets: list[tuple[str, np.ndarray]],
    name: str,
    *,
    attributes: SurfaceAttributes | None = None,
    normal_deltas: bool = False,
    sparse: bool = True,
) -> bytes:
    """GLB bytes of one mesh with morph targets (positions already validated by the caller).

    With ``attributes``: TEXCOORD_0 and the authored NORMALs (split at seams, see
    :func:`gltf_layout`), one primitive per material with its base colour and embedded
    base-colour image. Morph targets whose deltas are mostly zero are stored sparse;
    ``normal_deltas`` adds each target's change of the area-weighted vertex normals.
    """
    import pygltflib as g

    source, corner = gltf_layout(len(vertices), attributes)
    n_gl = len(source)
    chunks: list[bytes] = []
    views: list[g.BufferView] = []
    accessors: list[g.Accessor] = []

    def view(data: bytes, target: int | None) -> int:
        offset = sum(len(c) for c in chunks)
        chunks.append(data + b"\0" * (-len(data) % 4))  # 4-byte alignment of every view
        views.append(g.BufferView(buffer=0, byteOffset=offset, byteLength=len(data), target=target))
        return len(views) - 1

    def add(array: np.ndarray, component: int, kind: str, target: int | None, bounds: bool) -> int:
        accessor = g.Accessor(
            bufferView=view(np.ascontiguousarray(array).tobytes(), target),
            byteOffset=0,
            componentType=component,
            count=len(array),
            type=kind,
        )
        if bounds:  # required for POSITION accessors, morph targets included
            flat = array.reshape(len(array), -1)
            accessor.min = [float(v) for v in flat.min(axis=0)]
            accessor.max = [float(v) for v in flat.max(axis=0)]
        accessors.append(accessor)
        return len(accessors) - 1

    def add_delta(delta: np.ndarray, bounds: bool) -> int:
        """A VEC3 float accessor: sparse over a zero base when most rows are zero."""
        moving = np.flatnonzero(np.any(delta != 0, axis=1))
        if not sparse or len(moving) > len(delta) // 2:
            return add(delta, g.FLOAT, g.VEC3, g.ARRAY_BUFFER, bounds)
        accessor = g.Accessor(componentType=g.FLOAT, count=len(delta), type=g.VEC3, byteOffset=None)
        if len(moving):
            small = len(delta) <= 65536
            index_type = g.UNSIGNED_SHORT if small else g.UNSIGNED_INT
            indices = moving.astype(np.uint16 if small else np.uint32)
            accessor.sparse = g.Sparse(
                count=len(moving),
                indices=g.AccessorSparseIndices(
                    bufferView=view(indices.tobytes(), None), componentType=index_type
                ),
                values=g.AccessorSparseValues(
                    bufferView=view(np.ascontiguousarray(delta[moving]).tobytes(), None)
                ),
            )
        if bounds:
            accessor.min = [float(v) for v in delta.min(axis=0)]
            accessor.max = [float(v) for v in delta.max(axis=0)]
        accessors.append(accessor)
        return len(accessors) - 1

    a = attributes
    computed = vertex_normals(vertices, faces, fallback=(0.0, 0.0, 1.0))
    gl_normals = computed[source]
    gl_uv = None
    if a is not None and corner is not None:
        if a.has_normals:
            assert a.normal is not None and a.normal_index is not None
            authored, has = _gl_values(a.normal, a.normal_index, corner, n_gl, 3)
            length = np.linalg.norm(authored, axis=1)
            good = has & (length > 1e-12)
            gl_normals[good] = authored[good] / length[good, None]
        if a.has_uv:
            assert a.uv is not None and a.uv_index is not None
            gl_uv, _ = _gl_values(a.uv, a.uv_index, corner, n_gl, 2)
            gl_uv[:, 1] = 1.0 - gl_uv[:, 1]  # glTF's origin is the top left
    position = add(
        vertices[source].astype(np.float32), g.FLOAT, g.VEC3, g.ARRAY_BUFFER, bounds=True
    )
    # glTF requires unit normals: a vertex on no face gets an arbitrary unit vector
    normal = add(gl_normals.astype(np.float32), g.FLOAT, g.VEC3, g.ARRAY_BUFFER, bounds=False)
    texcoord = None
    if gl_uv is not None:
        texcoord = add(gl_uv.astype(np.float32), g.FLOAT, g.VEC2, g.ARRAY_BUFFER, bounds=False)
    target_refs = []
    for _, moved in targets:
        # deltas from the float64 shapes: a vertex the expression does not move gets exactly
        # zero, not the neutral's float32 rounding error
        delta = (moved - vertices).astype(np.float32)[source]
        ref = {"POSITION": add_delta(delta, bounds=True)}
        if normal_deltas:
            moved_normals = vertex_normals(moved, faces, fallback=(0.0, 0.0, 1.0))
            dn = (moved_normals - computed).astype(np.float32)[source]
            dn[np.abs(dn).max(axis=1) < 1e-6] = 0.0
            ref["NORMAL"] = add_delta(dn, bounds=False)
        target_refs.append(ref)
    # triangles by material: one primitive each
    if a is not None and corner is not None:
        gl_faces = corner[a.triangle_corners]
        if a.polygon_material is not None and a.materials:
            tri_mat = a.polygon_material[a.polygon_of_corner()[a.triangle_corners[:, 0]]]
        else:
            tri_mat = np.full(len(faces), -1, dtype=np.int64)
    else:
        gl_faces = faces
        tri_mat = np.full(len(faces), -1, dtype=np.int64)
    materials: list[g.Material] = []
    textures: list[g.Texture] = []
    images: list[g.Image] = []
    material_index: dict[int, int] = {}
    names = [n for n, _ in targets]
    extras = {"targetNames": names} if names else {}
    primitives = []
    for m in sorted(set(tri_mat.tolist())):
        tris = gl_faces[tri_mat == m]
        indices = add(
            tris.astype(np.uint32).reshape(-1),
            g.UNSIGNED_INT,
            g.SCALAR,
            g.ELEMENT_ARRAY_BUFFER,
            bounds=False,
        )
        attrs = g.Attributes(POSITION=position, NORMAL=normal)
        if texcoord is not None:
            attrs.TEXCOORD_0 = texcoord
        primitive = g.Primitive(
            attributes=attrs,
            indices=indices,
            mode=g.TRIANGLES,
            targets=target_refs,
            extras=dict(extras),
        )
        if m >= 0:
            assert a is not None
            if m not in material_index:
                mat = a.materials[m]
                pbr = g.PbrMetallicRoughness(
                    baseColorFactor=[float(min(max(c, 0.0), 1.0)) for c in mat.base_color],
                    metallicFactor=0.0,
                    roughnessFactor=1.0,
                )
                image = mat.image() if texcoord is not None else None
                if image is not None:
                    images.append(
                        g.Image(bufferView=view(image[0], None), mimeType=image[1], name=mat.name)
                    )
                    textures.append(g.Texture(source=len(images) - 1, sampler=0))
                    pbr.baseColorTexture = g.TextureInfo(index=len(textures) - 1)
                alpha = "BLEND" if mat.base_color[3] < 1.0 else None
                materials.append(
                    g.Material(name=mat.name, pbrMetallicRoughness=pbr, alphaMode=alpha)
                )
                material_index[m] = len(materials) - 1
            primitive.material = material_index[m]
        primitives.append(primitive)
    mesh = g.Mesh(name=name, primitives=primitives, weights=[0.0] * len(targets), extras=extras)
    blob = b"".join(chunks)
    chunks.clear()  # the pieces' memory back before pygltflib copies the blob again
    doc = g.GLTF2(
        asset=g.Asset(generator="expression-cloning app.io", version="2.0"),
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=[g.Node(mesh=0, name=name)],
        meshes=[mesh],
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=len(blob))],
        materials=materials,
        textures=textures,
        images=images,
        samplers=[g.Sampler()] if textures else [],
    )
    doc.set_binary_blob(blob)
    return b"".join(doc.save_to_bytes())
