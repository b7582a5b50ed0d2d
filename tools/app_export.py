"""Export from the application itself (its Export job: clone and write), headless under a
virtual display: the textured character as the target, every expression, GLB + OBJ + USD.
Used by ``tools/check_exports.py --app`` so the application's files get the same checks.

    xvfb-run -a python tools/app_export.py MESH OUT_DIR
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    mesh_path, out = Path(argv[0]), Path(argv[1])
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication(sys.argv[:1])
    from app.io.meshes import read_mesh
    from app.ui.document import default_project, entry_from_mesh
    from app.ui.main_window import MainWindow

    project = default_project()
    project.targets = [entry_from_mesh(mesh_path, read_mesh(mesh_path))]
    tmp = Path(tempfile.mkdtemp(prefix="app-export-"))
    win = MainWindow(
        project,
        settings=QSettings(str(tmp / "s.ini"), QSettings.Format.IniFormat),
        recovery_dir=tmp / "recovery",
        thumbnails=False,
    )
    win.show()
    target = project.targets[0].name
    job = win.export([target], win.doc.library.expression_names(), out, glb=True, obj=True,
                     usd=True)  # fmt: skip
    start = time.time()
    while job is not None and not job.done and time.time() - start < 600:
        app.processEvents()
        time.sleep(0.02)
    ok = job is not None and job.outcome == "ok"
    print("APP_EXPORT", "ok" if ok else f"failed: {getattr(job, 'error', None)}")
    for p in win.last_export or []:
        print("APP_WROTE", p)
    win.doc.stack.setClean()
    win.files.dirty_without_undo = False
    win.shutdown() if hasattr(win, "shutdown") else win.close()
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
