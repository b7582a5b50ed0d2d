"""The window's widgets: the two viewports, the docked panels, the toolbar, and the layout
kept between sessions (``QSettings``).

Layout: the base viewport on the left and the current target on the right; landmarks docked
on the left; the expression library on the right; the rule editor, the measures, the clone
residuals and the undo history tabbed along the bottom. The ``build_*`` functions put the
widgets on the window under the names the rest of the window (and the tests) use.
"""

from __future__ import annotations

from PySide6.QtCore import QByteArray, Qt
from PySide6.QtWidgets import QComboBox, QDockWidget, QSplitter, QUndoView, QWidget

from app.ui.panels.landmarks import LandmarkPanel
from app.ui.panels.library import LibraryPanel
from app.ui.panels.measures import MeasuresPanel
from app.ui.panels.residuals import ResidualsPanel
from app.ui.panels.rules import RuleEditor
from app.ui.viewport import ModelView

LAYOUT_VERSION = 2


def build_views(win) -> None:
    """The base and target viewports side by side (``win.base_view``, ``win.target_view``,
    ``win.target_box`` choosing the target, ``win.split``)."""
    win.base_view = ModelView("Base")
    win.target_view = ModelView("Target")
    win.target_box = QComboBox()
    win.target_box.setToolTip("The target shown on the right")
    win.target_box.setMinimumWidth(160)
    win.target_view.extra.insertWidget(1, win.target_box)
    win.split = QSplitter(Qt.Orientation.Horizontal)
    win.split.addWidget(win.base_view)
    win.split.addWidget(win.target_view)
    win.split.setChildrenCollapsible(False)
    win.split.setStretchFactor(0, 1)
    win.split.setStretchFactor(1, 1)
    win.setCentralWidget(win.split)


def add_dock(win, title: str, name: str, widget: QWidget, area) -> QDockWidget:
    d = QDockWidget(title, win)
    d.setObjectName(name)
    d.setWidget(widget)
    d.setAllowedAreas(Qt.DockWidgetArea.AllDockWidgetAreas)
    win.addDockWidget(area, d)
    return d


def build_docks(win, thumbnails, deferred: bool = False) -> QByteArray:
    """The panels and their docks (``win.landmarks``, ``win.landmarks_dock``, ...); returns
    the default layout (see :func:`reset_layout`)."""
    L, R, B = (
        Qt.DockWidgetArea.LeftDockWidgetArea,
        Qt.DockWidgetArea.RightDockWidgetArea,
        Qt.DockWidgetArea.BottomDockWidgetArea,
    )
    win.landmarks = LandmarkPanel(win.doc, start_job=win.tasks.start_job)
    win.library = LibraryPanel(win.doc, win.preview, thumbnails, deferred=deferred)
    win.rules = RuleEditor(win.doc)
    win.measures = MeasuresPanel(win.doc)
    win.residuals = ResidualsPanel()
    win.history = QUndoView(win.doc.stack)
    win.history.setEmptyLabel("Opened project")
    win.landmarks_dock = add_dock(win, "Landmarks", "landmarks", win.landmarks, L)
    win.history_dock = add_dock(win, "History", "history", win.history, B)
    win.library_dock = add_dock(win, "Expression library", "library", win.library, R)
    win.rules_dock = add_dock(win, "Rule editor", "rules", win.rules, B)
    win.measures_dock = add_dock(win, "Measures", "measures", win.measures, B)
    win.residuals_dock = add_dock(win, "Clone residuals", "residuals", win.residuals, B)
    from app.ui.timeline import TimelinePanel

    win.timeline = TimelinePanel(win.doc, win.preview, start_job=win.tasks.start_job)
    win.timeline_dock = add_dock(win, "Timeline", "timeline", win.timeline, B)
    win.tabifyDockWidget(win.rules_dock, win.measures_dock)
    win.tabifyDockWidget(win.measures_dock, win.residuals_dock)
    win.tabifyDockWidget(win.residuals_dock, win.history_dock)
    win.tabifyDockWidget(win.history_dock, win.timeline_dock)
    win.rules_dock.raise_()
    win.resizeDocks([win.landmarks_dock, win.library_dock], [330, 330], Qt.Orientation.Horizontal)
    win.resizeDocks([win.rules_dock], [250], Qt.Orientation.Vertical)
    return win.saveState(LAYOUT_VERSION)


def docks(win) -> tuple[QDockWidget, ...]:
    return (
        win.landmarks_dock,
        win.history_dock,
        win.library_dock,
        win.rules_dock,
        win.measures_dock,
        win.residuals_dock,
        win.timeline_dock,
    )


def build_toolbar(win) -> None:
    """The main toolbar (after the actions, :func:`app.ui.window.actions.build_actions`)."""
    from app.ui.window.actions import action

    tb = win.addToolBar("Main")
    tb.setObjectName("main_toolbar")
    tb.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
    stack = win.doc.stack
    # the Edit menu's undo/redo say what they undo; the toolbar's keep a fixed width
    win.tb_undo = action(win, "Undo", stack.undo)
    win.tb_redo = action(win, "Redo", stack.redo)
    for a, can, text in (
        (win.tb_undo, stack.canUndoChanged, stack.undoTextChanged),
        (win.tb_redo, stack.canRedoChanged, stack.redoTextChanged),
    ):
        a.setEnabled(False)
        can.connect(a.setEnabled)
        text.connect(lambda t, a=a: a.setToolTip(f"{a.text()} {t}".strip()))
    for a in (
        win.act_open,
        win.act_save,
        None,
        win.tb_undo,
        win.tb_redo,
        None,
        *win.modes.actions.values(),
        win.symmetric.act_both_sides,
        None,
        win.act_link,
        None,
        win.act_record,
        win.act_clone,
        win.act_export,
    ):
        if a is None:
            tb.addSeparator()
        else:
            tb.addAction(a)


def restore_layout(win, settings) -> None:
    geo = settings.value("geometry")
    state = settings.value("state")
    if isinstance(geo, QByteArray | bytes):
        win.restoreGeometry(geo)
    if isinstance(state, QByteArray | bytes):
        win.restoreState(state, LAYOUT_VERSION)
    split = settings.value("split")
    if isinstance(split, QByteArray | bytes):
        win.split.restoreState(split)
    link = settings.value("link_cameras")
    if link is not None:
        win.act_link.setChecked(str(link).lower() in ("true", "1"))


def save_layout(win, settings) -> None:
    settings.setValue("geometry", win.saveGeometry())
    settings.setValue("state", win.saveState(LAYOUT_VERSION))
    settings.setValue("split", win.split.saveState())
    settings.setValue("link_cameras", win.act_link.isChecked())
    settings.sync()


def reset_layout(win, default_state: QByteArray) -> None:
    win.restoreState(default_state, LAYOUT_VERSION)
    for d in docks(win):
        d.show()
