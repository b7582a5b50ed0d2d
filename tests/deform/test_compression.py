"""The squeeze measure, the guard that keeps clones mixable, and the fold (crease) test.

The squeeze of a triangle is checked against maps whose singular values are known (a
rotation, a stretch, a squeeze); the guard on a plane pushed by a narrow bump that squeezes
it to a fifth: alone the push does not fold, two of it mixed do; guarded, every triangle
keeps the floor, two guarded pushes mixed do not fold, and the push's peak barely changes.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.deform.compression import guard_compression, neutral_frames, squeeze
from app.deform.geometry import creased_faces, folded_faces


def grid(n: int = 41, size: float = 2.0):
    """A flat square grid in the xy plane, triangulated, centred on 0."""
    t = np.linspace(-size / 2, size / 2, n)
    x, y = np.meshgrid(t, t, indexing="ij")
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    ids = np.arange(n * n).reshape(n, n)
    a, b, c, d = ids[:-1, :-1], ids[1:, :-1], ids[1:, 1:], ids[:-1, 1:]
    f = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    return v, f


def test_squeeze_of_known_maps():
    v, f = grid(5)
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    assert np.allclose(squeeze(v, v @ q.T + 3.0, f), 1.0)  # a rigid motion squeezes nothing
    stretched = v * np.array([3.0, 1.0, 1.0])
    assert np.allclose(squeeze(v, stretched, f), 1.0)  # stretching is not squeezing
    squeezed = v * np.array([1.0, 0.25, 1.0])
    assert np.allclose(squeeze(v, squeezed, f), 0.25)
    both = v * np.array([2.0, 0.5, 1.0]) @ q.T
    assert np.allclose(squeeze(v, both, f), 0.5)
    flat = v * np.array([1.0, 0.0, 1.0])
    assert np.allclose(squeeze(v, flat, f), 0.0, atol=1e-9)


def push(v: np.ndarray, amount: float, width: float) -> np.ndarray:
    """Move the plane along +x by ``amount`` in a smooth bump of half-width ``width``: the
    skin ahead of the bump is squeezed along x."""
    r = np.linalg.norm(v[:, :2], axis=1) / width
    w = np.where(r < 1.0, (1 - r**2) ** 2, 0.0)
    out = v.copy()
    out[:, 0] += amount * w
    return out


@pytest.fixture(scope="module")
def pushed():
    v, f = grid()
    return v, f, push(v, 0.22, 0.5)


def test_one_push_squeezes_two_fold(pushed):
    v, f, one = pushed
    assert squeeze(v, one, f).min() < 0.5
    assert not creased_faces(v, one, f).any()  # alone: squeezed, not folded
    two = one + one - v
    assert creased_faces(v, two, f).any()  # mixed with itself it folds: the test can fail


def test_guard_keeps_the_floor_and_mixes(pushed):
    v, f, one = pushed
    guarded, low = guard_compression(v, one, f, floor=0.62)
    assert low > 0
    assert squeeze(v, guarded, f).min() >= 0.6
    for a, b in ((guarded, guarded),):
        mix = a + b - v
        assert not creased_faces(v, mix, f).any()
        assert not folded_faces(v, mix, f).any()
    # The motion is kept where it is largest: the peak moves about as far.
    peak = np.argmax(np.linalg.norm(one - v, axis=1))
    assert np.linalg.norm(guarded[peak] - v[peak]) > 0.85 * np.linalg.norm(one[peak] - v[peak])


def test_guard_leaves_mild_motion_alone(pushed):
    v, f, _ = pushed
    mild = push(v, 0.05, 0.5)
    out, low = guard_compression(v, mild, f, floor=0.62)
    assert low == 0
    assert np.array_equal(out, mild)


def test_guard_moves_only_near_the_squeeze(pushed):
    v, f, one = pushed
    frames = neutral_frames(v, f)
    guarded, _ = guard_compression(v, one, f, floor=0.62, rings=3, frames=frames)
    far = np.linalg.norm(v[:, :2], axis=1) > 0.9  # beyond the bump and its rings
    assert np.array_equal(guarded[far], one[far])


def test_crease_is_not_a_turn():
    """A region turned as a whole (here the whole grid rolled by 120 degrees) turns its
    normals past 90 degrees without folding: creased_faces sees no fold, folded_faces does."""
    v, f = grid(9)
    a = np.radians(120)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    turned = v @ rot.T
    assert folded_faces(v, turned, f).all()
    assert not creased_faces(v, turned, f).any()


def test_crease_finds_a_fold_line():
    """The grid folded flat along x = 0 (one half laid over the other) is creased along
    the fold line and nowhere else."""
    v, f = grid(9)
    folded = v.copy()
    right = v[:, 0] > 1e-9
    folded[right, 0] = -v[right, 0]
    folded[right, 2] = 1e-3 * v[right, 0]  # just above the other half
    mask = creased_faces(v, folded, f)
    assert mask.any()
    centres = v[f[mask]].mean(axis=1)
    assert np.abs(centres[:, 0]).max() < 0.3  # at the fold line
