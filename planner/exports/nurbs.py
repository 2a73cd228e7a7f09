"""A clamped cubic B-spline fitted to a planar path within a tolerance (VDA 5050's edge
``trajectory``: a NURBS whose weights are all 1, so they are left out).

:func:`fit_nurbs` takes the path as DENSE points (a few mm apart: the caller samples its
smooth reference that finely), parameterises them by normalised chord length u in [0, 1],
and fits by least squares with the end control points fixed on the end points (a clamped
curve interpolates its ends, so edges meet exactly at their nodes). Knots start one per
``initial_span`` metres, uniform in u; every span that holds a point farther than
``tolerance`` from the curve is halved and the fit repeated, until every point is within the
tolerance or the spans reach ``min_span``. ``max_error`` is the largest distance found between
a point and the curve at that point's parameter (an upper bound of the distance from the
point to the curve).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.interpolate import BSpline
from scipy.sparse.linalg import spsolve

DEGREE = 3


@dataclass(frozen=True, eq=False)
class Nurbs:
    """A clamped B-spline curve in the plane.

    degree: 3. knots: (n + degree + 1,), non-decreasing in [0, 1], the first and last
    degree + 1 equal to 0 and 1. control_points: (n, 2), m. weights: None (all 1).
    max_error: m, the fit's largest error over its points (0 for a degenerate curve).
    """

    degree: int
    knots: np.ndarray
    control_points: np.ndarray
    max_error: float
    weights: np.ndarray | None = None

    def evaluate(self, u: np.ndarray) -> np.ndarray:
        """Points of the curve at parameters ``u`` in [0, 1], shape (len(u), 2)."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        spline = BSpline(self.knots, self.control_points, self.degree, extrapolate=False)
        out = spline(u)
        out[u >= 1.0] = self.control_points[-1]
        return np.asarray(out)


def _knots(interior: np.ndarray, degree: int) -> np.ndarray:
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def _solve(u: np.ndarray, points: np.ndarray, knots: np.ndarray, degree: int) -> np.ndarray:
    """Least-squares control points with the first and last fixed on the end points."""
    n = len(knots) - degree - 1
    a = BSpline.design_matrix(u, knots, degree).tocsc()
    first, last = points[0], points[-1]
    rhs = points - a[:, [0]].toarray() * first - a[:, [n - 1]].toarray() * last
    inner = a[:, 1:n - 1]
    control = np.empty((n, 2))
    control[0], control[-1] = first, last
    if n > 2:
        normal = (inner.T @ inner).tocsc()
        normal = normal + sparse.identity(n - 2, format="csc") * 1e-12
        control[1:-1] = np.asarray(spsolve(normal, inner.T @ rhs)).reshape(n - 2, 2)
    return control


def fit_nurbs(points: np.ndarray, *, tolerance: float = 0.002, initial_span: float = 0.5,
              min_span: float = 0.02, max_rounds: int = 40) -> Nurbs:
    """A clamped cubic B-spline through the dense planar ``points`` (m, 2) within
    ``tolerance`` m (see the module docstring)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if pts.shape[0] == 0:
        raise ValueError("fit_nurbs needs at least one point")
    steps = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    keep = np.concatenate([[True], steps > 1e-12])
    pts = pts[keep]
    chord = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    length = float(chord[-1])
    if len(pts) < 2 or length <= 1e-9:
        # A node-to-node edge of no length: four control points on the spot.
        return Nurbs(DEGREE, _knots(np.zeros(0), DEGREE), np.repeat(pts[:1], 4, axis=0), 0.0)
    u = chord / length
    if len(pts) < 2 * (DEGREE + 1):  # too few points for a cubic least-squares fit: densify
        dense = np.linspace(0.0, 1.0, 2 * (DEGREE + 1))
        pts = np.column_stack([np.interp(dense, u, pts[:, 0]), np.interp(dense, u, pts[:, 1])])
        u = dense
    spacing = length / (len(u) - 1)
    smallest = max(min_span, 4 * spacing) / length  # each span keeps >= 4 points
    spans = max(1, math.ceil(length / initial_span))
    breaks = np.linspace(0.0, 1.0, spans + 1)
    control = np.empty((0, 2))
    knots = _knots(breaks[1:-1], DEGREE)
    error = np.zeros(len(u))
    for _ in range(max_rounds):
        knots = _knots(breaks[1:-1], DEGREE)
        control = _solve(u, pts, knots, DEGREE)
        curve = BSpline(knots, control, DEGREE)(u)
        error = np.hypot(*(curve - pts).T)
        bad = error > tolerance
        if not bad.any():
            break
        span_of = np.clip(np.searchsorted(breaks, u[bad], side="right") - 1, 0, len(breaks) - 2)
        split = np.unique(span_of)
        widths = breaks[split + 1] - breaks[split]
        split = split[widths / 2 >= smallest]
        if split.size == 0:
            break
        mids = 0.5 * (breaks[split] + breaks[split + 1])
        breaks = np.union1d(breaks, mids)
    return Nurbs(DEGREE, knots, control, float(error.max()))
