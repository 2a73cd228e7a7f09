"""The smoothed path: a B-spline curve re-parametrised by arc length.

The final curve (the fit's C2 cubic, or the polish's quintic) is re-parametrised by arc length:
Gauss-Legendre quadrature of |r'(u)| per knot interval, a cubic Hermite table of u(s), and one
Newton step per query, so that kappa = d theta / ds holds to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial import cKDTree

from trackplan.planner.errors import CurvatureInfeasible, InvalidInput
from trackplan.planner.spline.piecewise import (
    PiecewisePolynomial,
    curvature,
    kappa_slope_scaled,
    subdivide,
    subdivide_intervals,
)

__all__ = ["SmoothPath"]

# Gauss-Legendre nodes on [-1, 1] for the arc-length quadrature of |r'(u)| per knot interval.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
# fewer nodes for the partial interval of a query (its Newton step only corrects an O(h^4) guess)
_GL4_X, _GL4_W = np.polynomial.legendre.leggauss(4)


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles (n,) rad wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _segment_lengths(spline: PiecewisePolynomial, breaks: np.ndarray) -> np.ndarray:
    """Arc length (b - 1,) m of every knot interval of ``breaks`` (b,), by Gauss-Legendre
    quadrature of |r'(u)|."""
    a, b = breaks[:-1], breaks[1:]
    half = 0.5 * (b - a)
    nodes = (a + half)[:, None] + half[:, None] * _GL_X[None, :]
    inside = np.repeat(np.arange(a.size), _GL_X.size)  # the nodes are interior
    d1 = spline.derivatives(nodes.ravel(), (1,), inside)[0]
    speed = np.hypot(d1[:, 0], d1[:, 1]).reshape(nodes.shape)
    return half * (speed @ _GL_W)


def _arc_length(spline: PiecewisePolynomial, breaks: np.ndarray, s_breaks: np.ndarray,
                u: np.ndarray, i: np.ndarray | None = None) -> np.ndarray:
    """s(u) (n,) m for u (n,) within [breaks[0], breaks[-1]]; s_breaks (b,) the arc length at
    the breaks (b,); i optionally the knot interval of every u (as ``spline.interval``)."""
    if i is None:
        i = spline.interval(u)
    # integrate from the nearer end of the knot interval: exact at the knots (so s(u) agrees
    # with the knots' arc lengths, and s(end) is the length), half the span otherwise
    right = u - breaks[i] > breaks[i + 1] - u
    a = np.where(right, breaks[i + 1], breaks[i])
    half = 0.5 * (u - a)
    nodes = (a + half)[:, None] + half[:, None] * _GL4_X[None, :]
    # the nodes lie between u and an end of its interval: in that interval
    d1 = spline.derivatives(nodes.ravel(), (1,), np.repeat(i, _GL4_X.size))[0]
    speed = np.hypot(d1[:, 0], d1[:, 1]).reshape(nodes.shape)
    return np.where(right, s_breaks[i + 1], s_breaks[i]) + half * (speed @ _GL4_W)


def _kappa_slope(d1: np.ndarray, d2: np.ndarray, d3: np.ndarray) -> np.ndarray:
    """d kappa / ds (n,) 1/m^2 from the first three derivatives of r(u), each (n, 2)."""
    return kappa_slope_scaled(d1, d2, d3) / np.einsum("ij,ij->i", d1, d1) ** 3


@dataclass(frozen=True, eq=False)
class SmoothPath:
    """A parametric spline path (the fit's C2 cubic, or the polish's C4 quintic) parametrised
    by arc length s in [0, length] (m).

    Internally a clamped B-spline r(u) of degree k (3 or 5) over ``knots`` (n + k + 1,) with
    ``coefficients`` (n, 2) (world m); u(s) is the exact inverse of s(u) = integral |r'(u)| du
    (Gauss-Legendre per knot interval, a Hermite table and one Newton step), so kappa =
    d theta / ds holds to rounding. ``spacing`` (m) is the arc-length step of the internal table
    and of the dense sampling of :meth:`kappa_abs_max_between`.
    """

    length: float
    knots: np.ndarray = field(repr=False)
    coefficients: np.ndarray = field(repr=False)
    spacing: float = field(repr=False)
    _spline: PiecewisePolynomial = field(repr=False)
    _breaks: np.ndarray = field(repr=False)  # (b,) distinct knots
    _s_breaks: np.ndarray = field(repr=False)  # (b,) arc length at the distinct knots
    _u_of_s: CubicHermiteSpline = field(repr=False)
    _s_tab: np.ndarray = field(repr=False)
    _theta_tab: np.ndarray = field(repr=False)  # unwrapped heading at _s_tab

    @classmethod
    def from_bspline(cls, knots: np.ndarray, coefficients: np.ndarray,
                     spacing: float) -> SmoothPath:
        """Build the arc-length parametrisation of the clamped B-spline (knots, coefficients),
        of degree len(knots) - len(coefficients) - 1; ``spacing`` m (see the class)."""
        knots = np.asarray(knots, dtype=float)
        coefficients = np.asarray(coefficients, dtype=float)
        spline = PiecewisePolynomial(knots, coefficients)
        breaks = spline.breaks
        seg = _segment_lengths(spline, breaks)
        s_breaks = np.concatenate(([0.0], np.cumsum(seg)))
        length = float(s_breaks[-1])
        if not length > 0.0:
            raise InvalidInput("the path has zero length (start and goal coincide)")
        # the table only seeds one Newton step (its O(h^4) error squares): ~4 points per cell
        per = np.maximum(3, np.ceil(seg / (2.0 * spacing)).astype(int))
        u_tab = subdivide(breaks, per)
        s_tab = _arc_length(spline, breaks, s_breaks, u_tab)
        d1 = spline(u_tab, 1)
        speed = np.hypot(d1[:, 0], d1[:, 1])
        if not np.all(speed > 1e-12 * max(1.0, length)) or not np.all(np.diff(s_tab) > 0):
            raise CurvatureInfeasible("the smoothed path has a cusp (zero speed); cannot be driven")
        u_of_s = CubicHermiteSpline(s_tab, u_tab, 1.0 / speed, extrapolate=True)
        theta_tab = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
        return cls(
            length=length,
            knots=knots,
            coefficients=coefficients,
            spacing=float(spacing),
            _spline=spline,
            _breaks=breaks,
            _s_breaks=s_breaks,
            _u_of_s=u_of_s,
            _s_tab=s_tab,
            _theta_tab=theta_tab,
        )

    @property
    def curve(self) -> PiecewisePolynomial:
        """r(u): the curve in its own parameter u (values (n, 2) m)."""
        return self._spline

    @property
    def breaks(self) -> np.ndarray:
        """(b,) the distinct knots, in u."""
        return self._breaks

    @property
    def s_breaks(self) -> np.ndarray:
        """(b,) arc length (m) at the distinct knots."""
        return self._s_breaks

    def u_at(self, s: np.ndarray) -> np.ndarray:
        """Spline parameter u (n,) of arc lengths s (n,) m, clipped to [0, length]."""
        s = np.clip(np.asarray(s, dtype=float).ravel(), 0.0, self.length)
        u = np.clip(self._u_of_s(s), self._breaks[0], self._breaks[-1])
        # One Newton step on s(u) - s = 0: the Hermite table is O(h^4), this makes it exact.
        i = self._spline.interval(u)
        d1 = self._spline.derivatives(u, (1,), i)[0]
        speed = np.hypot(d1[:, 0], d1[:, 1])
        u = u - (_arc_length(self._spline, self._breaks, self._s_breaks, u, i) - s) / speed
        return np.clip(u, self._breaks[0], self._breaks[-1])

    def s_at_u(self, u: np.ndarray) -> np.ndarray:
        """Arc length s (n,) m at spline parameters u (n,)."""
        u = np.clip(np.asarray(u, dtype=float).ravel(), self._breaks[0], self._breaks[-1])
        return _arc_length(self._spline, self._breaks, self._s_breaks, u)

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, y (m), theta (continuous, unwrapped, rad) and signed kappa (1/m), each (n,), at arc
        lengths s (n,) m (clipped to [0, length])."""
        s = np.clip(np.asarray(s, dtype=float).ravel(), 0.0, self.length)
        u = self.u_at(s)
        p, d1, d2 = self._spline.jet(u)
        return p[:, 0].copy(), p[:, 1].copy(), self._heading(s, d1), curvature(d1, d2)

    def evaluate_with_slope(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                          np.ndarray, np.ndarray]:
        """:meth:`evaluate` and :meth:`dkappa_ds` at arc lengths s (n,) m in one pass (the
        arc-length inversion, most of the cost, done once): x, y, theta, kappa, dkappa/ds."""
        s = np.clip(np.asarray(s, dtype=float).ravel(), 0.0, self.length)
        u = self.u_at(s)
        p, d1, d2, d3 = self._spline.derivatives(u, (0, 1, 2, 3))
        return (p[:, 0].copy(), p[:, 1].copy(), self._heading(s, d1), curvature(d1, d2),
                _kappa_slope(d1, d2, d3))

    def dkappa_ds(self, s: np.ndarray) -> np.ndarray:
        """d kappa / ds (n,) in 1/m^2 at arc lengths s (n,); on a cubic it jumps at
        knots (r''' does), on the polished quintic it is continuous."""
        return _kappa_slope(*self._spline.derivatives(self.u_at(s), (1, 2, 3)))

    def _heading(self, s: np.ndarray, d1: np.ndarray) -> np.ndarray:
        """The continuous (unwrapped) heading (n,) rad at arc lengths s (n,) of the tangents
        r'(u) there (n, 2): atan2 put on the branch of the table's unwrapped heading."""
        raw = np.arctan2(d1[:, 1], d1[:, 0])
        ref = np.interp(s, self._s_tab, self._theta_tab)
        return ref + _wrap(raw - ref)

    def kappa_abs_max_between(self, s_nodes: np.ndarray) -> np.ndarray:
        """(N+1,) max |kappa| (1/m) over [s_{i-1}, s_{i+1}] for sorted nodes s_nodes (N+1,),
        found by sampling each node interval about every ``spacing`` (ends and knots included)
        and locating every peak between samples by bisection on d|kappa|/du (exact to
        rounding, also where a peak sits just past a knot's kink)."""
        s_nodes = np.asarray(s_nodes, dtype=float).ravel()
        if s_nodes.size == 1:
            return np.abs(self.evaluate(s_nodes)[3])
        gaps = np.diff(s_nodes)
        if np.any(gaps < 0):
            raise ValueError("s_nodes must be sorted")
        per = np.maximum(2, np.ceil(gaps / self.spacing).astype(int))
        # sampled in u between the nodes' exact u (arc length only matters at the nodes)
        u_nodes = self.u_at(s_nodes)
        # |kappa| has kinks at the knots (kappa' jumps there): sample them too
        knots = self._breaks[(self._breaks > u_nodes[0]) & (self._breaks < u_nodes[-1])]
        uu = np.unique(np.concatenate((subdivide(u_nodes, per), knots)))
        _, d1, d2 = self._spline.jet(uu)
        k = np.abs(curvature(d1, d2))
        uu, k = self._add_peaks(uu, k)
        first = np.searchsorted(uu, u_nodes)  # every node is a sample
        seg = np.maximum.reduceat(k, first[:-1])
        seg = np.maximum(seg, k[first[1:]])  # each interval's right end
        out = np.empty(s_nodes.size)
        out[0] = seg[0]
        out[-1] = seg[-1]
        out[1:-1] = np.maximum(seg[:-1], seg[1:])
        return out

    def _add_peaks(self, uu: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The samples uu (n,) with |kappa| k (n,), plus the peaks of |kappa| between them,
        sorted by u.

        Sampling alone under-reads a smooth peak by O(spacing^2). Every peak lies between a
        local maximum of the samples and one of its neighbours, inside one knot interval
        (knots are samples), where |kappa| is smooth: there d|kappa|/du falls from > 0 to
        < 0, and bisection finds the peak to 2^-24 of the gap."""
        j = np.flatnonzero((k[1:-1] >= k[:-2]) & (k[1:-1] >= k[2:])) + 1
        if not j.size:
            return uu, k
        ua = np.concatenate((uu[j - 1], uu[j]))
        ub = np.concatenate((uu[j], uu[j + 1]))
        # stay inside the knot interval of the gap: the polynomial takes the right-hand piece
        # at a knot, so the right end is nudged left
        ub = ua + (ub - ua) * (1.0 - 1e-9)
        ia = self._spline.interval(ua)  # the gap's knot interval, which the bisection keeps
        up = ((self._abs_kappa_slope(ua, ia) > 0) & (self._abs_kappa_slope(ub, ia) < 0)
              & (ub > ua))
        lo, hi, inside = ua[up], ub[up], ia[up]
        for _ in range(24):
            mid = 0.5 * (lo + hi)
            rising = self._abs_kappa_slope(mid, inside) > 0
            lo, hi = np.where(rising, mid, lo), np.where(rising, hi, mid)
        if not lo.size:
            return uu, k
        um = 0.5 * (lo + hi)
        _, d1, d2 = self._spline.jet(um)
        uu = np.concatenate((uu, um))
        k = np.concatenate((k, np.abs(curvature(d1, d2))))
        order = np.argsort(uu, kind="stable")
        return uu[order], k[order]

    def _abs_kappa_slope(self, u: np.ndarray, i: np.ndarray | None = None) -> np.ndarray:
        """d|kappa|/du times |r'|^5 (n,) at spline parameters u (n,) (right-hand piece at a
        knot; i optionally the knot interval of every u): its sign is all the peak search
        needs."""
        d1, d2, d3 = self._spline.derivatives(u, (1, 2, 3), i)
        cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
        return np.sign(cross) * kappa_slope_scaled(d1, d2, d3)

    def dense(self, ds: float) -> np.ndarray:
        """(m, 2) x, y (m) every <= ds of arc length, both ends included."""
        n = max(2, int(math.ceil(self.length / ds)) + 1)
        x, y, _, _ = self.evaluate(np.linspace(0.0, self.length, n))
        return np.column_stack((x, y))

    @cached_property
    def _break_points(self) -> tuple[cKDTree, np.ndarray, float]:
        """A k-d tree of r at the distinct knots, those points (b, 2) m, and the longest knot
        interval's arc length (m): what :meth:`closest` needs to look only near its point."""
        pts = self._spline(self._breaks)
        return cKDTree(pts), pts, float(np.max(np.diff(self._s_breaks)))

    def _near_breaks(self, q: np.ndarray) -> np.ndarray:
        """Indices (sorted) of the distinct knots that may bound a knot interval holding the
        point closest to q (2,), or be among the few knots nearest to it: those within the
        nearest one's distance plus half the longest interval, the six nearest, and their
        neighbours. Every knot interval that could hold the closest point has an end within
        that distance (each of its points lies within half its arc length of an end)."""
        tree, pts, seg_max = self._break_points
        nb = pts.shape[0]
        d_knn, i_knn = tree.query(q, k=min(6, nb))
        d_knn, i_knn = np.atleast_1d(d_knn), np.atleast_1d(i_knn)
        ball = tree.query_ball_point(q, float(d_knn[0]) * (1 + 1e-9) + 1e-12 + 0.5 * seg_max)
        idx = np.concatenate((np.asarray(ball, dtype=np.int64), i_knn.astype(np.int64)))
        idx = np.concatenate((idx - 1, idx, idx + 1))
        return np.unique(idx[(idx >= 0) & (idx < nb)])

    def closest(self, point: Sequence[float] | np.ndarray) -> tuple[float, float]:
        """(distance m, arc length s m) of the point of the curve closest to ``point`` (x, y).

        Costs the neighbourhood of the point, not the path's length: only the knots near it
        (:meth:`_near_breaks`) are looked at, which give the same candidates as all of them."""
        q = np.asarray(point, dtype=float)
        _, pts, _ = self._break_points
        # only knot intervals that may hold the closest point: every point of interval i lies
        # within half its arc length L_i of one of its ends
        near_b = self._near_breaks(q)
        d_b = np.full(pts.shape[0], np.inf)
        d_b[near_b] = np.hypot(*(pts[near_b] - q).T)
        iv = np.unique(np.concatenate((near_b, near_b - 1)))
        iv = iv[(iv >= 0) & (iv < pts.shape[0] - 1)]
        seg = self._s_breaks[iv + 1] - self._s_breaks[iv]
        iv = iv[np.minimum(d_b[iv], d_b[iv + 1]) - 0.5 * seg <= d_b[near_b].min()]
        seg = self._s_breaks[iv + 1] - self._s_breaks[iv]
        per = np.maximum(8, np.ceil(seg / (4.0 * self.spacing)).astype(int))
        # per[i] points from each candidate interval's left end (its right end is a knot)
        u = subdivide_intervals(self._breaks[iv], self._breaks[iv + 1], per)
        u = np.concatenate((u, self._breaks[near_b]))
        p = self._spline(u)
        d2 = np.einsum("ij,ij->i", p - q, p - q)
        # refine the few best candidates by Newton on (r(u) - q) . r'(u) = 0
        cand = u[np.argsort(d2)[: min(4, d2.size)]]
        for _ in range(8):
            r, d1, dd = self._spline(cand), self._spline(cand, 1), self._spline(cand, 2)
            g = np.einsum("ij,ij->i", r - q, d1)
            h = np.einsum("ij,ij->i", d1, d1) + np.einsum("ij,ij->i", r - q, dd)
            step = np.where(h > 0, g / np.where(h > 0, h, 1.0), 0.0)
            cand = np.clip(cand - step, self._breaks[0], self._breaks[-1])
        uu = np.concatenate((cand, u))
        dist = np.hypot(*(self._spline(uu) - q).T)
        i = int(np.argmin(dist))
        return float(dist[i]), float(self.s_at_u(uu[i : i + 1])[0])
