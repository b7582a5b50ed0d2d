"""The shipped MediaPipe -> landmark-code table."""

from pathlib import Path

import numpy as np

from app.detect.mapping import EX_L, EX_R, default_table
from app.io.meshes import read_mesh
from app.model.catalog import default_catalog

CANONICAL = Path(__file__).parents[1] / "data" / "meshes" / "mediapipe_canonical_face_model.obj"


def test_table_codes_are_catalog_codes_and_canonical_is_mediapipes():
    table = default_table()
    cat = default_catalog()
    assert set(table.codes) <= set(cat.codes)
    assert {"ex_r", "ex_l", "n", "sn", "prn", "ch_r", "ch_l"} <= set(table.codes)
    mesh = read_mesh(CANONICAL)
    np.testing.assert_allclose(table.canonical, mesh.vertices, atol=1e-6)
    # the subject's right eye corner is MediaPipe's 33, on the -x side of the canonical face
    assert table.canonical[EX_R, 0] < 0 < table.canonical[EX_L, 0]


def test_paired_codes_map_to_mirrored_points():
    table = default_table()
    cat = default_catalog()
    pts = table.combine(table.canonical)
    where = dict(zip(table.codes, pts, strict=True))
    for code in table.codes:
        partner = cat.mirror_of(code)
        if partner and partner in where:
            mirrored = where[partner] * np.array([-1.0, 1, 1])
            assert np.linalg.norm(where[code] - mirrored) < 0.6, code  # canonical iod ~ 8.9


def test_table_follows_landmarks_placed_on_the_base_face(tmp_path):
    import json

    from app.detect.mapping import TABLE_PATH, _from_base_landmarks
    from app.model.landmarks import LandmarkSet, project_to_surface, save_landmarks
    from tests.conftest import landmark_points

    mesh = read_mesh(CANONICAL)
    pts = landmark_points(mesh)
    codes = list(pts)
    sps = project_to_surface(mesh, np.array([pts[c] for c in codes]))
    path = tmp_path / "base_face.landmarks.json"
    save_landmarks(path, LandmarkSet(points=dict(zip(codes, sps, strict=True))))
    doc = json.loads(TABLE_PATH.read_text())
    table = _from_base_landmarks(doc, path)
    assert table is not None and set(table.codes) == set(codes)
    np.testing.assert_allclose(
        table.combine(mesh.vertices, codes), [pts[c] for c in codes], atol=1e-5
    )
    # landmarks that are not on this face (another model's) are not taken
    far = LandmarkSet(
        points={c: type(sp)(sp.point * 3.0 + 40.0) for c, sp in zip(codes, sps, strict=True)}
    )
    save_landmarks(path, far)
    assert _from_base_landmarks(doc, path) is None
