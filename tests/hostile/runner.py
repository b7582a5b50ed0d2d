"""Run every input of :mod:`tests.hostile.corpus` through every command and loader that reads
its kind, in this process, and judge each run.

A run passes when the input is refused as the user's (exit status 2, exactly one line on
stderr, ``error: ...``; a loader raises an ``InputError`` of one line), nothing on disk changed
(every file and link of the corpus folder has the same size, mode and modification time, and
no file appeared or went), no warning was shown, and it stayed under :data:`TIME_LIMIT` and
:data:`MEMORY_LIMIT` (resident memory added). Each case's runs happen in a forked child with
an address-space limit and an alarm, so a reader that allocates without bound or hangs fails
its run, not the machine. A *valid* hard input may also succeed (exit 0, no warning).

    python -m tests.hostile.runner [--json OUT.json] [--table] [--only SUBSTRING]

The test (``tests/hostile/test_corpus.py``) runs this in a child process under an address-space
limit and a timeout, so a reader that hangs or allocates without bound fails it rather than the
machine; ``benchmarks/hostile_corpus.py`` prints the README's table from the same runs.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import resource
import signal
import stat
import sys
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.hostile.corpus import FINDINGS, Case, Workspace, build  # noqa: E402

TIME_LIMIT = 10.0
"""Seconds one run may take."""
MEMORY_LIMIT = 256 << 20
"""Bytes of resident memory one run may add at its peak (the child's VmHWM over its start)."""
ADDRESS_LIMIT = 2 << 30
"""Address space a run's child may add before allocations fail (the hard memory bound)."""
HARD_TIMEOUT = float(os.environ.get("HOSTILE_TIMEOUT", "60"))
"""Seconds after which a case's child is killed and its run counted as hung."""


@dataclass
class Run:
    case: str
    kind: str
    finding: str
    valid: bool
    command: str
    ok_for: tuple
    status: object  # exit status, or "refused" / "accepted" / an exception name for loaders
    stderr: list[str]
    changed: list[str]
    warnings: list[str]
    seconds: float
    peak: int
    problem: str = ""


# ------------------------------------------------------------------------------ the runs


def _tree(root: Path) -> dict[str, tuple]:
    """Every file and link under ``root`` (not followed, never opened): size, mode, mtime."""
    out = {}
    for folder, dirs, files in os.walk(root):
        for name in files + [d for d in dirs if os.path.islink(os.path.join(folder, d))]:
            p = os.path.join(folder, name)
            st = os.lstat(p)
            out[os.path.relpath(p, root)] = (st.st_size, st.st_mode, st.st_mtime_ns)
        for name in dirs:
            p = os.path.join(folder, name)
            out[os.path.relpath(p, root) + "/"] = (0, stat.S_IFDIR, 0)
    return out


def _changes(before: dict, after: dict) -> list[str]:
    return sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))


@contextlib.contextmanager
def _captured():
    """stdout and stderr at the file-descriptor level (C libraries' output too)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        result: dict = {}
        try:
            yield result
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            for key, f in (("stdout", out), ("stderr", err)):
                f.seek(0)
                result[key] = f.read().decode("utf-8", errors="replace")


def _status_kib(key: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0


def _one(fn, root: Path) -> dict:
    """Run ``fn`` here and measure it: see :func:`_in_child`."""
    from app.core.errors import InputError

    before = _tree(root)
    with contextlib.suppress(OSError):
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # reset the peak resident size to the current one
    base = _status_kib("VmRSS")
    with _captured() as streams:
        start = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                value = fn()
                value = ("status", value) if isinstance(value, int) else ("accepted", "")
            except SystemExit as exc:
                value = ("status", exc.code if isinstance(exc.code, int) else 1)
            except InputError as exc:
                value = ("refused", str(exc))
            except BaseException as exc:
                value = ("raised", f"{type(exc).__name__}: {exc}"[:300])
        seconds = time.perf_counter() - start
    peak = max(0, _status_kib("VmHWM") - base) << 10
    return {
        "value": value,
        "seconds": seconds,
        "peak": peak,
        "warnings": [f"{w.category.__name__}: {w.message}"[:200] for w in caught],
        "changed": _changes(before, _tree(root)),
        **streams,
    }


def _in_child(fns: list, root: Path) -> list[dict]:
    """Run each of ``fns`` in one forked child, under an address-space limit and an alarm.

    Each result is ``{"value", "seconds", "peak" (bytes of resident memory above the run's
    start), "warnings", "changed", "stdout", "stderr"}``; ``value`` is ``("status", int)``,
    ``("refused", message)``, ``("accepted", "")``, ``("raised", text)``, or ``("hung", "")``
    / ``("died", status)`` for the run the child did not finish (those after it are not run).
    """
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        os.close(read)
        signal.alarm(int(HARD_TIMEOUT))  # the default action ends the child: a hang
        out = os.fdopen(write, "w")
        try:
            size = _status_kib("VmSize") << 10
            resource.setrlimit(resource.RLIMIT_AS, (size + ADDRESS_LIMIT, size + ADDRESS_LIMIT))
            for fn in fns:
                out.write(json.dumps(_one(fn, root), default=str) + "\n")
                out.flush()
        except BaseException as exc:  # noqa: BLE001 - reported, the child must not return
            out.write(json.dumps({"value": ("raised", f"runner: {exc!r}"[:300])}) + "\n")
        out.close()
        os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as f:
        lines = f.read().splitlines()
    _, status = os.waitpid(pid, 0)
    results = [json.loads(line) for line in lines]
    if len(results) < len(fns):
        hung = os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGALRM
        results.append({"value": ("hung", "") if hung else ("died", str(status)),
                        "seconds": HARD_TIMEOUT if hung else 0.0})  # fmt: skip
    return results


def _judged(case: Case, label: str, got: dict) -> Run:
    kind, detail = got.get("value", ("raised", "no result"))
    lines = [line for line in got.get("stderr", "").splitlines() if line.strip()]
    if kind == "status":
        status: object = detail
    elif kind == "refused":
        status = "refused"
        lines = [f"error: {detail}"] + lines
    elif kind == "accepted":
        status = "accepted"
    else:
        status = f"{kind} {detail}".strip()
    run = Run(case.name, case.kind, case.finding, case.valid, label, case.ok_for, status, lines,
              got.get("changed", []), got.get("warnings", []), got.get("seconds", 0.0),
              got.get("peak", 0))  # fmt: skip
    run.problem = judge(run)
    return run


def run_case(case: Case, plan: list, root: Path) -> list[Run]:
    """Every run of ``case``'s plan, in one child process."""
    from app.cli import main

    fns = [w if callable(w) else (lambda argv=[str(a) for a in w]: main(argv)) for _, w in plan]
    results = _in_child(fns, root)
    return [_judged(case, label, got) for (label, _), got in zip(plan, results, strict=False)]


def judge(run: Run) -> str:
    """Why the run fails its promise ("" when it keeps it)."""
    refused = run.status in (2, "refused")
    accepted = run.status in (0, "accepted")
    if not refused and not (accepted and (run.valid or run.command in run.ok_for)):
        return f"status {run.status}" + (": accepted a bad input" if accepted else "")
    if refused:
        if len(run.stderr) != 1 or not run.stderr[0].startswith("error: "):
            return f"{len(run.stderr)} lines on stderr: {' | '.join(run.stderr)[:300]}"
        if "internal error" in run.stderr[0]:
            return f"not a user error: {run.stderr[0][:200]}"
        if run.changed:
            return f"changed on disk: {', '.join(run.changed[:5])}"
    elif any("Traceback" in line or "Warning" in line for line in run.stderr):
        return f"warnings on success: {' | '.join(run.stderr)[:300]}"
    if run.warnings:
        return f"warnings: {'; '.join(run.warnings)[:300]}"
    if run.seconds > TIME_LIMIT:
        return f"took {run.seconds:.1f} s (limit {TIME_LIMIT:.0f} s)"
    if run.peak > MEMORY_LIMIT:
        return f"allocated {run.peak / 2**20:.0f} MiB (limit {MEMORY_LIMIT >> 20} MiB)"
    return ""


# ------------------------------------------------------------------------- what reads what


def _beside(path: Path) -> Path:
    return path.with_name(path.name.split(".")[0] + ".landmarks.json")


def _embedding_project(ws: Workspace, case: Case) -> Path | None:
    """A project holding the bad input (its mesh as the target's, or the document embedded),
    written before the runs so the project loader reads it too."""
    folder = ws.folder / "embedded"
    folder.mkdir(exist_ok=True)
    rel = os.path.relpath(ws.face, folder)
    lms, lib = ws.landmarks_doc, ws.library_doc
    target = {"name": "t", "mesh": rel, "landmarks": lms}
    if case.kind == "mesh":
        target = {"name": "t", "mesh": os.path.relpath(case.path, folder), "landmarks": lms}
    elif case.kind == "library" and case.doc is not None:
        lib = case.doc
    elif case.kind == "landmarks" and case.doc is not None:
        target = dict(target, landmarks=case.doc)
    else:
        return None
    doc = {
        "format": "expression-cloning/project",
        "version": 1,
        "base": {"name": "base", "mesh": rel, "landmarks": ws.landmarks_doc},
        "targets": [target],
        "library": lib,
    }
    path = folder / (case.name.replace("/", "__") + ".project.json")
    path.write_text(json.dumps(doc))
    return path


def runs_for(ws: Workspace, case: Case) -> list[tuple[str, object]]:
    """``(label, argv list or loader callable)`` for every command and loader of the kind."""
    from app.io.meshes import read_glb_targets, read_mesh
    from app.model.capture.residuals import read_residuals
    from app.model.landmarks import load_landmarks
    from app.model.library import load_library
    from app.model.project import load_project

    p, out = str(case.path), ws.out
    gf, gl, glib = str(ws.face), str(ws.landmarks), str(ws.library)
    smile = ["--expression", "smile"]
    fit = ["--max-zones", "2", "--steps", "2", "--out", f"{out}/capture.json"]
    examples = ["--examples", str(ws.examples)]
    sheet = ["--base", gf, "--base-landmarks", gl, "--no-per-model", "--cell", "48",
             "--expression", "smile", "--out", f"{out}/sheet.png"]  # fmt: skip
    runs: list[tuple[str, object]] = []
    project = _embedding_project(ws, case)
    if case.kind == "mesh":
        lm = str(_beside(case.path))
        mesh = ["--mesh", p, "--landmarks", lm, "--library", glib]
        runs += [
            ("read_mesh", lambda: read_mesh(case.path)),
            ("measure", ["measure", *mesh]),
            ("clone", ["clone", *mesh, *smile, "--out", f"{out}/clone"]),
            ("apply", ["apply", *mesh, *smile, "--out", f"{out}/apply.obj"]),
            ("record", ["record", *mesh, "--out", f"{out}/record.json"]),
            (
                "landmarks",
                [
                    "landmarks",
                    "--mesh",
                    p,
                    "--picks",
                    str(ws.picks),
                    "--no-detect",
                    "--out",
                    f"{out}/landmarks.json",
                ],
            ),  # fmt: skip
            ("openings", ["openings", p, lm, "--out", f"{out}/opened.obj"]),
            (
                "capture --base",
                ["capture", "--base", p, "--landmarks", lm, "--library", glib, *examples, *fit],
            ),  # fmt: skip
        ]
        if not case.valid:  # a valid mesh would be rendered in full: the render tests do that
            runs.append(("render", ["render", "--mesh", p, "--landmarks", lm, "--library", glib,
                                    *sheet]))  # fmt: skip
        if case.path.suffix.lower() in (".glb", ".gltf"):
            runs += [
                ("read_glb_targets", lambda: read_glb_targets(case.path)),
                (
                    "capture --examples",
                    [
                        "capture",
                        "--base",
                        gf,
                        "--landmarks",
                        gl,
                        "--library",
                        glib,
                        "--examples",
                        p,
                        *fit,
                    ],
                ),  # fmt: skip
            ]
    elif case.kind == "library":
        good = ["--mesh", gf, "--landmarks", gl, "--library", p]
        runs += [
            ("load_library", lambda: load_library(case.path)),
            ("validate", ["validate", p]),
            ("measure", ["measure", *good]),
            ("clone", ["clone", *good, *smile, "--out", f"{out}/clone"]),
            ("apply", ["apply", *good, *smile, "--out", f"{out}/apply.obj"]),
            ("record", ["record", *good, "--out", f"{out}/record.json"]),
            (
                "capture",
                ["capture", "--base", gf, "--landmarks", gl, "--library", p, *examples, *fit],
            ),  # fmt: skip
            ("render", ["render", *good, *sheet]),
        ]
    elif case.kind == "landmarks":
        good = ["--mesh", gf, "--landmarks", p, "--library", glib]
        runs += [
            ("load_landmarks", lambda: load_landmarks(case.path, mesh=read_mesh(ws.face))),
            ("validate", ["validate", p]),
            ("measure", ["measure", *good]),
            ("clone", ["clone", *good, *smile, "--out", f"{out}/clone"]),
            ("apply", ["apply", *good, *smile, "--out", f"{out}/apply.obj"]),
            ("record", ["record", *good, "--out", f"{out}/record.json"]),
            (
                "landmarks",
                [
                    "landmarks",
                    "--mesh",
                    gf,
                    "--picks",
                    p,
                    "--no-detect",
                    "--out",
                    f"{out}/landmarks.json",
                ],
            ),  # fmt: skip
            ("openings", ["openings", gf, p, "--out", f"{out}/opened.obj"]),
            (
                "capture",
                ["capture", "--base", gf, "--landmarks", p, "--library", glib, *examples, *fit],
            ),  # fmt: skip
            ("render", ["render", *good, *sheet]),
        ]
    elif case.kind == "project":
        runs += [
            ("load_project", lambda: load_project(case.path)),
            ("validate", ["validate", p]),
        ]
    elif case.kind == "residuals":
        good = ["--mesh", gf, "--landmarks", gl, "--library", glib, "--residuals", p]
        runs += [
            ("read_residuals", lambda: read_residuals(case.path)),
            ("clone --residuals", ["clone", *good, *smile, "--out", f"{out}/clone"]),
            ("apply --residuals", ["apply", *good, *smile, "--out", f"{out}/apply.obj"]),
            ("render --residuals", ["render", *good, *sheet]),
        ]
    if project is not None:
        runs.append(("load_project", lambda: load_project(project)))
    return runs


def _warm_up(plans) -> None:
    """Run one bad input of each kind through its plan here, so every child forked for a run
    starts with the modules imported (VTK alone takes a second to import)."""
    from app.cli import main

    seen = set()
    for case, plan in plans:
        if case.kind in seen or case.valid:
            continue
        seen.add(case.kind)
        with _captured(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _, what in plan:
                with contextlib.suppress(BaseException):
                    what() if callable(what) else main([str(a) for a in what])


def run_all(folder: Path, only: str = "") -> tuple[list[Case], list[Run]]:
    """Build the corpus in ``folder`` and run it (cases whose name contains ``only``)."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    ws, cases = build(folder)
    cases = [c for c in cases if only in c.name]
    plans = [(case, runs_for(ws, case)) for case in cases]  # projects written before any run
    _warm_up(plans)
    gc.collect()
    gc.freeze()  # the children's collections then leave the parent's pages shared
    results = []
    for case, plan in plans:
        results += run_case(case, plan, folder)
    return cases, results


# ---------------------------------------------------------------------------------- report


def table(cases: list[Case], runs: list[Run]) -> str:
    """The README's table: inputs by kind, outcomes, worst time and memory."""
    kinds = ["mesh", "library", "landmarks", "project", "residuals"]
    lines = [
        "| inputs | count | runs | refused in one line | valid, accepted | failed "
        "| worst time | worst memory |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for kind in kinds + ["all"]:
        cs = [c for c in cases if kind in ("all", c.kind)]
        rs = [r for r in runs if kind in ("all", r.kind)]
        if not rs:
            continue
        worst_t = max(rs, key=lambda r: r.seconds)
        worst_m = max(rs, key=lambda r: r.peak)
        name = "**all**" if kind == "all" else kind
        lines.append(
            f"| {name} | {len(cs)} | {len(rs)} "
            f"| {sum(r.status in (2, 'refused') for r in rs)} "
            f"| {sum(r.status in (0, 'accepted') and not r.problem for r in rs)} "
            f"| {sum(bool(r.problem) for r in rs)} "
            f"| {worst_t.seconds:.2f} s ({worst_t.command}, `{worst_t.case}`) "
            f"| {worst_m.peak / 2**20:.1f} MiB ({worst_m.command}, `{worst_m.case}`) |"
        )
    lines.append("")
    lines.append("| finding (issue 17) | inputs |")
    lines.append("|---|---:|")
    for key, text in FINDINGS.items():
        lines.append(f"| {text} | {sum(c.finding == key for c in cases)} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="run the hostile-input corpus")
    p.add_argument("--json", help="write every run as JSON here")
    p.add_argument("--table", action="store_true", help="print the README table")
    p.add_argument("--only", default="", help="only cases whose name contains this")
    p.add_argument("--folder", help="build the corpus here (default: a temporary folder)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.folder) if args.folder else Path(tmp) / "corpus"
        cases, runs = run_all(folder, args.only)
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "cases": [asdict(c) | {"path": str(c.path), "doc": None} for c in cases],
                    "runs": [asdict(r) for r in runs],
                },  # fmt: skip
                default=str,
            )
        )
    failed = [r for r in runs if r.problem]
    for r in failed:
        print(f"FAIL {r.case} [{r.command}]: {r.problem}")
    if args.table:
        print(table(cases, runs))
    print(f"{len(cases)} inputs, {len(runs)} runs, {len(failed)} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
