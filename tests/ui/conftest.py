"""A small project on disk for the UI tests: the landmarked MediaPipe face as the base, the
same face moved, turned and scaled as the target, and the small test library."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QSettings

from app.core.mesh import TriMesh
from app.io.meshes import read_mesh, write_obj
from app.model.catalog import default_catalog
from app.model.landmarks import LandmarkSet, project_to_surface
from app.model.library import library_from_dict
from app.model.project import ModelEntry, Project

try:  # the shared fixtures moved to tests/conftest.py
    from tests.conftest import DATA, landmark_points, similarity, small_library_doc
except ImportError:  # pragma: no cover
    from tests.model.conftest import DATA, landmark_points, similarity, small_library_doc


def _landmarks(mesh: TriMesh, points: dict) -> LandmarkSet:
    codes = list(points)
    sps = project_to_surface(mesh, np.array([points[c] for c in codes]))
    return LandmarkSet(points=dict(zip(codes, sps, strict=True)))


def make_project(folder: Path, with_target: bool = True) -> Project:
    """Write the meshes into ``folder`` and build the project (not saved)."""
    folder.mkdir(parents=True, exist_ok=True)
    src = read_mesh(DATA / "mediapipe_canonical_face_model.obj")
    base_path = folder / "base_face.obj"
    write_obj(base_path, src)
    base_mesh = read_mesh(base_path)
    base = ModelEntry(
        "base", base_path, base_mesh, _landmarks(base_mesh, landmark_points(base_mesh))
    )
    targets = []
    if with_target:
        t_path = folder / "moved_face.obj"
        write_obj(
            t_path,
            TriMesh(
                similarity(src.vertices, scale=1.6, angle=0.5, shift=(40.0, 5.0, -10.0)),
                src.faces,
                "moved",
            ),
        )
        t_mesh = read_mesh(t_path)
        pts = {
            k: similarity(v[None], scale=1.6, angle=0.5, shift=(40.0, 5.0, -10.0))[0]
            for k, v in landmark_points(base_mesh).items()
        }
        targets.append(ModelEntry("moved", t_path, t_mesh, _landmarks(t_mesh, pts)))
    lib = library_from_dict(small_library_doc(), "test library", default_catalog())
    return Project(base, targets, lib, None, 0)


@pytest.fixture()
def project(tmp_path) -> Project:
    return make_project(tmp_path / "models")


@pytest.fixture()
def settings(tmp_path) -> QSettings:
    return QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)


def _discard_and_shut(w) -> None:
    """Teardown: no save prompt, plotters closed before the window goes."""
    w.doc.stack.setClean()
    w.files.dirty_without_undo = False
    w.shutdown()


@pytest.fixture()
def window_factory(qtbot, tmp_path, settings):
    """Build main windows that are closed (plotters first) at teardown."""
    from app.ui.main_window import MainWindow

    made = []

    def make(project, thumbnails=False, show=True, **kw):
        win = MainWindow(
            project,
            settings=settings,
            recovery_dir=tmp_path / "recovery",
            thumbnails=thumbnails,
            **kw,
        )
        qtbot.addWidget(win, before_close_func=_discard_and_shut)
        if show:
            win.show()
            qtbot.waitExposed(win)
            win.flush()
        made.append(win)
        return win

    yield make
    for w in made:
        w.shutdown()


@pytest.fixture()
def window(window_factory, project):
    return window_factory(project)
