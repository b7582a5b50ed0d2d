"""What a capture needs from the base, computed once for many examples (:class:`CaptureSetup`)."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from app.core.errors import InputError
from app.deform import fit
from app.model.capture.candidates import candidate_rules
from app.model.character import Character
from app.model.cloning import (
    DEFAULT_OPTIONS,
    NeutralValues,
    mirror_partners,
    mirrored_centres,
)
from app.model.cloning.symmetry import catalog_of
from app.model.library import Library
from app.model.rules import Restriction, ZoneRule

# The base is its own mirror image when this share of the vertices the candidates reach
# have a vertex within MIRROR_VERTEX_TOLERANCE iod of their reflection.
MIRROR_VERTEX_SHARE = 0.9
MIRROR_VERTEX_TOLERANCE = 0.01


# Arcs whose pivot the fit keeps where the candidate puts it: the whole lid turns about the
# default library's blink axis. A pivot fitted to the base's own eyeball does not carry to
# another face's (Suzanne's lids then closed round her protruding eyeballs instead of over
# them); the designed one closes every bundled character's eyes.
FIXED_PIVOTS = ("eyelid_",)


class CaptureSetup:
    """What a capture needs from the base, computed once for many examples.

    Parameters
    ----------
    base : Character
        The landmarked neutral base.
    library : Library
        Its measures are the ones proportions are recorded with.
    rules : list of ZoneRule, optional
        Candidate zones (default :func:`candidate_rules`); those whose landmarks the base
        lacks are left out.
    """

    def __init__(self, base: Character, library: Library, rules: list[ZoneRule] | None = None):
        self.base = base
        # The zones are fitted on this base, not on the one the library was recorded on:
        # they are placed by their rules here, never carried from that other base.
        self.library = replace(library, base_landmarks={})
        self.values = NeutralValues(base, self.library)
        frame = base.frame  # raises a clear error for a degenerate or incomplete frame
        self.iod = frame.scale
        rules = candidate_rules() if rules is None else list(rules)
        self.rules = [r for r in rules if not base.missing(r.landmarks_used())]
        if not self.rules:
            raise InputError(
                f"{base.name}: no candidate zone has all its landmarks placed; "
                "place at least the eye, nose and mouth landmarks"
            )
        self.skipped = [r.id for r in rules if base.missing(r.landmarks_used())]
        zones = [base.build_zone(r, self.values) for r in self.rules]
        self.zoneset = replace(
            fit.ZoneSet.from_zones(zones),
            pivot_fixed=np.array(
                [r.motion == "arc" and r.id.startswith(FIXED_PIVOTS) for r in self.rules], bool
            ),
        )
        self._restriction_cache: dict = {}
        verts = base.mesh.vertices
        # Vertices any candidate can reach (with the largest radius the fit allows).
        reach = self.zoneset.radius * np.exp(fit.FitOptions().rho_bounds[1]) * 1.2
        hits = base.mesh.kdtree.query_ball_point(self.zoneset.centre, reach)
        roi = np.zeros(len(verts), dtype=bool)
        for h in hits:
            roi[h] = True
        self.reach = roi
        self.partner = candidate_partners(base, self.rules, self.zoneset, self.values)
        self._mirror: tuple | None = None
        # Per-base work the recording of every expression needs: the measures' surface
        # polylines (cached on the character).
        for m in library.measures:
            if m.kind == "tangential" and not base.missing(m.landmarks):
                base.polyline(*m.landmarks)

    def restriction(self, res: Restriction | None) -> np.ndarray | None:
        """Weight of a restriction on every base vertex (cached)."""
        if res is None:
            return None
        key = repr(res)
        if key not in self._restriction_cache:
            verts = self.base.mesh.vertices
            self._restriction_cache[key] = self.base.restriction_weight(
                res, verts, self.values, vertex_ids=np.arange(len(verts))
            )
        return self._restriction_cache[key]

    def mirror(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The reflection of vectors in the base's symmetry plane ``(3, 3)`` and, per vertex,
        the vertex at its reflection (``-1`` where there is none within
        :data:`MIRROR_VERTEX_TOLERANCE` iod); the map is ``None`` when the base is not its
        own mirror image over the region the candidates reach (computed once)."""
        if self._mirror is None:
            from app.model.proposals import mirror_plane

            base = self.base
            try:
                plane = mirror_plane(base.mesh, base.landmarks)
                normal = plane.normal
                verts = base.mesh.vertices
                dist, near = base.mesh.kdtree.query(plane.reflect(verts))
                ok = dist <= MIRROR_VERTEX_TOLERANCE * self.iod
                vmap = np.where(ok, near, -1)
                if ok[self.reach].mean() < MIRROR_VERTEX_SHARE:
                    vmap = None
            except InputError:
                normal, vmap = base.frame.axis("x"), None
            self._mirror = (np.eye(3) - 2.0 * np.outer(normal, normal), vmap)
        return self._mirror

    def asymmetry(self, displacement: np.ndarray) -> float:
        """How far a displacement field is from its own mirror image: ``|d - M d'| / |d|``
        over the vertices that have a mirror vertex (``d'`` the displacement there);
        ``inf`` on a base that is not its own mirror image."""
        m, vmap = self.mirror()
        if vmap is None:
            return float("inf")
        ok = vmap >= 0
        d = displacement[ok]
        total = float(np.linalg.norm(d))
        if total == 0:
            return 0.0
        return float(np.linalg.norm(d - displacement[vmap[ok]] @ m.T)) / total

    def symmetry(self) -> fit.Symmetry:
        """The candidates' mirror ties (:func:`candidate_partners`)."""
        return fit.Symmetry(self.partner, self.mirror()[0])

    def weights(self, idx: np.ndarray, sample: np.ndarray) -> np.ndarray:
        """Restriction weights ``(len(idx), P)`` of candidates ``idx`` on sample vertices."""
        out = np.ones((len(idx), len(sample)))
        for i, j in enumerate(idx):
            w = self.restriction(self.rules[j].restriction)
            if w is not None:
                out[i] = w[sample]
        return out


def candidate_partners(
    base: Character, rules: list[ZoneRule], zoneset: fit.ZoneSet, values
) -> np.ndarray:
    """Per candidate, the candidate that is its mirror image on the base, itself when it
    sits on the midline (its mirrored centre within ``mirror_match`` of its radius of its
    own), ``-1`` for none: the pairing the clone uses (:func:`app.model.cloning.mirror_partners`,
    by where the zones act and how they move), so a tied capture clones tied."""
    holder = SimpleNamespace(zones=tuple(rules))
    mirrored = mirrored_centres(holder, base, values)
    pairs = mirror_partners(holder, zoneset.centre, zoneset.radius, mirrored, catalog_of(base))
    out = np.array([-1 if p is None else p for p in pairs], dtype=np.int64)
    for i in np.flatnonzero(out < 0):
        at = mirrored[i]
        if (
            np.isfinite(at).all()
            and np.linalg.norm(at - zoneset.centre[i])
            < DEFAULT_OPTIONS.mirror_match * zoneset.radius[i]
        ):
            out[i] = i
    return out


def sample_vertices(
    displacement: np.ndarray, region: np.ndarray, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A vertex sample standing for every vertex: (indices, weights).

    Half the inclusion probability is uniform over ``region`` plus the moving vertices, half
    follows the displacement magnitude; each sampled vertex is weighted by
    ``1 / sqrt(probability)`` so that the weighted sum of squares estimates the sum over all.
    """
    mag = np.linalg.norm(displacement, axis=1)
    pool = np.flatnonzero(region | (mag > 0))
    if len(pool) <= count:
        return pool, np.ones(len(pool))
    m = mag[pool]
    prob = 0.5 * count / len(pool) + (
        0.5 * count * m / m.sum() if m.sum() > 0 else 0.5 * count / len(pool)
    )
    # Cap at 1 and give the spare probability to the others (a few rounds suffice).
    for _ in range(5):
        over = prob > 1
        if not over.any():
            break
        spare = (prob[over] - 1).sum()
        prob[over] = 1
        under = ~over & (prob < 1)
        prob[under] += spare * prob[under] / prob[under].sum()
    prob = np.minimum(prob, 1.0)
    take = rng.random(len(pool)) < prob
    return pool[take], 1.0 / np.sqrt(prob[take])
