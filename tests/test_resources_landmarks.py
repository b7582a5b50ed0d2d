"""The shipped models and their landmark files (resources/models) load and are consistent.

Every mesh is read with the project's reader and every landmark file with the project's
loader; the checks are the ones that make the files usable as default content: each landmark
is on its mesh's surface (and agrees with its own triangle and barycentric weights), the codes
come from the catalog, the base has all of them, the targets have at least the set the
expression rules need, pairs sit on their own side of the face and midline landmarks lie near
the mirror plane of the pairs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.deform.frame import face_frame
from app.io.meshes import read_mesh
from app.model.catalog import default_catalog
from app.model.landmarks import load_landmarks, project_to_surface

MODELS = Path(__file__).resolve().parents[1] / "resources" / "models"

BASE = "base_face"
TARGETS = ("lee_perry_smith", "suzanne", "cat_head")

#: What every target must have (DESIGN section 2 and the expression rules).
TARGET_REQUIRED = (
    "ex_r ex_l en_r en_l ps_r ps_l pi_r pi_l n g sn prn al_r al_l ch_r ch_l ls li sto pg gn "
    "sci_r sci_l brm_r brm_l brl_r brl_l chk_r chk_l zy_r zy_l go_r go_l"
).split()

ON_SURFACE_TOL = 1e-6  # x bounding-box diagonal
MIDLINE_TOL = 0.05  # x inter-ocular distance |ex_l - ex_r|


@pytest.fixture(scope="module")
def catalog():
    return default_catalog()


@pytest.fixture(scope="module", params=(BASE, *TARGETS))
def model(request, catalog):
    name = request.param
    mesh = read_mesh(MODELS / f"{name}.obj")
    landmarks = load_landmarks(MODELS / f"{name}.landmarks.json", catalog, mesh)
    return name, mesh, landmarks


def test_every_model_has_its_files():
    for name in (BASE, *TARGETS):
        assert (MODELS / f"{name}.obj").is_file(), name
        assert (MODELS / f"{name}.landmarks.json").is_file(), name
    assert (MODELS / "LICENSES.md").is_file()
    assert (MODELS / "README.md").is_file()


def test_landmarks_name_their_mesh(model):
    name, _, landmarks = model
    assert landmarks.mesh_name == f"{name}.obj"


def test_codes_are_in_the_catalog(model, catalog):
    _, _, landmarks = model
    unknown = [code for code in landmarks if code not in catalog]
    assert not unknown


def test_base_has_every_catalog_landmark(catalog):
    mesh = read_mesh(MODELS / f"{BASE}.obj")
    landmarks = load_landmarks(MODELS / f"{BASE}.landmarks.json", catalog, mesh)
    assert landmarks.missing() == []
    assert len(landmarks) == len(catalog) == 53


@pytest.mark.parametrize("name", TARGETS)
def test_targets_have_the_required_landmarks(name, catalog):
    mesh = read_mesh(MODELS / f"{name}.obj")
    landmarks = load_landmarks(MODELS / f"{name}.landmarks.json", catalog, mesh)
    assert landmarks.missing(TARGET_REQUIRED) == []


def test_landmarks_lie_on_the_surface(model):
    name, mesh, landmarks = model
    codes = list(landmarks)
    points = landmarks.points(codes)
    closest = np.array([sp.point for sp in project_to_surface(mesh, points)])
    distance = np.linalg.norm(closest - points, axis=1)
    tol = ON_SURFACE_TOL * mesh.bbox_diagonal
    off = {c: float(dd) for c, dd in zip(codes, distance, strict=True) if dd >= tol}
    assert not off, f"{name}: landmarks off the surface (tolerance {tol:.3g}): {off}"


def test_points_agree_with_their_triangles(model):
    name, mesh, landmarks = model
    tol = ON_SURFACE_TOL * mesh.bbox_diagonal
    for code, sp in landmarks.items():
        assert sp.triangle is not None, f"{name}: {code} is a free point"
        corners = mesh.vertices[mesh.faces[sp.triangle]]
        assert np.linalg.norm(sp.barycentric @ corners - sp.point) < tol, f"{name}: {code}"


def _mirror_plane(landmarks, catalog):
    """Unit normal (subject's right -> left) and offset of the pairs' mirror plane."""
    pairs = [
        (c, catalog.mirror_of(c))
        for c in landmarks
        if c.endswith("_r") and catalog.mirror_of(c) in landmarks
    ]
    right = landmarks.points([r for r, _ in pairs])
    left = landmarks.points([m for _, m in pairs])
    across = left - right
    normal = (across / np.linalg.norm(across, axis=1, keepdims=True)).sum(axis=0)
    normal /= np.linalg.norm(normal)
    offset = float(np.mean(((left + right) / 2) @ normal))
    return normal, offset, len(pairs)


def test_midline_landmarks_lie_near_the_mirror_plane(model, catalog):
    name, _, landmarks = model
    normal, offset, n_pairs = _mirror_plane(landmarks, catalog)
    assert n_pairs >= 10
    iod = float(np.linalg.norm(landmarks["ex_l"].point - landmarks["ex_r"].point))
    midline = [c for c in landmarks if catalog[c].side == "midline"]
    assert midline
    signed = {c: float(landmarks[c].point @ normal - offset) / iod for c in midline}
    off = {c: round(s, 4) for c, s in signed.items() if abs(s) >= MIDLINE_TOL}
    assert not off, f"{name}: midline landmarks off the mirror plane (x IOD): {off}"


def test_pairs_are_on_their_own_side(model, catalog):
    """The subject's right is on the right: ``_r`` on the negative side of the plane."""
    name, _, landmarks = model
    normal, offset, _ = _mirror_plane(landmarks, catalog)
    for code in landmarks:
        side = catalog[code].side
        if side == "midline":
            continue
        s = float(landmarks[code].point @ normal - offset)
        assert (s < 0) == (side == "right"), f"{name}: {code} is on the wrong side"


def test_face_frame_is_built_and_faces_out_of_the_face(model):
    name, mesh, landmarks = model
    p = {c: landmarks[c].point for c in ("ex_r", "ex_l", "sn", "n", "prn")}
    frame = face_frame(p["ex_r"], p["ex_l"], p["sn"], p["n"])
    # the nose tip is in front of the eyes: z (out of the face) points towards it
    assert (p["prn"] - frame.origin) @ frame.axis("z") > 0, name
