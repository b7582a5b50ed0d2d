"""Sheets pressed through each other are pushed back to touch (app.deform.contact)."""

from __future__ import annotations

import numpy as np

from app.deform.contact import new_crossings, separate_sheets
from tests.deform.test_compression import grid


def lips(gap: float = 0.1):
    """Two parallel sheets facing each other across a gap: the lower one's normal up, the
    upper one's down (as the lips across a mouth opening)."""
    v, f = grid(21, 2.0)
    lower = v.copy()
    upper = v.copy()
    upper[:, 2] = gap
    faces = np.concatenate([f, f[:, ::-1] + len(v)])  # the upper sheet faces down
    return np.concatenate([lower, upper]), faces, len(v)


def pressed(v, n_lower, depth):
    """The upper sheet's middle pushed down through the lower one by ``depth``."""
    out = v.copy()
    r = np.linalg.norm(v[n_lower:, :2], axis=1)
    out[n_lower:, 2] -= depth * np.clip(1 - r / 0.6, 0, 1)
    return out


def test_pressed_sheets_cross_and_are_separated():
    v, f, n = lips()
    x = pressed(v, n, 0.3)
    assert len(new_crossings(v, x, f)) > 0  # the case can fail
    out, first = separate_sheets(v, x, f)
    assert first > 0
    assert len(new_crossings(v, out, f)) == 0
    # The upper sheet is pushed back, not the whole surface: far from the press nothing moved.
    far = np.linalg.norm(v[:, :2], axis=1) > 0.95
    assert np.allclose(out[far], x[far])
    # and the upper sheet lies on or above the lower one, point by point (both gave way).
    assert (out[n:, 2] >= out[:n, 2] - 1e-3).all()


def test_sheets_that_only_touch_are_left_alone():
    v, f, n = lips()
    x = pressed(v, n, 0.05)  # closer, not through
    out, first = separate_sheets(v, x, f)
    assert first == 0
    assert np.array_equal(out, x)
