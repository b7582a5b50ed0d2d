"""Capture benchmark: seconds per expression on a base of about 30k vertices (target <= 5 s).

Run with ``.venv/bin/python benchmarks/bench_capture.py [--ict DIR] [--out FILE]``. It prints a
table and writes ``benchmarks/capture_results.json``. A script, not a test.

The base is the ICT-FaceKit fixture (``tests/data/blendshapes/ict_face.glb``: 8,090 vertices,
a real sculpted blendshape set) subdivided once at its edge midpoints (32k vertices); each
example is subdivided the same way (midpoints of its own edges), so the examples stay exact
blendshapes of the finer base. Its landmarks are projected onto the finer surface (which is the
same surface). With ``--ict DIR`` the full ICT generic face (11k vertices, 17 expressions) is
subdivided instead (44k vertices).

What is timed, per expression: :func:`app.model.capture.capture_expression` from the example's
vertices to the recorded library expression and its quality report (sampling, restriction
weights, zone selection and fit at N = 10 steps, rules, proportions, the warp of the whole base
and the comparison with the example). The per-base work done once for many expressions
(:class:`~app.model.capture.CaptureSetup`: candidate zones, surface-side labels) is timed apart.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from app.core.mesh import TriMesh  # noqa: E402
from app.io.meshes import read_glb_targets  # noqa: E402
from app.model.capture import CaptureOptions, CaptureSetup, capture_expression  # noqa: E402
from app.model.character import Character  # noqa: E402
from app.model.landmarks import LandmarkSet, load_landmarks, project_to_surface  # noqa: E402

FIXTURE = ROOT / "tests" / "data" / "blendshapes"
TARGET_S = 5.0


def subdivide(faces: np.ndarray, n_vertices: int):
    """Midpoint subdivision: (new faces, edges (E, 2)); vertex ``n + e`` is edge ``e``'s
    midpoint."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(e, axis=1)
    edges, inverse = np.unique(key, axis=0, return_inverse=True)
    m = n_vertices + inverse.reshape(3, -1).T  # midpoints of (01, 12, 20) per face
    a, b, c = faces.T
    ab, bc, ca = m.T
    new = np.concatenate([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])
    return new, edges


def finer(vertices: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.vstack([vertices, 0.5 * (vertices[edges[:, 0]] + vertices[edges[:, 1]])])


def load_base(ict_dir: Path | None):
    if ict_dir is None:
        neutral, targets = read_glb_targets(FIXTURE / "ict_face.glb")
        lms = load_landmarks(FIXTURE / "ict_face.landmarks.json", mesh=neutral)
        source = "tests/data/blendshapes/ict_face.glb"
    else:
        from app.model.capture import read_examples

        neutral, targets = read_examples(ict_dir)
        lms = load_landmarks(
            ROOT / "resources" / "blendshapes" / "ict_generic.landmarks.json", mesh=neutral
        )
        source = str(ict_dir)
    faces, edges = subdivide(neutral.faces, neutral.n_vertices)
    mesh = TriMesh(finer(neutral.vertices, edges), faces, "ict_subdivided")
    codes = list(lms)
    sps = project_to_surface(mesh, lms.points(codes))
    base = Character(mesh, LandmarkSet(points=dict(zip(codes, sps, strict=True))), "ict")
    examples = [(n, finer(v, edges)) for n, v in targets]
    return base, examples, source


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ict", type=Path, help="the full ICT generic face folder (17 shapes)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "capture_results.json")
    ap.add_argument("--steps", type=int, default=10)
    args = ap.parse_args(argv)
    from app.jobs import load_default_or

    base, examples, source = load_base(args.ict)
    library = load_default_or(None)
    t0 = time.perf_counter()
    setup = CaptureSetup(base, library)
    setup_s = time.perf_counter() - t0
    # Restriction labels are computed on first use: warm them up as part of the setup.
    t0 = time.perf_counter()
    for rule in setup.rules:
        setup.restriction(rule.restriction)
    setup_s += time.perf_counter() - t0
    opts = CaptureOptions(steps=args.steps)
    print(
        f"base: {source}, subdivided to {base.mesh.n_vertices} vertices, "
        f"{len(setup.rules)} candidate zones; setup {setup_s:.2f} s (once per base)"
    )
    print(f"{'expression':<12} {'seconds':>8} {'zones':>6} {'share':>6}  phases (s)")
    rows = []
    for name, verts in examples:
        t0 = time.perf_counter()
        res = capture_expression(setup, name, verts, opts)
        wall = time.perf_counter() - t0
        phases = {k: round(v, 3) for k, v in res.timings.items()}
        rows.append(
            {
                "expression": name,
                "seconds": wall,
                "zones": res.quality.zones,
                "share": res.quality.share,
                "phases": phases,
            }
        )
        print(
            f"{name:<12} {wall:>8.2f} {res.quality.zones:>6d} {res.quality.share:>6.3f}  {phases}",
            flush=True,
        )
    secs = [r["seconds"] for r in rows]
    verdict = "PASS" if max(secs) <= TARGET_S else "MISS"
    print(
        f"per expression: mean {np.mean(secs):.2f} s, max {max(secs):.2f} s "
        f"(target <= {TARGET_S:g} s): {verdict}"
    )
    doc = {
        "benchmark": "capture",
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "numpy": np.__version__,
        },
        "base": source,
        "vertices": base.mesh.n_vertices,
        "steps": args.steps,
        "setup_seconds": setup_s,
        "target_seconds": TARGET_S,
        "verdict": verdict,
        "mean_seconds": float(np.mean(secs)),
        "max_seconds": float(max(secs)),
        "expressions": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"-> {args.out}")
    return 0 if verdict == "PASS" else 1


if __name__ == "__main__":
    sys.exit(main())
