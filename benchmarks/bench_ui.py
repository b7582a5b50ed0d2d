"""UI benchmark: the intensity slider on a 100k-vertex target, with and without rendering.

Run with ``make bench-ui`` (or ``xvfb-run -a -s "-screen 0 1600x1000x24"
.venv/bin/python benchmarks/bench_ui.py``): it needs an X display for the Qt viewport and
prints a table; ``--json PATH`` also writes the numbers.

What is measured
----------------
The bundled base face (or the test face when the bundled content is missing), subdivided by
edge midpoints until it has at least 100k vertices, with its landmarks projected onto the
finer surface. Three expressions of the library are applied to it and baked into morph
targets (not timed: that happens once per edit). Then, for 200 slider positions of a mix of
the three (one slider sweeping 0..100 %, two held):

1. **mesh update** -- what a slider move costs before rendering: ``MorphMixer.blend`` writing
   the blended points and unit normals straight into the VTK arrays of the viewport, plus
   marking them modified. Target: <= 10 ms.
2. **frame** -- the same plus a synchronous ``Render()`` of that viewport (600 x 700 pixels)
   on this machine's OpenGL (Mesa llvmpipe under Xvfb here, no GPU).
3. **application frame** -- a slider value set on the library panel's row, through the
   preview, the window's redraw (markers riding the surface) and the render, all in the main
   window.

Medians and 95th percentiles, after a warm-up.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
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

from app.core.mesh import TriMesh  # noqa: E402
from app.model.landmarks import LandmarkSet, project_to_surface  # noqa: E402
from app.model.project import ModelEntry, Project  # noqa: E402

TARGET_MS = 10.0
N_MOVES = 200


def subdivide(mesh: TriMesh) -> TriMesh:
    """Split every triangle into four at its edge midpoints (shared edges share the point)."""
    f = mesh.faces
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(edges, axis=0, return_inverse=True)
    mid = mesh.vertices[uniq].mean(axis=1)
    n = mesh.n_vertices
    m = len(f)
    ab, bc, ca = (n + inv[:m], n + inv[m : 2 * m], n + inv[2 * m :])
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    faces = np.concatenate(
        [
            np.stack([a, ab, ca], 1),
            np.stack([ab, b, bc], 1),
            np.stack([ca, bc, c], 1),
            np.stack([ab, bc, ca], 1),
        ]
    )
    return TriMesh(np.vstack([mesh.vertices, mid]), faces, mesh.name)


def big_project(min_vertices: int = 100_000) -> tuple[Project, list[str]]:
    from app.core.resources import DEFAULT_BASE_MESH, DEFAULT_LIBRARY, landmarks_beside
    from app.io.meshes import read_mesh
    from app.model.library import library_from_dict, load_library

    if DEFAULT_BASE_MESH.exists() and DEFAULT_LIBRARY.exists():
        from app.model.landmarks import load_landmarks

        mesh = read_mesh(DEFAULT_BASE_MESH)
        lms = load_landmarks(landmarks_beside(DEFAULT_BASE_MESH), mesh=mesh)
        lib = load_library(DEFAULT_LIBRARY)
        path = DEFAULT_BASE_MESH
    else:  # the test content
        from app.model.catalog import default_catalog
        from tests.conftest import DATA, landmark_points, small_library_doc

        path = DATA / "mediapipe_canonical_face_model.obj"
        mesh = read_mesh(path)
        pts = landmark_points(mesh)
        lms = LandmarkSet(
            points=dict(
                zip(pts, project_to_surface(mesh, np.array(list(pts.values()))), strict=True)
            )
        )
        lib = library_from_dict(small_library_doc(), "test", default_catalog())
    fine = mesh
    while fine.n_vertices < min_vertices:
        fine = subdivide(fine)
    codes = list(lms)
    sps = project_to_surface(fine, np.array([lms[c].point for c in codes]))
    fine_lms = LandmarkSet(points=dict(zip(codes, sps, strict=True)))
    base = ModelEntry("base", path, mesh, lms)
    target = ModelEntry("big", path.with_name("big.obj"), fine, fine_lms)
    names = lib.expression_names()[:3]
    return Project(base, [target], lib, None, 0), names


def stats(samples: list[float]) -> dict:
    s = sorted(samples)
    return {
        "median_ms": round(statistics.median(s) * 1e3, 3),
        "p95_ms": round(s[int(0.95 * (len(s) - 1))] * 1e3, 3),
        "max_ms": round(s[-1] * 1e3, 3),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument(
        "--target",
        type=Path,
        help="a landmarked mesh to use as the target instead of the subdivided base (e.g. "
        "benchmarks/.cache/big/cat_3x.ply from bench_big.py); the time to open it (read, "
        "window, first frame) is printed too",
    )
    args = ap.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        print(
            "bench_ui needs a display: run it under xvfb-run (see the module docstring)",
            file=sys.stderr,
        )
        return 2
    app = QApplication.instance() or QApplication(sys.argv[:1])
    from app.ui.main_window import MainWindow

    t0 = time.perf_counter()
    if args.target:
        from app.jobs import load_character

        project, names = big_project(0)
        char = load_character(args.target)
        project.targets[0] = ModelEntry("big", args.target, char.mesh, char.landmarks)
    else:
        project, names = big_project()
    target = project.targets[0]
    print(
        f"target: {target.mesh.n_vertices} vertices, {len(target.mesh.faces)} triangles "
        f"(built in {time.perf_counter() - t0:.1f} s); expressions {', '.join(names)}"
    )
    scratch = Path(tempfile.mkdtemp(prefix="bench_ui_"))  # throw-away settings and recovery
    settings = QSettings(str(scratch / "settings.ini"), QSettings.Format.IniFormat)
    win = MainWindow(
        project,
        settings=settings,
        thumbnails=False,
        recovery_dir=scratch / "recovery",
    )
    win.resize(1500, 900)
    win.show()
    handle = win.windowHandle()
    while handle is None or not handle.isExposed():
        app.processEvents()
        handle = win.windowHandle()
    win.target_view.render_now()
    open_s = time.perf_counter() - t0
    print(f"opened: read, window and first frame in {open_s:.2f} s")
    for _ in range(20):
        app.processEvents()
    view = win.target_view
    preview = win.preview
    t0 = time.perf_counter()
    preview.ensure(target, names, wait=True)
    bake_s = time.perf_counter() - t0
    mixer = preview.mixer(target)
    pts, nrm = view.shape_buffers()
    weights = {names[0]: 0.0, names[1]: 0.4, names[2]: 0.25}
    sweep = np.linspace(0.0, 1.0, N_MOVES)

    def update(w):
        weights[names[0]] = float(w)
        mixer.blend(weights, out=pts, normals_out=nrm)
        view.shape_modified()

    for w in sweep[:20]:  # warm-up
        update(w)
        view.render_now()
    upd, frame = [], []
    for w in sweep:
        t = time.perf_counter()
        update(w)
        t1 = time.perf_counter()
        view.render_now()
        t2 = time.perf_counter()
        upd.append(t1 - t)
        frame.append(t2 - t)
    # the whole application path: the slider row, the preview, the redraw, the render
    win.library.follow.setChecked(False)
    for n, w in weights.items():
        if n != names[0]:
            win.library.row(n).slider.setValue(round(w * 100))
    win.flush()
    slider = win.library.row(names[0]).slider
    app_frame = []
    if os.environ.get("BENCH_PROFILE"):
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
    for k in range(60):
        t = time.perf_counter()
        slider.setValue(k % 101)
        win.flush()  # what the zero-delay timer does at the next turn; it renders the view
        app_frame.append(time.perf_counter() - t)
    if os.environ.get("BENCH_PROFILE"):
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
    size = view.plotter.renderer.GetSize()
    renderer = view.plotter.ren_win.ReportCapabilities().splitlines()
    gl = next((ln.split(":", 1)[1].strip() for ln in renderer if "OpenGL renderer" in ln), "?")
    win.doc.stack.setClean()
    win.shutdown()
    win.close()

    res = {
        "vertices": target.mesh.n_vertices,
        "triangles": len(target.mesh.faces),
        "active_morph_targets": 3,
        "bake_seconds": round(bake_s, 3),
        "open_seconds": round(open_s, 3),
        "mesh_update": stats(upd),
        "frame": stats(frame),
        "app_frame": stats(app_frame),
        "viewport_pixels": list(size),
        "opengl": gl,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "python": platform.python_version(),
    }
    ok = res["mesh_update"]["median_ms"] <= TARGET_MS and res["mesh_update"]["p95_ms"] <= TARGET_MS
    print(f"baking 3 expressions (once per edit): {bake_s * 1e3:.0f} ms")
    print(f"{'':28s}{'median':>10s}{'p95':>10s}{'max':>10s}")
    for key, label in (
        ("mesh_update", "mesh update (no render)"),
        ("frame", "frame incl. VTK render"),
        ("app_frame", "application slider frame"),
    ):
        r = res[key]
        print(f"{label:28s}{r['median_ms']:>8.2f}ms{r['p95_ms']:>8.2f}ms{r['max_ms']:>8.2f}ms")
    print(f"viewport {size[0]}x{size[1]} px, OpenGL: {gl}")
    print(f"mesh update <= {TARGET_MS:.0f} ms: {'PASS' if ok else 'MISS'}")
    res["pass"] = ok
    if args.json:
        args.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
