"""Motion drawn back where it folds or pierces the surface (app.deform.untangle)."""

from __future__ import annotations

import numpy as np
import pytest

from app.deform.geometry import creased_faces
from app.deform.intersect import created_intersections
from app.deform.untangle import cut_seams, surface_damage_of, untangle
from tests.deform.test_compression import grid

N = 41


def slit_sheet():
    """A curved sheet cut along the middle of its ``y = 0`` row, as the cure cuts a closed
    mouth or eye: the slit's inner vertices are doubled (the copies at the same point, the
    upper side's triangles on the copies), its two ends shared. Returns the vertices, faces,
    and a bool mask of the upper side's vertices (the copies and everything above)."""
    v, f = grid(N, 2.0)
    v[:, 2] = 0.5 * v[:, 1] ** 2  # curved across the slit, so sheets that slide cross
    ids = np.arange(N * N).reshape(N, N)  # ids[i, j]: x index i, y index j
    row = N // 2
    slit = ids[6:-6, row]  # inner vertices of the cut (the ends ids[5], ids[-6] shared)
    copies = np.arange(len(v), len(v) + len(slit))
    v = np.concatenate([v, v[slit]])
    remap = np.arange(len(v))
    remap[slit] = copies
    above = v[:, 1] > 1e-9
    upper_face = above[f].any(axis=1) & (v[f][:, :, 1] > -1e-9).all(axis=1)
    f = np.where(upper_face[:, None], remap[f], f)
    upper = np.zeros(len(v), dtype=bool)
    upper[: N * N] = above[: N * N]
    upper[copies] = True
    return v, f, upper


def slid(v, upper, depth):
    """The upper side slid down across the slit by ``depth`` in its middle (a lid closing
    past the lower one, lips pressed together harder than they meet), held at the ends."""
    out = v.copy()
    bump = np.clip(1.0 - np.abs(v[:, 0]) / 0.75, 0.0, 1.0) ** 2
    fade = np.clip(1.0 - v[:, 1] / 0.8, 0.0, 1.0)
    out[:, 1] -= np.where(upper, depth * bump * fade, 0.0)
    return out


def test_sheets_slid_through_each_other_are_drawn_back_until_they_do_not_cross():
    v, f, upper = slit_sheet()
    x = slid(v, upper, 0.4)
    assert len(created_intersections(v, x, f)) > 0  # the case can fail
    out, before, left = untangle(v, x, f)
    assert before > 0 and left == 0
    assert len(created_intersections(v, out, f)) == 0
    assert not creased_faces(v, out, f).any()
    # only a patch round the crossing is drawn back: the rest keeps its motion exactly, and
    # the side that did not move (the lower lid, the lower lip) is not pushed
    changed = np.linalg.norm(out - x, axis=1) > 0
    assert changed.any() and changed.sum() < upper.sum()
    assert np.array_equal(out[~upper], x[~upper])
    far = np.abs(v[:, 1]) > 0.8
    assert np.array_equal(out[far], x[far])
    # and the upper side still moves towards the lower one: stopped, not sent back
    assert (out[upper, 1] <= v[upper, 1] + 1e-12).all()
    assert (v[upper, 1] - out[upper, 1]).max() > 0.1


def test_a_crease_is_opened_back():
    v, f = grid(N, 2.0)
    x = v.copy()
    middle = np.argmin(np.linalg.norm(v, axis=1))
    x[middle, 0] += 0.35  # one vertex pushed past its neighbour: the triangles round it turn
    assert creased_faces(v, x, f).any()
    out, before, left = untangle(v, x, f)
    assert before > 0 and left == 0
    assert not creased_faces(v, out, f).any()


def test_a_clean_deformation_is_left_exactly_as_it_is():
    v, f, upper = slit_sheet()
    x = slid(v, upper, -0.2)  # the upper side moves away from the lower: the slit opens
    assert len(surface_damage_of(v, f)(x)) == 0
    out, before, left = untangle(v, x, f)
    assert (before, left) == (0, 0)
    assert np.array_equal(out, x)


def test_shapes_are_checked_at_the_entry():
    v, f = grid(5)
    with pytest.raises(ValueError, match="both be"):
        untangle(v, v[:-1], f)


def test_the_cut_seams_are_found_near_a_cut_only():
    v, f, _ = slit_sheet()
    seams = cut_seams(v, f, rings=2)
    centre = v[f].mean(axis=1)
    assert seams.any()
    # the triangles near the slit (row y = 0, between its ends) and none far from it
    assert not seams[np.abs(centre[:, 1]) > 0.2].any()
    assert seams[(np.abs(centre[:, 1]) < 0.05) & (np.abs(centre[:, 0]) < 0.3)].all()
    g, gf = grid(N, 2.0)
    assert not cut_seams(g, gf).any()  # an uncut mesh has none


def test_damage_restricted_to_the_cuts_is_the_whole_check_filtered_there():
    """``surface_damage_of(..., where=)`` checks only the pairs and creases that touch
    ``where`` (the cost of the cut's surroundings, not of the moved region): the answer is
    the whole mesh's damage filtered to ``where``, exactly."""
    from app.deform.intersect import TriangleSpheres

    v, f, upper = slit_sheet()
    x = slid(v, upper, 0.4)
    x[:, 2] += 0.3 * np.sin(7 * v[:, 0]) * (v[:, 1] > 0.5)  # creases away from the cut too
    index = TriangleSpheres(v, f)
    for where in (cut_seams(v, f, rings=1), cut_seams(v, f), np.zeros(len(f), dtype=bool)):
        whole = surface_damage_of(v, f, 0.0, index)(x)
        there = surface_damage_of(v, f, 0.0, index, where)(x)
        assert np.array_equal(there, whole[where[whole]])
    assert len(whole) > len(whole[cut_seams(v, f, rings=1)[whole]]) > 0  # the case can fail
