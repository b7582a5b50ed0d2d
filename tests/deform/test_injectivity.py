"""The per-step slope bound: with the steps it plans, random zones never fold a surface.

The checks are independent of the bound: the Jacobian determinant of the whole warp by
finite differences at sample points, the triangles of a fine sphere turned inside out (the
deformed normal against the neutral normal carried by the warp's Jacobian, ``J^-T n``), and
the triangles crossing each other (:mod:`app.deform.intersect`). Without the plan (one step,
the same zones) the same checks find folds, so they can fail.

"Normal past 90 degrees from the neutral" (:func:`folded_faces`, the clones' report) is not
the test here: a fold-free warp that pulls a finger out of the sphere, or turns a region by
an arc of more than 90 degrees, turns normals that far without folding anything.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from app.deform.falloff import FALLOFFS, falloff_slope, falloff_weight
from app.deform.geometry import folded_faces
from app.deform.injectivity import (
    MAX_SLOPE,
    SlopeModel,
    overlaps,
    plan_mesh,
    plan_steps,
    scaled,
    zone_slope,
    zone_travel,
    zones_at_step,
)
from app.deform.intersect import created_intersections
from app.deform.warp import Zone, warp


@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=1.0)  # 2562 vertices
    return np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)


def _axes(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q.T


def random_zone(rng, big: float) -> Zone:
    """A zone near the unit sphere: line or arc, sphere or ellipsoid, any falloff, with an
    amount up to ``big`` times its radius."""
    falloff = FALLOFFS[rng.integers(len(FALLOFFS))]
    centre = rng.normal(size=3)
    centre *= rng.uniform(0.6, 1.2) / np.linalg.norm(centre)
    radius = rng.uniform(0.3, 0.9)
    if rng.random() < 0.5:
        radii = radius * rng.uniform(0.5, 1.0, size=3)
        radii[rng.integers(3)] = radius
        make = lambda **kw: Zone.ellipsoid(centre, radii, _axes(rng), falloff=falloff, **kw)  # noqa: E731
    else:
        make = lambda **kw: Zone(center=centre, radius=radius, falloff=falloff, **kw)  # noqa: E731
    if rng.random() < 0.6:
        v = rng.normal(size=3)
        v *= rng.uniform(0.2, big) * radius / np.linalg.norm(v)
        return make(translation=v)
    pivot = centre + rng.normal(size=3) * 0.5
    return make(motion="arc", pivot=pivot, axis=rng.normal(size=3), angle=rng.uniform(-1, 1) * big)


def jacobian_dets(points, zones, steps, h=1e-5):
    """det of the whole warp's Jacobian at each point, by central differences."""
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        cols.append((warp(points + e, zones, steps) - warp(points - e, zones, steps)) / (2 * h))
    return np.linalg.det(np.stack(cols, axis=2))


def jacobians(points, zones, steps, weights=None, h=1e-5):
    """The whole warp's Jacobian at each point (central differences), ``(n, 3, 3)``."""
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        hi = warp(points + e, zones, steps, weights)
        lo = warp(points - e, zones, steps, weights)
        cols.append((hi - lo) / (2 * h))
    return np.stack(cols, axis=2)


def inverted_faces(v, moved, f, zones, steps, weights=None):
    """Triangles whose deformed normal opposes the neutral one carried by the warp."""
    n0 = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n1 = np.cross(moved[f[:, 1]] - moved[f[:, 0]], moved[f[:, 2]] - moved[f[:, 0]])
    jac = jacobians(v[f].mean(axis=1), zones, steps, weights)
    carried = np.linalg.solve(np.transpose(jac, (0, 2, 1)), n0[:, :, None])[:, :, 0]
    return (n1 * carried).sum(axis=1) < 0


def test_max_slopes_are_the_falloffs_own():
    s = np.linspace(0, 1, 100001)
    for kind in FALLOFFS:
        assert np.abs(falloff_slope(kind, s)).max() == pytest.approx(MAX_SLOPE[kind], rel=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_one_step_slope_is_below_the_zone_bound(seed):
    rng = np.random.default_rng(seed)
    for _ in range(10):
        z = random_zone(rng, 3.0)
        n = 4
        step = zones_at_step([z], n, 0)
        a = rng.normal(size=(4000, 3)) * 0.8 + z.center
        b = a + rng.normal(size=a.shape) * 1e-3
        da = warp(a, step, 1) - a
        db = warp(b, step, 1) - b
        ratio = np.linalg.norm(da - db, axis=1) / np.linalg.norm(a - b, axis=1)
        assert ratio.max() <= zone_slope(z) / n * (1 + 1e-6) + 1e-9
        assert np.linalg.norm(da, axis=1).max() <= zone_travel(z) / n * (1 + 1e-9)


def test_zones_at_step_reproduce_the_warp():
    rng = np.random.default_rng(3)
    zones = [random_zone(rng, 2.0) for _ in range(4)]
    pts = rng.normal(size=(500, 3))
    y = pts.copy()
    for k in range(7):
        y = warp(y, zones_at_step(zones, 7, k), 1)
    np.testing.assert_allclose(y, warp(pts, zones, 7), atol=1e-12)


def test_overlaps_is_symmetric_and_finds_far_zones_apart():
    a = Zone(center=[0, 0, 0], radius=1.0, translation=[1, 0, 0])
    b = Zone(center=[2.9, 0, 0], radius=1.0)  # meets a's swept capsule (reach 2 + 1)
    c = Zone(center=[10, 0, 0], radius=1.0)
    m = overlaps([a, b, c])
    assert m[0, 1] and m[1, 0] and not m[0, 2] and not m[1, 2] and m.diagonal().all()
    tight, safe = SlopeModel([a, b, c]), SlopeModel([a, b, c], tight=False)
    assert tight.a <= safe.a


def test_plan_is_the_smallest_step_count_and_clamps_at_the_cap():
    z = Zone(center=[0, 0, 0], radius=1.0, translation=[3.0, 0, 0], falloff="smoothstep")
    lam = zone_slope(z)  # 4.5
    plan = plan_steps([z], 1)
    assert plan.steps == int(np.ceil(lam / 0.9)) and plan.scale == 1.0
    assert plan_steps([z], 1).slope <= 0.9
    assert plan_steps([z], 50).steps == 50  # never lowered
    capped = plan_steps([z], 1, max_steps=2)
    assert capped.steps == 2 and capped.scale == pytest.approx(0.9 * 2 / lam)
    assert zone_slope(scaled([z], capped.scale)[0]) / 2 == pytest.approx(0.9)


@pytest.mark.parametrize("seed", range(8))
def test_planned_warps_do_not_fold_a_sphere(sphere, seed):
    v, f = sphere
    rng = np.random.default_rng(100 + seed)
    zones = [random_zone(rng, 4.0) for _ in range(rng.integers(1, 5))]
    plan = plan_steps(zones, 1)
    assert plan.scale == 1.0 and plan.slope <= 0.9
    moved = warp(v, zones, plan.steps)
    assert not inverted_faces(v, moved, f, zones, plan.steps).any()
    assert len(created_intersections(v, moved, f)) == 0
    samples = rng.normal(size=(300, 3)) * 0.7
    assert (jacobian_dets(samples, zones, plan.steps) > 0).all()
    assert (jacobian_dets(v[::7], zones, plan.steps) > 0).all()


@pytest.mark.parametrize(
    ("translation", "pierces"),
    [
        ([0.0, 1.8, 0.0], False),  # dragged along the surface: the points behind overtake
        ([-2.5, 0.0, 0.0], True),  # pushed through the sphere: the cap pierces the far side
    ],
)
def test_without_the_plan_the_same_checks_fail(sphere, translation, pierces):
    v, f = sphere
    z = Zone(center=[1.0, 0, 0], radius=0.6, translation=translation, falloff="smoothstep")
    one = warp(v, [z], 1)
    assert folded_faces(v, one, f).sum() > 0  # the clones' report sees it too
    assert inverted_faces(v, one, f, [z], 1).sum() > 0
    assert (len(created_intersections(v, one, f)) > 0) == pierces
    assert (jacobian_dets(v[v[:, 0] > 0.4], [z], 1) <= 0).any()
    plan = plan_steps([z], 1)
    assert plan.steps > 1
    many = warp(v, [z], plan.steps)
    assert not inverted_faces(v, many, f, [z], plan.steps).any()
    assert len(created_intersections(v, many, f)) == 0
    assert (jacobian_dets(v[v[:, 0] > 0.4], [z], plan.steps) > 0).all()


def test_random_seeds_fold_without_the_plan(sphere):
    """Over the random zones of the test above, one step folds some (the test has teeth)."""
    v, f = sphere
    folded = 0
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        zones = [random_zone(rng, 4.0) for _ in range(rng.integers(1, 5))]
        folded += inverted_faces(v, warp(v, zones, 1), f, zones, 1).sum() > 0
    assert folded >= 2


def _smooth_weight(points, width):
    """A weight of the neutral position: 0 below the plane z = 0, 1 above ``width``."""
    return falloff_weight("smoothstep", 1.0 - np.clip(points[:, 2] / width, 0.0, 1.0))


@pytest.mark.parametrize("seed", range(4))
def test_mesh_plan_with_restriction_weights_keeps_the_sphere_whole(sphere, seed):
    v, f = sphere
    rng = np.random.default_rng(200 + seed)
    zones = [random_zone(rng, 3.0) for _ in range(3)]
    width = rng.uniform(0.05, 0.3)
    weights = [_smooth_weight(v, width), None, _smooth_weight(-v, width)]
    plan = plan_mesh(v, f, zones, 1, weights)
    zones = scaled(zones, plan.scale)
    moved = warp(v, zones, plan.steps, weights)
    assert plan.slope <= 0.9 and not plan.hard
    assert len(created_intersections(v, moved, f)) == 0
    # the weights are functions of the neutral position: carry them with the differences
    n0 = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n1 = np.cross(moved[f[:, 1]] - moved[f[:, 0]], moved[f[:, 2]] - moved[f[:, 0]])
    c = v[f].mean(axis=1)
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-5
        ends = [
            warp(p, zones, plan.steps, [_smooth_weight(p, width), None, _smooth_weight(-p, width)])
            for p in (c + e, c - e)
        ]
        cols.append((ends[0] - ends[1]) / 2e-5)
    jac = np.stack(cols, axis=2)
    assert (np.linalg.det(jac) > 0).all()
    carried = np.linalg.solve(np.transpose(jac, (0, 2, 1)), n0[:, :, None])[:, :, 0]
    assert ((n1 * carried).sum(axis=1) > 0).all()
    # it needs at least what the weights' neutral slopes ask for
    assert plan.steps >= plan_steps(zones, 1).steps


def test_a_hard_seam_is_left_out_and_reported(sphere):
    v, f = sphere
    z = Zone(center=[0, 0, 1.0], radius=0.8, translation=[0, 0.3, 0], falloff="wendland")
    hard = (v[:, 0] > 0).astype(float)
    corners = hard[f]
    seam = corners.max(axis=1) != corners.min(axis=1)
    plan = plan_mesh(v, f, [z], 1, [hard], [seam])
    assert plan.hard
    assert plan.steps == plan_steps([z], 1).steps  # the seam adds nothing to the bound
