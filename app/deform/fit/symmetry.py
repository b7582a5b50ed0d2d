"""Left/right ties of zones: the mirror map of parameters and the tied unknowns of a fit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.deform.fit.zones import ANGLE, OFF, PARAM_SLOTS, RHO, T, ZoneSet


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


def _tie_basis(
    free: np.ndarray, partner: np.ndarray, maps: np.ndarray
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
