"""The N-step warp of a zone set with its exact derivatives (forward mode through the steps).

:func:`warp_jacobian` runs the warp on the points together with its derivatives with respect
to the zone parameters (:mod:`app.deform.fit.zones`), on the sparse set of (point, zone) pairs
that can interact (:func:`interacting_pairs`): a point that starts farther than
``R + margin`` from every centre a zone takes never enters that zone. The warp it computes is
the one of :func:`app.deform.warp.warp` (tested against it), so a fit is exact for playback,
drag of points by the moving zones included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from app.deform._arrays import unique
from app.deform.falloff import slope_of_t, weight_and_slope, weight_of_t
from app.deform.fit.zones import (
    ANGLE,
    OFF,
    PARAM_SLOTS,
    RHO,
    T,
    ZoneSet,
    _check_params,
    _pivots,
    _rotation_matrices,
)
from app.deform.warp import check_points


@dataclass
class WarpJacobian:
    """Derivatives of warped points with respect to zone parameters, on interacting pairs.

    ``d y[pair_point[e]] / d params[pair_zone[e], k] = G[e, :, k]``; every other derivative is 0.
    """

    pair_point: np.ndarray  # (E,) int
    pair_zone: np.ndarray  # (E,) int
    G: np.ndarray  # (E, 3, 7) float
    n_points: int
    n_zones: int

    def matrix(self, columns: np.ndarray | None = None, row_weights=None) -> sparse.csr_matrix:
        """The Jacobian as a sparse ``(3 P, C)`` matrix.

        ``columns`` is a boolean ``(Z, 7)`` mask of the free parameters (flattened in C order);
        ``row_weights`` ``(P,)`` multiplies each point's three rows.
        """
        mask = (
            np.ones((self.n_zones, PARAM_SLOTS), dtype=bool)
            if columns is None
            else np.asarray(columns, dtype=bool)
        )
        col_id = np.full(mask.shape, -1, dtype=np.int64)
        col_id[mask] = np.arange(int(mask.sum()))
        ids = col_id[self.pair_zone]  # (E, 7)
        keep = ids >= 0
        e_idx, k_idx = np.nonzero(keep)
        vals = self.G[e_idx, :, k_idx]  # (nnz, 3)
        if row_weights is not None:
            vals = vals * np.asarray(row_weights)[self.pair_point[e_idx], None]
        rows = 3 * self.pair_point[e_idx, None] + np.arange(3)[None, :]
        cols = np.broadcast_to(ids[e_idx, k_idx][:, None], rows.shape)
        return sparse.csr_matrix(
            (vals.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * self.n_points, int(mask.sum()))
        )


def _centre_paths(zs: ZoneSet, params: np.ndarray, steps: int, pivots: np.ndarray) -> np.ndarray:
    """Centres at the start of each step and at the end: ``(N + 1, Z, 3)``."""
    c0 = zs.centre + params[:, OFF]
    frac = np.arange(steps + 1) / steps
    paths = c0[None] + frac[:, None, None] * params[None, :, T]
    arcs = np.flatnonzero(zs.is_arc)
    if len(arcs):
        rot = _rotation_matrices(
            np.broadcast_to(zs.axis[arcs], (steps + 1, len(arcs), 3)),
            frac[:, None] * params[None, arcs, ANGLE],
        )
        rel = c0[arcs] - pivots[arcs]
        paths[:, arcs] = pivots[arcs] + np.einsum("kzij,zj->kzi", rot, rel)
    return paths


def _matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m @ v`` for stacks ``(E, 3, 3)`` and ``(E, 3)`` (faster than einsum here)."""
    return m[:, :, 0] * v[:, 0, None] + m[:, :, 1] * v[:, 1, None] + m[:, :, 2] * v[:, 2, None]


def _vecmat(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``v^T @ m`` for stacks ``(E, 3)`` and ``(E, 3, 3)``."""
    return m[:, 0, :] * v[:, 0, None] + m[:, 1, :] * v[:, 1, None] + m[:, 2, :] * v[:, 2, None]


class _Pairs:
    """Per-pair data of one warp, gathered once for all steps.

    Pairs are reordered with the line zones' first, so that each kind is a slice. Outside its
    zone a pair has ``f = df = 0`` (and an arc rotates by exactly 0), so every formula below
    holds for all pairs without masks.
    """

    def __init__(
        self,
        zs: ZoneSet,
        params: np.ndarray,
        steps: int,
        pp: np.ndarray,
        pz: np.ndarray,
        weights,
        n_pts: int,
    ):
        order = np.argsort(zs.is_arc[pz], kind="stable")
        self.order = order
        pp, pz = pp[order], pz[order]
        self.pp, self.pz = pp, pz
        self.n_line = int((~zs.is_arc[pz]).sum())
        radius = zs.radius * np.exp(params[:, RHO])
        self.metric = (zs.shape / radius[:, None, None])[pz]
        self.w = np.ones(len(pp)) if weights is None else weights[pz, pp]
        codes = zs.falloff[pz]
        self.kinds = [(k, codes == k) for k in unique(codes)]
        self.t = params[pz, T]
        self.angle = params[pz, ANGLE]
        pivots = _pivots(zs, params)
        self.pivot = pivots[pz]
        self.axis = zs.axis[pz]
        self.basis = zs.pivot_basis[pz]
        self.paths = _centre_paths(zs, params, steps, pivots)
        self.inv_n = 1.0 / steps
        # Sums over the pairs of each point.
        self.gather = sparse.csr_matrix(
            (np.ones(len(pp)), (pp, np.arange(len(pp)))), shape=(n_pts, len(pp))
        )

    def falloff(self, s: np.ndarray, slope: bool):
        """Weighted falloff ``w f(s)`` and (with ``slope``) ``w df/ds`` of the pairs, ``(E,)``;
        the kinds' masks are gathered once, not per step (:func:`weight_and_slope`)."""
        t = np.clip(1.0 - s, 0.0, 1.0)
        f = np.empty_like(s)
        df = np.empty_like(s) if slope else None
        for code, sel in self.kinds:
            tk = t[sel]
            f[sel] = weight_of_t(code, tk)
            if df is not None:
                df[sel] = slope_of_t(code, tk)
        f *= self.w
        if df is not None:
            df *= self.w
        return f, df


def _step(y, pd: _Pairs, k: int, jacobian: bool):
    """One step on the pairs: displacements, and (with ``jacobian``) their derivatives."""
    c = pd.paths[k][pd.pz]
    q = _matvec(pd.metric, y[pd.pp] - c)
    s = np.sqrt((q * q).sum(-1))
    inside = s < 1.0
    f, df = pd.falloff(s, jacobian)
    inv_n = pd.inv_n
    nl = pd.n_line
    L, A = slice(0, nl), slice(nl, None)
    n = len(pd.pp)
    delta = np.empty((n, 3))
    delta[L] = (f[L] * inv_n)[:, None] * pd.t[L]
    if nl < n:
        z = y[pd.pp[A]] - pd.pivot[A]
        rot = _rotation_matrices(pd.axis[A], f[A] * pd.angle[A] * inv_n)
        rz = _matvec(rot, z)
        delta[A] = rz - z
    if not jacobian:
        return delta, inside, None, None
    g = _vecmat(q, pd.metric) / np.where(s > 1e-300, s, 1.0)[:, None]  # d s / d y
    g[~inside] = 0.0
    dd_dy = np.empty((n, 3, 3))
    E = np.zeros((n, 3, PARAM_SLOTS))
    frac = k * inv_n
    if nl:
        tl = pd.t[L]
        dfl = df[L] * inv_n
        dl = (dfl[:, None] * tl)[:, :, None] * g[L][:, None, :]
        dd_dy[L] = dl
        E[L, :, 0:3] = (f[L] * inv_n)[:, None, None] * np.eye(3) - frac * dl
        E[L, :, RHO] = -(dfl * s[L])[:, None] * tl
        E[L, :, 4:7] = -dl
    if nl < n:
        ga = g[A]
        h = np.cross(pd.axis[A], rz)  # d (R z) / d phi
        dfa = df[A] * pd.angle[A] * inv_n  # d phi / d s
        dd_dy[A] = rot - np.eye(3) + h[:, :, None] * (dfa[:, None] * ga)[:, None, :]
        rel = c[A] - pd.pivot[A]
        dc_da = frac * np.cross(pd.axis[A], rel)
        E[A, :, ANGLE] = h * (inv_n * f[A] - dfa * (ga * dc_da).sum(-1))[:, None]
        E[A, :, RHO] = -h * (dfa * s[A])[:, None]
        rot_k = _rotation_matrices(pd.axis[A], frac * pd.angle[A])
        # d c_k / d o = R_k (the offset is carried along the arc).
        E[A, :, 4:7] = -h[:, :, None] * (dfa[:, None] * _vecmat(ga, rot_k))[:, None, :]
        # The pivot: z = y - q moves, and c_k = q + R_k (c_0 - q) with it.
        dq = (
            np.eye(3)
            - rot
            - h[:, :, None] * (dfa[:, None] * _vecmat(ga, np.eye(3) - rot_k))[:, None, :]
        )
        E[A, :, 1] = _matvec(dq, pd.basis[A, 0])
        E[A, :, 2] = _matvec(dq, pd.basis[A, 1])
    return delta, inside, dd_dy, E


def interacting_pairs(
    points, zones: ZoneSet, params, steps: int, weights=None, guess: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the warp and find the (point, zone) pairs that interact at some step.

    At every step each point is tested against each zone's current centre with the bounding
    sphere (radius = largest semi-axis) on its current position, and only the pairs inside
    it are evaluated: exact (no pair is missed) and cheap for the few points of a fit.
    ``guess`` is accepted for compatibility and ignored.

    Returns
    -------
    y : (P, 3) float
        The warped points.
    pair_point, pair_zone : (E,) int
        The pairs that were inside at some step, sorted by point then zone.
    """
    x = check_points(points)
    params = _check_params(params, len(zones))
    n_zones = len(zones)
    if n_zones == 0 or len(x) == 0:
        return x.copy(), np.zeros(0, np.int64), np.zeros(0, np.int64)
    radius = zones.radius * np.exp(params[:, RHO])
    pivots = _pivots(zones, params)
    paths = _centre_paths(zones, params, steps, pivots)
    allowed = None if weights is None else np.asarray(weights).T > 0  # (P, Z)
    metric = zones.shape / radius[:, None, None]
    codes = zones.falloff
    t = params[:, T]
    angle = params[:, ANGLE]
    inv_n = 1.0 / steps
    r2 = (radius * (1 + 1e-12)) ** 2
    y = x.copy()
    seen = []
    for k in range(steps):
        c = paths[k]
        # |y - c|^2 < R^2, by |y|^2 - 2 y.c + |c|^2 (one small matrix product); the margin
        # covers its rounding, the exact test follows on the pairs it keeps.
        d2 = (y * y).sum(1)[:, None] - 2.0 * (y @ c.T) + (c * c).sum(1)[None]
        near = d2 < r2[None] * (1 + 1e-9) + 1e-9 * (c * c).sum(1)[None]
        if allowed is not None:
            near &= allowed
        pp, pz = np.nonzero(near)
        if not len(pp):
            continue
        q = _matvec(metric[pz], y[pp] - c[pz])
        s = np.sqrt((q * q).sum(-1))
        inside = s < 1.0
        pp, pz, s = pp[inside], pz[inside], s[inside]
        f, _ = weight_and_slope(codes[pz], s, slope=False)
        if weights is not None:
            f = f * weights[pz, pp]
        delta = (f * inv_n)[:, None] * t[pz]
        arc = zones.is_arc[pz]
        if arc.any():
            a = np.flatnonzero(arc)
            z = y[pp[a]] - pivots[pz[a]]
            rot = _rotation_matrices(zones.axis[pz[a]], f[a] * angle[pz[a]] * inv_n)
            delta[a] = _matvec(rot, z) - z
        acc = np.zeros_like(y)
        for dim in range(3):
            acc[:, dim] = np.bincount(pp, weights=delta[:, dim], minlength=len(y))
        y += acc
        seen.append(pp * n_zones + pz)
    code = unique(np.concatenate(seen)) if seen else np.zeros(0, np.int64)
    return y, code // n_zones, code % n_zones


def warp_jacobian(
    points,
    zs: ZoneSet,
    params,
    steps: int,
    weights=None,
    jacobian: bool = True,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
):
    """Warp ``points`` with the zones of ``zs`` at ``params``, and the exact derivatives.

    Parameters
    ----------
    points : (P, 3) float
        Neutral positions.
    zs : ZoneSet
    params : (Z, 7) float
        See the module docstring.
    steps : int
        The step count ``N``.
    weights : (Z, P) float in [0, 1], optional
        Restriction weight of each zone at each point (neutral), as in ``warp``.
    jacobian : bool
        Also compute the derivatives.
    pairs : (pair_point, pair_zone), optional
        The interacting pairs (:func:`interacting_pairs`) for these parameters, sorted by
        point; found by a first pass if not given.

    Returns
    -------
    y : (P, 3) float
        The warped points (equal to ``warp(points, zs.zones(params), steps, weights)``).
    jac : WarpJacobian or None
    """
    x = check_points(points)
    params = _check_params(params, len(zs))
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise ValueError(f"step count N must be an integer >= 1, got {steps!r}")
    n_pts, n_zones = len(x), len(zs)
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != (n_zones, n_pts):
            raise ValueError(f"weights must have shape ({n_zones}, {n_pts}), got {weights.shape}")
    if pairs is None:
        y_fwd, pp, pz = interacting_pairs(x, zs, params, steps, weights)
        if not jacobian:
            return y_fwd, None
    else:
        pp, pz = pairs
    y = x.copy()
    G = np.zeros((len(pp), 3, PARAM_SLOTS)) if jacobian else None
    if len(pp) == 0:
        return y, (WarpJacobian(pp, pz, G, n_pts, n_zones) if G is not None else None)
    pd = _Pairs(zs, params, steps, pp, pz, weights, n_pts)
    gather, spread = pd.gather, pd.gather.T.tocsr()
    for k in range(steps):
        delta, _, dd_dy, E = _step(y, pd, k, jacobian)
        if jacobian:
            # Propagate: G <- (I + sum_i dDelta_i/dy) G + E, per point over its pairs.
            A = spread @ (gather @ dd_dy.reshape(-1, 9))
            G = G + A.reshape(-1, 3, 3) @ G + E
        y += gather @ delta
    if G is None:
        return y, None
    G_sorted = np.empty_like(G)
    G_sorted[pd.order] = G
    return y, WarpJacobian(pp, pz, G_sorted, n_pts, n_zones)
