"""Landmarks placed on a model: surface points keyed by catalog code, and their JSON document.

A landmark is a point on the surface, not necessarily a vertex. It keeps the triangle and
barycentric coordinates it was picked on as well as its 3D point, so that it can follow the
surface when the mesh is edited (:func:`reproject`).

Document (``format: expression-cloning/landmarks``, ``version: 1``)::

    {"format": "expression-cloning/landmarks", "version": 1, "mesh": "head.obj",
     "landmarks": {"ex_r": {"point": [x, y, z], "triangle": 812,
                            "barycentric": [0.2, 0.3, 0.5]}, ...}}

``mesh`` is optional; ``triangle`` and ``barycentric`` are optional but go together (a point
with neither is a free point, e.g. typed in by hand).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from app.core.errors import DocumentError, InputError
from app.core.mesh import TriMesh
from app.io.atomic import atomic_write_text
from app.model.catalog import Catalog, check_version, default_catalog, format_json_path
from app.model.schema import document_schema, read_json, validate

LANDMARKS_FORMAT = "expression-cloning/landmarks"
LANDMARKS_VERSION = 1

#: Barycentric coordinates must sum to 1 and be non-negative within this tolerance.
BARYCENTRIC_TOLERANCE = 1e-6

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}

_SURFACE_POINT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["point"],
    "additionalProperties": False,
    "properties": {
        "point": _VEC3,
        "triangle": {"type": "integer", "minimum": 0},
        "barycentric": _VEC3,
    },
    "dependentRequired": {"triangle": ["barycentric"], "barycentric": ["triangle"]},
}

LANDMARKS_SCHEMA: dict[str, Any] = document_schema(
    LANDMARKS_FORMAT, LANDMARKS_VERSION, required=["landmarks"], properties={
        "mesh": {"type": "string"},
        # Codes are checked against the catalog afterwards, so that an unknown one is reported
        # at $.landmarks.<code> rather than as a schema failure on the whole object.
        "landmarks": {"type": "object", "additionalProperties": _SURFACE_POINT_SCHEMA},
    },
)


def _frozen(values, shape: tuple[int, ...], what: str) -> np.ndarray:
    arr = np.array(values, dtype=np.float64)  # a copy, so the caller's array stays theirs
    if arr.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class SurfacePoint:
    """A point on a mesh surface.

    Immutable: editing a landmark replaces its ``SurfacePoint``.

    Parameters
    ----------
    point : (3,) float
        The 3D position.
    triangle : int or None
        Index of the face the point lies on; ``None`` for a free point.
    barycentric : (3,) float or None
        Weights of the face's three vertices (non-negative, summing to 1); given exactly when
        ``triangle`` is.

    Raises
    ------
    ValueError
        On a wrong shape, a non-finite value, a negative triangle, only one of
        ``triangle``/``barycentric``, or barycentric weights that are negative or do not sum
        to 1 (beyond :data:`BARYCENTRIC_TOLERANCE`).
    """

    point: np.ndarray
    triangle: int | None = None
    barycentric: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "point", _frozen(self.point, (3,), "point"))
        if (self.triangle is None) != (self.barycentric is None):
            raise ValueError("triangle and barycentric must be given together")
        if self.triangle is None:
            return
        if isinstance(self.triangle, bool) or not isinstance(self.triangle, int | np.integer):
            raise ValueError(f"triangle must be an integer, got {self.triangle!r}")
        if self.triangle < 0:
            raise ValueError(f"triangle must be >= 0, got {self.triangle}")
        object.__setattr__(self, "triangle", int(self.triangle))
        bary = _frozen(self.barycentric, (3,), "barycentric")
        problem = barycentric_problem(bary)
        if problem:
            raise ValueError(problem)
        object.__setattr__(self, "barycentric", bary)

    def __eq__(self, other: object) -> bool:
        # Exact comparison: a saved and re-loaded landmark must be bit-identical.
        if not isinstance(other, SurfacePoint):
            return NotImplemented
        if self.triangle != other.triangle or not np.array_equal(self.point, other.point):
            return False
        if self.barycentric is None or other.barycentric is None:
            return self.barycentric is None and other.barycentric is None
        return np.array_equal(self.barycentric, other.barycentric)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        bary = None if self.barycentric is None else self.barycentric.tolist()
        return f"SurfacePoint({self.point.tolist()}, triangle={self.triangle}, barycentric={bary})"


def barycentric_problem(bary: np.ndarray) -> str | None:
    """Say what is wrong with barycentric weights, or ``None`` if they are valid.

    Parameters
    ----------
    bary : (3,) float
    """
    total = float(np.sum(bary))
    if abs(total - 1.0) > BARYCENTRIC_TOLERANCE:
        return f"barycentric coordinates must sum to 1, they sum to {total!r}"
    if float(np.min(bary)) < -BARYCENTRIC_TOLERANCE:
        return f"barycentric coordinates must not be negative, got {np.asarray(bary).tolist()}"
    return None


class LandmarkSet(Mapping[str, SurfacePoint]):
    """The landmarks placed on one model: catalog code -> :class:`SurfacePoint`.

    Iteration follows catalog order, whatever order landmarks were placed in, so saved files
    and lists in the interface are stable.

    Parameters
    ----------
    catalog : Catalog, optional
        Defines which codes are allowed; defaults to :func:`default_catalog`.
    points : mapping of str to SurfacePoint, optional
        Initial landmarks.
    mesh_name : str, optional
        The mesh file the landmarks were placed on, as recorded in a landmarks document.
        Metadata only: not part of equality.
    """

    def __init__(
        self,
        catalog: Catalog | None = None,
        points: Mapping[str, SurfacePoint] | None = None,
        mesh_name: str | None = None,
    ):
        self._catalog = default_catalog() if catalog is None else catalog
        self._points: dict[str, SurfacePoint] = {}
        self.mesh_name = mesh_name
        for code, sp in (points or {}).items():
            self.set(code, sp)

    @property
    def catalog(self) -> Catalog:
        return self._catalog

    def __getitem__(self, code: str) -> SurfacePoint:
        try:
            return self._points[code]
        except KeyError:
            raise KeyError(f"landmark {code!r} is not placed") from None

    def __iter__(self) -> Iterator[str]:
        return (code for code in self._catalog.codes if code in self._points)

    def __len__(self) -> int:
        return len(self._points)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LandmarkSet):
            return NotImplemented
        return self._points == other._points

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"LandmarkSet({len(self)} of {len(self._catalog)}: {', '.join(self)})"

    def set(self, code: str, sp: SurfacePoint) -> None:
        """Place (or move) landmark ``code``.

        Raises
        ------
        InputError
            If ``code`` is not in the catalog.
        TypeError
            If ``sp`` is not a :class:`SurfacePoint`.
        """
        if code not in self._catalog:
            raise InputError(f"unknown landmark code {code!r}: it is not in the landmark catalog")
        if not isinstance(sp, SurfacePoint):
            raise TypeError(f"expected a SurfacePoint for {code!r}, got {type(sp).__name__}")
        self._points[code] = sp

    def remove(self, code: str) -> SurfacePoint:
        """Unplace landmark ``code`` and return what it was (``KeyError`` if not placed)."""
        sp = self[code]
        del self._points[code]
        return sp

    def missing(self, codes: Iterable[str] | None = None) -> list[str]:
        """The codes among ``codes`` (default: the whole catalog) that are not placed, in order."""
        codes = self._catalog.codes if codes is None else codes
        return [code for code in codes if code not in self._points]

    def points(self, codes: Iterable[str] | None = None) -> np.ndarray:
        """Positions of the given landmarks.

        Parameters
        ----------
        codes : iterable of str, optional
            Default: every placed landmark, in catalog order.

        Returns
        -------
        (k, 3) float64

        Raises
        ------
        InputError
            Naming every requested landmark that is not placed.
        """
        codes = list(self) if codes is None else list(codes)
        missing = self.missing(codes)
        if missing:
            raise InputError(f"landmarks not placed: {', '.join(missing)}")
        if not codes:
            return np.empty((0, 3))
        return np.array([self._points[code].point for code in codes])

    def copy(self) -> LandmarkSet:
        """An independent set (``SurfacePoint`` is immutable, so sharing them is safe)."""
        return LandmarkSet(self._catalog, self._points, self.mesh_name)


# --- closest point on the surface -------------------------------------------------------------


def _surface_index(mesh: TriMesh) -> dict[str, Any]:
    """Structures for closest-point queries, built once per mesh and cached on it."""
    cache = mesh._cache
    index = cache.get("landmarks.surface_index")
    if index is not None:
        return index
    faces = mesh.faces
    used = np.unique(faces)
    # The mesh's own KD-tree serves when every vertex is on a face; a stray vertex must not be
    # taken for the nearest surface point.
    if len(used) == mesh.n_vertices:
        tree, tree_to_vertex = mesh.kdtree, None
    else:
        tree, tree_to_vertex = cKDTree(mesh.vertices[used]), used
    indptr, corner_faces = mesh.vertex_faces  # vertex -> incident faces as CSR arrays
    max_edge = mesh.longest_edge
    index = {
        "tree": tree,
        "tree_to_vertex": tree_to_vertex,
        "indptr": indptr,
        "corner_faces": corner_faces,
        "max_edge": max_edge,
    }
    cache["landmarks.surface_index"] = index
    return index


def closest_points_on_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Barycentric coordinates of the closest point of each triangle to each query point.

    Vectorised form of the region test in Ericson, *Real-Time Collision Detection*, 5.1.5:
    the closest point is a vertex, a point on an edge or an interior point, decided from the
    signs of a few dot products. Degenerate triangles get a vertex or edge answer.

    Parameters
    ----------
    p, a, b, c : (n, 3) float
        Query points and the corners of the triangle paired with each.

    Returns
    -------
    (n, 3) float
        Weights of ``a``, ``b``, ``c``; non-negative, summing to 1.
    """
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    def ratio(num, den):
        # Only read where the region test picked this case, which keeps den > 0 there.
        return num / np.where(den == 0, 1.0, den)

    n = len(p)
    bary = np.empty((n, 3))
    # Interior first, then overwrite with the regions Ericson tests earlier, so that the
    # earliest matching test wins just as in his sequence of early returns.
    denom = va + vb + vc
    v, w = ratio(vb, denom), ratio(vc, denom)
    bary[:] = np.column_stack([1.0 - v - w, v, w])
    cases = [
        # edge bc
        (
            (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
            lambda m: _edge(m, ratio((d4 - d3)[m], (d4 - d3)[m] + (d5 - d6)[m]), 1, 2),
        ),
        # edge ac
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), lambda m: _edge(m, ratio(d2[m], d2[m] - d6[m]), 0, 2)),
        # vertex c
        ((d6 >= 0) & (d5 <= d6), lambda m: _corner(m, 2)),
        # edge ab
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), lambda m: _edge(m, ratio(d1[m], d1[m] - d3[m]), 0, 1)),
        # vertex b
        ((d3 >= 0) & (d4 <= d3), lambda m: _corner(m, 1)),
        # vertex a
        ((d1 <= 0) & (d2 <= 0), lambda m: _corner(m, 0)),
    ]
    for mask, weights in cases:
        if mask.any():
            bary[mask] = weights(mask)
    # Rounding can leave -1e-17 or a sum of 1 - 1e-16; clean it so stored values validate.
    np.clip(bary, 0.0, 1.0, out=bary)
    bary /= bary.sum(axis=1, keepdims=True)
    return bary


def _corner(mask: np.ndarray, k: int) -> np.ndarray:
    out = np.zeros((int(mask.sum()), 3))
    out[:, k] = 1.0
    return out


def _edge(mask: np.ndarray, t: np.ndarray, i: int, j: int) -> np.ndarray:
    """Weights of the point ``(1 - t) * corner_i + t * corner_j``."""
    out = np.zeros((int(mask.sum()), 3))
    out[:, i] = 1.0 - t
    out[:, j] = t
    return out


def _evaluate(vertices: np.ndarray, faces: np.ndarray, tri: np.ndarray, bary: np.ndarray):
    """Points from triangles and barycentric weights: ``(k,) int, (k, 3) -> (k, 3)``."""
    corners = vertices[faces[tri]]  # (k, 3 corners, 3 coords)
    return np.einsum("kc,kcx->kx", bary, corners)


def project_to_surface(mesh: TriMesh, points: np.ndarray) -> list[SurfacePoint]:
    """The exact closest point on the triangle surface to each query point.

    Candidate triangles come from the mesh's KD-tree: if the nearest vertex is at distance
    ``d``, the closest surface point is no farther, so its triangle has a vertex within
    ``d + L`` (``L`` the longest edge) and only faces around those vertices are tested. The
    answer is exact, not an approximation by vertices.

    Parameters
    ----------
    mesh : TriMesh
    points : (k, 3) float
        Query points (e.g. a click, or landmarks transferred from another model).

    Returns
    -------
    list of SurfacePoint
        ``k`` points with ``triangle`` and ``barycentric`` set; among equally close triangles
        the lowest index is chosen.

    Raises
    ------
    ValueError
        If ``points`` is not a finite (k, 3) array.
    """
    q = np.asarray(points, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 3:
        raise ValueError(f"points must have shape (k, 3), got {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError("points must be finite")
    if len(q) == 0:
        return []

    index = _surface_index(mesh)
    nearest, _ = index["tree"].query(q)
    radius = nearest + index["max_edge"]
    radius = radius * (1 + 1e-9) + 1e-12  # rounding must not lose the triangle at the limit
    near = index["tree"].query_ball_point(q, radius)

    # Flatten (query, vertex) pairs, expand each vertex to its faces through the CSR arrays,
    # and keep each (query, face) pair once.
    counts = np.fromiter((len(v) for v in near), dtype=np.int64, count=len(q))
    flat_q = np.repeat(np.arange(len(q)), counts)
    flat_v = np.concatenate([np.asarray(v, dtype=np.int64) for v in near])
    if index["tree_to_vertex"] is not None:
        flat_v = index["tree_to_vertex"][flat_v]
    indptr, corner_faces = index["indptr"], index["corner_faces"]
    n_faces_at = indptr[flat_v + 1] - indptr[flat_v]
    pair_q = np.repeat(flat_q, n_faces_at)
    offsets = np.arange(len(pair_q)) - np.repeat(np.cumsum(n_faces_at) - n_faces_at, n_faces_at)
    pair_t = corner_faces[np.repeat(indptr[flat_v], n_faces_at) + offsets]
    m = len(mesh.faces)
    key = np.unique(pair_q * m + pair_t)
    qid, tid = key // m, key % m

    corners = mesh.vertices[mesh.faces[tid]]
    bary = closest_points_on_triangles(q[qid], corners[:, 0], corners[:, 1], corners[:, 2])
    closest = np.einsum("kc,kcx->kx", bary, corners)
    dist2 = np.sum((closest - q[qid]) ** 2, axis=1)
    # Per query, the smallest distance, ties to the lowest triangle index.
    order = np.lexsort((tid, dist2, qid))
    first = order[np.flatnonzero(np.r_[True, np.diff(qid[order]) != 0])]

    return [SurfacePoint(closest[j], int(tid[j]), bary[j]) for j in first]


def reproject(mesh: TriMesh, landmarks: LandmarkSet) -> LandmarkSet:
    """Move landmarks with an edited mesh of the same topology.

    Each landmark's point is re-evaluated from its triangle and barycentric weights on
    ``mesh``. Free points (no triangle) have nothing to follow and are kept as they are.

    Parameters
    ----------
    mesh : TriMesh
        The edited mesh; same faces as the one the landmarks were placed on.
    landmarks : LandmarkSet

    Returns
    -------
    LandmarkSet
        A new set; ``landmarks`` is not changed.

    Raises
    ------
    InputError
        If a landmark's triangle does not exist in ``mesh``.
    """
    out = landmarks.copy()
    anchored = [code for code, sp in landmarks.items() if sp.triangle is not None]
    if not anchored:
        return out
    tri = np.array([landmarks[code].triangle for code in anchored])
    bad = np.flatnonzero(tri >= len(mesh.faces))
    if len(bad):
        code = anchored[bad[0]]
        raise InputError(
            f"{mesh.name}: landmark {code} is on triangle {tri[bad[0]]} "
            f"but the mesh has {len(mesh.faces)} triangles"
        )
    bary = np.array([landmarks[code].barycentric for code in anchored])
    moved = _evaluate(mesh.vertices, mesh.faces, tri, bary)
    for code, point in zip(anchored, moved, strict=True):
        old = landmarks[code]
        out.set(code, SurfacePoint(point, old.triangle, old.barycentric))
    return out


# --- the JSON document ------------------------------------------------------------------------


def landmarks_from_dict(
    doc: Any,
    source: str,
    catalog: Catalog | None = None,
    mesh: TriMesh | None = None,
) -> LandmarkSet:
    """Validate a landmarks document (or one embedded in a project) and build the set.

    Everything is checked before anything is built, so a bad document yields an error and
    no partial set.

    Parameters
    ----------
    doc : object
        The parsed JSON document.
    source : str
        Where it came from, for messages.
    catalog : Catalog, optional
        Allowed codes; defaults to :func:`default_catalog`.
    mesh : TriMesh, optional
        If given, triangle indices are checked against it.

    Returns
    -------
    LandmarkSet
        With ``mesh_name`` from the document's ``mesh`` field.

    Raises
    ------
    DocumentError
        At the JSON path of the first fault: structure (JSON Schema), then per landmark an
        unknown code (``$.landmarks.<code>``), a non-finite number, a triangle out of range
        for ``mesh``, barycentric weights that do not sum to 1 or are negative.
    """
    catalog = default_catalog() if catalog is None else catalog
    check_version(doc, LANDMARKS_VERSION, source)
    validate(doc, LANDMARKS_SCHEMA, source)

    points: dict[str, SurfacePoint] = {}
    for code, entry in doc["landmarks"].items():
        here = ["landmarks", code]
        if code not in catalog:
            raise DocumentError(
                source,
                format_json_path(here),
                f"unknown landmark code {code!r} (not in the catalog)",
            )
        # JSON has no NaN, but Python's reader accepts NaN and Infinity; refuse them here.
        for field in ("point", "barycentric"):
            for k, value in enumerate(entry.get(field, ())):
                if not math.isfinite(value):
                    raise DocumentError(
                        source, format_json_path([*here, field, k]), f"{value} is not finite"
                    )
        triangle = entry.get("triangle")
        if triangle is not None:
            triangle = int(triangle)
            if mesh is not None and triangle >= len(mesh.faces):
                raise DocumentError(
                    source,
                    format_json_path([*here, "triangle"]),
                    f"triangle {triangle} does not exist: {mesh.name} has "
                    f"{len(mesh.faces)} triangles",
                )
            problem = barycentric_problem(np.asarray(entry["barycentric"], dtype=np.float64))
            if problem:
                raise DocumentError(source, format_json_path([*here, "barycentric"]), problem)
        points[code] = SurfacePoint(entry["point"], triangle, entry.get("barycentric"))
    return LandmarkSet(catalog, points, doc.get("mesh"))


def landmarks_to_dict(landmarks: LandmarkSet, mesh_name: str | None = None) -> dict[str, Any]:
    """The landmarks document for ``landmarks``, ready for ``json.dumps``.

    Parameters
    ----------
    landmarks : LandmarkSet
    mesh_name : str, optional
        Recorded as ``mesh``; defaults to ``landmarks.mesh_name``; omitted if neither is set.
    """
    mesh_name = landmarks.mesh_name if mesh_name is None else mesh_name
    doc: dict[str, Any] = {"format": LANDMARKS_FORMAT, "version": LANDMARKS_VERSION}
    if mesh_name is not None:
        doc["mesh"] = mesh_name
    entries: dict[str, Any] = {}
    for code, sp in landmarks.items():
        # tolist() gives Python floats, which json writes with repr: the round trip is exact.
        entry: dict[str, Any] = {"point": sp.point.tolist()}
        if sp.triangle is not None:
            entry["triangle"] = sp.triangle
            entry["barycentric"] = sp.barycentric.tolist()
        entries[code] = entry
    doc["landmarks"] = entries
    return doc


def load_landmarks(
    path: str | os.PathLike[str],
    catalog: Catalog | None = None,
    mesh: TriMesh | None = None,
) -> LandmarkSet:
    """Read and validate a landmarks file.

    Parameters
    ----------
    path : path-like
    catalog : Catalog, optional
        Defaults to :func:`default_catalog`.
    mesh : TriMesh, optional
        If given, triangle indices are checked against it.

    Returns
    -------
    LandmarkSet

    Raises
    ------
    DocumentError
        See :func:`landmarks_from_dict`; also for a file that cannot be read or is not JSON.
    """
    return landmarks_from_dict(read_json(path, "landmarks"), os.fspath(path), catalog, mesh)


def save_landmarks(
    path: str | os.PathLike[str], landmarks: LandmarkSet, mesh_name: str | None = None
) -> None:
    """Write a landmarks file atomically: a reader sees the old file or the new one, whole.

    Missing parent directories are created (see :func:`app.io.atomic.atomic_write_text`).

    Parameters
    ----------
    path : path-like
    landmarks : LandmarkSet
    mesh_name : str, optional
        See :func:`landmarks_to_dict`.

    Raises
    ------
    InputError
        If the file cannot be written; an existing file is then left as it was.
    """
    text = json.dumps(landmarks_to_dict(landmarks, mesh_name), indent=2, allow_nan=False) + "\n"
    atomic_write_text(path, text)
