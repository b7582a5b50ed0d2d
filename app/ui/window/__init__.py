"""The parts of the main window (:class:`app.ui.main_window.MainWindow` composes them).

- :mod:`~app.ui.window.layout` -- the two viewports, the docked panels, the toolbar, and the
  layout kept between sessions.
- :mod:`~app.ui.window.actions` -- the actions, the menus and the help.
- :mod:`~app.ui.window.views` -- which model each viewport shows, the active one, picking
  and dragging landmarks, the cameras (linked in each face's frame).
- :mod:`~app.ui.window.scene_controller` -- the coalesced redraws and the overlays (markers,
  proposals, zones, measures, opening lines); their geometry is :mod:`app.ui.scene`.
- :mod:`~app.ui.window.tasks` -- worker jobs and error dialogs.
- :mod:`~app.ui.window.files` -- projects: new, open, save, recent files, autosave and crash
  recovery, and meshes imported into the project.
- :mod:`~app.ui.window.export` -- cloning onto the current target, and export.

Each part is a small object owned by the window; they reach the window's widgets and each
other through the window's public attributes.
"""

APP_NAME = "Expression Cloning"
ORG_NAME = "expression-cloning"
