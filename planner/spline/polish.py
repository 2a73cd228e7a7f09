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
from numba import njit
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

__all__ = ["KAPPA_TARGET", "POLISH_DEGREE", "POLISH_H_CELLS", "polished_path",
           "quintic_polish"]

POLISH_DEGREE = 5
POLISH_H_CELLS = 2.0  # the polish's smoothing length hp, in cells
KAPPA_TARGET = 0.999  # aim just under kappa_max so that sampling cannot hide a violation
_GL6_X, _GL6_W = np.polynomial.legendre.leggauss(6)


@njit(cache=True, nogil=True)
def _basis_and_third(tq, span, x, out):
    """The k + 1 = 6 quintic B-splines nonzero at x in knot span ``span`` of the knots tq
    (basis functions span - 5 .. span) and their third derivatives: out (2, 6). The
    triangular recurrence of the basis values and their derivatives (de Boor; Piegl and
    Tiller, "The NURBS Book", algorithm A2.3)."""
    p = 5
    ndu = np.zeros((p + 1, p + 1))
    left = np.zeros(p + 1)
    right = np.zeros(p + 1)
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = x - tq[span + 1 - j]
        right[j] = tq[span + j] - x
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    a = np.zeros((2, p + 1))
    for r in range(p + 1):
        out[0, r] = ndu[r, p]
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        d = 0.0
        for k in range(1, 4):
            d = 0.0
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            s1, s2 = s2, s1
        out[1, r] = d * (p * (p - 1) * (p - 2))


@njit(cache=True, nogil=True)
def _assemble(tq, breaks, gl_x, gl_w, r, hp6, ab, rhs):
    """Add the polish's normal equations to the band ab (6, n) (upper band storage) and rhs
    (n, 2): per knot interval i its Gauss-Legendre nodes (r (intervals * len(gl_x), 2), the
    cubic there minus the origin, in that order), basis functions i .. i + 5."""
    k = 5
    basis = np.zeros((2, k + 1))
    q = gl_x.size
    for i in range(breaks.size - 1):
        half = 0.5 * (breaks[i + 1] - breaks[i])
        mid = breaks[i] + half
        for g in range(q):
            x = mid + half * gl_x[g]
            w = half * gl_w[g]
            _basis_and_third(tq, i + k, x, basis)
            row = i * q + g
            for a in range(k + 1):
                rhs[i + a, 0] += w * basis[0, a] * r[row, 0]
                rhs[i + a, 1] += w * basis[0, a] * r[row, 1]
                for d in range(k + 1 - a):
                    ab[k - d, i + a + d] += w * (basis[0, a] * basis[0, a + d]
                                                 + hp6 * basis[1, a] * basis[1, a + d])


def _normal_equations(cubic: PiecewisePolynomial, tq: np.ndarray, hp: float,
                      origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The polish's normal matrix in upper band storage (6, n) and its right-hand side (n, 2):
    6 Gauss-Legendre nodes per knot interval integrate both terms (degree <= 10) exactly.
    Assembled interval by interval into the band, so memory is that of the band alone."""
    br = cubic.breaks
    n = tq.size - POLISH_DEGREE - 1
    half = 0.5 * np.diff(br)
    nodes = ((br[:-1] + half)[:, None] + half[:, None] * _GL6_X[None, :]).ravel()
    r = cubic(nodes) - origin
    ab = np.zeros((POLISH_DEGREE + 1, n))
    rhs = np.zeros((n, 2))
    _assemble(tq, br, _GL6_X, _GL6_W, np.ascontiguousarray(r), hp**6, ab, rhs)
    return ab, rhs


def quintic_polish(t: np.ndarray, c: np.ndarray, u_val: np.ndarray, u_tan: np.ndarray,
           hp: float) -> tuple[np.ndarray, np.ndarray]:
    """Knots (n + 6,) and coefficients (n, 2) m of the clamped quintic q(u) on the cubic's
    breaks minimising  integral |q - r|^2 du + hp^6 integral |q'''|^2 du  (r the cubic (t, c),
    hp in m of u), with q = r at u_val and q' = r' at u_tan (the module docstring)."""
    cubic = PiecewisePolynomial(t, c)
    br = cubic.breaks
    k = POLISH_DEGREE
    tq = np.concatenate((np.full(k, br[0]), br, np.full(k, br[-1])))
    n = tq.size - k - 1
    origin = c[0].copy()
    D1 = derivative_operator(tq, k, n)
    ab, rhs = _normal_equations(cubic, tq, hp, origin)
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
