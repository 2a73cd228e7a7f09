"""Piecewise polynomials: evaluation of a B-spline curve by intervals, and B-spline operators.

A B-spline curve r(u) (values (n, 2), world m; u the route's chord parameter, m) is held per
knot interval in local power form, so that evaluating it is a Horner loop (compiled). The
B-spline derivative operator maps coefficients to those of the derivative spline; the fit's
bending penalty and the polish's jerk penalty are built from it. The curvature and its
derivative along u are here too, as both the path and the checks need them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sparse
from numba import njit
from scipy.interpolate import BSpline

__all__ = [
    "PiecewisePolynomial",
    "clamped_knots",
    "curvature",
    "derivative_operator",
    "kappa_slope_scaled",
    "subdivide",
    "subdivide_intervals",
]


def curvature(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Signed curvature (n,) in 1/m (left turn positive) of a parametric curve from its first
    and second derivatives d1, d2, each (n, 2) (docs/paper.md, note 4)."""
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    speed2 = np.einsum("ij,ij->i", d1, d1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return cross / speed2**1.5


def kappa_slope_scaled(d1: np.ndarray, d2: np.ndarray, d3: np.ndarray) -> np.ndarray:
    """d kappa / du times |r'|^5 (n,) from the derivatives r', r'', r''' (each (n, 2)).

    With cross = r' x r'' and kappa = cross / |r'|^3:
    d kappa / du = (r' x r''' |r'|^2 - 3 cross (r' . r'')) / |r'|^5. The scaled form is what the
    peak search needs (its sign); d kappa / ds is it over |r'|^6.
    """
    speed2 = np.einsum("ij,ij->i", d1, d1)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    cross3 = d1[:, 0] * d3[:, 1] - d1[:, 1] * d3[:, 0]
    dot = np.einsum("ij,ij->i", d1, d2)
    return cross3 * speed2 - 3.0 * cross * dot


def subdivide_intervals(a: np.ndarray, b: np.ndarray, per: np.ndarray) -> np.ndarray:
    """Points splitting each interval [a[i], b[i]] into per[i] equal parts, its left end
    included and its right end not: (sum(per),)."""
    per = np.asarray(per, dtype=int)
    idx = np.repeat(np.arange(per.size), per)
    frac = (np.arange(idx.size) - np.repeat(np.cumsum(per) - per, per)) / np.repeat(per, per)
    left = a[idx]
    return left + frac * (b[idx] - left)


def subdivide(breaks: np.ndarray, per: np.ndarray) -> np.ndarray:
    """Points (sum(per) + 1,) splitting interval i of ``breaks`` (b,) into per[i] (b - 1,)
    equal parts, both ends included."""
    return np.concatenate((subdivide_intervals(breaks[:-1], breaks[1:], per), breaks[-1:]))


def clamped_knots(u: np.ndarray, degree: int = 3) -> np.ndarray:
    """Knots (m + 2 degree,) of the clamped B-spline of ``degree`` with a knot at every u (m,)."""
    return np.concatenate((np.full(degree, u[0]), u, np.full(degree, u[-1])))


def _derivative_step(t: np.ndarray, k: int, n: int) -> sparse.csr_matrix:
    span = t[k + 1 : k + n] - t[1:n]
    f = k / span
    # row i is -f[i] at column i and f[i] at i + 1, built as CSR directly (sparse.diags takes
    # milliseconds for this in recent scipy)
    rows = n - 1
    data = np.column_stack((-f, f)).ravel()
    indices = (np.arange(rows)[:, None] + np.arange(2)[None, :]).ravel()
    return sparse.csr_matrix((data, indices, np.arange(0, 2 * rows + 1, 2)), shape=(rows, n))


def derivative_operator(t: np.ndarray, k: int, n: int, order: int = 1) -> sparse.csr_matrix:
    """(n - order, n) map from the n coefficients of a degree-k B-spline on knots t to those of
    its ``order``-th derivative (degree k - order, knots t[order:-order]).

    Each derivative maps coefficients c to k (c[i + 1] - c[i]) / (t[i + k + 1] - t[i + 1]) and
    drops the outer knots; the steps are multiplied outermost first."""
    steps = [_derivative_step(t[j : t.size - j], k - j, n - j) for j in range(order)]
    out = steps[-1]
    for step in reversed(steps[:-1]):
        out = out @ step
    return out.tocsr()


@njit(cache=True, nogil=True)
def _horner(P, i, tau, nus):
    """(len(nus), n, 2) derivatives r^(nu) of the power-form pieces P (intervals, k + 1, 2) at
    local offsets tau (n,) in intervals i (n,)."""
    k = P.shape[1] - 1
    m = nus.size
    # falling factorials q! / (q - nu)!, once per call rather than per point
    fac = np.zeros((m, k + 1))
    for a in range(m):
        nu = nus[a]
        for q in range(nu, k + 1):
            f = 1.0
            for z in range(q - nu + 1, q + 1):
                f *= z
            fac[a, q] = f
    out = np.zeros((m, tau.size, 2))
    for j in range(tau.size):
        t = tau[j]
        row = P[i[j]]
        for a in range(m):
            nu = nus[a]
            if nu > k:
                continue
            acc_x = 0.0
            acc_y = 0.0
            for q in range(k, nu - 1, -1):
                acc_x = acc_x * t + fac[a, q] * row[q, 0]
                acc_y = acc_y * t + fac[a, q] * row[q, 1]
            out[a, j, 0] = acc_x
            out[a, j, 1] = acc_y
    return out


class PiecewisePolynomial:
    """A piecewise polynomial r(u) (values (n, 2)) of the B-spline (knots, coefficients), its
    degree k = len(knots) - len(coefficients) - 1 (3 for the fit, 5 for the polish), held per
    knot interval in local power form r(u) = sum_q P[i, q] (u - breaks[i])^q, so that
    evaluation is a Horner loop (compiled; the cubic's r, r', r'' vectorised). Called like
    :class:`scipy.interpolate.BSpline`: ``r(u, nu)`` is the nu-th derivative."""

    def __init__(self, knots: np.ndarray, coefficients: np.ndarray):
        self.degree = k = len(knots) - len(coefficients) - 1
        spline = BSpline(knots, coefficients, k, extrapolate=False)
        self.breaks: np.ndarray = np.unique(knots)
        left = self.breaks[:-1]
        # Taylor coefficients at each interval's left end (BSpline takes the right-hand piece)
        self.P: np.ndarray = np.stack(
            [spline(left, q) / math.factorial(q) for q in range(k + 1)], axis=1)

    def interval(self, u: np.ndarray) -> np.ndarray:
        """Index (n,) of the knot interval of every u (n,); the right-hand one at a knot."""
        return np.clip(np.searchsorted(self.breaks, u, side="right") - 1, 0, self.breaks.size - 2)

    def derivatives(self, u: np.ndarray, nus: Sequence[int],
                    i: np.ndarray | None = None) -> list[np.ndarray]:
        """[r^(nu)(u) for nu in nus], each (n, 2), locating the intervals once (i optionally
        the known interval of every u: a u at the interval's right end then takes that
        interval's piece, equal to the next one's there up to rounding)."""
        u = np.asarray(u, dtype=float).ravel()
        if i is None:
            i = self.interval(u)
        tau = u - self.breaks[i]
        out = _horner(self.P, i, tau, np.asarray(nus, dtype=np.int64))
        return list(out)

    def jet(self, u: np.ndarray, i: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """r, r', r'' at u (each (n, 2)); i optionally the known interval of every u."""
        u = np.asarray(u, dtype=float).ravel()
        if i is None:
            i = self.interval(u)
        tau = (u - self.breaks[i])[:, None]
        if self.degree == 3:  # the fit's hot path, unrolled
            p0, p1, p2, p3 = (self.P[i, k] for k in range(4))
            r = ((p3 * tau + p2) * tau + p1) * tau + p0
            d1 = (3.0 * p3 * tau + 2.0 * p2) * tau + p1
            d2 = 6.0 * p3 * tau + 2.0 * p2
            return r, d1, d2
        r, d1, d2 = _horner(self.P, i, tau[:, 0], np.arange(3, dtype=np.int64))
        return r, d1, d2

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray:
        return self.derivatives(u, (nu,))[0]
