"""The quintic polish: why the returned curve is a quintic.

The fitted cubic's r''' jumps at every site (for a smoothing spline the jump is proportional to
the site's residual), so kappa(s) has a kink at every grid cell, and along a turn, where the
residuals all point outwards, the kinks have one sign. The trajectory samples omega = kappa v
every sample_dt; at ~1 m/s with 2 cm cells a sample interval spans a knot or two, the replay's
trapezoid error at each kink depends on where the kink falls in its interval, and with the knot
and sample spacings alike those errors add up instead of cancelling (0.016 rad and 9 cm over a
55 m plan, tolerance 5.5 cm). Once the checks have passed, the cubic r is therefore replaced by
the clamped quintic q on the same breaks minimising

    integral |q - r|^2 du + hp^6 integral |q'''|^2 du,   hp = POLISH_H_CELLS cells

(a smoothing spline of r at the scale hp), with q = r at the start, the goal and every passed
key point and q' = r' at both ends (the headings, clamped or not) and at key points held with a
tangent. Its q''' is continuous, so kappa is C2 in s and the trapezoid errors of successive
samples telescope. It moves the curve by a fraction of a millimetre on smooth stretches and
rounds each kink off over ~hp. It is kept only if it keeps every guarantee on its own
(:func:`polished_path`); otherwise the cubic is returned as it was (correct, only with the
sample-scale kinks). The alternative, fewer knots in the fit, would lose the per-cell
interpolation the collision repair relies on and would only space the kinks out, not remove
them.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from scipy.interpolate import BSpline
from scipy.linalg import LinAlgError

from trackplan.planner.errors import CurvatureInfeasible
from trackplan.planner.spline.kkt import solve_constrained
from trackplan.planner.spline.path import SmoothPath
from trackplan.planner.spline.piecewise import (
    PiecewisePolynomial,
    curvature,
    derivative_operator,
    subdivide,
)
from trackplan.planner.spline.sites import Clearance

__all__ = ["BLOCK_INTERVALS", "KAPPA_TARGET", "POLISH_DEGREE", "POLISH_H_CELLS", "polished_path",
           "quintic_polish"]

POLISH_DEGREE = 5
POLISH_H_CELLS = 2.0  # the polish's smoothing length hp, in cells
KAPPA_TARGET = 0.999  # aim just under kappa_max so that sampling cannot hide a violation
_GL6_X, _GL6_W = np.polynomial.legendre.leggauss(6)
# knot intervals per block of the polish's normal equations: a route up to ~2.5 km of 0.05 m
# cells is one block, a longer one is summed block by block
BLOCK_INTERVALS = 50_000


def _banded_upper(A: sparse.csr_matrix, k: int) -> np.ndarray:
    """(k + 1, n) upper band storage of the symmetric matrix A (n, n) of bandwidth k."""
    ab = np.zeros((k + 1, A.shape[0]))
    for d in range(k + 1):
        ab[k - d, d:] = A.diagonal(d)
    return ab


def _normal_equations(cubic: PiecewisePolynomial, tq: np.ndarray, D3: sparse.csr_matrix,
                      hp: float, origin: np.ndarray, i0: int, i1: int
                      ) -> tuple[sparse.csr_matrix, np.ndarray]:
    """The polish's normal matrix (n, n) and right-hand side (n, 2) from the knot intervals
    i0:i1 of the cubic alone: 6 Gauss-Legendre nodes per interval integrate both terms
    (degree <= 10) exactly."""
    k = POLISH_DEGREE
    a, b = cubic.breaks[i0:i1], cubic.breaks[i0 + 1 : i1 + 1]
    half = 0.5 * (b - a)
    nodes = ((a + half)[:, None] + half[:, None] * _GL6_X[None, :]).ravel()
    wq = (half[:, None] * _GL6_W[None, :]).ravel()
    r = cubic(nodes) - origin
    B = BSpline.design_matrix(nodes, tq, k).tocsr()
    B3 = BSpline.design_matrix(nodes, tq[3:-3], k - 3).tocsr() @ D3
    W = sparse.diags(wq)
    A = (B.T @ W @ B + hp**6 * (B3.T @ W @ B3)).tocsr()
    return A, B.T @ (wq[:, None] * r)


def quintic_polish(t: np.ndarray, c: np.ndarray, u_val: np.ndarray, u_tan: np.ndarray,
           hp: float) -> tuple[np.ndarray, np.ndarray]:
    """Knots (n + 6,) and coefficients (n, 2) m of the clamped quintic q(u) on the cubic's
    breaks minimising  integral |q - r|^2 du + hp^6 integral |q'''|^2 du  (r the cubic (t, c),
    hp in m of u), with q = r at u_val and q' = r' at u_tan (the module docstring).

    The normal equations are summed over blocks of BLOCK_INTERVALS knot intervals, so that
    the quadrature's sparse matrices (36 nonzeros per interval) never span a long path at
    once: memory stays that of one block plus the band."""
    cubic = PiecewisePolynomial(t, c)
    br = cubic.breaks
    k = POLISH_DEGREE
    tq = np.concatenate((np.full(k, br[0]), br, np.full(k, br[-1])))
    n = tq.size - k - 1
    origin = c[0].copy()
    D1 = derivative_operator(tq, k, n)
    D3 = derivative_operator(tq, k, n, order=3)
    ab = np.zeros((k + 1, n))
    rhs = np.zeros((n, 2))
    for i0 in range(0, br.size - 1, BLOCK_INTERVALS):
        A, rb = _normal_equations(cubic, tq, D3, hp, origin, i0,
                                  min(i0 + BLOCK_INTERVALS, br.size - 1))
        ab += _banded_upper(A, k)
        rhs += rb
    # A is banded (bandwidth k), and so is its KKT system with the constraints (:mod:`.kkt`)
    Cv = BSpline.design_matrix(u_val, tq, k).tocsr()
    Ct = BSpline.design_matrix(u_tan, tq[1:-1], k - 1).tocsr() @ D1
    C = sparse.vstack((Cv, Ct)).tocsr()
    C.eliminate_zeros()
    g = np.vstack((cubic(u_val) - origin, cubic(u_tan, 1)))
    return tq, solve_constrained(ab, rhs, C, g) + origin


def _clear_enough(t: np.ndarray, c: np.ndarray, uu: np.ndarray,
                  clear: np.ndarray, clearance: Clearance, radius: float,
                  margin: float) -> bool:
    """Whether the quintic's clearance ``clear`` (n,) m at uu (n,) is safe: >= radius + margin
    (m), or else no less than the checked cubic (t, c) at the same u and >= radius.

    Between samples the clearance can dip (past an obstacle's corner) by a fraction of the
    fit's margin: a sample within that margin must be no closer than the checked cubic at the
    same u (which had the fit's margin or was accepted as it is), so the quintic is nowhere
    less safe than the cubic it replaces."""
    tight = np.flatnonzero(clear < radius + margin)
    if not tight.size:
        return True
    ref = np.asarray(clearance(PiecewisePolynomial(t, c)(uu[tight])), dtype=float).ravel()
    return bool(np.all(clear[tight] >= np.minimum(ref, radius + margin))
                and np.all(clear[tight] >= radius))


def _sampled_kappa_max(path: SmoothPath, uu: np.ndarray, k: np.ndarray,
                       kappa_max: float) -> float:
    """max |kappa| (1/m) of the path from its samples |kappa| k (n,) at uu (n,), 16 times
    denser around every local maximum above 0.9 kappa_max: a peak between samples is
    under-read by O(step^2), and the denser samples cut that error 256-fold."""
    j = np.flatnonzero((k[1:-1] >= k[:-2]) & (k[1:-1] >= k[2:])) + 1
    j = j[k[j] > 0.9 * kappa_max]
    if j.size:
        frac = np.linspace(0.0, 1.0, 33)
        ua, ub = uu[j - 1], uu[j + 1]
        _, e1, e2 = path.curve.jet((ua[:, None] + (ub - ua)[:, None] * frac).ravel())
        k = np.concatenate((k, np.abs(curvature(e1, e2))))
    return float(np.max(k))


def polished_path(t: np.ndarray, c: np.ndarray, u_val: np.ndarray, u_tan: np.ndarray,
                  resolution: float, step: float, clearance: Clearance, radius: float,
                  margin: float, kappa_max: float) -> tuple[SmoothPath, float] | None:
    """The polish (smoothing length POLISH_H_CELLS * resolution, m) of the checked cubic (t, c)
    as a :class:`SmoothPath` and its max |kappa| (1/m) on the check sampling, or None when it
    would break a guarantee the cubic keeps: on the fit's check sampling (``step`` m)
    clearance >= radius + margin (m) or no less than the cubic's at the same u (and >=
    radius), |kappa| <= KAPPA_TARGET kappa_max (as the fit's own check, and 16 times denser
    around every peak above 0.9 kappa_max, so that the margin covers what sampling misses),
    and the exact points (u_val) within 1e-6 m."""
    try:
        tq, cq = quintic_polish(t, c, u_val, u_tan, POLISH_H_CELLS * resolution)
        if not np.all(np.isfinite(cq)):
            return None
        path = SmoothPath.from_bspline(tq, cq, spacing=step)
    except (LinAlgError, ValueError, CurvatureInfeasible):
        return None
    exact = PiecewisePolynomial(t, c)(u_val)
    if np.max(np.hypot(*(path.curve(u_val) - exact).T)) > 1e-6:
        return None
    # the fit's check, on the same footing: each knot interval split evenly into pieces of
    # <= step of its arc length, clearance >= radius and |kappa| <= 0.999 kappa_max there
    per = np.maximum(2, np.ceil(np.diff(path.s_breaks) / step).astype(int))
    uu = subdivide(path.breaks, per)
    xy, d1, d2 = path.curve.jet(uu)
    clear = np.asarray(clearance(xy), dtype=float).ravel()
    if not _clear_enough(t, c, uu, clear, clearance, radius, margin):
        return None
    kmax = _sampled_kappa_max(path, uu, np.abs(curvature(d1, d2)), kappa_max)
    if not kmax <= KAPPA_TARGET * kappa_max:
        return None
    return path, kmax
