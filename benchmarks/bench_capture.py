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
# --before REV runs this script again on that commit's app (BENCH_TREE, see compare())
sys.path.insert(0, os.environ.get("BENCH_TREE", str(ROOT)))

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
    ap.add_argument(
        "--before",
        metavar="REV",
        help="also run at this commit (a git archive of its app in benchmarks/.cache) and "
        "print both side by side, the runs alternating per expression",
    )
    ap.add_argument("--expression", nargs="+", help="only these examples")
    args = ap.parse_args(argv)
    if args.before:
        return compare(args)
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
        if args.expression and name not in args.expression:
            continue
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


def compare(args) -> int:
    """This tree against ``--before``'s, one expression at a time in alternation (each in a
    fresh process of its own tree, the setup excluded), then the table of both."""
    import subprocess
    import tempfile

    sha = subprocess.run(
        ["git", "rev-parse", "--short", args.before],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    tree = ROOT / "benchmarks" / ".cache" / "capture" / f"tree-{sha}"
    if not (tree / "app").exists():
        tree.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(
            ["git", "archive", sha, "app", "resources"], cwd=ROOT, check=True, capture_output=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    names = args.expression or [n for n, _ in load_base(args.ict)[1]]
    out: dict[str, dict[str, dict]] = {"before": {}, "after": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            for label, where in (("before", tree), ("after", ROOT)):
                res = Path(tmp) / f"{label}-{name}.json"
                cmd = [sys.executable, __file__, "--steps", str(args.steps), "--out", str(res)]
                cmd += ["--expression", name] + (["--ict", str(args.ict)] if args.ict else [])
                env = dict(os.environ, BENCH_TREE=str(where))
                subprocess.run(cmd, env=env, capture_output=True, text=True)
                doc = json.loads(res.read_text())
                out[label][name] = doc["expressions"][0]
    print(f"capture per expression, before = {args.before} ({sha}), after = this tree")
    print(
        f"{'expression':<12} {'s before':>9} {'s after':>8} {'x':>5}  {'share before':>12} "
        f"{'share after':>11}  {'zones':>9}"
    )
    for name in names:
        b, a = out["before"][name], out["after"][name]
        print(
            f"{name:<12} {b['seconds']:>9.2f} {a['seconds']:>8.2f} "
            f"{b['seconds'] / a['seconds']:>5.2f}  {b['share']:>12.4f} {a['share']:>11.4f}  "
            f"{b['zones']:>4d}/{a['zones']:<4d}"
        )
    sb = [out["before"][n]["seconds"] for n in names]
    sa = [out["after"][n]["seconds"] for n in names]
    print(f"mean {np.mean(sb):.2f} s -> {np.mean(sa):.2f} s; load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
