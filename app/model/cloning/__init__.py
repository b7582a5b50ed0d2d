"""Apply expressions, record their proportions on the base, clone them onto targets.

The flow of the paper (Sec. V) with the solve of DESIGN section 5:

* :func:`apply_expression` evaluates an expression's rules on a model and warps its mesh;
* :func:`record_expression` applies it to the base and stores the proportion of every library
  measure, and which measures its zones reach (:mod:`.record`);
* :func:`clone_expression` evaluates the rules on a target, solves the zone amounts (and the
  directions the rules leave free) so that the target's measures reproduce the stored
  proportions, warping only landmarks and measure polylines, then warps the mesh once and
  reports the residual of every measure (:mod:`.clone`). The zones' scales are not
  independent: overlapping zones and mirror images are pulled alike, and mirror partners share
  a scale where both the expression and the target are symmetric (:mod:`.symmetry`). The
  solve's settings are one :class:`CloneOptions` passed down (default
  :data:`DEFAULT_OPTIONS`), never module state (:mod:`.options`).

:func:`verdict` says in words whether a clone reads (:mod:`.verdicts`).

Measures are taken by :class:`NeutralValues` (a character's neutral values) and
:class:`Probe` (many warped landmark sets at once) in :mod:`.probe`.
"""

from app.model.cloning.clone import (
    CloneResult,
    MeasureResidual,
    check_surface,
    clone_expression,
    guard_squeeze,
    surface_damage,
)
from app.model.cloning.mixing import guard_mixes
from app.model.cloning.options import (
    ANGLE_TOLERANCE,
    DEFAULT_OPTIONS,
    LENGTH_TOLERANCE,
    CloneOptions,
    tolerance,
)
from app.model.cloning.placement import PLACEMENTS, landmark_map, place_zones
from app.model.cloning.probe import NeutralValues, Probe
from app.model.cloning.record import (
    RecordReport,
    apply_expression,
    base_landmarks,
    record_expression,
    record_library,
)
from app.model.cloning.symmetry import (
    asymmetry,
    is_symmetric,
    measure_mirrors,
    mirror_code,
    mirror_partners,
    mirror_ref,
    mirrored_centres,
    target_asymmetry,
)
from app.model.cloning.verdicts import Verdict, verdict

__all__ = [
    "ANGLE_TOLERANCE",
    "DEFAULT_OPTIONS",
    "LENGTH_TOLERANCE",
    "PLACEMENTS",
    "CloneOptions",
    "CloneResult",
    "MeasureResidual",
    "NeutralValues",
    "Probe",
    "RecordReport",
    "apply_expression",
    "guard_mixes",
    "asymmetry",
    "base_landmarks",
    "check_surface",
    "guard_squeeze",
    "clone_expression",
    "is_symmetric",
    "landmark_map",
    "measure_mirrors",
    "mirror_code",
    "mirror_partners",
    "mirror_ref",
    "mirrored_centres",
    "place_zones",
    "record_expression",
    "record_library",
    "surface_damage",
    "target_asymmetry",
    "tolerance",
    "verdict",
    "Verdict",
]
