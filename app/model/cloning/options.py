"""The cloning solve's settings (:class:`CloneOptions`) and what "within tolerance" means."""

from __future__ import annotations

from dataclasses import dataclass

from app.deform.compression import SQUEEZE_FLOOR
from app.deform.measures import (
    is_length,
)

# What "within tolerance" means, in every report and symmetry test (not a solve setting).
LENGTH_TOLERANCE = 0.01  # proportion units (1 %)
ANGLE_TOLERANCE = 0.01  # radians


@dataclass(frozen=True)
class CloneOptions:
    """The settings of the cloning solve (:func:`clone_expression`, :class:`_Solve`).

    The defaults are the shipped solve; benchmarks and tests pass others (e.g. the ablation
    of ``benchmarks/clone_quality.py --variants``) instead of changing module state.

    Attributes
    ----------
    held_weight : float
        Weight of the measures an expression should leave about neutral.
    salient_change : float
        A reached measure changed by this many tolerances counts in full.
    scale_bounds : (float, float)
        How far the solve may scale a rule's own amount.
    tilt_bound : float
        Tan of the largest direction change the solve may make (45 degrees).
    pull_weight : float
        Pull of every parameter towards the rule's own (scale 1, no tilt).
    smooth_weight : float
        Pull of overlapping zones' scales towards each other (x overlap); the zones of one
        expression are not independent (DESIGN-DECISIONS, "Scales of many zones").
    mirror_weight : float
        Pull of a zone's scale towards the zones at its mirror image (x overlap) ...
    near_symmetric : float
        ... on expressions whose left/right proportions agree within this (tolerances).
    mirror_tie : bool
        Share one scale between mirror partners when the expression ...
    tie_within : float
        ... is symmetric within this many tolerances ...
    tie_target_within : float
        ... and so is the target.
    mirror_match : float
        A mirror partner's centre: within this share of the mean radius ...
    mirror_radius_ratio : float
        ... and radii within this ratio.
    mirror_direction : float
        Free directions this close to mirror images share their tilt.
    robust_scale : float
        Data residuals beyond this many tolerances count linearly (soft L1); 0: plain
        least squares.
    placement : {"landmark_map", "rules"}
        Where the zones go on a target (:mod:`app.model.cloning.placement`): the rules
        evaluated on the base and carried by the map from the base's landmarks to the
        target's (when the library knows them), or the rules evaluated on the target.
    map_smoothing : float
        The map's thin-plate spline smoothing (0: through every landmark).
    map_spline : bool
        ``False``: the map is the landmarks' similarity alone.
    map_within : float
        The map is used on targets whose landmarks are within this root-mean-square distance
        (in the target's iod) of the base's brought onto them by a similarity; the zones of
        a target farther from the base's shape (a cartoon, an animal) are placed by the rules.
    squeeze_floor : float
        The clone's squeeze guard (:func:`app.deform.compression.guard_compression`): no
        triangle of the result is squeezed below this share of its size in any direction, so
        that any two clones mixed at full weight do not fold; 0 turns the guard off.
    separate_sheets : bool
        Push sheets of the surface that the clone pressed through each other (the lips, the
        lids) back to touch (:func:`app.deform.contact.separate_sheets`).
    untangle : bool
        Last, where the clone still folds or crosses the surface (the lids, coplanar lips of
        a freshly cut mouth, creases at a cut's corners), draw its motion back patch by patch
        until it does not (:func:`app.deform.untangle.untangle`).
    """

    held_weight: float = 0.3
    salient_change: float = 10.0
    scale_bounds: tuple[float, float] = (0.0, 4.0)
    tilt_bound: float = 1.0
    pull_weight: float = 0.05
    smooth_weight: float = 2.0
    mirror_weight: float = 1.0
    near_symmetric: float = 5.0
    mirror_tie: bool = True
    tie_within: float = 1.0
    tie_target_within: float = 1.0
    mirror_match: float = 0.25
    mirror_radius_ratio: float = 1.5
    mirror_direction: float = 0.2
    robust_scale: float = 2.0
    placement: str = "landmark_map"
    map_smoothing: float = 1.0
    map_spline: bool = True
    map_within: float = 0.15
    squeeze_floor: float = SQUEEZE_FLOOR
    separate_sheets: bool = True
    untangle: bool = True


DEFAULT_OPTIONS = CloneOptions()


def tolerance(kind: str) -> float:
    """How close a clone must reproduce a proportion of this kind of measure."""
    return LENGTH_TOLERANCE if is_length(kind) else ANGLE_TOLERANCE
