"""The spline package's building blocks: B-spline operators, subdivision, curvature slope."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from trackplan.planner.spline import SmoothPath
from trackplan.planner.spline.piecewise import (
    PiecewisePolynomial,
    clamped_knots,
    derivative_operator,
    subdivide,
)


@pytest.mark.parametrize(("k", "order"), [(3, 1), (3, 2), (5, 1), (5, 3)])
def test_derivative_operator_matches_scipys_derivative(k, order):
    rng = np.random.default_rng(k + order)
    u = np.cumsum(np.r_[0.0, rng.uniform(0.05, 0.2, 12)])
    t = clamped_knots(u, k)
    n = t.size - k - 1
    c = rng.normal(size=(n, 2))
    D = derivative_operator(t, k, n, order)
    assert D.shape == (n - order, n)
    ours = BSpline(t[order : t.size - order], D @ c, k - order)
    theirs = BSpline(t, c, k).derivative(order)
    x = np.linspace(u[0], u[-1], 97)
    np.testing.assert_allclose(ours(x), theirs(x), rtol=1e-10, atol=1e-10)


def test_subdivide_splits_every_interval_evenly():
    breaks = np.array([0.0, 1.0, 1.5, 4.0])
    pts = subdivide(breaks, np.array([2, 1, 5]))
    np.testing.assert_allclose(pts, [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0])


def test_piecewise_polynomial_agrees_with_bspline():
    rng = np.random.default_rng(3)
    u = np.cumsum(np.r_[0.0, rng.uniform(0.05, 0.2, 9)])
    t = clamped_knots(u, 3)
    c = rng.normal(size=(t.size - 4, 2))
    x = np.linspace(u[0], u[-1] - 1e-9, 61)
    pp, ref = PiecewisePolynomial(t, c), BSpline(t, c, 3)
    r, d1, d2 = pp.jet(x)
    for nu, ours in enumerate((r, d1, d2)):
        np.testing.assert_allclose(ours, ref(x, nu), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(pp(x, 3), ref(x, 3), rtol=1e-9, atol=1e-9)


def test_dkappa_ds_is_the_slope_of_kappa():
    rng = np.random.default_rng(5)
    u = np.cumsum(np.r_[0.0, rng.uniform(0.1, 0.2, 9)])
    t = clamped_knots(u, 3)
    c = np.cumsum(rng.normal([0.1, 0.0], 0.04, (t.size - 4, 2)), axis=0)
    path = SmoothPath.from_bspline(t, c, spacing=0.01)
    # away from the knots, where a cubic's dkappa/ds jumps
    s_knots = path.s_at_u(np.unique(t))
    s = np.linspace(0.05, path.length - 0.05, 40)
    s = s[np.min(np.abs(s[:, None] - s_knots[None, :]), axis=1) > 1e-3]
    h = 1e-5
    fd = (path.evaluate(s + h)[3] - path.evaluate(s - h)[3]) / (2 * h)
    np.testing.assert_allclose(path.dkappa_ds(s), fd, rtol=1e-4, atol=1e-4)
