"""Detection end to end: render, MediaPipe, cast back, gate.

The rule the gates exist for: a face seen upside down, sideways or obliquely gives the right
landmarks or "not detected", and a cartoon or an animal gives "not detected", never garbage.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("mediapipe")

from app.core.mesh import TriMesh  # noqa: E402
from app.core.progress import Cancelled
from app.detect.landmarker import FaceLandmarker  # noqa: E402
from app.detect.mapping import default_table  # noqa: E402
from app.detect.pipeline import detect  # noqa: E402
from app.io.meshes import read_mesh  # noqa: E402
from app.render.detection import DetectionRenderer  # noqa: E402

MESHES = Path(__file__).parents[1] / "data" / "meshes"


@pytest.fixture(scope="module")
def landmarker():
    with FaceLandmarker() as lm:
        yield lm


@pytest.fixture(scope="module")
def canonical():
    return read_mesh(MESHES / "mediapipe_canonical_face_model.obj")


def _truth(mesh_vertices):
    """Where each code is on the canonical face (the table's own definition)."""
    table = default_table()
    return dict(zip(table.codes, table.combine(mesh_vertices), strict=True))


def _run(mesh, landmarker, **kw):
    with DetectionRenderer(mesh.vertices, mesh.faces, 320) as r:
        return detect(mesh, r, landmarker, **kw)


def _errors(det, truth):
    iod = np.linalg.norm(truth["ex_r"] - truth["ex_l"])
    return {c: float(np.linalg.norm(sp.point - truth[c])) / iod for c, sp in det.points.items()}


@pytest.fixture(scope="module")
def upright(canonical, landmarker):
    det = _run(canonical, landmarker)
    assert det.detected, det.message
    return det


def test_detects_the_canonical_face_accurately(canonical, upright):
    det = upright
    assert det.message.startswith("detected")
    err = _errors(det, _truth(canonical.vertices))
    assert len(err) >= 0.9 * len(default_table().codes)
    # MediaPipe itself is off by up to 0.3 iod at the face's outline (zygion, gonion)
    assert np.mean(list(err.values())) < 0.08
    for code in ("ex_r", "ex_l", "en_r", "en_l", "prn", "ch_r", "ch_l", "ls", "li"):
        assert err[code] < 0.06, code
    assert set(det.confidence) == set(det.points)
    assert all(0.0 <= c <= 1.0 for c in det.confidence.values())
    for sp in det.points.values():  # on the surface: triangle and weights agree with the point
        corners = canonical.vertices[canonical.faces[sp.triangle]]
        np.testing.assert_allclose(sp.barycentric @ corners, sp.point, atol=1e-9)


@pytest.mark.parametrize(
    "name, rotation",
    [
        ("upside down", Rotation.from_euler("z", 180, degrees=True)),
        ("on its side", Rotation.from_euler("z", -90, degrees=True)),
        ("oblique", Rotation.from_euler("xyz", [40, 35, 20], degrees=True)),
    ],
)
def test_turned_face_is_correct_or_not_detected(canonical, landmarker, upright, name, rotation):
    """Correct = where the upright face's detection puts each landmark, turned along."""
    rot = rotation.as_matrix()
    turned = TriMesh(canonical.vertices @ rot.T + 5.0, canonical.faces, name)
    det = _run(turned, landmarker)
    if det.detected:
        iod = np.linalg.norm(upright.points["ex_r"].point - upright.points["ex_l"].point)
        err = {
            c: np.linalg.norm((sp.point - 5.0) @ rot - upright.points[c].point) / iod
            for c, sp in det.points.items()
            if c in upright.points
        }
        assert len(err) >= 0.9 * len(upright.points)
        assert max(err.values()) < 0.15, (name, det.message, max(err, key=err.get))
        assert np.mean(list(err.values())) < 0.03, (name, det.message)
    else:
        assert det.message.startswith("not detected") and not det.points


def test_upside_down_face_is_found_by_the_view_search(canonical, landmarker):
    rot = Rotation.from_euler("x", 180, degrees=True).as_matrix()  # upside down, facing -z
    det = _run(TriMesh(canonical.vertices @ rot.T, canonical.faces, "flipped"), landmarker)
    assert det.detected, det.message


@pytest.mark.parametrize("name", ["suzanne.obj", "cow_head.obj"])
def test_cartoon_and_animal_are_not_detected(landmarker, name):
    det = _run(read_mesh(MESHES / name), landmarker)
    assert not det.detected, det.message
    assert det.message.startswith("not detected")
    assert det.points == {} and det.confidence == {}


def test_progress_reports_and_can_cancel(canonical, landmarker):
    seen = []
    det = _run(canonical, landmarker, progress=lambda d, t, label: seen.append((d, t, label)))
    assert det.detected and seen and seen[-1][0] == seen[-1][1]
    with pytest.raises(Cancelled):
        _run(canonical, landmarker, progress=lambda d, t, label: False)
