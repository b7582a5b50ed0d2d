"""Whether a clone reads, in words: each branch of the verdict, and the report's fields."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.model.cloning import CloneResult, MeasureResidual, verdict
from app.model.cloning.verdicts import BROKEN_MISS, WEAK_MISS, measure_words

TOL = 0.01


def _m(name, stored, achieved, role="reached", refused=""):
    return MeasureResidual(name, "distance", stored, stored, achieved, TOL, refused, role)


def _result(*measures, **extra) -> CloneResult:
    r = CloneResult("x", np.zeros((1, 3)), [], list(measures), 0.0, 0)
    for k, v in extra.items():
        object.__setattr__(r, k, v)
    return r


def test_within_a_few_tolerances_it_reads():
    # the intent (eye opening, -94 %) reached, a side effect 3 tolerances off
    v = verdict(_result(_m("eye_opening_r", 0.06, 0.062), _m("brow_height_r", 1.02, 1.05)))
    assert v.word == "reads" and v.reasons == []
    assert v.text() == "reads"


def test_a_side_effect_far_out_makes_it_weak_weighted_as_the_solve_weights_it():
    # a side effect (changes 2 tolerances on the base: weight 0.3) off by 30 tolerances
    off = 1.02 + 30 * TOL
    v = verdict(_result(_m("eye_opening_r", 0.06, 0.06), _m("brow_height_r", 1.02, off)))
    assert v.word == "weak" and v.reasons == ["brow height (right) 30.0x tolerance"]
    # ... but off by 15 it is 4.5 weighted tolerances: still reads
    assert verdict(_result(_m("brow_height_r", 1.02, 1.17))).word == "reads"
    # a salient measure (full weight) off by a little more than WEAK_MISS
    miss = (WEAK_MISS + 0.5) * TOL
    v = verdict(_result(_m("mouth_width", 1.3, 1.3 - miss)))
    assert v.word == "weak" and v.reasons == [f"mouth width {WEAK_MISS + 0.5:.1f}x tolerance"]


def test_a_reached_measure_that_cannot_be_evaluated_makes_it_weak():
    v = verdict(_result(_m("mouth_width", 1.3, float("nan"), refused="zero on the target")))
    assert v.word == "weak" and v.reasons == ["mouth width not measurable here"]


def test_held_measures_do_not_count():
    assert verdict(_result(_m("nose_width", 1.0, 1.5, role="held"))).word == "reads"


def test_the_intent_missed_badly_is_broken():
    # the brow raise: the base's inner brow height rises 80 %, the clone only 8 %
    v = verdict(_result(_m("inner_brow_height_r", 1.8, 1.064), _m("brow_gap", 1.02, 1.02)))
    assert v.word == "broken"
    assert v.reasons == ["inner brow height (right) reaches 8 % of its change (73.6x tolerance)"]
    # missing more than BROKEN_MISS tolerances but less than half the change is not broken
    v = verdict(_result(_m("inner_brow_height_r", 1.8, 1.8 - 2 * BROKEN_MISS * TOL)))
    assert v.word == "weak"
    # a measure the expression changes much less than its largest is not its intent
    v = verdict(_result(_m("eye_opening_r", 0.06, 0.06), _m("cheek_height_r", 1.2, 1.0)))
    assert v.word == "weak"


@dataclass
class _Counted:
    residuals: list
    folded_triangles: int | None = None
    intersecting_triangles: int | None = None
    crossings_at_openings: int | None = None
    folds_at_openings: int = 0


def test_folds_at_the_corners_of_the_openings_are_weak_elsewhere_broken():
    fine = [_m("eye_opening_r", 0.06, 0.06)]
    v = verdict(_Counted(fine, 3, 0, 0, folds_at_openings=3))
    assert v.word == "weak" and v.reasons == [
        "3 triangles folded at the corners of the lips or lids"
    ]
    v = verdict(_Counted(fine, 5, 0, 0, folds_at_openings=3))
    assert v.word == "broken" and v.reasons[0] == "2 folded triangles"


def test_folds_and_intersections_are_broken_when_counted_and_ignored_when_not():
    fine = [_m("eye_opening_r", 0.06, 0.06)]
    assert verdict(_Counted(fine)).word == "reads"  # not counted (None)
    assert verdict(_Counted(fine, 0, 0)).word == "reads"
    v = verdict(_Counted(fine, 12, 1))
    assert v.word == "broken" and v.reasons == ["12 folded triangles", "1 intersecting triangle"]


def test_lips_or_lids_pressing_through_each_other_are_weak_and_piercing_elsewhere_broken():
    fine = [_m("eye_opening_r", 0.06, 0.06)]
    v = verdict(_Counted(fine, 0, 15, 15))
    assert v.word == "weak"
    assert v.reasons == ["15 triangles of the lips or lids pass through each other"]
    v = verdict(_Counted(fine, 0, 15, 10))
    assert v.word == "broken" and v.reasons[0] == "5 intersecting triangles"


def test_crossings_are_placed_at_the_openings_where_lips_and_lids_meet(base):
    """The surface check counts a crossing on the lip line as the lips meeting, and one on
    the forehead as piercing."""
    from app.model.cloning.clone import AT_OPENING, _distance_to_lines

    iod = base.frame.scale
    on_lips = base.point("sto")
    forehead = base.point("g") + 0.5 * iod * base.frame.axis("y")
    d = _distance_to_lines(np.array([on_lips, forehead]), base) / iod
    assert d[0] < 1e-9 and d[1] > AT_OPENING


def test_the_report_carries_the_verdict_and_its_reasons():
    d = _result(_m("mouth_width", 1.3, 1.2)).to_dict()
    assert d["verdict"] == "weak" and d["reasons"] == ["mouth width 10.0x tolerance"]
    assert measure_words("lip_line_tilt") == "lip line tilt"
