"""Write ``docs/screenshots/*.png``: the application in its main states, on the default project.

Usage (needs an X display; ``make screenshots`` runs it under Xvfb)::

    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python tools/screenshots.py [--out DIR]

0. ``main_window.png`` -- the window as ``make run`` opens it (the README's picture);
1. ``landmarking.png`` -- a target being landmarked: the catalog with what is missing, the
   selected landmark, labels in the viewport, the expressions that cannot be cloned yet;
2. ``rule_editing.png`` -- an expression's zones in the rule editor and in both viewports
   (translucent spheres and ellipsoids with their motion arrows), the preview following;
3. ``library.png`` -- the expression library with thumbnails and a mix of two expressions;
4. ``clone.png`` -- an expression cloned onto a target, side by side with the base, with the
   per-measure residuals;
5. ``landmark_review.png`` -- landmarks detected on the head scan (6 confirmed by hand, a few
   proposals accepted): proposals as rings coloured by confidence next to the confirmed
   spheres, "proposed 0.82" in the list, the clone checklist (from picks if MediaPipe is not
   installed).
6. ``capture_import.png`` -- *Import expressions from blendshapes…* on the ICT-FaceKit
   fixture (``tests/data/blendshapes``, its own base, residuals kept): the captured
   expressions in the library with their quality, and the report dialog (painted over the
   window's grab, since ``grab()`` holds the window only). ``--only capture_import``
   makes just this one.
7. ``diagnosis.png`` -- the cat as modelled (eyes and mouth closed,
   ``resources/models/source/cat_head_closed.obj``) as a target: the clone checklist with the
   model's findings (closed eyes and mouth, the expressions they break) and the
   *Cut openings…* button;
8. ``cut_openings.png`` -- the *Cut openings…* dialog on it, the result previewed in the
   target's viewport (the dialog painted over the window's grab). ``--only diagnosis`` makes
   these two.

9. ``handle_centre.png``, ``handle_ring.png``, ``handle_tip.png``, ``handle_arc.png`` -- a new
   expression authored on the base with the zone handles only (Zones mode), each handle
   photographed while it is dragged (the arc's on ``jaw_open``'s jaw); its other side by
   *Mirror zone*, recorded, its library written to ``docs/authored/library.json``;
10. ``views_menu.png`` -- View ▸ Standard views, open. ``--only authoring`` makes these.

The window uses a throw-away settings file, so the layout is the default one.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from PySide6.QtCore import QSettings  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402


def settle(app, win, seconds: float = 0.3) -> None:
    """Let queued work (thumbnails, redraws, jobs) run, then draw everything once more."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or win.library.thumbnails_pending() or win.jobs:
        app.processEvents()
        time.sleep(0.01)
    win.flush()
    for v in (win.base_view, win.target_view):
        v.render_now()
    app.processEvents()


def shoot(app, win, path: Path) -> None:
    settle(app, win)
    pm = win.grab()
    path.parent.mkdir(parents=True, exist_ok=True)
    if not pm.save(str(path)):
        raise SystemExit(f"cannot write {path}")
    print(f"wrote {path} ({pm.width()}x{pm.height()})")


def capture_import_shot(app, win, path: Path) -> None:
    """5. Import the ICT fixture's blendshapes on the ICT base; the window with the report."""

    from app.io.meshes import read_mesh
    from app.model.landmarks import load_landmarks
    from app.model.project import ModelEntry, Project

    fixture = ROOT / "tests" / "data" / "blendshapes"
    glb = fixture / "ict_face.glb"
    mesh = read_mesh(glb)
    base = ModelEntry(
        "ict_face", glb, mesh, load_landmarks(fixture / "ict_face.landmarks.json", mesh=mesh)
    )
    targets = [t for t in win.doc.project.targets if t.name == "lee_perry_smith"]
    win.doc.set_project(Project(base, targets, win.doc.library, None, 0))
    settle(app, win, 0.5)
    from app.model.capture import CaptureOptions

    job = win.library.import_blendshapes(glb, CaptureOptions(residual=True))
    while not job.done:
        app.processEvents()
        time.sleep(0.02)
    if job.outcome != "ok":
        raise SystemExit(f"the import failed: {job.error}")
    win.library.select("smile_L")
    win.history_dock.raise_()
    win.act_zones.setChecked(False)  # 48 zones hide the face
    win.landmarks.labels.setChecked(False)
    report = win.library.report_dialog
    # over the viewports' lower left, clear of the library dock
    report.move(
        win.mapToGlobal(win.rect().bottomLeft()) + type(win.pos())(40, -report.height() - 60)
    )
    settle(app, win, 0.5)
    pm = _grab_with(win, report)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not pm.save(str(path)):
        raise SystemExit(f"cannot write {path}")
    print(f"wrote {path} ({pm.width()}x{pm.height()})")
    report.close()


def _wait(app, until, seconds: float = 120.0) -> None:
    end = time.perf_counter() + seconds
    while not until():
        if time.perf_counter() > end:
            raise SystemExit("timed out waiting for the window")
        app.processEvents()
        time.sleep(0.02)


def _grab_with(win, dialog):
    """The window's grab with ``dialog`` painted where it is on screen."""
    from PySide6.QtGui import QColor, QPainter

    pm = win.grab()
    painter = QPainter(pm)
    at = win.mapFromGlobal(dialog.mapToGlobal(dialog.rect().topLeft()))
    painter.drawPixmap(at, dialog.grab())
    painter.setPen(QColor("#555555"))
    painter.drawRect(at.x(), at.y(), dialog.width() - 1, dialog.height() - 1)
    painter.end()
    return pm


def diagnosis_shots(app, win, out: Path) -> None:
    """7-8. A character modelled with closed eyes and mouth: the findings, then the cure."""
    from app.core.resources import MODELS
    from app.io.meshes import read_mesh
    from app.ui.document import entry_from_mesh

    closed = MODELS / "source" / "cat_head_closed.obj"
    win.library.select("")
    win.preview.solo(None)
    win.act_zones.setChecked(False)
    win.landmarks.labels.setChecked(False)
    win.doc.add_target(entry_from_mesh(closed, read_mesh(closed), name="cat_head_closed"))
    settle(app, win)
    win.activate_view(win.target_view)
    win.landmarks_dock.raise_()
    win.landmarks.select("ps_r")
    _wait(app, lambda: "Findings" in win.landmarks.findings_label.text())
    win.reset_cameras()
    win.statusBar().clearMessage()
    shoot(app, win, out / "diagnosis.png")
    dialog = win.cut_openings()
    _wait(app, lambda: dialog.opened is not None)
    dialog.move(win.mapToGlobal(win.rect().topLeft()) + type(win.pos())(40, 90))
    settle(app, win, 0.5)
    pm = _grab_with(win, dialog)
    path = out / "cut_openings.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    if not pm.save(str(path)):
        raise SystemExit(f"cannot write {path}")
    print(f"wrote {path} ({pm.width()}x{pm.height()})")
    dialog.reject()
    settle(app, win)


def _press_move(app, win, view, start, end, steps: int = 10):
    """Press on ``start`` and move to ``end`` with the left button held (a real drag in the
    viewport; released by :func:`_release`)."""
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest

    plot = view.plotter
    QTest.mousePress(plot, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    for k in range(1, steps + 1):
        p = QPoint(
            start.x() + (end.x() - start.x()) * k // steps,
            start.y() + (end.y() - start.y()) * k // steps,
        )
        QTest.mouseMove(plot, p)
        app.processEvents()
    return end


def _release(view, at) -> None:
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    QTest.mouseRelease(view.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, at)


def authoring_shots(app, win, out: Path, authored: Path) -> None:
    """9-13. A new expression authored on the base with the zone handles only (no typing):
    each handle photographed while it is dragged, the arc's on the jaw; the Views menu; the
    expression recorded and its library written to ``authored`` (docs/authored/)."""
    import json

    from PySide6.QtCore import QPoint

    view = win.base_view
    tool = win.zone_tool
    win.activate_view(view)
    win.cameras.view_actions["front"].trigger()
    win.rules_dock.raise_()
    lib = win.library

    def widget(kind):
        return view.to_widget(tool.handle_points()[kind])

    # a new expression: one default zone on the nose tip; the Zones mode
    name = lib.new_expression()
    lib.select(name)
    win.modes.set_mode("zones")
    win.landmarks.labels.setChecked(False)
    settle(app, win)
    base = win.doc.base
    # 9. the centre dragged over the surface to the right mouth corner's cheek side
    aim = view.to_widget(base.landmarks["ch_r"].point) + QPoint(-6, -4)
    at = _press_move(app, win, view, widget("centre"), aim, steps=16)
    shoot(app, win, out / "handle_centre.png")
    _release(view, at)
    settle(app, win)
    # 10. the ring dragged in: a smaller zone
    c, r = widget("centre"), widget("ring")
    at = _press_move(app, win, view, r, QPoint((2 * r.x() + c.x()) // 3, r.y()))
    shoot(app, win, out / "handle_ring.png")
    _release(view, at)
    settle(app, win)
    # 11. the arrow tip dragged out and up: the corner pulled towards the cheekbone
    t, c = widget("tip"), widget("centre")
    at = _press_move(app, win, view, t, QPoint(c.x() - 45, c.y() - 40))
    shoot(app, win, out / "handle_tip.png")
    _release(view, at)
    settle(app, win)
    # the other side: Mirror zone, then recorded (menu actions, no typing)
    win.symmetric.act_mirror_zone.trigger()
    win.act_record.trigger()
    settle(app, win)
    expr = win.doc.library.expression(name)
    authored.mkdir(parents=True, exist_ok=True)
    doc = win.doc.library.to_dict()
    doc["expressions"] = [e for e in doc["expressions"] if e["name"] == name]
    (authored / "library.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {authored / 'library.json'}: {name}, zones {[z.id for z in expr.zones]}")
    print(f"undo steps: {[win.doc.stack.text(i) for i in range(win.doc.stack.count())]}")
    # 12. an arc's angle: the jaw of jaw_open
    jaw = "jaw_open" if "jaw_open" in lib.names() else None
    if jaw is not None:
        lib.select(jaw)
        rows = [i for i, z in enumerate(win.doc.library.expression(jaw).zones) if z.motion == "arc"]
        win.rules.table.setCurrentCell(rows[0], 0)
        settle(app, win)
        a = widget("arc")
        at = _press_move(app, win, view, a, QPoint(a.x(), a.y() + 30))
        shoot(app, win, out / "handle_arc.png")
        _release(view, at)
        win.doc.stack.undo()
    # 13. the Views menu, open
    win.cameras.view_actions["three-quarter"].trigger()
    menu = win.views_menu
    menu.popup(win.mapToGlobal(QPoint(300, 120)))
    settle(app, win)
    pm = _grab_with(win, menu)
    pm.save(str(out / "views_menu.png"))
    print(f"wrote {out / 'views_menu.png'}")
    menu.close()


def choose_target(win, name: str) -> None:
    names = [t.name for t in win.doc.project.targets]
    if name in names:
        win.doc.set_current_target(names.index(name))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "screenshots")
    ap.add_argument(
        "--only",
        choices=["capture_import", "diagnosis", "authoring"],
        help="make just this picture (these)",
    )
    args = ap.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        print("screenshots need a display: run under xvfb-run (make screenshots)", file=sys.stderr)
        return 2
    app = QApplication.instance() or QApplication(sys.argv[:1])
    from app.core.resources import default_target_meshes
    from app.io.meshes import read_mesh
    from app.ui.document import default_project, entry_from_mesh
    from app.ui.main_window import MainWindow

    project = default_project()
    # every bundled character, so the target chooser has something to choose from
    have = {t.mesh_path.resolve() for t in project.targets}
    for p in default_target_meshes():
        if p.resolve() not in have:
            project.targets.append(entry_from_mesh(p, read_mesh(p)))
    tmp = Path(tempfile.mkdtemp(prefix="screens-"))
    win = MainWindow(
        project,
        settings=QSettings(str(tmp / "s.ini"), QSettings.Format.IniFormat),
        recovery_dir=tmp / "recovery",
    )
    win.resize(1560, 960)
    win.show()
    settle(app, win, 1.0)
    if args.only == "diagnosis":
        diagnosis_shots(app, win, args.out)
        win.doc.stack.setClean()
        win.files.dirty_without_undo = False
        win.close()
        return 0
    if args.only == "authoring":
        authoring_shots(app, win, args.out, ROOT / "docs" / "authored")
        win.doc.stack.setClean()
        win.files.dirty_without_undo = False
        win.close()
        return 0
    if args.only == "capture_import":
        capture_import_shot(app, win, args.out / "capture_import.png")
        win.doc.stack.setClean()
        win.close()
        return 0
    lib = win.library
    names = lib.names()

    # 0. as it opens
    shoot(app, win, args.out / "main_window.png")

    # 1. landmarking a target: some landmarks still to place
    choose_target(win, "suzanne")
    target = win.doc.target
    for code in ("ch_l", "ls", "li", "sto", "cph_l", "pg"):
        if code in target.landmarks:
            win.doc.delete_landmark(target, code)
    win.activate_view(win.target_view)
    win.landmarks_dock.raise_()
    win.landmarks.select_next_unplaced()
    lib.select("")
    win.preview.solo(None)
    shoot(app, win, args.out / "landmarking.png")
    while win.doc.stack.canUndo():
        win.doc.stack.undo()

    # 2. rule editing: an expression's zones, the preview following
    choose_target(win, "lee_perry_smith")
    win.activate_view(win.base_view)
    expr = "surprise" if "surprise" in names else names[0]
    lib.select(expr)
    win.rules_dock.raise_()
    win.rules.table.setCurrentCell(0, 0)
    shoot(app, win, args.out / "rule_editing.png")

    # 3. the library with thumbnails and a mix of two expressions
    lib.follow.setChecked(False)
    a, b = ("happiness", "jaw_open") if {"happiness", "jaw_open"} <= set(names) else names[:2]
    win.preview.set_weights({a: 0.8, b: 0.5})
    lib.select(a)
    win.act_zones.setChecked(False)
    win.act_markers.setChecked(False)
    win.measures_dock.raise_()
    win.measures.select("mouth_width")
    shoot(app, win, args.out / "library.png")

    # 4. a clone side by side with its residuals
    lib.follow.setChecked(True)
    lib.select(a)
    win.preview.solo(a)
    win.act_markers.setChecked(True)
    win.landmarks.labels.setChecked(False)
    job = win.clone([a])
    while job is not None and not job.done:
        app.processEvents()
        time.sleep(0.02)
    win.residuals_dock.raise_()
    shoot(app, win, args.out / "clone.png")

    # 5. reviewing proposed landmarks next to confirmed ones: the head scan as a new target
    # with 6 landmarks confirmed by hand, detected, a few proposals accepted
    lib.select("")
    win.preview.solo(None)
    win.measures.table.setCurrentCell(-1, 0)
    win.landmarks.labels.setChecked(True)
    scan = next(p for p in default_target_meshes() if p.stem == "lee_perry_smith")
    entry = entry_from_mesh(scan, read_mesh(scan), name="head_scan")
    for code in list(entry.landmarks):
        if code not in ("ex_r", "ex_l", "prn", "ch_r", "ch_l", "gn"):
            entry.landmarks.remove(code)
    win.doc.add_target(entry)
    settle(app, win)
    win.activate_view(win.target_view)
    win.landmarks_dock.raise_()
    try:
        import mediapipe  # noqa: F401

        job = win.landmarks.detect()
        while job is not None and not job.done:
            app.processEvents()
            time.sleep(0.02)
    except ImportError:
        win.landmarks.propose()
    said = win.landmarks.message.text()
    win.doc.accept_proposals(entry, ["n", "sn", "ls", "li", "en_r", "en_l"])
    win.landmarks.select("chk_r")
    win.landmarks.say(said)
    win.reset_cameras()
    win.target_view.plotter.renderer.GetActiveCamera().Zoom(0.8)
    win.history_dock.raise_()
    win.statusBar().clearMessage()
    shoot(app, win, args.out / "landmark_review.png")

    # 7-8. a character modelled with closed eyes and mouth: its findings, the cure
    diagnosis_shots(app, win, args.out)

    # 6. expressions imported from blendshapes, with their quality (replaces the project)
    capture_import_shot(app, win, args.out / "capture_import.png")

    win.doc.stack.setClean()
    win.files.dirty_without_undo = False
    win.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
