"""How well libraries clone onto the bundled characters: residuals, folds, symmetry.

    .venv/bin/python benchmarks/clone_quality.py [--json OUT] [--library NAME=PATH ...]
    .venv/bin/python benchmarks/clone_quality.py --variants      # the ablation of the solve

A script, not a test. For each library (default: the bundled default library and the
captured ICT library) and each bundled target it clones every expression and reports:

* **reached**: the reached measure-expression pairs within tolerance, of all reached pairs;
* **median / worst error**: |achieved - stored| / tolerance over the reached pairs, for the
  rules alone and after the solve;
* **folds**: triangles whose normal turns by more than 90 degrees between the neutral and the
  clone (a fold in the surface), summed over the expressions, and the most in one clone;
* **asymmetry** of the expressions that are symmetric on the base (every ``_r`` / ``_l`` pair
  of proportions within tolerance of each other, see ``app.model.cloning.is_symmetric``):
  the largest |achieved_r - achieved_l| / tolerance over the measure pairs, mean over those
  expressions; and the vertex asymmetry of the displacement, sum |d(v) - M d(m(v))| /
  sum (|d(v)| + |d(m(v))|) over the face (``m(v)`` the vertex nearest v's mirror image
  through the target's symmetry plane, ``M`` the reflection; 0 = mirror-symmetric);
* **scale spread**: the mean |s_i - s_j| of the solved scales of overlapping zones, and the
  share of scales at a bound (0 or 4).

``--variants`` runs the same with the solve's regularisation switched part by part
(``VARIANTS``: ``app.model.cloning.CloneOptions``), from the solve before the change
(every zone free) to the shipped one; DESIGN-DECISIONS quotes its table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.core.resources import DEFAULT_LIBRARY, default_target_meshes  # noqa: E402
from app.deform.geometry import face_normals  # noqa: E402
from app.jobs import load_character  # noqa: E402
from app.model.cloning import (  # noqa: E402
    DEFAULT_OPTIONS,
    CloneOptions,
    clone_expression,
    is_symmetric,
)
from app.model.cloning.clone import _Solve  # noqa: E402
from app.model.library import load_library  # noqa: E402
from app.model.proposals import mirror_plane  # noqa: E402
from benchmarks.fidelity_core import add_option_argument, parse_options  # noqa: E402

OFF = {"smooth_weight": 0.0, "mirror_weight": 0.0, "mirror_tie": False, "robust_scale": 0.0}
VARIANTS = {
    "before (every zone free)": CloneOptions(**OFF),
    "tie mirror partners, any target": CloneOptions(
        **{**OFF, "mirror_tie": True, "tie_target_within": float("inf")}
    ),
    "overlap smoothness": CloneOptions(**{**OFF, "smooth_weight": 2.0}),
    "smoothness + mirror pull + tie": CloneOptions(
        **{**OFF, "smooth_weight": 2.0, "mirror_weight": 1.0, "mirror_tie": True}
    ),
    "soft L1 only": CloneOptions(**{**OFF, "robust_scale": 2.0}),
    "shipped": DEFAULT_OPTIONS,
}
LIBRARIES = {
    "default": DEFAULT_LIBRARY,
    "ict": ROOT / "resources" / "blendshapes" / "ict_captured_library.json",
}


def folds(char, verts) -> int:
    """Triangles whose normal turns by more than 90 degrees (non-degenerate ones)."""
    n0 = face_normals(char.mesh.vertices, char.mesh.faces, unit=False)
    n1 = face_normals(verts, char.mesh.faces, unit=False)
    area = np.linalg.norm(n0, axis=1)
    ok = area > 1e-9 * np.median(area)
    return int(((n0 * n1).sum(axis=1)[ok] < 0).sum())


class Mirror:
    """Vertex mirror map of a target through its symmetry plane, on the face region."""

    def __init__(self, char):
        plane = mirror_plane(char.mesh, char.landmarks)
        v = char.mesh.vertices
        fr = char.frame
        near = np.linalg.norm(v - fr.origin, axis=1) < 1.5 * fr.scale
        dist, idx = char.mesh.kdtree.query(plane.reflect(v[near]))
        keep = dist < 0.02 * fr.scale
        self.src = np.flatnonzero(near)[keep]
        self.dst = idx[keep]
        self.plane = plane
        self.coverage = float(keep.mean()) if len(keep) else 0.0

    def asymmetry(self, char, verts) -> float:
        d = verts - char.mesh.vertices
        a, b = d[self.src], d[self.dst]
        n = self.plane.normal
        mb = b - 2.0 * (b @ n)[:, None] * n
        den = np.linalg.norm(a, axis=1).sum() + np.linalg.norm(b, axis=1).sum()
        return float(np.linalg.norm(a - mb, axis=1).sum() / den) if den > 0 else 0.0


def pair_asymmetry(result) -> float:
    """Largest |achieved_r - achieved_l| / tolerance over the clone's measure pairs."""
    by = {r.measure: r for r in result.residuals if not r.refused}
    worst = 0.0
    for n, r in by.items():
        if n.endswith("_r") and n[:-2] + "_l" in by:
            worst = max(worst, abs(r.achieved - by[n[:-2] + "_l"].achieved) / r.tolerance)
    return worst


def scale_spread(expr, library, target, params, options=DEFAULT_OPTIONS) -> tuple[float, float]:
    sv = _Solve(expr, target, library, options)
    c = sv.arrays.centre
    r = 1.0 / np.linalg.svd(sv.arrays.metric, compute_uv=False).min(axis=1)  # largest semi-axis
    s = np.array([p[0] for p in params])
    diffs = []
    for i in range(len(s)):
        for j in range(i + 1, len(s)):
            if np.linalg.norm(c[i] - c[j]) < r[i] + r[j]:
                diffs.append(abs(s[i] - s[j]))
    bounds = options.scale_bounds
    at_bound = np.mean((s <= bounds[0] + 1e-6) | (s >= bounds[1] - 1e-6))
    return (float(np.mean(diffs)) if diffs else 0.0), float(at_bound)


def measure(library_path: Path, targets, options=DEFAULT_OPTIONS) -> dict:
    lib = load_library(library_path)
    out = {}
    for char, mirror in targets:
        rows, errs0, errs1 = [], [], []
        ok = total = 0
        t0 = time.perf_counter()
        for e in lib.expressions:
            res = clone_expression(e, lib, char, options=options)
            reached = [r for r in res.residuals if r.role == "reached" and not r.refused]
            ok += sum(r.ok for r in reached)
            total += len(reached)
            errs0 += [abs(r.initial - r.stored) / r.tolerance for r in reached]
            errs1 += [abs(r.error) / r.tolerance for r in reached]
            sym = is_symmetric(e, lib)
            spread, at_bound = scale_spread(e, lib, char, res.params, options)
            rows.append(
                {
                    "expression": e.name,
                    "zones": len(e.zones),
                    "reached_ok": int(sum(r.ok for r in reached)),
                    "reached": len(reached),
                    "folds": folds(char, res.vertices),
                    "symmetric": sym,
                    "pair_asymmetry": pair_asymmetry(res) if sym else None,
                    "vertex_asymmetry": mirror.asymmetry(char, res.vertices) if sym else None,
                    "scale_spread": spread,
                    "scales_at_bound": at_bound,
                    "scales": [float(p[0]) for p in res.params],
                    "solve_seconds": res.solve_seconds,
                }
            )
        sym_rows = [r for r in rows if r["symmetric"]]
        out[char.name] = {
            "reached_ok": ok,
            "reached": total,
            "median_rules": float(np.median(errs0)),
            "median_solved": float(np.median(errs1)),
            "worst_rules": float(np.max(errs0)),
            "worst_solved": float(np.max(errs1)),
            "folds": sum(r["folds"] for r in rows),
            "folds_max": max(r["folds"] for r in rows),
            "symmetric_expressions": len(sym_rows),
            "pair_asymmetry": float(np.mean([r["pair_asymmetry"] for r in sym_rows]))
            if sym_rows
            else None,
            "vertex_asymmetry": float(np.mean([r["vertex_asymmetry"] for r in sym_rows]))
            if sym_rows
            else None,
            "scale_spread": float(np.mean([r["scale_spread"] for r in rows])),
            "scales_at_bound": float(np.mean([r["scales_at_bound"] for r in rows])),
            "mirror_coverage": mirror.coverage,
            "seconds": time.perf_counter() - t0,
            "expressions": rows,
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path, help="write everything measured here")
    ap.add_argument("--library", action="append", default=[], metavar="NAME=PATH")
    ap.add_argument("--per-expression", action="store_true")
    ap.add_argument("--variants", action="store_true", help="the ablation (VARIANTS)")
    add_option_argument(ap)
    args = ap.parse_args(argv)
    options = parse_options(args.option)
    libs = dict(LIBRARIES)
    if args.library:
        libs = dict(s.split("=", 1) for s in args.library)
    chars = [load_character(m) for m in default_target_meshes()]
    targets = [(c, Mirror(c)) for c in chars]
    if args.variants:
        return run_variants(libs, targets, args.json)
    doc = {}
    print(
        "library  target            reached    median rules->solved  worst rules->solved"
        "  folds (max)  sym  pair asym  vertex asym  spread  at bound"
    )
    for name, path in libs.items():
        doc[name] = measure(Path(path), targets, options)
        for t, r in doc[name].items():
            pa = f"{r['pair_asymmetry']:9.2f}" if r["pair_asymmetry"] is not None else " " * 9
            va = f"{r['vertex_asymmetry']:11.3f}" if r["vertex_asymmetry"] is not None else " " * 11
            print(
                f"{name:8s} {t:16s} {r['reached_ok']:4d} / {r['reached']:<4d} "
                f"{r['median_rules']:8.1f} -> {r['median_solved']:5.1f}      "
                f"{r['worst_rules']:6.0f} -> {r['worst_solved']:5.0f}    "
                f"{r['folds']:5d} ({r['folds_max']:3d}) {r['symmetric_expressions']:4d} "
                f"{pa}  {va}  {r['scale_spread']:6.2f}  {r['scales_at_bound']:7.2f}"
            )
            if args.per_expression:
                for e in r["expressions"]:
                    pa = (
                        f"{e['pair_asymmetry']:6.1f}"
                        if e["pair_asymmetry"] is not None
                        else "     -"
                    )
                    va = (
                        f"{e['vertex_asymmetry']:6.3f}"
                        if e["vertex_asymmetry"] is not None
                        else "     -"
                    )
                    print(
                        f"    {e['expression']:16s} z={e['zones']:2d} ok {e['reached_ok']:2d}"
                        f"/{e['reached']:2d} folds {e['folds']:4d} pair {pa} vert {va} "
                        f"spread {e['scale_spread']:.2f} bound {e['scales_at_bound']:.2f} "
                        f"{e['solve_seconds'] * 1000:6.0f} ms"
                    )
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


def run_variants(libs, targets, json_path) -> int:
    doc = {}
    print(
        "| solve | library | target | within tol. | median err/tol | worst | folds | "
        "vertex asym. | scale spread |"
    )
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    for label, options in VARIANTS.items():
        doc[label] = {}
        for name, path in libs.items():
            doc[label][name] = res = measure(Path(path), targets, options)
            for t, r in res.items():
                va = f"{r['vertex_asymmetry']:.3f}" if r["vertex_asymmetry"] is not None else "-"
                print(
                    f"| {label} | {name} | {t} | {r['reached_ok']} / {r['reached']} | "
                    f"{r['median_solved']:.2f} | {r['worst_solved']:.0f} | {r['folds']} | "
                    f"{va} | {r['scale_spread']:.2f} |",
                    flush=True,
                )
    if json_path:
        json_path.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
