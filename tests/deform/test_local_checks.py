"""The clone's guards and checks visiting only what moved give the same bits as their
whole-mesh reference (``index`` / ``around`` / ``among`` arguments; issue 19, big meshes)."""

from __future__ import annotations

import numpy as np
import pytest

from app.deform.compression import guard_compression, neutral_frames
from app.deform.contact import _spread, new_crossings, separate_sheets
from app.deform.geometry import creased_faces, faces_around, vertex_faces
from app.deform.intersect import (
    TriangleSpheres,
    intersecting_pairs,
    moved_faces,
    near_pairs,
)
from tests.deform.test_compression import grid, push
from tests.deform.test_contact import lips, pressed


@pytest.fixture(scope="module")
def mouth():
    """Two sheets, the upper pressed through the lower in the middle, and on the side a
    bump moved but crossing nothing (the rest of an expression)."""
    v, f, n = lips()
    x = pressed(v, n, 0.3)
    side = np.linalg.norm(v[:, :2] - [0.8, 0.8], axis=1) < 0.15
    x[side, 2] += 0.01
    return v, f, n, x


def test_near_pairs_find_every_crossing(mouth):
    v, f, _, x = mouth
    moved = np.zeros(len(f), dtype=bool)
    moved[moved_faces(v, x, f)] = True
    index = TriangleSpheres(v, f)
    whole = intersecting_pairs(x, f, among=moved)
    assert len(whole) > 0  # the case can fail
    assert np.array_equal(intersecting_pairs(x, f, pairs=near_pairs(v, x, f, moved, index)), whole)
    # a mask of a few moved triangles: only their pairs
    few = moved & (np.arange(len(f)) % 3 == 0)
    assert np.array_equal(
        intersecting_pairs(x, f, pairs=near_pairs(v, x, f, few, index)),
        intersecting_pairs(x, f, among=few),
    )
    assert np.array_equal(new_crossings(v, x, f, index=index), new_crossings(v, x, f))


@pytest.mark.parametrize("where", [None, "upper"])
def test_separation_with_the_indices_is_the_same(mouth, where):
    v, f, n, x = mouth
    mask = None if where is None else (f >= n).all(axis=1)
    ref, first = separate_sheets(v, x, f, where=mask)
    assert first > 0
    out, again = separate_sheets(
        v, x, f, where=mask, index=TriangleSpheres(v, f), around=vertex_faces(f, len(v))
    )
    assert again == first
    assert np.array_equal(out, ref)


@pytest.mark.parametrize("rounds", [1, 3])
def test_spread_around_the_pushed_vertices_is_the_same(rounds):
    v, f = grid(31)
    rng = np.random.default_rng(4)
    hit = np.zeros(len(v), dtype=bool)
    hit[rng.choice(len(v), 12, replace=False)] = True
    push_ = np.where(hit[:, None], rng.normal(size=(len(v), 3)), 0.0)
    ref = _spread(push_, hit, len(v), f, rounds)
    out = _spread(push_, hit, len(v), f, rounds, vertex_faces(f, len(v)))
    assert np.count_nonzero(ref.any(axis=1)) > hit.sum()  # it spread: the case can fail
    assert np.array_equal(out, ref)


def test_squeeze_guard_around_the_squeeze_is_the_same():
    v, f = grid()
    one = push(v, 0.22, 0.5)
    frames = neutral_frames(v, f)
    ref, low = guard_compression(v, one, f, floor=0.62, frames=frames)
    assert low > 0
    out, again = guard_compression(
        v, one, f, floor=0.62, frames=frames, around=vertex_faces(f, len(v))
    )
    assert again == low
    assert np.array_equal(out, ref)


def test_creases_among_the_moved_are_the_same():
    v, f = grid(9)
    folded = v.copy()
    right = v[:, 0] > 1e-9
    folded[right, 0] = -v[right, 0]
    folded[right, 2] = 1e-3 * v[right, 0]
    ref = creased_faces(v, folded, f)
    assert ref.any()
    adjacency = vertex_faces(f, len(v))
    moved = moved_faces(v, folded, f)
    around = np.unique(faces_around(adjacency, np.unique(f[moved])))
    assert len(around) < len(f)  # a part of the mesh: the case can fail
    assert np.array_equal(creased_faces(v, folded, f, around), ref)
