"""Initialisation of a fit: the linearised model of the zones and their greedy selection."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from app.deform.falloff import weight_and_slope
from app.deform.fit.zones import ANGLE, PARAM_SLOTS, T, ZoneSet
from app.deform.warp import check_points


def zone_fields(points, zs: ZoneSet, weights=None) -> np.ndarray:
    """Each zone's instantaneous field at the neutral points, per unit of motion.

    Returns ``(Z, P, 3, 3)``: for a line zone, column ``a`` is the displacement per unit
    translation along axis ``a`` (``f(s) I``); for an arc zone only column 0 is used, the
    displacement per radian (``f(s) u x (x - pivot)``). This is the first-order model of a
    zone's warp (exact for small motions); :func:`fit_zones` uses the true warp.
    """
    x = check_points(points)
    diff = x[None] - zs.centre[:, None]
    q = np.einsum("zij,zpj->zpi", zs.shape / zs.radius[:, None, None], diff)
    s = np.sqrt((q * q).sum(-1))
    f, _ = weight_and_slope(
        np.broadcast_to(zs.falloff[:, None], s.shape).ravel(), s.ravel(), slope=False
    )
    f = f.reshape(s.shape)
    if weights is not None:
        f = f * np.asarray(weights)
    out = np.zeros((len(zs), len(x), 3, 3))
    out[:] = f[..., None, None] * np.eye(3)
    arcs = np.flatnonzero(zs.is_arc)
    if len(arcs):
        rot_field = np.cross(zs.axis[arcs, None, :], x[None] - zs.pivot[arcs, None, :])
        out[arcs] = 0.0
        out[arcs, :, :, 0] = f[arcs, :, None] * rot_field
    return out


@dataclass
class Selection:
    """Result of :func:`select_zones`."""

    chosen: np.ndarray  # indices of the chosen candidates, in the order picked
    params: np.ndarray  # (len(chosen), 7) initial motions from the linear model
    explained: list[float]  # share of the (weighted) displacement explained after each pick


def select_zones(
    points,
    displacement,
    zs: ZoneSet,
    weights=None,
    point_weights=None,
    max_zones: int = 40,
    min_gain: float = 0.002,
    ridge: float = 1e-6,
    goal: float = 1.0,
) -> Selection:
    """Greedy group orthogonal matching pursuit over candidate zones (linearised model).

    At each round the candidate whose columns (3 for a line zone, 1 for an arc), made
    orthogonal to those already chosen, reduce the residual most is added; it stops after
    ``max_zones`` zones, when the share of the displacement explained grows by less than
    ``min_gain``, or when it reaches ``goal``. The motions are then the (lightly
    ridge-regularised) least-squares solution on the chosen zones.

    Parameters
    ----------
    points, displacement : (P, 3) float
    zs : ZoneSet
        The candidates.
    weights : (Z, P) float, optional
        Restriction weights.
    point_weights : (P,) float, optional
        Weight of each point's residual (e.g. to correct a non-uniform sample).
    """
    x = check_points(points)
    d = check_points(displacement, "displacement")
    pw = np.ones(len(x)) if point_weights is None else np.asarray(point_weights, np.float64)
    n_cand = len(zs)
    target = (d * pw[:, None]).ravel()
    total = float(target @ target)
    if total <= 0 or n_cand == 0:
        return Selection(np.zeros(0, np.int64), np.zeros((0, PARAM_SLOTS)), [])
    fields = zone_fields(x, zs, weights) * pw[None, :, None, None]  # (C, P, 3, 3)
    ncol = np.where(zs.is_arc, 1, 3)
    # Work only on the rows some candidate touches: blocks (C, rows, 3), arcs padded with 0.
    blocks = fields.reshape(n_cand, 3 * len(x), 3)
    blocks[zs.is_arc, :, 1:] = 0.0
    active = np.flatnonzero(np.any(blocks != 0, axis=(0, 2)))
    blocks = blocks[:, active]
    rhs = target[active]
    resid = rhs.copy()
    outside = float(total - resid @ resid)  # displacement no candidate can reach
    flat = blocks.transpose(1, 0, 2).reshape(len(active), 3 * n_cand)
    bt = sparse.csr_matrix(flat.T)  # (3C, rows): candidate columns, sparse
    # Each candidate's own Gram matrix, for a quick first ranking.
    gram = blocks.transpose(0, 2, 1) @ blocks
    ev, vec = np.linalg.eigh(gram)
    scale = np.maximum(ev[:, -1], 1e-300)
    good = ev > 1e-9 * scale[:, None]
    inv_ev = np.where(good, 1.0 / np.where(good, ev, 1.0), 0.0)
    basis = np.zeros((len(active), 0))  # orthonormal columns of the chosen zones
    chosen: list[int] = []
    explained: list[float] = []
    used = np.zeros(n_cand, dtype=bool)
    last = 0.0
    shortlist = 8
    while len(chosen) < max_zones:
        proj = (bt @ resid).reshape(n_cand, 3)
        coords = np.einsum("cab,ca->cb", vec, proj)
        rough = (coords**2 * inv_ev).sum(1)
        rough[used] = -1.0
        order = np.argsort(-rough)[:shortlist]
        best, best_gain = -1, 0.0
        best_q: np.ndarray | None = None
        for j in order:
            if rough[j] <= 0:
                break
            cols = blocks[j][:, : ncol[j]]
            if basis.shape[1]:
                cols = cols - basis @ (basis.T @ cols)
            u, sv, _ = np.linalg.svd(cols, full_matrices=False)
            keep = sv > 1e-6 * np.sqrt(scale[j])
            if not keep.any():
                continue
            qc = u[:, keep]
            gain = float(np.sum((qc.T @ resid) ** 2))
            if gain > best_gain:
                best, best_gain, best_q = int(j), gain, qc
        if best < 0 or best_q is None:
            break
        used[best] = True
        chosen.append(best)
        resid = resid - best_q @ (best_q.T @ resid)
        basis = np.hstack([basis, best_q])
        share = 1.0 - float(np.sqrt(max(float(resid @ resid) + outside, 0.0) / total))
        explained.append(share)
        if (share - last < min_gain and len(chosen) > 1) or share >= goal:
            break
        last = share
    params = np.zeros((len(chosen), PARAM_SLOTS))
    if chosen:
        basis = np.hstack([blocks[j][:, : ncol[j]] for j in chosen])
        lhs = basis.T @ basis
        lhs += ridge * np.trace(lhs) / len(lhs) * np.eye(len(lhs))
        coef = np.linalg.solve(lhs, basis.T @ rhs)
        k = 0
        for i, j in enumerate(chosen):
            if zs.is_arc[j]:
                params[i, ANGLE] = coef[k]
            else:
                params[i, T] = coef[k : k + 3]
            k += ncol[j]
    return Selection(np.array(chosen, dtype=np.int64), params, explained)
