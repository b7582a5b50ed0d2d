"""Whether a clone reads, in words: :func:`verdict` gives ``reads``, ``weak`` or ``broken``
and the reasons ("inner brow height (right) reaches 8 % of its change", "12 folded
triangles").

A clone is judged on what its report knows (:class:`~app.model.cloning.clone.CloneResult`):

- **broken** -- folded triangles, or triangles that pierce the surface away from the
  openings, when counted (the fields ``folded_triangles`` / ``intersecting_triangles`` /
  ``crossings_at_openings``, read with ``getattr`` so a result without them is judged on its
  measures), or the expression's **intent** missed badly: one
  of the measures it changes most (by at least ``salient_change`` tolerances on the base, the
  solve's full weight, and at least :data:`INTENT_SHARE` of its largest change) is off by
  more than :data:`BROKEN_MISS` tolerances *and* by more than half the change the base makes
  (it reaches less than half of it, or overshoots by more than half);
- **weak** -- lips or lids that press through each other where the opening's margins meet
  (crossings within ``AT_OPENING`` of an opening's line), a reached measure off by more
  than :data:`WEAK_MISS` tolerances once weighted
  as the solve weights it (its change on the base over ``salient_change``, at least
  ``held_weight``: a side effect counts 0.3, the intent 1), or a reached measure that could
  not be evaluated on the target;
- **reads** otherwise.

``docs/DESIGN-DECISIONS.md`` ("Verdicts") gives the reasons for the numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.deform.measures import is_length
from app.model.cloning.options import DEFAULT_OPTIONS, CloneOptions

#: The words, best first.
WORDS = ("reads", "weak", "broken")
#: An intent measure changes by at least this share of the expression's largest change.
INTENT_SHARE = 0.5
#: An intent measure off by more than this many tolerances (and half its change): broken.
BROKEN_MISS = 5.0
#: A reached measure off by more than this many weighted tolerances: weak.
WEAK_MISS = 5.0
#: At most this many measure reasons are listed (then "and N more").
MOST_REASONS = 4


@dataclass(frozen=True)
class Verdict:
    """How a clone reads: ``word`` in :data:`WORDS` and why, one short phrase a reason."""

    word: str
    reasons: list[str] = field(default_factory=list)

    def text(self) -> str:
        """``"weak: brow gap 10.9x tolerance"``, or the word alone."""
        return f"{self.word}: {'; '.join(self.reasons)}" if self.reasons else self.word


def measure_words(name: str) -> str:
    """``inner_brow_height_r`` -> ``inner brow height (right)``."""
    side = {"_r": " (right)", "_l": " (left)"}.get(name[-2:], "")
    return (name[:-2] if side else name).replace("_", " ") + side


def _neutral(kind: str) -> float:
    return 1.0 if is_length(kind) else 0.0


def verdict(result, options: CloneOptions | None = None) -> Verdict:
    """The :class:`Verdict` of one clone (see the module docstring).

    Parameters
    ----------
    result : CloneResult
        Its ``residuals`` (the reached measures count) and, when present, its
        ``folded_triangles`` and ``intersecting_triangles``.
    options : CloneOptions, optional
        Where ``salient_change`` and ``held_weight`` come from (default: the shipped solve's).
    """
    opt = options or DEFAULT_OPTIONS
    broken: list[str] = []
    folded = getattr(result, "folded_triangles", None) or 0
    folds_open = min(getattr(result, "folds_at_openings", None) or 0, folded)
    crossing = getattr(result, "intersecting_triangles", None) or 0
    at_openings = min(getattr(result, "crossings_at_openings", None) or 0, crossing)
    if folded - folds_open:
        n = folded - folds_open
        broken.append(f"{n} folded triangle{'s' if n != 1 else ''}")
    if crossing - at_openings:
        n = crossing - at_openings
        broken.append(f"{n} intersecting triangle{'s' if n != 1 else ''}")
    pressed = (
        [f"{at_openings} triangles of the lips or lids pass through each other"]
        if at_openings
        else []
    ) + (
        [f"{folds_open} triangles folded at the corners of the lips or lids"] if folds_open else []
    )
    reached = [r for r in result.residuals if r.role == "reached"]
    refused = [r for r in reached if r.refused]
    rows = []
    for r in reached:
        if r.refused or not np.isfinite(r.achieved):
            continue
        change = abs(r.stored - _neutral(r.kind)) / r.tolerance
        miss = abs(r.error) / r.tolerance
        rows.append((r, change, miss))
    largest = max((c for _, c, _ in rows), default=0.0)
    missed_intent = []
    for r, change, miss in rows:
        intent = change >= opt.salient_change and change >= INTENT_SHARE * largest
        if intent and miss > BROKEN_MISS and miss > 0.5 * change:
            share = (r.achieved - _neutral(r.kind)) / (r.stored - _neutral(r.kind))
            missed_intent.append((miss, r, share))
    missed_intent.sort(key=lambda x: -x[0])
    for _, r, share in missed_intent[:MOST_REASONS]:
        broken.append(
            f"{measure_words(r.measure)} reaches {100 * share:.0f} % of its change "
            f"({abs(r.error) / r.tolerance:.1f}x tolerance)"
        )
    if len(missed_intent) > MOST_REASONS:
        broken.append(f"and {len(missed_intent) - MOST_REASONS} more of its intent")
    if broken:
        return Verdict("broken", broken + pressed)
    weak = sorted(
        (
            (miss * float(np.clip(change / opt.salient_change, opt.held_weight, 1.0)), r, miss)
            for r, change, miss in rows
        ),
        key=lambda x: -x[0],
    )
    weak = [w for w in weak if w[0] > WEAK_MISS]
    reasons = [f"{measure_words(r.measure)} {miss:.1f}x tolerance" for _, r, miss in weak]
    if len(reasons) > MOST_REASONS:
        reasons = reasons[:MOST_REASONS] + [f"and {len(weak) - MOST_REASONS} more measures"]
    reasons += [f"{measure_words(r.measure)} not measurable here" for r in refused]
    reasons = pressed + reasons
    return Verdict("weak", reasons) if reasons else Verdict("reads")
