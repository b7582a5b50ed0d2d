"""The cloning solve (DESIGN section 5): regularised non-linear least squares.

The residual function warps only the probe points (landmarks and measure polylines: tens to
hundreds of points), so each evaluation is cheap and the solve never touches the mesh.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares


@dataclass(frozen=True)
class SolveResult:
    """Solution of :func:`solve_parameters`.

    Attributes
    ----------
    x : (p,) float
        The parameters found.
    residuals : (m,) float
        The data residuals at ``x`` (without the regularisation rows).
    evaluations : int
        Residual evaluations used (Jacobian columns included).
    """

    x: np.ndarray
    residuals: np.ndarray
    evaluations: int
    success: bool
    message: str


def solve_parameters(
    residuals: Callable[[np.ndarray], np.ndarray] | None,
    x0,
    lower,
    upper,
    reg_weight: float = 0.05,
    max_evaluations: int = 200,
    batch: Callable[[np.ndarray], np.ndarray] | None = None,
    diff_step: float = 1e-6,
    prior: np.ndarray | None = None,
) -> SolveResult:
    """Minimise ``|residuals(x)|^2 + reg_weight^2 |x - x0|^2 + |prior (x - x0)|^2`` in bounds.

    Parameters
    ----------
    residuals : callable or None
        ``(p,) -> (m,)`` data residuals, already divided by their tolerance, so that 1 means
        "at the tolerance". May be ``None`` when ``batch`` is given.
    x0 : (p,) float
        The initial parameters, also the regularisation target (the rules' own amounts).
    lower, upper : (p,) float
        Bounds.
    reg_weight : float
        Weight of the pull towards ``x0``; small, so it only decides what the data leave open.
    batch : callable, optional
        ``(B, p) -> (B, m)``: residuals of many parameter vectors in one call. When given,
        the forward-difference Jacobian is one batch call instead of ``p`` calls.
    diff_step : float
        Finite-difference step (absolute, parameters are of order 1).
    prior : (k, p) float, optional
        Further linear regularisation rows (e.g. ``w (x_i - x_j)``: keep two parameters
        alike), on the departure from ``x0``.
    """
    if batch is not None:
        many = batch

        def one(x):
            return many(np.asarray(x, dtype=np.float64)[None, :])[0]

        residuals = residuals if residuals is not None else one
    if residuals is None:
        raise ValueError("give residuals or batch")
    x0 = np.asarray(x0, dtype=np.float64)
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if x0.ndim != 1 or lo.shape != x0.shape or hi.shape != x0.shape:
        raise ValueError("x0, lower and upper must be 1-D arrays of one length")
    if not (np.isfinite(x0).all() and (lo <= x0).all() and (x0 <= hi).all()):
        raise ValueError("x0 must be finite and within the bounds")
    if len(x0) == 0:
        r = np.asarray(residuals(x0), dtype=np.float64)
        return SolveResult(x0, r, 1, True, "no free parameters")
    count = [0]
    reg = reg_weight * np.eye(len(x0))
    if prior is not None and len(prior):
        prior = np.asarray(prior, dtype=np.float64)
        if prior.ndim != 2 or prior.shape[1] != len(x0):
            raise ValueError("prior must have one column per parameter")
        reg = np.vstack([reg, prior])

    def fun(x):
        count[0] += 1
        r = np.asarray(residuals(x), dtype=np.float64)
        return np.concatenate([r, reg @ (x - x0)])

    jac: str | Callable = "2-point"
    if batch is not None:
        each = batch

        def batch_jac(x):
            # Step away from a bound that is closer than the step.
            h = np.where(x + diff_step > hi, -diff_step, diff_step)
            X = np.vstack([x, x + np.diag(h)])
            R = np.asarray(each(X), dtype=np.float64)
            count[0] += len(X)
            J = ((R[1:] - R[0]) / h[:, None]).T
            return np.vstack([J, reg])

        jac = batch_jac

    sol = least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lo, hi),
        method="trf",
        x_scale=1.0,
        max_nfev=max_evaluations,
        xtol=1e-5,
        ftol=1e-5,
        gtol=1e-8,
    )
    data = np.asarray(residuals(sol.x), dtype=np.float64)
    return SolveResult(sol.x, data, count[0] + 1, bool(sol.success), str(sol.message))
