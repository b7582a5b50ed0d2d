"""The moving-zone warp (DESIGN section 1) against plain transcriptions of the paper's Figure 6.

The fast path (``app.deform.warp.warp``: culling, KD-tree, numpy) is compared with slow,
obvious references written here as loops over points, as CONVENTIONS asks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import app.deform.warp as warp_module
from app.deform.warp import (
    Zone,
    ZoneArrays,
    falloff_weight,
    warp,
    warp_dense,
    warp_sequential,
)

TOL = 1e-12


@pytest.fixture(params=["dense", "culled", "tree"])
def engine(request, monkeypatch):
    """``warp`` through each of its three code paths.

    ``dense``: the kernel without culling, used for few points; ``culled``: the culled kernel
    with the brute-force candidate search; ``tree``: the culled kernel with a KD-tree passed in.
    """
    kind = request.param
    monkeypatch.setattr(warp_module, "_DENSE_MAX_PAIRS", 10**12 if kind == "dense" else 0)

    def run(points, zones, steps, weights=None):
        pts = np.asarray(points, dtype=np.float64)
        tree = cKDTree(pts) if kind == "tree" and pts.ndim == 2 and len(pts) else None
        return warp(points, zones, steps, weights=weights, tree=tree)

    run.kind = kind
    return run


# --------------------------------------------------------------------------------------------
# References: plain Python, one point at a time.
# --------------------------------------------------------------------------------------------


def figure6(points, zones, steps):
    """The paper's Figure 6, transcribed literally (line motion, linear falloff, sphere).

    ``zones`` is a list of ``(c0, R, v)``. Per step: each zone's displacement of every vertex is
    computed from the positions at the start of the step, the displacements are summed, then
    every centre advances by ``V = v / N``.
    """
    pts = [list(map(float, p)) for p in points]
    centres = [list(map(float, c)) for c, _, _ in zones]
    radii = [float(r) for _, r, _ in zones]
    dvs = [[float(x) / steps for x in v] for _, _, v in zones]
    for _ in range(steps):
        disp = [[0.0, 0.0, 0.0] for _ in pts]
        for c, r, big_v in zip(centres, radii, dvs, strict=True):
            for i, x in enumerate(pts):
                dist = math.sqrt((x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 + (x[2] - c[2]) ** 2)
                if dist < r:
                    for k in range(3):
                        disp[i][k] += big_v[k] * (r - dist) / r
        for i, x in enumerate(pts):
            for k in range(3):
                x[k] += disp[i][k]
        for c, big_v in zip(centres, dvs, strict=True):
            for k in range(3):
                c[k] += big_v[k]
    return np.array(pts, dtype=np.float64).reshape(-1, 3)


def _falloff(kind, s):
    t = min(max(1.0 - s, 0.0), 1.0)
    if kind == "linear":
        return t
    if kind == "smoothstep":
        return t * t * (3.0 - 2.0 * t)
    if kind == "wendland":
        return t**4 * (4.0 * (1.0 - t) + 1.0)
    raise AssertionError(kind)


def _rot(x, pivot, axis, a):
    """Rodrigues rotation of one point, plain Python."""
    r = [x[k] - pivot[k] for k in range(3)]
    c, s = math.cos(a), math.sin(a)
    cr = [
        axis[1] * r[2] - axis[2] * r[1],
        axis[2] * r[0] - axis[0] * r[2],
        axis[0] * r[1] - axis[1] * r[0],
    ]
    dot = sum(axis[k] * r[k] for k in range(3))
    return [pivot[k] + r[k] * c + cr[k] * s + axis[k] * dot * (1.0 - c) for k in range(3)]


def reference(points, zones, steps, weights=None):
    """Figure 6 generalised to every zone option (arc, falloffs, ellipsoids, weights)."""
    pts = [list(map(float, p)) for p in points]
    n = len(pts)
    ws = [
        [1.0] * n if weights is None or weights[j] is None else list(map(float, weights[j]))
        for j in range(len(zones))
    ]
    centres = [z.center.tolist() for z in zones]
    for _ in range(steps):
        disp = [[0.0, 0.0, 0.0] for _ in pts]
        for j, z in enumerate(zones):
            c = centres[j]
            for i, x in enumerate(pts):
                d = [x[k] - c[k] for k in range(3)]
                if z.metric is None:
                    s = math.sqrt(sum(e * e for e in d)) / z.radius
                else:
                    m = z.metric.tolist()
                    q = [sum(m[a][b] * d[b] for b in range(3)) for a in range(3)]
                    s = math.sqrt(sum(e * e for e in q))
                if s >= 1.0:
                    continue
                w = _falloff(z.falloff, s) * ws[j][i]
                if z.motion == "line":
                    for k in range(3):
                        disp[i][k] += w * z.translation[k] / steps
                else:
                    y = _rot(x, z.pivot.tolist(), z.axis.tolist(), z.angle / steps * w)
                    for k in range(3):
                        disp[i][k] += y[k] - x[k]
        for i, x in enumerate(pts):
            for k in range(3):
                x[k] += disp[i][k]
        for j, z in enumerate(zones):
            if z.motion == "line":
                for k in range(3):
                    centres[j][k] += z.translation[k] / steps
            else:
                centres[j] = _rot(centres[j], z.pivot.tolist(), z.axis.tolist(), z.angle / steps)
    return np.array(pts, dtype=np.float64).reshape(-1, 3)


def _segment_distance(pts, a, b):
    ab = b - a
    t = np.clip(((pts - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(pts - (a + t[:, None] * ab), axis=1)


# --------------------------------------------------------------------------------------------
# Random inputs
# --------------------------------------------------------------------------------------------


def random_line_zones(rng, count, spread=1.0):
    zones = []
    for _ in range(count):
        c = rng.uniform(-spread, spread, 3)
        r = rng.uniform(0.4, 1.2)
        v = rng.normal(size=3)
        v *= rng.uniform(0.2, 1.8) / np.linalg.norm(v)
        zones.append((c, r, v))
    return zones


def as_zones(specs, **kwargs):
    return [Zone(center=c, radius=r, translation=v, **kwargs) for c, r, v in specs]


def random_rich_zones(rng, count):
    """A mix of line and arc zones, spheres and ellipsoids, with all three falloffs."""
    zones = []
    for j in range(count):
        c = rng.uniform(-1.0, 1.0, 3)
        falloff = ("linear", "smoothstep", "wendland")[j % 3]
        kw = {"falloff": falloff}
        if j % 2:
            kw.update(
                motion="arc",
                pivot=c + rng.normal(size=3) * 2.0,
                axis=rng.normal(size=3),
                angle=rng.uniform(-0.8, 0.8),
            )
        else:
            v = rng.normal(size=3)
            kw["translation"] = v * rng.uniform(0.2, 1.5) / np.linalg.norm(v)
        if j % 4 >= 2:
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            zones.append(Zone.ellipsoid(c, rng.uniform(0.3, 1.2, 3), axes=q.T, **kw))
        else:
            zones.append(Zone(center=c, radius=rng.uniform(0.4, 1.2), **kw))
    return zones


def box(rng, n, half=2.5):
    return rng.uniform(-half, half, (n, 3))


# --------------------------------------------------------------------------------------------
# Figure 6 equivalence
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("steps", [1, 2, 7, 16])
@pytest.mark.parametrize("count", [1, 3])
def test_equals_figure6_loop(seed, steps, count, engine):
    rng = np.random.default_rng(seed)
    specs = random_line_zones(rng, count)
    near = np.concatenate([c + rng.uniform(-r, r, (40, 3)) for c, r, _ in specs])
    pts = np.concatenate([box(rng, 200, half=2.0), near])
    got = engine(pts, as_zones(specs), steps)
    ref = figure6(pts, specs, steps)
    assert np.abs(got - ref).max() <= TOL
    # The inputs are meaningful: some points moved, some did not.
    moved = np.abs(ref - pts).max(axis=1) > 0
    assert 0 < moved.sum() < len(pts)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("steps", [1, 5, 12])
def test_rich_zones_equal_reference(seed, steps, engine):
    rng = np.random.default_rng(100 + seed)
    zones = random_rich_zones(rng, 4)
    pts = box(rng, 200, half=2.0)
    weights = [
        rng.uniform(0, 1, len(pts)),
        None,
        np.where(rng.random(len(pts)) < 0.5, 0.0, 1.0),
        None,
    ]
    got = engine(pts, zones, steps, weights=weights)
    ref = reference(pts, zones, steps, weights)
    assert np.abs(got - ref).max() <= TOL
    assert (np.abs(ref - pts).max(axis=1) > 0).sum() > 10


def test_generalised_reference_is_figure6_for_paper_zones():
    # Guards the generalised reference itself.
    rng = np.random.default_rng(7)
    specs = random_line_zones(rng, 3)
    pts = box(rng, 100)
    assert np.abs(reference(pts, as_zones(specs), 6) - figure6(pts, specs, 6)).max() <= TOL


def test_a_zone_carries_points_into_another(engine):
    # Zone A carries points from x = -2 to x = 0, where zone B is waiting: B moves points that
    # start far outside its own swept region. This stresses the culling margins.
    specs = [
        (np.array([-2.0, 0.0, 0.0]), 1.5, np.array([2.0, 0.0, 0.0])),
        (np.array([0.0, -0.6, 0.0]), 0.5, np.array([0.0, 0.6, 0.0])),
    ]
    rng = np.random.default_rng(3)
    carried = rng.uniform([-2.3, -0.3, -0.3], [-1.7, 0.3, 0.3], (200, 3))
    pts = np.concatenate([carried, rng.uniform(-3, 3, (100, 3))])
    # B's own swept region (grown by its radius) does not reach the carried points' start.
    assert (_segment_distance(carried, specs[1][0], specs[1][0] + specs[1][2]) > 1.5).all()
    for steps in (1, 10, 40):
        ref = figure6(pts, specs, steps)
        assert np.abs(engine(pts, as_zones(specs), steps) - ref).max() <= TOL
        by_b = np.abs(ref[:200] - figure6(carried, specs[:1], steps)).max(axis=1) > 1e-3
        assert by_b.sum() == 0 if steps == 1 else by_b.sum() > 50


def test_chained_line_and_arc_zones_equal_reference(engine):
    # Each zone starts where the previous one ends, with large motions relative to the radii.
    rng = np.random.default_rng(12)
    zones = []
    start = np.zeros(3)
    for j in range(4):
        c = start + rng.normal(size=3) * 0.2
        if j % 2:
            z = Zone(
                c,
                0.5,
                motion="arc",
                pivot=c + [0.0, 1.5, 0.0],
                axis=[0, 0, 1],
                angle=2.0,
                falloff="smoothstep",
            )
        else:
            z = Zone(c, 0.6, rng.normal(size=3) * 1.5)
        zones.append(z)
        start = z.path(1)[-1]
    samples = np.concatenate([z.path(20) for z in zones])
    pts = samples[rng.integers(0, len(samples), 250)] + rng.normal(size=(250, 3)) * 0.4
    for steps in (1, 8, 30):
        ref = reference(pts, zones, steps)
        assert np.abs(engine(pts, zones, steps) - ref).max() <= TOL


def test_returns_new_array_and_keeps_input(engine):
    rng = np.random.default_rng(0)
    pts = box(rng, 50)
    before = pts.copy()
    out = engine(pts, as_zones(random_line_zones(rng, 2)), 4)
    assert out is not pts
    assert np.array_equal(pts, before)
    assert out.dtype == np.float64 and out.shape == pts.shape


def test_no_zones_and_no_points():
    pts = np.arange(12.0).reshape(4, 3)
    assert np.array_equal(warp(pts, [], 3), pts)
    empty = warp(np.zeros((0, 3)), [Zone([0, 0, 0], 1.0, [1, 0, 0])], 3)
    assert empty.shape == (0, 3)


def test_point_order_does_not_matter(engine):
    rng = np.random.default_rng(11)
    zones = random_rich_zones(rng, 3)
    pts = box(rng, 300, half=2.0)
    perm = rng.permutation(len(pts))
    assert np.abs(engine(pts[perm], zones, 6) - engine(pts, zones, 6)[perm]).max() <= TOL


# --------------------------------------------------------------------------------------------
# Locality, boundary, continuity
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("steps", [1, 3, 25])
@pytest.mark.parametrize("seed", range(3))
def test_points_outside_swept_region_never_move(seed, steps, engine):
    rng = np.random.default_rng(seed)
    c0 = rng.uniform(-0.5, 0.5, 3)
    v = rng.normal(size=3)
    r = 0.7
    pts = np.concatenate([box(rng, 3000, half=3.0), c0 + rng.normal(scale=0.5, size=(50, 3))])
    out = engine(pts, [Zone(c0, r, v)], steps)
    far = _segment_distance(pts, c0, c0 + v) >= r
    assert far.sum() > 1000 and (~far).sum() > 20
    assert np.array_equal(out[far], pts[far])  # bitwise
    assert (np.abs(out[~far] - pts[~far]).max(axis=1) > 0).sum() > 5


def test_boundary_points_do_not_move_for_one_step(engine):
    c0 = np.array([1.0, 2.0, 3.0])
    r = 0.5
    offsets = r * np.concatenate([np.eye(3), -np.eye(3)])
    pts = c0 + offsets
    assert np.array_equal(np.linalg.norm(pts - c0, axis=1), np.full(6, r))
    for v in ([1.0, 0.0, 0.0], [0.3, -0.2, 0.9], [0.0, 0.0, -2.0]):
        for falloff in ("linear", "smoothstep", "wendland"):
            out = engine(pts, [Zone(c0, r, v, falloff=falloff)], 1)
            assert np.array_equal(out, pts)


@pytest.mark.parametrize("falloff", ["linear", "smoothstep", "wendland"])
def test_displacement_vanishes_continuously_at_the_boundary(falloff, engine):
    c0 = np.zeros(3)
    r = 1.3
    v = np.array([0.4, -0.7, 0.2])
    direction = np.array([0.36, 0.48, 0.8])
    # Smooth falloffs vanish like eps**2 (smoothstep) or eps**4 (Wendland): stop sooner.
    eps = 10.0 ** -np.arange(1, {"linear": 13, "smoothstep": 7, "wendland": 4}[falloff])
    pts = (r * (1.0 - eps))[:, None] * direction
    disp = np.linalg.norm(engine(pts, [Zone(c0, r, v, falloff=falloff)], 1) - pts, axis=1)
    assert (disp > 0).all()
    assert (np.diff(disp) < 0).all()  # shrinks as d -> R
    expected = np.linalg.norm(v) * falloff_weight(falloff, 1.0 - eps)
    assert np.allclose(disp, expected, rtol=1e-6, atol=1e-15)
    # At 1e-12 (linear) or 1e-6 (smooth) of R from the rim the point barely moves.
    assert disp[-1] < 1e-11
    # From outside nothing moves at all.
    outside = (r * (1.0 + eps))[:, None] * direction
    assert np.array_equal(engine(outside, [Zone(c0, r, v, falloff=falloff)], 1), outside)


def test_one_step_displacement_is_the_paper_formula(engine):
    rng = np.random.default_rng(5)
    c0, r, v = np.array([0.2, -0.1, 0.4]), 0.9, np.array([0.5, 0.25, -0.3])
    pts = c0 + rng.uniform(-1.2, 1.2, (500, 3))
    d = np.linalg.norm(pts - c0, axis=1)
    expected = pts + np.where(d < r, (r - d) / r, 0.0)[:, None] * v
    assert np.abs(engine(pts, [Zone(c0, r, v)], 1) - expected).max() <= TOL
    # The centre moves by the whole translation.
    assert np.abs(engine(c0[None], [Zone(c0, r, v)], 1)[0] - (c0 + v)).max() <= TOL


# --------------------------------------------------------------------------------------------
# Paper Figure 10: points enter and leave the moving zone
# --------------------------------------------------------------------------------------------


def test_figure10_entering_and_leaving_points(engine):
    c0 = np.zeros(3)
    r = 1.0
    v = np.array([2.0, 0.0, 0.0])
    zone = Zone(c0, r, v)
    entering = np.array([[1.5, 0.0, 0.0], [1.2, 0.3, 0.0], [1.4, 0.0, -0.2]])
    leaving = np.array([[-0.5, 0.0, 0.0], [-0.3, 0.5, 0.0], [-0.6, 0.0, 0.3]])
    staying = np.array([[0.0, 0.0, 0.0]])
    pts = np.concatenate([entering, leaving, staying])
    ent, lea, stay = slice(0, 3), slice(3, 6), slice(6, 7)
    assert (np.linalg.norm(entering - c0, axis=1) >= r).all()
    assert (np.linalg.norm(leaving - c0, axis=1) < r).all()

    one = engine(pts, [zone], 1)
    many = engine(pts, [zone], 20)
    move1 = np.linalg.norm(one - pts, axis=1)
    move_n = np.linalg.norm(many - pts, axis=1)
    end = c0 + v

    # N = 1: the entering points were outside at the start of the only step, so they stay.
    assert np.array_equal(one[ent], entering)
    # N > 1: the zone reaches them, they move, and they end inside the final zone.
    assert (move_n[ent] > 0.05).all()
    assert (np.linalg.norm(many[ent] - end, axis=1) < r).all()
    # Points the zone leaves moved a little and end outside the final zone ...
    assert (move_n[lea] > 0).all()
    assert (np.linalg.norm(many[lea] - end, axis=1) >= r).all()
    # ... less than a point that stays inside, which travels with the zone ...
    assert (move_n[lea] < 0.5 * move_n[stay]).all()
    assert np.abs(many[stay][0] - end).max() <= TOL
    # ... and less than the one-shot step pushes them.
    assert (move_n[lea] < move1[lea]).all()


# --------------------------------------------------------------------------------------------
# Several zones
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_zone_order_does_not_matter(seed, engine):
    rng = np.random.default_rng(seed)
    zones = random_rich_zones(rng, 5)
    pts = box(rng, 400, half=2.0)
    weights = [rng.uniform(0, 1, len(pts)) if j % 2 else None for j in range(5)]
    base = engine(pts, zones, 9, weights=weights)
    assert np.abs(base - pts).max() > 0.1
    for _ in range(3):
        perm = rng.permutation(5)
        out = engine(pts, [zones[j] for j in perm], 9, weights=[weights[j] for j in perm])
        assert np.abs(out - base).max() <= TOL


def test_warp_sequential_is_order_dependent():
    # Zone A pushes points into the path of zone B: applying A first lets B carry them too.
    a = Zone([0.0, 0.0, 0.0], 1.0, [2.0, 0.0, 0.0])
    b = Zone([2.0, 0.0, 0.0], 1.0, [0.0, 2.0, 0.0])
    pts = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [2.0, 0.0, 0.0]])
    ab = warp_sequential(pts, [a, b], 1)
    ba = warp_sequential(pts, [b, a], 1)
    assert np.abs(ab - ba).max() > 0.5
    # By hand: A then B moves the origin to (2, 0, 0), then B (centred there) to (2, 2, 0).
    assert np.abs(ab[0] - [2.0, 2.0, 0.0]).max() <= TOL
    # B then A: B does not reach the origin; A then moves it to (2, 0, 0).
    assert np.abs(ba[0] - [2.0, 0.0, 0.0]).max() <= TOL
    # The simultaneous operator is neither, and does not depend on the order.
    sim = warp(pts, [a, b], 1)
    assert np.abs(sim - warp(pts, [b, a], 1)).max() <= TOL
    assert np.abs(sim[0] - [2.0, 0.0, 0.0]).max() <= TOL


@pytest.mark.parametrize("steps", [1, 6])
def test_warp_sequential_equals_warp_for_one_zone(steps):
    rng = np.random.default_rng(2)
    pts = box(rng, 300, half=2.0)
    for zone in random_rich_zones(rng, 4):
        w = rng.uniform(0, 1, len(pts))
        assert np.array_equal(warp_sequential(pts, [zone], steps), warp(pts, [zone], steps))
        assert np.array_equal(
            warp_sequential(pts, [zone], steps, weights=[w]), warp(pts, [zone], steps, weights=[w])
        )


def test_warp_sequential_is_composition_of_single_zone_warps():
    rng = np.random.default_rng(4)
    zones = random_rich_zones(rng, 3)
    pts = box(rng, 200, half=2.0)
    w = [None, rng.uniform(0, 1, len(pts)), None]
    expected = pts
    for z, wz in zip(zones, w, strict=True):
        expected = reference(expected, [z], 4, None if wz is None else [wz])
    assert np.abs(warp_sequential(pts, zones, 4, weights=w) - expected).max() <= TOL


# --------------------------------------------------------------------------------------------
# Warp of space: landmarks = vertices; KD-tree path = brute force
# --------------------------------------------------------------------------------------------


def _sphere_mesh_vertices(n_lat=90, n_lon=120):
    """The vertices of a UV sphere of radius 2 (10 800 of them), a stand-in for a head."""
    th = np.linspace(0.02, np.pi - 0.02, n_lat)
    ph = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    return 2.0 * np.stack(
        [np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1
    ).reshape(-1, 3)


@pytest.mark.parametrize("steps", [1, 8])
def test_landmarks_move_like_mesh_vertices(steps):
    rng = np.random.default_rng(21)
    verts = _sphere_mesh_vertices()
    assert len(verts) > 4096
    tree = cKDTree(verts)
    zones = [
        Zone([2.0, 0.0, 0.0], 0.8, [0.5, 0.4, 0.0]),
        Zone(
            [0.0, 2.0, 0.3],
            0.6,
            falloff="smoothstep",
            motion="arc",
            pivot=[0.0, 0.0, 0.0],
            axis=[1.0, 0.0, 0.0],
            angle=0.4,
        ),
        Zone.ellipsoid(
            [0.0, -1.4, 1.4], [1.0, 0.3, 0.5], falloff="wendland", translation=[0.0, 0.3, 0.3]
        ),
        Zone([1.2, 1.2, 1.0], 0.9, [-0.6, 0.0, 0.6]),
    ]
    w_all = [None, rng.uniform(0, 1, len(verts)), None, (verts[:, 2] > 1.0).astype(float)]
    mesh = warp(verts, zones, steps, weights=w_all, tree=tree)
    assert np.abs(mesh - verts).max() > 0.2
    idx = rng.choice(len(verts), 40, replace=False)
    # Make sure some landmarks are in zones.
    idx = np.unique(
        np.concatenate([idx, np.flatnonzero(np.abs(mesh - verts).max(axis=1) > 0)[::200]])
    )
    w_sub = [None if w is None else w[idx] for w in w_all]
    landmarks = warp(verts[idx], zones, steps, weights=w_sub)
    assert np.abs(landmarks - mesh[idx]).max() <= TOL
    assert (np.abs(landmarks - verts[idx]).max(axis=1) > 0).sum() >= 5
    # One landmark at a time, too.
    for i in idx[:10]:
        one = warp(
            verts[i : i + 1],
            zones,
            steps,
            weights=[None if w is None else w[i : i + 1] for w in w_all],
        )
        assert np.abs(one[0] - mesh[i]).max() <= TOL


@pytest.mark.parametrize("brute", ["dense", "culled"])
@pytest.mark.parametrize("steps", [1, 10])
def test_kdtree_path_equals_brute_force(steps, brute, monkeypatch):
    rng = np.random.default_rng(8)
    pts = box(rng, 20000, half=2.5)
    zones = random_rich_zones(rng, 6)
    weights = [None, rng.uniform(0, 1, len(pts)), None, None, None, None]
    with_tree = warp(pts, zones, steps, weights=weights, tree=cKDTree(pts))
    auto_tree = warp(pts, zones, steps, weights=weights)  # built on demand
    # Chunks below the KD-tree threshold, through the dense kernel or the brute-force cull.
    monkeypatch.setattr(warp_module, "_DENSE_MAX_PAIRS", 10**12 if brute == "dense" else 0)
    chunks = []
    for lo in range(0, len(pts), 3000):
        sl = slice(lo, lo + 3000)
        chunks.append(
            warp(pts[sl], zones, steps, weights=[None if w is None else w[sl] for w in weights])
        )
    brute = np.concatenate(chunks)
    assert np.abs(with_tree - brute).max() <= TOL
    assert np.abs(auto_tree - brute).max() <= TOL
    assert (np.abs(brute - pts).max(axis=1) > 0).sum() > 1000


def test_tree_of_the_wrong_size_is_refused():
    pts = np.zeros((5000, 3))
    with pytest.raises(ValueError, match="spatial index"):
        warp(pts, [Zone([0, 0, 0], 1.0, [1, 0, 0])], 1, tree=cKDTree(pts[:10]))


# --------------------------------------------------------------------------------------------
# Convergence in N
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_converges_as_steps_grow(seed, engine):
    rng = np.random.default_rng(seed)
    zones = as_zones(random_line_zones(rng, 3))
    pts = box(rng, 400, half=2.0)
    w1, w64, w128 = (engine(pts, zones, n) for n in (1, 64, 128))
    coarse = np.abs(w1 - w128).max()
    fine = np.abs(w64 - w128).max()
    assert coarse > 0.1
    assert fine < 0.05 * coarse
    # First order in 1/N: halving the step halves the error, roughly.
    w32 = engine(pts, zones, 32)
    assert np.abs(w32 - w128).max() > 1.5 * fine


# --------------------------------------------------------------------------------------------
# Arc motion
# --------------------------------------------------------------------------------------------


def _arc_zone(**kw):
    base = {
        "center": [10.0, 0.0, 0.0],
        "radius": 1.0,
        "motion": "arc",
        "pivot": [0.0, 0.0, 0.0],
        "axis": [0.0, 0.0, 2.0],
        "angle": 0.5,
        "falloff": "smoothstep",
    }
    base.update(kw)
    return Zone(**base)


def test_arc_centre_point_rotates_by_the_full_angle(engine):
    zone = _arc_zone()
    p = np.array([[10.0, 0.0, 0.0]])
    out = engine(p, [zone], 200)[0]
    # Rotation about z: the distance from the axis and the height are kept.
    assert abs(np.hypot(out[0], out[1]) - 10.0) < 1e-9
    assert abs(out[2]) <= TOL
    assert abs(np.arctan2(out[1], out[0]) - 0.5) < 0.01
    # Also for a negative angle and an axis through another pivot.
    zone = _arc_zone(
        center=[1.0, 12.0, 5.0],
        pivot=[1.0, 2.0, 5.0],
        axis=[1.0, 0.0, 0.0],
        angle=-0.3,
        falloff="wendland",
    )
    out = engine(np.array([[1.0, 12.0, 5.0]]), [zone], 200)[0]
    rel = out - [1.0, 2.0, 5.0]
    assert abs(out[0] - 1.0) <= TOL
    assert abs(np.arctan2(rel[2], rel[1]) - (-0.3)) < 0.01
    # The zone's own centre path is the exact rotation.
    path = zone.path(4)
    assert np.allclose(path[-1], [1.0, 2.0 + 10.0 * np.cos(-0.3), 5.0 + 10.0 * np.sin(-0.3)])


def test_arc_points_outside_never_move(engine):
    # The pivot is off the origin: pivot + (x - pivot) is not always x in floating point (e.g.
    # when x and pivot differ in sign), so a point outside must not be "rotated by zero".
    pivot = np.array([0.3, 0.7, 0.1])
    zone = _arc_zone(center=pivot + [20.0, 0.0, 0.0], pivot=pivot, angle=0.25)
    rng = np.random.default_rng(1)
    pts = rng.uniform([14, -6, -5], [24, 7, 5], (4000, 3))
    local = pts - pivot
    out = engine(pts, [zone], 30)
    # Distance to the centre's arc (angles 0 .. 0.25 on the circle of radius 20 about the axis).
    phi = np.clip(np.arctan2(local[:, 1], local[:, 0]), 0.0, 0.25)
    on_arc = 20.0 * np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)
    far = np.linalg.norm(local - on_arc, axis=1) >= 1.0
    assert far.sum() > 3000 and (~far).sum() > 20
    assert np.array_equal(out[far], pts[far])
    moved = np.abs(out - pts).max(axis=1) > 0
    assert moved.sum() > 10
    # Points move by rotation about the axis: height and distance from the axis are kept.
    rel = out - pivot
    assert np.allclose(
        np.hypot(rel[:, 0], rel[:, 1]), np.hypot(local[:, 0], local[:, 1]), rtol=0, atol=1e-12
    )
    assert np.allclose(out[:, 2], pts[:, 2], rtol=0, atol=1e-14)


def test_arc_boundary_and_continuity(engine):
    zone = _arc_zone(falloff="linear")
    c = zone.center
    boundary = c + np.concatenate([np.eye(3), -np.eye(3)])
    assert np.array_equal(engine(boundary, [zone], 1), boundary)
    eps = 10.0 ** -np.arange(1, 10)
    inside = c + (1.0 - eps)[:, None] * np.array([0.0, 0.6, 0.8])
    disp = np.linalg.norm(engine(inside, [zone], 1) - inside, axis=1)
    assert (np.diff(disp) < 0).all() and disp[-1] < 1e-7


def test_arc_converges_in_n(engine):
    zone = _arc_zone(falloff="linear", radius=2.0)
    rng = np.random.default_rng(3)
    pts = zone.center + rng.uniform(-1.5, 1.5, (300, 3))
    a, b, one = engine(pts, [zone], 200), engine(pts, [zone], 400), engine(pts, [zone], 1)
    assert np.abs(one - b).max() > 0.1
    assert np.abs(a - b).max() < 0.01 * np.abs(one - b).max()


def test_arc_motion_bound_holds(engine):
    rng = np.random.default_rng(9)
    for _ in range(5):
        zone = Zone(
            center=rng.normal(size=3),
            radius=0.8,
            motion="arc",
            pivot=rng.normal(size=3),
            axis=rng.normal(size=3),
            angle=rng.uniform(-2, 2),
        )
        pts = zone.center + rng.uniform(-1, 1, (300, 3))
        out = engine(pts, [zone], 7)
        assert np.linalg.norm(out - pts, axis=1).max() <= zone.motion_bound() + 1e-12


# --------------------------------------------------------------------------------------------
# Falloffs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["linear", "smoothstep", "wendland"])
def test_falloff_endpoints_and_shape(kind):
    s = np.linspace(0.0, 1.0, 1001)
    w = falloff_weight(kind, s)
    assert w[0] == 1.0 and w[-1] == 0.0
    assert (np.diff(w) < 0).all()
    assert ((w >= 0) & (w <= 1)).all()
    assert np.array_equal(falloff_weight(kind, np.array([1.0, 1.5, 10.0])), np.zeros(3))


@pytest.mark.parametrize("kind", ["smoothstep", "wendland"])
def test_smooth_falloffs_have_zero_slope_at_both_ends(kind):
    for h in (1e-3, 1e-4, 1e-5):
        slope0 = (falloff_weight(kind, np.array([h]))[0] - 1.0) / h
        slope1 = (falloff_weight(kind, np.array([1.0 - h]))[0] - 0.0) / h
        assert abs(slope0) < 10 * h and abs(slope1) < 10 * h
    # Interior slope is not zero (the profile is not flat).
    assert falloff_weight(kind, np.array([0.5]))[0] == pytest.approx(
        0.5 if kind == "smoothstep" else 0.1875
    )


def test_linear_falloff_is_the_paper_cone():
    s = np.array([0.0, 0.25, 0.5, 0.9])
    assert np.allclose(falloff_weight("linear", s), 1.0 - s)
    assert (falloff_weight("linear", np.array([1e-4]))[0] - 1.0) / 1e-4 == pytest.approx(-1.0)


def test_unknown_falloff():
    with pytest.raises(ValueError, match="falloff"):
        falloff_weight("cubic", np.zeros(2))


@pytest.mark.parametrize("kind", ["smoothstep", "wendland"])
def test_smooth_falloff_zone_matches_formula(kind, engine):
    c0, r, v = np.zeros(3), 1.0, np.array([0.0, 0.0, 0.8])
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.2, 1.2, (400, 3))
    s = np.linalg.norm(pts, axis=1) / r
    expected = pts + falloff_weight(kind, s)[:, None] * v
    assert np.abs(engine(pts, [Zone(c0, r, v, falloff=kind)], 1) - expected).max() <= TOL
    # Centre moves fully.
    assert np.abs(engine(np.zeros((1, 3)), [Zone(c0, r, v, falloff=kind)], 1)[0] - v).max() <= TOL


# --------------------------------------------------------------------------------------------
# Ellipsoids
# --------------------------------------------------------------------------------------------


def test_ellipsoid_outside_but_inside_bounding_sphere_does_not_move(engine):
    rng = np.random.default_rng(13)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    axes = q.T
    radii = np.array([1.5, 0.4, 0.7])
    c0 = np.array([0.3, -0.2, 0.5])
    zone = Zone.ellipsoid(c0, radii, axes=axes, translation=[0.2, 0.5, -0.1])
    assert zone.radius == 1.5
    pts = c0 + rng.uniform(-1.5, 1.5, (5000, 3))
    local = (pts - c0) @ axes.T / radii
    s = np.linalg.norm(local, axis=1)
    in_sphere = np.linalg.norm(pts - c0, axis=1) < 1.5
    between = in_sphere & (s >= 1.0)
    inside = s < 1.0
    assert between.sum() > 500 and inside.sum() > 100
    out = engine(pts, [zone], 1)
    assert np.array_equal(out[between], pts[between])
    assert (np.abs(out[inside] - pts[inside]).max(axis=1) > 0).all()
    expected = pts + np.clip(1.0 - s, 0.0, None)[:, None] * zone.translation
    assert np.abs(out - expected).max() <= TOL


def test_ellipsoid_boundary_points_do_not_move(engine):
    radii = np.array([2.0, 0.5, 1.0])
    c0 = np.array([1.0, 1.0, 1.0])
    pts = c0 + np.concatenate([np.diag(radii), -np.diag(radii)])
    zone = Zone.ellipsoid(c0, radii, translation=[0.3, 0.3, 0.3])
    assert np.array_equal(engine(pts, [zone], 1), pts)
    eps = 10.0 ** -np.arange(1, 10)
    inside = c0 + (1 - eps)[:, None] * np.array([0.0, 0.5, 0.0])
    disp = np.linalg.norm(engine(inside, [zone], 1) - inside, axis=1)
    assert (np.diff(disp) < 0).all() and disp[-1] < 1e-8


@pytest.mark.parametrize("steps", [1, 9])
def test_round_ellipsoid_equals_sphere(steps, engine):
    rng = np.random.default_rng(17)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    pts = box(rng, 500, half=2.0)
    for kw in (
        {"translation": [0.5, -0.4, 0.3]},
        {"motion": "arc", "pivot": [3.0, 0.0, 0.0], "axis": [0, 1, 1], "angle": 0.7},
        {"translation": [0.0, 1.0, 0.0], "falloff": "wendland"},
    ):
        ell = Zone.ellipsoid([0.1, 0.2, 0.3], [1.1, 1.1, 1.1], axes=q.T, **kw)
        sph = Zone([0.1, 0.2, 0.3], 1.1, **kw)
        a, b = engine(pts, [ell], steps), engine(pts, [sph], steps)
        assert np.abs(a - b).max() <= TOL
        assert np.abs(a - pts).max() > 0.1


def test_ellipsoid_warp_of_space_subset():
    verts = _sphere_mesh_vertices()
    zone = Zone.ellipsoid(
        [0.0, 0.0, 2.0], [1.5, 0.3, 0.6], translation=[0.0, 0.4, 0.2], falloff="smoothstep"
    )
    mesh = warp(verts, [zone], 6, tree=cKDTree(verts))
    moved = np.flatnonzero(np.abs(mesh - verts).max(axis=1) > 0)
    assert len(moved) > 50
    idx = np.concatenate([moved[::10], [0, 1, 2]])
    assert np.abs(warp(verts[idx], [zone], 6) - mesh[idx]).max() <= TOL


# --------------------------------------------------------------------------------------------
# Restriction weights
# --------------------------------------------------------------------------------------------


def test_restriction_weight_zero_never_moves_and_half_halves(engine):
    rng = np.random.default_rng(6)
    zone = Zone([0.0, 0.0, 0.0], 1.0, [0.6, -0.3, 0.2])
    pts = rng.uniform(-0.9, 0.9, (600, 3))
    w = rng.choice([0.0, 0.5, 1.0], len(pts))
    out = engine(pts, [zone], 1, weights=[w])
    full = engine(pts, [zone], 1)
    zero, half, one = w == 0.0, w == 0.5, w == 1.0
    assert np.array_equal(out[zero], pts[zero])
    assert np.abs((out[half] - pts[half]) - 0.5 * (full[half] - pts[half])).max() <= TOL
    assert np.array_equal(out[one], full[one])
    assert np.abs(full[half] - pts[half]).max() > 0.1
    # Weight 0 keeps a point still for any N, even when the zone passes right through it.
    for steps in (3, 20):
        out = engine(pts, [zone], steps, weights=[w])
        assert np.array_equal(out[zero], pts[zero])


def test_restriction_weight_applies_per_zone(engine):
    a = Zone([0.0, 0.0, 0.0], 1.0, [0.0, 1.0, 0.0])
    b = Zone([0.0, 0.0, 0.0], 1.0, [0.0, -1.0, 0.0])
    pts = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])
    # Upper point only moved by a, lower point only by b (an opening mouth).
    w = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    out = engine(pts, [a, b], 10, weights=w)
    assert out[0, 1] > 0.5 and out[1, 1] < -0.5
    assert np.abs(out[0, 1] + out[1, 1]) <= TOL  # symmetric
    # Without the restriction the two zones cancel in a single step.
    assert np.abs(engine(pts, [a, b], 1) - pts).max() <= TOL


# --------------------------------------------------------------------------------------------
# Invalid input
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("radius", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_radius(radius):
    with pytest.raises(ValueError, match="radius R"):
        Zone([0, 0, 0], radius, [1, 0, 0])


@pytest.mark.parametrize("steps", [0, -2, 1.5, True, False, 2.0, "3", None])
def test_bad_step_count(steps):
    with pytest.raises(ValueError, match="step count N"):
        warp(np.zeros((2, 3)), [Zone([0, 0, 0], 1.0, [1, 0, 0])], steps)


def test_numpy_integer_step_count_is_accepted():
    pts = np.zeros((1, 3))
    zone = Zone([0, 0, 0], 1.0, [1, 0, 0])
    assert np.array_equal(warp(pts, [zone], np.int64(4)), warp(pts, [zone], 4))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_zone_vectors(bad):
    with pytest.raises(ValueError, match="centre"):
        Zone([0, bad, 0], 1.0, [1, 0, 0])
    with pytest.raises(ValueError, match="translation v"):
        Zone([0, 0, 0], 1.0, [1, 0, bad])
    with pytest.raises(ValueError, match="pivot"):
        Zone([0, 0, 0], 1.0, motion="arc", pivot=[bad, 0, 0], axis=[0, 0, 1], angle=0.1)
    with pytest.raises(ValueError, match="axis"):
        Zone([0, 0, 0], 1.0, motion="arc", pivot=[0, 0, 0], axis=[0, bad, 1], angle=0.1)
    with pytest.raises(ValueError, match="angle"):
        Zone([0, 0, 0], 1.0, motion="arc", pivot=[0, 0, 0], axis=[0, 0, 1], angle=bad)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_points(bad):
    pts = np.zeros((4, 3))
    pts[2, 1] = bad
    with pytest.raises(ValueError, match=r"points: row 2"):
        warp(pts, [Zone([0, 0, 0], 1.0, [1, 0, 0])], 1)


def test_wrong_shapes():
    zone = Zone([0, 0, 0], 1.0, [1, 0, 0])
    for pts in (np.zeros((4, 2)), np.zeros(3), np.zeros((2, 3, 1)), np.zeros((3, 4))):
        with pytest.raises(ValueError, match="points must be an"):
            warp(pts, [zone], 1)
    with pytest.raises(ValueError, match="centre"):
        Zone([0, 0], 1.0, [1, 0, 0])
    with pytest.raises(ValueError, match="translation v"):
        Zone([0, 0, 0], 1.0, [1, 0, 0, 0])
    with pytest.raises(ValueError, match="Zone"):
        warp(np.zeros((1, 3)), [([0, 0, 0], 1.0, [1, 0, 0])], 1)


def test_bad_restriction_weights():
    zone = Zone([0, 0, 0], 1.0, [1, 0, 0])
    pts = np.zeros((4, 3))
    with pytest.raises(ValueError, match="restriction weights"):
        warp(pts, [zone], 1, weights=[None, None])
    with pytest.raises(ValueError, match="restriction weights"):
        warp_sequential(pts, [zone], 1, weights=[])
    with pytest.raises(ValueError, match="restriction weight 0 must have shape"):
        warp(pts, [zone], 1, weights=[np.ones(3)])
    with pytest.raises(ValueError, match="restriction weight 1 must have shape"):
        warp(pts, [zone, zone], 1, weights=[None, np.ones((4, 1))])
    for bad in (-0.1, 1.1, float("nan"), float("inf")):
        w = np.full(4, 0.5)
        w[1] = bad
        with pytest.raises(ValueError, match=r"restriction weight 0 .*\[0, 1\]"):
            warp(pts, [zone], 1, weights=[w])


def test_bad_zone_options():
    with pytest.raises(ValueError, match="motion"):
        Zone([0, 0, 0], 1.0, motion="spiral")
    with pytest.raises(ValueError, match="falloff"):
        Zone([0, 0, 0], 1.0, falloff="gaussian")
    with pytest.raises(ValueError, match="pivot and an axis"):
        Zone([0, 0, 0], 1.0, motion="arc", axis=[0, 0, 1], angle=0.1)
    with pytest.raises(ValueError, match="axis must not be zero"):
        Zone([0, 0, 0], 1.0, motion="arc", pivot=[1, 0, 0], axis=[0, 0, 0], angle=0.1)
    with pytest.raises(ValueError, match="ellipsoid radii"):
        Zone.ellipsoid([0, 0, 0], [1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="ellipsoid radii"):
        Zone.ellipsoid([0, 0, 0], [1.0, float("nan"), 1.0])
    with pytest.raises(ValueError, match="ellipsoid radii"):
        Zone.ellipsoid([0, 0, 0], [1.0, 1.0])
    with pytest.raises(ValueError, match="orthonormal"):
        Zone.ellipsoid([0, 0, 0], [1.0, 2.0, 1.0], axes=2 * np.eye(3))
    with pytest.raises(ValueError, match="metric"):
        Zone([0, 0, 0], 1.0, metric=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="metric"):
        Zone([0, 0, 0], 1.0, metric=np.eye(2))
    with pytest.raises(ValueError, match="largest semi-axis"):
        Zone([0, 0, 0], 1.0, metric=np.eye(3) / 2.0)


def test_zone_normalises_arc_axis():
    zone = Zone([1, 0, 0], 0.5, motion="arc", pivot=[0, 0, 0], axis=[0, 0, 5], angle=1)
    assert np.array_equal(zone.axis, [0.0, 0.0, 1.0])
    assert zone.motion_bound() == pytest.approx(1.5)


# --------------------------------------------------------------------------------------------
# The dense kernel over a batch of motions (used by the cloning solve)
# --------------------------------------------------------------------------------------------


def test_dense_batch_equals_separate_warps():
    rng = np.random.default_rng(30)
    zones = random_rich_zones(rng, 4)
    near = np.concatenate([z.center + rng.uniform(-0.3, 0.3, (20, 3)) for z in zones])
    pts = np.concatenate([box(rng, 60, half=2.0), near])
    weights = np.stack(
        [rng.uniform(0, 1, len(pts)) if j == 1 else np.ones(len(pts)) for j in range(4)]
    )
    arrays = ZoneArrays.from_zones(zones)
    trans = arrays.translation[0] * rng.uniform(0.2, 2.0, (5, 4, 1))
    angles = arrays.angle[0] * rng.uniform(-1.0, 2.0, (5, 4))
    batch = warp_dense(pts, arrays.with_motion(trans, angles), 7, weights)
    assert batch.shape == (5, len(pts), 3)
    for b in range(5):
        moved = []
        for j, z in enumerate(zones):
            kw = {"center": z.center, "radius": z.radius, "falloff": z.falloff, "metric": z.metric}
            if z.motion == "arc":
                kw.update(motion="arc", pivot=z.pivot, axis=z.axis, angle=angles[b, j])
            else:
                kw["translation"] = trans[b, j]
            moved.append(Zone(**kw))
        one = warp(pts, moved, 7, weights=list(weights), tree=cKDTree(pts))
        assert np.abs(batch[b] - one).max() <= TOL
        assert np.abs(batch[b] - pts).max() > 0.05


def test_dense_kernel_without_zones_or_points():
    arrays = ZoneArrays.from_zones([])
    pts = np.arange(6.0).reshape(2, 3)
    assert np.array_equal(warp_dense(pts, arrays, 3), pts[None])
    arrays = ZoneArrays.from_zones([Zone([0, 0, 0], 1.0, [1, 0, 0])])
    assert warp_dense(np.zeros((0, 3)), arrays, 3).shape == (1, 0, 3)


def test_lazy_weights_give_the_dense_weights_result_and_are_asked_near_the_zone_only():
    """``LazyWeights`` (what apply_expression passes for restricted zones) warp exactly as the
    same weights given whole, and the warp asks for them only at its candidates."""
    from app.deform.warp import GridIndex, LazyWeights, Zone, warp

    rng = np.random.default_rng(7)
    pts = rng.uniform(-1, 1, size=(20000, 3))
    dense = np.clip(0.5 + pts[:, 0], 0, 1)
    asked = []

    def fn(ids):
        asked.append(len(ids))
        return dense[ids]

    zones = [Zone(center=np.zeros(3), radius=0.3, translation=np.array([0.1, 0.05, 0.0]))]
    tree = GridIndex(pts)
    ref = warp(pts, zones, 5, [dense], tree=tree)
    got = warp(pts, zones, 5, [LazyWeights(len(pts), fn)], tree=tree)
    np.testing.assert_array_equal(got, ref)
    assert 0 < sum(asked) < len(pts) // 10
