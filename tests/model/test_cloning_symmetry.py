"""The cloning solve does not treat the zones of one expression as independent
(docs/DESIGN-DECISIONS.md, "Scales of many zones"): mirror partners, overlapping zones, and
the soft L1 loss on the measures."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, asdict, replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from app.core.mesh import TriMesh
from app.model.cloning import (
    DEFAULT_OPTIONS,
    CloneOptions,
    NeutralValues,
    asymmetry,
    clone_expression,
    is_symmetric,
    measure_mirrors,
    record_library,
    target_asymmetry,
)
from app.model.cloning.clone import _Solve
from app.model.library import load_library
from app.model.rules import Expression, Scaled

from ..conftest import landmark_points, make_character

ROOT = Path(__file__).resolve().parents[2]


def _target(face_mesh, f, name="target"):
    pts = {c: f(p[None])[0] for c, p in landmark_points(face_mesh).items()}
    return make_character(TriMesh(f(face_mesh.vertices), face_mesh.faces, name), pts, name)


def _symmetric(v):
    """A wider, shorter, deeper face: other proportions, still mirror-symmetric."""
    return np.asarray(v) * [1.12, 0.93, 1.05]


def _lopsided(v):
    """The left half (x > 0) wider and taller than the right, blending in smoothly from the
    midline: an asymmetric target, like a scan."""
    v = np.asarray(v)
    w = np.clip(v[:, 0] / 3.0, 0.0, 1.0)
    return v * np.stack([1.0 + 0.25 * w, 0.93 * (1.0 + 0.1 * w), np.full(len(v), 1.05)], axis=1)


@pytest.fixture()
def recorded(base, small_library):
    lib, _ = record_library(small_library, base)
    return lib


# The solve before the change: every zone's scale free.
OLD_SOLVE = CloneOptions(mirror_tie=False, mirror_weight=0.0, smooth_weight=0.0, robust_scale=0.0)


def _mirror_index(face_mesh):
    v = face_mesh.vertices
    dist, idx = cKDTree(v).query(v * [-1.0, 1.0, 1.0])
    assert dist.max() < 1e-9  # the canonical face is mirror-symmetric about x = 0
    return idx


def test_measure_mirrors_pair_the_sides(small_library):
    # corner_path_r and brow_height_r have no left partner in this library; mouth_width is
    # its own mirror image.
    assert measure_mirrors(small_library) == {
        "corner_height_r": "corner_height_l",
        "corner_height_l": "corner_height_r",
    }


def test_symmetry_of_an_expression_and_of_a_target(base, recorded, face_mesh):
    assert is_symmetric(recorded.expression("smile"), recorded)
    one_sided = Expression("corner_up_r", (recorded.expression("smile").zones[0],), 8)
    lib, _ = record_library(recorded.with_expression(one_sided), base)
    assert asymmetry(lib.expression("corner_up_r"), lib) > 5  # tolerances
    assert not is_symmetric(lib.expression("corner_up_r"), lib)
    assert target_asymmetry(NeutralValues(_target(face_mesh, _symmetric), lib), lib) < 1e-6
    assert target_asymmetry(NeutralValues(_target(face_mesh, _lopsided), lib), lib) > 1


def test_mirror_partners_are_the_two_corners(recorded, face_mesh):
    target = _target(face_mesh, _symmetric)
    sv = _Solve(recorded.expression("smile"), target, recorded)
    assert sv.partner == [1, 0]
    assert sv.n_params == 3  # one shared scale, one pair of (mirrored) tilts
    assert _Solve(recorded.expression("jaw_open"), target, recorded).partner == [None]


def test_symmetric_expression_on_symmetric_target_stays_symmetric(recorded, face_mesh):
    """The library measures the right mouth corner more than the left (corner_path_r has no
    left partner): a solve with a free scale per zone fits the right corner to it and leaves
    the left one, so a symmetric smile comes out lopsided on a symmetric face."""
    target = _target(face_mesh, _symmetric)
    mirror = _mirror_index(face_mesh)
    expr = recorded.expression("smile")

    def lopsidedness(res):
        d = res.vertices - target.mesh.vertices
        return np.abs(d - d[mirror] * [-1.0, 1.0, 1.0]).max() / np.abs(d).max()

    res = clone_expression(expr, recorded, target)
    (s_r, t_r), (s_l, t_l) = res.params
    assert s_r == s_l
    assert lopsidedness(res) < 1e-9
    by = {r.measure: r for r in res.residuals}
    assert by["corner_height_r"].achieved == pytest.approx(by["corner_height_l"].achieved, abs=1e-9)
    res_old = clone_expression(expr, recorded, target, options=OLD_SOLVE)
    assert abs(res_old.params[0][0] - res_old.params[1][0]) > 1e-3
    assert lopsidedness(res_old) > 1e-3


def test_asymmetric_target_keeps_a_scale_per_side(recorded, face_mesh):
    """On a lopsided face each corner needs its own amount to reach the same proportions."""
    target = _target(face_mesh, _lopsided)
    expr = recorded.expression("smile")
    res = clone_expression(expr, recorded, target)
    assert res.params[0][0] != res.params[1][0]

    def cost(r):
        return sum((x.error / x.tolerance) ** 2 for x in r.residuals if x.role == "reached")

    tied = clone_expression(
        expr, recorded, target, options=CloneOptions(tie_target_within=float("inf"))
    )
    assert tied.params[0][0] == tied.params[1][0]
    assert cost(res) < cost(tied)


# The module constants the solve read before CloneOptions, and what they gave for the smile on
# the lopsided target (printed at that commit): the defaults must reproduce both.
FORMER_CONSTANTS = {
    "held_weight": 0.3,
    "salient_change": 10.0,
    "scale_bounds": (0.0, 4.0),
    "tilt_bound": 1.0,
    "pull_weight": 0.05,
    "smooth_weight": 2.0,
    "mirror_weight": 1.0,
    "near_symmetric": 5.0,
    "mirror_tie": True,
    "tie_within": 1.0,
    "tie_target_within": 1.0,
    "mirror_match": 0.25,
    "mirror_radius_ratio": 1.5,
    "mirror_direction": 0.2,
    "robust_scale": 2.0,
}
FORMER_SMILE_ON_LOPSIDED = [
    (0.931428187208549, -0.13338072269256046, -0.2524830258585669),
    (0.92330530622325, -0.028159973166769083, 0.14784487942302849),
]


def test_default_options_reproduce_the_former_solve_and_others_change_it(recorded, face_mesh):
    from app.jobs import clone_to_target

    placement = {
        "placement": "landmark_map",
        "map_smoothing": 1.0,
        "map_spline": True,
        "map_within": 0.15,
    }
    surface = {"squeeze_floor": 0.62, "separate_sheets": True, "untangle": True}
    assert asdict(CloneOptions()) == {**FORMER_CONSTANTS, **placement, **surface}
    assert DEFAULT_OPTIONS == CloneOptions()
    with pytest.raises(FrozenInstanceError):
        DEFAULT_OPTIONS.pull_weight = 0.0
    target = _target(face_mesh, _lopsided)
    expr = recorded.expression("smile")
    former = clone_expression(
        expr,
        recorded,
        target,
        options=CloneOptions(placement="rules", squeeze_floor=0.0, separate_sheets=False),
    )
    np.testing.assert_allclose(
        [(s, *t) for s, t in former.params], FORMER_SMILE_ON_LOPSIDED, rtol=1e-9, atol=1e-12
    )
    res = clone_expression(expr, recorded, target)
    same = clone_expression(expr, recorded, target, options=CloneOptions())
    assert same.params == res.params
    np.testing.assert_array_equal(same.vertices, res.vertices)
    for options in (
        CloneOptions(pull_weight=1.0),
        CloneOptions(scale_bounds=(0.95, 4.0)),
        CloneOptions(robust_scale=0.0),
        CloneOptions(placement="rules"),
        CloneOptions(map_spline=False),
        OLD_SOLVE,
    ):
        other = clone_expression(expr, recorded, target, options=options)
        assert other.params != res.params, options
        assert not np.array_equal(other.vertices, res.vertices), options
    # The jobs pass them down too.
    bounded = CloneOptions(scale_bounds=(0.95, 4.0))
    job = clone_to_target(recorded, target, ["smile"], options=bounded).clones[0]
    assert job.params == clone_expression(expr, recorded, target, options=bounded).params
    assert job.params != res.params


def _doubled_zones(recorded, base):
    """A smile of two coinciding zones per corner, one with six times the other's amount,
    recorded on the base, then given half its amounts: the measures ask for twice the rules'
    motion, and only say how much the two zones of a corner move together."""
    smile = recorded.expression("smile")
    zones = []
    for z in smile.zones:
        zones += [
            replace(z, solve_direction=False, amount=Scaled(0.06, "mouth_width")),
            replace(z, id=z.id + "_b", solve_direction=False, amount=Scaled(0.01, "mouth_width")),
        ]
    lib, _ = record_library(recorded.with_expression(Expression("smile2", tuple(zones), 8)), base)
    rec = lib.expression("smile2")
    halved = replace(
        rec,
        zones=tuple(
            replace(z, amount=Scaled(z.amount.factor / 2, z.amount.measure)) for z in rec.zones
        ),
    )
    return lib, halved


def test_overlapping_zones_move_alike(base, recorded):
    lib, expr = _doubled_zones(recorded, base)
    res = clone_expression(expr, lib, base)
    s = [p[0] for p in res.params]  # corner_r, corner_r_b, corner_l, corner_l_b
    assert s[0] == pytest.approx(2.0, abs=0.15) and s[1] == pytest.approx(2.0, abs=0.15)
    assert abs(s[0] - s[1]) < 0.05
    s_old = [p[0] for p in clone_expression(expr, lib, base, options=OLD_SOLVE).params]
    # Free scales: the least change from the rules puts nearly all of it on the big zone.
    assert abs(s_old[0] - s_old[1]) > 0.5


def test_soft_l1_keeps_small_residuals_and_tames_large_ones(recorded, face_mesh):
    expr, target = recorded.expression("smile"), _target(face_mesh, _symmetric)
    sv = _Solve(expr, target, recorded)
    x0, _, _ = sv.x0()
    X = np.vstack([x0, x0 * [3.0, 0.0, 0.0]])
    robust = sv.residuals_batch(X)
    f = sv.options.robust_scale
    assert f > 0
    plain = _Solve(expr, target, recorded, CloneOptions(robust_scale=0.0)).residuals_batch(X)
    np.testing.assert_allclose(
        robust**2, 2 * f * f * (np.sqrt(1 + (plain / f) ** 2) - 1), rtol=1e-9, atol=1e-12
    )
    np.testing.assert_array_equal(np.sign(robust), np.sign(plain))
    small = np.abs(plain) < 0.1
    np.testing.assert_allclose(robust[small], plain[small], rtol=1e-2, atol=1e-12)


ICT_LIBRARY = ROOT / "resources" / "blendshapes" / "ict_captured_library.json"
SUZANNE = ROOT / "resources" / "models" / "suzanne.obj"


@pytest.mark.skipif(
    not (ICT_LIBRARY.exists() and SUZANNE.exists()), reason="bundled content not present"
)
def test_captured_expression_on_bundled_cartoon_keeps_its_zones_alike():
    """The captured ICT frown (48 zones, symmetric) on Suzanne (a symmetric target): mirror
    partners share their scale and overlapping zones stay alike (before the change, scales
    of overlapping zones differed by 1.7 on average, a fifth of them at 0 or 4)."""
    from app.jobs import load_character

    lib = load_library(ICT_LIBRARY)
    target = load_character(SUZANNE)
    expr = lib.expression("frown")
    sv = _Solve(expr, target, lib)
    res = clone_expression(expr, lib, target)
    s = np.array([p[0] for p in res.params])
    pairs = [(i, j) for i, j in enumerate(sv.partner) if j is not None]
    assert len(pairs) >= 10
    for i, j in pairs:
        assert s[i] == s[j]
    c, r = sv.centres, sv.radii
    close = np.linalg.norm(c[:, None] - c[None], axis=-1) < r[:, None] + r[None]
    iu = np.triu_indices(len(s), 1)
    spread = np.abs(s[:, None] - s[None])[iu][close[iu]].mean()
    assert spread < 0.5
    assert np.mean((s <= 1e-6) | (s >= 4 - 1e-6)) < 0.1
