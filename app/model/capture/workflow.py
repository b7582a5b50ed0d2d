"""The capture of examples: fit each one and record it as a library expression."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from app.core.errors import InputError
from app.core.progress import Cancelled, Progress
from app.deform import fit
from app.model.capture.blas import SingleThreadBlas
from app.model.capture.options import SYMMETRIC_WITHIN, CaptureOptions
from app.model.capture.residuals import residual_field
from app.model.capture.results import CaptureQuality, CaptureResult
from app.model.capture.setup import CaptureSetup, sample_vertices
from app.model.capture.to_rules import FREE_DIRECTIONS, _to_rule, _unique_ids, in_feature_units
from app.model.capture.zone_proposer import _Proposer
from app.model.character import Character
from app.model.cloning import apply_expression, base_landmarks, record_expression
from app.model.library import Library
from app.model.rules import Expression


def capture_expression(
    setup: CaptureSetup,
    name: str,
    example: np.ndarray,
    options: CaptureOptions | None = None,
    progress: Callable[[int, int], bool | None] | None = None,
    description: str = "",
) -> CaptureResult:
    """Fit one example and return it as a recorded library expression.

    Parameters
    ----------
    setup : CaptureSetup
    name : str
        The expression's name.
    example : (n, 3) float
        The example's vertex positions, in the base's vertex order.
    progress : callable, optional
        ``progress(evaluations, budget)``; ``False`` cancels (:class:`Cancelled`).
    """
    opt = options or CaptureOptions()
    t0 = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(what):
        nonlocal t0
        now = time.perf_counter()
        timings[what] = timings.get(what, 0.0) + now - t0
        t0 = now

    base = setup.base
    neutral = base.mesh.vertices
    ex = np.asarray(example, dtype=np.float64)
    if ex.shape != neutral.shape:
        raise InputError(
            f"{name}: the example has {len(ex)} vertices, the base "
            f"{len(neutral)}: examples must have the base's topology and order"
        )
    if not np.isfinite(ex).all():
        raise InputError(f"{name}: the example has non-finite coordinates")
    disp = ex - neutral
    rng = np.random.default_rng(opt.seed)
    sample, pw = sample_vertices(disp, setup.reach, opt.sample, rng)
    x = neutral[sample]
    d = disp[sample]
    zs = setup.zoneset
    w_all = setup.weights(np.arange(len(zs)), sample)
    budget = opt.iterations
    lap("sample")

    def tick(k, total):
        if progress is not None and progress(min(k, budget), budget) is False:
            return False
        return None

    if tick(0, budget) is False:
        raise Cancelled()
    symmetric = opt.symmetry == "on" or (
        opt.symmetry == "auto" and setup.asymmetry(disp) <= SYMMETRIC_WITHIN
    )
    pool = list(setup.rules)
    proposer = _Proposer(setup, sample, pw, pool, mirrored=symmetric) if opt.extra_zones else None
    workers = max(1, min(4, os.cpu_count() or 1))
    try:
        with (
            SingleThreadBlas(),
            ThreadPoolExecutor(workers, initializer=SingleThreadBlas().__enter__) as threads,
        ):
            res = fit.fit_expression(
                x,
                d,
                zs,
                opt.steps,
                w_all,
                pw,
                max_zones=opt.max_zones,
                min_gain=opt.min_share,
                min_share=opt.min_share,
                evaluations=budget,
                coarse=opt.coarse,
                polish=opt.polish,
                coarse_steps=(
                    opt.coarse_steps if opt.coarse_steps is not None else max(2, opt.steps // 2)
                ),
                options=fit.FitOptions(
                    fit_radius=opt.fit_radius,
                    fit_centre=opt.fit_centre,
                    reg_motion=opt.motion_penalty,
                ),
                progress=tick,
                propose=proposer,
                executor=threads if workers > 1 else None,
                workers=workers,
                symmetry=setup.symmetry() if symmetric else None,
            )
    except fit.FitStopped:
        raise Cancelled() from None
    chosen, params = res.chosen, res.params
    lap("fit")
    rules = [_to_rule(setup, pool[j], p) for j, p in zip(chosen, params, strict=True)]
    rules = _unique_ids(rules)
    if opt.feature_units:
        rules = [in_feature_units(r, setup.values) for r in rules]
    rules = [
        replace(r, solve_direction=True)
        if r.id.startswith(FREE_DIRECTIONS) and r.motion == "line"
        else r
        for r in rules
    ]
    expr = Expression(
        name,
        tuple(rules),
        opt.steps,
        description or f"Captured from an example mesh ({len(rules)} zones).",
    )
    rec = record_expression(expr, base, setup.library)
    expr = rec.expression
    lap("record")
    verts = apply_expression(expr, base, setup.library)
    q = fit.quality(neutral, ex, verts, setup.iod)
    lap("apply")
    tick(budget, budget)
    quality = CaptureQuality(
        name,
        q.mean_error,
        q.max_error,
        q.mean_error_moving,
        q.share,
        q.displacement,
        q.moving,
        len(rules),
        sum(timings.values()),
    )
    field_ = residual_field(base, ex, verts) if opt.residual else None
    return CaptureResult(expr, quality, verts, rec.refused, timings, res.rounds, field_, symmetric)


# --- many examples in worker processes ---------------------------------------------------------

_WORKER_SETUP: CaptureSetup | None = None


def _start_worker(vertices, faces, mesh_name, landmarks, base_name, library) -> None:
    """A worker process's one setup (the base's candidate zones, sides), built once."""
    global _WORKER_SETUP
    from app.core.mesh import TriMesh

    base = Character(TriMesh(vertices, faces, mesh_name), landmarks, base_name)
    _WORKER_SETUP = CaptureSetup(base, library)


def _capture_in_worker(name: str, example: np.ndarray, options: CaptureOptions) -> CaptureResult:
    assert _WORKER_SETUP is not None
    return capture_expression(_WORKER_SETUP, name, example, options)


def _capture_parallel(base, examples, library, opt, progress, jobs) -> list[CaptureResult]:
    """:func:`capture_expression` of each example in ``jobs`` worker processes (each builds
    the setup once). Every worker runs the same code on the same inputs as one process does,
    so the results are the same; progress counts finished examples."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    per = opt.iterations
    total = len(examples) * per
    mesh = base.mesh
    init = (mesh.vertices, mesh.faces, mesh.name, base.landmarks, base.name, library)
    # spawn, not fork: a fork of a process with threads (a GUI, a progress monitor) can hang
    with ProcessPoolExecutor(
        min(jobs, len(examples)),
        mp_context=mp.get_context("spawn"),
        initializer=_start_worker,
        initargs=init,
    ) as pool:
        futures = {
            pool.submit(_capture_in_worker, n, np.asarray(v), opt): i
            for i, (n, v) in enumerate(examples)
        }
        results: list[CaptureResult | None] = [None] * len(examples)
        pending = set(futures)
        done_count = 0
        if progress is not None and progress(0, total, examples[0][0]) is False:
            pool.shutdown(cancel_futures=True)
            raise Cancelled()
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = futures[fut]
                results[i] = fut.result()  # a worker's InputError comes through as it is
                done_count += 1
                label = examples[i][0]
                if progress is not None and progress(done_count * per, total, label) is False:
                    pool.shutdown(cancel_futures=True)
                    raise Cancelled()
    return [r for r in results if r is not None]


def capture_library(
    base: Character,
    examples: list[tuple[str, np.ndarray]],
    library: Library,
    options: CaptureOptions | None = None,
    progress: Progress | None = None,
    name: str = "captured",
    jobs: int = 1,
) -> tuple[Library, list[CaptureResult]]:
    """Capture every example; return a library and the per-expression results.

    The library has ``library``'s measures and one captured expression per example (in the
    examples' order), recorded on ``base``. This is the entry point for a worker thread:
    ``progress(done, total, label)`` is called often, with ``done`` and ``total`` in units of
    warp evaluations (``total`` = examples x the per-expression budget) and ``label`` the
    expression being fitted; returning ``False`` cancels with :class:`Cancelled`
    before anything is returned, so there is nothing half-done to undo.

    ``jobs`` > 1 fits the examples in that many worker processes (the same results; progress
    then advances per finished example).
    """
    opt = options or CaptureOptions()
    if not examples:
        raise InputError("no example expressions to capture")
    seen = set()
    for n, _ in examples:
        if not isinstance(n, str) or not n.strip():
            raise InputError("an example has an empty name")
        if n in seen:
            raise InputError(f"two examples are named {n!r}")
        seen.add(n)
    if jobs < 1:
        raise InputError(f"jobs must be >= 1, got {jobs}")
    setup = CaptureSetup(base, library)
    per = opt.iterations
    total = len(examples) * per
    results = []
    if jobs > 1 and len(examples) > 1:
        results = _capture_parallel(base, examples, library, opt, progress, jobs)
    for i, (n, verts) in enumerate(examples if not results else []):

        def inner(k, _budget, i=i, n=n):
            if progress is None:
                return None
            return progress(i * per + min(int(k), per), total, n)

        if progress is not None and progress(i * per, total, n) is False:
            raise Cancelled()
        results.append(capture_expression(setup, n, verts, opt, inner))
    if progress is not None:
        progress(total, total, "done")
    lib = Library(
        measures=library.measures,
        expressions=tuple(r.expression for r in results),
        name=name,
        base_name=base.name,
        base_neutral={
            m.name: setup.values[m.name] for m in library.measures if not base.missing(m.landmarks)
        },
        base_landmarks=base_landmarks(base),
    )
    return lib, results
