"""The overlay and camera geometry of :mod:`app.ui.scene` (plain numpy, no window), and the
rule that the application's objects talk through public members only."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from app.model.landmarks import SurfacePoint
from app.ui import scene

UI = Path(__file__).resolve().parents[2] / "app" / "ui"


def test_landmarks_ride_the_displayed_corners_of_their_triangle():
    faces = np.array([[0, 1, 2]])
    shown = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0]])
    normals = np.array([[0.0, 0, 1], [0, 0, 1], [0, 1, 0]])
    lms = {
        "a": SurfacePoint(np.array([9.0, 9, 9]), 0, np.array([0.5, 0.25, 0.25])),
        "b": SurfacePoint(np.array([1.0, 2, 3]), None, None),
    }
    codes, pts, nrm = scene.landmark_frame(lms, faces, shown, normals)
    assert codes == ["a", "b"]
    np.testing.assert_allclose(pts[0], [0.5, 0.5, 0.0])
    np.testing.assert_allclose(nrm[0], [0.0, 0.25, 0.75])
    np.testing.assert_allclose(pts[1], [1.0, 2.0, 3.0])  # off the surface: where it is
    np.testing.assert_allclose(nrm[1], 0.0)
    np.testing.assert_allclose(
        scene.unit_rows(np.array([[0.0, 3, 4], [0, 0, 0]])), [[0, 0.6, 0.8], [0, 0, 0]]
    )


def test_arc_runs_from_one_direction_to_the_other_at_the_radius():
    c = np.array([1.0, 1, 1])
    a = scene.arc(c, [2.0, 0, 0], [0, 0, 5.0], 0.5, n=9)
    np.testing.assert_allclose(a[0], c + [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(a[-1], c + [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(a - c, axis=1), 0.5)
    assert scene.arc(c, [1.0, 0, 0], [3.0, 0, 0], 1.0) is None  # no plane to turn in


def test_cameras_face_the_front_and_link_in_each_frame():
    axes = np.eye(3)
    pts = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0], [2, 2, 0]])
    pos, focal, up, angle = scene.front_camera(axes, pts, np.zeros((1, 3)))
    np.testing.assert_allclose(focal, [1, 1, 0])
    np.testing.assert_allclose(pos, [1, 1, 4 * np.sqrt(2)])
    np.testing.assert_allclose(up, [0, 1, 0])
    assert angle == 30.0
    turn = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # rows: the other face's axes
    src = (np.zeros(3), axes, 1.0)
    dst = (np.array([10.0, 0, 0]), turn, 2.0)
    p, f, u, a = scene.linked_camera(
        src, dst, (np.array([0.0, 0, 4]), np.zeros(3), np.array([0.0, 1, 0]), 30.0)
    )
    np.testing.assert_allclose(f, [10, 0, 0])
    np.testing.assert_allclose(p, [10, 0, 8])  # twice as far from a face twice the size
    np.testing.assert_allclose(u, turn[1])  # "up" is the other face's up
    assert a == 30.0


def test_no_reach_into_another_objects_private_members():
    """``x._name`` only for ``self`` (a panel offers a method or a signal instead)."""
    reach = re.compile(r"(?<![\w.])(?!self\b)([A-Za-z_][\w.]*)\._[a-z]\w*")
    found = []
    for path in sorted(UI.rglob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            for m in reach.finditer(code):
                found.append(f"{path.relative_to(UI)}:{n}: {m.group(0)}")
            found += [
                f"{path.relative_to(UI)}:{n}: {m}"
                for m in re.findall(r"\bself\.\w+\._[a-z]\w*", code)
            ]
    assert not found, "\n".join(found)
