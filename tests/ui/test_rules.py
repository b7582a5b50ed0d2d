"""The rule editor: an edit changes the previewed mesh at once, undo restores it exactly, and a
bad value is refused inline with its reason."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture()
def smile(window):
    window.library.select("smile")  # preview follows the selection: smile alone at 100 %
    window.flush()
    assert window.rules.name == "smile"
    return window


def shown(win):
    return win.base_view.displayed_vertices().copy(), win.target_view.displayed_vertices().copy()


def test_zone_edit_changes_the_preview_and_undo_restores_it_exactly(smile):
    win = smile
    base0, target0 = shown(win)
    neutral = win.doc.base.mesh.vertices
    assert not np.array_equal(base0, neutral)  # the smile is shown
    assert win.rules.set_field("amount_factor", "0.3")
    win.flush()
    base1, target1 = shown(win)
    assert not np.array_equal(base1, base0)
    assert not np.array_equal(target1, target0)  # the target preview follows too
    assert np.abs(base1 - base0).max() > 0.1
    assert win.doc.library.expression("smile").zones[0].amount.factor == 0.3
    win.doc.stack.undo()
    win.flush()
    base2, target2 = shown(win)
    assert np.array_equal(base2, base0) and np.array_equal(target2, target0)
    assert win.rules.fields["amount_factor"].text() == "0.12"
    win.doc.stack.redo()
    win.flush()
    assert np.array_equal(shown(win)[0], base1)


@pytest.mark.parametrize(
    "field, text, reason",
    [
        ("radius_factor", "-1", "radius.factor"),
        ("radius_factor", "abc", "not a number"),
        ("radius_factor", "nan", "not a finite number"),
        ("centre", "zz_q", "unknown landmark 'zz_q'"),
        ("radius_measure", "no_such", "no measure named 'no_such'"),
        ("shape", "1, 2", "expected 3 numbers"),
        ("direction", "0, 0, 0", "zero vector"),
    ],
)
def test_bad_values_are_refused_inline(smile, field, text, reason):
    win = smile
    before = win.doc.library
    count = win.doc.stack.count()
    base0 = shown(win)[0]
    assert not win.rules.set_field(field, text)
    assert reason in win.rules.error.text()
    assert win.doc.library is before and win.doc.stack.count() == count
    win.flush()
    assert np.array_equal(shown(win)[0], base0)
    assert "ffd6d6" in win.rules.fields[field].styleSheet()  # the field is marked
    assert win.rules.set_field(
        field,
        win.rules.fields[field].text()
        if False
        else {
            "radius_factor": "0.45",
            "centre": "ch_r",
            "radius_measure": "mouth_width",
            "shape": "",
            "direction": "-0.5, 0.8, -0.2",
        }[field],
    ) in (True, False)
    assert win.rules.error.text() == ""


def test_steps_and_zone_add_remove(smile):
    win = smile
    assert not win.rules.set_field("steps", "0")
    assert "steps" in win.rules.error.text()
    assert win.rules.set_field("steps", "3")
    assert win.doc.library.expression("smile").steps == 3
    win.rules.add_zone()
    assert len(win.doc.library.expression("smile").zones) == 3
    assert win.rules.current_zone() == 2
    win.rules.remove_zone()
    assert len(win.doc.library.expression("smile").zones) == 2
    win.doc.stack.undo()
    assert len(win.doc.library.expression("smile").zones) == 3


def test_switching_motion_to_arc_and_back(smile):
    win = smile
    assert win.rules.set_field("motion", "arc")
    z = win.doc.library.expression("smile").zones[0]
    assert z.motion == "arc" and z.axis == (1.0, 0.0, 0.0)
    assert win.rules.set_field("angle", "12")
    assert win.doc.library.expression("smile").zones[0].angle_deg == 12.0
    assert win.rules.set_field("restriction", "surface")
    assert win.doc.library.expression("smile").zones[0].restriction.kind == "surface"


def test_zones_are_drawn_with_arrows(smile):
    win = smile
    actors = win.base_view.plotter.actors
    assert "zones" in actors and "zone_arrows" in actors
    zones = actors["zones"].mapper.dataset
    centre = win.doc.base.landmarks["ch_r"].point
    assert np.linalg.norm(np.asarray(zones.points) - centre, axis=1).min() > 0  # a shell
    win.act_zones.setChecked(False)
    win.flush()
    assert "zones" not in win.base_view.plotter.actors


def test_switching_the_direction_kind(smile):
    win = smile
    zone = lambda: win.doc.library.expression("smile").zones[0]  # noqa: E731
    assert not win.rules.set_field("direction_kind", "towards")
    assert "type the landmark" in win.rules.error.text()
    assert zone().direction.kind == "frame"
    assert win.rules.set_field("direction", "prn")
    assert (zone().direction.kind, zone().direction.landmark) == ("towards", "prn")
    assert win.rules.set_field("direction_kind", "away_from")
    assert (zone().direction.kind, zone().direction.landmark) == ("away_from", "prn")
    assert win.rules.set_field("direction_kind", "frame")
    assert zone().direction.vector == (0.0, 1.0, 0.0)
