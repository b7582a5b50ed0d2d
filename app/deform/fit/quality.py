"""How well a deformation reproduces an example: the quality measures of a capture."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.deform.warp import check_points


@dataclass(frozen=True)
class Quality:
    """How well a deformation reproduces an example (all lengths in the unit given).

    ``share`` is ``1 - |fit - example| / |example - neutral|`` over all vertices (Frobenius
    norms): the share of the example's displacement the fit reproduces.
    """

    mean_error: float
    max_error: float
    mean_error_moving: float
    share: float
    displacement: float  # RMS displacement of the example over its moving vertices
    moving: int  # vertices the example moves by more than the threshold

    def to_dict(self) -> dict:
        return {
            "mean_error": self.mean_error,
            "max_error": self.max_error,
            "mean_error_moving": self.mean_error_moving,
            "share": self.share,
            "rms_displacement": self.displacement,
            "moving_vertices": self.moving,
        }


def quality(neutral, example, fitted, unit: float = 1.0, moving_threshold: float = 1e-3) -> Quality:
    """Per-vertex error of ``fitted`` against ``example``, divided by ``unit`` (e.g. the
    inter-ocular distance); "moving" vertices are those the example moves by more than
    ``moving_threshold * unit``."""
    x0 = check_points(neutral, "neutral")
    ex = check_points(example, "example")
    fi = check_points(fitted, "fitted")
    if not (x0.shape == ex.shape == fi.shape):
        raise ValueError("neutral, example and fitted must have the same shape")
    if not np.isfinite(unit) or unit <= 0:
        raise ValueError(f"unit must be a finite number > 0, got {unit!r}")
    err = np.linalg.norm(fi - ex, axis=1) / unit
    disp = np.linalg.norm(ex - x0, axis=1) / unit
    moving = disp > moving_threshold
    dn = float(np.sqrt((disp**2).sum()))
    share = (
        1.0 - float(np.sqrt((err**2).sum())) / dn
        if dn > 0
        else (1.0 if err.max() == 0 else -np.inf)
    )
    return Quality(
        float(err.mean()),
        float(err.max()),
        float(err[moving].mean()) if moving.any() else 0.0,
        share,
        float(np.sqrt((disp[moving] ** 2).mean())) if moving.any() else 0.0,
        int(moving.sum()),
    )
