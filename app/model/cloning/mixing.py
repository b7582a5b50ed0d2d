"""Clones made together stay unbroken when any two of them are mixed at full weight.

An engine plays morph targets by adding them: ``x + d_a + d_b``. Two clones that are each
clean can still press through each other mixed: a blink closes the upper lid onto the lower
one, and an expression that lowers the upper lid (anger, a frown) or raises the lower one
(a smile's cheeks) takes it past; two mouth shapes can together press the lips through
each other. The squeeze guard (:mod:`app.deform.compression`) keeps mixes from folding; it
cannot see crossings.

:func:`guard_mixes` checks every pair of a target's clones at full weight. Where a mix
folds or crosses the surface, the clone of the pair that moves the damaged skin *less* (the
incidental motion: the frown's lid, not the blink's) gives way: its own motion is drawn back
(:func:`app.deform.untangle.untangle` with the other's motion added to every pose it
checks; a share of it per vertex, never reversed) until the mix is clean, so that each
expression keeps its own intent; that clone is then checked alone again. Drawn back only,
the clones cannot trade damage back and forth: a changed clone is checked again against
the pairs before it, for a few rounds. The clones of one batch
(:func:`app.jobs.clone_to_target`: the command line, the application's clone and export)
are so made mixable together; a clone made alone knows of no partner.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np

from app.deform.untangle import untangle
from app.model.character import Character
from app.model.cloning.clone import CloneResult, seam_damage
from app.model.cloning.options import DEFAULT_OPTIONS

MIX_ROUNDS = 4  # passes over the pairs (a corrected clone is checked against the others)


def guard_mixes(
    clones: list[CloneResult], target: Character, rounds: int = MIX_ROUNDS
) -> list[CloneResult]:
    """The clones with every pair's full-weight mix free of folds and crossings where it can
    be made so (see the module docstring); each changed clone counts the damaged triangles
    of the mixes it was corrected for in :attr:`CloneResult.mix_drawn_back`. Clones whose
    options turn ``untangle`` off are left as they are (and not corrected for others)."""
    mesh = target.mesh
    v0 = mesh.vertices
    use = [i for i, c in enumerate(clones) if (c.options or DEFAULT_OPTIONS).untangle]
    damage = seam_damage(target)  # near the cut openings, as the clones' own draw-back
    if len(use) < 2 or damage is None:
        return list(clones)
    disp = {i: clones[i].vertices - v0 for i in use}
    counts = dict.fromkeys(use, 0)
    dirty = set(use)  # clones changed since their pairs were last checked
    for _ in range(rounds):
        changed: set[int] = set()
        for i, j in itertools.combinations(use, 2):
            if i not in dirty and j not in dirty:
                continue
            mix = v0 + disp[i] + disp[j]
            bad = damage(mix)
            if not len(bad):
                continue
            where = np.unique(mesh.faces[bad].ravel())
            # the clone that moves the damaged skin less gives way: its own motion drawn
            # back (never reversed) until the mix is clean, the other's kept
            k = i if np.linalg.norm(disp[i][where]) <= np.linalg.norm(disp[j][where]) else j
            other = disp[j] if k == i else disp[i]
            alone, _, _ = untangle(v0, v0 + disp[k], mesh.faces, _with(damage, other))
            if len(damage(alone)):
                alone, _, _ = untangle(v0, alone, mesh.faces, damage)
            disp[k] = alone - v0
            counts[k] += int(len(bad))
            changed.add(k)
        if not changed:
            break
        dirty = changed
    out = list(clones)
    for i in use:
        if counts[i]:
            out[i] = replace(
                clones[i],
                vertices=v0 + disp[i],
                mix_drawn_back=clones[i].mix_drawn_back + counts[i],
            )
    return out


def _with(damage, other: np.ndarray):
    """The damage of a pose with ``other``'s displacement added (the pair mixed)."""
    return lambda x: damage(x + other)
