"""The cloning solve (DESIGN section 5): regularised, bounded non-linear least squares."""

from __future__ import annotations

import numpy as np
import pytest

from app.deform.measures import distance, proportion
from app.deform.solve import SolveResult, solve_parameters
from app.deform.warp import Zone, warp

T = np.linspace(0.0, 2.0, 25)


def exp_model(x):
    a, b, c = x
    return a * np.exp(-b * T) + c


def residual_for(truth, tol=1e-3):
    data = exp_model(truth)
    return lambda x: (exp_model(x) - data) / tol


def test_recovers_parameters_of_a_nonlinear_problem():
    truth = np.array([2.0, 1.3, -0.5])
    res = solve_parameters(residual_for(truth), [1.0, 0.5, 0.0], [0.0, 0.0, -2.0], [5.0, 5.0, 2.0])
    assert isinstance(res, SolveResult)
    assert res.success
    assert np.allclose(res.x, truth, atol=1e-4)
    assert res.residuals.shape == T.shape  # data rows only, no regularisation rows
    assert np.abs(res.residuals).max() < 1e-2
    assert res.evaluations > 3
    assert isinstance(res.message, str)


def test_regularisation_decides_only_what_the_data_leave_open():
    truth = np.array([2.0, 1.3, -0.5])
    base = residual_for(truth)

    def residuals(x):  # x[3] is not seen by the data
        return base(x[:3])

    x0 = np.array([1.0, 0.5, 0.0, 0.7])
    res = solve_parameters(residuals, x0, [0, 0, -2, -1], [5, 5, 2, 1])
    assert abs(res.x[3] - 0.7) < 1e-9
    assert np.allclose(res.x[:3], truth, atol=1e-4)


def test_stays_at_x0_when_nothing_depends_on_the_parameters():
    x0 = np.array([0.3, -0.2])
    res = solve_parameters(lambda x: np.array([1.0, 2.0]), x0, [-1, -1], [1, 1])
    assert np.allclose(res.x, x0, atol=1e-12)
    assert np.array_equal(res.residuals, [1.0, 2.0])


def test_regularisation_pulls_an_underdetermined_problem_towards_x0():
    # Only the sum is observed: the solution is the point on x0 + x1 = 1 nearest to x0.
    x0 = np.array([0.8, 0.6])
    res = solve_parameters(lambda x: np.array([(x[0] + x[1] - 1.0) / 1e-3]), x0, [-5, -5], [5, 5])
    assert np.allclose(res.x, [0.6, 0.4], atol=1e-5)


def test_prior_rows_decide_how_the_open_part_is_shared():
    # Only x0 + 3 x1 = 8 is observed. The pull towards x0 alone puts the change mostly on x1
    # (the nearest point: 1 + 0.4, 1 + 1.2); a strong prior row 10 (x0 - x1) keeps them equal.
    def data(x):
        return np.array([(x[0] + 3 * x[1] - 8.0) / 1e-3])

    x0 = np.array([1.0, 1.0])
    free = solve_parameters(data, x0, [-5, -5], [5, 5])
    assert np.allclose(free.x, [1.4, 2.2], atol=1e-4)
    tied = solve_parameters(data, x0, [-5, -5], [5, 5], prior=np.array([[10.0, -10.0]]))
    assert np.allclose(tied.x, [2.0, 2.0], atol=1e-3)
    with pytest.raises(ValueError, match="one column per parameter"):
        solve_parameters(data, x0, [-5, -5], [5, 5], prior=np.ones((1, 3)))


def test_respects_bounds():
    truth = np.array([2.0, 1.3, -0.5])
    lo, hi = np.array([0.0, 0.0, -0.2]), np.array([1.5, 5.0, 2.0])
    res = solve_parameters(residual_for(truth), [1.0, 0.5, 0.0], lo, hi)
    assert (res.x >= lo).all() and (res.x <= hi).all()
    # The free optimum lies outside: the solution sits on the violated bounds.
    assert res.x[0] == pytest.approx(1.5, abs=1e-6)
    assert res.x[2] == pytest.approx(-0.2, abs=1e-6)
    # A parameter fixed by equal bounds stays there.
    res = solve_parameters(
        residual_for(truth), [1.0, 1.3, 0.0], [0.0, 1.3, -2.0], [5.0, 1.3 + 1e-12, 2.0]
    )
    assert abs(res.x[1] - 1.3) < 1e-9


@pytest.mark.parametrize("x0", [[6.0, 0.5, 0.0], [1.0, -0.1, 0.0], [1.0, 0.5, np.nan]])
def test_rejects_x0_outside_bounds_or_not_finite(x0):
    with pytest.raises(ValueError, match="x0 must be finite and within the bounds"):
        solve_parameters(residual_for([2.0, 1.3, -0.5]), x0, [0, 0, -2], [5, 5, 2])


def test_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="1-D"):
        solve_parameters(lambda x: x, [0.0, 0.0], [0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="1-D"):
        solve_parameters(lambda x: x, [[0.0]], [[0.0]], [[1.0]])


def test_no_free_parameters():
    res = solve_parameters(lambda x: np.array([0.5]), [], [], [])
    assert res.success and res.x.shape == (0,)
    assert np.array_equal(res.residuals, [0.5])


def test_max_evaluations_is_honoured():
    calls = []

    def residuals(x):
        calls.append(1)
        return residual_for([2.0, 1.3, -0.5])(x)

    res = solve_parameters(residuals, [1.0, 0.5, 0.0], [0, 0, -2], [5, 5, 2], max_evaluations=5)
    # The Jacobian is by finite differences: each evaluation of the solver costs up to p + 1
    # calls, plus one for the final residuals.
    assert len(calls) == res.evaluations
    assert res.evaluations <= 5 * 4 + 1


def test_solves_a_zone_amount_from_a_stored_proportion():
    # The cloning loop in miniature: find the translation amount of one zone so that the
    # warped landmarks reproduce a stored proportion of a distance.
    ls, li = np.array([0.0, 0.5, 0.0]), np.array([0.0, -0.5, 0.0])
    probes = np.stack([ls, li])
    neutral = distance(ls, li)

    def measured(amount):
        z = Zone([0.0, 0.6, 0.0], 1.0, [0.0, amount, 0.0])
        p = warp(probes, [z], 8)
        return proportion("distance", neutral, distance(p[0], p[1]), scale=1.0)

    target = measured(0.35)
    res = solve_parameters(
        lambda x: np.array([(measured(x[0]) - target) / 1e-4]), [0.1], [0.0], [1.0]
    )
    assert res.x[0] == pytest.approx(0.35, abs=1e-4)


def _batch_for(truth, tol=1e-3, seen=None):
    data = exp_model(truth)

    def batch(X):
        X = np.asarray(X, dtype=np.float64)
        if seen is not None:
            seen.append(X.copy())
        a, b, c = X[:, 0:1], X[:, 1:2], X[:, 2:3]
        return (a * np.exp(-b * T[None, :]) + c - data[None, :]) / tol

    return batch


def test_batch_jacobian_gives_the_same_solution():
    truth = np.array([2.0, 1.3, -0.5])
    x0, lo, hi = [1.0, 0.5, 0.0], [0.0, 0.0, -2.0], [5.0, 5.0, 2.0]
    plain = solve_parameters(residual_for(truth), x0, lo, hi)
    batched = solve_parameters(residual_for(truth), x0, lo, hi, batch=_batch_for(truth))
    only_batch = solve_parameters(None, x0, lo, hi, batch=_batch_for(truth))
    for res in (batched, only_batch):
        assert np.allclose(res.x, truth, atol=1e-4)
        assert np.allclose(res.x, plain.x, atol=1e-5)
        assert res.residuals.shape == T.shape


def test_batch_jacobian_never_steps_outside_the_bounds():
    # x0 on the upper bound of every parameter: the forward difference must step downwards.
    truth = np.array([2.0, 1.3, -0.5])
    hi = np.array([1.5, 5.0, 2.0])
    seen = []
    res = solve_parameters(
        None, [1.5, 5.0, 2.0], [0.0, 0.0, -2.0], hi, batch=_batch_for(truth, seen=seen)
    )
    rows = np.concatenate(seen)
    assert (rows <= hi).all() and (rows >= [0.0, 0.0, -2.0]).all()
    assert res.x[0] == pytest.approx(1.5, abs=1e-6)


def test_needs_residuals_or_batch():
    with pytest.raises(ValueError, match="residuals or batch"):
        solve_parameters(None, [0.0], [-1.0], [1.0])
