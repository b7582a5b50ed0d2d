"""Extra candidate zones proposed where the fit so far leaves the most displacement."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from app.deform import fit
from app.model.capture.candidates import _rule, _side_restrictions
from app.model.capture.setup import CaptureSetup
from app.model.capture.to_rules import _round
from app.model.cloning import mirror_code, mirror_ref
from app.model.rules import PointRef, Restriction, ZoneRule


def mirror_restriction(res: Restriction | None, catalog) -> Restriction | None:
    """A restriction's mirror image (its landmarks and centre mirrored, :func:`mirror_ref`)."""
    if res is None:
        return None
    return replace(
        res,
        landmarks=tuple(mirror_code(c, catalog) for c in res.landmarks),
        centre=None if res.centre is None else mirror_ref(res.centre, catalog),
    )


class _Proposer:
    """Extra candidate zones where the fit so far leaves the most displacement.

    Each round, the sample's residual energy is smoothed over a small neighbourhood and its
    peaks (farther apart than a lip's width) become zone centres, written as an offset in the
    face frame from the nearest landmark (``extra_<code>``), with a small and a larger radius;
    a centre on one side of a lip or lid opening gets that side's restriction.
    """

    PEAKS = 6
    RADII = (0.09, 0.18)

    def __init__(
        self,
        setup: CaptureSetup,
        sample: np.ndarray,
        pw: np.ndarray,
        pool: list[ZoneRule],
        mirrored: bool = False,
    ):
        from scipy.spatial import cKDTree

        self.mirrored = mirrored
        self.setup = setup
        self.sample = sample
        self.pw = pw
        self.pool = pool
        base = setup.base
        self.x = base.mesh.vertices[sample]
        iod = setup.iod
        tree = cKDTree(self.x)
        self.near = tree.sparse_distance_matrix(tree, 0.06 * iod, output_type="coo_matrix")
        self.near = (self.near + sparse_identity(len(self.x))).tocsr()
        self.near.data[:] = 1.0
        self.tree = tree
        self.codes = list(base.landmarks)
        self.lm = np.array([base.point(c) for c in self.codes])
        self.done: list[np.ndarray] = []
        sides = []
        for res in _side_restrictions():
            if not base.missing(res.landmarks) and (
                res.centre is None or not base.missing(res.centre.landmarks)
            ):
                sides.append(res)
        self.sides = sides

    def _restriction_for(self, vertex: int) -> Restriction | None:
        for res in self.sides:
            other = replace(res, landmarks=res.landmarks[::-1])
            keep = self.setup.restriction(res)[vertex]
            if keep >= 0.999 and self.setup.restriction(other)[vertex] <= 0.01:
                return res
        return None

    def __call__(self, view: np.ndarray, residual: np.ndarray):
        setup = self.setup
        iod = setup.iod
        energy = np.zeros(len(self.x))
        energy[view] = (residual**2).sum(1) * self.pw[view] ** 2
        dens = self.near @ energy
        rules: list[ZoneRule] = []
        partner: list[int] = []
        catalog = setup.base.landmarks.catalog
        for _ in range(self.PEAKS):
            i = int(np.argmax(dens))
            if dens[i] <= 0:
                break
            c = self.x[i]
            for j in self.tree.query_ball_point(c, 0.18 * iod):
                dens[j] = 0.0
            if any(np.linalg.norm(c - p) < 0.05 * iod for p in self.done):
                continue
            self.done.append(c)
            k = int(np.argmin(np.linalg.norm(self.lm - c, axis=1)))
            code = self.codes[k]
            offset = tuple(_round(v, 4) for v in setup.base.frame.to_frame(c - self.lm[k]) / iod)
            res = self._restriction_for(int(self.sample[i]))
            ref = PointRef((code,), offset)
            mref = mirror_ref(ref, catalog) if self.mirrored else None
            mc = None if mref is None else setup.base.resolve_point(mref, setup.values)
            own = mc is not None and np.linalg.norm(mc - c) < 0.05 * iod
            for r in self.RADII:
                rules.append(_rule(f"extra_{code}", ref, r, restriction=res))
                partner.append(-1 if mc is None else len(rules) - 1 if own else len(rules))
                if mc is not None and not own:
                    rules.append(
                        _rule(
                            f"extra_{mref.landmarks[0]}",
                            mref,
                            r,
                            restriction=mirror_restriction(res, catalog),
                        )
                    )
                    partner.append(len(rules) - 2)
            if mc is not None and not own:  # its mirror image is proposed with it
                self.done.append(mc)
                for j in self.tree.query_ball_point(mc, 0.18 * iod):
                    dens[j] = 0.0
        if not rules:
            return None, None, None
        zones = [setup.base.build_zone(r, setup.values) for r in rules]
        w = np.ones((len(rules), len(self.sample)))
        for i, r in enumerate(rules):
            rw = setup.restriction(r.restriction)
            if rw is not None:
                w[i] = rw[self.sample]
        self.pool.extend(rules)
        return (
            fit.ZoneSet.from_zones(zones),
            w,
            np.array(partner, dtype=np.int64) if self.mirrored else None,
        )


def sparse_identity(n: int):
    from scipy import sparse

    return sparse.identity(n, format="coo")
