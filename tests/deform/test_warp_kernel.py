"""The compiled step loop against the numpy one, and the a-posteriori margin check."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from app.deform import _kernel
from app.deform import warp as W
from app.deform.warp import Zone


def _zones(rng):
    return [
        Zone(rng.normal(size=3) * 0.4, 0.7, translation=rng.normal(size=3) * 0.5),
        Zone(
            rng.normal(size=3) * 0.4,
            0.9,
            translation=rng.normal(size=3) * 0.3,
            falloff="smoothstep",
        ),
        Zone(
            rng.normal(size=3) * 0.4,
            0.8,
            motion="arc",
            pivot=[0, 0, -2.0],
            axis=[1, 0.3, 0],
            angle=0.5,
            falloff="wendland",
        ),
        Zone.ellipsoid(rng.normal(size=3) * 0.4, [0.4, 0.9, 0.6], translation=[0.3, -0.2, 0.1]),
    ]


def test_compiled_kernel_is_numba_and_matches_numpy_loop():
    assert _kernel.compiled_steps is not None  # numba is a pinned dependency
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(20000, 3))
    zones = _zones(rng)
    weights = [None, rng.random(len(pts)), None, (rng.random(len(pts)) > 0.5) * 1.0]
    tree = cKDTree(pts)
    fast = W._warp_culled(pts, zones, 9, weights, tree, pts.copy())
    slow = W._warp_culled(pts, zones, 9, weights, tree, pts.copy(), kernel=W._steps_numpy)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
    assert np.abs(fast - pts).max() > 0.1


def test_margin_is_enlarged_when_points_travel_farther(monkeypatch):
    """Overlapping zones add up, so a point travels much farther than any one zone's
    motion: the first margin is too small, and the run is redone."""
    zones = [Zone([0.1 * k, 0, 0], 1.0, translation=[1.0, 0, 0]) for k in range(6)]
    pts = np.array([[x, y, 0.0] for x in np.linspace(-1, 7, 200) for y in np.linspace(-1, 1, 30)])
    margins = []
    real = W._candidates

    def spy(zs, margin, *args):
        margins.append(margin)
        return real(zs, margin, *args)

    monkeypatch.setattr(W, "_candidates", spy)
    culled = W._warp_culled(pts, zones, 30, [None] * 6, cKDTree(pts), pts.copy())
    dense = W.warp_dense(pts, W.ZoneArrays.from_zones(zones), 30)[0]
    np.testing.assert_allclose(culled, dense, rtol=0, atol=1e-12)
    assert len(margins) >= 2 and margins[1] > margins[0]


def test_compiled_dense_kernel_matches_numpy_dense_over_a_batch():
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(300, 3))
    arrays = W.ZoneArrays.from_zones(_zones(rng))
    batch = arrays.with_motion(
        arrays.translation * rng.uniform(0.2, 2.0, size=(6, 1, 1)),
        arrays.angle * rng.uniform(0.2, 2.0, size=(6, 1)),
    )
    weights = np.stack([np.ones(300), rng.random(300), np.ones(300), (rng.random(300) > 0.4) * 1.0])
    fast = W.warp_dense(pts, batch, 11, weights, compiled=True)
    slow = W.warp_dense(pts, batch, 11, weights, compiled=False)
    assert fast.shape == (6, 300, 3)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
    assert np.abs(fast[0] - fast[5]).max() > 1e-3  # the batch members differ


def test_grid_index_ball_equals_brute_force():
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(5000, 3)) * np.array([3.0, 1.0, 0.2])
    grid = W.GridIndex(pts)
    for _ in range(30):
        c = rng.normal(size=3) * 2
        r = rng.uniform(0.05, 3.0)
        got = np.sort(grid.ball(c, r))
        want = np.flatnonzero(((pts - c) ** 2).sum(axis=1) <= r * r)
        np.testing.assert_array_equal(got, want)
    assert len(grid.ball(np.array([100.0, 0, 0]), 1.0)) == 0


def test_warp_with_grid_equals_warp_with_kdtree():
    rng = np.random.default_rng(8)
    pts = rng.normal(size=(30000, 3))
    zones = _zones(rng)
    a = W.warp(pts, zones, 7, tree=W.GridIndex(pts))
    b = W.warp(pts, zones, 7, tree=cKDTree(pts))
    np.testing.assert_array_equal(a, b)
