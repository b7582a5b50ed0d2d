"""What a capture gives back per example: the expression, its quality, the fitted vertices."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.model.capture.residuals import ResidualField
from app.model.rules import Expression


@dataclass(frozen=True)
class CaptureQuality:
    """Fit of one captured expression against its example, on every vertex of the base.

    Errors are divided by the base's inter-ocular distance ``|ex_r - ex_l|``; ``share`` is
    ``1 - |fit - example| / |example - neutral|`` (Frobenius norms over all vertices).
    """

    expression: str
    mean_error: float
    max_error: float
    mean_error_moving: float
    share: float
    rms_displacement: float
    moving_vertices: int
    zones: int
    seconds: float

    def to_dict(self) -> dict:
        return {
            "expression": self.expression,
            "share": self.share,
            "mean_error_iod": self.mean_error,
            "max_error_iod": self.max_error,
            "mean_error_moving_iod": self.mean_error_moving,
            "rms_displacement_iod": self.rms_displacement,
            "moving_vertices": self.moving_vertices,
            "zones": self.zones,
            "seconds": self.seconds,
        }


@dataclass
class CaptureResult:
    expression: Expression
    quality: CaptureQuality
    vertices: np.ndarray  # the captured expression (its zones) applied to the base
    refused: dict = field(default_factory=dict)  # measures refused for proportions
    timings: dict = field(default_factory=dict)  # seconds per phase
    rounds: list = field(default_factory=list)  # the fit's rounds (zones, sample share)
    residual: ResidualField | None = None  # with CaptureOptions.residual only
    symmetric: bool = False  # fitted with left and right zones tied as mirror images
