"""The face frame (DESIGN section 2): built from landmarks, invariant to pose and size."""

from __future__ import annotations

import numpy as np
import pytest

from app.deform.frame import DegenerateFrameError, FaceFrame, face_frame

# A face looking along +z (the viewer at +z): the subject's right eye is at -x.
EX_R = np.array([-4.5, 0.0, 0.0])
EX_L = np.array([4.5, 0.0, 0.0])
SN = np.array([0.0, -5.0, 1.0])
N = np.array([0.0, 0.3, 1.0])
PRN = np.array([0.0, -3.0, 4.0])  # nose tip, in front of the face


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def test_canonical_face():
    f = face_frame(EX_R, EX_L, SN, N)
    assert isinstance(f, FaceFrame)
    assert np.allclose(f.origin, [0.0, 0.0, 0.0])
    assert np.allclose(f.axes, np.eye(3), atol=1e-15)
    assert f.scale == pytest.approx(9.0)
    # z points out of the face: the nose tip is in front.
    assert f.point_to_frame(PRN)[2] > 0


def test_frame_definition_on_a_skewed_face():
    ex_r = np.array([0.3, -1.0, 0.2])
    ex_l = np.array([2.1, 0.4, -0.5])
    sn = np.array([1.0, -2.0, 1.5])
    n = np.array([1.4, 1.1, 0.9])
    f = face_frame(ex_r, ex_l, sn, n)
    x, y, z = f.axes
    assert np.allclose(f.origin, 0.5 * (ex_r + ex_l), atol=1e-15)
    assert np.allclose(x, (ex_l - ex_r) / np.linalg.norm(ex_l - ex_r), atol=1e-15)
    assert np.allclose(f.axes @ f.axes.T, np.eye(3), atol=1e-14)
    assert abs(x @ y) < 1e-15
    assert np.allclose(z, np.cross(x, y), atol=1e-15)
    assert np.linalg.det(f.axes) == pytest.approx(1.0)
    # y lies in the plane of x and sn -> n, on the side of n.
    up = n - sn
    assert abs(np.linalg.det(np.stack([x, y, up]))) < 1e-12
    assert y @ up > 0
    assert f.scale == pytest.approx(np.linalg.norm(ex_l - ex_r))
    assert np.array_equal(f.axis("x"), x) and np.array_equal(f.axis("y"), y)
    assert np.array_equal(f.axis("z"), z)


def test_y_does_not_depend_on_the_lower_landmarks_offset_along_x():
    a = face_frame(EX_R, EX_L, SN, N)
    b = face_frame(EX_R, EX_L, SN + [3.0, 0.0, 0.0], N)
    assert np.allclose(a.axes, b.axes, atol=1e-15)


@pytest.mark.parametrize("seed", range(5))
def test_invariant_under_rotation_translation_and_scale(seed):
    rng = np.random.default_rng(seed)
    rot = random_rotation(rng)
    t = rng.normal(size=3) * 10.0
    s = rng.uniform(0.1, 20.0)
    pts = np.stack([EX_R, EX_L, SN, N]) + rng.normal(size=(4, 3)) * 0.3
    f = face_frame(*pts)
    moved = s * pts @ rot.T + t
    g = face_frame(*moved)
    # The axes rotate with the landmarks, the origin moves with them, the scale scales.
    assert np.allclose(g.axes, f.axes @ rot.T, atol=1e-12)
    assert np.allclose(g.origin, s * rot @ f.origin + t, atol=1e-10)
    assert g.scale == pytest.approx(s * f.scale, rel=1e-12)
    # A point and a direction given in the frame (in face units) mean the same on both.
    local = np.array([0.2, -0.5, 0.3])
    p_f = f.point_to_model(local * f.scale)
    p_g = g.point_to_model(local * g.scale)
    assert np.allclose(p_g, s * rot @ p_f + t, atol=1e-9)
    assert np.allclose(g.to_model([0.0, 1.0, 0.0]), rot @ f.to_model([0.0, 1.0, 0.0]), atol=1e-12)
    # Frame coordinates of the landmarks, in face units, do not change.
    assert np.allclose(
        g.point_to_frame(moved) / g.scale, f.point_to_frame(pts) / f.scale, atol=1e-12
    )


def test_conversions_round_trip():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(4, 3)) + np.stack([EX_R, EX_L, SN, N])
    f = face_frame(*pts)
    v = rng.normal(size=(10, 3))
    assert np.allclose(f.to_frame(f.to_model(v)), v, atol=1e-13)
    assert np.allclose(f.point_to_model(f.point_to_frame(v)), v, atol=1e-13)
    assert f.to_model(v[0]).shape == (3,)
    assert np.allclose(f.to_model([1.0, 0.0, 0.0]), f.axes[0])
    assert np.allclose(f.point_to_frame(f.origin), 0.0, atol=1e-15)
    # Directions keep their length (the frame is orthonormal).
    assert np.allclose(np.linalg.norm(f.to_model(v), axis=1), np.linalg.norm(v, axis=1))


def test_unknown_axis_name():
    f = face_frame(EX_R, EX_L, SN, N)
    with pytest.raises(ValueError, match="axis 'w'"):
        f.axis("w")


def _raises_naming(codes, *args, **kwargs):
    with pytest.raises(DegenerateFrameError) as info:
        face_frame(*args, **kwargs)
    for code in codes:
        assert code in str(info.value)
        assert code in info.value.codes
    assert isinstance(info.value, ValueError)
    return info.value


def test_coincident_eye_corners():
    err = _raises_naming(("ex_r", "ex_l"), EX_R, EX_R.copy(), SN, N)
    assert err.codes == ("ex_r", "ex_l")
    # Nearly coincident (below the relative tolerance) counts too, at any scale.
    for s in (1e-6, 1.0, 1e6):
        _raises_naming(("ex_r", "ex_l"), s * EX_R, s * (EX_R + [1e-5, 0.0, 0.0]), s * SN, s * N)
    # All four landmarks at one point.
    _raises_naming(("ex_r", "ex_l"), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))


def test_vertical_parallel_to_eye_line():
    err = _raises_naming(
        ("sn", "n"), EX_R, EX_L, np.array([-1.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])
    )
    assert "parallel" in str(err)
    # Along the eye line, shifted off it: still parallel.
    _raises_naming(("sn", "n"), EX_R, EX_L, np.array([-1.0, 2.0, 3.0]), np.array([5.0, 2.0, 3.0]))


def test_coincident_lower_and_upper():
    err = _raises_naming(("sn", "n"), EX_R, EX_L, N.copy(), N)
    assert "coincide" in str(err)


def test_custom_landmark_names_in_messages():
    names = ("ex_r", "ex_l", "gn", "n")
    _raises_naming(("gn", "n"), EX_R, EX_L, N, N, names=names)
    _raises_naming(("en_r", "en_l"), EX_R, EX_R, SN, N, names=("en_r", "en_l", "sn", "n"))


def test_nearly_degenerate_but_valid_frame_is_accepted():
    # A tilted vertical, well above the tolerance, still gives a clean orthonormal frame.
    f = face_frame(EX_R, EX_L, np.array([-3.0, -1.0, 0.0]), np.array([3.0, 0.5, 0.0]))
    assert np.allclose(f.axes @ f.axes.T, np.eye(3), atol=1e-14)
    assert np.allclose(f.axes[1], [0.0, 1.0, 0.0], atol=1e-14)


def test_non_finite_or_malformed_landmarks():
    with pytest.raises(ValueError, match="four finite 3-vectors"):
        face_frame(EX_R, EX_L, SN, [0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="four finite 3-vectors"):
        face_frame(EX_R, EX_L, SN, [np.inf, 0.0, 0.0])
    with pytest.raises(ValueError):
        face_frame(EX_R[:2], EX_L[:2], SN[:2], N[:2])
