"""How a capture fits (:class:`CaptureOptions`)."""

from __future__ import annotations

from dataclasses import dataclass

from app.core.errors import InputError

# An example whose displacement differs from its own mirror image by less than this share
# (on a base that is its own mirror image) is captured symmetric (CaptureOptions.symmetry).
SYMMETRIC_WITHIN = 0.15


SYMMETRY_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class CaptureOptions:
    """How a capture fits.

    Attributes
    ----------
    steps : int
        The step count the expressions are played back with (the fit is exact for it).
    max_zones : int
        At most this many zones per expression.
    sample : int
        Vertices the fit works on (more where the example moves).
    iterations : int
        Budget of warp evaluations of the non-linear fit (all rounds).
    min_share : float
        A zone whose removal loses less than this share of the displacement is dropped.
    fit_radius, fit_centre : bool
        Let the fit adapt radii and centres (within bounds) besides the motions.
    extra_zones : bool
        Besides the candidates of :func:`candidate_rules`, offer zones centred where the fit
        leaves the most displacement (as offsets from the nearest landmark).
    coarse, polish : float
        Choose zones on this fraction of the sample, then fit all of them on the whole sample
        with this share of the budget (see :func:`app.deform.fit.fit_expression`).
    coarse_steps : int or None
        Step count while choosing zones (default: half of ``steps``, at least 2); the final
        fit, and so the expression, is always at ``steps``.
    motion_penalty : float
        Pull of the zone motions towards 0 (relative to the displacement's size): among
        overlapping zones that could cancel each other, prefer the least motion.
    residual : bool
        Also keep what the zones leave over as a per-vertex :class:`ResidualField` (off by
        default; not a rule: it lives beside the library, see :func:`save_residuals`).
    symmetry : str
        ``"auto"``: an example that is its own mirror image (within
        :data:`SYMMETRIC_WITHIN`, on a base that is one too) is captured with left and right
        zones tied as mirror images, so the expression is symmetric and its clone keeps both
        sides alike; ``"on"``: always tie; ``"off"``: fit each zone freely.
    seed : int
        Of the vertex sample (captures are reproducible).
    feature_units : bool
        Write the lengths of the mouth's and the jaw's zones in the mouth's own measures
        (:data:`FEATURE_UNITS`) instead of inter-ocular distances, so that on a character
        with a small mouth they stay as small as its mouth (:func:`in_feature_units`).
    """

    steps: int = 10
    max_zones: int = 48
    sample: int = 2000
    iterations: int = 100
    min_share: float = 0.002
    fit_radius: bool = True
    fit_centre: bool = True
    extra_zones: bool = True
    coarse: float = 0.4
    polish: float = 0.2
    coarse_steps: int | None = None
    motion_penalty: float = 0.15
    residual: bool = False
    symmetry: str = "auto"
    seed: int = 0
    feature_units: bool = True

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise InputError(f"steps must be an integer >= 1, got {self.steps!r}")
        if self.max_zones < 1:
            raise InputError(f"max_zones must be >= 1, got {self.max_zones!r}")
        if self.sample < 50:
            raise InputError(f"sample must be >= 50 vertices, got {self.sample!r}")
        if self.symmetry not in SYMMETRY_MODES:
            raise InputError(
                f"symmetry must be one of {', '.join(SYMMETRY_MODES)}, got {self.symmetry!r}"
            )
