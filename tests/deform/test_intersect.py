"""Self-intersections: the broad phase and Moeller's test against a brute-force reference.

The reference is independent of the implementation: every pair of triangles, and a pair
crosses when an edge of one passes through the interior of the other (Moeller-Trumbore,
one segment at a time), which for triangles in general position is the same thing.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from app.deform.intersect import (
    candidate_pairs,
    created_intersections,
    intersecting_pairs,
    triangles_intersect,
)


def segment_hits_triangle(p, q, tri, eps=1e-12) -> bool:
    a, b, c = tri
    d = q - p
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = e1 @ h
    if abs(det) < eps:
        return False
    s = p - a
    u = (s @ h) / det
    if u <= 0 or u >= 1:
        return False
    qv = np.cross(s, e1)
    v = (d @ qv) / det
    if v <= 0 or u + v >= 1:
        return False
    t = (e2 @ qv) / det
    return 0 < t < 1


def reference_pairs(v, f) -> set:
    out = set()
    for i in range(len(f)):
        for j in range(i + 1, len(f)):
            if set(f[i]) & set(f[j]):
                continue
            ti, tj = v[f[i]], v[f[j]]
            hit = any(segment_hits_triangle(ti[a], ti[(a + 1) % 3], tj) for a in range(3)) or any(
                segment_hits_triangle(tj[a], tj[(a + 1) % 3], ti) for a in range(3)
            )
            if hit:
                out.add((i, j))
    return out


@pytest.mark.parametrize("seed", range(5))
def test_random_triangle_soup_matches_the_brute_force_reference(seed):
    rng = np.random.default_rng(seed)
    n = 60
    centres = rng.uniform(0, 3, size=(n, 1, 3))
    v = (centres + rng.normal(scale=0.4, size=(n, 3, 3))).reshape(-1, 3)
    f = np.arange(3 * n).reshape(n, 3)
    # a few triangles share a corner with another (never counted)
    f[1, 0] = f[0, 0]
    f[3, :2] = f[2, :2]
    found = {tuple(p) for p in intersecting_pairs(v, f)}
    ref = reference_pairs(v, f)
    assert found == ref
    assert len(ref) > 5  # the soup is dense enough to test something


def test_candidates_cover_every_pair_whose_spheres_meet():
    rng = np.random.default_rng(7)
    n = 300
    centres = rng.uniform(0, 5, size=(n, 1, 3))
    # sizes over two orders of magnitude, so the size classes matter
    scale = np.exp(rng.uniform(np.log(0.02), np.log(2.0), size=(n, 1, 1)))
    v = (centres + rng.normal(size=(n, 3, 3)) * scale).reshape(-1, 3)
    f = np.arange(3 * n).reshape(n, 3)
    tri = v[f]
    c = tri.mean(axis=1)
    r = np.linalg.norm(tri - c[:, None], axis=2).max(axis=1)
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    i, j = np.nonzero(np.triu(d <= r[:, None] + r[None], 1))
    expected = set(zip(i.tolist(), j.tolist(), strict=True))
    assert {tuple(p) for p in candidate_pairs(v, f)} == expected
    among = np.arange(0, n, 3)
    expected_among = {p for p in expected if p[0] % 3 == 0 or p[1] % 3 == 0}
    assert {tuple(p) for p in candidate_pairs(v, f, among)} == expected_among


def test_touching_and_coplanar_pairs_do_not_count():
    t = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=float)
    corner_on = np.array([[[0.2, 0.2, 0], [0.2, 0.2, 1], [1, 1, 1]]], dtype=float)
    coplanar = np.array([[[0.1, 0.1, 0], [0.8, 0.1, 0], [0.1, 0.8, 0]]], dtype=float)
    through = np.array([[[0.2, 0.2, -1], [0.2, 0.2, 1], [1, 1, 1]]], dtype=float)
    assert not triangles_intersect(t, corner_on)[0]
    assert not triangles_intersect(t, coplanar)[0]
    assert triangles_intersect(t, through)[0]


def test_a_closed_sphere_has_none_and_two_overlapping_spheres_do():
    s = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    assert len(intersecting_pairs(v, f)) == 0
    v2 = np.vstack([v, v + [1.0, 0, 0]])
    f2 = np.vstack([f, f + len(v)])
    pairs = intersecting_pairs(v2, f2)
    assert len(pairs) > 0
    assert ((pairs[:, 0] < len(f)) & (pairs[:, 1] >= len(f))).all()  # across the spheres


def test_only_intersections_the_deformation_creates_count():
    s = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    # two spheres that already overlap in the neutral
    v0 = np.vstack([v, v + [1.0, 0, 0], v + [10.0, 0, 0]])
    f0 = np.vstack([f, f + len(v), f + 2 * len(v)])
    assert len(created_intersections(v0, v0, f0)) == 0
    # moving the first two rigidly together keeps their crossing: nothing new
    v1 = v0.copy()
    v1[: 2 * len(v)] += [0, 0.5, 0]
    assert len(created_intersections(v0, v1, f0)) == 0
    # the third pushed into the second: new crossings, on the second and the third only
    v2 = v0.copy()
    v2[2 * len(v) :] -= [7.5, 0, 0]  # at x = 2.5: into the second (x = 1), not the first
    new = created_intersections(v0, v2, f0)
    assert len(new) > 0 and (new >= len(f)).all()


def test_indexed_check_equals_the_whole_mesh_check():
    """With the neutral's cached spheres (the grid broad phase over the moved triangles and
    their neighbours) the same triangles are found as by the whole-mesh KD-tree broad phase,
    and ``folded_faces`` restricted to the moved triangles gives the same mask."""
    from app.deform.geometry import folded_faces
    from app.deform.intersect import TriangleSpheres, moved_faces

    s = trimesh.creation.icosphere(subdivisions=4)
    v0, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    index = TriangleSpheres(v0, f)
    rng = np.random.default_rng(3)
    found = 0
    for trial in range(6):
        # a bump pushed through the far side on part of the sphere, and noise elsewhere
        c = v0[rng.integers(len(v0))]
        w = np.clip(1 - np.linalg.norm(v0 - c, axis=1) / (0.4 + 0.1 * trial), 0, 1) ** 2
        v1 = v0 - (1.2 + 0.3 * trial) * w[:, None] * c
        v1[: 30 * trial] += rng.normal(scale=0.02, size=(30 * trial, 3))
        ref = created_intersections(v0, v1, f, 1e-9)
        got = created_intersections(v0, v1, f, 1e-9, index=index)
        np.testing.assert_array_equal(got, ref)
        found += len(ref)
        moved = moved_faces(v0, v1, f)
        np.testing.assert_array_equal(
            folded_faces(v0, v1, f, moved, index.median_area), folded_faces(v0, v1, f)
        )
    assert found > 50  # the deformations did pierce the surface
    assert len(created_intersections(v0, v0.copy(), f, index=index)) == 0
