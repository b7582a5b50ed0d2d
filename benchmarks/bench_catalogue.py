"""Catalogue throughput: ``clone`` of N characters with ``--jobs 1``, ``--jobs 2`` and a
2-worker Dask ``LocalCluster`` (``--scheduler``), in characters per minute, outputs compared
byte for byte, in one run. A script, not a test (issue 19 asks for N = 50).

Run ``.venv/bin/python benchmarks/bench_catalogue.py [-n N] [--expression NAME ...]``.

The catalogue is made from the bundled characters (Suzanne, the Lee Perry-Smith scan, the
cat): character ``k`` is bundled character ``k mod 3`` moved by its own seeded affine map (a
rotation of up to 10 degrees, a scale of 0.85-1.15 on each axis, a shift), written as an OBJ
with its landmark file (each landmark's point moved by the same map; its triangle and
barycentric coordinates stay exact, the map being affine). Each run is the real command line
(``python main.py clone``) in a process of its own, timed from its start to its end, so its
start-up (imports, the worker processes' too) counts; the cluster is started before its run
(a studio's runs all the time) and its start-up is printed apart; it runs twice, the second
time with its workers' imports done, as a studio's cluster is between runs. The peak memory is what
``clone`` prints: the largest resident set of a process that cloned (the command itself, a
``--jobs`` worker or a Dask worker). The CPU time is that of every process involved (the
command, its workers, the cluster's workers): on a shared machine the wall time depends on
the other users, the CPU time is what each way of running costs. What is compared: every
output file's bytes, and the report without its timings (``solve_seconds``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BUNDLED = ("suzanne", "lee_perry_smith", "cat_head")


def make_catalogue(folder: Path, n: int, seed: int = 19) -> list[Path]:
    """``n`` landmarked characters in ``folder`` (see the module docstring)."""
    from scipy.spatial.transform import Rotation

    from app.io.meshes import read_mesh, write_obj

    rng = np.random.default_rng(seed)
    sources = {s: read_mesh(ROOT / "resources/models" / f"{s}.obj") for s in BUNDLED}
    out = []
    for k in range(n):
        stem = BUNDLED[k % len(BUNDLED)]
        mesh = sources[stem]
        rot = Rotation.from_rotvec(rng.normal(size=3) / np.sqrt(3) * np.radians(10) * rng.random())
        a = rot.as_matrix() @ np.diag(rng.uniform(0.85, 1.15, 3))
        shift = rng.normal(scale=0.2, size=3)
        name = f"char{k:03d}_{stem}"
        path = folder / f"{name}.obj"
        write_obj(path, mesh.with_vertices(mesh.vertices @ a.T + shift))
        doc = json.loads((ROOT / "resources/models" / f"{stem}.landmarks.json").read_text())
        doc["mesh"] = path.name
        for lm in doc["landmarks"].values():
            lm["point"] = (np.asarray(lm["point"]) @ a.T + shift).tolist()
        (folder / f"{name}.landmarks.json").write_text(json.dumps(doc))
        out.append(path)
    return out


def outputs(folder: Path) -> dict[str, bytes]:
    files = {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}
    report = json.loads(files.pop("clone_report.json"))
    for t in report["targets"]:
        for e in t["expressions"]:
            e.pop("solve_seconds")
    files["clone_report.json"] = json.dumps(report, sort_keys=True).encode()
    return files


class TreeCpu:
    """CPU seconds (user + system) that this process's descendants spend while it runs: the
    ``clone`` command, its workers and the cluster's. On a shared machine the wall time
    depends on the other users; the CPU time is the work each way of running costs."""

    def __init__(self):
        import psutil

        self.me = psutil.Process()
        self.base = self._sample()
        self.last = dict(self.base)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._poll, daemon=True)

    def _sample(self) -> dict[int, float]:
        import psutil

        out = {}
        for child in self.me.children(recursive=True):
            try:
                t = child.cpu_times()
                # not children_*: those are counted as the descendants they were
                out[child.pid] = t.user + t.system
            except psutil.Error:
                pass
        return out

    def _poll(self):
        while not self.stop.wait(0.1):
            self.last.update(self._sample())

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()

    @property
    def seconds(self) -> float:
        return sum(t - self.base.get(pid, 0.0) for pid, t in self.last.items())


def run_clone(meshes: list[Path], out: Path, extra: list[str], expressions):
    """Wall seconds of one ``clone`` process, the CPU seconds of every process involved, and
    the peak memory it prints (MB, the largest resident set of a process that cloned: this
    one, or a worker)."""
    cmd = [sys.executable, str(ROOT / "main.py"), "clone", "--mesh", *map(str, meshes)]
    cmd += ["--out", str(out), *extra]
    if expressions:
        cmd += ["--expression", *expressions]
    with TreeCpu() as cpu:
        t = time.perf_counter()
        done = subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t
    peak = [ln.split()[2] for ln in done.stdout.splitlines() if ln.startswith("peak memory:")]
    return wall, cpu.seconds, float(peak[0]) if peak else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=50, help="characters in the catalogue (default 50)")
    ap.add_argument("--expression", nargs="+", help="only these expressions (default: all)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="catalogue-") as tmp:
        tmp = Path(tmp)
        (tmp / "chars").mkdir()
        t = time.perf_counter()
        meshes = make_catalogue(tmp / "chars", args.n)
        print(f"catalogue: {args.n} characters made in {time.perf_counter() - t:.1f} s")
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        print(
            f"machine: {os.cpu_count()} cores, load average {load}; "
            f"{len(args.expression or []) or 'all'} expressions"
        )
        rows = []
        rows.append(("--jobs 1", *run_clone(meshes, tmp / "jobs1", [], args.expression)))
        rows.append(
            ("--jobs 2", *run_clone(meshes, tmp / "jobs2", ["--jobs", "2"], args.expression))
        )
        from distributed import LocalCluster

        t = time.perf_counter()
        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            started = time.perf_counter() - t
            where = ["--scheduler", cluster.scheduler_address]
            rows.append(
                (
                    "LocalCluster, 2 workers",
                    *run_clone(meshes, tmp / "dask", where, args.expression),
                )
            )
            # Its workers stay up between runs, their imports done: a studio's second run.
            rows.append(
                (
                    "  the same, second run",
                    *run_clone(meshes, tmp / "dask_warm", where, args.expression),
                )
            )
        print(f"(the LocalCluster started in {started:.1f} s, not counted)")
        ref = outputs(tmp / "jobs1")
        print(
            f"\n{'run':<26}{'wall s':>8}{'chars/min':>10}{'CPU s':>8}{'chars/CPU-min':>14}"
            f"{'peak MB':>8}  outputs"
        )
        folders = ("jobs1", "jobs2", "dask", "dask_warm")
        for (label, wall, cpu, peak), folder in zip(rows, folders, strict=True):
            same = outputs(tmp / folder) == ref
            verdict = "reference" if folder == "jobs1" else "identical" if same else "DIFFERENT"
            print(
                f"{label:<26}{wall:8.1f}{60 * args.n / wall:10.2f}{cpu:8.1f}"
                f"{60 * args.n / cpu:14.2f}{peak:8.0f}  {verdict} ({len(ref)} files)"
            )
        differ = False
        for folder in folders[1:]:
            got = outputs(tmp / folder)
            names = sorted(n for n in set(ref) | set(got) if ref.get(n) != got.get(n))
            if names:
                differ = True
                print(f"{folder}: {len(names)} files differ from jobs1's: {', '.join(names)}")
        if differ:
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
