"""Fitting moving influence zones to an example deformation (capture of blendshapes).

Given neutral points and where an example expression puts them, find the motions (and, within
bounds, the radii and centres) of a set of zones whose warp (:func:`app.deform.warp.warp`, the
method's operator, at the playback step count ``N``) reproduces the example.

The zones are described by :class:`ZoneSet` (their neutral geometry: centre, radius, ellipsoid
shape, falloff, line or arc motion, arc pivot and axis) and a parameter array ``(Z, 7)`` per
zone, :data:`PARAM_SLOTS`:

* ``line``: ``[tx, ty, tz, rho, ox, oy, oz]``, the translation ``t``;
* ``arc``: ``[angle, -, -, rho, ox, oy, oz]``, the total rotation (radians);

``rho`` scales the radius by ``exp(rho)`` and ``o`` shifts the centre (both 0 = the template).

:func:`warp_jacobian` runs the N-step warp on the points together with its exact derivatives
(forward mode through the steps), on the sparse set of (point, zone) pairs that can interact:
a point that starts farther than ``R + margin`` from every centre a zone takes never enters
that zone. The warp it computes is the one of :func:`app.deform.warp.warp` (tested against it),
so a fit is exact for playback, drag of points by the moving zones included.

:func:`select_zones` picks a small set of zones from many candidates with a linearised model
(each zone's field at the neutral positions) by group orthogonal matching pursuit, and gives
initial motions; :func:`fit_zones` refines them with ``scipy.optimize.least_squares`` on the
true warp. Everything here is numpy/scipy on arrays; no mesh, no files.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares

from app.deform.warp import FALLOFF_CODES, FALLOFFS, Zone, check_points, falloff_weight

PARAM_SLOTS = 7
T, RHO, OFF = slice(0, 3), 3, slice(4, 7)
ANGLE = 0


def _falloff_and_slope(codes: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Falloff ``f(s)`` and ``df/ds`` per pair (``s < 1``; both 0 beyond)."""
    t = np.clip(1.0 - s, 0.0, 1.0)
    f = np.empty_like(s)
    df = np.empty_like(s)
    for k in np.unique(codes):
        sel = codes == k
        tk = t[sel]
        name = FALLOFFS[k]
        f[sel] = falloff_weight(name, s[sel])
        if name == "linear":
            df[sel] = np.where(tk > 0, -1.0, 0.0)
        elif name == "smoothstep":
            df[sel] = -6.0 * tk * (1.0 - tk)
        else:  # wendland
            df[sel] = -20.0 * tk**3 * (1.0 - tk)
    return f, df


def _rotation_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` about unit axes ``(..., 3)`` by ``angle (...)``."""
    c = np.cos(angle)[..., None, None]
    s = np.sin(angle)[..., None, None]
    ux, uy, uz = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(ux)
    k = np.stack([np.stack([zero, -uz, uy], -1), np.stack([uz, zero, -ux], -1),
                  np.stack([-uy, ux, zero], -1)], -2)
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
    pivot_fixed: np.ndarray | None = None
    pivot_basis: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        z = len(self.centre)
        checks = {"centre": (z, 3), "radius": (z,), "shape": (z, 3, 3), "falloff": (z,),
                  "is_arc": (z,), "pivot": (z, 3), "axis": (z, 3)}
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
                raise ValueError("ZoneSet.shape must have smallest singular value 1 (the "
                                 "radius is the largest semi-axis)")
        arc = np.asarray(self.is_arc, dtype=bool)
        if arc.any():
            n = np.linalg.norm(np.asarray(self.axis)[arc], axis=1)
            if (n < 1e-12).any():
                raise ValueError("every arc zone needs a non-zero axis")
        object.__setattr__(self, "is_arc", arc)
        fixed = (np.zeros(z, dtype=bool) if self.pivot_fixed is None
                 else np.asarray(self.pivot_fixed, dtype=bool))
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
            shape=np.array([np.eye(3) if z.metric is None else z.metric * z.radius
                            for z in zones]).reshape(-1, 3, 3),
            falloff=np.array([FALLOFF_CODES[z.falloff] for z in zones], dtype=np.int64),
            is_arc=np.array([z.motion == "arc" for z in zones], dtype=bool),
            pivot=np.array([z.pivot if z.motion == "arc" else np.zeros(3)
                            for z in zones]).reshape(-1, 3),
            axis=np.array([z.axis if z.motion == "arc" else np.zeros(3)
                           for z in zones]).reshape(-1, 3),
        )

    @staticmethod
    def concat(sets: list[ZoneSet]) -> ZoneSet:
        """The zones of several sets, in order."""
        return ZoneSet(*(np.concatenate([getattr(z, f) for z in sets])
                         for f in ("centre", "radius", "shape", "falloff", "is_arc", "pivot",
                                   "axis", "pivot_fixed")))

    def subset(self, idx) -> ZoneSet:
        idx = np.asarray(idx, dtype=np.int64)
        return ZoneSet(self.centre[idx], self.radius[idx], self.shape[idx], self.falloff[idx],
                       self.is_arc[idx], self.pivot[idx], self.axis[idx], self.pivot_fixed[idx])

    def zones(self, params: np.ndarray) -> list[Zone]:
        """Ordinary :class:`~app.deform.warp.Zone` objects for parameters ``(Z, 7)``."""
        params = _check_params(params, len(self))
        pivots = _pivots(self, params)
        out = []
        for j in range(len(self)):
            p = params[j]
            r = self.radius[j] * np.exp(p[RHO])
            c = self.centre[j] + p[OFF]
            motion = (dict(motion="arc", pivot=pivots[j], axis=self.axis[j],
                           angle=float(p[ANGLE])) if self.is_arc[j]
                      else dict(translation=p[T]))
            metric = None if np.allclose(self.shape[j], np.eye(3)) else self.shape[j] / r
            out.append(Zone(center=c, radius=r, falloff=FALLOFFS[self.falloff[j]],
                            metric=metric, **motion))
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
        raise ValueError(f"zone parameters must have shape ({n_zones}, {PARAM_SLOTS}), "
                         f"got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("zone parameters are not finite")
    return p


def mirror_map(zs: ZoneSet, i: int, j: int, mirror: np.ndarray) -> np.ndarray:
    """The ``(7, 7)`` map taking zone ``i``'s parameters to those of its mirror image ``j``.

    ``mirror`` reflects vectors (``I - 2 n n^T`` for the symmetry plane's normal ``n``).
    Translations and centre offsets are reflected, the radius scale is kept; an arc's angle
    keeps its sign when ``j``'s axis is the reflection of ``i``'s turned round (a reflection
    reverses the sense of a rotation: ``M R(a, t) M = R(M a, -t)``), and its pivot shift is
    reflected into ``j``'s own pivot basis.
    """
    m = np.asarray(mirror, dtype=np.float64)
    out = np.zeros((PARAM_SLOTS, PARAM_SLOTS))
    out[RHO, RHO] = 1.0
    out[OFF, OFF] = m
    if zs.is_arc[i] != zs.is_arc[j]:
        raise ValueError("a line zone cannot mirror an arc zone")
    if zs.is_arc[i]:
        out[ANGLE, ANGLE] = -np.sign(float(zs.axis[j] @ (m @ zs.axis[i])))
        out[1:3, 1:3] = zs.pivot_basis[j] @ m @ zs.pivot_basis[i].T
    else:
        out[T, T] = m
    return out


@dataclass(frozen=True)
class Symmetry:
    """Left/right ties of a candidate set, for examples that are their own mirror image.

    ``partner[j]`` is the candidate that is ``j``'s mirror image, ``j`` itself for a zone on
    the midline (its motion must be its own mirror image), ``-1`` for none (``j`` is fitted
    freely); ``mirror`` reflects vectors. Tied zones share their parameters through
    :func:`mirror_map`, so the fit has half the unknowns and its result is symmetric.
    """

    partner: np.ndarray
    mirror: np.ndarray

    def __post_init__(self):
        p = np.asarray(self.partner, dtype=np.int64)
        n = len(p)
        if ((p < -1) | (p >= n)).any():
            raise ValueError("Symmetry.partner holds an index outside the candidates")
        paired = p >= 0
        if (p[p[paired]] != np.flatnonzero(paired)).any():
            raise ValueError("Symmetry.partner must be mutual")
        object.__setattr__(self, "partner", p)
        object.__setattr__(self, "mirror", np.asarray(self.mirror, dtype=np.float64))

    def extended(self, local_partner) -> Symmetry:
        """With ``len(local_partner)`` more candidates appended (their partners indexed
        among themselves, ``-1`` for none)."""
        lp = np.asarray(local_partner, dtype=np.int64)
        extra = np.where(lp >= 0, lp + len(self.partner), -1)
        return Symmetry(np.concatenate([self.partner, extra]), self.mirror)

    def tie(self, zs: ZoneSet, idx) -> tuple[np.ndarray, np.ndarray]:
        """``(partner, maps)`` within the subset ``idx`` of the candidates ``zs``, for
        :func:`fit_zones`: ``partner[k]`` indexes ``idx`` (``-1`` when the mirror image is not
        in the subset) and ``maps[k]`` takes the partner's parameters to ``k``'s."""
        idx = np.asarray(idx, dtype=np.int64)
        where = {int(c): k for k, c in enumerate(idx)}
        partner = np.full(len(idx), -1, dtype=np.int64)
        maps = np.broadcast_to(np.eye(PARAM_SLOTS), (len(idx), PARAM_SLOTS, PARAM_SLOTS)).copy()
        for k, c in enumerate(idx):
            q = int(self.partner[c])
            if q >= 0 and q in where:
                partner[k] = where[q]
                maps[k] = mirror_map(zs, q, int(c), self.mirror)
        return partner, maps

    def groups(self, idx) -> list[list[int]]:
        """Positions in ``idx`` grouped with their mirror partners (pairs or singles)."""
        where = {int(c): k for k, c in enumerate(idx)}
        seen, out = set(), []
        for k, c in enumerate(idx):
            if k in seen:
                continue
            g = [k]
            q = int(self.partner[c])
            if q >= 0 and q != c and q in where:
                g.append(where[q])
            seen.update(g)
            out.append(g)
        return out


def symmetric_params(params: np.ndarray, partner: np.ndarray, maps: np.ndarray) -> np.ndarray:
    """The nearest parameters that satisfy the ties ``(partner, maps)`` of :meth:`Symmetry.tie`:
    each pair gets the mean of its two (one mirrored), a midline zone its symmetric part."""
    p = np.array(params, dtype=np.float64)
    for j, i in enumerate(partner):
        if i < 0:
            continue
        if i == j:
            p[j] = 0.5 * (p[j] + maps[j] @ p[j])
        elif i < j:
            # maps[i] takes j to i, maps[j] takes i to j (a mirror is its own inverse)
            p[i] = 0.5 * (p[i] + maps[i] @ p[j])
            p[j] = maps[j] @ p[i]
    return p


def _tie_basis(free: np.ndarray, partner: np.ndarray, maps: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """``T (n_free, n_tied)`` with ``v = T u`` for the free parameters ``v`` of tied zones,
    and per column of ``T`` the free parameter it stands for (for its bounds)."""
    n_zones, n_free = free.shape[0], int(free.sum())
    col = np.full(free.shape, -1, dtype=np.int64)
    col[free] = np.arange(n_free)
    columns, rep = [], []
    for z in range(n_zones):
        slots = np.flatnonzero(free[z])
        p = int(partner[z])
        if p >= 0 and p < z:
            continue  # carried by its partner's columns
        if p == z:  # midline: the +1 eigenvectors of its own mirror map
            m = maps[z][np.ix_(slots, slots)]
            ev, vec = np.linalg.eigh(0.5 * (m + m.T))
            for k in np.flatnonzero(ev > 0.5):
                c = np.zeros(n_free)
                c[col[z, slots]] = vec[:, k]
                columns.append(c)
                rep.append(col[z, slots[int(np.argmax(np.abs(vec[:, k])))]])
            continue
        for s in slots:
            c = np.zeros(n_free)
            c[col[z, s]] = 1.0
            if p > z:
                ps = np.flatnonzero(free[p])
                c[col[p, ps]] = maps[p][ps, s]
            columns.append(c)
            rep.append(col[z, s])
    t = np.array(columns).T.reshape(n_free, len(columns))
    return t, np.array(rep, dtype=np.int64)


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
        mask = (np.ones((self.n_zones, PARAM_SLOTS), dtype=bool) if columns is None
                else np.asarray(columns, dtype=bool))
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
        return sparse.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())),
                                 shape=(3 * self.n_points, int(mask.sum())))


def _centre_paths(zs: ZoneSet, params: np.ndarray, steps: int, pivots: np.ndarray
                  ) -> np.ndarray:
    """Centres at the start of each step and at the end: ``(N + 1, Z, 3)``."""
    c0 = zs.centre + params[:, OFF]
    frac = np.arange(steps + 1) / steps
    paths = c0[None] + frac[:, None, None] * params[None, :, T]
    arcs = np.flatnonzero(zs.is_arc)
    if len(arcs):
        rot = _rotation_matrices(np.broadcast_to(zs.axis[arcs], (steps + 1, len(arcs), 3)),
                                 frac[:, None] * params[None, arcs, ANGLE])
        rel = c0[arcs] - pivots[arcs]
        paths[:, arcs] = pivots[arcs] + np.einsum("kzij,zj->kzi", rot, rel)
    return paths


def _pivots(zs: ZoneSet, params: np.ndarray) -> np.ndarray:
    """Arc pivots moved by the parameters (slots 1, 2: along the two axes normal to the arc
    axis), ``(Z, 3)``; line zones keep theirs (unused)."""
    shift = params[:, 1, None] * zs.pivot_basis[:, 0] + params[:, 2, None] * zs.pivot_basis[:, 1]
    return zs.pivot + np.where(zs.is_arc[:, None], shift, 0.0)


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

    def __init__(self, zs: ZoneSet, params: np.ndarray, steps: int, pp: np.ndarray,
                 pz: np.ndarray, weights, n_pts: int):
        order = np.argsort(zs.is_arc[pz], kind="stable")
        self.order = order
        pp, pz = pp[order], pz[order]
        self.pp, self.pz = pp, pz
        self.n_line = int((~zs.is_arc[pz]).sum())
        radius = zs.radius * np.exp(params[:, RHO])
        self.metric = (zs.shape / radius[:, None, None])[pz]
        self.w = np.ones(len(pp)) if weights is None else weights[pz, pp]
        codes = zs.falloff[pz]
        self.kinds = [(FALLOFFS[k], codes == k) for k in np.unique(codes)]
        self.t = params[pz, T]
        self.angle = params[pz, ANGLE]
        pivots = _pivots(zs, params)
        self.pivot = pivots[pz]
        self.axis = zs.axis[pz]
        self.basis = zs.pivot_basis[pz]
        self.paths = _centre_paths(zs, params, steps, pivots)
        self.inv_n = 1.0 / steps
        # Sums over the pairs of each point.
        self.gather = sparse.csr_matrix((np.ones(len(pp)), (pp, np.arange(len(pp)))),
                                        shape=(n_pts, len(pp)))

    def falloff(self, s: np.ndarray, slope: bool):
        t = np.clip(1.0 - s, 0.0, 1.0)
        f = np.empty_like(s)
        df = np.empty_like(s) if slope else None
        for name, sel in self.kinds:
            tk = t[sel]
            if name == "linear":
                f[sel] = tk
                if slope:
                    df[sel] = np.where(tk > 0, -1.0, 0.0)
            elif name == "smoothstep":
                f[sel] = tk * tk * (3.0 - 2.0 * tk)
                if slope:
                    df[sel] = -6.0 * tk * (1.0 - tk)
            else:  # wendland
                f[sel] = tk**4 * (5.0 - 4.0 * tk)
                if slope:
                    df[sel] = -20.0 * tk**3 * (1.0 - tk)
        f *= self.w
        if slope:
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
        dq = np.eye(3) - rot - h[:, :, None] * (
            dfa[:, None] * _vecmat(ga, np.eye(3) - rot_k))[:, None, :]
        E[A, :, 1] = _matvec(dq, pd.basis[A, 0])
        E[A, :, 2] = _matvec(dq, pd.basis[A, 1])
    return delta, inside, dd_dy, E


def _path_distances(points: np.ndarray, paths: np.ndarray, is_arc: np.ndarray) -> np.ndarray:
    """Distance of each point to each zone's centre path, ``(P, Z)``.

    Line zones: to the segment from the first to the last step centre. Arc zones: to the
    nearest step centre (the zone acts only at those).
    """
    a = paths[0]
    b = paths[-1]
    ab = b - a
    ll = (ab * ab).sum(1)
    rel = points[:, None, :] - a[None]
    t = np.clip((rel * ab[None]).sum(-1) / np.where(ll > 0, ll, 1.0)[None], 0.0, 1.0)
    d = np.linalg.norm(rel - t[..., None] * ab[None], axis=-1)
    arcs = np.flatnonzero(is_arc)
    if len(arcs):
        diff = points[:, None, None, :] - paths[None, :, arcs, :]  # (P, K, A, 3)
        d[:, arcs] = np.sqrt((diff * diff).sum(-1)).min(axis=1)
    return d


def interacting_pairs(points, zones: ZoneSet, params, steps: int, weights=None,
                      guess: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        f, _ = _falloff_and_slope(codes[pz], s)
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
    code = np.unique(np.concatenate(seen)) if seen else np.zeros(0, np.int64)
    return y, code // n_zones, code % n_zones


def warp_jacobian(points, zs: ZoneSet, params, steps: int, weights=None,
                  jacobian: bool = True, pairs: tuple[np.ndarray, np.ndarray] | None = None):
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
            raise ValueError(f"weights must have shape ({n_zones}, {n_pts}), "
                             f"got {weights.shape}")
    if pairs is None:
        y_fwd, pp, pz = interacting_pairs(x, zs, params, steps, weights)
        if not jacobian:
            return y_fwd, None
    else:
        pp, pz = pairs
    y = x.copy()
    G = np.zeros((len(pp), 3, PARAM_SLOTS)) if jacobian else None
    if len(pp) == 0:
        return y, (WarpJacobian(pp, pz, G, n_pts, n_zones) if jacobian else None)
    pd = _Pairs(zs, params, steps, pp, pz, weights, n_pts)
    gather, spread = pd.gather, pd.gather.T.tocsr()
    for k in range(steps):
        delta, _, dd_dy, E = _step(y, pd, k, jacobian)
        if jacobian:
            # Propagate: G <- (I + sum_i dDelta_i/dy) G + E, per point over its pairs.
            A = spread @ (gather @ dd_dy.reshape(-1, 9))
            G = G + A.reshape(-1, 3, 3) @ G + E
        y += gather @ delta
    if jacobian:
        G_sorted = np.empty_like(G)
        G_sorted[pd.order] = G
        G = G_sorted
    return y, (WarpJacobian(pp, pz, G, n_pts, n_zones) if jacobian else None)


# ------------------------------------------------------------------------------------------
# Initialisation: the linearised model and greedy selection.
# ------------------------------------------------------------------------------------------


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
    f, _ = _falloff_and_slope(np.broadcast_to(zs.falloff[:, None], s.shape).ravel(), s.ravel())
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


def select_zones(points, displacement, zs: ZoneSet, weights=None, point_weights=None,
                 max_zones: int = 40, min_gain: float = 0.002, ridge: float = 1e-6,
                 goal: float = 1.0) -> Selection:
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
        best, best_gain, best_q = -1, 0.0, None
        for j in order:
            if rough[j] <= 0:
                break
            cols = blocks[j][:, :ncol[j]]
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
        if best < 0:
            break
        used[best] = True
        chosen.append(best)
        resid = resid - best_q @ (best_q.T @ resid)
        basis = np.hstack([basis, best_q])
        share = 1.0 - float(np.sqrt(max(resid @ resid + outside, 0.0) / total))
        explained.append(share)
        if (share - last < min_gain and len(chosen) > 1) or share >= goal:
            break
        last = share
    params = np.zeros((len(chosen), PARAM_SLOTS))
    if chosen:
        basis = np.hstack([blocks[j][:, :ncol[j]] for j in chosen])
        lhs = basis.T @ basis
        lhs += ridge * np.trace(lhs) / len(lhs) * np.eye(len(lhs))
        coef = np.linalg.solve(lhs, basis.T @ rhs)
        k = 0
        for i, j in enumerate(chosen):
            if zs.is_arc[j]:
                params[i, ANGLE] = coef[k]
            else:
                params[i, T] = coef[k:k + 3]
            k += ncol[j]
    return Selection(np.array(chosen, dtype=np.int64), params, explained)


# ------------------------------------------------------------------------------------------
# The non-linear fit.
# ------------------------------------------------------------------------------------------


@dataclass
class FitOptions:
    """Bounds and regularisation of :func:`fit_zones`.

    ``rho_bounds``: log radius scale; ``offset_bound``: largest centre shift along each axis
    as a fraction of the template radius; ``max_move``: largest translation along each axis,
    as a fraction of the template radius (a zone that moves much farther than its own size
    drags skin it never covered: unreadable and unstable); ``pivot_bound``: largest shift of
    an arc's pivot (normal to its axis) as a fraction of the centre's distance from the axis;
    ``reg``: weight
    (relative to the displacement RMS) pulling ``rho``, ``o / R`` and the pivot shift towards
    the template. ``max_iterations`` counts warp evaluations (each also gives the point of a
    Levenberg-Marquardt step, whose Jacobian it reuses the pairs of). ``solver``:
    ``"lm"`` (Levenberg-Marquardt on the normal equations, projected onto the bounds: the
    problem has a few hundred parameters and a sparse Jacobian, so a dense solve per step is
    cheap and the budget is spent on warps) or ``"least_squares"`` (scipy's trust region,
    ``trf`` with ``lsmr``).
    """

    fit_radius: bool = True
    fit_centre: bool = True
    fit_pivot: bool = True
    rho_bounds: tuple[float, float] = (np.log(0.5), np.log(2.2))
    offset_bound: float = 0.8
    pivot_bound: float = 0.5
    max_move: float = 1.0
    max_angle: float = np.pi / 2
    reg: float = 0.02
    reg_motion: float = 0.0
    max_iterations: int = 40
    tolerance: float = 1e-4
    solver: str = "lm"


@dataclass
class FitResult:
    params: np.ndarray  # (Z, 7)
    warped: np.ndarray  # (P, 3) sample points warped by the fit
    share: float  # 1 - |residual| / |displacement| on the (weighted) sample
    evaluations: int
    message: str = ""
    history: list = field(default_factory=list)


def fit_zones(points, targets, zs: ZoneSet, steps: int, params0=None, weights=None,
              point_weights=None, options: FitOptions | None = None,
              progress: Callable[[int], bool | None] | None = None,
              executor=None, workers: int = 2, tie=None) -> FitResult:
    """Refine zone parameters so that the warp of ``points`` reaches ``targets``.

    Minimises ``sum_p pw_p^2 |warp(x_p) - target_p|^2`` plus a small pull of radius scales,
    centre offsets and pivot shifts towards the template, within bounds (:class:`FitOptions`),
    with the exact sparse Jacobian of :func:`warp_jacobian` (Levenberg-Marquardt by default,
    or ``scipy.optimize.least_squares``).

    Parameters
    ----------
    points, targets : (P, 3) float
    zs : ZoneSet
    steps : int
        The playback step count: the fit is exact for that ``N``.
    params0 : (Z, 7) float, optional
        Start (e.g. from :func:`select_zones`); default all zero.
    weights : (Z, P) float, optional
        Restriction weights.
    point_weights : (P,) float, optional
    progress : callable, optional
        Called with the evaluation count; returning ``False`` stops the fit early.
    executor : concurrent.futures.Executor, optional
        To warp ``workers`` chunks of the points at once (the warp of a point does not
        depend on the others'; numpy releases the GIL in its loops).
    tie : (partner (Z,), maps (Z, 7, 7)), optional
        Mirror ties (:meth:`Symmetry.tie`): zone ``j`` with ``partner[j] = i >= 0`` has the
        parameters ``maps[j] @ params[i]`` (``i == j``: its own mirror image); the fit runs
        on the shared parameters and the start is made symmetric
        (:func:`symmetric_params`).
    """
    opt = options or FitOptions()
    x = check_points(points)
    y_target = check_points(targets, "targets")
    if y_target.shape != x.shape:
        raise ValueError("points and targets must have the same shape")
    n_zones = len(zs)
    p0 = np.zeros((n_zones, PARAM_SLOTS)) if params0 is None else _check_params(params0,
                                                                                 n_zones).copy()
    pw = np.ones(len(x)) if point_weights is None else np.asarray(point_weights, np.float64)
    disp = (y_target - x) * pw[:, None]
    total = float(np.sqrt((disp * disp).sum()))
    if n_zones == 0 or total == 0:
        y, _ = warp_jacobian(x, zs, p0, steps, weights, jacobian=False)
        return FitResult(p0, y, 0.0 if total else 1.0, 1, "nothing to fit")

    free = np.zeros((n_zones, PARAM_SLOTS), dtype=bool)
    free[~zs.is_arc, 0:3] = True
    free[zs.is_arc, ANGLE] = True
    if opt.fit_radius:
        free[:, RHO] = True
    if opt.fit_centre:
        free[:, 4:7] = True
    if opt.fit_pivot:
        free[zs.is_arc & ~zs.pivot_fixed, 1:3] = True
    rel = zs.centre - zs.pivot
    arm = np.linalg.norm(rel - (rel * zs.axis).sum(1, keepdims=True) * zs.axis, axis=1)
    arm = np.maximum(arm, zs.radius)
    lo = np.full((n_zones, PARAM_SLOTS), -np.inf)
    hi = np.full((n_zones, PARAM_SLOTS), np.inf)
    mv = (opt.max_move * zs.radius)[:, None]
    lo[~zs.is_arc, 0:3], hi[~zs.is_arc, 0:3] = -mv[~zs.is_arc], mv[~zs.is_arc]
    lo[zs.is_arc, ANGLE], hi[zs.is_arc, ANGLE] = -opt.max_angle, opt.max_angle
    lo[:, RHO], hi[:, RHO] = opt.rho_bounds
    ob = (opt.offset_bound * zs.radius)[:, None]
    lo[:, 4:7], hi[:, 4:7] = -ob, ob
    pb = (opt.pivot_bound * arm)[:, None]
    lo[zs.is_arc, 1:3], hi[zs.is_arc, 1:3] = -pb[zs.is_arc], pb[zs.is_arc]
    p0 = np.clip(p0, lo, hi)
    # Regularisation rows: rho and o / R, scaled to the residual's size.
    rms = total / np.sqrt(len(x))
    reg_scale = np.zeros((n_zones, PARAM_SLOTS))
    reg_scale[:, RHO] = opt.reg * rms
    reg_scale[:, 4:7] = (opt.reg * rms / zs.radius)[:, None]
    reg_scale[zs.is_arc, 1:3] = (opt.reg * rms / arm[zs.is_arc])[:, None]
    # A small pull of the motions towards 0: of overlapping zones that could cancel each
    # other, the least motion that reproduces the example (it also transfers better).
    reg_scale[~zs.is_arc, 0:3] = (opt.reg_motion * rms / zs.radius[~zs.is_arc])[:, None]
    reg_scale[zs.is_arc, ANGLE] = opt.reg_motion * rms
    reg_rows = np.flatnonzero(reg_scale[free] > 0)
    reg_diag = reg_scale[free][reg_rows]
    reg_matrix = sparse.csr_matrix((reg_diag, (np.arange(len(reg_rows)), reg_rows)),
                                   shape=(len(reg_rows), int(free.sum())))

    state = {"key": None}
    count = [0]
    # Points are independent under the warp: with an executor, chunks run in parallel.
    n_chunks = max(1, min(int(workers), len(x) // 200)) if executor is not None else 1
    chunks = np.array_split(np.arange(len(x)), n_chunks)

    def each(fn):
        if n_chunks == 1:
            return [fn(chunks[0])]
        return list(executor.map(fn, chunks))

    def unpack(v):
        p = p0.copy()
        p[free] = v
        return p

    def chunk_weights(idx):
        return None if weights is None else weights[:, idx]

    def forward(v):
        key = v.tobytes()
        if state["key"] != key:
            p = unpack(v)
            out = each(lambda idx: interacting_pairs(x[idx], zs, p, steps, chunk_weights(idx)))
            y = np.concatenate([o[0] for o in out])
            state.update(key=key, y=y, pairs=[(o[1], o[2]) for o in out])
            count[0] += 1
            if progress is not None and progress(count[0]) is False:
                raise _Stop(v)
        return state["y"]

    def fun(v):
        y = forward(v)
        r = ((y - y_target) * pw[:, None]).ravel()
        return np.concatenate([r, reg_diag * v[reg_rows]])

    def chunk_jacobians(v):
        forward(v)
        p = unpack(v)
        pairs = dict(zip([c[0] if len(c) else -1 for c in chunks], state["pairs"],
                         strict=True))

        def one(idx):
            _, j = warp_jacobian(x[idx], zs, p, steps, chunk_weights(idx),
                                 pairs=pairs[idx[0] if len(idx) else -1])
            return j.matrix(free, pw[idx])

        return each(one)

    def jac(v):
        return sparse.vstack(chunk_jacobians(v) + [reg_matrix], format="csr")

    def normal(v):
        """``J^T J`` (dense) and ``J^T r`` at ``v``, regularisation included."""
        y = forward(v)
        r = ((y - y_target) * pw[:, None])
        mats = chunk_jacobians(v)

        def prod(args):
            jm, idx = args
            return (jm.T @ jm).toarray(), jm.T @ r[idx].ravel()

        parts = (list(executor.map(prod, zip(mats, chunks, strict=True))) if n_chunks > 1
                 else [prod((mats[0], chunks[0]))])
        a = sum(q[0] for q in parts)
        g = sum(q[1] for q in parts)
        reg_full = np.zeros(a.shape[0])
        reg_full[reg_rows] = reg_diag
        a[np.diag_indices_from(a)] += reg_full**2
        return a, g + reg_full**2 * v

    v0, v_lo, v_hi = p0[free], lo[free], hi[free]
    solve_fun, solve_jac, solve_normal = fun, jac, normal
    tmat = None
    if tie is not None and (np.asarray(tie[0]) >= 0).any():
        p0 = np.clip(symmetric_params(p0, *tie), lo, hi)
        tmat, rep = _tie_basis(free, *tie)
        v_lo, v_hi = lo[free][rep], hi[free][rep]
        v0 = np.clip(np.linalg.lstsq(tmat, p0[free], rcond=None)[0], v_lo, v_hi)
        tsp = sparse.csr_matrix(tmat)

        def solve_fun(u):
            return fun(tmat @ u)

        def solve_jac(u):
            return jac(tmat @ u) @ tsp

        def solve_normal(u):
            a, g = normal(tmat @ u)
            return tmat.T @ a @ tmat, tmat.T @ g

    try:
        if opt.solver == "least_squares":
            sol = least_squares(solve_fun, v0, jac=solve_jac, bounds=(v_lo, v_hi),
                                method="trf", tr_solver="lsmr", tr_options={"maxiter": 30},
                                x_scale="jac", max_nfev=opt.max_iterations,
                                ftol=opt.tolerance, xtol=1e-8, gtol=1e-8)
            v, message = sol.x, str(sol.message)
        else:
            v, message = _levenberg_marquardt(solve_fun, solve_normal, v0, v_lo, v_hi,
                                              opt.max_iterations, opt.tolerance, count)
        if tmat is not None:
            v = tmat @ v
    except _Stop as stop:
        v, message = stop.v, "stopped"
    y = forward(v) if message != "stopped" else warp_jacobian(
        x, zs, unpack(v), steps, weights, jacobian=False)[0]
    r = (y - y_target) * pw[:, None]
    share = 1.0 - float(np.sqrt((r * r).sum())) / total
    return FitResult(unpack(v), y, share, count[0], message)


@dataclass
class ExpressionFit:
    """Result of :func:`fit_expression`."""

    chosen: np.ndarray  # indices of the candidates used, (K,)
    params: np.ndarray  # their parameters, (K, 7)
    share: float  # on the (weighted) sample
    evaluations: int
    rounds: list = field(default_factory=list)  # per round: zones and sample share


def fit_expression(points, displacement, candidates: ZoneSet, steps: int, weights=None,
                   point_weights=None, max_zones: int = 40, first_round: int | None = None,
                   per_round: int | None = None, min_gain: float = 0.002,
                   min_share: float = 0.002, evaluations: int = 60, target: float = 0.98,
                   coarse: float = 1.0, polish: float = 0.0, coarse_steps: int | None = None,
                   options: FitOptions | None = None,
                   progress: Callable[[int, int], bool | None] | None = None,
                   propose: Callable | None = None, executor=None,
                   workers: int = 2, symmetry: Symmetry | None = None) -> ExpressionFit:
    """Choose zones among candidates and fit them to one example, in rounds.

    Round 0 picks up to ``first_round`` zones for the displacement with the linearised model
    (:func:`select_zones`) and fits them on the true warp (:func:`fit_zones`); each further
    round picks up to ``per_round`` more for what is left over and refits all of them, until
    ``max_zones`` zones, a round that gains less than ``min_gain`` of share, a share of
    ``target`` (more zones would only make the expression harder to read), or the budget of
    warp ``evaluations``. Finally zones whose removal would lose less than ``min_share`` of
    the displacement (to first order) are dropped and the rest refitted briefly.

    With ``coarse < 1`` the rounds work on that fraction of the points (every point keeps its
    weight, scaled so the sums stay estimates of the whole), and a final fit on all points gets
    the ``polish`` share of the budget: choosing zones needs fewer points than placing them
    exactly, and a coarse evaluation costs proportionally less. ``coarse_steps`` (default
    ``steps``) is the step count of the rounds; the polish and the result are always at
    ``steps``, the playback step count.

    Parameters
    ----------
    points, displacement : (P, 3) float
        Neutral sample points and the example's displacement there.
    candidates : ZoneSet
    steps : int
        Playback step count.
    weights : (C, P) float, optional
        Restriction weights of the candidates.
    point_weights : (P,) float, optional
    progress : callable, optional
        ``progress(evaluations, budget)``; ``False`` stops (raises :class:`FitStopped`).
    propose : callable, optional
        ``propose(point_index (Q,), residual (Q, 3)) -> (ZoneSet, weights (K, P) or None)``:
        extra candidates placed where the fit so far leaves the most (e.g. centred on
        residual peaks), asked before every round after the first and appended to the pool;
        ``chosen`` indexes the pool (``candidates`` first, then the proposals in order).
    executor, workers : optional
        Passed to :func:`fit_zones` (parallel chunks of points).
    symmetry : Symmetry, optional
        For an example that is its own mirror image: a chosen zone brings its mirror partner
        along, tied zones share their parameters (:meth:`Symmetry.tie`), and pairs are
        dropped together, so the result is symmetric. ``propose`` may then return a third
        item, the partners of its proposals among themselves (``-1`` for none).
    """
    opt = options or FitOptions()
    x_all = check_points(points)
    d_all = check_points(displacement, "displacement")
    pw_all = (np.ones(len(x_all)) if point_weights is None
              else np.asarray(point_weights, np.float64))
    w_full = None if weights is None else np.asarray(weights, np.float64)
    first_round = first_round or max(1, max_zones // 2)
    per_round = per_round or max(1, max_zones // 6)
    good = target
    used = 0
    total_all = float(np.sqrt(((d_all * pw_all[:, None]) ** 2).sum()))
    if total_all == 0 or len(candidates) == 0:
        return ExpressionFit(np.zeros(0, np.int64), np.zeros((0, PARAM_SLOTS)), 1.0, 0)
    if w_full is None and propose is not None:
        w_full = np.ones((len(candidates), len(x_all)))
    coarse = float(np.clip(coarse, 0.0, 1.0))
    if coarse < 1.0 and coarse * len(x_all) >= 500:  # fewer points could not choose well
        view = np.sort(np.random.default_rng(0).permutation(len(x_all))[
            :int(coarse * len(x_all))])
        scale_w = np.sqrt(len(x_all) / len(view))
        round_budget = int(evaluations * (1.0 - polish))
    else:
        view, scale_w, round_budget = np.arange(len(x_all)), 1.0, evaluations
    x, d, pw = x_all[view], d_all[view], pw_all[view] * scale_w
    target = x + d
    round_steps = steps if coarse_steps is None or len(view) == len(x_all) else int(
        max(1, coarse_steps))
    total = float(np.sqrt(((d * pw[:, None]) ** 2).sum()))

    def sub_weights(idx, full=False):
        if w_full is None:
            return None
        return w_full[idx] if full else w_full[idx][:, view]

    def run_fit(idx, p0, budget, full=False):
        nonlocal used
        xx, tt, ww = (x_all, x_all + d_all, pw_all) if full else (x, target, pw)
        n_steps = steps if full else round_steps
        if budget < 2:
            y, _ = warp_jacobian(xx, candidates.subset(idx), p0, n_steps,
                                 sub_weights(idx, full), jacobian=False)
            return p0, y

        def tick(k):
            if progress is not None and progress(used + k, evaluations) is False:
                return False
            return None

        res = fit_zones(xx, tt, candidates.subset(idx), n_steps, p0, sub_weights(idx, full), ww,
                        replace(opt, max_iterations=budget), progress=tick,
                        executor=executor, workers=workers, tie=tie_of(idx))
        used += res.evaluations
        if res.message == "stopped":
            raise FitStopped()
        return res.params, res.warped

    def tie_of(idx):
        return None if symmetry is None else symmetry.tie(candidates, idx)

    def share_of(y, full=False):
        tt, ww, tot = (x_all + d_all, pw_all, total_all) if full else (target, pw, total)
        return 1.0 - float(np.sqrt((((y - tt) * ww[:, None]) ** 2).sum())) / tot

    chosen = np.zeros(0, np.int64)
    params = np.zeros((0, PARAM_SLOTS))
    y = x.copy()
    rounds = []
    last = 0.0

    def add_proposals():
        nonlocal candidates, w_full, symmetry
        extra, extra_w, *rest = propose(view, target - y)
        if extra is None or not len(extra):
            return False
        if symmetry is not None:
            symmetry = symmetry.extended(rest[0] if rest and rest[0] is not None
                                         else np.full(len(extra), -1))
        candidates = ZoneSet.concat([candidates, extra])
        w_full = np.vstack([w_full, np.ones((len(extra), len(x_all))) if extra_w is None
                            else np.asarray(extra_w, np.float64)])
        return True

    def pick(k):
        free_c = np.setdiff1d(np.arange(len(candidates)), chosen)
        # The linear model's share target for the residual: what takes the fit to ``good``.
        goal = 1.0 - (1.0 - good) / max(1.0 - share_of(y), 1e-12)
        return free_c, select_zones(x, target - y, candidates.subset(free_c),
                                    sub_weights(free_c), pw, max_zones=k,
                                    min_gain=min_gain / 2, goal=goal)

    while len(chosen) < max_zones and used < round_budget - 2:
        proposed = False
        if propose is not None and len(chosen):
            proposed = add_proposals()
        k = min(first_round if not len(chosen) else per_round, max_zones - len(chosen))
        free_c, sel = pick(k)
        if not len(sel.chosen) and propose is not None and not proposed and add_proposals():
            free_c, sel = pick(k)
        if not len(sel.chosen):
            break
        before = (chosen, params, y)
        picked, start = free_c[sel.chosen], sel.params
        if symmetry is not None:  # bring the mirror partners along, started mirrored
            picked, start, n_own = _with_partners(symmetry, picked, start, chosen,
                                                  max_zones - len(chosen))
            if not len(picked):  # only pairs were left, and one zone of room
                break
            partner, maps = symmetry.tie(candidates, picked)
            for k in range(n_own, len(picked)):
                if partner[k] >= 0:
                    start[k] = maps[k] @ start[partner[k]]
            start = symmetric_params(start, partner, maps)
        chosen = np.concatenate([chosen, picked])
        new = _damped_start(x, target, candidates.subset(chosen), params, start, round_steps,
                            sub_weights(chosen), pw)
        used += 2
        params = np.vstack([params, new])
        left = round_budget - used
        budget = left if len(chosen) >= max_zones else max(4, int(left * 0.55))
        params, y = run_fit(chosen, params, budget)
        share = share_of(y)
        if share < last:  # the new zones made it worse within the budget: keep the old fit
            chosen, params, y = before
            break
        rounds.append({"zones": int(len(chosen)), "share": share, "evaluations": used})
        if share - last < min_gain or share >= good:
            break
        last = share
    full = len(view) < len(x_all)
    if full and len(chosen):  # polish on every point
        params, y = run_fit(chosen, params, max(2, evaluations - used - 4), full=True)
        rounds.append({"zones": int(len(chosen)), "share": share_of(y, True),
                       "evaluations": used, "polish": True})
    xx, tt, ww = (x_all, x_all + d_all, pw_all) if full else (x, target, pw)
    # Drop the zones the others can stand in for. To first order (the Jacobian of the
    # motions), forcing zone j's motion to 0 while the others adapt costs
    # theta_j^T [(J^T J)^-1]_jj^-1 theta_j; zones are dropped cheapest first while the summed
    # estimate stays within ``min_share`` of the displacement (or what the fit has beyond the
    # ``target`` share: more zones than needed there only make it harder to read), then the
    # rest is refitted, and the drop undone if the refit loses more than that after all.
    if len(chosen) > 1:
        sub = candidates.subset(chosen)
        y, jac = warp_jacobian(xx, sub, params, steps, sub_weights(chosen, full))
        used += 1
        motion = np.zeros((len(chosen), PARAM_SLOTS), dtype=bool)
        motion[~sub.is_arc, 0:3] = True
        motion[sub.is_arc, ANGLE] = True
        jm = jac.matrix(motion, ww)  # columns: the motion slots of each zone in order
        gram = (jm.T @ jm).toarray()
        gram += 1e-9 * max(float(np.trace(gram)) / len(gram), 1e-300) * np.eye(len(gram))
        inv = np.linalg.inv(gram)
        cols = np.cumsum(np.r_[0, motion.sum(1)])
        # mirror partners are dropped together (the cost of forcing both to 0)
        groups = ([[j] for j in range(len(chosen))] if symmetry is None
                  else symmetry.groups(chosen))
        cost = np.empty(len(groups))
        for g, members in enumerate(groups):
            c = np.concatenate([np.arange(cols[j], cols[j + 1]) for j in members])
            th = np.concatenate([params[j][motion[j]] for j in members])
            cost[g] = th @ np.linalg.solve(inv[np.ix_(c, c)], th)
        tot = total_all if full else total
        now = 1.0 - share_of(y, full)
        loss_ok = max(min_share, (1.0 - now) - good)
        allowed = ((now + loss_ok) ** 2 - now**2) * tot**2
        keep = np.ones(len(chosen), dtype=bool)
        spent = 0.0
        for g in np.argsort(cost):
            if spent + cost[g] > allowed or keep.sum() <= len(groups[g]):
                break
            keep[groups[g]] = False
            spent += cost[g]
        if not keep.all():
            before = (chosen, params, y, share_of(y, full))
            chosen, params = chosen[keep], params[keep]
            params, y = run_fit(chosen, params, max(2, min(10, evaluations - used)), full)
            if share_of(y, full) < before[3] - 1.5 * loss_ok:
                chosen, params, y = before[:3]
                keep[:] = True
        rounds.append({"zones": int(len(chosen)), "share": share_of(y, full), "evaluations": used,
                       "pruned": int((~keep).sum())})
    elif full and len(chosen) == 0:
        y = x_all.copy()
    return ExpressionFit(chosen, params, share_of(y, full), used, rounds)


def _with_partners(symmetry: Symmetry, picked: np.ndarray, start: np.ndarray,
                   chosen: np.ndarray, room: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The picked candidates with their mirror partners appended (their starts 0, to be
    mirrored), pair by pair in the order picked as long as they fit in ``room`` zones; also
    how many of them were picked (the rest are partners)."""
    keep, extra, have = [], [], set(int(c) for c in chosen)
    for k, c in enumerate(picked):
        c = int(c)
        if c in have:
            continue
        q = int(symmetry.partner[c])
        group = [c] if q < 0 or q == c or q in have or q in picked[:k] else [c, q]
        if len(keep) + len(extra) + len(group) > room:
            continue
        keep.append(k)
        have.update(group)
        extra += group[1:]
    out = np.array([int(picked[k]) for k in keep] + extra, dtype=np.int64)
    pad = np.zeros((len(extra), PARAM_SLOTS))
    return out, np.vstack([start[keep], pad]), len(keep)


def _damped_start(x, target, zs: ZoneSet, params, new, steps, weights, pw) -> np.ndarray:
    """Initial motions of newly added zones: the linear model's, or half of them if that is
    better on the true warp (a large linear guess can overshoot badly)."""
    best, best_err = new, np.inf
    for scale in (1.0, 0.5):
        trial = new.copy()
        trial[:, :3] *= scale
        y, _ = warp_jacobian(x, zs, np.vstack([params, trial]), steps, weights, jacobian=False)
        err = float((((y - target) * pw[:, None]) ** 2).sum())
        if err < best_err:
            best, best_err = trial, err
    return best


class FitStopped(Exception):
    """The progress callback asked to stop."""


def _levenberg_marquardt(fun, normal, v0, lo, hi, budget: int, tol: float, count: list):
    """Minimise ``|fun(v)|^2`` within box bounds (projected Levenberg-Marquardt).

    ``normal(v)`` gives ``(J^T J, J^T r)`` at ``v``. ``count[0]`` is the number of warp
    evaluations so far (``fun`` and ``normal`` both add one);
    the loop stops when it reaches ``budget``, when a step lowers the cost by less than
    ``tol`` (relative) twice running, or when no damping gives a lower cost.
    """
    v = np.clip(np.asarray(v0, np.float64), lo, hi)
    r = fun(v)
    cost = float(r @ r)
    lam = 1e-3
    small = 0
    message = "budget of evaluations used"
    while count[0] + 2 <= budget:
        A, g = normal(v)
        d = np.maximum(np.diag(A), 1e-12 * max(float(np.diag(A).max()), 1e-300))
        improved = False
        while count[0] + 1 <= budget:
            try:
                step = np.linalg.solve(A + lam * np.diag(d), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            v_new = np.clip(v + step, lo, hi)
            r_new = fun(v_new)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                gain = (cost - cost_new) / max(cost, 1e-300)
                v, r, cost = v_new, r_new, cost_new
                lam = max(lam / 3.0, 1e-9)
                improved = True
                small = small + 1 if gain < tol else 0
                break
            lam *= 4.0
            if lam > 1e8:
                break
        if not improved:
            message = "no step lowers the cost"
            break
        if small >= 2:
            message = "converged"
            break
    # ``fun`` is called last at the returned point, so its cached warp is the final one.
    fun(v)
    return v, message


class _Stop(Exception):
    def __init__(self, v):
        self.v = v


# ------------------------------------------------------------------------------------------
# Quality measures.
# ------------------------------------------------------------------------------------------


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
        return {"mean_error": self.mean_error, "max_error": self.max_error,
                "mean_error_moving": self.mean_error_moving, "share": self.share,
                "rms_displacement": self.displacement, "moving_vertices": self.moving}


def quality(neutral, example, fitted, unit: float = 1.0, moving_threshold: float = 1e-3
            ) -> Quality:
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
    share = 1.0 - float(np.sqrt((err**2).sum())) / dn if dn > 0 else (
        1.0 if err.max() == 0 else -np.inf)
    return Quality(float(err.mean()), float(err.max()),
                   float(err[moving].mean()) if moving.any() else 0.0, share,
                   float(np.sqrt((disp[moving] ** 2).mean())) if moving.any() else 0.0,
                   int(moving.sum()))


def with_params(result: FitResult, params: np.ndarray) -> FitResult:
    return replace(result, params=params)
