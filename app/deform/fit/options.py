"""Options of the non-linear fit of zones (:func:`app.deform.fit.optimise.fit_zones`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class FitOptions:
    """Bounds and regularisation of :func:`fit_zones`.

    ``rho_bounds``: log radius scale; ``offset_bound``: largest centre shift along each axis
    as a fraction of the template radius; ``max_move``: largest translation along each axis,
    as a fraction of the template radius (a zone that moves much farther than its own size
    drags skin it never covered: unreadable and unstable); ``pivot_bound``: largest shift of
    an arc's pivot (normal to its axis) as a fraction of the centre's distance from the axis;
    ``reg``: weight
    (relative to the displacement RMS) pulling ``rho``, ``o / R`` and the pivot shift towards
    the template. ``max_iterations`` counts warp evaluations (each also gives the point of a
    Levenberg-Marquardt step, whose Jacobian it reuses the pairs of). ``solver``:
    ``"lm"`` (Levenberg-Marquardt on the normal equations, projected onto the bounds: the
    problem has a few hundred parameters and a sparse Jacobian, so a dense solve per step is
    cheap and the budget is spent on warps) or ``"least_squares"`` (scipy's trust region,
    ``trf`` with ``lsmr``).
    """

    fit_radius: bool = True
    fit_centre: bool = True
    fit_pivot: bool = True
    rho_bounds: tuple[float, float] = (np.log(0.5), np.log(2.2))
    offset_bound: float = 0.8
    pivot_bound: float = 0.5
    max_move: float = 1.0
    max_angle: float = np.pi / 2
    reg: float = 0.02
    reg_motion: float = 0.0
    max_iterations: int = 40
    tolerance: float = 1e-4
    solver: str = "lm"
