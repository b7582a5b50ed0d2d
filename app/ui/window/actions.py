"""The window's actions (``win.act_*``), its menus and the help dialogs.

Each action calls the part of the window that does the work (a panel, or one of the
window's controllers: ``win.files``, ``win.exporter``, ``win.views``, ``win.scene``).
"""

from __future__ import annotations

from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QMessageBox

from app.ui.window import APP_NAME
from app.ui.window.layout import docks


def action(
    win,
    text: str,
    slot,
    shortcut=None,
    tip: str = "",
    checkable: bool = False,
    checked: bool = False,
) -> QAction:
    a = QAction(text, win)
    if shortcut is not None:
        a.setShortcut(QKeySequence(shortcut))
    if tip:
        a.setStatusTip(tip)
        a.setToolTip(tip)
    if checkable:
        a.setCheckable(True)
        a.setChecked(checked)
        a.toggled.connect(slot)
    else:
        a.triggered.connect(slot)
    return a


def build_actions(win) -> None:
    """Every action of the menus and the toolbar, as ``win.act_*``."""
    K = QKeySequence.StandardKey
    files, scene, views = win.files, win.scene, win.views
    win.act_new = action(
        win, "&New project…", files.new_project, K.New, "Start a project from a base mesh"
    )
    win.act_open = action(win, "&Open project…", files.open_dialog, K.Open)
    win.act_save = action(win, "&Save", files.save, K.Save)
    win.act_save_as = action(win, "Save &as…", files.save_as, K.SaveAs)
    win.act_import_target = action(
        win,
        "&Import mesh as target…",
        files.import_target,
        "Ctrl+I",
        "Add a mesh (any readable format) as a target",
    )
    win.act_import_base = action(
        win, "Replace &base mesh…", files.import_base, None, "Use another mesh as the base"
    )
    win.act_remove_target = action(win, "Remove current target", files.remove_target)
    win.act_export = action(
        win,
        "&Export…",
        win.exporter.export_dialog,
        "Ctrl+E",
        "Export targets × expressions to GLB / OBJ",
    )
    win.act_quit = action(win, "&Quit", win.close, K.Quit)
    win.act_undo = win.doc.stack.createUndoAction(win, "&Undo")
    win.act_undo.setShortcut(K.Undo)
    win.act_redo = win.doc.stack.createRedoAction(win, "&Redo")
    win.act_redo.setShortcut(K.Redo)
    win.act_next = action(
        win,
        "&Next unplaced landmark",
        win.landmarks.select_next_unplaced,
        "N",
        "Select the next landmark that is not placed",
    )
    win.act_delete_lm = action(win, "&Delete landmark", win.landmarks.delete_selected, K.Delete)
    win.act_mirror_rl = action(
        win, "Mirror landmarks right → left", lambda: win.landmarks.mirror("right")
    )
    win.act_mirror_lr = action(
        win, "Mirror landmarks left → right", lambda: win.landmarks.mirror("left")
    )
    win.act_cut_openings = action(
        win,
        "&Cut openings…",
        lambda: win.cut_openings(),
        None,
        "Cut a model's closed eyes and mouth open (or delete a scan's skin pockets), "
        "with a preview; one undo step",
    )
    win.act_link = action(
        win,
        "&Link cameras",
        views.link_toggled,
        "Ctrl+L",
        "Turn both views together (in each face's own frame); off by default, each view's "
        "header says 'linked' while on",
        checkable=True,
        checked=False,
    )
    win.act_markers = action(
        win,
        "Landmar&ks",
        lambda _v: scene.schedule_overlays(zones=False, measures=False, markers=True),
        "Ctrl+M",
        "Show the landmark markers",
        checkable=True,
        checked=True,
    )
    win.act_labels = action(
        win,
        "Landmark &labels",
        win.landmarks.labels.setChecked,
        None,
        "Show landmark codes in the viewports",
        checkable=True,
        checked=True,
    )
    win.act_zones = action(
        win,
        "&Zones",
        lambda _v: scene.schedule_overlays(measures=False),
        None,
        "Draw the selected expression's zones",
        checkable=True,
        checked=True,
    )
    win.act_measures = action(
        win,
        "All &measures",
        lambda _v: scene.schedule_overlays(zones=False),
        None,
        "Draw every measure (else only the selected)",
        checkable=True,
        checked=False,
    )
    win.act_reset_cam = action(win, "&Reset cameras", lambda: views.reset_cameras(), "Ctrl+0")
    win.act_reset_layout = action(win, "Reset &layout", win.reset_layout)
    lib = win.library
    win.act_new_expr = action(win, "&New expression", lib.new_expression)
    win.act_dup_expr = action(win, "&Duplicate expression", lib.duplicate)
    win.act_rename_expr = action(win, "&Rename expression…", lib.rename_dialog, "F2")
    win.act_delete_expr = action(win, "De&lete expression", lib.delete)
    win.act_record = action(win, "Record &proportions on the base", lib.record_all, "Ctrl+R")
    win.act_clone = action(
        win, "&Clone selected to target", lambda: win.exporter.clone(lib.clone_names()), "Ctrl+K"
    )
    win.act_clone_all = action(
        win, "Clone &all to target", lambda: win.exporter.clone(lib.names()), "Ctrl+Shift+K"
    )


def build_menus(win) -> None:
    """The menu bar (``win.recent_menu`` is filled by ``win.files``)."""
    mb = win.menuBar()
    f = mb.addMenu("&File")
    for a in (win.act_new, win.act_open):
        f.addAction(a)
    win.recent_menu = f.addMenu("Open &recent")
    win.files.fill_recent()
    f.addSeparator()
    for a in (win.act_save, win.act_save_as):
        f.addAction(a)
    f.addSeparator()
    for a in (win.act_import_target, win.act_import_base, win.act_remove_target):
        f.addAction(a)
    f.addSeparator()
    f.addAction(win.act_export)
    f.addSeparator()
    f.addAction(win.act_quit)
    e = mb.addMenu("&Edit")
    e.addAction(win.act_undo)
    e.addAction(win.act_redo)
    e.addSeparator()
    for a in win.modes.actions.values():
        e.addAction(a)
    e.addSeparator()
    for a in (win.act_next, win.act_delete_lm, win.act_mirror_rl, win.act_mirror_lr):
        e.addAction(a)
    m = mb.addMenu("&Model")
    for a in (win.act_import_target, win.act_import_base):
        m.addAction(a)
    m.addSeparator()
    m.addAction(win.act_cut_openings)
    x = mb.addMenu("E&xpression")
    for a in (win.act_new_expr, win.act_dup_expr, win.act_rename_expr, win.act_delete_expr):
        x.addAction(a)
    x.addAction(win.library.import_action)
    libs = x.addMenu("Use bundled &library")
    for a in win.library.library_actions:
        libs.addAction(a)
    x.addSeparator()
    sym = win.symmetric
    for a in (sym.act_mirror_expression, sym.act_mirror_zone, sym.act_both_sides):
        x.addAction(a)
    x.addSeparator()
    for a in (win.act_record, win.act_clone, win.act_clone_all):
        x.addAction(a)
    v = mb.addMenu("&View")
    cams = win.cameras
    win.views_menu = v.addMenu("Standard &views")
    for a in cams.view_actions.values():
        win.views_menu.addAction(a)
    v.addAction(cams.act_frame)
    display = v.addMenu("&Display")
    for a in cams.display_actions.values():
        display.addAction(a)
    v.addSeparator()
    for a in (
        win.act_link,
        win.act_markers,
        win.act_labels,
        win.act_zones,
        win.act_measures,
        win.act_reset_cam,
    ):
        v.addAction(a)
    v.addSeparator()
    for d in docks(win):
        v.addAction(d.toggleViewAction())
    v.addSeparator()
    v.addAction(win.act_reset_layout)
    h = mb.addMenu("&Help")
    h.addAction(action(win, "&Keyboard and mouse", lambda: show_keys(win), "F1"))
    h.addAction(action(win, "&About", lambda: show_about(win)))


KEYS = [
    ("V / L / Z", "tool mode View (the default: drags only turn the camera) / Landmarks / Zones"),
    ("Click on a model", "Landmarks mode: place the landmark selected in the Landmarks panel"),
    (
        "Drag a landmark marker (Landmarks mode)",
        "move it along the surface (one undo step); a proposed "
        "one (a ring) is confirmed where it is dropped",
    ),
    (
        "A",
        "accept the selected proposed landmark (Landmarks panel: accept or reject "
        "one or all, detect, propose from picks)",
    ),
    ("Drag elsewhere", "turn the camera; wheel: zoom; middle drag: pan"),
    ("N", "next landmark that is not placed"),
    ("Delete", "remove the selected landmark"),
    (
        "Zones mode",
        "drag the selected zone's handles: the centre over the surface, the arrow tip "
        "(direction and amount), the ring (radius), the arc's end (angle); a click on the base "
        "offers 'centre here'",
    ),
    ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo (the History tab lists every step)"),
    ("Ctrl+L", "link the two cameras (each in its own face frame)"),
    ("Ctrl+M", "landmark markers on / off"),
    ("Ctrl+0", "reset the cameras to the front views"),
    ("1 / 3 / Ctrl+3 / 7 / 5", "front / right side / left side / top / three-quarter views"),
    ("F", "frame the selection (the selected zone or landmark)"),
    ("Ctrl+R", "record the proportions of every expression on the base"),
    ("Ctrl+K / Ctrl+Shift+K", "clone the selected / every expression onto the target"),
    ("Ctrl+E", "export targets × expressions (GLB morph targets, OBJ, PLY)"),
    ("F2", "rename the selected expression"),
]


def show_keys(win) -> None:
    text = (
        "<table cellspacing='6'>"
        + "".join(f"<tr><td><b>{k}</b></td><td>{v}</td></tr>" for k, v in KEYS)
        + "</table>"
    )
    QMessageBox.information(win, "Keyboard and mouse", text)


def show_about(win) -> None:
    QMessageBox.about(
        win,
        APP_NAME,
        f"<b>{APP_NAME}</b><p>Expression cloning by "
        "anthropometric proportions and moving spherical influence zones.</p>",
    )
