"""What will go wrong before cloning: each finding of the diagnosis, and the checklist."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.mesh import TriMesh
from app.core.resources import DEFAULT_LIBRARY, RESOURCES
from app.jobs import load_character
from app.model.character import Character
from app.model.diagnosis import ASYMMETRY, FAR_OFF_SURFACE, breaking, diagnose
from app.model.landmarks import SurfacePoint
from app.model.library import load_library
from app.model.proposals import checklist

MODELS = RESOURCES / "models"


@pytest.fixture(scope="module")
def library():
    return load_library(DEFAULT_LIBRARY)


@pytest.fixture(scope="module")
def cat():
    return load_character(MODELS / "cat_head.obj")


def _kinds(findings):
    return {(f.kind, f.severity) for f in findings}


@pytest.mark.parametrize("model", ["cat_head", "lee_perry_smith"])
def test_closed_eyes_and_mouth_are_flagged_and_the_opened_ones_are_not(model, library):
    closed = diagnose(load_character(MODELS / "source" / f"{model}_closed.obj"), library)
    shut = {f.message.split(" closed")[0]: f for f in closed if f.kind == "closed_opening"}
    assert set(shut) == {"right eye", "left eye", "mouth"}
    assert all(f.cure == "cut_openings" and f.breaks for f in shut.values())
    assert "eye_blink_right" in shut["right eye"].expressions
    assert "eye_blink_right" not in shut["left eye"].expressions
    assert "jaw_open" in shut["mouth"].expressions and "ps_r" in shut["right eye"].message
    opened = diagnose(load_character(MODELS / f"{model}.obj"), library)
    assert not [f for f in opened if f.kind in ("closed_opening", "off_margins")]
    assert not [f for f in opened if f.breaks]


def test_a_hole_beside_landmarks_not_on_its_margins_is_a_warning(library):
    """Suzanne's eye sockets are holes, but ps/pi sit on the lids beside them."""
    found = diagnose(load_character(MODELS / "suzanne.obj"), library)
    off = [f for f in found if f.kind == "off_margins"]
    assert len(off) == 2 and all(f.severity == "warning" and f.cure is None for f in off)
    assert not [f for f in found if f.kind == "closed_opening"]


def _moved(char: Character, code: str, offset) -> Character:
    lms = char.landmarks.copy()
    sp = lms[code]
    lms.set(code, SurfacePoint(sp.point + np.asarray(offset), sp.triangle, sp.barycentric))
    return Character(char.mesh, lms, char.name)


def test_a_landmark_moved_off_the_surface_is_flagged(cat, library):
    assert not [f for f in diagnose(cat, library) if f.kind == "off_surface"]
    iod = cat.frame.scale
    normal = cat.mesh.face_normals[cat.landmarks["ls"].triangle]
    near = diagnose(_moved(cat, "ls", 0.12 * iod * normal), library)
    (f,) = [f for f in near if f.kind == "off_surface"]
    assert f.landmarks == ("ls",) and f.severity == "warning" and "ls is" in f.message
    far = diagnose(_moved(cat, "ls", 2 * FAR_OFF_SURFACE * iod * normal), library)
    (f,) = [f for f in far if f.kind == "off_surface"]
    assert f.breaks and "jaw_open" in f.expressions


def test_a_landmark_on_the_wrong_side_is_flagged(cat, library):
    lms = cat.landmarks.copy()
    lms.set("ch_r", cat.landmarks["ch_l"])
    lms.set("ch_l", cat.landmarks["ch_r"])
    found = diagnose(Character(cat.mesh, lms, cat.name), library)
    wrong = {f.landmarks[0]: f for f in found if f.kind == "wrong_side"}
    assert set(wrong) == {"ch_r", "ch_l"}
    assert wrong["ch_r"].breaks and "smile" in wrong["ch_r"].expressions
    assert "subject's left" in wrong["ch_r"].message


def test_strong_asymmetry_is_flagged(cat, library):
    assert not [f for f in diagnose(cat, library) if f.kind == "asymmetry"]
    down = -cat.frame.axis("y") * 3 * ASYMMETRY * cat.frame.scale
    found = diagnose(_moved(cat, "go_l", down), library)
    asym = [f for f in found if f.kind == "asymmetry"]
    assert asym and any(f.landmarks == ("go_r", "go_l") for f in asym)
    assert all(f.severity == "warning" for f in asym)


def test_a_stray_vertex_and_a_second_part_are_flagged(cat, library):
    mesh = cat.mesh
    n = mesh.n_vertices
    far = mesh.vertices.max(axis=0) + 1.0
    tetra = far + 0.1 * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    vertices = np.vstack([mesh.vertices, tetra, [far + 5.0]])  # the last: no face uses it
    faces = np.vstack([mesh.faces, n + np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])])
    char = Character(TriMesh(vertices, faces, "cat+"), cat.landmarks, "cat+")
    found = diagnose(char, library)
    loose = [f for f in found if f.kind == "loose_vertices"]
    assert len(loose) == 1 and loose[0].message.startswith("1 loose vertices")
    parts = [f for f in found if f.kind == "separate_parts"]
    assert len(parts) == 1 and parts[0].message.startswith("2 separate parts")
    assert not parts[0].breaks  # no landmark on the second part
    assert not [f for f in diagnose(cat, library) if f.kind in ("loose_vertices", "separate_parts")]


def test_the_checklist_carries_the_findings_that_break_an_expression(library):
    char = load_character(MODELS / "source" / "cat_head_closed.obj")
    findings = diagnose(char, library)
    items = {i.expression: i for i in checklist(library, char.landmarks, None, findings)}
    assert items["eye_blink_left"].ready and not items["eye_blink_left"].sound
    assert any("left eye closed" in m for m in items["eye_blink_left"].findings)
    assert items["brow_raise"].sound  # no opening needed
    assert [f.message for f in breaking(findings, "jaw_open")] == list(items["jaw_open"].findings)
