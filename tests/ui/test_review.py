"""Reviewing proposed landmarks in the application: propose from picks, detection, accept,
reject, drag, undo, the clone checklist, and how proposals are drawn and saved."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtTest import QTest

from app.core.resources import MODELS
from app.io.meshes import read_mesh
from app.model.project import load_project, save_project
from app.model.proposals import propose_from_picks
from app.ui.document import entry_from_mesh
from app.ui.viewport.overlays import confidence_colour
from tests.ui.test_undo import assert_same

KEEP = ("ex_r", "ex_l", "prn", "ch_r", "ch_l", "gn")


def shipped(name: str, keep=KEEP, as_name: str | None = None):
    """A bundled model with its shipped landmarks, all but ``keep`` removed."""
    path = MODELS / f"{name}.obj"
    entry = entry_from_mesh(path, read_mesh(path), name=as_name)
    for code in list(entry.landmarks):
        if code not in keep:
            entry.landmarks.remove(code)
    return entry


def review_snapshot(doc) -> dict:
    """Confirmed landmarks and proposals of every model, as arrays (compared exactly)."""
    out = {}
    for k, e in enumerate(doc.entries()):
        lms, props = e.landmarks, e.proposals
        out[f"codes{k}"] = list(lms)
        out[f"points{k}"] = np.array([lms[c].point for c in lms]).reshape(-1, 3)
        out[f"bary{k}"] = np.array([lms[c].barycentric for c in lms]).reshape(-1, 3)
        out[f"tri{k}"] = np.array([lms[c].triangle for c in lms])
        codes = sorted(props)
        out[f"pcodes{k}"] = codes
        out[f"ppoints{k}"] = np.array([props[c].point.point for c in codes]).reshape(-1, 3)
        out[f"pbary{k}"] = np.array([props[c].point.barycentric for c in codes]).reshape(-1, 3)
        out[f"pconf{k}"] = np.array([props[c].confidence for c in codes])
        out[f"psource{k}"] = [props[c].source for c in codes]
    return out


def round_trip(doc, do) -> tuple[dict, dict]:
    """``do`` is one undo step; undo and redo (twice) give back each state exactly."""
    before = review_snapshot(doc)
    index = doc.stack.index()
    do()
    assert doc.stack.index() == index + 1, "not exactly one undo step"
    after = review_snapshot(doc)
    doc.stack.undo()
    assert_same(review_snapshot(doc), before)
    doc.stack.redo()
    assert_same(review_snapshot(doc), after)
    doc.stack.undo()
    doc.stack.redo()
    assert_same(review_snapshot(doc), after)
    return before, after


@pytest.fixture()
def suzanne_window(window_factory, project):
    project.targets = [shipped("suzanne")]
    win = window_factory(project)
    win.activate_view(win.target_view)
    win.flush()
    return win


def confirmed_points(entry) -> dict:
    return {c: entry.landmarks[c] for c in entry.landmarks}


def test_propose_from_picks_lists_and_draws_proposals_and_keeps_the_confirmed(
    suzanne_window, qtbot
):
    win = suzanne_window
    t = win.doc.target
    panel = win.landmarks
    assert panel.entry is t
    assert panel.propose_button.isEnabled()
    before = confirmed_points(t)

    qtbot.mouseClick(panel.propose_button, Qt.MouseButton.LeftButton)
    win.flush()
    template = win.doc.template_for(t)
    expected = [c for c in template if c not in t.landmarks]
    assert sorted(t.proposals) == sorted(expected) and len(expected) == 47
    assert confirmed_points(t) == before  # proposing never touches confirmed landmarks
    assert win.doc.stack.count() == 1
    for code in KEEP:
        assert panel._items[code].text(2) == "confirmed"
    for code in ("sn", "n", "ls"):
        p = t.proposals[code]
        assert panel._items[code].text(2) == f"proposed {p.confidence:.2f}"
        assert p.source == "picks" and 0.0 < p.confidence <= 1.0
    assert "of 53 landmarks confirmed" in panel.count.text() and "47 proposed" in panel.count.text()

    # drawn as rings, one per proposal, coloured by confidence; the confirmed stay spheres
    view = win.target_view
    assert view.proposal_codes() == [c for c in win.doc.catalog.codes if c in t.proposals]
    actors = view.plotter.actors
    assert "proposals" in actors and "landmarks" in actors
    src = view._proposals.src
    assert src.n_points == 47
    # rings shrink where proposals crowd, so that neighbours do not overlap into one cluster
    from scipy.spatial import cKDTree

    from app.ui.viewport.view import RING_MIN_SCALE, RING_OUTER, ring_scales

    pts = np.asarray(src.points)
    scale = np.asarray(src.point_data["scale"])
    nearest = cKDTree(pts).query(pts, k=2)[0][:, 1]
    outer = RING_OUTER * view.marker_radius() * scale
    assert ((2 * outer <= nearest * 1.01) | (scale <= RING_MIN_SCALE + 1e-12)).all()
    assert 0 < scale.min() < 1.0 == scale.max()  # some shrank (the eye corners), some did not
    assert np.array_equal(ring_scales(pts[:1], 1.0), [1.0])
    conf = [t.proposals[c].confidence for c in view.proposal_codes()]
    want = (np.array([confidence_colour(c) for c in conf]) * 255).astype(np.uint8)
    assert np.array_equal(np.asarray(src.point_data["rgb"]), want)

    # a real render: around a front-facing proposal, some pixels have its ring's colour
    code = "sn"
    view.render_now()
    img = view.plotter.screenshot(return_img=True)
    img = np.asarray(img)[:, :, :3].astype(int)
    x, y, _ = view.project(t.proposals[code].point.point[None])[0]
    h = img.shape[0]
    row, col = int(round(h - 1 - y)), int(round(x))
    patch = img[max(row - 12, 0) : row + 13, max(col - 12, 0) : col + 13].reshape(-1, 3)
    ring = np.array(confidence_colour(t.proposals[code].confidence)) * 255
    assert np.min(np.abs(patch - ring).max(axis=1)) < 40, "the ring is not drawn there"


def test_propose_needs_four_confirmed_landmarks_not_in_one_plane(window_factory, project):
    project.targets = [shipped("suzanne", keep=("ex_r", "ex_l", "ch_r"))]
    win = window_factory(project)
    win.activate_view(win.target_view)
    panel = win.landmarks
    assert not panel.propose_button.isEnabled()
    assert "at least 4" in panel.propose_button.toolTip()
    t = win.doc.target
    full = shipped("suzanne", keep=("ch_l", "prn"))
    # both eye corners and both mouth corners: symmetric, so in one plane
    win.doc.place_landmark(t, "ch_l", full.landmarks["ch_l"])
    assert not panel.propose_button.isEnabled()
    assert "coplanar" in panel.propose_button.toolTip()
    panel.propose()
    assert "coplanar" in panel.message.text() and not t.proposals
    win.doc.place_landmark(t, "prn", full.landmarks["prn"])  # the nose tip, off that plane
    assert panel.propose_button.isEnabled()


def test_accept_one_and_all_and_reject_undo_and_redo_exactly(suzanne_window, qtbot):
    win = suzanne_window
    doc, t, panel = win.doc, win.doc.target, win.landmarks
    panel.propose()
    confirmed = confirmed_points(t)

    # accept the selected one, by its button and by the A key
    panel.select("sn")
    before, after = round_trip(doc, lambda: panel.accept_button.click())
    assert "sn" in t.landmarks and "sn" not in t.proposals
    assert panel._items["sn"].text(2) == "confirmed"
    panel.select("n")
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    panel.tree.setFocus()
    QTest.keyClick(panel.tree, Qt.Key.Key_A)  # the button's shortcut (an animated click)
    qtbot.waitUntil(lambda: "n" in t.landmarks, timeout=3000)
    doc.stack.undo()
    assert "n" in t.proposals

    # reject one, then all
    panel.select("ls")
    round_trip(doc, lambda: panel.reject_button.click())
    assert "ls" not in t.proposals and "ls" not in t.landmarks
    assert panel._items["ls"].text(2) == "missing"
    round_trip(doc, lambda: panel.reject_all_button.click())
    assert not t.proposals
    doc.stack.undo()
    doc.stack.undo()

    # accept all: one step; the confirmed ones before stay exactly where they were
    n = len(t.proposals)
    before, after = round_trip(doc, lambda: panel.accept_all_button.click())
    assert not t.proposals and len(t.landmarks) == len(confirmed) + 1 + n
    for code, sp in confirmed.items():
        assert t.landmarks[code] == sp


def test_confirming_refines_the_proposals_carried_from_picks(suzanne_window):
    win = suzanne_window
    doc, t = win.doc, win.doc.target
    win.landmarks.propose()
    first = dict(t.proposals)
    truth = shipped("suzanne", keep=("n",)).landmarks["n"]
    doc.place_landmark(t, "n", truth)  # the artist places n where the shipped file has it
    assert "n" in t.landmarks and "n" not in t.proposals
    # carried again through the seven confirmed landmarks, as a fresh proposal would be
    fresh = propose_from_picks(t.mesh, t.landmarks, doc.template_for(t), codes=list(first))
    assert t.proposals == {c: p for c, p in fresh.items() if c != "n"}
    assert any(t.proposals[c].point != first[c].point for c in t.proposals)
    doc.stack.undo()
    assert t.proposals == first and "n" not in t.landmarks


def test_dragging_a_proposed_landmark_confirms_it_where_it_is_dropped(suzanne_window, qtbot):
    win = suzanne_window
    win.modes.set_mode("landmarks")
    t, view = win.doc.target, win.target_view
    win.landmarks.propose()
    win.flush()
    view.render_now()
    code = "sn"
    old = t.proposals[code]
    start = view.to_widget(old.point.point)
    plot = view.plotter
    qtbot.mousePress(plot, Qt.MouseButton.LeftButton, pos=start)
    for k in range(1, 7):
        qtbot.mouseMove(plot, QPoint(start.x() + 2 * k, start.y() + 2 * k))
    end = QPoint(start.x() + 12, start.y() + 12)
    qtbot.mouseRelease(plot, Qt.MouseButton.LeftButton, pos=end)

    assert code in t.landmarks and code not in t.proposals
    new = t.landmarks[code]
    assert new != old.point
    corners = t.mesh.vertices[t.mesh.faces[new.triangle]]
    assert np.allclose(new.barycentric @ corners, new.point, atol=1e-12)
    arrived = view.to_widget(new.point)
    assert abs(arrived.x() - end.x()) <= 1 and abs(arrived.y() - end.y()) <= 1
    assert win.landmarks.selected() == code
    assert win.landmarks._items[code].text(2) == "confirmed"
    assert win.doc.stack.count() == 2  # propose, then the whole drag
    assert "Confirm sn" in win.doc.stack.text(1)
    win.doc.stack.undo()
    assert code not in t.landmarks and t.proposals[code] == old


def test_delete_on_a_proposal_rejects_it(suzanne_window):
    win = suzanne_window
    t = win.doc.target
    win.landmarks.propose()
    win.landmarks.select("g")
    win.landmarks.delete_selected()
    assert "g" not in t.proposals and "g" not in t.landmarks
    win.doc.stack.undo()
    assert "g" in t.proposals


def test_checklist_counts_only_confirmed_landmarks(suzanne_window, qtbot):
    win = suzanne_window
    panel, t = win.landmarks, win.doc.target
    blocked = dict(panel.cannot_clone())
    assert set(blocked) == set(win.doc.library.expression_names())
    panel.propose()
    assert dict(panel.cannot_clone()) == blocked  # proposals do not count
    text = panel.check.text()
    assert "proposed, not accepted" in text and "smile" in text
    panel.accept_all()
    # the model's findings are worked out a moment after the landmarks rest
    qtbot.waitUntil(lambda: "Every expression can be cloned" in panel.check.text())
    assert not panel.cannot_clone()
    win.doc.stack.undo()
    assert dict(panel.cannot_clone()) == blocked
    assert not t.landmarks.missing(KEEP)


def test_mirror_and_placing_drop_the_proposals_of_those_codes(suzanne_window):
    win = suzanne_window
    doc, t = win.doc, win.doc.target
    win.landmarks.propose()
    assert "ex_l" in t.landmarks and "en_l" in t.proposals
    doc.place_landmark(t, "en_r", t.proposals["en_r"].point)
    assert "en_r" not in t.proposals
    round_trip(doc, lambda: doc.mirror_landmarks(t, "right"))
    assert "en_l" in t.landmarks and "en_l" not in t.proposals
    assert not set(t.proposals) & set(t.landmarks)


def test_proposals_are_saved_and_reopened_with_the_project(suzanne_window, tmp_path):
    win = suzanne_window
    t = win.doc.target
    win.landmarks.propose()
    win.doc.reject_proposals(t, ["tr"])
    path = tmp_path / "review.json"
    assert win.save_to(path)
    again = load_project(path)
    t2 = again.targets[0]
    assert t2.landmarks == t.landmarks
    assert t2.proposals == t.proposals and "tr" not in t2.proposals
    # and a project without proposals writes none
    win.doc.reject_all(t)
    save_project(path, win.doc.project)
    assert '"proposals"' not in path.read_text()


def _detect(win, qtbot):
    n = win.doc.stack.count()
    qtbot.mouseClick(win.landmarks.detect_button, Qt.MouseButton.LeftButton)
    job = win.landmarks.detection_job
    assert job is not None and not win.landmarks.detect_button.isEnabled()
    qtbot.waitUntil(lambda: job.done, timeout=60000)
    assert job.outcome == "ok", job.error
    assert win.landmarks.detect_button.isEnabled()
    return win.doc.stack.count() - n


def test_detection_says_not_detected_on_suzanne_and_proposes_on_the_base_face(
    window_factory, project, qtbot
):
    pytest.importorskip("mediapipe")
    project.targets = [shipped("suzanne"), shipped("base_face", keep=KEEP, as_name="face")]
    win = window_factory(project)
    panel = win.landmarks
    win.activate_view(win.target_view)
    suz = win.doc.target
    assert _detect(win, qtbot) == 0  # nothing to undo: nothing proposed
    assert "not detected" in panel.message.text().lower()
    assert not suz.proposals and sorted(suz.landmarks) == sorted(KEEP)

    win.doc.set_current_target(1)
    win.activate_view(win.target_view)
    face = win.doc.target
    assert panel.entry is face
    before = confirmed_points(face)
    assert _detect(win, qtbot) == 1
    assert confirmed_points(face) == before  # detection never moves a confirmed landmark
    assert len(face.proposals) >= 40 and not set(face.proposals) & set(face.landmarks)
    assert {p.source for p in face.proposals.values()} == {"detected"}
    assert "Detected" in panel.message.text() and "proposed" in panel.message.text()
    code = next(iter(face.proposals))
    assert panel._items[code].text(2).startswith("proposed ")
    win.flush()
    assert win.target_view.proposal_codes()
    # the detected landmarks are where the base face's shipped file has them (roughly)
    truth = entry_from_mesh(MODELS / "base_face.obj", face.mesh).landmarks
    iod = np.linalg.norm(truth["ex_r"].point - truth["ex_l"].point)
    err = [
        np.linalg.norm(face.proposals[c].point.point - truth[c].point) / iod
        for c in ("n", "sn", "ls", "li", "en_r", "en_l")
    ]
    assert np.median(err) < 0.1
    win.doc.stack.undo()  # one step
    assert not face.proposals


def test_detection_can_be_cancelled_and_stops_with_the_window(window_factory, project, qtbot):
    pytest.importorskip("mediapipe")
    import time

    project.targets = [shipped("base_face", keep=KEEP, as_name="face")]
    win = window_factory(project)
    win.activate_view(win.target_view)
    panel, face = win.landmarks, win.doc.target
    job = panel.detect()
    assert panel.detect() is None  # one at a time
    job.cancel()
    qtbot.waitUntil(lambda: job.done, timeout=30000)
    assert job.outcome == "cancelled" and not face.proposals
    assert "cancelled" in panel.message.text() and panel.detect_button.isEnabled()
    assert win.doc.stack.count() == 0

    job = panel.detect()
    qtbot.wait(200)  # under way: rendering or in MediaPipe
    t0 = time.perf_counter()
    win.shutdown()  # closing the window stops it promptly
    assert time.perf_counter() - t0 < 5.0
    assert not job.thread.isRunning()
