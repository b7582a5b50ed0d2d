"""``python main.py clone``: clone the library onto targets, a GLB per target and a report.

One function does one target's work, :func:`clone_target`; three runners call it -- in this
process, in ``--jobs N`` worker processes, or as tasks of a Dask cluster (``--scheduler``) --
and this process alone commits what they write (``app.io.staging``) and the report:

1. **Plan** (:func:`plan_targets`): every target's mesh and landmark file exist, the library,
   expressions and residuals load, and each target gets an output name of its own, before any
   work starts.
2. **Clone**: each target's files are written into a staging folder of its own inside ``--out``
   (one per attempt).
3. **Commit**: a finished target's files are moved into ``--out`` together, its report entry is
   merged into the report (which always describes the files in the folder), and the files an
   older run wrote for it and this one does not are removed. A killed run is brought back to
   whole targets at the next start (:func:`app.io.staging.recover_folder`).

A failing target stops the batch (what is committed stays whole), or with ``--keep-going``
the rest are cloned and a summary ends the run with a non-zero status.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from app.cli.common import EXIT_BUG, EXIT_USAGE, Command, progress_bar, read_residuals, read_targets
from app.core.errors import InputError

#: Seconds between two rewrites of the report while targets are committed.
REPORT_EVERY = 2.0
#: How long ``--scheduler`` waits to reach the scheduler.
CONNECT_TIMEOUT = "10s"


def add_arguments(c) -> None:
    c.add_argument("--out", default="out", help="output folder (default: out)")
    c.add_argument("--expression", nargs="+", metavar="NAME", help="only these expressions")
    c.add_argument("--obj", action="store_true", help="also write one OBJ per expression")
    c.add_argument("--ply", action="store_true", help="also write one PLY per expression")
    c.add_argument("--no-glb", action="store_true", help="do not write the GLB")
    c.add_argument(
        "--usd",
        nargs="?",
        const="usda",
        choices=["usda", "usdc"],
        help="also write <target>.usda (or .usdc): UsdSkel, one blend shape per expression",
    )
    c.add_argument(
        "--normal-deltas", action="store_true", help="store normal deltas in the GLB's targets"
    )
    c.add_argument(
        "--drop-unused-vertices",
        action="store_true",
        help="drop the vertices no face uses (default: kept, so vertex order and count stay "
        "the file's)",
    )
    c.add_argument("--report", help="report path (default: OUT/clone_report.json)")
    c.add_argument(
        "--residuals",
        metavar="NPZ",
        help="add the per-vertex residuals of a capture (capture --residual writes "
        "<library>.residuals.npz) after the zones: not rules, off by default",
    )
    c.add_argument(
        "--rename",
        metavar="MAP.json",
        help='rename the expressions for the output: a JSON object {"old": "new", ...}',
    )
    c.add_argument(
        "--name",
        choices=("stem", "folder"),
        default="stem",
        help="name each target's outputs after its file's stem (default: chars/ann/head.obj "
        "-> head.glb) or its folder and stem (-> ann_head.glb); two targets of one name are "
        "refused before anything is written",
    )
    c.add_argument(
        "--keep-going",
        action="store_true",
        help="when a target fails, clone the others and end with a summary (exit status 2, "
        "or 1 for an internal error)",
    )
    where = c.add_mutually_exclusive_group()
    where.add_argument(
        "--jobs",
        type=_positive_int,
        default=1,
        metavar="N",
        help="clone N targets at once in worker processes (default: 1, in this process); "
        "the outputs are the same byte for byte",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="send each target to a Dask cluster (e.g. tcp://host:8786; the inputs and "
        "--out on a path every worker sees); see the README, 'Batches'",
    )
    c.add_argument(
        "--retries",
        type=int,
        default=2,
        metavar="N",
        help="with --scheduler: run a target again up to N times when its worker fails "
        "(default: 2)",
    )


def _positive_int(text: str) -> int:
    import argparse

    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1: {n}")
    return n


# -- the plan -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Target:
    """One target of a batch: its input files and the name its outputs take."""

    index: int
    mesh: str
    landmarks: str
    name: str


def output_names(meshes: list[str], by: str = "stem") -> list[str]:
    """The output name of each mesh: its stem (``by="stem"``), or its folder's name and its
    stem (``by="folder"``: ``chars/ann/head.obj`` -> ``ann_head``). A name depends on its
    own path alone, never on the other targets of the batch, so a target keeps its files'
    names whichever batch clones it.

    Raises
    ------
    InputError
        If two names are the same (ignoring case, as Windows and macOS file systems do),
        before anything is written.
    """
    paths = [Path(m) for m in meshes]
    if by == "folder":
        names = [f"{p.resolve().parent.name}_{p.stem}" for p in paths]
    else:
        names = [p.stem for p in paths]
    first: dict[str, int] = {}
    for i, n in enumerate(names):
        j = first.setdefault(n.casefold(), i)
        if j != i:
            hint = (
                "; --name folder names them after their folders"
                if by == "stem" and paths[i].resolve().parent != paths[j].resolve().parent
                else "; rename one, or clone them into two --out folders"
            )
            raise InputError(
                f"{meshes[i]}: its outputs would be named {n!r}, like those of {meshes[j]}{hint}"
            )
    return names


def plan_targets(args) -> list[Target]:
    """The targets of ``args``, checked before any work: each mesh and landmark file exists,
    no target is given twice, and each has an output name of its own (:func:`output_names`)."""
    from app.core.resources import landmarks_beside

    pairs = read_targets(args)
    seen = {}
    for mesh, lms in pairs:
        mp = Path(mesh)
        if not mp.is_file():
            raise InputError(f"{mesh}: no such file")
        lp = Path(lms) if lms else landmarks_beside(mesh)
        if not lp.is_file():
            raise InputError(
                f"{mesh}: no landmark file (looked for {lp}); pass one with "
                "--landmarks or place landmarks in the application"
            )
        key = (mp.resolve(), lp.resolve())
        if key in seen:
            raise InputError(f"{mesh}: given twice (with the landmarks {lp})")
        seen[key] = len(seen)
    names = output_names([m for m, _ in pairs], args.name)
    return [
        Target(i, str(m), str(lms or landmarks_beside(m)), n)
        for i, ((m, lms), n) in enumerate(zip(pairs, names, strict=True))
    ]


# -- one target's job ---------------------------------------------------------------------


@dataclass
class Outcome:
    """What one target's job sends back: small, picklable, no meshes."""

    index: int
    name: str
    group: str = ""  # the staging folder this attempt wrote into
    files: list[str] = field(default_factory=list)  # names in ``group``
    entry: dict | None = None  # the report's entry
    verdicts: list[tuple[str, str]] = field(default_factory=list)  # (expression, word)
    details: list[str] = field(default_factory=list)  # one status line per expression
    notes: list[str] = field(default_factory=list)  # about the target's file (stderr)
    error: str | None = None  # one line, for the user
    internal: bool = False  # the error is a bug (exit status 1), not the input's
    peak_mb: float = 0.0  # the worker process's peak resident memory so far


_CACHE: dict = {}


def _renamed(args, library):
    """The library with its expressions renamed by ``--rename`` (unchanged without it)."""
    if not getattr(args, "rename", None):
        return library
    from app.model.rename import load_name_map, rename_expressions

    return rename_expressions(library, load_name_map(args.rename), args.rename)


def _cached(kind: str, path, load):
    """``load(path)`` once per process and file version (a Dask worker lives across runs)."""
    try:
        st = os.stat(path) if path else None
        key = (kind, str(path), st and (st.st_mtime_ns, st.st_size))
    except OSError:
        return load(path)  # let the loader say what is wrong
    if key not in _CACHE:
        _CACHE[key] = load(path)
    return _CACHE[key]


def clone_target(args, target: Target, area: str, progress=None) -> Outcome:
    """Clone the library onto one target and write its files into a folder of its own in
    ``area`` (the run's staging area): ``<target>.<random>``, one per attempt, so that a
    Dask worker presumed lost and still writing never touches the attempt that is committed.

    The one job of every runner (this process, ``--jobs`` workers, Dask tasks). Reads what
    ``args`` names (``library``, ``expression``, ``residuals``, the export options); reports
    ``progress(index, done, label)`` per expression. An error in the target's input comes back
    as :attr:`Outcome.error`; anything else raises (a Dask task is then retried).
    """
    import secrets

    from app.io.staging import group_folder
    from app.jobs import (
        clone_to_target,
        export_target,
        load_character,
        load_default_or,
        unused_note,
    )

    out = Outcome(target.index, target.name)
    try:
        library = _renamed(args, _cached("library", args.library, load_default_or))
        residuals = None
        if args.residuals:
            from app.model.capture import load_residuals

            residuals = _cached("residuals", args.residuals, load_residuals)
        drop = args.drop_unused_vertices
        char = load_character(target.mesh, target.landmarks, name=target.name, drop_unused=drop)

        def tick(done, _total, label):
            if progress is not None:
                progress(target.index, done, label)

        res = clone_to_target(library, char, args.expression or None, tick, residuals=residuals)
        char.drop_caches()  # the export needs the arrays only: its peak memory stays lower
        group = group_folder(Path(area), f"{target.name}.{secrets.token_hex(4)}")
        written = export_target(
            res,
            group,
            glb=not args.no_glb,
            obj=args.obj,
            ply=args.ply,
            usd=args.usd,
            normal_deltas=args.normal_deltas,
        )
    except InputError as exc:
        out.error = str(exc)
        return out
    out.group = str(group)
    out.files = [p.name for p in written]
    out.entry = res.report()
    out.entry["library"] = library.name
    out.entry["files"] = sorted(out.files)
    out.verdicts = [(c.expression, c.verdict.word) for c in res.clones]
    note = unused_note(char.mesh, drop)
    out.notes = [note] if note else []
    out.details = [_status_line(target.name, c) for c in res.clones]
    out.peak_mb = _peak_mb()
    return out


def _target_line(o: Outcome, out_dir: Path) -> str:
    """``suzanne: 13 expressions -> out/suzanne.glb (+26 files); broken: ...; weak: ...``"""
    note = "".join(
        f"; {word}: {', '.join(n for n, w in o.verdicts if w == word)}"
        for word in ("broken", "weak")
        if any(w == word for _, w in o.verdicts)
    )
    more = f" (+{len(o.files) - 1} files)" if len(o.files) > 1 else ""
    first = str(out_dir / o.files[0]) if o.files else "no files"
    return f"{o.name}: {len(o.verdicts)} expressions -> {first}{more}{note}"


def _status_line(target: str, c) -> str:
    worst = max((abs(r.error) / r.tolerance for r in c.residuals if not r.refused), default=0.0)
    refused = sum(1 for r in c.residuals if r.refused)
    judged = c.verdict
    extra = f", {refused} refused" if refused else ""
    extra += ", + per-vertex residual" if c.residual else ""
    why = f": {'; '.join(judged.reasons)}" if judged.reasons else ""
    return (
        f"  {judged.word:<6} {target:>18} {c.expression:<22} "
        f"{len(c.residuals):3d} measures, worst {worst:5.2f} x tolerance{extra}, "
        f"solve {1000 * c.solve_seconds:6.1f} ms{why}"
    )


def _peak_mb() -> float:
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    except (ImportError, OSError):
        return 0.0


# -- the runners: each yields Outcomes as targets finish -----------------------------------


class _QueueProgress:
    """A worker's progress callback: ``(index, done)`` onto a queue the main process reads."""

    def __init__(self, queue):
        self.queue = queue

    def __call__(self, index, done, _label):
        self.queue.put((index, done))


class _DaskProgress:
    """The same onto a named :class:`distributed.Queue` (made where the task runs)."""

    def __init__(self, name: str):
        self.name = name
        self._queue = None

    def __getstate__(self):
        return {"name": self.name, "_queue": None}

    def __call__(self, index, done, _label):
        from distributed import Queue

        if self._queue is None:
            self._queue = Queue(self.name)
        self._queue.put([index, done])


def _run_serial(args, targets, area, bar):
    def progress(index, done, label):
        bar.tick(index, done, label)

    for t in targets:
        try:
            yield clone_target(args, t, area, progress)
        except Exception as exc:
            if args.debug:
                raise
            yield _internal(t, exc)


def _run_pool(args, targets, area, bar):
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = multiprocessing.get_context(
        "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    )
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(["app.cli.clone", "app.jobs"])  # imported once, then forked
    with ctx.Manager() as manager:
        queue = manager.Queue()
        pool = ProcessPoolExecutor(max_workers=min(args.jobs, len(targets)), mp_context=ctx)
        try:
            pending = {
                pool.submit(clone_target, args, t, area, _QueueProgress(queue)): t for t in targets
            }
            while pending:
                done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(queue, bar)
                for f in sorted(done, key=lambda f: pending[f].index):
                    t = pending.pop(f)
                    try:
                        yield f.result()
                    except Exception as exc:
                        yield _internal(t, exc)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _drain(queue, bar) -> None:
    import queue as stdlib_queue

    while True:
        try:
            index, done = queue.get_nowait()
        except stdlib_queue.Empty:
            return
        bar.tick(index, done)


def _run_dask(args, targets, area, bar):
    try:
        from distributed import Client, Queue
    except ImportError:
        raise InputError("--scheduler needs dask and distributed (requirements.txt)") from None
    import secrets

    try:
        client = Client(args.scheduler, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"--scheduler {args.scheduler}: cannot reach it ({exc})") from None
    run = f"clone-{secrets.token_hex(4)}"
    futures: dict = {}
    try:
        queue = Queue(run, client=client)
        futures = {
            client.submit(
                clone_target,
                args,
                t,
                area,
                _DaskProgress(run),
                key=f"{run}-{t.index}",
                pure=False,
                retries=args.retries,
            ): t
            for t in targets
        }
        pending = dict(futures)
        while pending:
            finished = sorted((f for f in pending if f.done()), key=lambda f: pending[f].index)
            for index, done in queue.get(batch=True) if queue.qsize() else []:
                bar.tick(index, done)
            if not finished:
                time.sleep(0.2)
            for f in finished:
                t = pending.pop(f)
                try:
                    yield f.result()
                except Exception as exc:
                    yield _internal(t, exc)
    finally:
        client.cancel(list(futures))
        client.close()


def _internal(t: Target, exc: BaseException) -> Outcome:
    what = f"{type(exc).__name__}: {exc}".strip()
    if isinstance(exc, ModuleNotFoundError) and "app" in str(exc):
        what += " (start the workers in the project's folder; README, 'Batches')"
    return Outcome(
        t.index,
        t.name,
        error=f"{t.mesh}: internal error ({what}); rerun with --debug and report it",
        internal=True,
    )


# -- the progress a user sees -------------------------------------------------------------


class _Bar:
    """One bar over every expression of every target on a terminal; nothing but the plain
    lines of finished targets otherwise (no ``\\r`` in a log)."""

    def __init__(self, total: int, n_targets: int, quiet: bool):
        self.quiet = quiet
        self.n_targets = n_targets
        self.done: dict[int, int] = {}
        self.finished = 0
        self.tqdm = progress_bar(total, "cloning", quiet)

    def tick(self, index: int, done: int, label: str = "") -> None:
        self.done[index] = max(done, self.done.get(index, 0))
        self.tqdm.n = sum(self.done.values())
        if label:
            self.tqdm.set_postfix_str(label, refresh=False)
        self.tqdm.refresh()

    def target_done(self, index: int, n_expr: int, line: str) -> None:
        self.finished += 1
        self.tick(index, n_expr)
        if not self.quiet and line:
            self.tqdm.write(f"[{self.finished}/{self.n_targets}] {line}", file=sys.stderr)

    def close(self) -> None:
        self.tqdm.close()


# -- the command --------------------------------------------------------------------------


def run(args) -> int:
    from app.io.staging import folder_lock
    from app.jobs import load_default_or

    library = _renamed(args, load_default_or(args.library))
    names = args.expression or None
    for n in names or []:
        library.expression(n)
    read_residuals(args, library)
    targets = plan_targets(args)
    n_expr = len(names) if names else len(library.expressions)
    out_dir = Path(args.out)
    report = Path(args.report) if args.report else out_dir / "clone_report.json"
    if args.scheduler:  # the workers may run elsewhere: every path absolute
        args = _absolute(args)
        targets = [
            replace(t, mesh=str(Path(t.mesh).resolve()), landmarks=str(Path(t.landmarks).resolve()))
            for t in targets
        ]
    with folder_lock(out_dir):
        recover_output(out_dir, report)
        outcomes = _clone_all(args, targets, n_expr, out_dir, report, library.name)
    failed = [o for o in outcomes if o.error]
    if not args.quiet:
        for o in sorted(outcomes, key=lambda o: o.index):
            for line in o.notes:
                print(line, file=sys.stderr)
            for line in o.details:
                print(line)
        if len(failed) < len(outcomes) or not failed:
            print(f"report: {report}")
        peak = max((o.peak_mb for o in outcomes), default=0.0)
        if peak:
            where = "this process" if args.jobs == 1 and not args.scheduler else "a worker"
            print(f"peak memory: {peak:.0f} MB in {where}")
    if not failed:
        return 0
    if not args.keep_going:
        o = failed[0]
        done = sum(1 for o in outcomes if not o.error)
        print(
            f"error: {o.error} (stopped: {done} of {len(targets)} targets written; "
            "--keep-going clones the rest)",
            file=sys.stderr,
        )
    else:
        print(
            f"cloned {len(targets) - len(failed)} of {len(targets)} targets; {len(failed)} failed:",
            file=sys.stderr,
        )
        for o in failed:
            print(f"  {o.error}", file=sys.stderr)
    return EXIT_BUG if any(o.internal for o in failed) else EXIT_USAGE


def recover_output(out_dir: Path, report: Path) -> dict[str, int]:
    """What ``clone`` does first in its output folder: finish the targets a killed run had
    committed (their report entries merged), discard the rest, remove stale temporaries
    (:func:`app.io.staging.recover_folder`; call it with the folder locked)."""
    from app.io.atomic import remove_stale_temporaries
    from app.io.staging import recover_folder

    counts = recover_folder(out_dir, lambda payloads: _merge_report(report, payloads))
    counts["temporaries"] += len(remove_stale_temporaries(report.parent, report.name))
    return counts


def _absolute(args):
    import argparse

    a = argparse.Namespace(**vars(args))
    for key in ("library", "residuals", "out", "report"):
        if getattr(a, key, None):
            setattr(a, key, str(Path(getattr(a, key)).resolve()))
    return a


def _clone_all(args, targets, n_expr, out_dir: Path, report: Path, library_name: str):
    display_out = out_dir
    out_dir = Path(args.out)  # absolute with --scheduler
    from app.io.staging import (
        commit_group,
        discard_area,
        new_staging_area,
    )

    area = new_staging_area(out_dir)
    owned = _files_of(report) if report.parent.resolve() == out_dir.resolve() else {}
    order = [t.name for t in targets]
    claimed: dict[str, str] = {}
    unrecorded: list[tuple[Path, dict]] = []
    outcomes: list[Outcome] = []
    last = time.monotonic()
    bar = _Bar(n_expr * len(targets), len(targets), args.quiet)
    runner = _run_dask if args.scheduler else _run_pool if args.jobs > 1 else _run_serial
    stream = runner(args, targets, str(area), bar)
    try:
        for o in stream:
            if o.error is None:
                clash = next(
                    (f for f in o.files if claimed.get(f.casefold(), o.name) != o.name), None
                )
                if clash:
                    o.error = (
                        f"{targets[o.index].mesh}: its output {clash} is also another target's"
                    )
            if o.error is None:
                group = Path(o.group)
                for f in o.files:
                    claimed[f.casefold()] = o.name
                stale = sorted(set(owned.get(o.name, [])) - set(o.files))
                payload = {"order": order, "library": library_name, "entry": o.entry}
                commit_group(group, out_dir, o.files, stale, payload)
                unrecorded.append((group, payload))
                if time.monotonic() - last > REPORT_EVERY:
                    _record(report, unrecorded)
                    last = time.monotonic()
            outcomes.append(o)
            if o.error is None:
                line = _target_line(o, display_out)
            else:  # with --keep-going, as it happens; without, the error ends the run
                line = f"{o.name}: failed: {o.error}" if args.keep_going else ""
            bar.target_done(o.index, n_expr, line)
            if o.error and not args.keep_going:
                break
    finally:
        stream.close()  # stops the workers of a runner left early
        bar.close()
        _record(report, unrecorded)
        discard_area(area)
    return outcomes


def _record(report: Path, unrecorded: list) -> None:
    from app.io.staging import release_group

    if not unrecorded:
        return
    _merge_report(report, [payload for _, payload in unrecorded])
    for group, _ in unrecorded:
        release_group(group)
    unrecorded.clear()


def _files_of(report: Path) -> dict[str, list[str]]:
    """Per target, the files the report says an earlier run wrote."""
    doc = _read_report(report)
    return {
        t["target"]: [f for f in t.get("files", []) if isinstance(f, str) and "/" not in f]
        for t in doc["targets"]
        if isinstance(t, dict) and isinstance(t.get("target"), str)
    }


def _read_report(report: Path) -> dict:
    try:
        doc = json.loads(report.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"targets": []}
    if not isinstance(doc, dict) or not isinstance(doc.get("targets"), list):
        return {"targets": []}
    return doc


def _merge_report(report: Path, payloads: list[dict]) -> None:
    """Put each payload's target entry into the report (replacing that target's old one), in
    the order of the last run, after the entries of targets it did not clone: the report
    describes every target whose files are in the folder, each from the run that wrote it."""
    from app.jobs import write_report_doc

    doc = _read_report(report)
    entries = {t.get("target"): t for t in doc["targets"] if isinstance(t, dict)}
    library = doc.get("library")
    order: list[str] = []
    for p in payloads:
        entries[p["entry"]["target"]] = p["entry"]
        library, order = p["library"], p["order"]
    rank = {n: i for i, n in enumerate(order)}
    kept = [n for n in entries if n not in rank]
    ranked = sorted((n for n in entries if n in rank), key=rank.__getitem__)
    write_report_doc(report, {"library": library, "targets": [entries[n] for n in kept + ranked]})


COMMAND = Command(
    "clone",
    help="clone the library onto target(s): GLB with morph targets + report",
    description="Clone every expression (or those named) onto each target and write "
    "<target>.glb with one named morph target per expression, optional "
    "OBJ/PLY per expression, and a JSON report of per-measure residuals. Each target's "
    "files are moved into the output folder together; --jobs and --scheduler run targets "
    "in parallel with the same outputs.",
    add_arguments=add_arguments,
    run=run,
    targets=True,
)
