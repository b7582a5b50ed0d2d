"""The pinhole camera and the image-rotation bookkeeping of the view search."""

import numpy as np
import pytest

from app.detect.camera import Camera, rotate_image, unrotate_pixels

RNG = np.random.default_rng(3)


def _camera(size=200):
    return Camera.look_at([1.0, 2.0, 3.0], [0.3, 0.2, 1.0], [0.0, 1.0, 0.0], 10.0, 30.0, size)


def test_project_then_unproject_and_rays_round_trip():
    cam = _camera()
    pts = RNG.normal(size=(50, 3)) + np.array([1.0, 2.0, 3.0])
    px, z = cam.project(pts)
    np.testing.assert_allclose(cam.unproject(px, z), pts, atol=1e-10)
    d = cam.rays(px)
    along = pts - cam.position
    np.testing.assert_allclose(d, along / np.linalg.norm(along, axis=1, keepdims=True), atol=1e-12)


def test_focal_point_is_the_image_centre_and_up_is_up():
    cam = _camera(200)
    px, z = cam.project(np.array([cam.focal_point, cam.focal_point + cam.up]))
    np.testing.assert_allclose(px[0], [100.0, 100.0], atol=1e-9)
    assert px[1, 1] < 100.0  # "up" in the scene is towards row 0
    assert z[0] == pytest.approx(10.0)


def test_rolled_camera_turns_the_image():
    cam = _camera(200)
    p = cam.focal_point + cam.up
    px, _ = cam.project(p[None])
    px2, _ = cam.rolled(90.0).project(p[None])
    # rolling the camera by +90 degrees shows the scene's up to the left... or right; either
    # way the point moves a quarter turn about the centre at the same distance
    r1 = px[0] - 100.0
    r2 = px2[0] - 100.0
    assert np.linalg.norm(r1) == pytest.approx(np.linalg.norm(r2))
    assert abs(r1 @ r2) < 1e-9


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_unrotate_pixels_inverts_rotate_image(k):
    w, h = 7, 5
    img = np.zeros((h, w), dtype=np.uint8)
    img[1, 4] = 255  # row 1, column 4: centre at u = 4.5, v = 1.5
    rot = rotate_image(img, k)
    i, j = np.argwhere(rot == 255)[0]
    back = unrotate_pixels(np.array([[j + 0.5, i + 0.5]]), k, w, h)
    np.testing.assert_allclose(back, [[4.5, 1.5]])
