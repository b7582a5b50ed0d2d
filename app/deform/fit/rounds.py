"""The capture of one example: zones chosen among candidates in rounds, fitted, then pruned.

:func:`fit_expression` alternates the greedy selection of :mod:`app.deform.fit.select` (on
the linearised model) and the non-linear fit of :mod:`app.deform.fit.optimise` (on the true
warp), with optional proposals of extra candidates and left/right ties
(:mod:`app.deform.fit.symmetry`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from app.deform.fit.jacobian import warp_jacobian
from app.deform.fit.optimise import FitStopped, fit_zones
from app.deform.fit.options import FitOptions
from app.deform.fit.select import select_zones
from app.deform.fit.symmetry import Symmetry, symmetric_params
from app.deform.fit.zones import ANGLE, PARAM_SLOTS, ZoneSet
from app.deform.warp import check_points


@dataclass
class ExpressionFit:
    """Result of :func:`fit_expression`."""

    chosen: np.ndarray  # indices of the candidates used, (K,)
    params: np.ndarray  # their parameters, (K, 7)
    share: float  # on the (weighted) sample
    evaluations: int
    rounds: list = field(default_factory=list)  # per round: zones and sample share


def fit_expression(
    points,
    displacement,
    candidates: ZoneSet,
    steps: int,
    weights=None,
    point_weights=None,
    max_zones: int = 40,
    first_round: int | None = None,
    per_round: int | None = None,
    min_gain: float = 0.002,
    min_share: float = 0.002,
    evaluations: int = 60,
    target: float = 0.98,
    coarse: float = 1.0,
    polish: float = 0.0,
    coarse_steps: int | None = None,
    options: FitOptions | None = None,
    progress: Callable[[int, int], bool | None] | None = None,
    propose: Callable | None = None,
    executor=None,
    workers: int = 2,
    symmetry: Symmetry | None = None,
) -> ExpressionFit:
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
    pw_all = np.ones(len(x_all)) if point_weights is None else np.asarray(point_weights, np.float64)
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
        view = np.sort(np.random.default_rng(0).permutation(len(x_all))[: int(coarse * len(x_all))])
        scale_w = np.sqrt(len(x_all) / len(view))
        round_budget = int(evaluations * (1.0 - polish))
    else:
        view, scale_w, round_budget = np.arange(len(x_all)), 1.0, evaluations
    x, d, pw = x_all[view], d_all[view], pw_all[view] * scale_w
    target = x + d
    round_steps = (
        steps if coarse_steps is None or len(view) == len(x_all) else int(max(1, coarse_steps))
    )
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
            y, _ = warp_jacobian(
                xx, candidates.subset(idx), p0, n_steps, sub_weights(idx, full), jacobian=False
            )
            return p0, y

        def tick(k):
            if progress is not None and progress(used + k, evaluations) is False:
                return False
            return None

        res = fit_zones(
            xx,
            tt,
            candidates.subset(idx),
            n_steps,
            p0,
            sub_weights(idx, full),
            ww,
            replace(opt, max_iterations=budget),
            progress=tick,
            executor=executor,
            workers=workers,
            tie=tie_of(idx),
        )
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
        # only called with a proposer, which gave every candidate its weights above
        assert propose is not None and w_full is not None
        extra, extra_w, *rest = propose(view, target - y)
        if extra is None or not len(extra):
            return False
        if symmetry is not None:
            symmetry = symmetry.extended(
                rest[0] if rest and rest[0] is not None else np.full(len(extra), -1)
            )
        candidates = ZoneSet.concat([candidates, extra])
        w_full = np.vstack(
            [
                w_full,
                np.ones((len(extra), len(x_all)))
                if extra_w is None
                else np.asarray(extra_w, np.float64),
            ]
        )
        return True

    def pick(k):
        free_c = np.setdiff1d(np.arange(len(candidates)), chosen)
        # The linear model's share target for the residual: what takes the fit to ``good``.
        goal = 1.0 - (1.0 - good) / max(1.0 - share_of(y), 1e-12)
        return free_c, select_zones(
            x,
            target - y,
            candidates.subset(free_c),
            sub_weights(free_c),
            pw,
            max_zones=k,
            min_gain=min_gain / 2,
            goal=goal,
        )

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
            picked, start, n_own = _with_partners(
                symmetry, picked, start, chosen, max_zones - len(chosen)
            )
            if not len(picked):  # only pairs were left, and one zone of room
                break
            partner, maps = symmetry.tie(candidates, picked)
            for k in range(n_own, len(picked)):
                if partner[k] >= 0:
                    start[k] = maps[k] @ start[partner[k]]
            start = symmetric_params(start, partner, maps)
        chosen = np.concatenate([chosen, picked])
        new = _damped_start(
            x,
            target,
            candidates.subset(chosen),
            params,
            start,
            round_steps,
            sub_weights(chosen),
            pw,
        )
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
        rounds.append(
            {
                "zones": int(len(chosen)),
                "share": share_of(y, True),
                "evaluations": used,
                "polish": True,
            }
        )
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
        groups = [[j] for j in range(len(chosen))] if symmetry is None else symmetry.groups(chosen)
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
            unpruned, unpruned_share = (chosen, params, y), share_of(y, full)
            chosen, params = chosen[keep], params[keep]
            params, y = run_fit(chosen, params, max(2, min(10, evaluations - used)), full)
            if share_of(y, full) < unpruned_share - 1.5 * loss_ok:
                chosen, params, y = unpruned
                keep[:] = True
        rounds.append(
            {
                "zones": int(len(chosen)),
                "share": share_of(y, full),
                "evaluations": used,
                "pruned": int((~keep).sum()),
            }
        )
    elif full and len(chosen) == 0:
        y = x_all.copy()
    return ExpressionFit(chosen, params, share_of(y, full), used, rounds)


def _with_partners(
    symmetry: Symmetry, picked: np.ndarray, start: np.ndarray, chosen: np.ndarray, room: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """The picked candidates with their mirror partners appended (their starts 0, to be
    mirrored), pair by pair in the order picked as long as they fit in ``room`` zones; also
    how many of them were picked (the rest are partners)."""
    keep: list[int] = []
    extra: list[int] = []
    have = set(int(c) for c in chosen)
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
