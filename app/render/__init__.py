"""Off-screen rendering with VTK (through pyvista, Mesa/EGL, no display): contact sheets and
thumbnails (:mod:`app.render.sheets`) and the views landmark detection looks at
(:mod:`app.render.detection`). The command line uses it without the application, so it sits
below :mod:`app.ui` and imports no Qt.
"""
