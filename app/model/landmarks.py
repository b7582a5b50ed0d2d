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

from app.core.errors import DocumentError, InputError
from app.core.mesh import TriMesh
from app.core.surface import topology_hash
from app.deform.geometry import (
    SNAP_NEIGHBOURS,
    closest_points,
    snap_points,
)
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
    LANDMARKS_FORMAT,
    LANDMARKS_VERSION,
    required=["landmarks"],
    properties={
        "mesh": {"type": "string"},
        # the mesh the landmarks were placed on: its vertex count and topology hash
        "mesh_vertices": {"type": "integer", "minimum": 1},
        "mesh_hash": {"type": "string", "pattern": "^sha256:[0-9a-f]{64}$"},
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


def _evaluate(vertices: np.ndarray, faces: np.ndarray, tri: np.ndarray, bary: np.ndarray):
    """Points from triangles and barycentric weights: ``(k,) int, (k, 3) -> (k, 3)``."""
    corners = vertices[faces[tri]]  # (k, 3 corners, 3 coords)
    return np.einsum("kc,kcx->kx", bary, corners)


def project_to_surface(mesh: TriMesh, points: np.ndarray) -> list[SurfacePoint]:
    """The exact closest point on the triangle surface to each query point.

    :func:`app.deform.geometry.closest_points` on the mesh's cached
    :attr:`~app.core.mesh.TriMesh.surface_index`: exact, not an approximation by vertices.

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

    closest, tri, bary = closest_points(mesh.vertices, mesh.faces, q, mesh.surface_index)
    return [SurfacePoint(p, int(t), w) for p, t, w in zip(closest, tri, bary, strict=True)]


def snap_to_surface(mesh: TriMesh, points: np.ndarray) -> list[SurfacePoint]:
    """Closest surface points, searched among the triangles around the nearest vertices.

    :func:`project_to_surface` is exact but searches a ball as wide as the mesh's longest edge,
    which on a scan with a few long edges (a cut neck) costs hundreds of milliseconds for a
    landmark set. A proposal is reviewed by the artist anyway, so this searches the triangles
    of the :data:`SNAP_NEIGHBOURS` nearest vertices only
    (:func:`app.deform.geometry.snap_points`): the same answer except where a triangle far
    larger than its neighbours is the closest.
    """
    q = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(q) == 0:
        return []
    closest, tri, bary = snap_points(
        mesh.vertices, mesh.faces, q, mesh.surface_index, SNAP_NEIGHBOURS
    )
    return [SurfacePoint(p, int(t), w) for p, t, w in zip(closest, tri, bary, strict=True)]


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
    if mesh is not None:
        _check_mesh(doc, source, mesh)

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


def _check_mesh(doc: dict, source: str, mesh: TriMesh) -> None:
    """A document that says which mesh it was placed on must be loaded on that mesh."""
    count, digest = doc.get("mesh_vertices"), doc.get("mesh_hash")
    if count is None and digest is None:
        return  # an older file: nothing recorded
    own = topology_hash(mesh.faces, mesh.n_vertices)
    if (count is not None and count != mesh.n_vertices) or (digest is not None and digest != own):
        placed = doc.get("mesh", "a mesh")
        raise DocumentError(
            source,
            "$.mesh_hash" if count == mesh.n_vertices else "$.mesh_vertices",
            f"placed on {placed} ({count} vertices, {str(digest)[:19]}...), not on "
            f"{mesh.name} ({mesh.n_vertices} vertices, {own[:19]}...)",
        )


def landmarks_to_dict(
    landmarks: LandmarkSet, mesh_name: str | None = None, mesh: TriMesh | None = None
) -> dict[str, Any]:
    """The landmarks document for ``landmarks``, ready for ``json.dumps``.

    Parameters
    ----------
    landmarks : LandmarkSet
    mesh_name : str, optional
        Recorded as ``mesh``; defaults to ``landmarks.mesh_name``; omitted if neither is set.
    mesh : TriMesh, optional
        The mesh they are placed on: its vertex count and topology hash
        (:func:`app.core.surface.topology_hash`) are recorded, and loading the file on
        another mesh is then an error.
    """
    mesh_name = landmarks.mesh_name if mesh_name is None else mesh_name
    doc: dict[str, Any] = {"format": LANDMARKS_FORMAT, "version": LANDMARKS_VERSION}
    if mesh_name is not None:
        doc["mesh"] = mesh_name
    if mesh is not None:
        doc["mesh_vertices"] = mesh.n_vertices
        doc["mesh_hash"] = topology_hash(mesh.faces, mesh.n_vertices)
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
    path: str | os.PathLike[str],
    landmarks: LandmarkSet,
    mesh_name: str | None = None,
    mesh: TriMesh | None = None,
) -> None:
    """Write a landmarks file atomically: a reader sees the old file or the new one, whole.

    Missing parent directories are created (see :func:`app.io.atomic.atomic_write_text`).

    Parameters
    ----------
    path : path-like
    landmarks : LandmarkSet
    mesh_name, mesh : optional
        See :func:`landmarks_to_dict`.

    Raises
    ------
    InputError
        If the file cannot be written; an existing file is then left as it was.
    """
    doc = landmarks_to_dict(landmarks, mesh_name, mesh)
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    atomic_write_text(path, text)
