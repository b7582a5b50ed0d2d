"""The five measure kinds and proportions (DESIGN section 3), on hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.deform.measures import (
    ARITY,
    KINDS,
    LENGTH_KINDS,
    MeasureRefused,
    angle,
    apply_proportion,
    axial,
    axis_angle,
    check_proportionable,
    distance,
    is_length,
    polyline_length,
    proportion,
)

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


def test_kinds_table():
    assert KINDS == ("distance", "axial", "tangential", "axis_angle", "angle")
    assert set(LENGTH_KINDS) == {"distance", "axial", "tangential"}
    assert ARITY["angle"] == 3 and all(ARITY[k] == 2 for k in KINDS if k != "angle")


def test_distance():
    assert distance([1.0, 2.0, 3.0], [4.0, 6.0, 3.0]) == 5.0
    assert distance([0, 0, 0], [1, 2, 2]) == 3.0
    assert distance([1.5, 1.5, 1.5], [1.5, 1.5, 1.5]) == 0.0
    assert distance([0, 0, 0], [1, 1, 1]) == pytest.approx(math.sqrt(3))
    assert isinstance(distance([0, 0, 0], [1, 0, 0]), float)


def test_axial_is_signed_component():
    a, b = np.array([1.0, 2.0, 3.0]), np.array([4.0, -2.0, 3.5])
    assert axial(a, b, X) == 3.0
    assert axial(a, b, Y) == -4.0
    assert axial(b, a, Y) == 4.0
    assert axial(a, b, Z) == 0.5
    diag = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    assert axial(a, b, diag) == pytest.approx(-1.0 / math.sqrt(2))


def test_polyline_length():
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0]], dtype=float)
    assert polyline_length(square) == 4.0
    assert polyline_length(np.array([[0, 0, 0], [3, 4, 0]], dtype=float)) == 5.0
    # A fine polyline on a unit half circle approaches pi from below.
    t = np.linspace(0.0, np.pi, 2001)
    arc = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    length = polyline_length(arc)
    assert length < np.pi and length == pytest.approx(np.pi, rel=1e-6)
    # Repeated points add nothing.
    assert polyline_length(np.array([[0, 0, 0], [0, 0, 0], [0, 0, 2]], dtype=float)) == 2.0


@pytest.mark.parametrize(
    "bad", [np.zeros((1, 3)), np.zeros((0, 3)), np.zeros((4, 2)), np.zeros(3), np.zeros((2, 3, 1))]
)
def test_polyline_length_rejects_bad_shapes(bad):
    with pytest.raises(ValueError, match="polyline"):
        polyline_length(bad)


def test_axis_angle():
    assert axis_angle([0, 0, 0], [1, 1, 0], X) == pytest.approx(math.pi / 4)
    assert axis_angle([0, 0, 0], [0, 5, 0], X) == pytest.approx(math.pi / 2)
    assert axis_angle([1, 1, 1], [0, 1, 1], X) == pytest.approx(math.pi)
    assert axis_angle([1, 1, 1], [3, 1, 1], X) == 0.0
    assert axis_angle([0, 0, 0], [1, math.sqrt(3), 0], Y) == pytest.approx(math.pi / 6)


def test_angle_at_the_middle_point():
    assert angle([1, 0, 0], [0, 0, 0], [0, 1, 0]) == pytest.approx(math.pi / 2)
    assert angle([2, 1, 1], [1, 1, 1], [1, 3, 1]) == pytest.approx(math.pi / 2)
    # Equilateral triangle: 60 degrees at each corner.
    a, b, c = np.array([0, 0, 0.0]), np.array([1, 0, 0.0]), np.array([0.5, math.sqrt(3) / 2, 0])
    for p, q, r in ((a, b, c), (b, c, a), (c, a, b)):
        assert angle(p, q, r) == pytest.approx(math.pi / 3)
    assert angle([1, 0, 0], [0, 0, 0], [-1, 0, 0]) == pytest.approx(math.pi)
    assert angle([1, 0, 0], [0, 0, 0], [3, 0, 0]) == 0.0
    # The angle is symmetric in the two outer points.
    assert angle(c, a, b) == angle(b, a, c)


@pytest.mark.parametrize("delta", [1e-4, 1e-7, 1e-10, 1e-13])
def test_angles_are_accurate_near_zero_and_pi(delta):
    # arccos of the normalised dot product loses everything below about 1e-8 here.
    near0 = angle([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, delta, 0.0])
    assert near0 == pytest.approx(math.atan(delta), rel=1e-9)
    near0 = axis_angle([0.0, 0.0, 0.0], [2.0, 0.0, 2.0 * delta], X)
    assert near0 == pytest.approx(math.atan(delta), rel=1e-9)
    nearpi = angle([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-1.0, delta, 0.0])
    # pi - nearpi carries the absolute rounding of pi (~4e-16).
    assert math.pi - nearpi == pytest.approx(math.atan(delta), rel=1e-9, abs=1e-15)
    nearpi = axis_angle([0.0, 0.0, 0.0], [0.0, -3.0, 3.0 * delta], Y)
    assert math.pi - nearpi == pytest.approx(math.atan(delta), rel=1e-9, abs=1e-15)


def test_angles_are_in_zero_to_pi():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b, c = rng.normal(size=(3, 3))
        val = angle(a, b, c)
        assert 0.0 <= val <= math.pi
        u, v = a - b, c - b
        assert val == pytest.approx(
            math.acos(np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v)), abs=1e-9
        )


def test_angle_of_a_zero_vector_is_refused():
    with pytest.raises(ValueError, match="zero-length"):
        angle([1, 1, 1], [1, 1, 1], [0, 0, 0])
    with pytest.raises(ValueError, match="zero-length"):
        axis_angle([1, 1, 1], [1, 1, 1], X)
    with pytest.raises(ValueError, match="zero-length"):
        axis_angle([0, 0, 0], [1, 1, 1], [0, 0, 0])


def test_is_length():
    assert is_length("distance") and is_length("axial") and is_length("tangential")
    assert not is_length("angle") and not is_length("axis_angle")
    with pytest.raises(ValueError, match="unknown measure kind 'area'"):
        is_length("area")


@pytest.mark.parametrize("kind", ["distance", "axial", "tangential"])
def test_proportion_of_lengths_is_a_ratio(kind):
    assert proportion(kind, 2.0, 3.0, scale=10.0) == 1.5
    assert proportion(kind, 4.0, 1.0, scale=10.0) == 0.25
    assert apply_proportion(kind, 3.0, 1.5) == 4.5
    # Round trip: the value a proportion asks for reproduces that proportion.
    assert proportion(kind, 3.0, apply_proportion(kind, 3.0, 0.8), 10.0) == pytest.approx(0.8)


def test_proportion_of_a_signed_axial_length():
    # A negative neutral component (b below a) scales like a positive one.
    assert proportion("axial", -2.0, -3.0, scale=10.0) == 1.5
    assert proportion("axial", -2.0, 1.0, scale=10.0) == -0.5


@pytest.mark.parametrize("kind", ["angle", "axis_angle"])
def test_proportion_of_angles_is_a_difference(kind):
    assert proportion(kind, 0.5, 0.8, scale=10.0) == pytest.approx(0.3)
    assert proportion(kind, 1.0, 0.25, scale=10.0) == pytest.approx(-0.75)
    assert apply_proportion(kind, 1.0, -0.25) == 0.75
    # A zero neutral angle is fine: the difference is well defined.
    assert proportion(kind, 0.0, 0.1, scale=10.0) == pytest.approx(0.1)
    check_proportionable(kind, 0.0, 10.0, "flat")


@pytest.mark.parametrize("kind", ["distance", "axial", "tangential"])
def test_near_zero_neutral_length_is_refused_with_the_name(kind):
    with pytest.raises(MeasureRefused, match="lip_gap") as info:
        proportion(kind, 1e-6, 0.5, scale=10.0, name="lip_gap")
    assert isinstance(info.value, ValueError)
    with pytest.raises(MeasureRefused, match="sto_height"):
        proportion(kind, -1e-5, 0.5, scale=10.0, name="sto_height")
    with pytest.raises(MeasureRefused, match="closed"):
        check_proportionable(kind, 0.0, 1.0, "closed")
    # The threshold is relative to the face's scale.
    check_proportionable(kind, 1e-4, 1e-2, "small_face")
    with pytest.raises(MeasureRefused):
        check_proportionable(kind, 1e-4, 1e-2, "small_face", rel_tol=1e-1)
    with pytest.raises(MeasureRefused):
        check_proportionable(kind, 1e-4, 1e3, "big_face")
    # Just above the threshold is accepted.
    assert proportion(kind, 0.011, 0.022, scale=10.0) == pytest.approx(2.0)


def test_tangential_of_a_warped_polyline():
    # The tangential measure: a polyline stretched by 2 along x has twice the length.
    t = np.linspace(0.0, 1.0, 11)
    line = np.stack([t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    neutral = polyline_length(line)
    stretched = polyline_length(line * [2.0, 1.0, 1.0])
    assert proportion("tangential", neutral, stretched, scale=1.0) == pytest.approx(2.0)
