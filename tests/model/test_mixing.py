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
from tests.deform.test_compression import grid
from tests.deform.test_contact import lips, pressed


@pytest.fixture(scope="module")
def scan():
    return load_character(MODELS / "lee_perry_smith.obj")


@pytest.fixture(scope="module")
def library():
    return load_library(DEFAULT_LIBRARY)


def test_on_a_mesh_nobody_cut_the_clones_are_left_as_they_are(scan, library):
    """The scan's openings are its own (no cut: no vertex shares its position), so the
    draw-back and the mix guard leave its clones exactly as without them: drawing motion
    back there costs the lips and lids (ICT faces: pucker 0.77 -> 0.28 of the truth)."""
    names = ["eye_blink_left", "frown"]
    off = CloneOptions(untangle=False)
    raw = [clone_expression(library.expression(n), library, scan, options=off) for n in names]
    assert surface_damage(scan, raw[0].vertices)[1] > 0  # its lids do cross: could change
    job = clone_to_target(library, scan, names)
    for a, b in zip(raw, job.clones, strict=True):
        assert np.array_equal(a.vertices, b.vertices)
        assert b.drawn_back == 0 and b.mix_drawn_back == 0


def _clone(name, verts) -> CloneResult:
    return CloneResult(name, verts, [], [], 0.0, 0)


def cut_lips(gap: float = 0.1):
    """Two sheets across a gap (as :func:`lips`, coarser: 11 x 11, spacing 0.2), each with
    a short cut beside the middle, as the cure cuts a closed opening (the slit's inner
    vertices doubled at the same points, the triangles above it on the copies), so that the
    middle lies within the cut openings' reach; the cut lies outside :func:`pressed`'s
    reach, so it does not move."""
    g, gf = grid(11, 2.0)
    n = len(g)
    upper = g.copy()
    upper[:, 2] = gap
    v = np.concatenate([g, upper])
    f = np.concatenate([gf, gf[:, ::-1] + n])
    ids = np.arange(n).reshape(11, 11)  # x index * 11 + y index
    for offset in (0, n):
        slit = offset + ids[8:10, 5]  # x = 0.6, 0.8 on y = 0; the ends shared
        copies = np.arange(len(v), len(v) + len(slit))
        v = np.concatenate([v, v[slit]])
        remap = np.arange(len(v))
        remap[slit] = copies
        sheet = (f >= offset).all(axis=1) & (f < offset + n).all(axis=1)
        above = sheet & (v[f][:, :, 1] > -1e-9).all(axis=1) & np.isin(f, slit).any(axis=1)
        f = np.where(above[:, None], remap[f], f)
    return v, f, n


def test_two_clean_shapes_whose_sum_crosses_are_made_mixable():
    """Two cut sheets across a gap (the lips): each shape brings the upper one down, short
    of the lower one; together they press it through. The smaller motion gives way."""
    v, f, n = cut_lips(gap=0.1)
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
    # and on sheets nobody cut (the model's own openings) nothing is drawn back
    v2, f2, n2 = lips(gap=0.1)
    plain = SimpleNamespace(mesh=TriMesh(v2, f2, name="lips"), frame=SimpleNamespace(scale=1.0))
    a, b = _clone("a", pressed(v2, n2, 0.07)), _clone("b", pressed(v2, n2, 0.05))
    left = guard_mixes([a, b], plain)
    assert np.array_equal(left[1].vertices, b.vertices)


def test_above_the_size_limit_the_mixes_are_left_as_they_are(monkeypatch):
    """The draw-back and the mix guard are not run on meshes above
    ``UNTANGLE_MAX_VERTICES`` (their cost follows the moved region: minutes at 1M)."""
    import app.model.cloning.clone as clone_module

    v, f, n = cut_lips(gap=0.1)
    target = SimpleNamespace(mesh=TriMesh(v, f, name="lips"), frame=SimpleNamespace(scale=1.0))
    big, small = _clone("big", pressed(v, n, 0.07)), _clone("small", pressed(v, n, 0.05))
    assert clone_module.seam_damage(target) is not None
    monkeypatch.setattr(clone_module, "UNTANGLE_MAX_VERTICES", len(v) - 1)
    assert clone_module.seam_damage(target) is None
    out = guard_mixes([big, small], target)
    assert np.array_equal(out[1].vertices, small.vertices) and out[1].mix_drawn_back == 0
