"""Engine benchmark: warp speed, memory and cloning-solve time against the project's targets.

Run with ``make bench`` (or ``.venv/bin/python benchmarks/bench_engine.py``). It prints a table
and writes ``benchmarks/results.json``. A script, not a test: numbers on a shared 2-core machine
are noisy, so every timing is a median of several repeats after a warm-up run (fewer repeats
when one run is long, so that the whole benchmark stays within about three minutes).

What is measured
----------------
1. Generated head-like closed surfaces (a bumpy ellipsoid, 20 units high, UV grid) of about
   10k, 100k and 1M vertices; the spatial index (``TriMesh.warp_index``) is built once, timed apart.
2. ``app.deform.warp.warp`` with N = 20 steps and 20 zones on the front of the face, twice:
   "paper" zones (line motion, linear falloff: what Figure 6 defines) and a "representative"
   expression (smoothstep falloffs, two arcs with pivot and axis, one ellipsoid).
3. Two references for the paper zones: (a) a plain pure-Python transcription of Figure 6 with
   several zones advancing together (DESIGN section 1), timed on a subsample and extrapolated;
   (b) the same loop vectorised with numpy over every vertex, every zone, every step (no
   culling). The engine must equal (b) to 1e-9 on every size and (a) on the subsample.
4. ``clone_expression`` solve time for every expression of the bundled library on every
   bundled landmarked target (``result.solve_seconds``), when that content exists.
5. Peak traced memory (``tracemalloc``; numpy reports its buffers to it) per engine warp, and
   the process's peak resident set size at the end.
6. PASS/MISS against the targets: 100k vertices <= 20 ms and 1M <= 300 ms per expression,
   solve <= 50 ms per expression.
"""

from __future__ import annotations

import datetime as _dt
import gc
import json
import math
import os
import platform
import resource
import statistics
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import scipy  # noqa: E402

from app.core.mesh import TriMesh  # noqa: E402
from app.deform.warp import Zone, warp  # noqa: E402

STEPS = 20
SIZES = (10_000, 100_000, 1_000_000)
REPEATS = {10_000: 7, 100_000: 7, 1_000_000: 3}
REF_B_REPEATS = {10_000: 5, 100_000: 3, 1_000_000: 1}  # reference (b) is slow at 1M
SUBSAMPLE = 2_000  # vertices for the pure-Python reference (a)
REF_A_REPEATS = 3
TOL = 1e-9
BUDGET_S = 8.0  # per engine measurement: repeats are cut to fit
SINGLE_RUN_S = 6.0  # a warm-up longer than this is the only run
SOLVE_BUDGET_S = 40.0  # the solve section stops starting new clones after this
TRACE_MAX_S = 2.0  # runs longer than this get their memory from RSS sampling, not tracemalloc
TARGET_MS = {100_000: 20.0, 1_000_000: 300.0}
SOLVE_TARGET_MS = 50.0
RESULTS = Path(__file__).resolve().parent / "results.json"

# Head: x towards the subject's left, y up, z out of the face (the face-frame convention).
SEMI_AXES = np.array([7.5, 10.0, 8.5])  # 20 units high
# Radial bumps (direction, amplitude, angular width in radians): nose, brow ridge, cheek bones,
# chin, lips.
BUMPS = [
    ((0.0, -0.05, 1.0), 1.6, 0.12),
    ((0.0, 0.22, 1.0), 0.5, 0.35),
    ((-0.45, 0.05, 1.0), 0.4, 0.22),
    ((0.45, 0.05, 1.0), 0.4, 0.22),
    ((0.0, -0.65, 1.0), 0.5, 0.22),
    ((0.0, -0.38, 1.0), 0.3, 0.12),
]


# -- mesh ---------------------------------------------------------------------------------------


def head_surface(u: np.ndarray) -> np.ndarray:
    """Surface points for unit directions ``u`` (n, 3): a bumpy ellipsoid."""
    r = 1.0 / np.sqrt(((u / SEMI_AXES) ** 2).sum(axis=1))
    for d, amp, width in BUMPS:
        d = np.asarray(d, dtype=np.float64)
        d /= np.linalg.norm(d)
        ang = np.arccos(np.clip(u @ d, -1.0, 1.0))
        r = r + amp * np.exp(-0.5 * (ang / width) ** 2)
    return u * r[:, None]


def head_mesh(n_target: int) -> TriMesh:
    """A closed UV-sphere head with about ``n_target`` vertices (two poles, rings x columns)."""
    rings = max(3, round(math.sqrt((n_target - 2) / 2.0)))
    cols = max(3, round((n_target - 2) / rings))
    theta = np.pi * (np.arange(rings) + 1) / (rings + 1)  # polar angle from +y, poles excluded
    phi = 2.0 * np.pi * np.arange(cols) / cols
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    u = np.stack(
        [st * np.sin(phi), np.broadcast_to(ct, (rings, cols)), st * np.cos(phi)], axis=-1
    ).reshape(-1, 3)
    u = np.vstack([u, [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]])
    verts = head_surface(u)
    top, bottom = rings * cols, rings * cols + 1
    idx = np.arange(rings * cols).reshape(rings, cols)
    a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    c, d = idx[1:], np.roll(idx[1:], -1, axis=1)
    quads = np.concatenate(
        [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    )
    ring0, ring1 = idx[0], idx[-1]
    cap_top = np.stack([np.full(cols, top), ring0, np.roll(ring0, -1)], -1)
    cap_bot = np.stack([np.full(cols, bottom), np.roll(ring1, -1), ring1], -1)
    faces = np.concatenate([quads, cap_top, cap_bot])
    return TriMesh(verts, faces, name=f"head_{len(verts)}")


def on_face(x: float, y: float) -> np.ndarray:
    """The surface point in the direction (x, y, 1) (x, y in units of the head's depth)."""
    u = np.array([[x, y, 1.0]])
    return head_surface(u / np.linalg.norm(u))[0]


# -- expressions --------------------------------------------------------------------------------


def _zone_specs():
    """20 zones on the front of the face (name, centre, radius, translation, extras).

    ``extras`` describe what the representative expression adds; the paper version drops them.
    """
    eye_r, eye_l = on_face(-0.33, 0.12), on_face(0.33, 0.12)
    chin = on_face(0.0, -0.75)
    hinge = np.array([0.0, -0.5, -1.0])  # below and between the ears
    eyeball_r = eye_r - np.array([0.0, 0.0, 1.3])
    specs = []

    def add(name, centre, radius, v, **extra):
        specs.append((name, np.asarray(centre, float), float(radius), np.asarray(v, float), extra))

    for s, sx in (("r", -1.0), ("l", 1.0)):
        add(f"brow_inner_{s}", on_face(0.12 * sx, 0.3), 1.6, (0.0, 0.8, 0.0))
        add(
            f"brow_outer_{s}",
            on_face(0.45 * sx, 0.28),
            2.0,
            (0.15 * sx, 0.6, 0.0),
            falloff="smoothstep",
        )
        add(f"lower_lid_{s}", on_face(0.33 * sx, 0.04), 1.0, (0.0, 0.3, 0.1))
        add(
            f"cheek_{s}", on_face(0.42 * sx, -0.12), 3.0, (0.1 * sx, 0.8, 0.3), falloff="smoothstep"
        )
        add(
            f"corner_{s}",
            on_face(0.2 * sx, -0.42),
            2.0,
            (0.9 * sx, 0.9, -0.4),
            falloff="smoothstep",
        )
        add(f"nostril_{s}", on_face(0.1 * sx, -0.1), 1.0, (0.25 * sx, 0.35, 0.0))
    # Upper lids: the right one swings about the eyeball centre (arc), the left one is a line.
    lid_r = on_face(-0.33, 0.17)
    add(
        "upper_lid_r",
        lid_r,
        1.2,
        (0.0, -0.4, 0.0),
        motion="arc",
        pivot=eyeball_r,
        axis=(1.0, 0.0, 0.0),
        angle=0.35,
        falloff="smoothstep",
    )
    add("upper_lid_l", on_face(0.33, 0.17), 1.2, (0.0, -0.4, 0.0), falloff="smoothstep")
    # The glabella: wide and thin (the ellipsoid of the representative expression).
    add("glabella", on_face(0.0, 0.25), 3.0, (0.0, -0.5, 0.0), radii=(3.0, 1.2, 1.5))
    add("upper_lip", on_face(0.0, -0.36), 1.5, (0.0, 0.5, 0.2))
    add("lower_lip", on_face(0.0, -0.5), 1.5, (0.0, -0.6, 0.3))
    # The jaw swings about a hinge (arc); its line version moves the chin by the same chord.
    add(
        "jaw",
        chin,
        4.0,
        (0.0, -1.0, 0.0),
        motion="arc",
        pivot=hinge,
        axis=(1.0, 0.0, 0.0),
        angle=0.12,
        falloff="smoothstep",
    )
    add("chin", on_face(0.0, -0.65), 2.5, (0.0, 0.5, 0.3))
    add("forehead", on_face(0.0, 0.5), 3.5, (0.0, 0.6, 0.0))
    assert len(specs) == 20
    del eye_l
    return specs


def _arc_chord(centre, pivot, axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    r = centre - pivot
    rot = (
        r * math.cos(angle)
        + np.cross(axis, r) * math.sin(angle)
        + axis * (axis @ r) * (1.0 - math.cos(angle))
    )
    return pivot + rot - centre


def paper_zones() -> list[Zone]:
    """Line zones with linear falloff (Figure 6); arcs become their chord, the ellipsoid a
    sphere of its largest semi-axis."""
    zones = []
    for _name, c, r, v, extra in _zone_specs():
        if extra.get("motion") == "arc":
            v = _arc_chord(c, extra["pivot"], extra["axis"], extra["angle"])
        zones.append(Zone(center=c, radius=r, translation=v))
    return zones


def representative_zones() -> list[Zone]:
    """The same 20 zones with the richer options: smoothstep, two arcs, one ellipsoid."""
    zones = []
    for _name, c, r, v, extra in _zone_specs():
        falloff = extra.get("falloff", "linear")
        if extra.get("motion") == "arc":
            zones.append(
                Zone(
                    center=c,
                    radius=r,
                    motion="arc",
                    pivot=extra["pivot"],
                    axis=extra["axis"],
                    angle=extra["angle"],
                    falloff=falloff,
                )
            )
        elif "radii" in extra:
            zones.append(Zone.ellipsoid(c, extra["radii"], translation=v, falloff=falloff))
        else:
            zones.append(Zone(center=c, radius=r, translation=v, falloff=falloff))
    return zones


# -- references ---------------------------------------------------------------------------------


def reference_python(points: np.ndarray, zones: list[Zone], steps: int) -> np.ndarray:
    """Figure 6, transcribed with plain Python loops; several zones advance together.

    In each step every zone's displacement of a point is computed from the positions at the
    start of the step and summed; then every centre advances by ``v / N``.
    """
    pts = [tuple(map(float, p)) for p in points]
    zs = [
        [
            float(z.center[0]),
            float(z.center[1]),
            float(z.center[2]),
            float(z.radius),
            float(z.translation[0]) / steps,
            float(z.translation[1]) / steps,
            float(z.translation[2]) / steps,
        ]
        for z in zones
    ]
    sqrt = math.sqrt
    for _ in range(steps):
        new = []
        for x, y, z in pts:
            dx = dy = dz = 0.0
            for cx, cy, cz, r, vx, vy, vz in zs:
                ex, ey, ez = x - cx, y - cy, z - cz
                dist = sqrt(ex * ex + ey * ey + ez * ez)
                if dist < r:
                    f = (r - dist) / r
                    dx += vx * f
                    dy += vy * f
                    dz += vz * f
            new.append((x + dx, y + dy, z + dz))
        pts = new
        for q in zs:
            q[0] += q[4]
            q[1] += q[5]
            q[2] += q[6]
    return np.array(pts, dtype=np.float64).reshape(-1, 3)


def reference_numpy(points: np.ndarray, zones: list[Zone], steps: int) -> np.ndarray:
    """The same loop vectorised over every vertex: every zone, every step, no culling."""
    y = np.array(points, dtype=np.float64)
    centres = np.array([z.center for z in zones])
    radius = np.array([z.radius for z in zones])
    dv = np.array([z.translation for z in zones]) / steps
    for _ in range(steps):
        disp = np.zeros_like(y)
        for j in range(len(zones)):
            diff = y - centres[j]
            dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
            f = np.maximum(radius[j] - dist, 0.0) / radius[j]
            disp += f[:, None] * dv[j]
        y += disp
        centres += dv
    return y


# -- timing helpers -----------------------------------------------------------------------------


def timed(fn, repeats: int, warmup: int = 1):
    """(median seconds, all seconds, last result)."""
    out = None
    for _ in range(warmup):
        out = fn()
    times = []
    for _ in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, out


class RssSampler:
    """Peak resident-set growth over a block, sampled from ``/proc/self/statm`` (Linux).

    Used instead of ``tracemalloc`` when a traced run would be too slow: tracemalloc also
    traces every Python object, and the engine's KD-tree queries return millions of ints.
    """

    def __init__(self, interval: float = 0.002):
        self.interval = interval
        self.page = os.sysconf("SC_PAGE_SIZE")
        self.peak = 0
        self._stop = threading.Event()

    def _rss(self) -> int:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * self.page

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self._rss())
            time.sleep(self.interval)

    def __enter__(self):
        self.base = self._rss()
        self.peak = self.base
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())

    @property
    def growth_mib(self) -> float:
        return (self.peak - self.base) / 2**20


def traced_peak_mib(fn) -> float:
    """Peak memory traced by ``tracemalloc`` while ``fn`` runs, MiB (numpy buffers included)."""
    gc.collect()
    tracemalloc.start()
    tracemalloc.reset_peak()
    try:
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


def timed_engine(fn, planned: int):
    """A warm-up run, up to ``planned`` timed repeats, and the peak memory of one run.

    The repeats are cut to fit ``BUDGET_S`` per measurement; when the warm-up alone takes more
    than ``SINGLE_RUN_S`` there are no repeats and the warm-up is the figure (``n = 1``,
    flagged ``cold``), so that a slow engine does not make the run take many minutes. Memory:
    a separate run under ``tracemalloc`` when one run takes at most ``TRACE_MAX_S`` (tracing
    slows the engine several times over), else the resident-set growth sampled during the
    warm-up.
    """
    gc.collect()
    t0 = time.perf_counter()
    with RssSampler() as rss:
        out = fn()
    warm = time.perf_counter() - t0
    res = {"warmup_seconds": warm, "planned_repeats": planned}
    if warm > SINGLE_RUN_S:
        res.update(seconds=warm, all=[warm], repeats=1, cold=True)
    else:
        n = max(1, min(planned, int(BUDGET_S / max(warm, 1e-9))))
        med, times, out = timed(fn, n, warmup=0)
        res.update(seconds=med, all=times, repeats=n, cold=False)
    if warm <= TRACE_MAX_S:
        res.update(peak_mib=traced_peak_mib(fn), peak_method="tracemalloc")
    else:
        res.update(peak_mib=rss.growth_mib, peak_method="rss")
    return res, out


def ms(sec: float) -> str:
    return f"{sec * 1e3:,.1f} ms" if sec < 10 else f"{sec:,.1f} s"


def eng_cell(e: dict) -> str:
    return f"{ms(e['seconds'])} " + ("(n=1 cold)" if e["cold"] else f"(n={e['repeats']})")


def mem_cell(e: dict) -> str:
    return f"{e['peak_mib']:,.1f} MiB" + ("" if e["peak_method"] == "tracemalloc" else " rss")


def status(value_ms: float, target_ms: float) -> str:
    return "PASS" if value_ms <= target_ms else "MISS"


def max_rss_mib() -> float:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 2**20 if sys.platform == "darwin" else rss / 1024.0


# -- sections -----------------------------------------------------------------------------------


def bench_reference_python(
    mesh: TriMesh, zones: list[Zone], engine_out: np.ndarray, rng: np.random.Generator
) -> dict:
    sub = np.sort(rng.choice(mesh.n_vertices, size=min(SUBSAMPLE, mesh.n_vertices), replace=False))
    pts = mesh.vertices[sub]
    med, _, ref = timed(lambda: reference_python(pts, zones, STEPS), REF_A_REPEATS, warmup=0)
    moved = int((np.abs(ref - pts).max(axis=1) > 0).sum())
    # Compare with the engine's warp of the whole mesh at those vertices (a warp of space).
    diff = float(np.abs(ref - engine_out[sub]).max())
    return {
        "vertices": len(sub),
        "moved": moved,
        "seconds": med,
        "per_vertex_us": med / len(sub) * 1e6,
        "max_abs_diff_vs_engine": diff,
        "source_mesh_vertices": mesh.n_vertices,
    }


def bench_size(n_target: int, paper: list[Zone], rep: list[Zone]) -> tuple[dict, TriMesh]:
    t0 = time.perf_counter()
    mesh = head_mesh(n_target)
    gen_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    tree = mesh.warp_index  # cached on the mesh, as the app does
    tree_s = time.perf_counter() - t0
    verts = mesh.vertices
    reps = REPEATS[n_target]
    row = {
        "target": n_target,
        "vertices": mesh.n_vertices,
        "faces": len(mesh.faces),
        "generate_seconds": gen_s,
        "kdtree_seconds": tree_s,
    }

    eng, out_paper = timed_engine(lambda: warp(verts, paper, STEPS, tree=tree), reps)
    row["engine_paper"] = eng
    row["engine_paper_seconds"] = eng["seconds"]
    row["engine_paper_peak_mib"] = eng["peak_mib"]
    eng, out_rep = timed_engine(lambda: warp(verts, rep, STEPS, tree=tree), reps)
    row["engine_rep"] = eng
    row["engine_rep_seconds"] = eng["seconds"]
    row["engine_rep_peak_mib"] = eng["peak_mib"]
    row["moved_paper"] = int((np.abs(out_paper - verts).max(axis=1) > 0).sum())
    row["moved_rep"] = int((np.abs(out_rep - verts).max(axis=1) > 0).sum())
    row["max_displacement_rep"] = float(np.linalg.norm(out_rep - verts, axis=1).max())
    del out_rep

    ref_reps = REF_B_REPEATS[n_target]
    med, times, ref_b = timed(lambda: reference_numpy(verts, paper, STEPS), ref_reps, warmup=0)
    row["ref_numpy_seconds"] = med
    row["ref_numpy_all"] = times
    row["ref_numpy_repeats"] = ref_reps
    row["max_abs_diff_vs_ref_numpy"] = float(np.abs(ref_b - out_paper).max())
    del ref_b
    row["_engine_out_paper"] = out_paper
    return row, mesh


def bench_solve(library_path: Path | None = None, models_dir: Path | None = None) -> dict:
    """Cloning solve time for every library expression on every bundled target.

    Defaults: the bundled library and targets (``app.core.resources``). When no bundled target is
    there, every landmarked mesh of the models folder is used (the base included), and the
    output says so.
    """
    from app.core.resources import DEFAULT_LIBRARY, DEFAULT_TARGETS, MODELS, landmarks_beside
    from app.jobs import load_character
    from app.model.library import load_library

    library_path = Path(library_path or DEFAULT_LIBRARY)
    models = Path(models_dir or MODELS)
    if not library_path.exists():
        return {"skipped": f"no landmarked content yet (no {_rel(library_path)})"}

    def landmarked(stem_glob: str) -> list[Path]:
        return sorted(
            p
            for p in models.glob(stem_glob)
            if p.suffix in (".obj", ".ply", ".glb") and landmarks_beside(p).exists()
        )

    targets = [q for stem in DEFAULT_TARGETS for q in landmarked(stem + ".*")[:1]]
    note = "bundled targets"
    if not targets:
        targets = landmarked("*")
        note = f"no bundled target yet: every landmarked mesh in {_rel(models)} (base included)"
    if not targets:
        return {"skipped": f"no landmarked content yet (no {_rel(models)}/*.landmarks.json)"}
    from app.model.cloning import clone_expression

    library = load_library(library_path)
    exprs = [e for e in library.expressions if e.proportions]
    if not exprs:
        return {"skipped": "the library has no recorded expressions"}
    out = {"note": note, "library": _rel(library_path), "targets": [], "expressions": len(exprs)}
    all_solve, all_clone = [], []
    t_section = time.perf_counter()
    for path in targets:
        if time.perf_counter() - t_section > SOLVE_BUDGET_S:
            break
        t0 = time.perf_counter()
        char = load_character(path)
        load_s = time.perf_counter() - t0
        # The first clone builds the target's cached structures (KD-tree, geodesics, polylines).
        t0 = time.perf_counter()
        first = clone_expression(exprs[0], library, char)
        first_s = time.perf_counter() - t0
        # Three runs per expression (median), one when a clone is slow (the mesh warp).
        runs = 3 if first_s < 0.5 else 1
        per = []
        for e in exprs:
            if time.perf_counter() - t_section > SOLVE_BUDGET_S:
                out["truncated"] = (
                    f"stopped after {len(per)} of {len(exprs)} expressions on "
                    f"{char.name}: {SOLVE_BUDGET_S:g} s budget"
                )
                break
            solves, clones, evals, ok = [], [], 0, True
            for _ in range(runs):
                t0 = time.perf_counter()
                res = clone_expression(e, library, char)
                clones.append(time.perf_counter() - t0)
                solves.append(res.solve_seconds)
                evals, ok = res.evaluations, res.ok
            per.append(
                {
                    "expression": e.name,
                    "solve_seconds": statistics.median(solves),
                    "clone_seconds": statistics.median(clones),
                    "evaluations": evals,
                    "ok": ok,
                }
            )
        if not per:
            continue
        s = [p["solve_seconds"] for p in per]
        c = [p["clone_seconds"] for p in per]
        all_solve += s
        all_clone += c
        out["targets"].append(
            {
                "target": char.name,
                "mesh": _rel(path),
                "vertices": char.mesh.n_vertices,
                "load_seconds": load_s,
                "first_clone_seconds": first_s,
                "first_solve_seconds": first.solve_seconds,
                "runs_per_expression": runs,
                "expressions_timed": len(per),
                "solve_median": statistics.median(s),
                "solve_max": max(s),
                "clone_median": statistics.median(c),
                "clone_max": max(c),
                "slowest": max(per, key=lambda p: p["solve_seconds"])["expression"],
                "per_expression": per,
            }
        )
    if not all_solve:
        return {"skipped": "no clone finished within the time budget"}
    out["solve_median"] = statistics.median(all_solve)
    out["solve_max"] = max(all_solve)
    out["clone_median"] = statistics.median(all_clone)
    return out


def _rel(path) -> str:
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


# -- report -------------------------------------------------------------------------------------


def print_table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = "  ".join(
        h.ljust(w) if i == 0 else h.rjust(w)
        for i, (h, w) in enumerate(zip(header, widths, strict=True))
    )
    print(line)
    print("-" * len(line))
    for r in rows:
        print(
            "  ".join(
                c.ljust(w) if i == 0 else c.rjust(w)
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
        )


def main() -> int:
    t_start = time.perf_counter()
    rng = np.random.default_rng(20240611)
    paper, rep = paper_zones(), representative_zones()
    env = {
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "nproc": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "machine": platform.machine(),
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
    }
    print(
        f"Engine benchmark  {env['date']}  nproc={env['nproc']}  python {env['python']}  "
        f"numpy {env['numpy']}  scipy {env['scipy']}"
    )
    print(
        f"Expression: {len(rep)} zones, N = {STEPS} steps. 'paper' = line zones, linear "
        "falloff; 'repr.' = smoothstep + 2 arcs + 1 ellipsoid."
    )
    print("Timings are medians after one warm-up run; the KD-tree is built once per mesh.\n")

    rows, ref_a = [], None
    for n in SIZES:
        row, mesh = bench_size(n, paper, rep)
        if n == SIZES[0]:
            ref_a = bench_reference_python(mesh, paper, row["_engine_out_paper"], rng)
        del row["_engine_out_paper"]
        rows.append(row)
        print(
            f"  {row['vertices']:>9,} vertices done ({time.perf_counter() - t_start:.0f} s)",
            flush=True,
        )
        del mesh
        gc.collect()
    for row in rows:
        row["ref_python_extrapolated_seconds"] = ref_a["per_vertex_us"] * 1e-6 * row["vertices"]
        row["speedup_vs_ref_numpy"] = row["ref_numpy_seconds"] / row["engine_paper_seconds"]
        row["speedup_vs_ref_python"] = (
            row["ref_python_extrapolated_seconds"] / row["engine_paper_seconds"]
        )

    print("\nWarp, per expression (20 zones, N = 20)")
    header = [
        "vertices",
        "index",
        "engine paper",
        "engine repr.",
        "moved",
        "peak paper",
        "peak repr.",
        "ref (b) numpy",
        "x vs (b)",
        "ref (a) python*",
        "x vs (a)",
        "max|eng-(b)|",
    ]
    table = []
    for r in rows:
        table.append(
            [
                f"{r['vertices']:,}",
                ms(r["kdtree_seconds"]),
                eng_cell(r["engine_paper"]),
                eng_cell(r["engine_rep"]),
                f"{r['moved_rep'] / r['vertices']:.0%}",
                mem_cell(r["engine_paper"]),
                mem_cell(r["engine_rep"]),
                ms(r["ref_numpy_seconds"]),
                f"{r['speedup_vs_ref_numpy']:.1f}x",
                ms(r["ref_python_extrapolated_seconds"]),
                f"{r['speedup_vs_ref_python']:,.0f}x",
                f"{r['max_abs_diff_vs_ref_numpy']:.1e}",
            ]
        )
    print_table(header, table)
    print(
        f"* (a) extrapolated: measured {ms(ref_a['seconds'])} on {ref_a['vertices']:,} "
        f"random vertices of the {ref_a['source_mesh_vertices']:,}-vertex mesh "
        f"({ref_a['moved']} of them move) = {ref_a['per_vertex_us']:.0f} us per vertex "
        f"x vertex count. Median of {REF_A_REPEATS}."
    )
    print(
        f"  engine: median of n runs after a warm-up (n cut to a {BUDGET_S:g} s budget; "
        f"'n=1 cold' = the warm-up itself, when it took > {SINGLE_RUN_S:g} s)."
    )
    print(
        f"  (b) median of {', '.join(str(r['ref_numpy_repeats']) for r in rows)} run(s) "
        "per size, no warm-up; 'moved' = share of vertices the representative expression "
        "moves;"
    )
    print(
        "  peak = tracemalloc peak of one engine warp (output array included); 'rss' = the "
        f"run took > {TRACE_MAX_S:g} s, so tracing (several times slower) was skipped and the"
    )
    print("  figure is the resident-set growth sampled during the warm-up instead.")

    checks = []
    for r in rows:
        ok = r["max_abs_diff_vs_ref_numpy"] <= TOL
        checks.append(ok)
        print(
            f"check {r['vertices']:>9,}: max |engine - ref (b)| = "
            f"{r['max_abs_diff_vs_ref_numpy']:.2e}  {'OK' if ok else 'FAIL'} (tol {TOL:g})"
        )
    ok = ref_a["max_abs_diff_vs_engine"] <= TOL
    checks.append(ok)
    print(
        f"check subsample {ref_a['vertices']:,}: max |engine - ref (a)| = "
        f"{ref_a['max_abs_diff_vs_engine']:.2e}  {'OK' if ok else 'FAIL'} (tol {TOL:g})"
    )

    print("\nCloning solve per expression")
    t0 = time.perf_counter()
    try:
        solve = bench_solve()
    except Exception as exc:  # noqa: BLE001 - the benchmark reports, it does not crash
        solve = {"skipped": f"error: {type(exc).__name__}: {exc}"}
    solve_wall = time.perf_counter() - t0
    if "skipped" in solve:
        print(f"  skipped: {solve['skipped']}")
    else:
        print(
            f"  {solve['expressions']} expressions of {solve['library']} onto "
            f"{len(solve['targets'])} target(s) ({solve['note']})."
        )
        print(
            "  solve = result.solve_seconds (median of 3 runs per expression, 1 if a clone "
            "takes > 0.5 s); clone = the whole call, incl. the final mesh warp; first = the "
            "first call on a target (builds its caches)."
        )
        st = [
            [
                t["target"],
                f"{t['vertices']:,}",
                ms(t["first_clone_seconds"]),
                ms(t["solve_median"]),
                ms(t["solve_max"]),
                t["slowest"],
                ms(t["clone_median"]),
                ms(t["clone_max"]),
            ]
            for t in solve["targets"]
        ]
        print_table(
            [
                "target",
                "vertices",
                "first clone",
                "solve median",
                "solve max",
                "slowest",
                "clone median",
                "clone max",
            ],
            st,
        )
        if "truncated" in solve:
            print(f"  {solve['truncated']}")

    print("\nTargets")
    targets = []
    for r in rows:
        if r["target"] in TARGET_MS:
            goal = TARGET_MS[r["target"]]
            for label, key in (
                ("representative", "engine_rep_seconds"),
                ("paper zones", "engine_paper_seconds"),
            ):
                value = r[key] * 1e3
                targets.append(
                    {
                        "what": f"warp {r['vertices']:,} vertices, {label}",
                        "value_ms": value,
                        "target_ms": goal,
                        "status": status(value, goal),
                    }
                )
    if "skipped" in solve:
        targets.append(
            {
                "what": "solve per expression (max)",
                "value_ms": None,
                "target_ms": SOLVE_TARGET_MS,
                "status": "n/a (skipped)",
            }
        )
    else:
        for label, key in (("median", "solve_median"), ("max", "solve_max")):
            value = solve[key] * 1e3
            targets.append(
                {
                    "what": f"solve per expression ({label})",
                    "value_ms": value,
                    "target_ms": SOLVE_TARGET_MS,
                    "status": status(value, SOLVE_TARGET_MS),
                }
            )
    print_table(
        ["what", "measured", "target", "status"],
        [
            [
                t["what"],
                "-" if t["value_ms"] is None else f"{t['value_ms']:,.1f} ms",
                f"<= {t['target_ms']:g} ms",
                t["status"],
            ]
            for t in targets
        ],
    )

    rss = max_rss_mib()
    total = time.perf_counter() - t_start
    print(
        f"\nprocess peak RSS (ru_maxrss): {rss:,.0f} MiB; solve section {solve_wall:.1f} s; "
        f"total {total:.0f} s"
    )
    doc = {
        "environment": env,
        "steps": STEPS,
        "zones": len(rep),
        "sizes": rows,
        "reference_python": ref_a,
        "solve": solve,
        "targets": targets,
        "checks_ok": all(checks),
        "max_rss_mib": rss,
        "total_seconds": total,
    }
    RESULTS.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"results written to {RESULTS.relative_to(ROOT)}")
    return 0 if all(checks) else 1


if __name__ == "__main__":
    sys.exit(main())
