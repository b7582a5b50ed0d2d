"""Surface polylines between two surface points, for the tangential measure (DESIGN.md sec. 3).

The tangential measure is a length along the skin. It is computed once on the neutral mesh as
a polyline of surface points; the polyline is then warped with the expression and measured
again with :func:`polyline_length`.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import potpourri3d as pp3d
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from app.deform._arrays import unique
from app.deform._checks import as_points, as_vec3
from app.deform.geometry import edges


def _check_point(p, name: str) -> np.ndarray:
    return as_vec3(p, name)


def polyline_length(points: np.ndarray) -> float:
    """Total length of a polyline.

    Parameters
    ----------
    points : (k, 3) float
        Consecutive points; ``k`` may be 0 or 1 (length 0).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If ``points`` is not a finite (k, 3) array.
    """
    pts = as_points(points)
    if len(pts) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


class GeodesicPaths:
    """Shortest paths along a triangle mesh, between arbitrary surface points.

    Uses potpourri3d's ``EdgeFlipGeodesicSolver`` (Sharp & Crane, "You Can Find Geodesic
    Paths in Triangle Meshes by Just Flipping Edges", 2020), built once, on first use.
    That solver needs a manifold mesh; if building it fails (an edge shared by three faces, a
    bow-tie vertex, ...), paths fall back to Dijkstra's shortest path along mesh edges
    (``scipy.sparse.csgraph.dijkstra``), which zig-zags and is therefore somewhat longer
    than the true geodesic. :attr:`uses_edge_graph` says which one is in use.

    Parameters
    ----------
    vertices : (n, 3) float
        The neutral vertex positions.
    faces : (m, 3) int
        Triangles, indices into ``vertices``.

    Raises
    ------
    ValueError
        On wrong shapes, non-finite vertices or face indices out of range.
    """

    #: Meshes with more triangles than this solve each path on a piece of the surface around
    #: its two ends (:meth:`_local_path`) instead of building the solver on the whole mesh.
    LOCAL_ABOVE = 100_000

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        local_above: int | None = None,
        edges: np.ndarray | None = None,
    ):
        v = np.array(vertices, dtype=np.float64)
        f = np.array(faces)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            raise ValueError(f"vertices must be a non-empty (n, 3) array, got {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError("vertices must be finite")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ValueError(f"faces must be a non-empty (m, 3) array, got {f.shape}")
        if not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"faces must be integers, got {f.dtype}")
        f = f.astype(np.int64)
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"faces refer to vertices outside 0..{len(v) - 1}")
        v.flags.writeable = False
        f.flags.writeable = False
        self.vertices = v
        self.faces = f
        self._solver_error: str | None = None
        self.local_above = self.LOCAL_ABOVE if local_above is None else int(local_above)
        # the unique edges (app.deform.geometry.edges), when the caller has them cached
        self._edges = None if edges is None else np.asarray(edges, dtype=np.int64)

    # The expensive structures are built lazily and once: a measure set asks many paths.

    @cached_property
    def _surface_vertices(self) -> np.ndarray:
        """Indices of vertices that are on some face; a stray vertex is not on the surface."""
        used = np.bincount(self.faces.ravel(), minlength=len(self.vertices)) > 0
        return np.flatnonzero(used)  # = np.unique(faces), in linear time

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(self.vertices[self._surface_vertices])

    @cached_property
    def _edge_graph(self) -> sp.csr_matrix:
        """Symmetric (n, n) matrix of edge lengths."""
        e = edges(self.faces)
        length = np.linalg.norm(self.vertices[e[:, 0]] - self.vertices[e[:, 1]], axis=1)
        # A zero-length edge would vanish from a sparse matrix and disconnect the graph.
        length = np.maximum(length, np.finfo(float).tiny)
        n = len(self.vertices)
        g = sp.coo_matrix((length, (e[:, 0], e[:, 1])), shape=(n, n))
        return (g + g.T).tocsr()

    @cached_property
    def _component(self) -> np.ndarray:
        """(n,) int: connected component label of each vertex."""
        _, labels = connected_components(self._edge_graph, directed=False)
        return labels

    @cached_property
    def _solver(self) -> pp3d.EdgeFlipGeodesicSolver | None:
        try:
            return pp3d.EdgeFlipGeodesicSolver(self.vertices, self.faces)
        except (RuntimeError, ValueError) as exc:
            # geometry-central refuses non-manifold input with a RuntimeError.
            self._solver_error = str(exc)
            return None

    @property
    def uses_edge_graph(self) -> bool:
        """True if the mesh is not manifold and paths follow mesh edges (builds the solver)."""
        return self._solver is None

    @property
    def solver_error(self) -> str | None:
        """Why the geodesic solver could not be built, if it could not."""
        _ = self._solver
        return self._solver_error

    def nearest_vertex(self, point: np.ndarray) -> int:
        """Index of the surface vertex nearest to ``point`` (a (3,) float)."""
        p = _check_point(point, "point")
        _, i = self._tree.query(p)
        return int(self._surface_vertices[i])

    def path(self, a_point: np.ndarray, b_point: np.ndarray) -> np.ndarray:
        """A shortest polyline along the surface from ``a_point`` to ``b_point``.

        Each end is snapped to its nearest vertex, the geodesic between the two vertices is
        found, and then its first and last points are replaced by the exact end points, so
        the polyline starts at ``a_point`` and ends at ``b_point``. Inner points lie on mesh
        edges or vertices.

        The snapping costs a fraction of an edge length at each end (on a sphere, at most
        about 0.3 of an edge for the whole path), whatever the path's length: relative to a
        path only a few edges long that can be several percent, so short tangential measures
        need a finer mesh where they run.

        Parameters
        ----------
        a_point, b_point : (3,) float
            Points on (or very near) the surface, e.g. landmark positions.

        Returns
        -------
        (k, 3) float64
            ``k >= 2``, ``[0] == a_point``, ``[-1] == b_point``; no two consecutive points
            are equal, except that a path from a point to itself is ``[a, a]``.

        Raises
        ------
        ValueError
            If a point is not a finite (3,) array, or the two points are on different
            connected components of the mesh (no path along the surface joins them).
        """
        a = _check_point(a_point, "a_point")
        b = _check_point(b_point, "b_point")
        va, vb = self.nearest_vertex(a), self.nearest_vertex(b)
        local = None
        if va != vb and len(self.faces) > self.local_above and self._solver_would_build:
            local = self._local_path(va, vb)
        if local is not None:
            return self._with_ends(a, local[1:-1], b)
        if self._component[va] != self._component[vb]:
            raise ValueError(
                f"the two points are on different connected components of the mesh "
                f"(nearest vertices {va} and {vb}): no path along the surface joins them"
            )
        if va == vb:
            inner = np.empty((0, 3))
        else:
            solver = self._solver
            if solver is not None:
                poly = np.asarray(solver.find_geodesic_path(va, vb), dtype=np.float64)
            else:
                poly = self._edge_path(va, vb)
            inner = poly[1:-1]
        return self._with_ends(a, inner, b)

    @staticmethod
    def _with_ends(a: np.ndarray, inner: np.ndarray, b: np.ndarray) -> np.ndarray:
        out = np.vstack([a, inner, b])
        # Drop a point equal to its predecessor (e.g. an end point exactly on the next vertex).
        keep = np.r_[True, np.any(out[1:] != out[:-1], axis=1)]
        keep[-1] = True
        out = out[keep]
        if len(out) > 2 and np.array_equal(out[-1], out[-2]):
            out = np.delete(out, -2, axis=0)
        return out

    @cached_property
    def _solver_would_build(self) -> bool:
        """Whether the whole mesh passes the checks the geodesic solver makes (every vertex on
        a face, no half-edge twice, one fan of triangles around each vertex), without building
        it: where it would not build, paths follow the mesh's edges, and a piece of the mesh
        must not answer otherwise."""
        if "_solver" in vars(self):
            return self._solver is not None
        f, n = self.faces, len(self.vertices)
        if len(self._surface_vertices) != n:
            return False
        half = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2) @ np.array([n, 1]))
        if len(half) > 1 and (half[1:] == half[:-1]).any():
            return False
        e = self._edges if self._edges is not None else edges(f)
        degree = np.bincount(e.ravel(), minlength=n)  # neighbours of each vertex
        around = np.bincount(f.ravel(), minlength=n)  # triangles around it
        # a fan of k triangles has k + 1 neighbours (open) or k (closed); more: several fans
        gap = degree - around
        return bool(((gap == 0) | (gap == 1)).all())

    def _local_path(self, va: int, vb: int) -> np.ndarray | None:
        """The path from vertex ``va`` to ``vb`` solved on the part of the mesh that can hold
        it, or ``None`` (then the whole mesh's solver answers).

        The part is the triangles with a corner in the ellipsoid ``|v - a| + |v - b| <= f d``
        (``d = |a - b|``) widened by a few of the longest edges there. Along the surface no path is
        shorter than the straight line, so every vertex of an edge path of length ``L`` lies in
        the ellipsoid of ``L``: when the shortest edge path found on the part is shorter than
        the part's ellipsoid, the whole mesh's shortest edge path (the flips' start, never
        longer) lies in it too, and the flips, which only shorten the path and change the
        triangles along it, stay inside the widening. The answer is then the whole mesh's
        (a test compares them), at the cost of the part. ``f`` is tried at 1.15, 1.5 and 3.
        """
        v, f = self.vertices, self.faces
        pa, pb = v[va], v[vb]
        d = float(np.linalg.norm(pa - pb))
        ends = np.linalg.norm(v - pa, axis=1) + np.linalg.norm(v - pb, axis=1)
        for factor in (1.15, 1.5, 3.0):
            t = v[f[(ends[f] <= factor * d).any(axis=1)]]
            if len(t) == 0:
                continue
            margin = 6.0 * float(np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2).max())
            reach = factor * d + margin
            if len(v) and reach >= ends.max():
                return None  # the part would be the whole mesh
            inside = ends <= reach
            faces = f[inside[f].any(axis=1)]
            used = unique(faces)
            if len(faces) > len(f) // 2:
                return None
            sub_faces = np.searchsorted(used, faces)
            sub_v = v[used]
            sa, sb = int(np.searchsorted(used, va)), int(np.searchsorted(used, vb))
            e = edges(sub_faces)
            w = np.maximum(
                np.linalg.norm(sub_v[e[:, 0]] - sub_v[e[:, 1]], axis=1), np.finfo(float).tiny
            )
            g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(used), len(used))).tocsr()
            dist = dijkstra(g, directed=False, indices=sa, limit=reach - margin)
            if not np.isfinite(dist[sb]) or dist[sb] > reach - margin:
                continue
            try:
                solver = pp3d.EdgeFlipGeodesicSolver(sub_v, sub_faces)
            except (RuntimeError, ValueError):
                return None
            return np.asarray(solver.find_geodesic_path(sa, sb), dtype=np.float64)
        return None

    def _edge_path(self, va: int, vb: int) -> np.ndarray:
        """Vertex positions of the Dijkstra shortest edge path from ``va`` to ``vb``."""
        _, pred = dijkstra(self._edge_graph, directed=False, indices=va, return_predecessors=True)
        chain = [vb]
        while chain[-1] != va:
            chain.append(int(pred[chain[-1]]))
        return self.vertices[chain[::-1]]
