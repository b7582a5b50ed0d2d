"""A triangle mesh as plain arrays, with the expensive derived structures cached on it.

Every structure that depends on the mesh alone is a ``functools.cached_property`` computed by
:mod:`app.deform.geometry` (built on first use, then kept): treat ``vertices`` and ``faces`` as
read-only once anything has been asked, and make a new mesh (:meth:`TriMesh.with_vertices`)
for other positions. Caches that depend on a parameter as well (a thickness, a template) belong
to the module that needs them, keyed by the mesh (a ``weakref.WeakKeyDictionary``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from app.core.errors import MeshError
from app.core.surface import SurfaceAttributes
from app.deform import geometry


@dataclass(eq=False)
class TriMesh:
    """A triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64, indices into ``vertices``
    name : str
        Where the mesh came from (a file name), used in messages.
    attributes : SurfaceAttributes, optional
        The file's polygons, UVs, normals, materials and groups, keyed to these vertices and
        to the corners of ``faces`` (:mod:`app.core.surface`); writers put them back.
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    attributes: SurfaceAttributes | None = None

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            raise MeshError(
                f"{self.name}: vertices must be a non-empty (n, 3) array, got {v.shape}"
            )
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
        if self.attributes is not None:
            try:
                self.attributes.check(f, len(v))
            except ValueError as err:
                raise MeshError(f"{self.name}: {err}") from None

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @cached_property
    def kdtree(self) -> cKDTree:
        """KD-tree over the (neutral) vertices, built once."""
        return cKDTree(self.vertices)

    @cached_property
    def squeeze_frames(self):
        """The triangles' frames the squeeze guard needs
        (:func:`app.deform.compression.neutral_frames`), made once."""
        from app.deform.compression import neutral_frames

        return neutral_frames(self.vertices, self.faces)

    @cached_property
    def vertex_faces(self) -> tuple[np.ndarray, np.ndarray]:
        """The triangles around each vertex, as CSR arrays ``(indptr, faces)``: those of vertex
        ``i`` are ``faces[indptr[i]:indptr[i + 1]]`` (:func:`app.deform.geometry.vertex_faces`).
        """
        return geometry.vertex_faces(self.faces, self.n_vertices)

    def faces_around(self, vertices) -> np.ndarray:
        """The triangles around ``vertices`` (indices), concatenated in their order; a triangle
        around several of them comes once per vertex."""
        return geometry.faces_around(self.vertex_faces, vertices)

    @cached_property
    def longest_edge(self) -> float:
        return geometry.longest_edge(self.vertices, self.faces)

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """(n, 3) float: unit area-weighted vertex normals, zero on a vertex on no face."""
        return geometry.vertex_normals(self.vertices, self.faces)

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(m, 3) float: unit triangle normals, zero on a degenerate triangle."""
        return geometry.face_normals(self.vertices, self.faces)

    @cached_property
    def edges(self) -> np.ndarray:
        """(e, 2) int: the unique undirected edges (:func:`app.deform.geometry.edges`)."""
        return geometry.edges(self.faces)

    @cached_property
    def triangle_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`app.deform.geometry.triangle_edges` (for ray tests)."""
        return geometry.triangle_edges(self.vertices, self.faces)

    @cached_property
    def boundary_loops(self) -> list[np.ndarray]:
        """The openings, largest first (:func:`app.deform.geometry.boundary_loops`)."""
        return geometry.boundary_loops(self.faces)

    @cached_property
    def surface_index(self) -> geometry.SurfaceIndex:
        """What closest-point queries need (:func:`app.deform.geometry.closest_points`),
        sharing :attr:`kdtree`, :attr:`vertex_faces` and :attr:`longest_edge`."""
        return geometry.surface_index(
            self.vertices, self.faces, self.kdtree, self.vertex_faces, self.longest_edge
        )

    @cached_property
    def triangle_spheres(self):
        """The triangles' bounding spheres with their KD-trees, built once: what checking a
        deformation for new self-intersections and folds needs of the neutral
        (:class:`app.deform.intersect.TriangleSpheres`)."""
        from app.deform.intersect import TriangleSpheres

        return TriangleSpheres(self.vertices, self.faces)

    @cached_property
    def warp_index(self):
        """The spatial index the warp culls with, built once (see ``GridIndex``)."""
        from app.deform.warp import GridIndex

        return GridIndex(self.vertices)

    @cached_property
    def bbox_diagonal(self) -> float:
        return float(np.linalg.norm(self.vertices.max(axis=0) - self.vertices.min(axis=0)))

    #: The cached structures worth dropping: those the size of the mesh or larger.
    HEAVY = (
        "kdtree",
        "squeeze_frames",
        "vertex_faces",
        "vertex_normals",
        "face_normals",
        "edges",
        "triangle_edges",
        "surface_index",
        "triangle_spheres",
        "warp_index",
    )

    def drop_caches(self) -> None:
        """Forget the heavy cached structures (:data:`HEAVY`; built again if asked): a batch
        drops them between a target's clones and its export, when only the arrays are left
        to write."""
        for name in self.HEAVY:
            self.__dict__.pop(name, None)

    def with_vertices(self, vertices: np.ndarray) -> TriMesh:
        """The same topology (and attributes) with other vertex positions (an expression)."""
        return TriMesh(vertices, self.faces, self.name, self.attributes)

    @cached_property
    def used_vertices(self) -> np.ndarray:
        """(n,) bool: the vertices some triangle uses."""
        used = np.zeros(self.n_vertices, dtype=bool)
        used[self.faces.reshape(-1)] = True
        return used

    @property
    def n_unused(self) -> int:
        """How many vertices no triangle uses (Blender drops them on import)."""
        return int(self.n_vertices - self.used_vertices.sum())

    def without_unused(self) -> TriMesh:
        """This mesh with the vertices no triangle uses dropped (the others keep their
        order; faces and attributes renumbered)."""
        keep = self.used_vertices
        if keep.all():
            return self
        new_index = np.cumsum(keep) - 1
        attributes = None if self.attributes is None else self.attributes.without_vertices(keep)
        return TriMesh(self.vertices[keep], new_index[self.faces], self.name, attributes)
