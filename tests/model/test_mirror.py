"""Mirror images of zones and expressions (app.model.mirror): twice is the original, and on a
base that is its own mirror image the mirrored expression moves it into the mirror image of
the original's displacement."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from app.core.resources import DEFAULT_LIBRARY
from app.model.cloning import apply_expression, record_library
from app.model.library import library_from_dict, load_library
from app.model.mirror import mirror_expression, mirror_name, mirror_zone
from app.model.rules import Expression

from ..conftest import small_library_doc

REFLECT = np.array([-1.0, 1.0, 1.0])


@pytest.mark.parametrize(
    ("name", "mirrored"),
    [
        ("eyeBlinkLeft", "eyeBlinkRight"),
        ("mouthSmileRight", "mouthSmileLeft"),
        ("eye_blink_left", "eye_blink_right"),
        ("corner_r", "corner_l"),
        ("brow_up_l_inner", "brow_up_r_inner"),
        ("Brow.L", "Brow.R"),
        ("left eye, right brow", "right eye, left brow"),
        ("LEFT", "RIGHT"),
        ("jawOpen", "jawOpen"),
        ("bright rollers", "bright rollers"),  # no side inside another word
        ("mouth_roll", "mouth_roll"),
    ],
)
def test_mirror_name_swaps_the_sides(name, mirrored):
    assert mirror_name(name) == mirrored
    assert mirror_name(mirrored) == name


def _one_sided_doc() -> dict:
    """The small library plus an expression with every kind of rule part on one side: an
    offset across the face, a direction towards a landmark, an arc about a vertical axis, an
    ellipsoid, a plane restriction, and a radius scaled by a measure without a partner."""
    doc = small_library_doc()
    doc["measures"].append(
        {"name": "corner_across_r", "kind": "axial", "landmarks": ["ch_r", "sn"], "axis": "x"}
    )
    doc["expressions"].append(
        {
            "name": "sneer_right",
            "description": "the right upper lip up, the jaw turned right",
            "steps": 8,
            "zones": [
                {
                    "id": "lip_r",
                    "centre": {"landmark": "ch_r", "offset": [0.08, 0.05, 0.0]},
                    "radius": {"factor": 0.35, "measure": "brow_height_r"},
                    "shape": [1.2, 0.8, 1.0],
                    "falloff": "smoothstep",
                    "motion": {
                        "type": "line",
                        "direction": {"towards": "en_r"},
                        "amount": {"factor": 0.15, "measure": "corner_across_r"},
                    },
                    "restriction": {
                        "type": "plane",
                        "through": ["ch_r", "ch_l", "sn"],
                        "keep": "above",
                    },
                },
                {
                    "id": "jaw_turn",
                    "centre": {"landmark": "pg"},
                    "radius": {"factor": 1.1},
                    "falloff": "smoothstep",
                    "motion": {
                        "type": "arc",
                        "pivot": {"midpoint": ["t_r", "t_l"], "offset": [0.05, 0.0, 0.0]},
                        "axis": [0.2, 1.0, 0.1],
                        "angle_deg": 6,
                    },
                    "restriction": {
                        "type": "surface",
                        "closer_to": "li",
                        "than": "ls",
                        "within": {"factor": 1.0},
                        "centre": {"landmark": "sto"},
                    },
                },
            ],
        }
    )
    return doc


@pytest.fixture()
def one_sided(base):
    from app.model.catalog import default_catalog

    lib = library_from_dict(_one_sided_doc(), "test", default_catalog())
    recorded, _ = record_library(lib, base)
    return recorded


def _mirror_index(mesh):
    v = mesh.vertices
    dist, idx = cKDTree(v).query(v * REFLECT)
    assert dist.max() < 1e-9  # the canonical face is its own mirror image about x = 0
    return idx


def test_a_zone_is_mirrored_part_by_part(one_sided):
    rule = one_sided.expression("sneer_right").zones[1]
    m = mirror_zone(rule, one_sided)
    assert m.id == "jaw_turn"
    assert m.centre.landmarks == ("pg",)
    assert m.pivot.landmarks == ("t_l", "t_r")
    assert m.pivot.offset == (-0.05, 0.0, 0.0)
    assert m.axis == (0.2, -1.0, -0.1)  # an axis is a pseudovector
    assert m.angle_deg == rule.angle_deg
    assert m.restriction.landmarks == ("li", "ls")
    lip = mirror_zone(one_sided.expression("smile").zones[0], one_sided)
    assert lip.id == "corner_l"
    assert lip.centre.landmarks == ("ch_l",)
    assert lip.direction.vector == (0.5, 0.8, -0.2)


def test_a_zone_needing_a_measure_the_library_lacks_is_refused(one_sided):
    with pytest.raises(KeyError, match="brow_height_r"):
        mirror_zone(one_sided.expression("sneer_right").zones[0], one_sided)


def _unpartnered(lib) -> set[str]:
    """Measures whose mirrored landmarks (either order) no measure of the library has."""
    from app.model.cloning.symmetry import catalog_of, mirror_code

    cat = catalog_of()
    keys = {(m.kind, m.axis, m.landmarks) for m in lib.measures}
    out = set()
    for m in lib.measures:
        lm = tuple(mirror_code(c, cat) for c in m.landmarks)
        if (m.kind, m.axis, lm) not in keys and (m.kind, m.axis, lm[::-1]) not in keys:
            out.add(m.name)
    return out


@pytest.mark.parametrize("library_kind", ["small", "default"])
def test_mirroring_twice_gives_the_original(library_kind, one_sided):
    lib = one_sided if library_kind == "small" else load_library(DEFAULT_LIBRARY)
    for expr in lib.expressions:
        once = mirror_expression(expr, lib)
        lib1 = once.library(lib)
        twice = mirror_expression(once.expression, lib1)
        assert not twice.measures  # the partners exist now
        back = twice.expression
        if once.expression.name == f"{expr.name} mirrored":
            back = replace(back, name=expr.name)
        # Proportions of measures with no partner, which the expression neither reaches nor
        # holds, are dropped (nothing reads them); everything else comes back exactly.
        dropped = set(expr.proportions) - set(back.proportions)
        assert not dropped & (set(expr.reached) | set(expr.held)), expr.name
        assert dropped <= _unpartnered(lib), expr.name
        assert back.proportions == {k: v for k, v in expr.proportions.items() if k not in dropped}
        assert replace(back, proportions=expr.proportions) == expr, expr.name


def test_the_mirrored_expression_has_the_mirrored_names_and_measures(one_sided):
    m = mirror_expression(one_sided.expression("sneer_right"), one_sided)
    e = m.expression
    assert e.name == "sneer_left"
    assert e.description == "the left upper lip up, the jaw turned left"
    assert [z.id for z in e.zones] == ["lip_l", "jaw_turn"]
    # brow_height_r has no partner: one is made, on the mirrored landmarks.
    new = {d.name: d for d in m.measures}
    assert new["brow_height_l"].landmarks == ("en_l", "sci_l")
    # corner_across_r is an axial along x: its mirror image, ordered so that it has the
    # same sign (sn - ch_l along x is ch_r - sn's value on a symmetric face).
    assert new["corner_across_l"].landmarks == ("sn", "ch_l")
    assert e.zones[0].radius.measure == "brow_height_l"
    lib = m.library(one_sided)
    for key in ("corner_height_r", "corner_height_l"):
        other = "corner_height_l" if key.endswith("_r") else "corner_height_r"
        assert e.proportions[other] == one_sided.expression("sneer_right").proportions[key]
    assert set(e.reached) <= set(lib.measure_names())
    assert lib.base_neutral["brow_height_l"] == one_sided.base_neutral["brow_height_r"]


def _displacement(expr: Expression, base, lib) -> np.ndarray:
    return apply_expression(expr, base, lib) - base.mesh.vertices


@pytest.mark.parametrize("name", ["sneer_right", "brow_up_r", "smile", "jaw_open"])
def test_on_a_symmetric_base_the_mirror_moves_as_the_mirror_image(name, one_sided, base):
    original = one_sided.expression(name)
    m = mirror_expression(original, one_sided)
    lib = m.library(one_sided)
    d = _displacement(original, base, one_sided)
    dm = _displacement(m.expression, base, lib)
    idx = _mirror_index(base.mesh)
    assert np.abs(d).max() > 0.02 * base.frame.scale  # it moves the face
    expected = d[idx] * REFLECT
    np.testing.assert_allclose(dm, expected, atol=1e-9 * base.frame.scale)
    if name != "jaw_open" and name != "smile":
        # a one-sided expression: its mirror image is not itself
        assert np.abs(dm - d).max() > 0.01 * base.frame.scale


def test_the_recorded_proportions_match_a_record_of_the_mirror(one_sided, base):
    from app.model.cloning import record_expression

    m = mirror_expression(one_sided.expression("sneer_right"), one_sided)
    lib = m.library(one_sided)
    rec = record_expression(m.expression, base, lib).expression
    for k, v in m.expression.proportions.items():
        assert rec.proportions[k] == pytest.approx(v, abs=1e-9), k
    # It reaches what the mirror says, and besides only measures whose partner the library
    # did not have when the original was recorded (nobody measured that side then).
    assert set(m.expression.reached) <= set(rec.reached)
    assert set(rec.reached) - set(m.expression.reached) <= _unpartnered(one_sided)
