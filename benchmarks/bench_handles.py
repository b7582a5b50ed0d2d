"""UI benchmark: dragging a zone handle on a 100k-vertex base, until the preview shows it.

Run with ``xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python
benchmarks/bench_handles.py`` (it needs an X display for the Qt viewport).

What is measured
----------------
The bundled base face subdivided by edge midpoints to at least 100k vertices (landmarks
projected onto it) is the project's base, with the default library. In the Zones mode, the
selected zone of ``smile`` has its ring handle moved 40 times, as a drag does (one merge key
for the whole drag), each move through the window's own path:

1. **edit** -- ``ZoneTool.move``: the rule the handle implies, the library validated and
   pushed on the undo stack (merged), the Rule editor's form and the overlays told;
2. **bake** -- the preview re-applying the edited expression to the 100k vertices (in the
   worker thread above 40k vertices; here waited for);
3. **redraw** -- the window's coalesced redraw: the blend into the viewport's buffers, the
   markers, the zones and handles, and a VTK render of the base's view.

The sum is the time from a mouse move to the preview showing it. Medians and 95th
percentiles after a warm-up.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from PySide6.QtCore import QSettings  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from benchmarks.bench_ui import big_project  # noqa: E402

MOVES = 40


def ms(samples):
    s = sorted(samples)
    return statistics.median(s) * 1e3, s[int(0.95 * (len(s) - 1))] * 1e3


def main() -> int:
    if not os.environ.get("DISPLAY"):
        print("bench_handles needs a display: run it under xvfb-run", file=sys.stderr)
        return 2
    app = QApplication.instance() or QApplication(sys.argv[:1])
    from app.model.project import Project
    from app.ui.main_window import MainWindow

    big, _ = big_project()
    fine = big.targets[0]
    project = Project(fine, [], big.library, None, 0)
    scratch = Path(tempfile.mkdtemp(prefix="bench_handles_"))
    settings = QSettings(str(scratch / "settings.ini"), QSettings.Format.IniFormat)
    win = MainWindow(project, settings=settings, thumbnails=False, recovery_dir=scratch / "r")
    win.resize(1500, 900)
    win.show()
    for _ in range(20):
        app.processEvents()
    name = "smile"
    win.library.select(name)
    win.modes.set_mode("zones")
    win.preview.set_weight(name, 1.0)
    win.preview.ensure(fine, [name], wait=True)
    win.flush()
    tool = win.zone_tool
    at = tool.handle_points()
    centre, ring = at["centre"], at["ring"]
    print(
        f"base: {fine.mesh.n_vertices} vertices, {len(fine.mesh.faces)} triangles; "
        f"zone {tool.current()[2].id} of {name}"
    )
    edit, bake, redraw, total, render = [], [], [], [], []
    for k in range(MOVES + 5):
        p = centre + (ring - centre) * (1.0 + 0.3 * np.sin(k / 4.0))
        t0 = time.perf_counter()
        tool.move("ring", p, merge="bench drag")
        t1 = time.perf_counter()
        win.preview.ensure(fine, [name], wait=True)
        t2 = time.perf_counter()
        win.flush()  # the coalesced redraw, which renders the base's view
        t3 = time.perf_counter()
        win.base_view.render_now()  # a second render alone: what rendering costs here
        t4 = time.perf_counter()
        if k >= 5:  # warm-up
            edit.append(t1 - t0)
            bake.append(t2 - t1)
            redraw.append(t3 - t2)
            total.append(t3 - t0)
            render.append(t4 - t3)
    steps = win.doc.stack.count()
    win.doc.stack.setClean()
    win.shutdown()
    win.close()
    print(f"{'':34s}{'median':>9s}{'p95':>9s}")
    for label, s in (
        ("edit (rule, validate, push)", edit),
        ("bake (apply to the vertices)", bake),
        ("redraw (blend, overlays, render)", redraw),
        ("mouse move to preview shown", total),
        ("of which one VTK render", render),
    ):
        med, p95 = ms(s)
        print(f"{label:34s}{med:>7.1f}ms{p95:>7.1f}ms")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average {load:.1f} on {os.cpu_count()} cores")
    print(f"undo steps for the whole drag of {MOVES + 5} moves: {steps}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
