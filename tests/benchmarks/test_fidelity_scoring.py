"""The fidelity benchmark's scorer, face region, remesh carry and baselines
(``benchmarks/fidelity_core.py``), on toy meshes."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.fidelity_core import (
    DenseTransfer,
    cached_remesh,
    carry,
    face_region,
    remesh,
    share,
    similarity,
)


def test_share_is_one_for_the_truth_zero_for_the_neutral_linear_between():
    rng = np.random.default_rng(0)
    neutral = rng.normal(size=(50, 3))
    gt = neutral + rng.normal(size=(50, 3))
    assert share(gt, gt, neutral) == 1.0
    assert share(neutral, gt, neutral) == 0.0
    assert share(0.5 * (gt + neutral), gt, neutral) == pytest.approx(0.5)
    assert share(2 * neutral - gt, gt, neutral) == pytest.approx(-1.0)  # opposite motion


def test_share_counts_only_the_region():
    neutral = np.zeros((4, 3))
    gt = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 0]])
    pred = gt.copy()
    pred[2:] = 5.0  # wrong, outside the region
    mask = np.array([True, True, False, False])
    assert share(pred, gt, neutral, mask) == 1.0
    assert share(pred, gt, neutral) < 0


def test_face_region_is_the_hull_and_a_margin_of_iod():
    # landmarks: the corners of the cube [-1, 1]^3; iod 2, margin 0.25 -> 0.5 units
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    g = np.round(np.arange(-3.0, 3.0001, 0.2), 10)
    xx, yy = np.meshgrid(g, g)
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])  # a plane through it
    dist = np.hypot(np.maximum(np.abs(pts[:, 0]) - 1, 0), np.maximum(np.abs(pts[:, 1]) - 1, 0))
    want = dist <= 0.5 + 1e-9
    got = face_region(pts, corners, iod=2.0, margin=0.25)
    np.testing.assert_array_equal(got, want)
    assert want.sum() == 15 * 15 - 4  # |x|, |y| <= 1.4 but the four corners (1.4, 1.4)
    # above the cube: only the margin counts
    top = np.array([[0.0, 0.0, 1.4], [0.0, 0.0, 1.6], [1.3, 0.0, 1.3]])
    np.testing.assert_array_equal(face_region(top, corners, 2.0), [True, False, True])


def _dome(n=14):
    """A curved open surface: a grid on the unit sphere's upper cap."""
    u = np.linspace(-0.8, 0.8, n)
    x, y = np.meshgrid(u, u)
    v = np.column_stack([x.ravel(), y.ravel(), np.sqrt(2.0 - x.ravel() ** 2 - y.ravel() ** 2)])
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return v, f


def test_remesh_carries_a_linear_field_exactly_and_shares_no_vertex(tmp_path):
    v, f = _dome()
    r = remesh(v, f, seed=3)
    assert abs(len(r.vertices) - len(v)) < 0.2 * len(v)
    assert not np.array_equal(r.faces, f)
    # every new vertex is on the original surface, away from its vertices
    np.testing.assert_allclose(carry(v, f, r.triangle, r.barycentric), r.vertices, atol=1e-12)
    near = np.min(np.linalg.norm(r.vertices[:, None] - v[None], axis=2), axis=1)
    assert near.min() > 1e-4
    # a linear field of the original is reproduced at the new vertices
    A, b = np.array([[1.0, 2, -1], [0.5, 0, 3], [-2, 1, 1]]), np.array([0.3, -1, 2])
    np.testing.assert_allclose(r.carry(v @ A.T + b, f), r.vertices @ A.T + b, atol=1e-12)
    # deterministic, and the cache gives back the same
    r2 = cached_remesh(v, f, 3, tmp_path)
    r3 = cached_remesh(v, f, 3, tmp_path)
    for a_, b_ in ((r.vertices, r2.vertices), (r2.vertices, r3.vertices), (r.faces, r3.faces)):
        np.testing.assert_array_equal(a_, b_)


def test_similarity_recovers_a_known_transform():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(20, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q if np.linalg.det(q) > 0 else -q
    dst = 1.7 * src @ R.T + [1.0, -2.0, 0.5]
    s, R2, t = similarity(src, dst)
    assert s == pytest.approx(1.7)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(s * src @ R2.T + t, dst, atol=1e-12)


def test_dense_transfer_moves_the_displacement_with_the_similarity():
    v, f = _dome(8)
    lm = v[[0, 7, 27, 36, 56, 63, 20, 43, 12, 50]]
    disp = np.column_stack([v[:, 0], np.zeros(len(v)), v[:, 1] ** 2]) * 0.1
    rot = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    tv = 2.0 * v @ rot.T + [3.0, 0, 0]  # the target: the same surface moved and scaled
    d = DenseTransfer(v, f, lm, tv, 2.0 * lm @ rot.T + [3.0, 0, 0])
    for method in ("nearest", "tps"):
        np.testing.assert_allclose(d.displacement(method, disp), 2.0 * disp @ rot.T, atol=1e-9)


def test_truth_proportions_are_the_stored_ones_for_the_rules_own_motion_not_for_a_copy():
    """The benchmark's "does the truth keep the proportions" column: 0 misses when the truth is
    the rules' own motion on the base, and misses when the same absolute motion is put on a
    face 1.3x the size (as the ICT model does across identities)."""
    from benchmarks import fidelity as F
    from benchmarks.fidelity_core import app_api

    api = app_api()
    src = F.load_source(api)
    name = "jawOpen"
    motion = (
        api.apply_expression(src.library.expression(name), src.char, src.library)
        - src.char.mesh.vertices
    )
    own = F.original_target(api, src, "own", src.char.mesh.vertices, [])
    own.truth = {name: motion}
    misses = F.truth_proportions(api, src, own, name)
    assert len(misses) >= 3
    # (the motion is carried to the measures' points barycentrically: not exactly the warp)
    assert max(misses) < 0.5
    big = F.original_target(api, src, "big", 1.3 * src.char.mesh.vertices, [])
    big.truth = {name: motion}
    assert max(F.truth_proportions(api, src, big, name)) > 3.0
