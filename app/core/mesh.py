"""A triangle mesh as plain arrays, with the expensive derived structures cached on it."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from app.core.errors import MeshError


@dataclass(eq=False)
class TriMesh:
    """A triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64, indices into ``vertices``
    name : str
        Where the mesh came from (a file name), used in messages.
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            raise MeshError(f"{self.name}: vertices must be a non-empty (n, 3) array, "
                            f"got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise MeshError(f"{self.name}: faces must be a non-empty (m, 3) array, got {f.shape}")
        if not np.isfinite(v).all():
            bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
            raise MeshError(f"{self.name}: vertex {bad} has a non-finite coordinate")
        if f.min() < 0 or f.max() >= len(v):
            raise MeshError(
                f"{self.name}: a face refers to vertex {int(f.max())} but there are {len(v)}"
            )
        self.vertices = v
        self.faces = f

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @cached_property
    def kdtree(self) -> cKDTree:
        """KD-tree over the (neutral) vertices, built once."""
        return cKDTree(self.vertices)

    @cached_property
    def vertex_faces(self) -> tuple[np.ndarray, np.ndarray]:
        """The triangles around each vertex, as CSR arrays ``(indptr, faces)``: those of vertex
        ``i`` are ``faces[indptr[i]:indptr[i + 1]]``. Built once."""
        corner_vertex = self.faces.ravel()
        order = np.argsort(corner_vertex, kind="stable")
        indptr = np.zeros(self.n_vertices + 1, dtype=np.int64)
        np.cumsum(np.bincount(corner_vertex, minlength=self.n_vertices), out=indptr[1:])
        return indptr, order // 3

    def faces_around(self, vertices) -> np.ndarray:
        """The triangles around ``vertices`` (indices), concatenated in their order; a triangle
        around several of them comes once per vertex."""
        indptr, faces = self.vertex_faces
        v = np.asarray(vertices, dtype=np.int64).ravel()
        counts = indptr[v + 1] - indptr[v]
        start = np.repeat(indptr[v] - np.cumsum(counts) + counts, counts)
        return faces[np.arange(int(counts.sum())) + start]

    @cached_property
    def longest_edge(self) -> float:
        tri = self.vertices[self.faces]
        return float(np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), initial=0.0))

    @cached_property
    def warp_index(self):
        """The spatial index the warp culls with, built once (see ``GridIndex``)."""
        from app.deform.warp import GridIndex

        return GridIndex(self.vertices)

    @cached_property
    def bbox_diagonal(self) -> float:
        return float(np.linalg.norm(self.vertices.max(axis=0) - self.vertices.min(axis=0)))

    def with_vertices(self, vertices: np.ndarray) -> TriMesh:
        """The same topology with other vertex positions (e.g. an expression)."""
        return TriMesh(vertices, self.faces, self.name)
