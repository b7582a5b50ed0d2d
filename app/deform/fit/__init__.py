"""Fitting moving influence zones to an example deformation (capture of blendshapes).

Given neutral points and where an example expression puts them, find the motions (and, within
bounds, the radii and centres) of a set of zones whose warp (:func:`app.deform.warp.warp`, the
method's operator, at the playback step count ``N``) reproduces the example. Everything here is
numpy/scipy on arrays; no mesh, no files.

- :mod:`~app.deform.fit.zones`: :class:`ZoneSet`, the zones' neutral geometry, and their
  parameters ``(Z, 7)`` (:data:`PARAM_SLOTS`: motion, log radius scale, centre offset);
- :mod:`~app.deform.fit.jacobian`: :func:`warp_jacobian`, the N-step warp with its exact
  derivatives on the (point, zone) pairs that interact;
- :mod:`~app.deform.fit.select`: :func:`select_zones`, a small set of zones from many
  candidates with a linearised model (each zone's field at the neutral positions) by group
  orthogonal matching pursuit, and initial motions;
- :mod:`~app.deform.fit.options` and :mod:`~app.deform.fit.optimise`: :func:`fit_zones`
  refines them on the true warp (:class:`FitOptions`: bounds, regularisation, solver);
- :mod:`~app.deform.fit.symmetry`: mirror ties of left and right zones (:class:`Symmetry`);
- :mod:`~app.deform.fit.rounds`: :func:`fit_expression`, rounds of selection and fit, then
  pruning;
- :mod:`~app.deform.fit.quality`: :func:`quality`, the error measures of a fit.
"""

from app.deform.fit.jacobian import WarpJacobian, interacting_pairs, warp_jacobian
from app.deform.fit.optimise import FitResult, FitStopped, fit_zones
from app.deform.fit.options import FitOptions
from app.deform.fit.quality import Quality, quality
from app.deform.fit.rounds import ExpressionFit, fit_expression
from app.deform.fit.select import Selection, select_zones, zone_fields
from app.deform.fit.symmetry import Symmetry, mirror_map, symmetric_params
from app.deform.fit.zones import ANGLE, OFF, PARAM_SLOTS, RHO, T, ZoneSet, params_from_zones

__all__ = [
    "ANGLE",
    "OFF",
    "PARAM_SLOTS",
    "RHO",
    "T",
    "ExpressionFit",
    "FitOptions",
    "FitResult",
    "FitStopped",
    "Quality",
    "Selection",
    "Symmetry",
    "WarpJacobian",
    "ZoneSet",
    "fit_expression",
    "fit_zones",
    "interacting_pairs",
    "mirror_map",
    "params_from_zones",
    "quality",
    "select_zones",
    "symmetric_params",
    "warp_jacobian",
    "zone_fields",
]
