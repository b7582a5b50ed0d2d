"""Zones carried from the library's base by the landmark map, and the base landmarks the
library stores for it."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from app.core.errors import DocumentError
from app.core.mesh import TriMesh
from app.model.catalog import default_catalog
from app.model.cloning import (
    CloneOptions,
    NeutralValues,
    apply_expression,
    clone_expression,
    landmark_map,
    place_zones,
    record_library,
)
from app.model.library import library_from_dict, load_library, save_library

from ..conftest import landmark_points, make_character, similarity

RULES = CloneOptions(placement="rules")
EXACT = CloneOptions(map_smoothing=0.0, map_within=float("inf"))  # through every landmark


@pytest.fixture()
def recorded(base, small_library):
    return record_library(small_library, base)[0]


def _bent_target(face_mesh, name="bent"):
    """Another face: stretched, its mouth corners and brows moved (not a similarity)."""
    stretch = np.array([1.12, 0.93, 1.05])
    v = face_mesh.vertices * stretch
    v = v + 0.04 * np.stack([np.sin(3 * v[:, 1]), 0.5 * v[:, 0] ** 2, np.zeros(len(v))], 1)
    mesh = TriMesh(v, face_mesh.faces, name)
    ids = {c: None for c in landmark_points(face_mesh)}
    from ..conftest import MEDIAPIPE_IDS

    pts = {c: v[i] for c, i in MEDIAPIPE_IDS.items() if c in ids}
    pts["sto"] = 0.5 * (v[13] + v[14])
    return make_character(mesh, pts, name)


def test_record_library_stores_the_base_landmarks_in_frame_iod_units(base, recorded):
    assert set(recorded.base_landmarks) == set(base.landmarks)
    frame = base.frame
    for code, p in recorded.base_landmarks.items():
        np.testing.assert_allclose(
            frame.point_to_model(np.array(p) * frame.scale), base.point(code)
        )
    assert recorded.base_landmarks["ex_l"] == pytest.approx((0.5, 0.0, 0.0), abs=1e-12)
    # the same numbers for a moved, scaled copy of the base
    pts = {c: similarity(p) for c, p in landmark_points(base.mesh).items()}
    copy = make_character(TriMesh(similarity(base.mesh.vertices), base.mesh.faces), pts, "copy")
    again = record_library(recorded, copy)[0]
    for code, p in again.base_landmarks.items():
        np.testing.assert_allclose(p, recorded.base_landmarks[code], atol=1e-9)


def test_base_landmarks_round_trip_and_older_libraries_keep_the_rules(
    tmp_path, base, recorded, face_mesh
):
    path = tmp_path / "lib.json"
    save_library(path, recorded)
    doc = json.loads(path.read_text())
    assert set(doc["base"]["landmarks"]) == set(base.landmarks)
    loaded = load_library(path)
    assert loaded.base_landmarks == recorded.base_landmarks  # exact through JSON
    # an older library: no base landmarks, loaded as before, placed by the rules
    del doc["base"]["landmarks"]
    older = library_from_dict(doc, "older", default_catalog())
    assert older.base_landmarks == {}
    assert "landmarks" not in older.to_dict()["base"]
    target = _bent_target(face_mesh)
    assert landmark_map(older, target) is None
    expr = older.expression("smile")
    for solve in (False, True):
        old = clone_expression(expr, older, target, solve=solve)
        rules = clone_expression(expr, recorded, target, solve=solve, options=RULES)
        np.testing.assert_array_equal(old.vertices, rules.vertices)
        mapped = clone_expression(expr, recorded, target, solve=solve)
        assert not np.allclose(mapped.vertices, rules.vertices)


@pytest.mark.parametrize(
    "change, where, what",
    [
        (("zz", [0.0, 0.0, 0.0]), "$.base.landmarks.zz", "unknown landmark"),
        (("n", [0.0, float("nan"), 0.0]), "$.base.landmarks.n[1]", "finite"),
        (("n", [0.0, 1.0]), "$.base.landmarks.n", ""),
        (("n", [0.0, "a", 1.0]), "$.base.landmarks.n[1]", ""),
    ],
)
def test_base_landmarks_are_validated_at_their_json_path(recorded, change, where, what):
    doc = json.loads(json.dumps(recorded.to_dict()))
    doc["base"]["landmarks"][change[0]] = change[1]
    with pytest.raises(DocumentError) as err:
        library_from_dict(json.loads(json.dumps(doc)), "lib", default_catalog())
    assert where in str(err.value)
    assert what in str(err.value)


def test_on_the_base_the_map_is_the_identity(base, small_library, recorded):
    """Recording is unchanged, and so is every expression applied to the base."""
    without = replace(small_library, base_landmarks={})
    plain = record_library(without, base)[0]
    assert recorded.base_landmarks and not without.base_landmarks
    again = record_library(recorded, base)[0]  # recorded with base landmarks known
    for e in plain.expressions:
        other = again.expression(e.name)
        assert other.proportions.keys() == e.proportions.keys()
        for k, v in e.proportions.items():
            assert other.proportions[k] == pytest.approx(v, abs=1e-9)
        assert other.reached == e.reached and other.held == e.held
    assert landmark_map(recorded, base) is not None
    for e in recorded.expressions:
        mapped = apply_expression(e, base, recorded)
        rules = apply_expression(e, base, recorded, options=RULES)
        np.testing.assert_allclose(mapped, rules, atol=1e-9 * base.frame.scale)


def test_mapped_zones_sit_where_the_target_landmarks_say(recorded, face_mesh):
    target = _bent_target(face_mesh)
    values = NeutralValues(target, recorded)
    expr = recorded.expression("smile")
    exact = place_zones(expr, recorded, target, values, EXACT)
    mapped = place_zones(expr, recorded, target, values)  # the shipped map is smoothed
    rules = place_zones(expr, recorded, target, values, RULES)
    iod = target.frame.scale
    for rule, ze, zm, zr in zip(expr.zones, exact, mapped, rules, strict=True):
        if not any(rule.centre.offset):  # on landmarks: the unsmoothed map interpolates them
            np.testing.assert_allclose(ze.center, zr.center, atol=1e-9 * iod)
            assert np.linalg.norm(zm.center - zr.center) < 0.05 * iod
        assert zm.metric is not None
    # scale and tilt act on the placed zone as on a rule's
    params = [(2.0, (0.1, -0.2))] * len(expr.zones)
    scaled = place_zones(expr, recorded, target, values, params=params, intensity=0.5)
    for z0, z1 in zip(mapped, scaled, strict=True):
        if z0.motion == "line":
            assert np.linalg.norm(z1.translation) == pytest.approx(np.linalg.norm(z0.translation))
            cos = z0.translation @ z1.translation / np.linalg.norm(z0.translation) ** 2
            assert cos == pytest.approx(1.0 / np.sqrt(1 + 0.05), rel=1e-9)
        else:
            assert z1.angle == pytest.approx(z0.angle)


def test_a_target_without_most_base_landmarks_is_placed_by_its_rules(recorded, face_mesh):
    target = _bent_target(face_mesh)
    keep = {"ex_r", "ex_l", "n", "sn", "ch_r", "ch_l", "ls", "li", "sto"}
    few = make_character(
        target.mesh, {c: target.point(c) for c in target.landmarks if c in keep}, "few"
    )
    assert landmark_map(recorded, few) is None
    assert landmark_map(recorded, target) is not None
    assert landmark_map(recorded, target, RULES) is None
    with pytest.raises(ValueError, match="placement"):
        landmark_map(recorded, target, CloneOptions(placement="nearest"))


def test_a_target_far_from_the_base_shape_is_placed_by_its_rules(recorded, face_mesh):
    from app.model.cloning.placement import shape_misfit

    target = _bent_target(face_mesh)
    codes = list(recorded.base_landmarks)
    src = np.array([recorded.base_landmarks[c] for c in codes])
    misfit = shape_misfit(src, np.array([target.point(c) for c in codes])) / target.frame.scale
    assert 0 < misfit < 1
    assert landmark_map(recorded, target, CloneOptions(map_within=2 * misfit)) is not None
    assert landmark_map(recorded, target, CloneOptions(map_within=misfit / 2)) is None
    # a similar copy has no misfit at all
    pts = {c: similarity(p) for c, p in landmark_points(face_mesh).items()}
    copy = make_character(TriMesh(similarity(face_mesh.vertices), face_mesh.faces), pts, "c")
    assert landmark_map(recorded, copy, CloneOptions(map_within=1e-6)) is not None


def test_an_unrecorded_expression_is_placed_by_its_rules(recorded, small_library, face_mesh):
    """The base landmarks say where the recorded expressions were authored, not a new rule."""
    target = _bent_target(face_mesh)
    fresh = replace(recorded, expressions=small_library.expressions)  # no proportions
    expr = fresh.expression("smile")
    np.testing.assert_array_equal(
        apply_expression(expr, target, fresh), apply_expression(expr, target, fresh, options=RULES)
    )
