"""Surface polylines for the tangential measure."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from app.deform.geodesic import GeodesicPaths, polyline_length


@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(subdivisions=5, radius=1.0)  # 10242 vertices
    return np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def paths(sphere):
    return GeodesicPaths(*sphere)


def face_point(vertices, faces, f, bary=(0.2, 0.3, 0.5)):
    return np.asarray(bary) @ vertices[faces[f]]


def great_circle(a, b):
    """Arc length between the directions of a and b on a sphere of their mean radius."""
    r = 0.5 * (np.linalg.norm(a) + np.linalg.norm(b))
    cos = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return r * np.arccos(np.clip(cos, -1, 1))


@pytest.mark.parametrize(("fa", "fb"), [(10, 15000), (3, 400), (20000, 7777), (5000, 12000)])
def test_path_matches_great_circle(sphere, paths, fa, fb):
    v, f = sphere
    a, b = face_point(v, f, fa), face_point(v, f, fb, (0.6, 0.3, 0.1))
    poly = paths.path(a, b)
    assert poly.ndim == 2 and poly.shape[1] == 3 and len(poly) >= 2
    np.testing.assert_array_equal(poly[0], a)
    np.testing.assert_array_equal(poly[-1], b)
    length = polyline_length(poly)
    arc = great_circle(a, b)
    assert length == pytest.approx(arc, rel=0.02)
    chord = np.linalg.norm(a - b)
    assert length > chord
    # the polyline stays on the (inscribed) sphere surface, not through the inside
    assert np.linalg.norm(poly, axis=1).min() > 0.99
    assert not paths.uses_edge_graph


def test_random_pairs_within_two_percent(sphere, paths):
    v, f = sphere
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(40):
        fa, fb = rng.integers(0, len(f), 2)
        a = rng.dirichlet([1, 1, 1]) @ v[f[fa]]
        b = rng.dirichlet([1, 1, 1]) @ v[f[fb]]
        arc = great_circle(a, b)
        if not 0.3 < arc < 3.0:  # near-antipodal points have no unique geodesic
            continue
        assert polyline_length(paths.path(a, b)) == pytest.approx(arc, rel=0.02)
        checked += 1
    assert checked > 20


def test_short_path_error_is_a_fraction_of_an_edge(sphere, paths):
    """Snapping the ends to vertices costs up to a fraction of an edge, whatever the length."""
    v, f = sphere
    edge = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).max()
    for fa, fb in [(123, 124), (123, 130), (4000, 4003)]:
        a, b = face_point(v, f, fa), face_point(v, f, fb, (0.6, 0.3, 0.1))
        length = polyline_length(paths.path(a, b))
        assert abs(length - great_circle(a, b)) < 0.5 * edge
        assert length >= np.linalg.norm(a - b)


def test_path_is_symmetric_in_length(sphere, paths):
    v, f = sphere
    a, b = face_point(v, f, 50), face_point(v, f, 9000)
    assert polyline_length(paths.path(a, b)) == pytest.approx(
        polyline_length(paths.path(b, a)), rel=1e-6
    )


def test_path_between_vertices_and_same_point(sphere, paths):
    v, f = sphere
    poly = paths.path(v[0], v[500])
    np.testing.assert_array_equal(poly[0], v[0])
    np.testing.assert_array_equal(poly[-1], v[500])
    assert not np.any(np.all(poly[1:] == poly[:-1], axis=1))  # no repeated point
    same = paths.path(v[7], v[7])
    np.testing.assert_array_equal(same, [v[7], v[7]])
    # two points snapping to the same vertex: just the segment
    a, b = v[7] * 1.0, v[7] + [1e-6, 0, 0]
    np.testing.assert_array_equal(paths.path(a, b), [a, b])


def test_disjoint_spheres_raise(sphere):
    v, f = trimesh.creation.icosphere(3).vertices, trimesh.creation.icosphere(3).faces
    v2 = np.vstack([v, v + [3.0, 0, 0]])
    f2 = np.vstack([f, f + len(v)])
    gp = GeodesicPaths(v2, f2)
    with pytest.raises(ValueError, match="different connected components"):
        gp.path(v[0], v[5] + [3.0, 0, 0])
    # within one component it still works
    assert polyline_length(gp.path(v[0] + [3.0, 0, 0], v[5] + [3.0, 0, 0])) > 0


def test_non_manifold_mesh_falls_back_to_edge_paths():
    s = trimesh.creation.icosphere(3)
    v = np.vstack([s.vertices, [[0.0, 0.0, 3.0]]])
    e0, e1 = s.faces[0, 0], s.faces[0, 1]
    # a fin: a third face on an existing edge makes the mesh non-manifold
    f = np.vstack([s.faces, [[e0, e1, len(v) - 1]]])
    gp = GeodesicPaths(v, f)
    a, b = s.vertices[10], s.vertices[300]
    poly = gp.path(a, b)
    assert gp.uses_edge_graph and gp.solver_error
    np.testing.assert_array_equal(poly[0], a)
    np.testing.assert_array_equal(poly[-1], b)
    # an edge path is never shorter than the geodesic, and not absurdly longer
    arc = great_circle(a, b)
    assert arc * 0.98 < polyline_length(poly) < arc * 1.25
    # its inner points are mesh vertices
    inner = poly[1:-1]
    d = np.min(np.linalg.norm(inner[:, None] - v[None], axis=2), axis=1)
    assert np.all(d == 0)


def test_stray_vertex_is_not_snapped_to(sphere):
    v, f = sphere
    vs = np.vstack([v, [[0.0, 0.0, 1.001]]])  # on no face, next to the query point
    gp = GeodesicPaths(vs, f)
    assert gp.nearest_vertex([0.0, 0.0, 1.0005]) < len(v)
    poly = gp.path([0.0, 0.0, 1.0005], v[100])
    assert polyline_length(poly) == pytest.approx(
        great_circle(np.array([0, 0, 1.0]), v[100]), rel=0.02
    )


def test_input_validation(sphere, paths):
    v, f = sphere
    with pytest.raises(ValueError, match="shape"):
        paths.path(v[0, :2], v[1])
    with pytest.raises(ValueError, match="finite"):
        paths.path(v[0], [np.nan, 0, 0])
    with pytest.raises(ValueError, match="vertices"):
        GeodesicPaths(v[:, :2], f)
    with pytest.raises(ValueError, match="finite"):
        GeodesicPaths(np.where(np.arange(len(v))[:, None] == 3, np.inf, v), f)
    with pytest.raises(ValueError, match="outside"):
        GeodesicPaths(v, f + len(v))
    with pytest.raises(ValueError, match="integers"):
        GeodesicPaths(v, f.astype(float))


def test_polyline_length():
    assert polyline_length(np.empty((0, 3))) == 0.0
    assert polyline_length([[1.0, 2.0, 3.0]]) == 0.0
    assert polyline_length([[0, 0, 0], [3, 4, 0], [3, 4, 12]]) == pytest.approx(17.0)
    with pytest.raises(ValueError, match="shape"):
        polyline_length([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        polyline_length([[0, 0, 0], [np.inf, 0, 0]])


def _library_pairs():
    from app.core.resources import DEFAULT_LIBRARY
    from app.model.library import load_library

    lib = load_library(DEFAULT_LIBRARY)
    # the tangential measures' pairs and, for more cases, every other measure's first two
    return sorted({tuple(m.landmarks[:2]) for m in lib.measures if len(m.landmarks) >= 2})


@pytest.mark.parametrize("model", ["base_face", "cat_head", "suzanne", "lee_perry_smith"])
def test_local_paths_equal_the_whole_mesh_solver(model):
    """A path solved on the piece of the surface around its ends (what meshes above
    ``LOCAL_ABOVE`` triangles do) is the whole mesh's path, on every tangential measure of
    the default library and on every bundled model."""
    from app.core.resources import MODELS
    from app.jobs import load_character

    char = load_character(MODELS / f"{model}.obj")
    v, f = char.mesh.vertices, char.mesh.faces
    whole = GeodesicPaths(v, f, local_above=10**9)
    local = GeodesicPaths(v, f, local_above=0)
    pairs = _library_pairs()
    assert len(pairs) >= 20
    used_local = 0
    for a, b in pairs:
        pa, pb = char.point(a), char.point(b)
        try:
            ref = whole.path(pa, pb)
        except ValueError:  # on two parts of the mesh (Suzanne's eyes): the same refusal
            with pytest.raises(ValueError, match="different connected components"):
                local.path(pa, pb)
            continue
        got = local.path(pa, pb)
        va, vb = local.nearest_vertex(pa), local.nearest_vertex(pb)
        used_local += local._solver_would_build and (
            va == vb or local._local_path(va, vb) is not None
        )
        assert got.shape == ref.shape, (a, b)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * char.frame.scale)
    # the solver refuses Suzanne (a duplicate half-edge) and the scan (a stray vertex):
    # there every path follows the edges, as on the whole mesh; elsewhere most were solved
    # on a piece (the rest span more than half of these small meshes)
    builds = GeodesicPaths(v, f, local_above=10**9)._solver is not None
    assert local._solver_would_build == builds == (model in ("base_face", "cat_head"))
    assert used_local >= len(pairs) // 2 if builds else used_local == 0
