"""Proposals from picks with the geometric rules, on the shipped models against their
hand-placed landmarks (the figures of docs/landmarking/README.md, with a margin)."""

import time

import numpy as np
import pytest

from app.core.mesh import TriMesh
from app.core.resources import MODELS
from app.io.meshes import read_mesh
from app.model.landmark_rules import OUTLINE_CODES, template_offsets
from app.model.landmarks import LandmarkSet, SurfacePoint, load_landmarks
from app.model.proposals import bundled_template, bundled_template_mesh, propose_from_picks
from tests.conftest import similarity

PICKS = {
    4: ("ex_r", "ex_l", "prn", "sto"),
    6: ("ex_r", "ex_l", "prn", "ch_r", "ch_l", "gn"),
    8: ("ex_r", "ex_l", "prn", "ch_r", "ch_l", "gn", "n", "sn"),
}
#: Mean error per landmark (iod) reached with the rules and the frontal projection
#: (benchmarks/bench_landmarks.py): 0.067 / 0.051 / 0.054 (scan), 0.105 / 0.099 / 0.116
#: (Suzanne), 0.109 / 0.097 / 0.102 (cat). The limit asserted is about 10 % above, and the issue's
#: aim (0.10) for 6 picks; the plain transfer was 0.075 / 0.068 / 0.059 (scan), 0.154 / 0.156 /
#: 0.177 (Suzanne), 0.140 / 0.125 / 0.126 (cat).
LIMITS = {
    ("lee_perry_smith", 4): 0.074,
    ("lee_perry_smith", 6): 0.056,
    ("lee_perry_smith", 8): 0.060,
    ("suzanne", 4): 0.116,
    ("suzanne", 6): 0.100,
    ("suzanne", 8): 0.128,
    ("cat_head", 4): 0.120,
    ("cat_head", 6): 0.100,
    ("cat_head", 8): 0.113,
}


def _model(stem):
    mesh = read_mesh(MODELS / f"{stem}.obj")
    return mesh, load_landmarks(MODELS / f"{stem}.landmarks.json", mesh=mesh)


@pytest.fixture(scope="module")
def models():
    return {s: _model(s) for s in ("base_face", "lee_perry_smith", "suzanne", "cat_head")}


@pytest.fixture(scope="module")
def template(models):
    return models["base_face"][1]


def _errors(mesh, truth, template, codes, **kw):
    picks = LandmarkSet(points={c: truth[c] for c in codes})
    props = propose_from_picks(
        mesh, picks, template, codes=[c for c in truth if c not in picks], **kw
    )
    iod = float(np.linalg.norm(truth["ex_r"].point - truth["ex_l"].point))
    return {
        c: float(np.linalg.norm(p.point.point - truth[c].point)) / iod for c, p in props.items()
    }, props


def test_the_bundled_template_is_recognised(models, template):
    assert bundled_template() == template
    assert bundled_template_mesh(template) is not None
    moved = LandmarkSet(points={c: SurfacePoint(sp.point + 1e-3) for c, sp in template.items()})
    assert bundled_template_mesh(moved) is None  # another landmark set: no mesh guessed


@pytest.mark.parametrize("k", [4, 6, 8])
def test_round_trip_on_the_base_is_exact(models, template, k):
    mesh, truth = models["base_face"]
    err, _ = _errors(mesh, truth, template, PICKS[k])
    assert max(err.values()) < 1e-6


def test_a_rotated_scaled_copy_of_the_base_is_exact(models, template):
    mesh, truth = models["base_face"]
    copy = TriMesh(similarity(mesh.vertices), mesh.faces, "copy")
    moved = {c: similarity(sp.point[None])[0] for c, sp in truth.items()}
    picks = LandmarkSet(
        points={
            c: SurfacePoint(moved[c], truth[c].triangle, truth[c].barycentric) for c in PICKS[6]
        }
    )
    props = propose_from_picks(copy, picks, template)
    iod = float(np.linalg.norm(moved["ex_r"] - moved["ex_l"]))
    assert len(props) == len(truth) - 6
    for c, p in props.items():
        assert np.linalg.norm(p.point.point - moved[c]) / iod < 1e-6, c


@pytest.mark.parametrize("target, k", sorted(LIMITS))
def test_proposal_accuracy_on_the_shipped_targets(models, template, target, k):
    mesh, truth = models[target]
    err, props = _errors(mesh, truth, template, PICKS[k])
    assert len(err) == len(truth) - len(PICKS[k])
    assert np.mean(list(err.values())) <= LIMITS[(target, k)]
    for p in props.values():  # on the surface: triangle and weights agree with the point
        corners = mesh.vertices[mesh.faces[p.point.triangle]]
        np.testing.assert_allclose(p.point.barycentric @ corners, p.point.point, atol=1e-9)
        assert 0.0 < p.confidence <= 1.0


@pytest.mark.parametrize("target", ["lee_perry_smith", "suzanne", "cat_head"])
def test_the_rules_beat_the_plain_transfer(models, template, target):
    mesh, truth = models[target]
    refined, _ = _errors(mesh, truth, template, PICKS[6])
    plain, _ = _errors(mesh, truth, template, PICKS[6], refine=False)
    assert np.mean(list(refined.values())) <= 0.92 * np.mean(list(plain.values()))
    out_r = np.mean([refined[c] for c in OUTLINE_CODES])
    out_p = np.mean([plain[c] for c in OUTLINE_CODES])
    assert out_r <= 0.8 * out_p  # the outline is where the rules act most


def test_individual_rules_on_the_targets(models, template):
    # tragion at the scan's ear, gonion and nasion on the cartoon, eyelids on its eye openings
    scan, scan_truth = models["lee_perry_smith"]
    err, props = _errors(scan, scan_truth, template, PICKS[6])
    assert err["t_r"] < 0.15 and err["t_l"] < 0.15
    monkey, monkey_truth = models["suzanne"]
    err, props = _errors(monkey, monkey_truth, template, PICKS[6])
    assert err["go_r"] < 0.3 and err["go_l"] < 0.3  # the plain transfer: 0.77
    assert err["n"] < 0.06  # 0.22
    for c in ("ps_r", "ps_l", "pi_r", "pi_l"):
        assert err[c] < 0.06, c  # 0.10-0.15
    # the cat's slanted eyes: its lid margins are the arcs' peaks, not the lateral corners
    cat, cat_truth = models["cat_head"]
    err, _ = _errors(cat, cat_truth, template, PICKS[6])
    for c in ("ps_r", "ps_l", "pi_r", "pi_l"):
        assert err[c] < 0.06, c  # the highest point: 0.17-0.18
    # the outline is flagged for review
    assert max(props[c].confidence for c in ("t_r", "go_r", "tr")) <= 0.5


def test_a_template_without_its_mesh_gets_the_plain_transfer(models, template):
    mesh, truth = models["suzanne"]
    other = LandmarkSet(
        points={c: SurfacePoint(sp.point) for c, sp in template.items() if c != "tr"}
    )
    picks = LandmarkSet(points={c: truth[c] for c in PICKS[6]})
    a = propose_from_picks(mesh, picks, other)
    b = propose_from_picks(mesh, picks, other, refine=False)
    assert {c: p.point for c, p in a.items()} == {c: p.point for c, p in b.items()}


def test_template_offsets_are_small_where_a_rule_is_used(models, template):
    mesh, _ = models["base_face"]
    offsets = template_offsets(mesh, {c: sp.point for c, sp in template.items()})
    assert {"t_r", "go_l", "tr", "ps_r", "n", "g"} <= set(offsets)
    # the base face is a mask: its tragion and gonion are on its rim, reproduced exactly
    for c in ("t_r", "t_l", "go_r", "go_l", "tr", "ft_r", "ft_l"):
        assert np.linalg.norm(offsets[c][1]) < 1e-6, c
    for c in ("en_r", "ex_l"):
        assert np.linalg.norm(offsets[c][1]) < 0.02, c  # on the eye opening
    for c in ("ps_r", "ps_l", "pi_r", "pi_l"):
        # the base face's lid margins are at the lids' highest / lowest points, a little along
        # the margin from the arcs' peaks over its slightly slanted eye
        along, off = abs(offsets[c][1][0]), np.linalg.norm(offsets[c][1][1:])
        assert along < 0.06 and off < 0.01, (c, offsets[c][1])


def test_proposals_stay_fast(models, template):
    mesh, truth = models["lee_perry_smith"]
    picks = LandmarkSet(points={c: truth[c] for c in PICKS[6]})
    propose_from_picks(mesh, picks, template)  # caches (normals, openings, template offsets)
    t0 = time.perf_counter()
    propose_from_picks(mesh, picks, template)
    assert time.perf_counter() - t0 < 1.0  # ~0.05 s measured; generous for a loaded machine


def test_trichion_by_norm_on_the_scan_and_on_a_mask(models):
    from app.model.landmark_rules import FOREHEAD_HEIGHT, frame_of, trichion_by_norm

    for stem, limit in (("lee_perry_smith", 0.1), ("base_face", 0.01)):
        mesh, truth = models[stem]
        pts = {c: truth[c].point for c in truth}
        frame = frame_of(pts)
        tr = trichion_by_norm(mesh, frame, pts["n"])
        assert tr is not None
        err = np.linalg.norm(tr - pts["tr"]) / frame.scale
        assert err <= limit, (stem, err)
        gap = np.linalg.norm(tr - pts["n"]) / frame.scale
        if stem == "lee_perry_smith":  # a whole head: at the norm's distance from the nasion
            assert abs(gap - FOREHEAD_HEIGHT) <= 0.03
        else:  # the mask ends at its forehead: the top of its profile, its own tr
            assert gap < FOREHEAD_HEIGHT - 0.1
    # Nothing above the nasion (the plane misses the mesh): no answer rather than a guess.
    mesh, truth = models["lee_perry_smith"]
    pts = {c: truth[c].point for c in truth}
    frame = frame_of(pts)
    far = type(frame)(frame.origin + 100 * frame.scale * frame.axes[0], frame.axes, frame.scale)
    assert trichion_by_norm(mesh, far, pts["n"]) is None


def _profile_strip(xs, zs):
    """A strip of triangles over the profile z(x), extruded along y in [-1, 1]."""
    xs, zs = np.asarray(xs, float), np.asarray(zs, float)
    verts = np.array([(x, y, z) for x, z in zip(xs, zs, strict=True) for y in (-1.0, 1.0)])
    faces = []
    for i in range(len(xs) - 1):
        a, b, c, d = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
        faces += [(a, c, b), (b, c, d)]
    return TriMesh(verts, np.array(faces), "strip")


def test_from_the_front_moves_far_points_along_the_depth_axis():
    from app.deform.frame import FaceFrame
    from app.model.landmark_rules import FRONTAL_GAP, from_the_front

    def on_slope(q, slope):  # closest point of the line z = -slope * x (x, z in the plane y)
        d = np.array([1.0, 0.0, -slope]) / np.hypot(1.0, slope)
        return (q @ d) * d

    frame = FaceFrame(np.zeros(3), np.eye(3), 1.0)  # depth axis +z, 1 iod = 1
    xs = np.linspace(0.0, 1.0, 21)
    # A front (z = 0 for x < 0) and a side curving back at 1.5 : 1 (a cat's head beside the eye)
    mesh = _profile_strip(np.r_[-1.0, xs], np.r_[0.0, -1.5 * xs])
    q = np.array(
        [
            [0.2, 0.0, -0.2],  # in front of the side, 0.055 from it: moved along z
            [-0.5, 0.0, 0.02],  # near the front: keeps its closest point
            [0.2, 0.0, 0.6],
        ]
    )  # far in front: the crossing is beyond the reach
    closest = np.array([on_slope(q[0], 1.5), [-0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert np.linalg.norm(closest[0] - q[0]) > FRONTAL_GAP
    out = from_the_front(mesh, frame, q, closest)
    np.testing.assert_allclose(out[0], [0.2, 0.0, -0.3], atol=1e-9)
    np.testing.assert_allclose(out[1:], closest[1:])
    # A steeper side (3 : 1): the crossing is more than twice as far as the surface (a ray
    # grazing a slope that steep is no better guide): the closest point stands.
    steep = _profile_strip(np.r_[-1.0, xs], np.r_[0.0, -3.0 * xs])
    q = np.array([[0.08, 0.0, -0.1]])
    near = on_slope(q[0], 3.0)[None]
    assert np.linalg.norm(near - q) > FRONTAL_GAP
    np.testing.assert_allclose(from_the_front(steep, frame, q, near), near)


def test_the_frontal_projection_puts_the_cats_brow_ends_back(models):
    import app.model.landmark_rules as refine

    mesh, truth = models["cat_head"]
    template = bundled_template()
    err_on, _ = _errors(mesh, truth, template, PICKS[6])
    old = refine.FRONTAL_GAP
    try:
        refine.FRONTAL_GAP = np.inf  # closest points only
        err_off, _ = _errors(mesh, truth, template, PICKS[6])
    finally:
        refine.FRONTAL_GAP = old
    for c in ("brl_r", "brl_l", "al_r", "al_l"):
        assert err_on[c] < err_off[c] - 0.04, (c, err_on[c], err_off[c])
    assert np.mean(list(err_on.values())) < np.mean(list(err_off.values()))
