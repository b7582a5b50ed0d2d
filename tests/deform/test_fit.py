"""Fitting zones to example deformations (app.deform.fit).

The kernel with derivatives is checked against the method's operator (``app.deform.warp.warp``,
itself tested against the paper's Figure 6 loop) and against finite differences of it; the
fits are checked on examples made by known zones, where the answer is known.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.deform import fit as cap
from app.deform.fit.rounds import _with_partners
from app.deform.warp import Zone, warp


def random_zones(rng, n_points=300):
    """Points and a mixed set of zones: spheres, ellipsoids, arcs, three falloffs."""
    x = rng.normal(size=(n_points, 3)) * 1.5
    axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    zs = cap.ZoneSet(
        centre=rng.normal(size=(5, 3)),
        radius=np.array([1.5, 2.0, 1.2, 2.5, 1.8]),
        shape=np.stack(
            [
                np.eye(3),
                np.diag([1, 1 / 0.6, 1 / 0.8]) @ axes,
                np.eye(3),
                np.diag([1 / 0.7, 1, 2]),
                np.eye(3),
            ]
        ),
        falloff=np.array([0, 1, 2, 1, 0]),
        is_arc=np.array([False, False, True, True, False]),
        pivot=rng.normal(size=(5, 3)),
        axis=rng.normal(size=(5, 3)),
    )
    p = np.zeros((5, cap.PARAM_SLOTS))
    p[:, 0:3] = rng.normal(size=(5, 3)) * 0.5
    p[2, :3] = [0.6, 0.3, -0.2]  # arc: angle, pivot shift
    p[3, :3] = [-0.4, 0.1, 0.25]
    p[:, cap.RHO] = rng.normal(size=5) * 0.1
    p[:, 4:7] = rng.normal(size=(5, 3)) * 0.2
    w = rng.uniform(0.3, 1.0, size=(5, n_points))
    w[1, :100] = 0.0  # a restriction that forbids some points outright
    return x, zs, p, w


@pytest.mark.parametrize("steps", [1, 7])
def test_kernel_equals_the_warp(steps):
    rng = np.random.default_rng(1)
    x, zs, p, w = random_zones(rng)
    y, _ = cap.warp_jacobian(x, zs, p, steps, w)
    ref = warp(x, zs.zones(p), steps, list(w))
    assert (np.abs(ref - x).max(axis=1) > 0).sum() > 100  # the test moves many points
    np.testing.assert_allclose(y, ref, atol=1e-12)
    y2, _ = cap.warp_jacobian(x, zs, p, steps, w, jacobian=False)
    np.testing.assert_allclose(y2, ref, atol=1e-12)


@pytest.mark.parametrize("steps", [1, 6])
def test_jacobian_matches_finite_differences(steps):
    rng = np.random.default_rng(2)
    x, zs, p, w = random_zones(rng, 200)
    _, jac = cap.warp_jacobian(x, zs, p, steps, w)
    J = jac.matrix().toarray()
    h = 1e-6
    for j in range(len(zs)):
        for k in range(cap.PARAM_SLOTS):
            pp, pm = p.copy(), p.copy()
            pp[j, k] += h
            pm[j, k] -= h
            fd = (
                warp(x, zs.zones(pp), steps, list(w)) - warp(x, zs.zones(pm), steps, list(w))
            ).ravel() / (2 * h)
            col = J[:, j * cap.PARAM_SLOTS + k]
            scale = max(np.abs(fd).max(), 1e-6)
            assert np.abs(fd - col).max() <= 1e-5 * scale, (j, k)


def test_interacting_pairs_are_exactly_the_pairs_that_meet():
    """Every (point, zone) pair inside at some step is found, and no other."""
    rng = np.random.default_rng(3)
    x, zs, p, w = random_zones(rng)
    steps = 5
    _, pp, pz = cap.interacting_pairs(x, zs, p, steps, w, guess=1e-3)  # forces a retry
    found = set(zip(pp.tolist(), pz.tolist(), strict=True))
    zones = zs.zones(p)
    truth = set()
    for k in range(steps):
        y = positions_after(x, zones, steps, w, k)
        for j, z in enumerate(zones):
            d = y - z.path(steps)[k]
            s = (
                np.linalg.norm(d @ z.metric.T, axis=1)
                if z.metric is not None
                else np.linalg.norm(d, axis=1) / z.radius
            )
            truth |= {(int(i), j) for i in np.flatnonzero((s < 1) & (w[j] > 0))}
    assert found == truth


def positions_after(x, zones, steps, w, k):
    """Positions after the first ``k`` of ``steps`` steps: the same zones, a k/N motion."""
    if k == 0:
        return x.copy()
    part = []
    for z in zones:
        same = dict(center=z.center, radius=z.radius, falloff=z.falloff, metric=z.metric)
        if z.motion == "line":
            part.append(Zone(**same, translation=z.translation * k / steps))
        else:
            part.append(
                Zone(**same, motion="arc", pivot=z.pivot, axis=z.axis, angle=z.angle * k / steps)
            )
    return warp(x, part, k, list(w))


def test_zoneset_checks_its_input():
    good = dict(
        centre=np.zeros((1, 3)),
        radius=np.ones(1),
        shape=np.eye(3)[None],
        falloff=np.zeros(1, int),
        is_arc=np.zeros(1, bool),
        pivot=np.zeros((1, 3)),
        axis=np.zeros((1, 3)),
    )
    cap.ZoneSet(**good)
    with pytest.raises(ValueError, match="radii"):
        cap.ZoneSet(**dict(good, radius=np.zeros(1)))
    with pytest.raises(ValueError, match="singular value"):
        cap.ZoneSet(**dict(good, shape=0.5 * np.eye(3)[None]))
    with pytest.raises(ValueError, match="axis"):
        cap.ZoneSet(**dict(good, is_arc=np.ones(1, bool)))
    with pytest.raises(ValueError, match="shape"):
        cap.ZoneSet(**dict(good, centre=np.zeros((2, 3))))
    with pytest.raises(ValueError, match="parameters"):
        cap.warp_jacobian(np.zeros((3, 3)), cap.ZoneSet(**good), np.zeros((1, 6)), 3)
    with pytest.raises(ValueError, match="step count"):
        cap.warp_jacobian(np.zeros((3, 3)), cap.ZoneSet(**good), np.zeros((1, 7)), 0)


def grid_points(n=14, extent=2.0):
    g = np.linspace(-extent, extent, n)
    xx, yy = np.meshgrid(g, g)
    return np.c_[xx.ravel(), yy.ravel(), 0.3 * np.sin(xx.ravel())]


def candidate_grid():
    """Candidates on a grid, line zones of two radii plus one arc about the x axis."""
    c = np.array([[a, b, 0.0] for a in (-1.5, -0.5, 0.5, 1.5) for b in (-1.5, -0.5, 0.5, 1.5)])
    zones = [Zone(center=p, radius=r, falloff="smoothstep") for p in c for r in (0.9, 1.6)]
    zones.append(
        Zone(
            center=(0, -1.0, 0),
            radius=1.5,
            motion="arc",
            pivot=(0, 1.5, -1.0),
            axis=(1, 0, 0),
            falloff="smoothstep",
        )
    )
    return cap.ZoneSet.from_zones(zones)


def test_selection_finds_the_zones_that_made_the_example():
    x = grid_points()
    cands = candidate_grid()
    truth = [5, 18, len(cands) - 1]  # two line zones and the arc
    p = np.zeros((3, cap.PARAM_SLOTS))
    p[0, :3] = [0.02, 0.03, 0.0]
    p[1, :3] = [0.0, -0.02, 0.03]
    p[2, cap.ANGLE] = 0.02
    y, _ = cap.warp_jacobian(x, cands.subset(truth), p, 4)
    sel = cap.select_zones(x, y - x, cands, max_zones=6, min_gain=1e-4)
    assert set(truth) <= set(sel.chosen.tolist())
    assert sel.explained[-1] > 0.98


def test_fit_recovers_large_motions_at_the_playback_step_count():
    """Non-linear: large moves drag points (N = 8); the fit must reproduce them exactly."""
    x = grid_points(16)
    cands = candidate_grid()
    idx = [5, 22, len(cands) - 1]
    truth = np.zeros((3, cap.PARAM_SLOTS))
    truth[0, :3] = [0.4, 0.5, 0.1]
    truth[1, :3] = [-0.3, 0.2, 0.5]
    truth[2, cap.ANGLE] = 0.35
    truth[0, cap.RHO] = 0.2
    zs = cands.subset(idx)
    y, _ = cap.warp_jacobian(x, zs, truth, 8)
    start = truth.copy()
    start[:, :3] *= 0.5
    start[:, cap.RHO] = 0.0
    res = cap.fit_zones(x, y, zs, 8, start, options=cap.FitOptions(max_iterations=80, reg=0.0))
    assert res.share > 0.995
    # the answer is the operator's: reproducing the example at N = 8 ...
    ref = warp(x, zs.zones(res.params), 8)
    np.testing.assert_allclose(res.warped, ref, atol=1e-10)
    # ... which N = 1 would not: moving zones drag points along their path
    one = warp(x, zs.zones(res.params), 1)
    assert np.linalg.norm(one - y) > 10 * np.linalg.norm(ref - y)


def test_fit_expression_rounds_and_progress():
    x = grid_points(16)
    cands = candidate_grid()
    idx = [3, 12, 25]
    p = np.zeros((3, cap.PARAM_SLOTS))
    p[:, :3] = [[0.2, 0.1, 0.0], [0.0, 0.3, 0.1], [-0.2, 0.0, 0.2]]
    y, _ = cap.warp_jacobian(x, cands.subset(idx), p, 6)
    calls = []
    res = cap.fit_expression(
        x, y - x, cands, 6, max_zones=8, evaluations=60, progress=lambda k, n: calls.append((k, n))
    )
    assert res.share > 0.97
    assert len(res.chosen) <= 8 and len(set(res.chosen.tolist())) == len(res.chosen)
    assert calls and all(n == 60 for _, n in calls) and calls[-1][0] <= 60
    with pytest.raises(cap.FitStopped):
        cap.fit_expression(
            x,
            y - x,
            cands,
            6,
            max_zones=8,
            evaluations=60,
            progress=lambda k, n: False if k > 3 else None,
        )


def test_fit_expression_takes_proposed_zones():
    """A zone no candidate matches is found through ``propose`` (centred on the residual)."""
    x = grid_points(16)
    cands = candidate_grid().subset([0, 1])  # far from where the example moves
    z = cap.ZoneSet.from_zones([Zone(center=(1.0, 1.0, 0.2), radius=0.8, falloff="smoothstep")])
    p = np.zeros((1, cap.PARAM_SLOTS))
    p[0, :3] = [0.0, 0.0, 0.1]
    y, _ = cap.warp_jacobian(x, z, p, 4)
    asked = []

    def propose(view, residual):
        asked.append(residual.copy())
        peak = x[view][np.argmax(np.linalg.norm(residual, axis=1))]
        return cap.ZoneSet.from_zones([Zone(center=peak, radius=0.8, falloff="smoothstep")]), None

    res = cap.fit_expression(
        x,
        y - x,
        cands,
        4,
        max_zones=4,
        first_round=1,
        per_round=1,
        evaluations=60,
        propose=propose,
        min_gain=1e-4,
    )
    assert asked
    assert (res.chosen >= 2).any()
    assert res.share > 0.95


def test_quality_measures():
    x0 = np.zeros((4, 3))
    ex = np.array([[1.0, 0, 0], [0, 0, 0], [0, 2.0, 0], [0, 0, 0]])
    q = cap.quality(x0, ex, ex, unit=2.0)
    assert q.share == 1.0 and q.max_error == 0.0 and q.moving == 2
    q = cap.quality(x0, ex, x0, unit=2.0)
    assert q.share == pytest.approx(0.0)
    assert q.max_error == pytest.approx(1.0)  # 2 / unit
    assert q.mean_error == pytest.approx(3.0 / 2 / 4)
    half = x0 + 0.5 * ex
    assert cap.quality(x0, ex, half).share == pytest.approx(0.5)
    with pytest.raises(ValueError):
        cap.quality(x0, ex, ex, unit=0.0)
    with pytest.raises(ValueError):
        cap.quality(x0, ex[:3], ex)


# ------------------------------------------------------------------------------------------
# Mirror ties
# ------------------------------------------------------------------------------------------


def _reflection(n):
    n = np.asarray(n, float) / np.linalg.norm(n)
    return np.eye(3) - 2.0 * np.outer(n, n)


def _mirrored_set(zs: cap.ZoneSet, m: np.ndarray, flip_axes: np.ndarray) -> cap.ZoneSet:
    """The mirror image of every zone (plane through the origin); arc axes reflected, and
    turned round where ``flip_axes``."""
    axis = zs.axis @ m.T * np.where(flip_axes, -1.0, 1.0)[:, None]
    return cap.ZoneSet(
        zs.centre @ m.T,
        zs.radius,
        zs.shape @ m,
        zs.falloff,
        zs.is_arc,
        zs.pivot @ m.T,
        np.where(zs.is_arc[:, None], axis, zs.axis),
    )


@pytest.mark.parametrize("flip", [False, True])
def test_mirror_map_gives_the_mirror_image_of_the_warp(flip):
    """Warping the reflected points with the reflected zones and the mapped parameters is the
    reflection of the warp, for lines and arcs (either sense of the axis), radius scales,
    centre offsets and pivot shifts: what a tie assumes."""
    rng = np.random.default_rng(3)
    x, zs, p, w = random_zones(rng)
    m = _reflection(rng.normal(size=3))
    mz = _mirrored_set(zs, m, np.full(len(zs), flip))
    both = cap.ZoneSet.concat([zs, mz])
    n = len(zs)
    q = np.array([cap.mirror_map(both, i, n + i, m) @ p[i] for i in range(n)])
    y, _ = cap.warp_jacobian(x, zs, p, 5)
    ym, _ = cap.warp_jacobian(x @ m.T, mz, q, 5)
    np.testing.assert_allclose(ym, y @ m.T, atol=1e-10)
    # a reflection is its own inverse
    for i in range(n):
        back = cap.mirror_map(both, n + i, i, m) @ cap.mirror_map(both, i, n + i, m)
        np.testing.assert_allclose(back, np.eye(cap.PARAM_SLOTS), atol=1e-12)


def symmetric_points(n=16, extent=2.0):
    g = np.linspace(-extent, extent, n)
    xx, yy = np.meshgrid(g, g)
    return np.c_[xx.ravel(), yy.ravel(), 0.3 * np.cos(xx.ravel())]


def grid_symmetry(cands: cap.ZoneSet) -> cap.Symmetry:
    """Partners of :func:`candidate_grid` under x -> -x (the arc sits on the midline)."""
    partner = np.arange(len(cands))
    for k in range(len(cands) - 1):
        ia, rest = divmod(k, 8)
        partner[k] = (3 - ia) * 8 + rest
    return cap.Symmetry(partner, _reflection([1.0, 0.0, 0.0]))


def test_symmetry_checks_and_partners():
    cands = candidate_grid()
    sym = grid_symmetry(cands)
    picked, start, own = _with_partners(
        sym, np.array([0, 1]), np.ones((2, cap.PARAM_SLOTS)), np.zeros(0, np.int64), 10
    )
    assert picked.tolist() == [0, 1, 24, 25] and own == 2 and not start[2:].any()
    assert sym.groups(np.array([0, 24, len(cands) - 1])) == [[0, 1], [2]]
    with pytest.raises(ValueError, match="mutual"):
        cap.Symmetry(np.r_[1, 2, 0], np.eye(3))
    with pytest.raises(ValueError, match="outside"):
        cap.Symmetry(np.r_[0, 5], np.eye(3))


def test_tied_fit_is_the_mirror_image_of_itself():
    """A symmetric example made by a zone pair and a midline arc: the tied fit chooses
    partners together and its parameters are exact mirror images; the midline arc keeps
    its symmetric motion."""
    x = symmetric_points()
    cands = candidate_grid()
    sym = grid_symmetry(cands)
    i, j, arc = 5, sym.partner[5], len(cands) - 1
    m = sym.mirror
    truth = np.zeros((3, cap.PARAM_SLOTS))
    truth[0, :3] = [0.15, 0.2, 0.1]
    truth[1] = cap.mirror_map(cands, i, j, m) @ truth[0]
    truth[2, cap.ANGLE] = 0.2
    y, _ = cap.warp_jacobian(x, cands.subset([i, j, arc]), truth, 6)
    res = cap.fit_expression(x, y - x, cands, 6, max_zones=10, evaluations=80, symmetry=sym)
    chosen = res.chosen.tolist()
    assert res.share > 0.97
    assert len(chosen) <= 10
    # partners come along only while they fit in the room left
    small = cap.fit_expression(x, y - x, cands, 6, max_zones=3, evaluations=40, symmetry=sym)
    assert len(small.chosen) <= 3
    assert all(int(sym.partner[c]) in small.chosen for c in small.chosen)
    for k, c in enumerate(chosen):
        partner = int(sym.partner[c])
        assert partner in chosen  # pairs come together
        if partner != c:
            np.testing.assert_allclose(
                res.params[chosen.index(partner)],
                cap.mirror_map(cands, c, partner, m) @ res.params[k],
                atol=1e-9,
            )
        elif not cands.is_arc[c]:
            assert abs(res.params[k, 0]) < 1e-9 and abs(res.params[k, 4]) < 1e-9
    # so the warp is its own mirror image
    zs = cands.subset(res.chosen)
    yw, _ = cap.warp_jacobian(x, zs, res.params, 6)
    mirror_of = np.array([np.argmin(np.linalg.norm(x - p @ m.T, axis=1)) for p in x])
    np.testing.assert_allclose(yw[mirror_of], yw @ m.T, atol=1e-8)


def test_tie_holds_in_fit_zones_from_a_lopsided_start():
    x = symmetric_points()
    cands = candidate_grid()
    sym = grid_symmetry(cands)
    idx = [5, int(sym.partner[5])]
    zs = cands.subset(idx)
    truth = np.zeros((2, cap.PARAM_SLOTS))
    truth[0, :3] = [0.1, 0.25, 0.0]
    truth[1] = cap.mirror_map(cands, idx[0], idx[1], sym.mirror) @ truth[0]
    y, _ = cap.warp_jacobian(x, zs, truth, 4)
    start = np.zeros((2, cap.PARAM_SLOTS))
    start[0, :3] = [0.3, 0.0, 0.0]  # one side only
    tie = sym.tie(cands, idx)
    res = cap.fit_zones(x, y, zs, 4, start, options=cap.FitOptions(max_iterations=40), tie=tie)
    assert res.share > 0.99
    np.testing.assert_allclose(res.params[1], tie[1][1] @ res.params[0], atol=1e-9)
