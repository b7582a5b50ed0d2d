"""The 1M-vertex character end to end: ``clone``, ``apply`` and ``render`` before and after.

A script, not a test (``benchmarks/README.md``, "Big meshes")::

    .venv/bin/python benchmarks/bench_big.py                     # after only
    .venv/bin/python benchmarks/bench_big.py --before da8b4f6    # the same commands at REV too
    .venv/bin/python benchmarks/bench_big.py --profile clone     # cProfile of one stage

The character is the bundled cat (``resources/models/cat_head.obj``, 15,163 vertices)
Loop-subdivided three times (VTK's ``vtkLoopSubdivisionFilter``: 969,412 vertices), its
landmarks projected onto the subdivided surface (exact closest points). It is made once into
``benchmarks/.cache/big/`` (git-ignored) as OBJ and binary PLY (the PLY so that the clone's own
time is not hidden behind the OBJ reader, which another branch is making fast).

Each command runs in a child process under ``/usr/bin/time -v`` (wall time and peak resident
memory); ``--before REV`` extracts the tree of a commit with ``git archive`` into the cache and
runs the same command there, alternating before/after ``--repeat`` times so that the load of the
shared machine hits both alike.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "benchmarks" / ".cache" / "big"
sys.path.insert(0, str(ROOT))


def make_character(cache: Path = CACHE, levels: int = 3) -> tuple[Path, Path]:
    """The subdivided cat (PLY and OBJ; one landmark file for both, same stem); made once."""
    ply = cache / f"cat_{levels}x.ply"
    obj = cache / f"cat_{levels}x.obj"
    lms_ply = cache / f"cat_{levels}x.landmarks.json"
    if ply.exists() and obj.exists() and lms_ply.exists():
        return ply, obj
    import numpy as np
    import pyvista as pv

    from app.core.mesh import TriMesh
    from app.core.resources import MODELS
    from app.io.meshes import read_mesh, write_obj, write_ply
    from app.model.landmarks import (
        LandmarkSet,
        load_landmarks,
        project_to_surface,
        save_landmarks,
    )

    t0 = time.perf_counter()
    src = read_mesh(MODELS / "cat_head.obj")
    lms = load_landmarks(MODELS / "cat_head.landmarks.json", mesh=src)
    faces = np.column_stack([np.full(len(src.faces), 3), src.faces]).ravel()
    sub = pv.PolyData(src.vertices, faces).subdivide(levels, "loop")
    big = TriMesh(
        np.asarray(sub.points, dtype=np.float64),
        sub.faces.reshape(-1, 4)[:, 1:].astype(np.int64),
        ply.name,
    )
    codes = list(lms)
    projected = project_to_surface(big, lms.points(codes))
    out = LandmarkSet(lms.catalog)
    for code, sp in zip(codes, projected, strict=True):
        out.set(code, sp)
    cache.mkdir(parents=True, exist_ok=True)
    write_ply(ply, big)
    write_obj(obj, big)
    save_landmarks(lms_ply, out, ply.name)
    print(
        f"made {ply.name} / {obj.name}: {big.n_vertices:,} vertices, {len(big.faces):,} "
        f"triangles, in {time.perf_counter() - t0:.1f} s",
        file=sys.stderr,
    )
    return ply, obj


def checkout(rev: str, cache: Path = CACHE) -> Path:
    """The tree of ``rev`` (app, main.py, resources) in ``cache``, extracted once (also the
    start-up benchmark's)."""
    sha = subprocess.run(
        ["git", "rev-parse", "--short", rev], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout.strip()
    dest = cache / f"tree-{sha}"
    if not (dest / "main.py").exists():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(
            ["git", "archive", sha, "app", "main.py", "resources"],
            cwd=ROOT,
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def timed(cmd: list[str], cwd: Path, env: dict | None = None) -> dict:
    """Run ``cmd`` under ``/usr/bin/time -v``: wall seconds, peak RSS (MiB), exit status."""
    full = ["/usr/bin/time", "-v", *cmd]
    t0 = time.perf_counter()
    p = subprocess.run(full, cwd=cwd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
    rss = int(m.group(1)) / 1024 if m else float("nan")
    tail = [ln for ln in p.stderr.splitlines() if ln.strip() and not ln.startswith("\t")]
    return {"wall": wall, "rss": rss, "rc": p.returncode, "err": tail[-3:]}


def commands(mesh: Path, out: Path) -> dict[str, list[str]]:
    py = str(ROOT / ".venv" / "bin" / "python")
    return {
        "clone": [py, "main.py", "clone", "--quiet", "--mesh", str(mesh), "--out", str(out)],
        "apply": [
            py,
            "main.py",
            "apply",
            "--quiet",
            "--mesh",
            str(mesh),
            "--expression",
            "happiness",
            "--out",
            str(out / "apply.ply"),
        ],
        "render": [
            py,
            "main.py",
            "render",
            "--quiet",
            "--mesh",
            str(mesh),
            "--out",
            str(out / "sheet.png"),
        ],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", metavar="REV", help="also run the commands at this commit")
    ap.add_argument("--stages", nargs="+", default=["clone"], help="clone apply render")
    ap.add_argument("--format", choices=["ply", "obj"], default="ply", help="mesh read")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--profile", metavar="STAGE", help="cProfile one stage in-process instead")
    args = ap.parse_args(argv)

    ply, obj = make_character()
    mesh = ply if args.format == "ply" else obj
    if args.profile:
        return profile(args.profile, mesh)
    trees = [("after", ROOT)]
    if args.before:
        trees.insert(0, (f"before ({args.before})", checkout(args.before)))
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("DISPLAY", None)
    env["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"
    rows = []
    for stage in args.stages:
        for rep in range(args.repeat):
            for label, tree in trees:
                out = CACHE / "out" / f"{stage}-{label.split()[0]}"
                shutil.rmtree(out, ignore_errors=True)
                out.mkdir(parents=True)
                r = timed(commands(mesh, out)[stage], tree, env)
                glb = out / f"{mesh.stem}.glb"
                r["size"] = glb.stat().st_size / 2**20 if stage == "clone" and glb.exists() else 0
                rows.append((stage, label, rep, r))
                status = "ok" if r["rc"] == 0 else f"exit {r['rc']}: {' | '.join(r['err'])}"
                print(
                    f"{stage:<7} {label:<22} run {rep + 1}: {r['wall']:7.1f} s  "
                    f"peak {r['rss']:7.0f} MiB  "
                    + (f"GLB {r['size']:6.1f} MiB  " if r["size"] else "")
                    + status,
                    flush=True,
                )
    if args.before:
        for stage in args.stages:
            print(same_outputs(CACHE / "out" / f"{stage}-before", CACHE / "out" / f"{stage}-after"))
    print(
        f"\nmesh {mesh.name} ({mesh.stat().st_size / 2**20:.0f} MiB); nproc {os.cpu_count()}; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    return 0


def same_outputs(before: Path, after: Path) -> str:
    """Whether two runs wrote the same files: bytes, except the report's timings."""
    import json

    def report(path: Path):
        doc = json.loads(path.read_text())
        for t in doc.get("targets", []):
            for e in t.get("expressions", []):
                e.pop("solve_seconds", None)
        return doc

    lines = []
    for a in sorted(before.iterdir()):
        b = after / a.name
        if not b.exists():
            lines.append(f"  {a.name}: missing after")
        elif a.suffix == ".json":
            same = report(a) == report(b)
            lines.append(f"  {a.name}: {'same' if same else 'DIFFERENT'} (timings aside)")
        else:
            same = a.read_bytes() == b.read_bytes()
            lines.append(f"  {a.name}: {'same bytes' if same else 'DIFFERENT bytes'}")
    return f"outputs of {before.name} and {after.name}:\n" + "\n".join(lines)


def profile(stage: str, mesh: Path) -> int:
    """cProfile of one stage in this process (the current tree), top 30 by cumulative time."""
    import cProfile
    import pstats

    from app.cli import main as cli_main

    out = CACHE / "out" / "profile"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    cmd = commands(mesh, out)[stage][2:]
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    rc = cli_main(cmd)
    pr.disable()
    print(f"{stage}: {time.perf_counter() - t0:.1f} s, exit {rc}")
    pstats.Stats(pr).sort_stats("cumulative").print_stats(35)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
