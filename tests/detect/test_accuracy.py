"""Detection accuracy on the shipped humans against their hand-placed landmarks.

The figures are those of docs/landmarking/README.md (benchmarks/bench_landmarks.py); the limits
asserted leave about 15 % of margin. MediaPipe's own outline points (ears, jaw angle, cheekbone
width, hairline, temples) were 0.17-0.35 iod off; they are derived from the other detected
landmarks instead (``detect(derive=True)``, the default).
"""

import numpy as np
import pytest

pytest.importorskip("mediapipe")

from app.core.resources import MODELS  # noqa: E402
from app.detect.landmarker import FaceLandmarker  # noqa: E402
from app.detect.pipeline import DERIVED_CODES, detect  # noqa: E402
from app.io.meshes import read_mesh  # noqa: E402
from app.model.landmark_rules import OUTLINE_CODES  # noqa: E402
from app.model.landmarks import load_landmarks  # noqa: E402
from app.render.detection import DetectionRenderer  # noqa: E402

#: model -> limit on the mean error per landmark (iod)
LIMITS = {"base_face": 0.031, "lee_perry_smith": 0.050}  # measured 0.028 / 0.048 (aim 0.05)


@pytest.fixture(scope="module")
def landmarker():
    with FaceLandmarker() as lm:
        yield lm


def _errors(det, truth):
    iod = float(np.linalg.norm(truth["ex_r"].point - truth["ex_l"].point))
    return {
        c: float(np.linalg.norm(sp.point - truth[c].point)) / iod
        for c, sp in det.points.items()
        if c in truth
    }


@pytest.mark.parametrize("stem", sorted(LIMITS))
def test_detection_accuracy_on_the_shipped_humans(landmarker, stem):
    mesh = read_mesh(MODELS / f"{stem}.obj")
    truth = load_landmarks(MODELS / f"{stem}.landmarks.json", mesh=mesh)
    with DetectionRenderer(mesh.vertices, mesh.faces) as r:
        det = detect(mesh, r, landmarker)
        raw = detect(mesh, r, landmarker, derive=False)
    assert det.detected and raw.detected, det.message
    assert set(det.points) == set(truth)  # every code, also those MediaPipe's rays miss
    assert set(det.derived) >= DERIVED_CODES
    assert "derived from the others" in det.message
    err, err_raw = _errors(det, truth), _errors(raw, truth)
    assert np.mean(list(err.values())) <= LIMITS[stem]
    outline, outline_raw = (
        np.mean([e[c] for c in OUTLINE_CODES if c in e]) for e in (err, err_raw)
    )
    assert outline <= 0.6 * outline_raw  # 0.17 -> 0.06 (base), 0.36 -> 0.13 (scan)
    # the hairline at the forehead-height norm: the scan's bald head 0.24 iod off before
    assert err["tr"] <= 0.1, err["tr"]
    # detected eye corners on the mesh's eye openings, nearer the hand-placed ones
    assert "moved onto the eye openings" in det.message
    for c in ("en_r", "en_l"):
        if c in raw.points:
            assert c in det.derived and err[c] <= err_raw[c] + 0.005, (c, err[c], err_raw[c])
    assert set(det.confidence) == set(det.points)
    assert all(0.0 <= c <= 1.0 for c in det.confidence.values())
    for sp in det.points.values():
        corners = mesh.vertices[mesh.faces[sp.triangle]]
        np.testing.assert_allclose(sp.barycentric @ corners, sp.point, atol=1e-9)
