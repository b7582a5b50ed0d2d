"""How far the cloning solve may move a zone (``app.model.cloning.reach``): no farther than
the feature it is centred on allows, whatever the stored proportions ask."""

from __future__ import annotations

import numpy as np
import pytest

import app.model.cloning.clone as clone_module
from app.core.resources import DEFAULT_BASE_MESH, DEFAULT_LIBRARY
from app.jobs import load_character
from app.model.cloning import clone_expression
from app.model.cloning.placement import place_zones
from app.model.cloning.probe import NeutralValues
from app.model.cloning.reach import (
    FEATURE_REACH,
    centre_travel,
    feature_measure,
    zone_reach,
)
from app.model.library import load_library


def test_each_landmark_belongs_to_its_feature_measure():
    assert feature_measure("pg") == "lower_face_height"
    assert feature_measure("ch_r") == "lower_face_height"
    assert feature_measure("ps_l") == "eye_width_l"
    assert feature_measure("brm_r") == "eye_width_r"
    assert feature_measure("prn") == "nose_width"
    assert feature_measure("nope") is None
    assert zone_reach("nope", {}) == np.inf
    assert zone_reach("pg", {}) == np.inf  # no such measure: no reach, only the scale bounds
    assert zone_reach("pg", {"lower_face_height": 2.0}) == 2.0 * FEATURE_REACH["lower_face_height"]


@pytest.fixture(scope="module")
def base_and_library():
    return load_character(DEFAULT_BASE_MESH, None, "base"), load_library(DEFAULT_LIBRARY)


def _exaggerated(expr, factor):
    """``expr`` asking ``factor`` times its stored change of every length it reaches."""
    props = dict(expr.proportions)
    for n in expr.reached:
        props[n] = 1.0 + factor * (props[n] - 1.0)
    return expr.with_proportions(props, expr.reached, expr.held)


def _travel_over_reach(expr, library, char, params) -> float:
    values = NeutralValues(char, library)
    zones = place_zones(expr, library, char, values, params=params)
    return max(
        centre_travel(z) / zone_reach(rule.centre.landmarks[0], values)
        for rule, z in zip(expr.zones, zones, strict=True)
    )


def test_a_jaw_asked_to_open_ten_times_as_far_stops_at_the_lower_face_height(
    base_and_library, monkeypatch
):
    base, library = base_and_library
    asked = _exaggerated(library.expression("jaw_open"), 10.0)
    bounded = clone_expression(asked, library, base)
    assert _travel_over_reach(asked, library, base, bounded.params) <= 1.0 + 1e-9
    # the bound is what stops it: without it the same solve carries the chin farther
    monkeypatch.setattr(clone_module, "scale_limits", lambda e, z, v: np.full(len(z), np.inf))
    free = clone_expression(asked, library, base)
    assert _travel_over_reach(asked, library, base, free.params) > 1.2


def test_the_recorded_expressions_keep_their_motion_on_their_own_base(base_and_library):
    """The reach leaves every bundled expression its own amounts on the base (headroom)."""
    base, library = base_and_library
    values = NeutralValues(base, library)
    for expr in library.expressions:
        if expr.proportions:
            zones = place_zones(expr, library, base, values)
            limits = clone_module.scale_limits(expr, zones, values)
            assert limits.min() > 1.2, expr.name
