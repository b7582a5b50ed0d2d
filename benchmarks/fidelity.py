"""Fidelity of expression cloning against ground truth on ICT-FaceKit identities never captured.

    .venv/bin/python benchmarks/fidelity.py                      # everything (a few minutes)
    .venv/bin/python benchmarks/fidelity.py --identities dev0 --expressions blink,smile \\
        --no-remesh --methods rules,nearest                      # a quick look

A script, not a test. The ICT Face Model gives every identity the same per-vertex expression
displacement, so identity D wearing expression E is ``D + (E_generic - neutral_generic)``
(``benchmarks/data/ict/README.md``). Each method gets the target's neutral mesh and its
landmarks only (no correspondence) and returns the target wearing E. Cases: each of three
unseen identities (``dev0..2``) x each of the 17 expressions, on

* **original**: the identity's own mesh (the topology of the generic face), landmarks carried
  from ``resources/blendshapes/ict_generic.landmarks.json`` through the shared topology (same
  triangle, same barycentric coordinates);
* **remeshed**: a new triangulation of the identity's surface (``fidelity_core.remesh``: one
  subdivision, quadric decimation back to the same triangle count, a seeded tangential jitter,
  every vertex projected onto the original surface, none on an original vertex, order
  shuffled), ground truth carried to its vertices by barycentric interpolation on the
  original triangles, landmarks projected onto it. Made at run time (seeded, deterministic)
  and cached in ``benchmarks/.cache/fidelity/`` (git-ignored; ``--no-cache`` to skip).

Score per case: ``share = 1 - ||pred - gt|| / ||gt - neutral||``, Frobenius norms over the face
region: the target's vertices inside the convex hull of its landmarks or within 0.25 of its
inter-ocular distances (``Character.frame.scale``, ``|ex_l - ex_r|``) of it. 1 is the truth,
0 no better than the neutral.

Methods:

1. **rules**: the captured ICT library (``resources/blendshapes/ict_captured_library.json``)
   cloned with ``clone_expression``;
2. **rules + residual**: the same plus the capture's per-vertex residual, carried as
   ``app.jobs.clone_to_target`` adds it (``library_residuals`` of the stored library against
   the generic examples, ``transfer_residual`` onto the target);
3. **nearest**: the generic face aligned to the target by a least-squares similarity of the
   landmarks; each target vertex takes the (rotated, scaled) displacement of its closest point
   on the aligned generic surface;
4. **TPS dense**: the aligned generic face warped by a thin-plate spline (scipy
   ``RBFInterpolator(kernel="thin_plate_spline")``) from its landmarks onto the target's, then
   the same closest-point copy.

``--methods unsolved`` adds a diagnostic: the zones as placed on the target
(``app.model.cloning.placement``), without the cloning solve of their scales.
``--option KEY=VALUE`` passes a ``CloneOptions`` setting to the rules methods, e.g.
``--option placement=rules`` for the zones evaluated on the target instead of carried from
the base by the landmark map.

Writes a Markdown table to stdout and ``benchmarks/fidelity_results.md``, every case to
``benchmarks/fidelity_results.json`` (``--no-write`` to skip), a progress line per case to
stderr. Sanity checks first: the scorer gives 1 for the truth and 0 for the neutral, the
methods on the generic face itself, and the remesh's carried ground truth against an
independent projection.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from benchmarks.fidelity_core import (  # noqa: E402
    DenseTransfer,
    add_option_argument,
    app_api,
    cached_remesh,
    carry,
    closest_on_surface,
    face_region,
    parse_options,
    share,
)

DATA = HERE / "data" / "ict"
LANDMARKS = ROOT / "resources" / "blendshapes" / "ict_generic.landmarks.json"
LIBRARY = ROOT / "resources" / "blendshapes" / "ict_captured_library.json"
CACHE = HERE / ".cache" / "fidelity"
OUT_MD = HERE / "fidelity_results.md"
OUT_JSON = HERE / "fidelity_results.json"
IDENTITIES = ("dev0", "dev1", "dev2")
METHODS = ("rules", "residual", "nearest", "tps")
# not run by default: the rules as recorded, without the cloning solve (a diagnostic)
EXTRA_METHODS = ("unsolved", "copied")
LABEL = {
    "rules": "rules",
    "residual": "rules + residual",
    "nearest": "nearest",
    "tps": "TPS dense",
    "unsolved": "rules unsolved",
    "copied": "rules copied (TPS)",
}
TOPOLOGIES = ("original", "remeshed")
MARGIN = 0.25  # face region: within this many iod of the landmarks' convex hull


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Source:
    """The generic face: mesh, landmarks, per-vertex expression displacements, library."""

    char: object
    displacement: dict[str, np.ndarray]
    library: object
    residuals: tuple | None = None  # (base landmarks, fields) of library_residuals
    options: object = None  # the CloneOptions of the rules methods (None: the shipped ones)
    rule_motion: dict = field(default_factory=dict)  # expression -> the rules' motion on it

    @property
    def faces(self):
        return self.char.mesh.faces


@dataclass
class Target:
    name: str
    topology: str
    char: object
    truth: dict[str, np.ndarray]  # expression -> ground-truth displacement (n, 3)
    mask: np.ndarray
    dense: DenseTransfer | None = None
    info: dict = field(default_factory=dict)


def load_source(api) -> Source:
    neutral, targets = api.read_glb_targets(DATA / "ict_generic.glb")
    neutral.name = "ict_generic"
    lms = api.reproject(neutral, api.load_landmarks(LANDMARKS, mesh=neutral))
    char = api.Character(neutral, lms, "ict_generic")
    disp = {n: v - neutral.vertices for n, v in targets}
    return Source(char, disp, api.load_library(LIBRARY))


def landmark_points(char, codes) -> np.ndarray:
    return np.array([char.point(c) for c in codes])


def make_target(
    api, src: Source, name: str, topology: str, mesh, landmarks, truth, methods, info=None
) -> Target:
    char = api.Character(mesh, landmarks, name)
    codes = list(landmarks)
    mask = face_region(mesh.vertices, landmark_points(char, codes), char.frame.scale, MARGIN)
    t = Target(name, topology, char, truth, mask, info=dict(info or {}))
    t.info.update(
        vertices=mesh.n_vertices,
        triangles=len(mesh.faces),
        face_region=int(mask.sum()),
        iod=float(char.frame.scale),
    )
    if {"nearest", "tps", "copied"} & set(methods):
        common = [c for c in src.char.landmarks if c in landmarks]
        t.dense = DenseTransfer(
            src.char.mesh.vertices,
            src.faces,
            landmark_points(src.char, common),
            mesh.vertices,
            landmark_points(char, common),
        )
    return t


def original_target(api, src: Source, name: str, vertices, methods) -> Target:
    mesh = api.TriMesh(vertices, src.faces, name)
    lms = api.reproject(mesh, src.char.landmarks)
    return make_target(api, src, name, "original", mesh, lms, dict(src.displacement), methods)


def flipped_triangles(orig_vertices, orig_faces, rv, rf) -> int:
    """Remesh triangles whose normal opposes the original surface's at their centre."""

    def normals(v, f):
        return np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])

    tri, _ = closest_on_surface(orig_vertices, orig_faces, rv[rf].mean(axis=1))
    return int(((normals(orig_vertices, orig_faces)[tri] * normals(rv, rf)).sum(1) < 0).sum())


def remeshed_target(api, src: Source, orig: Target, methods, cache) -> Target:
    v0, f0 = orig.char.mesh.vertices, orig.char.mesh.faces
    seed = zlib.crc32(orig.name.encode())
    r = cached_remesh(v0, f0, seed, cache)
    mesh = api.TriMesh(r.vertices, r.faces, f"{orig.name}_remeshed")
    codes = list(orig.char.landmarks)
    pts = landmark_points(orig.char, codes)
    tri, bary = closest_on_surface(r.vertices, r.faces, pts)
    on = carry(r.vertices, r.faces, tri, bary)
    lms = api.LandmarkSet(
        orig.char.landmarks.catalog,
        {c: api.SurfacePoint(on[i], int(tri[i]), bary[i]) for i, c in enumerate(codes)},
    )
    truth = {n: r.carry(d, f0) for n, d in orig.truth.items()}
    from scipy.spatial import cKDTree

    info = {
        "seed": seed,
        "landmark_shift_iod": float(np.linalg.norm(on - pts, axis=1).max() / orig.char.frame.scale),
        "nearest_original_vertex": float(cKDTree(v0).query(r.vertices)[0].min()),
        "flipped_triangles": flipped_triangles(v0, f0, r.vertices, r.faces),
        "neutral_carry_error": float(np.abs(r.carry(v0, f0) - r.vertices).max()),
    }
    t = make_target(api, src, orig.name, "remeshed", mesh, lms, truth, methods, info)
    t.info["remesh"] = r
    return t


def predict(api, src: Source, target: Target, name: str, method: str, cache: dict):
    """The method's prediction of the target wearing ``name``: vertex positions (n, 3)."""
    char = target.char
    if method == "copied":  # the base's own rule motion, copied as the TPS baseline copies
        if name not in src.rule_motion:
            src.rule_motion[name] = (
                api.apply_expression(src.library.expression(name), src.char, src.library)
                - src.char.mesh.vertices
            )
        return char.mesh.vertices + target.dense.displacement("tps", src.rule_motion[name])
    if method == "unsolved":
        return api.clone_expression(
            src.library.expression(name), src.library, char, solve=False, options=src.options
        ).vertices
    if method in ("rules", "residual"):
        if "rules" not in cache:
            expr = src.library.expression(name)
            cache["rules"] = api.clone_expression(
                expr, src.library, char, options=src.options
            ).vertices
        if method == "rules":
            return cache["rules"]
        base_lms, fields = src.residuals
        extra = api.transfer_residual(fields[name], base_lms, char) if name in fields else 0.0
        verts = cache["rules"] + extra
        floor = (src.options or api.DEFAULT_OPTIONS).squeeze_floor
        if floor:  # as app.jobs.clone_to_target: the guard again after the residual
            mesh = char.mesh
            verts = api.guard_compression(
                mesh.vertices, verts, mesh.faces, floor, frames=mesh.squeeze_frames
            )[0]
        return verts
    return char.mesh.vertices + target.dense.displacement(method, src.displacement[name])


def score_target(api, src, target: Target, names, methods, timing) -> dict[str, dict]:
    out = {}
    neutral = target.char.mesh.vertices
    for name in names:
        cache: dict = {}
        gt = neutral + target.truth[name]
        row = {}
        for m in methods:
            t0 = time.perf_counter()
            pred = predict(api, src, target, name, m, cache)
            timing[m] = timing.get(m, 0.0) + time.perf_counter() - t0
            row[m] = share(pred, gt, neutral, target.mask)
        out[name] = row
    return out


def truth_proportions(api, src: Source, target: Target, name: str) -> list[float]:
    """How far the ground truth on ``target`` is from the stored proportions of ``name``:
    ``|truth - stored| / tolerance`` for each measure the expression reaches (the truth's
    displacement carried to the measures' points barycentrically)."""
    expr = src.library.expression(name)
    ms = [src.library.measure(n) for n in expr.reached if n in expr.proportions]
    if not ms:
        return []
    char, mesh = target.char, target.char.mesh
    probe = api.Probe(char, ms)
    tri, bary = closest_on_surface(mesh.vertices, mesh.faces, probe.points)
    moved = probe.points + carry(target.truth[name], mesh.faces, tri, bary)
    before, after = probe.values_batch(np.stack([probe.points, moved]))
    off = []
    for i, m in enumerate(ms):
        try:
            p = api.proportion(m.kind, before[i], after[i], char.frame.scale, m.name)
        except api.MeasureRefused:
            continue
        off.append(abs(p - expr.proportions[m.name]) / api.tolerance(m.kind))
    return off


def proportion_table(offs: dict, names, identities) -> list[str]:
    """Rows = expressions: the truth's misses of the stored proportions over the identities."""
    lines = [
        "| expression | reached measures | truth within tolerance | median miss / tolerance "
        "| largest miss / tolerance |",
        "|---|---:|---:|---:|---:|",
    ]
    every = []
    for n in names:
        v = [x for i in identities for x in offs[i][n]]
        every += v
        if not v:
            continue
        lines.append(
            f"| {n} | {len(v) // len(identities)} | {np.mean(np.array(v) <= 1.0):.0%} | "
            f"{np.median(v):.1f} | {max(v):.1f} |"
        )
    if every:
        lines.append(
            f"| **all** | {len(every) // len(identities)} | "
            f"**{np.mean(np.array(every) <= 1.0):.0%}** | {np.median(every):.1f} | "
            f"{max(every):.1f} |"
        )
    return lines


# ------------------------------------------------------------------------------ sanity checks


def sanity(api, src: Source, names, methods, cache, do_remesh: bool, timing) -> tuple[list, dict]:
    lines, doc = ["## Sanity checks", ""], {}
    gen = original_target(api, src, "ict_generic", src.char.mesh.vertices, methods)
    neutral = gen.char.mesh.vertices
    ones = [share(neutral + gen.truth[n], neutral + gen.truth[n], neutral, gen.mask) for n in names]
    zeros = [share(neutral, neutral + gen.truth[n], neutral, gen.mask) for n in names]
    doc["scorer_truth"] = ones
    doc["scorer_neutral"] = zeros
    lines.append(
        f"- Scorer on the generic face (original topology, {int(gen.mask.sum()):,} of "
        f"{len(neutral):,} vertices in the face region): the truth scores "
        f"{min(ones):.6f} .. {max(ones):.6f}, the neutral {min(zeros):.6f} .. "
        f"{max(zeros):.6f} over the {len(names)} expressions."
    )
    scores = score_target(api, src, gen, names, methods, timing)
    doc["methods_on_generic"] = scores
    cells = []
    for m in methods:
        v = [scores[n][m] for n in names]
        cells.append(
            f"{LABEL[m]} mean {np.mean(v):.4f} (lowest {min(v):.4f}, {names[int(np.argmin(v))]})"
        )
    lines.append(
        "- The methods on the generic face itself (the capture's own base; nearest and "
        "TPS must give 1, rules + residual about 1, rules the capture's own fit): "
        + "; ".join(cells)
        + "."
    )
    if do_remesh:
        rg = remeshed_target(api, src, gen, methods, cache)
        r = rg.info["remesh"]
        rn = rg.char.mesh.vertices
        ones_r = [share(rn + rg.truth[n], rn + rg.truth[n], rn, rg.mask) for n in names]
        # independent of the remesh's stored triangles: project its vertices afresh
        tri, bary = closest_on_surface(neutral, gen.char.mesh.faces, rn)
        worst = max(
            float(np.abs(carry(src.displacement[n], src.faces, tri, bary) - rg.truth[n]).max())
            for n in names
        )
        big = max(float(np.abs(src.displacement[n]).max()) for n in names)
        doc["remesh_generic"] = {
            "vertices": len(rn),
            "triangles": len(r.faces),
            "neutral_carry_error": rg.info["neutral_carry_error"],
            "truth_vs_fresh_projection": worst,
            "largest_displacement": big,
            "nearest_original_vertex": rg.info["nearest_original_vertex"],
            "flipped_triangles": rg.info["flipped_triangles"],
            "scorer_truth": ones_r,
        }
        lines.append(
            f"- Remesh of the generic face ({len(rn):,} vertices, {len(r.faces):,} triangles, "
            f"closest to an original vertex {rg.info['nearest_original_vertex']:.2e}, "
            f"{rg.info['flipped_triangles']} triangles facing against the original surface): "
            f"the carried neutral is the remesh's vertices within "
            f"{rg.info['neutral_carry_error']:.1e}; the carried ground truth equals the "
            f"original displacement at an independent projection of the remesh's vertices "
            f"within {worst:.1e} (largest displacement {big:.2f}); the truth scores "
            f"{min(ones_r):.6f} .. {max(ones_r):.6f}."
        )
        if {"nearest", "tps"} & set(methods):
            sr = score_target(
                api, src, rg, names, [m for m in methods if m in ("nearest", "tps")], timing
            )
            doc["remesh_generic"]["dense_methods"] = sr
            cells = [
                f"{LABEL[m]} mean {np.mean([sr[n][m] for n in names]):.4f}" for m in sr[names[0]]
            ]
            lines.append(
                "- The dense methods on the remeshed generic face (its landmarks "
                "projected, so the similarity is nearly the identity): " + "; ".join(cells) + "."
            )
    lines.append("")
    return lines, doc


# ------------------------------------------------------------------------------ tables


def table(results: dict, names, methods, identities) -> list[str]:
    """Rows = expressions, columns = method x {mean, median, worst} over the identities."""
    head = (
        "| expression | "
        + " | ".join(f"{LABEL[m]} {k}" for m in methods for k in ("mean", "median", "worst"))
        + " |"
    )
    lines = [head, "|---|" + "---:|" * (3 * len(methods))]
    for n in names:
        cells = []
        for m in methods:
            v = [results[i][n][m] for i in identities]
            cells += [f"{np.mean(v):.3f}", f"{np.median(v):.3f}", f"{min(v):.3f}"]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    cells = []
    for m in methods:
        v = [results[i][n][m] for i in identities for n in names]
        cells += [f"**{np.mean(v):.3f}**", f"{np.median(v):.3f}", f"{min(v):.3f}"]
    lines.append("| **all cases** | " + " | ".join(cells) + " |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--identities",
        default=",".join(IDENTITIES),
        help="comma-separated, of " + ", ".join(IDENTITIES),
    )
    ap.add_argument("--expressions", default=None, help="comma-separated (default: all 17)")
    ap.add_argument(
        "--methods",
        default=",".join(METHODS),
        help="comma-separated, of " + ", ".join(METHODS + EXTRA_METHODS),
    )
    ap.add_argument("--no-remesh", action="store_true", help="original topology only")
    ap.add_argument("--no-cache", action="store_true", help="do not read or write remeshes")
    ap.add_argument("--no-sanity", action="store_true", help="skip the sanity checks")
    ap.add_argument(
        "--no-write", action="store_true", help="do not write fidelity_results.md / .json"
    )
    add_option_argument(ap, "a CloneOptions setting of the rules methods")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    api = app_api()
    src = load_source(api)
    src.options = parse_options(args.option) if args.option else None
    idents = [s for s in args.identities.split(",") if s]
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in METHODS + EXTRA_METHODS]
    bad += [i for i in idents if i not in IDENTITIES]
    all_names = list(src.displacement)
    names = args.expressions.split(",") if args.expressions else all_names
    bad += [n for n in names if n not in all_names]
    if bad:
        ap.error(f"unknown: {', '.join(bad)}")
    cache = None if args.no_cache else CACHE
    timing: dict[str, float] = {}
    if "residual" in methods:
        t0 = time.perf_counter()
        src.residuals = api.library_residuals(
            src.char,
            src.library,
            [(n, src.char.mesh.vertices + d) for n, d in src.displacement.items()],
        )
        timing["residual fields (once)"] = time.perf_counter() - t0
    lines = ["# Expression-cloning fidelity on unseen ICT-FaceKit identities", ""]
    doc: dict = {
        "options": args.option,
        "identities": idents,
        "expressions": names,
        "methods": methods,
        "margin_iod": MARGIN,
    }
    if not args.no_sanity:
        t0 = time.perf_counter()
        sl, doc["sanity"] = sanity(api, src, names, methods, cache, not args.no_remesh, timing)
        timing["sanity checks"] = time.perf_counter() - t0
        lines += sl
        log("\n".join(sl))
    _, devs = api.read_glb_targets(DATA / "ict_dev.glb")
    devs = dict(devs)
    topologies = ["original"] if args.no_remesh else list(TOPOLOGIES)
    results: dict = {t: {} for t in topologies}
    offs: dict = {}  # identity -> expression -> the truth's misses of the stored proportions
    infos: dict = {t: {} for t in topologies}
    total = len(topologies) * len(idents) * len(names)
    k = 0
    for ident in idents:
        t0 = time.perf_counter()
        orig = original_target(api, src, ident, devs[ident], methods)
        targets = [orig]
        if not args.no_remesh:
            targets.append(remeshed_target(api, src, orig, methods, cache))
        timing["targets (setup, remesh, dense projections)"] = (
            timing.get("targets (setup, remesh, dense projections)", 0.0) + time.perf_counter() - t0
        )
        for tg in targets:
            infos[tg.topology][ident] = {k_: v for k_, v in tg.info.items() if k_ != "remesh"}
            res = {}
            for n in names:
                k += 1
                t0 = time.perf_counter()
                res[n] = score_target(api, src, tg, [n], methods, timing)[n]
                cells = " ".join(f"{m} {res[n][m]:.3f}" for m in methods)
                log(
                    f"[{k}/{total}] {tg.topology} {ident} {n}: {cells} "
                    f"({time.perf_counter() - t0:.1f} s)"
                )
            results[tg.topology][ident] = res
            if tg.topology == "original":
                offs[ident] = {n: truth_proportions(api, src, tg, n) for n in names}
    wall = time.perf_counter() - t_start
    for topo in topologies:
        vinfo = infos[topo]
        lines += [f"## {topo.capitalize()} topology", ""]
        desc = ", ".join(
            f"{i}: {v['vertices']:,} vertices ({v['face_region']:,} in the face region)"
            for i, v in vinfo.items()
        )
        lines += [
            f"Share of the true displacement reproduced (1 = truth, 0 = neutral) over "
            f"{len(idents)} identit{'y' if len(idents) == 1 else 'ies'} ({desc}): "
            f"mean, median and worst per expression.",
            "",
        ]
        lines += table(results[topo], names, methods, idents) + [""]
    if offs:
        lines += [
            "## Does the ground truth keep the stored proportions?",
            "",
            "The ICT model moves every identity by the same displacement, so its proportions "
            "change with the identity. For each measure an expression reaches, the truth's "
            "own proportion on each unseen identity (original topology) against the one the "
            "library stores, in tolerances (1 % of a length, 0.01 rad): a clone that kept "
            "every stored proportion would be this far from the truth in its measures.",
            "",
        ]
        lines += proportion_table(offs, names, list(offs)) + [""]
    lines += [
        f"Run time {wall:.0f} s ("
        + ", ".join(f"{k_} {v:.0f} s" for k_, v in timing.items())
        + f"); Python "
        f"{platform.python_version()}, numpy {np.__version__}.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        OUT_MD.write_text(text)
        doc.update(
            results=results,
            truth_proportion_misses=offs,
            targets=infos,
            seconds=wall,
            timing=timing,
        )
        OUT_JSON.write_text(json.dumps(doc, indent=1) + "\n")
        log(f"written {OUT_MD.relative_to(ROOT)}, {OUT_JSON.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
