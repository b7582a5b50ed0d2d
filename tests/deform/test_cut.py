"""Cutting slits into closed grooves (app.deform.cut)."""

from __future__ import annotations

import numpy as np
import pytest

from app.deform.cut import cut_along, groove_path, relief, smooth_curve


def grid(n: int = 21, groove_depth: float = 0.3):
    """A square sheet on z = 0 with a groove along y = 0 (z dips by ``groove_depth``)."""
    xs = np.linspace(-1.0, 1.0, n)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    z = -groove_depth * np.exp(-((y / 0.15) ** 2))
    v = np.c_[x.ravel(), y.ravel(), z.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = (
        idx[:-1, :-1].ravel(),
        idx[1:, :-1].ravel(),
        idx[1:, 1:].ravel(),
        idx[:-1, 1:].ravel(),
    )
    # Alternate the diagonals so no straight row of edges runs off the groove for free.
    f = np.vstack([np.c_[a, b, c], np.c_[a, c, d]])
    return v, f, idx


def test_relief_is_negative_in_the_groove_and_not_on_the_flat():
    v, f, idx = grid()
    h = relief(v, f)
    centre = idx[10, 10]
    flat = idx[10, 2]
    assert h[centre] < -0.05
    assert abs(h[flat]) < 0.02


def test_groove_path_follows_the_groove():
    v, f, idx = grid()
    path = groove_path(v, f, [idx[3, 10], idx[17, 10]])
    assert path[0] == idx[3, 10] and path[-1] == idx[17, 10]
    assert np.abs(v[path, 1]).max() < 1e-9  # every vertex on the groove line y = 0


def test_guided_path_is_snapped_onto_the_guide():
    v, f, idx = grid(groove_depth=0.0)
    guide = smooth_curve(np.array([[-0.7, 0.0, 0.0], [0.0, 0.13, 0.0], [0.7, 0.0, 0.0]]), 64)
    before = v.copy()
    path = groove_path(v, f, [idx[3, 10], idx[10, 11], idx[17, 10]], guide=guide)
    inner = path[1:-1]
    d = np.min(np.linalg.norm(v[inner][:, None] - guide[None], axis=2), axis=1)
    assert d.max() < 0.02  # on the curve (to its sampling)
    moved = np.linalg.norm(v - before, axis=1)
    assert np.all(moved[np.setdiff1d(np.arange(len(v)), inner)] == 0)


def test_smooth_curve_passes_through_its_points():
    p = np.array([[0.0, 0, 0], [1.0, 1, 0], [2.0, 0, 0], [3.0, 1.0, 0.5]])
    c = smooth_curve(p, 90)
    for q in p:
        assert np.min(np.linalg.norm(c - q, axis=1)) < 1e-12


def test_cut_splits_the_sheet_and_keeps_the_faces():
    v, f, idx = grid()
    path = groove_path(v, f, [idx[3, 10], idx[17, 10]])
    v2, f2, copies = cut_along(v, f, path, down=np.array([0.0, -1.0, 0.0]))
    assert f2.shape == f.shape  # same faces, same order: landmarks stay valid
    assert len(v2) == len(v) + len(path) - 2
    assert np.array_equal(v2[copies], v[path[1:-1]])
    # Faces below the cut use the copies, faces above the originals.
    centres = v2[f2].mean(axis=1)
    uses_copy = np.isin(f2, copies).any(axis=1)
    uses_orig = np.isin(f2, path[1:-1]).any(axis=1)
    assert np.all(centres[uses_copy, 1] < 0)
    assert np.all(centres[uses_orig, 1] > 0)
    # Moving the lower side now opens a gap: the two sides no longer share those vertices.
    assert not set(f2[uses_copy].ravel()) & set(path[1:-1].tolist())
    # The corners stay shared.
    assert uses_orig.sum() > 0 and np.isin(f2, path[[0, -1]]).any()


def test_cut_refuses_a_path_along_the_border():
    v, f, idx = grid()
    border = idx[0, :]  # the sheet's edge: nothing on one side
    with pytest.raises(ValueError, match="two sides"):
        cut_along(v, f, border, down=np.array([0.0, -1.0, 0.0]))


def test_cut_needs_three_vertices():
    v, f, idx = grid()
    with pytest.raises(ValueError, match="three"):
        cut_along(v, f, np.array([idx[3, 10], idx[4, 10]]), down=np.array([0, -1.0, 0]))
