"""The one falloff (app.deform.falloff): its slope is its derivative, and the warp's numpy
path, the compiled kernel and the fit all evaluate the same formula."""

from __future__ import annotations

import numpy as np
import pytest

from app.deform import _kernel
from app.deform.falloff import (
    FALLOFF_CODES,
    FALLOFFS,
    falloff_slope,
    falloff_weight,
    weight_and_slope,
)


@pytest.mark.parametrize("kind", FALLOFFS)
def test_slope_is_the_derivative_of_the_weight(kind):
    s = np.linspace(0.0, 1.3, 2001)
    s = s[(np.abs(s - 1.0) > 1e-3) & (s > 1e-3)]  # away from the kinks at 0 and 1
    h = 1e-6
    fd = (falloff_weight(kind, s + h) - falloff_weight(kind, s - h)) / (2 * h)
    np.testing.assert_allclose(falloff_slope(kind, s), fd, atol=1e-7)


@pytest.mark.parametrize("kind", FALLOFFS)
def test_weight_is_one_at_the_centre_and_zero_from_the_boundary(kind):
    assert falloff_weight(kind, np.array([0.0]))[0] == 1.0
    s = np.array([1.0, 1.5, 7.0])
    assert (falloff_weight(kind, s) == 0).all()
    assert (falloff_slope(kind, s) == 0).all()


def test_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="unknown falloff"):
        falloff_weight("gaussian", np.zeros(3))


def test_mixed_kinds_agree_with_each_kind():
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 1.2, 500)
    codes = rng.integers(0, len(FALLOFFS), 500)
    f, df = weight_and_slope(codes, s)
    for name, k in FALLOFF_CODES.items():
        sel = codes == k
        assert np.array_equal(f[sel], falloff_weight(name, s[sel]))
        assert np.array_equal(df[sel], falloff_slope(name, s[sel]))
    f2, none = weight_and_slope(codes, s, slope=False)
    assert none is None and np.array_equal(f2, f)


@pytest.mark.parametrize("kind", FALLOFFS)
def test_kernel_weight_is_the_same_formula(kind):
    """The compiled per-point weight is the numpy one (to rounding: numba's power and the
    distance's sum are evaluated in their own order)."""
    rng = np.random.default_rng(1)
    m = np.eye(3) / 1.7
    for d in rng.normal(size=(200, 3)):
        s = np.sqrt(((m @ d) ** 2).sum())
        expected = falloff_weight(kind, np.array([s]))[0] if s < 1.0 else 0.0
        got = _kernel._zone_weight(m, FALLOFF_CODES[kind], d[0], d[1], d[2])
        assert got == pytest.approx(expected, rel=1e-13, abs=1e-15)
