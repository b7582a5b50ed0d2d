"""Real mouse input in real viewports (Xvfb): placing and dragging landmarks, the camera link."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPoint, Qt

from app.model.landmarks import barycentric_problem


def pixel_size(view, point) -> float:
    """World length of one pixel at ``point``'s depth."""
    ren = view.plotter.renderer
    cam = ren.GetActiveCamera()
    depth = np.linalg.norm(np.array(cam.GetPosition()) - point)
    return 2 * depth * np.tan(np.radians(cam.GetViewAngle()) / 2) / ren.GetSize()[1]


def front_triangle_centre(entry, near_code: str) -> np.ndarray:
    """The centroid of a triangle on the face near a landmark (a point that is not a vertex)."""
    v, f = entry.mesh.vertices, entry.mesh.faces
    c = v[f].mean(axis=1)
    k = int(np.argmin(np.linalg.norm(c - entry.landmarks[near_code].point, axis=1)))
    return c[k]


def test_click_places_the_landmark_on_the_surface_point_under_the_cursor(window, qtbot):
    win = window
    win.modes.set_mode("landmarks")
    base = win.doc.base
    view = win.base_view
    code = "os_r"
    assert code not in base.landmarks
    win.landmarks.select(code)
    target = front_triangle_centre(base, "sci_r") + np.array([0.0, -0.4, 0.0])
    target = view.pick(*view.project(target[None])[0][:2].round().astype(int)).point
    pos = view.to_widget(target)
    qtbot.mouseClick(view.plotter, Qt.MouseButton.LeftButton, pos=pos)

    assert code in base.landmarks
    sp = base.landmarks[code]
    # on the surface: the point is exactly its barycentric combination of its triangle
    corners = base.mesh.vertices[base.mesh.faces[sp.triangle]]
    assert barycentric_problem(sp.barycentric) is None
    assert np.allclose(sp.barycentric @ corners, sp.point, atol=1e-12)
    # where the click was: within a pixel or two of the aimed point, and it is not a vertex
    assert np.linalg.norm(sp.point - target) < 2.5 * pixel_size(view, target)
    assert np.linalg.norm(base.mesh.vertices - sp.point, axis=1).min() > 1e-6
    back = view.to_widget(sp.point)
    assert abs(back.x() - pos.x()) <= 1 and abs(back.y() - pos.y()) <= 1
    # one undo step
    assert win.doc.stack.count() == 1
    win.doc.stack.undo()
    assert code not in base.landmarks


def test_click_with_nothing_selected_places_nothing(window, qtbot):
    win = window
    win.modes.set_mode("landmarks")
    win.landmarks.tree.setCurrentItem(None)
    centre = win.base_view.rect().center()
    qtbot.mouseClick(win.base_view.plotter, Qt.MouseButton.LeftButton, pos=centre)
    assert win.doc.stack.count() == 0


def test_drag_moves_a_landmark_along_the_surface_in_one_undo_step(window, qtbot):
    win = window
    win.modes.set_mode("landmarks")
    base = win.doc.base
    view = win.base_view
    old = base.landmarks["chk_r"]
    start = view.to_widget(old.point)
    plot = view.plotter
    qtbot.mousePress(plot, Qt.MouseButton.LeftButton, pos=start)
    for k in range(1, 9):
        qtbot.mouseMove(plot, QPoint(start.x() + 3 * k, start.y() - 2 * k))
    end = QPoint(start.x() + 24, start.y() - 16)
    qtbot.mouseRelease(plot, Qt.MouseButton.LeftButton, pos=end)
    new = base.landmarks["chk_r"]
    assert new != old
    corners = base.mesh.vertices[base.mesh.faces[new.triangle]]
    assert np.allclose(new.barycentric @ corners, new.point, atol=1e-12)
    arrived = view.to_widget(new.point)
    assert abs(arrived.x() - end.x()) <= 1 and abs(arrived.y() - end.y()) <= 1
    assert win.landmarks.selected() == "chk_r"
    assert win.doc.stack.count() == 1  # the whole drag is one step
    win.doc.stack.undo()
    assert base.landmarks["chk_r"] == old


def test_dragging_the_background_turns_the_camera_not_a_landmark(window, qtbot):
    win = window
    view = win.base_view
    before = view.camera_state()[0].copy()
    plot = view.plotter
    qtbot.mousePress(plot, Qt.MouseButton.LeftButton, pos=QPoint(20, 40))
    for k in range(1, 6):
        qtbot.mouseMove(plot, QPoint(20 + 10 * k, 40))
    qtbot.mouseRelease(plot, Qt.MouseButton.LeftButton, pos=QPoint(70, 40))
    assert win.doc.stack.count() == 0
    assert not np.allclose(view.camera_state()[0], before)


def test_camera_link_turns_the_target_in_its_own_face_frame(window, qtbot):
    win = window
    assert not win.act_link.isChecked()  # off by default
    assert win.base_view.linked.isHidden()
    win.act_link.setChecked(True)
    assert not win.base_view.linked.isHidden() and not win.target_view.linked.isHidden()
    cam = win.base_view.plotter.renderer.GetActiveCamera()
    cam.Azimuth(35)
    cam.Elevation(10)
    fb = win.doc.character(win.doc.base).frame
    ft = win.doc.character(win.doc.target).frame
    pb, cb, _, _ = win.base_view.camera_state()
    pt, ct, _, _ = win.target_view.camera_state()
    db = fb.to_frame(pb - cb)
    dt = ft.to_frame(pt - ct)
    assert np.allclose(db / fb.scale, dt / ft.scale, atol=1e-6)
    win.act_link.setChecked(False)
    cam.Azimuth(20)
    assert np.allclose(win.target_view.camera_state()[0], pt)


def test_labels_follow_the_toggle(window):
    win = window

    def labelled():
        return "labels" in win.base_view.plotter.actors

    assert labelled()
    win.act_labels.setChecked(False)
    win.flush()
    assert not labelled()
    assert not win.landmarks.labels.isChecked()
    win.landmarks.labels.setChecked(True)
    win.flush()
    assert labelled() and win.act_labels.isChecked()


def test_lips_and_lids_are_outlined_and_the_outline_rides_the_surface(window_factory):
    """The bundled base face has real mouth and eye openings: the viewport draws their
    margins, on the surface's own points, so a preview moves the outline with the lips."""
    from app.render.sheets import opening_lines
    from app.ui.document import default_project

    win = window_factory(default_project())
    view = win.base_view
    assert "openings" in view.plotter.actors
    lines = view.plotter.actors["openings"].GetMapper().GetInput()
    cells = opening_lines(win.doc.character(win.doc.base))
    assert lines.GetNumberOfLines() == len(cells) // 3 > 0
    assert lines.GetPoints() is view._poly.GetPoints()  # shared: previews move it too
    # refreshing the markers (as every landmark edit does) keeps the outline it has
    before = view.plotter.actors["openings"]
    win.refresh_markers()
    assert view.plotter.actors["openings"] is before


def test_hovering_a_marker_names_it(window, qtbot):
    from PySide6.QtWidgets import QToolTip

    win = window
    view = win.base_view
    said = []
    view.marker_hovered.connect(lambda code, _at: said.append(code))
    at = view.to_widget(win.doc.base.landmarks["prn"].point)
    qtbot.mouseMove(view.plotter, at + QPoint(30, 30))
    qtbot.mouseMove(view.plotter, at)
    assert said and said[-1] == "prn"
    assert QToolTip.text().startswith("prn — ") and "confirmed" in QToolTip.text()
    assert win.doc.stack.count() == 0
