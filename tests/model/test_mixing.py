"""Clones neither fold nor pierce the surface, alone or mixed in pairs at full weight
(app.model.cloning.clone.guard_squeeze's untangle, app.model.cloning.mixing)."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from app.core.mesh import TriMesh
from app.core.resources import DEFAULT_LIBRARY, MODELS
from app.deform.untangle import surface_damage_of
from app.jobs import clone_to_target, load_character
from app.model.cloning import CloneOptions, CloneResult, clone_expression, surface_damage
from app.model.cloning.mixing import guard_mixes
from app.model.library import load_library
from tests.deform.test_contact import lips, pressed


@pytest.fixture(scope="module")
def scan():
    return load_character(MODELS / "lee_perry_smith.obj")


@pytest.fixture(scope="module")
def library():
    return load_library(DEFAULT_LIBRARY)


def _lid_drop(char, verts) -> float:
    """How far the vertex nearest the left upper lid's landmark moved."""
    i = int(np.argmin(np.linalg.norm(char.mesh.vertices - char.point("ps_l"), axis=1)))
    return float(np.linalg.norm(verts[i] - char.mesh.vertices[i]))


def test_a_blink_on_the_scan_closes_without_its_lids_crossing(scan, library):
    expr = library.expression("eye_blink_left")
    raw = clone_expression(expr, library, scan, options=CloneOptions(untangle=False))
    folded, crossing, _ = surface_damage(scan, raw.vertices)
    assert crossing > 0  # the lids pass each other without the draw-back: the test can fail
    res = clone_expression(expr, library, scan)
    assert surface_damage(scan, res.vertices)[:2] == (0, 0)
    assert res.drawn_back >= max(folded, crossing)
    # the upper lid still comes most of the way down (81 % here): it stops at the lower lid
    assert _lid_drop(scan, res.vertices) >= 0.75 * _lid_drop(scan, raw.vertices)
    # and the draw-back stays at the eye: the other eye and the mouth keep their motion
    # (to the squeeze guard's solve, run again round the draw-back)
    far = np.linalg.norm(scan.mesh.vertices - scan.point("ps_l"), axis=1) > 0.6 * scan.frame.scale
    moved = np.linalg.norm(res.vertices[far] - raw.vertices[far], axis=1).max()
    assert moved < 1e-3 * scan.frame.scale, moved / scan.frame.scale


def test_a_blink_and_a_frown_mixed_at_full_weight_do_not_cross(scan, library):
    names = ["eye_blink_left", "frown"]
    v0 = scan.mesh.vertices
    alone = [clone_expression(library.expression(n), library, scan) for n in names]
    mixed = alone[0].vertices + alone[1].vertices - v0
    assert surface_damage(scan, mixed)[1] > 0  # each clean, the pair is not: can fail
    job = clone_to_target(library, scan, names)
    blink, frown = job.clones
    assert surface_damage(scan, blink.vertices + frown.vertices - v0)[:2] == (0, 0)
    for c in job.clones:  # each alone still clean, and counted so in the report
        assert (c.folded_triangles, c.intersecting_triangles) == (0, 0)
    # the frown, which moves the lid less, gave way; the blink kept its motion
    assert frown.mix_drawn_back > 0 and blink.mix_drawn_back == 0
    assert np.array_equal(blink.vertices, alone[0].vertices)
    assert job.report()["expressions"][1]["mixed_damaged_triangles_drawn_back"] > 0


def _clone(name, verts) -> CloneResult:
    return CloneResult(name, verts, [], [], 0.0, 0)


def test_two_clean_shapes_whose_sum_crosses_are_made_mixable():
    """Two sheets across a gap (the lips): each shape brings the upper one down, short of
    the lower one; together they press it through. The smaller motion gives way."""
    v, f, n = lips(gap=0.1)
    target = SimpleNamespace(mesh=TriMesh(v, f, name="lips"), frame=SimpleNamespace(scale=1.0))
    damage = surface_damage_of(v, f)
    big, small = _clone("big", pressed(v, n, 0.07)), _clone("small", pressed(v, n, 0.05))
    assert not len(damage(big.vertices)) and not len(damage(small.vertices))
    assert len(damage(big.vertices + small.vertices - v))  # the case can fail
    out = guard_mixes([big, small], target)
    assert not len(damage(out[0].vertices + out[1].vertices - v))
    assert not len(damage(out[1].vertices))
    assert np.array_equal(out[0].vertices, big.vertices) and out[0].mix_drawn_back == 0
    assert out[1].mix_drawn_back > 0
    # shapes whose options turn the untangling off are left alone
    off = CloneOptions(untangle=False)
    kept = guard_mixes([replace(big, options=off), replace(small, options=off)], target)
    assert np.array_equal(kept[1].vertices, small.vertices)
