"""Standard views from each model's own face frame, the display styles, frame selection."""

from __future__ import annotations

import numpy as np
import pytest

from app.ui.scene import STANDARD_VIEWS


@pytest.mark.parametrize("name", list(STANDARD_VIEWS))
def test_each_standard_view_looks_along_each_models_own_frame(window, name):
    win = window
    win.cameras.view_actions[name].trigger()
    towards, up = STANDARD_VIEWS[name]
    for view, entry in ((win.base_view, win.doc.base), (win.target_view, win.doc.target)):
        frame = win.doc.character(entry).frame
        pos, foc, vup, _ = view.camera_state()
        d = frame.to_frame(pos - foc)
        assert np.allclose(d / np.linalg.norm(d), towards, atol=1e-6)
        u = frame.to_frame(vup)
        assert np.allclose(u / np.linalg.norm(u), up, atol=1e-6)
    # the target is turned and scaled: its camera is not the base's
    assert not np.allclose(win.base_view.camera_state()[0], win.target_view.camera_state()[0])


def test_the_views_menu_lists_them(window):
    texts = [a.text() for a in window.views_menu.actions()]
    assert texts == ["Front", "Right side", "Left side", "Top", "Three-quarter"]


def test_wireframe_and_both_change_the_surface_representation(window):
    win = window
    prop = win.base_view._actor.GetProperty()
    assert prop.GetRepresentation() == 2 and not prop.GetEdgeVisibility()  # shaded
    win.cameras.display_actions["wireframe"].trigger()
    assert prop.GetRepresentation() == 1
    assert win.target_view._actor.GetProperty().GetRepresentation() == 1
    win.cameras.display_actions["both"].trigger()
    assert prop.GetRepresentation() == 2 and prop.GetEdgeVisibility()
    assert win.cameras.display_actions["both"].isChecked()


def test_frame_selection_centres_the_selected_landmark_then_the_zone(window):
    win = window
    win.landmarks.select("prn")
    assert win.cameras.frame_selection() == "landmark prn"
    _, foc, _, _ = win.base_view.camera_state()
    assert np.allclose(foc, win.doc.base.landmarks["prn"].point)
    win.library.select("smile")
    win.modes.set_mode("zones")
    assert win.cameras.frame_selection() == "zone corner_r"
    _, foc, _, _ = win.base_view.camera_state()
    assert np.allclose(foc, win.zone_tool.handle_points()["centre"])


def test_each_models_camera_is_saved_with_the_project(window_factory, project, tmp_path):
    from app.model.project import load_project

    win = window_factory(project)
    win.cameras.view_actions["three-quarter"].trigger()
    base_cam = win.base_view.camera_state()
    win.cameras.view_actions["top"].trigger()
    # only the target from the top: the base's camera goes back to three-quarter
    win.views.set_camera(win.base_view, base_cam)
    target_cam = win.target_view.camera_state()
    path = tmp_path / "cams.json"
    assert win.save_to(path)
    again = window_factory(load_project(path))
    for view, cam in ((again.base_view, base_cam), (again.target_view, target_cam)):
        got = view.camera_state()
        for a, b in zip(got, cam, strict=True):
            assert np.allclose(a, b, atol=1e-9)
    # Reset cameras goes back to the front, not the saved one
    again.reset_cameras()
    assert not np.allclose(again.base_view.camera_state()[0], base_cam[0])
