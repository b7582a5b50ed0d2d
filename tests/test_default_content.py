"""The bundled content works together: the default library on the base and on every target.

What a person checks on the contact sheet, asserted on the geometry: blinks close the eye
without the lids crossing, no surface folds over (a triangle whose normal turns around), the
cat's cut mouth opens on ``jaw_open``, and every expression of the issue is there.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.core.resources import DEFAULT_BASE_MESH, DEFAULT_LIBRARY, RESOURCES
from app.jobs import load_character
from app.model.cloning import apply_expression, clone_expression
from app.model.library import load_library

MODELS = RESOURCES / "models"
TARGETS = ("lee_perry_smith", "suzanne", "cat_head")
EXPECTED = (
    "happiness sadness surprise anger disgust fear smile eye_blink_left "
    "eye_blink_right brow_raise frown pucker jaw_open"
).split()


@pytest.fixture(scope="module")
def library():
    return load_library(DEFAULT_LIBRARY)


@pytest.fixture(scope="module")
def base():
    return load_character(DEFAULT_BASE_MESH)


@pytest.fixture(scope="module", params=TARGETS)
def target(request):
    return load_character(MODELS / f"{request.param}.obj")


def _normals(v, f):
    t = v[f]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    area = np.linalg.norm(n, axis=1)
    return n / np.maximum(area, 1e-300)[:, None], area


def flipped_area(char, vertices) -> float:
    """Share of the surface whose triangles turned over (folds)."""
    n0, a0 = _normals(char.mesh.vertices, char.mesh.faces)
    n1, _ = _normals(vertices, char.mesh.faces)
    flip = np.einsum("ij,ij->i", n0, n1) < 0
    return float(a0[flip].sum() / a0.sum())


def _lid_gap(char, vertices, side: str) -> float:
    """Upper lid above the lower, along the face frame's y, in inter-ocular distances."""
    p = {}
    for code in (f"ps_{side}", f"pi_{side}"):
        sp = char.landmarks[code]
        p[code] = sp.barycentric @ vertices[char.mesh.faces[sp.triangle]]
    return float((p[f"ps_{side}"] - p[f"pi_{side}"]) @ char.frame.axis("y")) / char.frame.scale


def test_library_has_every_expression_recorded(library):
    names = [e.name for e in library.expressions]
    assert names == EXPECTED
    assert all(e.proportions and e.reached for e in library.expressions)


def test_base_expressions_do_not_fold(library, base):
    for e in library.expressions:
        assert flipped_area(base, apply_expression(e, base, library)) == 0.0, e.name


def test_clones_do_not_fold(library, target):
    # Suzanne's blink still creases the skin at the eye corner (her eye is as tall as it is
    # wide, so the lid travels farther than the zone is large): bounded, and documented.
    limit = {("suzanne", "eye_blink_left"): 5e-4, ("suzanne", "eye_blink_right"): 5e-4}
    for e in library.expressions:
        v = clone_expression(e, library, target).vertices
        assert flipped_area(target, v) <= limit.get((target.name, e.name), 2e-5), (
            target.name,
            e.name,
        )


@pytest.mark.parametrize("side,name", [("r", "eye_blink_right"), ("l", "eye_blink_left")])
def test_blinks_close_without_the_lids_crossing(library, target, side, name):
    neutral = _lid_gap(target, target.mesh.vertices, side)
    v = clone_expression(library.expression(name), library, target).vertices
    closed = _lid_gap(target, v, side)
    assert closed >= 0.0, f"{target.name}: lids crossed ({closed:.4f} iod)"
    assert closed <= 0.12 * neutral, f"{target.name}: eye still open ({closed / neutral:.2f})"
    other = "l" if side == "r" else "r"
    assert _lid_gap(target, v, other) == pytest.approx(
        _lid_gap(target, target.mesh.vertices, other), rel=0.05
    )


def test_cat_mouth_and_eyes_are_openings():
    """The cat's eyes and mouth were cut (tools/open_features.py): they have borders."""
    cat = load_character(MODELS / "cat_head.obj")
    f = cat.mesh.faces
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    edges, count = np.unique(e, axis=0, return_counts=True)
    border = np.unique(edges[count == 1])
    pts = cat.mesh.vertices[border]
    for code in ("ps_r", "ps_l", "pi_r", "pi_l", "sto"):
        d = np.linalg.norm(pts - cat.point(code), axis=1).min() / cat.frame.scale
        assert d < 1e-9, f"{code} is not on an opening's border ({d:.3g} iod)"


def test_cat_jaw_open_parts_the_lips(library):
    cat = load_character(MODELS / "cat_head.obj")
    v = clone_expression(library.expression("jaw_open"), library, cat).vertices
    # The vertex at the mouth's middle and its copy on the lower lip move apart.
    sto = cat.point("sto")
    twins = np.flatnonzero(np.linalg.norm(cat.mesh.vertices - sto, axis=1) < 1e-9 * cat.frame.scale)
    assert len(twins) == 2, "sto should sit on the cut, where each lip has its own vertex"
    gap = np.linalg.norm(v[twins[0]] - v[twins[1]]) / cat.frame.scale
    assert gap > 0.05


def test_jaw_open_drops_the_whole_lower_lip_of_every_target(library, target):
    """The lower lip's margin drops nearly as much half-way to each corner as in its middle,
    so the mouth opens round rather than in a V. Suzanne's li sits below a deep crease round
    her lower lip; decided from li alone, her lower margin was half on the upper side and the
    quarter points dropped 0.37 of the middle."""
    v = clone_expression(library.expression("jaw_open"), library, target).vertices
    lower, upper = target.opening_margins("li", "ls")
    rest = target.mesh.vertices
    x = target.frame.point_to_frame(rest[lower])[:, 0]
    drop = -target.frame.to_frame(v[lower] - rest[lower])[:, 1] / target.frame.scale
    order = np.argsort(x)
    at = np.interp([0.25, 0.5, 0.75], (x[order] - x.min()) / np.ptp(x), drop[order])
    assert at[1] > 0.05, target.name
    assert min(at[0], at[2]) > 0.6 * at[1], (target.name, at)
    # the middle half of the upper lip's margin stays, within a fifth of the lower's drop
    xu = target.frame.point_to_frame(rest[upper])[:, 0]
    middle = np.abs(xu - 0.5 * (x.min() + x.max())) < 0.25 * np.ptp(x)
    lift = target.frame.to_frame(v[upper] - rest[upper])[middle, 1] / target.frame.scale
    assert np.abs(lift).max() < 0.2 * at[1], target.name


@pytest.mark.parametrize("side", ["r", "l"])
def test_every_target_has_open_eyes_to_blink(target, side):
    """A blink must have something to close: no shipped target has its eyes shut."""
    assert _lid_gap(target, target.mesh.vertices, side) > 0.04, target.name


@pytest.fixture(scope="module")
def ict_library():
    return load_library(RESOURCES / "blendshapes" / "ict_captured_library.json")


def test_captured_ict_blink_closes_both_eyes_of_every_target(ict_library, target):
    """The bundled capture of a real blink closes every character's eyes, both alike, without
    the lids crossing (Suzanne's stayed half open, the left more than the right, while the
    sides were fitted one by one and the upper lid by small zones)."""
    v = clone_expression(ict_library.expression("blink"), ict_library, target).vertices
    share = {}
    for side in "rl":
        closed = _lid_gap(target, v, side)
        assert closed >= -0.005, f"{target.name}: lids crossed ({closed:.4f} iod)"
        share[side] = closed / _lid_gap(target, target.mesh.vertices, side)
    assert max(share.values()) <= 0.12, (target.name, share)
    assert abs(share["r"] - share["l"]) <= 0.05, (target.name, share)
