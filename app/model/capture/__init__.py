"""Capture: turn example meshes (blendshapes) of the base into rule-based library expressions.

For each example (the base's neutral mesh moved by a sculpted expression, same vertex order):

1. the displacement field is sampled on the base (more samples where it moves, weighted so
   the sample stands for every vertex; :mod:`~app.model.capture.setup`);
2. candidate zones from :func:`candidate_rules` (:mod:`~app.model.capture.candidates`:
   centred on landmarks and on points derived from them: midpoints and face-frame offsets;
   lids and lips restricted to their own side of the mesh's opening; lids and jaw with arc
   motions about the eyeball centre and the jaw hinge) are evaluated on the base, with extra
   ones where the fit leaves the most (:mod:`~app.model.capture.zone_proposer`);
3. :func:`app.deform.fit.select_zones` picks a small set of them and their initial motions
   from the linearised model, and :func:`app.deform.fit.fit_zones` refines motions, radii
   and centres on the true warp at the playback step count
   (:mod:`~app.model.capture.workflow`, numpy's BLAS on one thread per worker:
   :mod:`~app.model.capture.blas`);
4. the zones become ordinary :class:`~app.model.rules.ZoneRule` s (centres as landmark points
   with offsets, radii and amounts as ``factor x iod`` or a feature's measure, directions in
   the face frame; :mod:`~app.model.capture.to_rules`) of an
   :class:`~app.model.rules.Expression`, whose proportions are recorded on the base with the
   measures of the chosen library, exactly as for a hand-written expression;
5. the expression is applied to the whole base mesh and compared with the example
   (:class:`CaptureQuality`, :mod:`~app.model.capture.results`; the openings:
   :mod:`~app.model.capture.diagnostics`).

The examples are read and checked against the base by :mod:`~app.model.capture.examples`;
what the zones leave over may be kept as a per-vertex residual
(:mod:`~app.model.capture.residuals`, off by default). How a capture fits is
:class:`CaptureOptions` (:mod:`~app.model.capture.options`).

The functions here take a progress callback ``progress(done, total, label)`` that may return
``False`` to cancel (:class:`app.core.progress.Cancelled`), so the
application can run them in a worker thread.
"""

from app.model.capture.candidates import (
    EYE_CENTRE_OFFSET,
    JAW_HINGE_OFFSET,
    LID_PIVOT_OFFSET,
    SIDES,
    candidate_rules,
    eye_centre,
    jaw_hinge,
    lower_lid,
    lower_lip,
    upper_lid,
    upper_lip,
)
from app.model.capture.diagnostics import opening_gap, opening_loop
from app.model.capture.examples import check_examples, example_origins, read_examples
from app.model.capture.options import SYMMETRIC_WITHIN, SYMMETRY_MODES, CaptureOptions
from app.model.capture.residuals import (
    RESIDUAL_FORMAT,
    STORE_FORMAT,
    CaptureResiduals,
    KeptResidual,
    ResidualField,
    Residuals,
    ResidualStore,
    frame_landmarks,
    landmarks_in_frame,
    library_residuals,
    load_residuals,
    read_residuals,
    residual_field,
    residuals_to_bytes,
    save_residuals,
    transfer_residual,
    zones_key,
)
from app.model.capture.results import CaptureQuality, CaptureResult
from app.model.capture.setup import (
    FIXED_PIVOTS,
    MIRROR_VERTEX_SHARE,
    MIRROR_VERTEX_TOLERANCE,
    CaptureSetup,
    candidate_partners,
    sample_vertices,
)
from app.model.capture.to_rules import (
    FEATURE_UNITS,
    FREE_DIRECTIONS,
    feature_unit,
    in_feature_units,
)
from app.model.capture.workflow import capture_expression, capture_library
from app.model.capture.zone_proposer import mirror_restriction

__all__ = [
    "EYE_CENTRE_OFFSET",
    "FEATURE_UNITS",
    "FIXED_PIVOTS",
    "FREE_DIRECTIONS",
    "JAW_HINGE_OFFSET",
    "LID_PIVOT_OFFSET",
    "MIRROR_VERTEX_SHARE",
    "MIRROR_VERTEX_TOLERANCE",
    "RESIDUAL_FORMAT",
    "SIDES",
    "STORE_FORMAT",
    "SYMMETRIC_WITHIN",
    "SYMMETRY_MODES",
    "CaptureOptions",
    "CaptureQuality",
    "CaptureResiduals",
    "CaptureResult",
    "CaptureSetup",
    "KeptResidual",
    "ResidualField",
    "ResidualStore",
    "Residuals",
    "candidate_partners",
    "candidate_rules",
    "capture_expression",
    "capture_library",
    "check_examples",
    "example_origins",
    "eye_centre",
    "feature_unit",
    "frame_landmarks",
    "in_feature_units",
    "jaw_hinge",
    "landmarks_in_frame",
    "library_residuals",
    "load_residuals",
    "lower_lid",
    "lower_lip",
    "mirror_restriction",
    "opening_gap",
    "opening_loop",
    "read_examples",
    "read_residuals",
    "residual_field",
    "residuals_to_bytes",
    "sample_vertices",
    "save_residuals",
    "transfer_residual",
    "upper_lid",
    "upper_lip",
    "zones_key",
]
