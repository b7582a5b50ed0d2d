"""The desktop application (PySide6 + pyvistaqt), the only package that imports Qt.

Structure:

- :mod:`app.ui.main_window` -- the window, a composition of the parts in
  :mod:`app.ui.window` (layout and docks, actions and menus, the models in the views and their
  cameras, the scene's redraws and overlays, jobs, project files with autosave and recovery,
  clone and export); ``run()`` is what ``python main.py`` starts.
- :mod:`app.ui.scene` -- the overlays' geometry (markers riding the preview, zones, measures)
  and the cameras' poses, plain numpy on model objects, no Qt.
- :mod:`app.ui.document` -- the controller: the open project and the one ``QUndoStack``;
  views call its methods, which push the commands of :mod:`app.ui.undo`.
- :mod:`app.ui.edits` -- library edits as pure functions that validate their result.
- :mod:`app.ui.morphs` / :mod:`app.ui.preview` -- expressions baked into morph targets
  (``MorphMixer``) and blended (``Preview``) into the viewports' own buffers (a slider costs a
  few ms on 100k vertices).
- :mod:`app.ui.workers` -- long jobs in a ``QThread`` with a cancellable progress dialog.
- :mod:`app.ui.panels` -- landmarks, expression library, rule editor, measures, residuals.
- :mod:`app.ui.viewport` -- everything that calls VTK/pyvista: the views, picking, overlays,
  thumbnails.
"""
