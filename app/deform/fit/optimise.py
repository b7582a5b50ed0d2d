"""The non-linear fit of zone parameters on the true warp (Levenberg-Marquardt or scipy)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares

from app.deform.fit.jacobian import interacting_pairs, warp_jacobian
from app.deform.fit.options import FitOptions
from app.deform.fit.symmetry import _tie_basis, symmetric_params
from app.deform.fit.zones import ANGLE, PARAM_SLOTS, RHO, ZoneSet, _check_params
from app.deform.warp import check_points


@dataclass
class FitResult:
    params: np.ndarray  # (Z, 7)
    warped: np.ndarray  # (P, 3) sample points warped by the fit
    share: float  # 1 - |residual| / |displacement| on the (weighted) sample
    evaluations: int
    message: str = ""


def fit_zones(
    points,
    targets,
    zs: ZoneSet,
    steps: int,
    params0=None,
    weights=None,
    point_weights=None,
    options: FitOptions | None = None,
    progress: Callable[[int], bool | None] | None = None,
    executor=None,
    workers: int = 2,
    tie=None,
) -> FitResult:
    """Refine zone parameters so that the warp of ``points`` reaches ``targets``.

    Minimises ``sum_p pw_p^2 |warp(x_p) - target_p|^2`` plus a small pull of radius scales,
    centre offsets and pivot shifts towards the template, within bounds (:class:`FitOptions`),
    with the exact sparse Jacobian of :func:`warp_jacobian` (Levenberg-Marquardt by default,
    or ``scipy.optimize.least_squares``).

    Parameters
    ----------
    points, targets : (P, 3) float
    zs : ZoneSet
    steps : int
        The playback step count: the fit is exact for that ``N``.
    params0 : (Z, 7) float, optional
        Start (e.g. from :func:`select_zones`); default all zero.
    weights : (Z, P) float, optional
        Restriction weights.
    point_weights : (P,) float, optional
    progress : callable, optional
        Called with the evaluation count; returning ``False`` stops the fit early.
    executor : concurrent.futures.Executor, optional
        To warp ``workers`` chunks of the points at once (the warp of a point does not
        depend on the others'; numpy releases the GIL in its loops).
    tie : (partner (Z,), maps (Z, 7, 7)), optional
        Mirror ties (:meth:`Symmetry.tie`): zone ``j`` with ``partner[j] = i >= 0`` has the
        parameters ``maps[j] @ params[i]`` (``i == j``: its own mirror image); the fit runs
        on the shared parameters and the start is made symmetric
        (:func:`symmetric_params`).
    """
    opt = options or FitOptions()
    x = check_points(points)
    y_target = check_points(targets, "targets")
    if y_target.shape != x.shape:
        raise ValueError("points and targets must have the same shape")
    n_zones = len(zs)
    p0 = (
        np.zeros((n_zones, PARAM_SLOTS))
        if params0 is None
        else _check_params(params0, n_zones).copy()
    )
    pw = np.ones(len(x)) if point_weights is None else np.asarray(point_weights, np.float64)
    disp = (y_target - x) * pw[:, None]
    total = float(np.sqrt((disp * disp).sum()))
    if n_zones == 0 or total == 0:
        y, _ = warp_jacobian(x, zs, p0, steps, weights, jacobian=False)
        return FitResult(p0, y, 0.0 if total else 1.0, 1, "nothing to fit")

    free = np.zeros((n_zones, PARAM_SLOTS), dtype=bool)
    free[~zs.is_arc, 0:3] = True
    free[zs.is_arc, ANGLE] = True
    if opt.fit_radius:
        free[:, RHO] = True
    if opt.fit_centre:
        free[:, 4:7] = True
    if opt.fit_pivot:
        free[zs.is_arc & ~zs.pivot_fixed, 1:3] = True
    rel = zs.centre - zs.pivot
    arm = np.linalg.norm(rel - (rel * zs.axis).sum(1, keepdims=True) * zs.axis, axis=1)
    arm = np.maximum(arm, zs.radius)
    lo = np.full((n_zones, PARAM_SLOTS), -np.inf)
    hi = np.full((n_zones, PARAM_SLOTS), np.inf)
    mv = (opt.max_move * zs.radius)[:, None]
    lo[~zs.is_arc, 0:3], hi[~zs.is_arc, 0:3] = -mv[~zs.is_arc], mv[~zs.is_arc]
    lo[zs.is_arc, ANGLE], hi[zs.is_arc, ANGLE] = -opt.max_angle, opt.max_angle
    lo[:, RHO], hi[:, RHO] = opt.rho_bounds
    ob = (opt.offset_bound * zs.radius)[:, None]
    lo[:, 4:7], hi[:, 4:7] = -ob, ob
    pb = (opt.pivot_bound * arm)[:, None]
    lo[zs.is_arc, 1:3], hi[zs.is_arc, 1:3] = -pb[zs.is_arc], pb[zs.is_arc]
    p0 = np.clip(p0, lo, hi)
    # Regularisation rows: rho and o / R, scaled to the residual's size.
    rms = total / np.sqrt(len(x))
    reg_scale = np.zeros((n_zones, PARAM_SLOTS))
    reg_scale[:, RHO] = opt.reg * rms
    reg_scale[:, 4:7] = (opt.reg * rms / zs.radius)[:, None]
    reg_scale[zs.is_arc, 1:3] = (opt.reg * rms / arm[zs.is_arc])[:, None]
    # A small pull of the motions towards 0: of overlapping zones that could cancel each
    # other, the least motion that reproduces the example (it also transfers better).
    reg_scale[~zs.is_arc, 0:3] = (opt.reg_motion * rms / zs.radius[~zs.is_arc])[:, None]
    reg_scale[zs.is_arc, ANGLE] = opt.reg_motion * rms
    reg_rows = np.flatnonzero(reg_scale[free] > 0)
    reg_diag = reg_scale[free][reg_rows]
    reg_matrix = sparse.csr_matrix(
        (reg_diag, (np.arange(len(reg_rows)), reg_rows)), shape=(len(reg_rows), int(free.sum()))
    )

    state: dict[str, Any] = {"key": None}
    count = [0]
    # Points are independent under the warp: with an executor, chunks run in parallel.
    n_chunks = max(1, min(int(workers), len(x) // 200)) if executor is not None else 1
    chunks = np.array_split(np.arange(len(x)), n_chunks)

    def each(fn):
        if n_chunks == 1:
            return [fn(chunks[0])]
        return list(executor.map(fn, chunks))

    def unpack(v):
        p = p0.copy()
        p[free] = v
        return p

    def chunk_weights(idx):
        return None if weights is None else weights[:, idx]

    def forward(v):
        key = v.tobytes()
        if state["key"] != key:
            p = unpack(v)
            out = each(lambda idx: interacting_pairs(x[idx], zs, p, steps, chunk_weights(idx)))
            y = np.concatenate([o[0] for o in out])
            state.update(key=key, y=y, pairs=[(o[1], o[2]) for o in out])
            count[0] += 1
            if progress is not None and progress(count[0]) is False:
                raise _Stop(v)
        return state["y"]

    def fun(v):
        y = forward(v)
        r = ((y - y_target) * pw[:, None]).ravel()
        return np.concatenate([r, reg_diag * v[reg_rows]])

    def chunk_jacobians(v):
        forward(v)
        p = unpack(v)
        pairs = dict(zip([c[0] if len(c) else -1 for c in chunks], state["pairs"], strict=True))

        def one(idx):
            _, j = warp_jacobian(
                x[idx], zs, p, steps, chunk_weights(idx), pairs=pairs[idx[0] if len(idx) else -1]
            )
            return j.matrix(free, pw[idx])

        return each(one)

    def jac(v):
        return sparse.vstack(chunk_jacobians(v) + [reg_matrix], format="csr")

    def normal(v):
        """``J^T J`` (dense) and ``J^T r`` at ``v``, regularisation included."""
        y = forward(v)
        r = (y - y_target) * pw[:, None]
        mats = chunk_jacobians(v)

        def prod(args):
            jm, idx = args
            return (jm.T @ jm).toarray(), jm.T @ r[idx].ravel()

        parts = (
            list(executor.map(prod, zip(mats, chunks, strict=True)))
            if n_chunks > 1
            else [prod((mats[0], chunks[0]))]
        )
        a = sum(q[0] for q in parts)
        g = sum(q[1] for q in parts)
        reg_full = np.zeros(a.shape[0])
        reg_full[reg_rows] = reg_diag
        a[np.diag_indices_from(a)] += reg_full**2
        return a, g + reg_full**2 * v

    v0, v_lo, v_hi = p0[free], lo[free], hi[free]
    solve_fun, solve_jac, solve_normal = fun, jac, normal
    tmat = None
    if tie is not None and (np.asarray(tie[0]) >= 0).any():
        p0 = np.clip(symmetric_params(p0, *tie), lo, hi)
        tmat, rep = _tie_basis(free, *tie)
        v_lo, v_hi = lo[free][rep], hi[free][rep]
        v0 = np.clip(np.linalg.lstsq(tmat, p0[free], rcond=None)[0], v_lo, v_hi)
        tsp = sparse.csr_matrix(tmat)

        def solve_fun(u):
            return fun(tmat @ u)

        def solve_jac(u):
            return jac(tmat @ u) @ tsp

        def solve_normal(u):
            a, g = normal(tmat @ u)
            return tmat.T @ a @ tmat, tmat.T @ g

    try:
        if opt.solver == "least_squares":
            sol = least_squares(
                solve_fun,
                v0,
                jac=solve_jac,
                bounds=(v_lo, v_hi),
                method="trf",
                tr_solver="lsmr",
                tr_options={"maxiter": 30},
                x_scale="jac",
                max_nfev=opt.max_iterations,
                ftol=opt.tolerance,
                xtol=1e-8,
                gtol=1e-8,
            )
            v, message = sol.x, str(sol.message)
        else:
            v, message = _levenberg_marquardt(
                solve_fun, solve_normal, v0, v_lo, v_hi, opt.max_iterations, opt.tolerance, count
            )
        if tmat is not None:
            v = tmat @ v
    except _Stop as stop:
        v, message = stop.v, "stopped"
    y = (
        forward(v)
        if message != "stopped"
        else warp_jacobian(x, zs, unpack(v), steps, weights, jacobian=False)[0]
    )
    r = (y - y_target) * pw[:, None]
    share = 1.0 - float(np.sqrt((r * r).sum())) / total
    return FitResult(unpack(v), y, share, count[0], message)


class FitStopped(Exception):
    """The progress callback asked to stop."""


def _levenberg_marquardt(fun, normal, v0, lo, hi, budget: int, tol: float, count: list):
    """Minimise ``|fun(v)|^2`` within box bounds (projected Levenberg-Marquardt).

    ``normal(v)`` gives ``(J^T J, J^T r)`` at ``v``. ``count[0]`` is the number of warp
    evaluations so far (``fun`` and ``normal`` both add one);
    the loop stops when it reaches ``budget``, when a step lowers the cost by less than
    ``tol`` (relative) twice running, or when no damping gives a lower cost.
    """
    v = np.clip(np.asarray(v0, np.float64), lo, hi)
    r = fun(v)
    cost = float(r @ r)
    lam = 1e-3
    small = 0
    message = "budget of evaluations used"
    while count[0] + 2 <= budget:
        A, g = normal(v)
        d = np.maximum(np.diag(A), 1e-12 * max(float(np.diag(A).max()), 1e-300))
        improved = False
        while count[0] + 1 <= budget:
            try:
                step = np.linalg.solve(A + lam * np.diag(d), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            v_new = np.clip(v + step, lo, hi)
            r_new = fun(v_new)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                gain = (cost - cost_new) / max(cost, 1e-300)
                v, r, cost = v_new, r_new, cost_new
                lam = max(lam / 3.0, 1e-9)
                improved = True
                small = small + 1 if gain < tol else 0
                break
            lam *= 4.0
            if lam > 1e8:
                break
        if not improved:
            message = "no step lowers the cost"
            break
        if small >= 2:
            message = "converged"
            break
    # ``fun`` is called last at the returned point, so its cached warp is the final one.
    fun(v)
    return v, message


class _Stop(Exception):
    def __init__(self, v):
        self.v = v
