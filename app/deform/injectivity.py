"""A bound on the warp's per-step slope, and the step count that keeps every step injective.

The theorem. One step of :func:`app.deform.warp.warp` moves every point ``y -> y + d(y)``.
If ``|d(a) - d(b)| <= L |a - b|`` for all ``a, b`` with ``L < 1``, then
``|(a + d(a)) - (b + d(b))| >= (1 - L) |a - b| > 0`` for ``a != b``: the step is injective
(and its Jacobian, where it exists, has every singular value ``>= 1 - L``, so its determinant
is positive: no triangle can turn over). A composition of injective steps is injective, so
a surface warped in ``N`` such steps cannot fold or pass through itself.

The slope of one zone. Let ``s(x) = |M (x - c)|`` (``M`` the zone's metric, ``I / R`` for a
sphere; ``|grad s| <= |M|_2 = 1 / R_min``, the smallest semi-axis), and ``f(s)`` its falloff,
whose slope is at most ``f'_max`` (:data:`MAX_SLOPE`: 1 linear, 3/2 smoothstep, 135/64
Wendland). Per step:

* a line zone moves ``x`` by ``f(s(x)) v / N``, so ``L <= f'_max |v| / (R_min N)``;
* an arc rotates ``x`` by ``phi(x) = theta f(s(x)) / N`` about its axis: ``d(x) =
  (Rot(phi(x)) - I)(x - p)``, whose derivative is ``(Rot(phi) - I)`` (norm
  ``2 |sin(phi / 2)| <= |theta| / N``) plus ``(dRot/dphi (x - p)) grad(phi)^T`` (norm at most
  the distance from the axis, ``<= rho + R`` inside the zone, ``rho`` the centre's, times
  ``|theta| f'_max / (R_min N)``): ``L <= |theta| (1 + f'_max (rho + R) / R_min) / N``.

:func:`zone_slope` is ``N`` times that (independent of ``N``). Zones add: at a point, the
slope of the sum is at most the sum over the zones whose support covers the point, and those
zones' swept regions (every position of their support along the motion) meet pairwise, so
``L <= max_i sum_{j meets i} slope_j / N`` (:func:`overlaps`, from the zones' paths sampled
densely, their radii and the sampling tolerance). That is the "tight" bound; the sum over all
zones is the safe one it never exceeds.

Restriction weights. A zone's field is multiplied by a weight ``w`` in ``[0, 1]`` that each
point carries (it is evaluated once, on the neutral positions). Step ``k`` maps the current
points ``y -> y + sum_j w_j g_j(y)``, and for two points ``a``, ``b``:
``|w_j(a) g_j(ya) - w_j(b) g_j(yb)| <= w_j(a) |g_j(ya) - g_j(yb)| + |w_j(a) - w_j(b)|
|g_j(yb)|``. The first term is the slope above; in the second ``|g_j| <= travel_j / N``
(:func:`zone_travel`: ``|v|``, or ``|theta| max_s f(s) (rho + s R)`` for an arc) and
``|w_j(a) - w_j(b)| <= Lw_jk |ya - yb|``, ``Lw_jk`` the slope of the carried weight over the
positions *at the start of step k*. So step ``k``'s slope is at most ``(A + B_k) / N`` with
``A = max_i sum_{j meets i} slope_j`` and ``B_k = max_i sum_{j meets i} Lw_jk travel_j``.

``Lw_jk`` changes as the points move (the weight's band is squeezed or stretched with the
surface); a bound of it from the neutral slope alone needs the warp's worst compression,
``e^{-A}``, and is useless. On a mesh it is measured instead (:func:`plan_mesh`): the weight
is linear over each triangle, so its slope over the surface is the largest gradient over
the triangles it changes on (:func:`gradient_norms`); only those triangles' corners (the
restriction's band, a few hundred vertices) are followed through the steps, with the warp
itself (a point's path depends on its own position and weight alone). If some step exceeds
the margin, the step count is raised and the check runs again. The slope is measured over
the surface, so the bound is of the warp restricted to the surface (its differential along
the surface keeps every singular value above ``1 - L``: no triangle turns over); pairs of
points that the surface does not join (two sheets across an opening) are the case below.

What the theorem does not cover: a *hard* weight, one that jumps from 0 to 1 (a surface
restriction with no softness, a plane restriction, a ``within`` region with no ramp). The
weight's slope is infinite across the jump; the triangles across it (the seam,
``Character.restriction_seam``) are left out of ``Lw``, so the bound holds on each side of
the seam, and a point that moves and one that stays, across it, are not covered. That is
the intended case where the two sides are separate sheets of the surface: the upper and the
lower lip across the mouth opening, the two lids across the eye; a surface restriction splits
the mesh at the opening, so the sheets share no triangle and nothing in the warp ties them.
There the result can still press one sheet through the other, which only a self-intersection
test of the result can tell (:func:`app.deform.intersect.created_intersections`); where the
sheets do meet (the mouth corners), a hard seam tears by design (the rule asked for it: a
softness makes it smooth and covered).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from app.deform._arrays import unique
from app.deform.warp import Zone, warp

#: Largest ``|df/ds|`` of each falloff (:mod:`app.deform.falloff`): linear 1; smoothstep
#: ``6 t (1 - t)`` at ``t = 1/2``; Wendland ``20 t^3 (1 - t)`` at ``t = 3/4``.
MAX_SLOPE = {"linear": 1.0, "smoothstep": 1.5, "wendland": 135.0 / 64.0}

#: The per-step slope a planned warp stays below (a margin under 1).
MARGIN = 0.9
#: The most steps a plan raises to; beyond, the amounts are scaled down instead.
MAX_STEPS = 1000


def _metric_norm(zone: Zone) -> float:
    """``|M|_2``: 1 over the smallest semi-axis."""
    if zone.metric is None:
        return 1.0 / zone.radius
    return float(np.linalg.svd(zone.metric, compute_uv=False).max())


def _rho(zone: Zone) -> float:
    """An arc centre's distance from its axis."""
    assert zone.pivot is not None and zone.axis is not None
    rel = zone.center - zone.pivot
    return float(np.linalg.norm(rel - np.dot(rel, zone.axis) * zone.axis))


def zone_slope(zone: Zone) -> float:
    """``N`` times the bound of one step's slope of the zone's field (weight 1)."""
    k = MAX_SLOPE[zone.falloff] * _metric_norm(zone)
    if zone.motion == "line":
        return k * float(np.linalg.norm(zone.translation))
    return abs(zone.angle) * (1.0 + k * (_rho(zone) + zone.radius))


def zone_travel(zone: Zone) -> float:
    """``N`` times the largest displacement of one step (:meth:`Zone.travel_bound`)."""
    return zone.travel_bound()


def overlaps(zones: Sequence[Zone]) -> np.ndarray:
    """``(Z, Z)`` bool: whether the zones' swept regions may meet (diagonal True).

    Each path is sampled every quarter radius (a sample is within half that of the path); two
    zones may meet when two samples are closer than the radii plus both tolerances.
    """
    zones = list(zones)
    n = len(zones)
    if n == 0:
        return np.zeros((0, 0), dtype=bool)
    samples, owner, reach = [], [], []
    for i, z in enumerate(zones):
        spacing = 0.25 * z.radius
        if z.motion == "line":
            length = float(np.linalg.norm(z.translation))
            pts = z.path(max(1, int(np.ceil(length / spacing))))
        else:
            pts = z.path_samples(spacing)
        samples.append(pts)
        owner.append(np.full(len(pts), i))
        reach.append(z.radius + 0.5 * spacing)
    p = np.concatenate(samples)
    o = np.concatenate(owner)
    r = np.array(reach)
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    close = d <= (r[o][:, None] + r[o][None, :])
    out = np.zeros((n, n), dtype=bool)
    ii, jj = np.nonzero(close)
    out[o[ii], o[jj]] = True
    np.fill_diagonal(out, True)
    return out


@dataclass(frozen=True)
class StepPlan:
    """The step count (and amount scale) that keeps every step's slope below the margin.

    Attributes
    ----------
    steps : int
        The step count to warp with (``>=`` the one asked for).
    scale : float
        Multiplies every zone's amount and angle (1 unless ``steps`` hit the cap).
    slope : float
        The largest per-step slope bound with these steps and scale.
    hard : bool
        Some zone's weight jumps (the theorem covers each side of the jump only).
    """

    steps: int
    scale: float
    slope: float
    hard: bool = False


class SlopeModel:
    """The zones' terms of the per-step bound: ``A`` and the weights' factors."""

    def __init__(self, zones: Sequence[Zone], tight: bool = True):
        zones = list(zones)
        n = len(zones)
        self.slope = np.array([zone_slope(z) for z in zones])
        self.travel = np.array([zone_travel(z) for z in zones])
        self.meets = overlaps(zones) if tight else np.ones((n, n), dtype=bool)
        self.a = float((self.meets @ self.slope).max()) if n else 0.0

    def b(self, weight_slopes) -> float:
        """``B``: ``max_i sum_{j meets i} Lw_j travel_j`` for weight slopes ``Lw`` (Z,)."""
        if weight_slopes is None or len(self.slope) == 0:
            return 0.0
        ws = np.asarray(weight_slopes, dtype=np.float64)
        if ws.shape != self.slope.shape or (ws < 0).any() or not np.isfinite(ws).all():
            raise ValueError(f"weight slopes must be {len(self.slope)} finite numbers >= 0")
        return float((self.meets @ (ws * self.travel)).max())

    def step_slope(self, steps: int, weight_slopes=None, scale: float = 1.0) -> float:
        """One step's slope bound with these weight slopes (all terms linear in the scale)."""
        return scale * (self.a + self.b(weight_slopes)) / steps


def _enough(total: float, steps: int, margin: float, max_steps: int) -> tuple[int, float]:
    """The step count ``>= steps`` with ``total / n <= margin``, or ``max_steps`` and the
    amount scale that fits there."""
    need = max(int(steps), int(np.ceil(total / margin - 1e-12)) if total > 0 else 1)
    if need <= max_steps:
        return need, 1.0
    n = max(max_steps, int(steps))
    return n, min(1.0, margin * n / total)


def plan_steps(
    zones: Sequence[Zone],
    steps: int,
    weight_slopes=None,
    hard: bool = False,
    margin: float = MARGIN,
    max_steps: int = MAX_STEPS,
    tight: bool = True,
) -> StepPlan:
    """The smallest step count ``>= steps`` whose steps have slope ``<= margin``, for fixed
    weight slopes (e.g. points without restrictions, or the neutral slopes as a first
    guess: :func:`plan_mesh` follows them through the steps).

    When that would exceed ``max_steps``, the plan keeps ``max_steps`` and scales every
    zone's amount (and angle) down until it fits.
    """
    if not 0 < margin < 1:
        raise ValueError(f"margin must be in (0, 1), got {margin!r}")
    model = SlopeModel(zones, tight)
    total = model.a + model.b(weight_slopes)
    n, scale = _enough(total, steps, margin, max_steps)
    return StepPlan(n, scale, model.step_slope(n, weight_slopes, scale), hard)


def zones_at_step(zones: Sequence[Zone], steps: int, k: int) -> list[Zone]:
    """The zones of step ``k`` (0-based) of an ``steps``-step warp, as one-step zones."""
    out = []
    for z in zones:
        if z.motion == "line":
            out.append(
                replace(
                    z,
                    center=z.center + k * (z.translation / steps),
                    translation=z.translation / steps,
                )
            )
        else:
            centre = z.path(steps)[k]
            out.append(replace(z, center=centre, angle=z.angle / steps))
    return out


def weight_bands(faces, weights, seams=None) -> list[np.ndarray | None]:
    """Per zone, the triangles ``(k, 3)`` over which its weight changes, those touching a
    seam left out (``seams``: per zone a bool mask over the triangles, or None)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    out: list[np.ndarray | None] = []
    for j, w in enumerate(weights):
        if w is None:
            out.append(None)
            continue
        wf = w[f]
        keep = wf.max(axis=1) != wf.min(axis=1)
        if seams is not None and seams[j] is not None:
            keep &= ~seams[j]
        out.append(f[keep])
    return out


def gradient_norms(positions, values, tris) -> np.ndarray:
    """``|grad w|`` of the weight interpolated linearly over each triangle, ``(k,)``
    (``inf`` for a degenerate triangle that is not flat in ``w``)."""
    p0, p1, p2 = (positions[tris[:, k]] for k in range(3))
    e1, e2 = p1 - p0, p2 - p0
    d1 = values[tris[:, 1]] - values[tris[:, 0]]
    d2 = values[tris[:, 2]] - values[tris[:, 0]]
    g11 = np.einsum("ij,ij->i", e1, e1)
    g12 = np.einsum("ij,ij->i", e1, e2)
    g22 = np.einsum("ij,ij->i", e2, e2)
    det = g11 * g22 - g12 * g12
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (g22 * d1 - g12 * d2) / det
        b = (g11 * d2 - g12 * d1) / det
        sq = a * d1 + b * d2  # |a e1 + b e2|^2, the gradient within the plane
    flat = (d1 == 0) & (d2 == 0)
    return np.where(flat, 0.0, np.where(det > 0, np.sqrt(np.maximum(sq, 0.0)), np.inf))


def band_slopes(positions, weights, bands, point_index) -> np.ndarray:
    """Per zone, the largest ``|grad w|`` over its band's triangles at these positions."""
    out = np.zeros(len(bands))
    for j, band in enumerate(bands):
        if band is None or len(band) == 0:
            continue
        local = point_index[band]  # the band's corners as rows of ``positions``
        values = np.zeros(len(positions))
        values[local.ravel()] = weights[j][band.ravel()]
        out[j] = float(gradient_norms(positions, values, local).max())
    return out


def plan_mesh(
    vertices,
    faces,
    zones: Sequence[Zone],
    steps: int,
    weights=None,
    seams=None,
    margin: float = MARGIN,
    max_steps: int = MAX_STEPS,
    tight: bool = True,
    rounds: int = 8,
) -> StepPlan:
    """The step plan of a mesh's warp, with the weights' slopes followed through the steps.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        The mesh's triangles (the weights are linear over them).
    zones : sequence of Zone
    steps : int
        The step count asked for (the plan never lowers it).
    weights : sequence of ((n,) float or None), optional
        The restriction weights, as given to :func:`app.deform.warp.warp`.
    seams : sequence of ((m,) bool or None), optional
        Per zone, the triangles across which its weight jumps by design (left out; the plan
        is then ``hard`` if the weight changes over them).

    The first guess uses the neutral slopes; each round follows the band's points through
    the steps and measures every step's bound (the weight's gradient over each band
    triangle, in the positions at the start of the step), raising the step count (or, at
    the cap, scaling the amounts) until every step is within the margin. After ``rounds``
    rounds the last plan is returned with its slope above the margin (not certified, and
    the slope says so). A neutral triangle with no area over which a weight changes is a
    jump too (left out, and the plan is ``hard``).
    """
    zones = list(zones)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    weights = [None] * len(zones) if weights is None else list(weights)
    seams = [None] * len(zones) if seams is None else list(seams)
    model = SlopeModel(zones, tight)
    hard = False
    for j, w in enumerate(weights):
        if w is None:
            continue
        wf = w[f]
        varies = wf.max(axis=1) != wf.min(axis=1)
        flat = np.isinf(gradient_norms(v, w, f)) & varies  # no area, two weights
        if flat.any():
            seams[j] = flat if seams[j] is None else (seams[j] | flat)
        if seams[j] is not None:
            hard |= bool((varies & seams[j]).any())
    bands = weight_bands(f, weights, seams)
    used = [b for b in bands if b is not None and len(b)]
    if not used:
        return plan_steps(zones, steps, None, hard, margin, max_steps, tight)
    band_points = unique(np.concatenate(used).ravel())
    index = np.full(len(v), -1, dtype=np.int64)
    index[band_points] = np.arange(len(band_points))
    band_w = [None if w is None else np.asarray(w)[band_points] for w in weights]
    first = band_slopes(v[band_points], weights, bands, index)
    n, scale = _enough(model.a + model.b(first), steps, margin, max_steps)
    worst = np.inf
    for _ in range(rounds):
        z = scaled(zones, scale)
        y = v[band_points]
        worst = 0.0
        for k in range(n):
            worst = max(worst, model.step_slope(n, band_slopes(y, weights, bands, index), scale))
            if not np.isfinite(worst):
                break
            y = warp(y, zones_at_step(z, n, k), 1, band_w)
        if worst <= margin:
            return StepPlan(n, scale, worst, hard)
        # Each step's bound falls about as 1 / n once the band's path settles: aim there.
        grow = worst / margin * 1.05 if np.isfinite(worst) else 2.0
        if n < max_steps:
            n = min(max_steps, max(n + 1, int(np.ceil(n * grow))))
        else:
            scale /= grow
    return StepPlan(n, scale, worst, hard)  # not certified: slope > margin (reported)


def scaled(zones: Sequence[Zone], scale: float) -> list[Zone]:
    """The zones with every amount and angle multiplied by ``scale``."""
    if scale == 1.0:
        return list(zones)
    return [replace(z, translation=z.translation * scale, angle=z.angle * scale) for z in zones]
