"""Maths of assisted landmarking: similarity fit, transfer, mirror plane, plane section, gate."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.deform.landmark_fit import (
    LandmarkMap,
    Plane,
    Similarity,
    coplanarity,
    mirror_plane_from_landmarks,
    plane_section_closest,
    refine_mirror_plane,
    shape_gate,
    similarity_fit,
    transfer_points,
)

RNG = np.random.default_rng(7)


def _random_similarity(seed=0):
    rot = Rotation.random(random_state=seed).as_matrix()
    return Similarity(2.5, rot, np.array([1.0, -3.0, 0.5]))


def test_similarity_fit_recovers_a_known_transformation():
    src = RNG.normal(size=(20, 3))
    truth = _random_similarity(1)
    fit = similarity_fit(src, truth.apply(src))
    assert fit.scale == pytest.approx(2.5, rel=1e-12)
    np.testing.assert_allclose(fit.rotation, truth.rotation, atol=1e-12)
    np.testing.assert_allclose(fit.translation, truth.translation, atol=1e-12)
    np.testing.assert_allclose(fit.inverse().apply(fit.apply(src)), src, atol=1e-12)


def test_similarity_fit_never_returns_a_reflection():
    src = RNG.normal(size=(30, 3))
    mirrored = src * np.array([-1.0, 1.0, 1.0])
    fit = similarity_fit(src, mirrored)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    # the best proper fit of a mirror image leaves a clear residual
    assert np.abs(fit.apply(src) - mirrored).max() > 0.1


def test_similarity_fit_refuses_bad_input():
    with pytest.raises(ValueError, match="at least 3"):
        similarity_fit(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="coincide"):
        similarity_fit(np.zeros((4, 3)), RNG.normal(size=(4, 3)))
    with pytest.raises(ValueError, match="finite"):
        similarity_fit(np.full((4, 3), np.nan), np.zeros((4, 3)))


def test_coplanarity():
    flat = np.c_[RNG.normal(size=(10, 2)), np.zeros(10)]
    assert coplanarity(flat) < 1e-12
    assert coplanarity(RNG.normal(size=(200, 3))) > 0.5


def test_transfer_is_exact_at_picks_and_under_a_similarity():
    template = RNG.normal(size=(40, 3))
    truth = _random_similarity(3)
    picks = [0, 5, 9, 17]
    out = transfer_points(template[picks], truth.apply(template[picks]), template)
    np.testing.assert_allclose(out, truth.apply(template), atol=1e-9)


def test_transfer_interpolates_a_smooth_warp():
    template = RNG.uniform(-1, 1, size=(60, 3))

    def warp(p):
        return p + 0.1 * np.sin(p[:, [1, 2, 0]])

    picks = list(range(0, 60, 3))
    out = transfer_points(template[picks], warp(template[picks]), template)
    np.testing.assert_allclose(out[picks], warp(template[picks]), atol=1e-9)
    others = [i for i in range(60) if i not in picks]
    err_tps = np.abs(out[others] - warp(template[others])).max()
    sim = similarity_fit(template[picks], warp(template[picks]))
    err_sim = np.abs(sim.apply(template[others]) - warp(template[others])).max()
    assert err_tps < 0.5 * err_sim


def test_transfer_refuses_coplanar_or_too_few_picks():
    flat = np.c_[RNG.normal(size=(6, 2)), np.zeros(6)]
    with pytest.raises(ValueError, match="coplanar"):
        transfer_points(flat, flat + 1, flat)
    with pytest.raises(ValueError, match="at least 4"):
        transfer_points(np.eye(3), np.eye(3), np.eye(3))


def _symmetric_cloud(plane_normal, offset, n=300, seed=2):
    rng = np.random.default_rng(seed)
    half = rng.normal(size=(n, 3))
    half[:, 0] = np.abs(half[:, 0]) + 0.1
    pts = np.vstack([half, half * np.array([-1.0, 1, 1])])
    # rotate x onto the requested normal, then shift along it
    rot = Rotation.align_vectors([plane_normal], [[1.0, 0, 0]])[0].as_matrix()
    return pts @ rot.T + offset * np.asarray(plane_normal) / np.linalg.norm(plane_normal), rot


def test_mirror_plane_from_landmarks_exact_for_symmetric_points():
    n = np.array([0.3, 0.1, 0.95])
    n /= np.linalg.norm(n)
    plane = Plane.make(n, 2.0)
    right = RNG.normal(size=(5, 3))
    left = plane.reflect(right)
    mid = plane.project(RNG.normal(size=(3, 3)))
    got = mirror_plane_from_landmarks(right, left, mid)
    assert got.normal @ (left[0] - right[0]) > 0  # points from right to left
    np.testing.assert_allclose(got.normal, n, atol=1e-9)
    assert got.offset == pytest.approx(2.0, abs=1e-9)
    with pytest.raises(ValueError):
        mirror_plane_from_landmarks(np.empty((0, 3)), np.empty((0, 3)), mid[:2])


def test_refine_mirror_plane_finds_the_surface_symmetry():
    n = np.array([1.0, 0.2, -0.1])
    n /= np.linalg.norm(n)
    pts, _ = _symmetric_cloud(n, 0.7, n=2000)
    truth = Plane.make(n, 0.7)
    tilted = Plane.make(n + np.array([0.0, 0.08, 0.05]), 0.8)
    refined = refine_mirror_plane(tilted, pts, iterations=20)
    assert abs(refined.normal @ truth.normal) > np.cos(np.radians(1.0))
    assert refined.offset == pytest.approx(0.7, abs=0.03)


def test_plane_section_closest_lies_on_plane_and_surface():
    # a unit square in z = 0 made of two triangles, cut by the plane x = 0.25
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    plane = Plane.make([1.0, 0, 0], 0.25)
    tri, bary, point = plane_section_closest(v, f, plane, np.array([0.9, 0.6, 0.3]))
    np.testing.assert_allclose(point, [0.25, 0.6, 0.0], atol=1e-12)
    np.testing.assert_allclose(bary @ v[f[tri]], point, atol=1e-12)
    assert plane_section_closest(v, f, Plane.make([1.0, 0, 0], 5.0), point) is None


def test_shape_gate_accepts_the_shape_and_rejects_others():
    template = RNG.normal(size=(200, 3))
    sim = _random_similarity(5)
    seen = sim.apply(template) + 0.01 * RNG.normal(size=(200, 3))
    seen[:20] += 5.0  # a tenth cast onto the wrong surface
    good = shape_gate(seen, template, unit_pair=(0, 1))
    assert good.median < 0.05
    assert good.inlier_fraction == pytest.approx(0.9, abs=0.02)
    assert good.similarity.scale == pytest.approx(2.5, rel=0.02)
    wrong = shape_gate(RNG.normal(size=(200, 3)) * 3, template, unit_pair=(0, 1))
    assert wrong.median > 0.3
    mirrored = sim.apply(template * np.array([-1.0, 1, 1]))
    assert shape_gate(mirrored, template, unit_pair=(0, 1)).median > 0.3


# --- landmark map -------------------------------------------------------------------------


def _bent(points):
    """A smooth non-affine deformation, for fitting maps."""
    p = np.asarray(points, dtype=np.float64)
    return p + 0.15 * np.stack([np.sin(p[:, 1]), p[:, 0] ** 2 * 0.3, np.cos(p[:, 0])], axis=1)


def test_landmark_map_interpolates_its_landmarks_and_matches_rbf_interpolator():
    from scipy.interpolate import RBFInterpolator

    src = RNG.normal(size=(25, 3))
    truth = _random_similarity(3)
    dst = truth.apply(_bent(src))
    m = LandmarkMap.fit(src, dst)
    np.testing.assert_allclose(m.apply(src), dst, atol=1e-9)
    # the same spline as RBFInterpolator's thin_plate_spline after the similarity
    q = RNG.normal(size=(40, 3))
    sim = similarity_fit(src, dst)
    a1, q1 = sim.apply(src), sim.apply(q)
    c = dst.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((dst - c) ** 2, axis=1))))
    rbf = RBFInterpolator((a1 - c) / s, (dst - a1) / s, kernel="thin_plate_spline", degree=1)
    np.testing.assert_allclose(m.apply(q), q1 + s * rbf((q1 - c) / s), atol=1e-9)
    assert m.apply(q[0]).shape == (3,)


@pytest.mark.parametrize("smoothing", [0.0, 0.1])
def test_landmark_map_jacobian_matches_finite_differences(smoothing):
    src = RNG.normal(size=(30, 3))
    m = LandmarkMap.fit(src, _random_similarity(4).apply(_bent(src)), smoothing=smoothing)
    q = np.vstack([RNG.normal(size=(20, 3)), src[:3]])  # at the nodes too (r = 0)
    h = 1e-6
    numeric = np.stack([(m.apply(q + h * e) - m.apply(q - h * e)) / (2 * h) for e in np.eye(3)], 2)
    jac = m.jacobian(q)
    assert jac.shape == (len(q), 3, 3)
    np.testing.assert_allclose(jac, numeric, atol=1e-6 * np.abs(numeric).max())
    np.testing.assert_allclose(m.jacobian(q[0]), jac[0])


def test_landmark_map_is_the_identity_between_equal_landmark_sets():
    src = RNG.normal(size=(12, 3))
    m = LandmarkMap.fit(src, src)
    q = RNG.normal(size=(30, 3)) * 3
    np.testing.assert_allclose(m.apply(q), q, atol=1e-12)
    np.testing.assert_allclose(m.jacobian(q), np.broadcast_to(np.eye(3), (30, 3, 3)), atol=1e-12)


def test_landmark_map_of_a_similarity_is_that_similarity():
    src = RNG.normal(size=(12, 3))
    truth = _random_similarity(5)
    for spline in (True, False):
        m = LandmarkMap.fit(src, truth.apply(src), spline=spline)
        q = RNG.normal(size=(10, 3))
        np.testing.assert_allclose(m.apply(q), truth.apply(q), atol=1e-10)
        np.testing.assert_allclose(
            m.jacobian(q), np.broadcast_to(2.5 * truth.rotation, (10, 3, 3)), atol=1e-10
        )


def test_landmark_map_refuses_too_few_or_mismatched_points():
    with pytest.raises(ValueError, match="at least 4"):
        LandmarkMap.fit(np.eye(3), np.eye(3))
    with pytest.raises(ValueError, match="differ in shape"):
        LandmarkMap.fit(RNG.normal(size=(5, 3)), RNG.normal(size=(6, 3)))
