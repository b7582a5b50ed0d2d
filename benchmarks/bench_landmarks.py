"""Assisted-landmarking benchmark: accuracy against hand-placed landmarks, and time.

Run with ``.venv/bin/python benchmarks/bench_landmarks.py [--json OUT] [--big-mesh MESH]``.
A script, not a test:
it prints markdown tables (pasted into ``docs/landmarking/README.md``).

Ground truth
------------
- The shipped models ``resources/models/<stem>.obj`` with their hand-placed
  ``<stem>.landmarks.json`` (base face, lee_perry_smith, suzanne, cat_head), whichever exist.
- The MediaPipe canonical face in ``tests/data`` with landmarks at MediaPipe vertex ids
  (``tests/conftest.py``), which always exists.

Errors are per landmark, divided by the model's own inter-ocular distance (``ex_r``-``ex_l``).

What is measured
----------------
1. Detection (human-like models): the detected landmarks against the hand-placed ones, as
   ``detect`` returns them (the outline, nasion and glabella derived from the other detected
   landmarks) and with MediaPipe's own points for every code (``derive=False``, the method
   before).
2. Proposals from 4, 6 and 8 picks (:data:`PICKS`) on every target, carried from the base
   face's landmarks (or the canonical face's when the base face is not shipped): the picks are
   the target's own hand-placed landmarks, the other landmarks are scored; with the geometric
   rules (the default) and with the plain transfer (``refine=False``, the method before).
3. Time: detection (view search included) on a mesh of about 35k vertices (``--big-mesh``;
   by default the shipped head scan, or the canonical face, subdivided to 30k or more), cold
   (MediaPipe import and model load included) and warm (median of 3); proposals: the first call on a
   fresh mesh (its normals, openings and thin parts not yet cached) and the median of 20
   repeated calls; the very first proposal of a process also reads the bundled base mesh and
   runs the rules on it once.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.core.mesh import TriMesh  # noqa: E402
from app.core.resources import MODELS  # noqa: E402
from app.io.meshes import read_mesh  # noqa: E402
from app.model.landmarks import LandmarkSet, load_landmarks, project_to_surface  # noqa: E402

PICKS = {
    4: ("ex_r", "ex_l", "prn", "sto"),
    6: ("ex_r", "ex_l", "prn", "ch_r", "ch_l", "gn"),
    8: ("ex_r", "ex_l", "prn", "ch_r", "ch_l", "gn", "n", "sn"),
}
HUMANS = ("base_face", "lee_perry_smith")
TARGETS = ("lee_perry_smith", "suzanne", "cat_head")
CANONICAL = ROOT / "tests" / "data" / "meshes" / "mediapipe_canonical_face_model.obj"


def shipped(stem: str):
    for ext in (".obj", ".ply", ".glb"):
        mesh = MODELS / (stem + ext)
        lms = MODELS / (stem + ".landmarks.json")
        if mesh.exists() and lms.exists():
            m = read_mesh(mesh)
            return m, load_landmarks(lms, mesh=m)
    return None


def canonical_model():
    from tests.conftest import landmark_points

    mesh = read_mesh(CANONICAL)
    pts = landmark_points(mesh)
    codes = list(pts)
    sps = project_to_surface(mesh, np.array([pts[c] for c in codes]))
    return mesh, LandmarkSet(points=dict(zip(codes, sps, strict=True)))


def errors(got: dict, truth: LandmarkSet) -> dict[str, float]:
    iod = float(np.linalg.norm(truth["ex_r"].point - truth["ex_l"].point))
    return {
        c: float(np.linalg.norm(np.asarray(p) - truth[c].point)) / iod
        for c, p in got.items()
        if c in truth
    }


OUTLINE = ("t_r", "t_l", "go_r", "go_l", "zy_r", "zy_l", "tr", "ft_r", "ft_l")


def summary(err: dict[str, float], worst: int = 5) -> dict:
    if not err:
        return {"n": 0}
    vals = np.array(list(err.values()))
    weakest = sorted(err, key=err.get, reverse=True)[:worst]
    inner = [v for c, v in err.items() if c not in OUTLINE]
    outer = [v for c, v in err.items() if c in OUTLINE]
    return {
        "n": len(vals),
        "mean": float(vals.mean()),
        "median": float(np.median(vals)),
        "max": float(vals.max()),
        "weakest": {c: round(err[c], 3) for c in weakest},
        "mean_no_outline": float(np.mean(inner)) if inner else None,
        "n_no_outline": len(inner),
        "mean_outline": float(np.mean(outer)) if outer else None,
    }


def detection_accuracy(models, landmarker) -> dict:
    from app.detect.pipeline import detect
    from app.render.detection import DetectionRenderer

    out = {}
    for name, (mesh, truth) in models.items():
        for derive in (True, False):
            with DetectionRenderer(mesh.vertices, mesh.faces) as r:
                det = detect(mesh, r, landmarker, derive=derive)
            row = {
                "detected": det.detected,
                "message": det.message,
                "seconds": round(det.seconds, 2),
                "derived": list(det.derived),
            }
            if det.detected:
                err = errors({c: sp.point for c, sp in det.points.items()}, truth)
                row |= summary(err)
                conf = det.confidence
                sure = [err[c] for c in err if conf.get(c, 0) >= 0.5]
                row["mean_confident"] = float(np.mean(sure)) if sure else None
                row["n_confident"] = len(sure)
                row["per_landmark"] = {c: round(v, 3) for c, v in err.items()}
            out[name if derive else f"{name} (MediaPipe only)"] = row
            if not det.detected:
                break
    return out


def proposal_accuracy(template: LandmarkSet, targets) -> dict:
    from app.model.proposals import propose_from_picks

    out = {}
    for name, (mesh, truth) in targets.items():
        out[name] = {}
        for k, codes in PICKS.items():
            codes = [c for c in codes if c in truth and c in template]
            picks = LandmarkSet(points={c: truth[c] for c in codes})
            wanted = [c for c in truth if c not in picks]
            fresh = TriMesh(mesh.vertices, mesh.faces, mesh.name)  # nothing cached on it
            t0 = time.perf_counter()
            props = propose_from_picks(fresh, picks, template, codes=wanted)
            first = time.perf_counter() - t0
            err = errors({c: p.point.point for c, p in props.items()}, truth)
            fresh = TriMesh(mesh.vertices, mesh.faces, mesh.name)
            t0 = time.perf_counter()
            plain = propose_from_picks(fresh, picks, template, codes=wanted, refine=False)
            first_plain = time.perf_counter() - t0
            err_plain = errors({c: p.point.point for c, p in plain.items()}, truth)
            t, t_plain = [], []
            for _ in range(20):
                t0 = time.perf_counter()
                propose_from_picks(mesh, picks, template)
                t.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                propose_from_picks(mesh, picks, template, refine=False)
                t_plain.append(time.perf_counter() - t0)
            out[name][k] = summary(err) | {
                "ms": 1000 * statistics.median(t),
                "ms_first": 1000 * first,
                "plain": summary(err_plain)
                | {"ms": 1000 * statistics.median(t_plain), "ms_first": 1000 * first_plain},
                "per_landmark": {c: round(v, 3) for c, v in err.items()},
                "per_landmark_plain": {c: round(v, 3) for c, v in err_plain.items()},
            }
    return out


def big_mesh(path: str | None = None):
    """The mesh detection is timed on: ``path`` (``--big-mesh``), or a subdivided shipped one."""
    if path:
        return read_mesh(path), Path(path).name
    import trimesh

    src = shipped("lee_perry_smith")
    mesh = src[0] if src else read_mesh(CANONICAL)
    v, f = mesh.vertices, mesh.faces
    while len(v) < 30000:
        v, f = trimesh.remesh.subdivide(v, f)
    return TriMesh(np.asarray(v), np.asarray(f), "subdivided"), f"{mesh.name} subdivided"


def cold_detection(path: str | None = None) -> None:
    """In a fresh process (``--cold``): time imports, model load, set-up and detection."""
    t0 = time.perf_counter()
    from app.detect.pipeline import detect
    from app.render.detection import DetectionRenderer

    t_import = time.perf_counter() - t0
    mesh, _ = big_mesh(path)
    t1 = time.perf_counter()
    with DetectionRenderer(mesh.vertices, mesh.faces) as r:
        det = detect(mesh, r)
    print(t_import + time.perf_counter() - t1, det.detected)


def detection_time(path: str | None = None) -> dict:
    """Cold: a fresh process (imports, model load, renderer set-up; mesh reading excluded)."""
    import subprocess

    from app.detect.landmarker import FaceLandmarker
    from app.detect.pipeline import detect
    from app.render.detection import DetectionRenderer

    cmd = [sys.executable, __file__, "--cold"] + (["--big-mesh", str(path)] if path else [])
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)
    cold_s, cold_ok = out.stdout.split()[-2:]
    mesh, name = big_mesh(path)
    warm, dets = [], []
    with FaceLandmarker() as lm:
        for _ in range(4):
            with DetectionRenderer(mesh.vertices, mesh.faces) as r:
                t1 = time.perf_counter()
                dets.append(detect(mesh, r, lm))
                warm.append(time.perf_counter() - t1)
    return {
        "mesh": name,
        "vertices": mesh.n_vertices,
        "detected": cold_ok == "True" and all(d.detected for d in dets),
        "cold_s": float(cold_s),
        "warm_s": statistics.median(warm[1:]),
        "views_tried": dets[0].scores.get("candidates"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument(
        "--big-mesh",
        metavar="MESH",
        help="the mesh detection is timed on (about 35k vertices; default: the "
        "shipped head scan, or the canonical face, subdivided)",
    )
    ap.add_argument("--cold", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.cold:
        cold_detection(args.big_mesh)
        return 0

    from app.detect.landmarker import FaceLandmarker

    models = {s: shipped(s) for s in set(HUMANS) | set(TARGETS)}
    models = {k: v for k, v in models.items() if v is not None}
    humans = {"mediapipe_canonical (tests/data)": canonical_model()}
    humans |= {s: models[s] for s in HUMANS if s in models}
    base = models.get("base_face")
    template = base[1] if base else canonical_model()[1]
    targets = {s: models[s] for s in TARGETS if s in models}
    if not targets:  # nothing shipped yet: at least score the canonical face against itself
        targets = {"mediapipe_canonical (tests/data)": canonical_model()}

    results = {"template": "base_face" if base else "mediapipe_canonical (tests/data)"}
    # The first proposal of a process also reads the bundled base mesh and runs the rules on it
    # once (detection's derived codes would do it otherwise): timed before anything else.
    from app.model.landmark_rules import template_offsets
    from app.model.proposals import bundled_template_mesh

    t0 = time.perf_counter()
    tmesh = bundled_template_mesh(template)
    if tmesh is not None:
        template_offsets(tmesh, {c: sp.point for c, sp in template.items()})
    results["first_proposal_setup_ms"] = 1000 * (time.perf_counter() - t0)
    with FaceLandmarker() as lm:
        results["detection"] = detection_accuracy(humans, lm)
        # The other shipped targets must not be detected wrongly either.
        results["detection_others"] = detection_accuracy(
            {s: models[s] for s in TARGETS if s in models and s not in humans}, lm
        )
    results["proposals"] = proposal_accuracy(template, targets)
    results["time"] = detection_time(args.big_mesh)

    def no_outline(r):
        return (
            f"{r['mean_no_outline']:.3f} ({r['n_no_outline']})"
            if r.get("mean_no_outline") is not None
            else ""
        )

    def outline(r):
        return f"{r['mean_outline']:.3f}" if r.get("mean_outline") is not None else ""

    print("## Detection (error / inter-ocular distance)\n")
    print(
        "| model | result | mean | median | max | mean without outline (n) | outline mean "
        "| mean (conf >= 0.5) | weakest |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, r in {**results["detection"], **results["detection_others"]}.items():
        if r["detected"]:
            derived = f", {len(r['derived'])} derived" if r["derived"] else ""
            print(
                f"| {name} | {r['n']} detected{derived} | {r['mean']:.3f} | "
                f"{r['median']:.3f} | {r['max']:.3f} | {no_outline(r)} | {outline(r)} | "
                f"{r['mean_confident']:.3f} ({r['n_confident']}) | "
                f"{', '.join(f'{c} {v:.2f}' for c, v in r['weakest'].items())} |"
            )
        else:
            print(f"| {name} | {r['message']} | | | | | | | |")
    print(f"\n## Proposals from picks (template: {results['template']})\n")
    print(
        "| target | picks | mean | median | max | mean without outline | outline mean | "
        "plain transfer: mean (without outline) | time first / repeated (ms) | "
        "plain, first / repeated (ms) | weakest |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, per in results["proposals"].items():
        for k, r in per.items():
            p = r["plain"]
            print(
                f"| {name} | {k} | {r['mean']:.3f} | {r['median']:.3f} | {r['max']:.3f} | "
                f"{r['mean_no_outline']:.3f} | {outline(r)} | {p['mean']:.3f} "
                f"({p['mean_no_outline']:.3f}) | {r['ms_first']:.0f} / {r['ms']:.0f} | "
                f"{p['ms_first']:.0f} / {p['ms']:.0f} | "
                f"{', '.join(f'{c} {v:.2f}' for c, v in r['weakest'].items())} |"
            )
    print(
        f"\nfirst proposal of the process: {results['first_proposal_setup_ms']:.0f} ms more "
        "(bundled base mesh read, rules run on it once)"
    )
    t = results["time"]
    print(
        f"\n## Time\n\ndetection on {t['mesh']} ({t['vertices']} vertices, "
        f"{t['views_tried']} views searched): cold {t['cold_s']:.2f} s (fresh process: "
        f"MediaPipe import, model load and renderer set-up included), warm "
        f"{t['warm_s']:.2f} s (median of 3, renderer set-up included)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
