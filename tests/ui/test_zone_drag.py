"""The rules a handle drag implies (app.ui.zone_drag, no Qt): each handle put back where it
is keeps the rule's effect, and moved by a known amount changes exactly its own value."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.model.character import Character
from app.model.cloning import NeutralValues
from app.ui import zone_drag
from tests.ui.conftest import make_project


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    project = make_project(tmp_path_factory.mktemp("drag"), with_target=False)
    char = Character(project.base.mesh, project.base.landmarks, "base")
    lib = project.library
    return char, NeutralValues(char, lib), lib


def test_each_handle_put_back_where_it_is_keeps_the_zone(setup):
    char, values, lib = setup
    for name in ("smile", "jaw_open"):
        for rule in lib.expression(name).zones:
            at = zone_drag.handle_points(char, values, rule)
            for kind, point in at.items():
                new = zone_drag.MOVES[kind](char, values, rule, point)
                again = zone_drag.handle_points(char, values, new)
                for k in at:
                    assert np.allclose(again[k], at[k], atol=1e-3 * char.frame.scale), (kind, k)


def test_the_ring_scales_the_factor_of_the_same_measure(setup):
    char, values, lib = setup
    rule = lib.expression("smile").zones[0]
    at = zone_drag.handle_points(char, values, rule)
    far = at["centre"] + 2.0 * (at["ring"] - at["centre"])
    new = zone_drag.ring_moved(char, values, rule, far)
    assert new.radius.measure == rule.radius.measure
    assert new.radius.factor == pytest.approx(2 * rule.radius.factor, rel=1e-3)


def test_the_tip_sets_a_frame_direction_and_the_amount_in_its_measure(setup):
    char, values, lib = setup
    rule = lib.expression("smile").zones[0]
    c = char.resolve_point(rule.centre, values)
    up = char.frame.axes[1]
    unit = values[rule.amount.measure]
    new = zone_drag.tip_moved(char, values, rule, c + up * 0.3 * unit)
    assert new.direction.kind == "frame"
    assert np.allclose(new.direction.vector, (0.0, 1.0, 0.0), atol=1e-4)
    assert new.amount == type(rule.amount)(pytest.approx(0.3, abs=1e-4), rule.amount.measure)


def test_the_centre_snaps_onto_a_near_landmark_else_keeps_the_offset(setup):
    char, values, _ = setup
    p = char.point("prn")
    near = p + char.frame.axes[0] * 0.5 * zone_drag.SNAP_IOD * char.frame.scale
    assert zone_drag.centre_ref(char, values, near).landmarks == ("prn",)
    assert not any(zone_drag.centre_ref(char, values, near).offset)
    far = p + char.frame.axes[0] * 0.1 * char.frame.scale
    ref = zone_drag.centre_ref(char, values, far)
    assert np.allclose(char.resolve_point(ref, values), far, atol=1e-3 * char.frame.scale)
    assert any(ref.offset)


def test_the_arc_handle_sets_the_angle_about_the_axis(setup):
    char, values, lib = setup
    rule = lib.expression("jaw_open").zones[0]
    twice = zone_drag.handle_points(char, values, replace(rule, angle_deg=2 * rule.angle_deg))
    new = zone_drag.arc_moved(char, values, rule, twice["arc"])
    assert new.angle_deg == pytest.approx(2 * rule.angle_deg, abs=1e-3)
