"""Mesh geometry: normals, edges, boundaries, adjacency and closest points on the surface."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from app.core.mesh import TriMesh
from app.deform.geometry import (
    boundary_cycle,
    boundary_edges,
    boundary_loops,
    closest_points,
    closest_points_on_triangles,
    edges,
    face_normals,
    faces_around,
    longest_edge,
    snap_points,
    surface_index,
    triangle_edges,
    vertex_faces,
    vertex_normals,
)


def _sphere(n=200, seed=0):
    """A closed triangulated unit sphere (convex hull of random points), faces outward."""
    p = np.random.default_rng(seed).normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    f = ConvexHull(p).simplices
    # orient every face outward (the hull's simplices are not consistently ordered)
    t = p[f]
    out = np.einsum("ij,ij->i", np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), t.mean(axis=1))
    f[out < 0] = f[out < 0][:, ::-1]
    return p, f


def _two_triangles():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return v, f


def _brute_force_closest(v, f, q):
    """Closest point over every triangle, ties to the lowest index."""
    pts, tris = [], []
    for p in q:
        c = v[f]
        bary = closest_points_on_triangles(np.repeat(p[None], len(f), 0), c[:, 0], c[:, 1], c[:, 2])
        cand = np.einsum("kc,kcx->kx", bary, c)
        d = np.sum((cand - p) ** 2, axis=1)
        k = int(np.argmin(d))
        pts.append(cand[k])
        tris.append(k)
    return np.array(pts), np.array(tris)


def test_normals_of_a_closed_sphere_point_outward():
    v, f = _sphere()
    vn = vertex_normals(v, f)
    np.testing.assert_allclose(np.linalg.norm(vn, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", vn, v) > 0.9)  # about the radius on a unit sphere
    fn = face_normals(v, f)
    assert np.all(np.einsum("ij,ij->i", fn, v[f].mean(axis=1)) > 0)
    np.testing.assert_allclose(np.linalg.norm(fn, axis=1), 1.0)


def test_vertex_normals_are_the_area_weighted_sum_added_corner_by_corner():
    # the same bits as np.add.at corner by corner (the landmark rules' former definition)
    v, f = _sphere(500, seed=3)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True)
    assert np.array_equal(vertex_normals(v, f), vn)


def test_a_vertex_on_no_face_gets_the_fallback():
    v, f = _two_triangles()
    v = np.vstack([v, [5.0, 5.0, 5.0]])
    vn = vertex_normals(v, f)
    np.testing.assert_allclose(vn[:4], np.tile([0.0, 0.0, 1.0], (4, 1)))
    assert np.all(vn[4] == 0)
    assert np.array_equal(vertex_normals(v, f, fallback=(0, 0, 1))[4], [0.0, 0.0, 1.0])
    assert np.array_equal(face_normals(v, f, unit=False), [[0, 0, 1.0], [0, 0, 1.0]])


def test_edges_of_two_triangles():
    v, f = _two_triangles()
    assert edges(f).tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [2, 3]]
    assert boundary_edges(f).tolist() == [[0, 1], [0, 3], [1, 2], [2, 3]]
    loops = boundary_loops(f)
    assert len(loops) == 1 and sorted(loops[0].tolist()) == [0, 1, 2, 3]
    cycle = boundary_cycle(f, loops[0])
    assert cycle.tolist() in ([0, 1, 2, 3], [0, 3, 2, 1])
    a, e1, e2 = triangle_edges(v, f)
    np.testing.assert_array_equal(a, v[[0, 0]])
    np.testing.assert_array_equal(e1, [[1, 0, 0], [1, 1, 0]])
    np.testing.assert_array_equal(e2, [[1, 1, 0], [0, 1, 0]])
    assert longest_edge(v, f) == pytest.approx(np.sqrt(2))


def test_edges_equal_the_sorted_unique_sides():
    v, f = _sphere()
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    np.testing.assert_array_equal(edges(f), np.unique(np.sort(e, axis=1), axis=0))
    assert len(boundary_edges(f)) == 0 and boundary_loops(f) == []


def test_vertex_faces_and_faces_around():
    v, f = _two_triangles()
    adj = vertex_faces(f, 5)  # vertex 4 on no face
    indptr, faces = adj
    assert indptr.tolist() == [0, 2, 3, 5, 6, 6]
    assert faces.tolist() == [0, 1, 0, 0, 1, 1]
    assert faces_around(adj, [3, 1, 4]).tolist() == [1, 0]


def test_closest_points_equal_a_brute_force_reference_on_a_random_mesh():
    rng = np.random.default_rng(7)
    v = rng.normal(size=(60, 3))
    f = np.array([rng.choice(60, 3, replace=False) for _ in range(80)])
    v = np.vstack([v, [[9.0, 9.0, 9.0]]])  # a stray vertex is never an answer
    q = rng.normal(scale=1.5, size=(40, 3))
    q[0] = [9.0, 9.0, 9.1]
    ref_p, ref_t = _brute_force_closest(v, f, q)
    p, t, b = closest_points(v, f, q)
    np.testing.assert_allclose(
        np.linalg.norm(p - q, axis=1), np.linalg.norm(ref_p - q, axis=1), atol=1e-12
    )
    np.testing.assert_allclose(p, np.einsum("kc,kcx->kx", b, v[f[t]]), atol=1e-12)
    assert np.all(b >= 0) and np.allclose(b.sum(axis=1), 1.0)
    index = surface_index(v, f)
    p2, t2, _ = closest_points(v, f, q, index)
    assert np.array_equal(p, p2) and np.array_equal(t, t2)
    # the search among the nearest vertices' triangles: never closer than the exact answer,
    # and equal with enough neighbours
    ps, _, _ = snap_points(v, f, q, index)
    assert np.all(np.linalg.norm(ps - q, axis=1) >= np.linalg.norm(p - q, axis=1) - 1e-12)
    ps, _, _ = snap_points(v, f, q, index, neighbours=len(v))
    np.testing.assert_allclose(
        np.linalg.norm(ps - q, axis=1), np.linalg.norm(p - q, axis=1), atol=1e-12
    )


def test_closest_points_check_their_input():
    v, f = _two_triangles()
    assert closest_points(v, f, np.empty((0, 3)))[0].shape == (0, 3)
    with pytest.raises(ValueError):
        closest_points(v, f, np.zeros(3))
    with pytest.raises(ValueError):
        snap_points(v, f, [[0, 0, np.nan]])
    with pytest.raises(ValueError):
        vertex_normals(v[:, :2], f)
    with pytest.raises(ValueError):
        edges(f[:, :2])
    with pytest.raises(ValueError):
        face_normals(np.vstack([v, [np.inf, 0, 0]]), f)


def test_the_mesh_caches_its_geometry():
    v, f = _sphere()
    mesh = TriMesh(v, f, "sphere")
    assert mesh.vertex_normals is mesh.vertex_normals
    np.testing.assert_array_equal(mesh.vertex_normals, vertex_normals(v, f))
    np.testing.assert_array_equal(mesh.face_normals, face_normals(v, f))
    np.testing.assert_array_equal(mesh.edges, edges(f))
    assert mesh.boundary_loops == []
    assert mesh.surface_index.vertex_tree is mesh.kdtree
    assert mesh.surface_index.surface_tree is mesh.kdtree  # every vertex is on a face
    assert not hasattr(mesh, "_cache")
