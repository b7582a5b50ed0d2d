"""The zones a fit works on: their neutral geometry and their parameters.

The zones are described by :class:`ZoneSet` (their neutral geometry: centre, radius, ellipsoid
shape, falloff, line or arc motion, arc pivot and axis) and a parameter array ``(Z, 7)`` per
zone, :data:`PARAM_SLOTS`:

* ``line``: ``[tx, ty, tz, rho, ox, oy, oz]``, the translation ``t``;
* ``arc``: ``[angle, -, -, rho, ox, oy, oz]``, the total rotation (radians), slots 1 and 2
  shifting the pivot normal to the axis;

``rho`` scales the radius by ``exp(rho)`` and ``o`` shifts the centre (both 0 = the template).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.deform.falloff import FALLOFF_CODES, FALLOFFS
from app.deform.warp import Zone

PARAM_SLOTS = 7
T, RHO, OFF = slice(0, 3), 3, slice(4, 7)
ANGLE = 0


def _rotation_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` about unit axes ``(..., 3)`` by ``angle (...)``."""
    c = np.cos(angle)[..., None, None]
    s = np.sin(angle)[..., None, None]
    ux, uy, uz = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(ux)
    k = np.stack(
        [
            np.stack([zero, -uz, uy], -1),
            np.stack([uz, zero, -ux], -1),
            np.stack([-uy, ux, zero], -1),
        ],
        -2,
    )
    uu = axis[..., :, None] * axis[..., None, :]
    return c * np.eye(3) + s * k + (1.0 - c) * uu


@dataclass(frozen=True)
class ZoneSet:
    """Neutral geometry of ``Z`` zones, in model coordinates.

    Attributes
    ----------
    centre : (Z, 3) float
        Template centres ``c0`` (a parameter offset ``o`` is added).
    radius : (Z,) float
        Template radius (largest semi-axis); a parameter ``rho`` scales it by ``exp(rho)``.
    shape : (Z, 3, 3) float
        Unit-radius metric: the normalised distance is ``|shape @ (x - c)| / radius``. The
        identity is a sphere; an ellipsoid has rows ``axis_i / (semi_axis_i / radius)``.
    falloff : (Z,) int
        Index into :data:`app.deform.warp.FALLOFFS`.
    is_arc : (Z,) bool
    pivot, axis : (Z, 3) float
        Arc rotation axis through ``pivot`` (unit ``axis``); ignored for line zones.
    pivot_fixed : (Z,) bool, optional
        Arcs whose pivot :func:`fit_zones` keeps where the template puts it (default none).
    """

    centre: np.ndarray
    radius: np.ndarray
    shape: np.ndarray
    falloff: np.ndarray
    is_arc: np.ndarray
    pivot: np.ndarray
    axis: np.ndarray
    # None (no pivot kept) is made an array of False in __post_init__
    pivot_fixed: np.ndarray = None  # type: ignore[assignment]
    pivot_basis: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        z = len(self.centre)
        checks = {
            "centre": (z, 3),
            "radius": (z,),
            "shape": (z, 3, 3),
            "falloff": (z,),
            "is_arc": (z,),
            "pivot": (z, 3),
            "axis": (z, 3),
        }
        for name, shape in checks.items():
            arr = np.asarray(getattr(self, name))
            if arr.shape != shape:
                raise ValueError(f"ZoneSet.{name} must have shape {shape}, got {arr.shape}")
            if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                raise ValueError(f"ZoneSet.{name} is not finite")
        if (np.asarray(self.radius) <= 0).any():
            raise ValueError("ZoneSet radii must be > 0")
        if z:
            sv_min = np.linalg.svd(np.asarray(self.shape, np.float64), compute_uv=False).min(1)
            if (np.abs(sv_min - 1.0) > 1e-9).any():
                raise ValueError(
                    "ZoneSet.shape must have smallest singular value 1 (the "
                    "radius is the largest semi-axis)"
                )
        arc = np.asarray(self.is_arc, dtype=bool)
        if arc.any():
            n = np.linalg.norm(np.asarray(self.axis)[arc], axis=1)
            if (n < 1e-12).any():
                raise ValueError("every arc zone needs a non-zero axis")
        object.__setattr__(self, "is_arc", arc)
        fixed = (
            np.zeros(z, dtype=bool)
            if self.pivot_fixed is None
            else np.asarray(self.pivot_fixed, dtype=bool)
        )
        if fixed.shape != (z,):
            raise ValueError(f"ZoneSet.pivot_fixed must have shape {(z,)}, got {fixed.shape}")
        object.__setattr__(self, "pivot_fixed", fixed)
        object.__setattr__(self, "falloff", np.asarray(self.falloff, dtype=np.int64))
        ax = np.asarray(self.axis, dtype=np.float64).copy()
        nrm = np.linalg.norm(ax, axis=1)
        ax[nrm > 0] /= nrm[nrm > 0, None]
        object.__setattr__(self, "axis", ax)
        # Two unit vectors normal to each arc axis: the directions the pivot may move in.
        basis = np.zeros((z, 2, 3))
        for j in np.flatnonzero(arc):
            helper = np.eye(3)[int(np.argmin(np.abs(ax[j])))]
            e1 = np.cross(ax[j], helper)
            e1 /= np.linalg.norm(e1)
            basis[j] = e1, np.cross(ax[j], e1)
        object.__setattr__(self, "pivot_basis", basis)

    def __len__(self) -> int:
        return len(self.centre)

    @classmethod
    def from_zones(cls, zones: list[Zone]) -> ZoneSet:
        """The geometry of ordinary zones (their motions are :func:`params_from_zones`)."""
        return cls(
            centre=np.array([z.center for z in zones]).reshape(-1, 3),
            radius=np.array([z.radius for z in zones], dtype=np.float64),
            shape=np.array(
                [np.eye(3) if z.metric is None else z.metric * z.radius for z in zones]
            ).reshape(-1, 3, 3),
            falloff=np.array([FALLOFF_CODES[z.falloff] for z in zones], dtype=np.int64),
            is_arc=np.array([z.motion == "arc" for z in zones], dtype=bool),
            pivot=np.array([z.pivot if z.motion == "arc" else np.zeros(3) for z in zones]).reshape(
                -1, 3
            ),
            axis=np.array([z.axis if z.motion == "arc" else np.zeros(3) for z in zones]).reshape(
                -1, 3
            ),
        )

    @staticmethod
    def concat(sets: list[ZoneSet]) -> ZoneSet:
        """The zones of several sets, in order."""
        return ZoneSet(
            *(
                np.concatenate([getattr(z, f) for z in sets])
                for f in (
                    "centre",
                    "radius",
                    "shape",
                    "falloff",
                    "is_arc",
                    "pivot",
                    "axis",
                    "pivot_fixed",
                )
            )
        )

    def subset(self, idx) -> ZoneSet:
        idx = np.asarray(idx, dtype=np.int64)
        return ZoneSet(
            self.centre[idx],
            self.radius[idx],
            self.shape[idx],
            self.falloff[idx],
            self.is_arc[idx],
            self.pivot[idx],
            self.axis[idx],
            self.pivot_fixed[idx],
        )

    def zones(self, params: np.ndarray) -> list[Zone]:
        """Ordinary :class:`~app.deform.warp.Zone` objects for parameters ``(Z, 7)``."""
        params = _check_params(params, len(self))
        pivots = _pivots(self, params)
        out = []
        for j in range(len(self)):
            p = params[j]
            r = self.radius[j] * np.exp(p[RHO])
            c = self.centre[j] + p[OFF]
            motion = (
                dict(motion="arc", pivot=pivots[j], axis=self.axis[j], angle=float(p[ANGLE]))
                if self.is_arc[j]
                else dict(translation=p[T])
            )
            metric = None if np.allclose(self.shape[j], np.eye(3)) else self.shape[j] / r
            out.append(
                Zone(center=c, radius=r, falloff=FALLOFFS[self.falloff[j]], metric=metric, **motion)
            )
        return out


def params_from_zones(zones: list[Zone]) -> np.ndarray:
    """Parameters ``(Z, 7)`` that reproduce ordinary zones on ``ZoneSet.from_zones(zones)``."""
    p = np.zeros((len(zones), PARAM_SLOTS))
    for j, z in enumerate(zones):
        if z.motion == "arc":
            p[j, ANGLE] = z.angle
        else:
            p[j, T] = z.translation
    return p


def _check_params(params, n_zones: int) -> np.ndarray:
    p = np.asarray(params, dtype=np.float64)
    if p.shape != (n_zones, PARAM_SLOTS):
        raise ValueError(
            f"zone parameters must have shape ({n_zones}, {PARAM_SLOTS}), got {p.shape}"
        )
    if not np.isfinite(p).all():
        raise ValueError("zone parameters are not finite")
    return p


def _pivots(zs: ZoneSet, params: np.ndarray) -> np.ndarray:
    """Arc pivots moved by the parameters (slots 1, 2: along the two axes normal to the arc
    axis), ``(Z, 3)``; line zones keep theirs (unused)."""
    shift = params[:, 1, None] * zs.pivot_basis[:, 0] + params[:, 2, None] * zs.pivot_basis[:, 1]
    return zs.pivot + np.where(zs.is_arc[:, None], shift, 0.0)
