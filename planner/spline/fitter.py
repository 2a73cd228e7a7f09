"""The penalised least-squares fit (S) of a cubic B-spline to the route's sites.

    sum_j w_j d_j |r(u_j) - p_j|^2  +  lambda * integral |r''(u)|^2 du            (S)

over the sites p_j (d_j their local spacing, so that the data term approximates an integral
and the fit does not depend on how densely the route is sampled), with one knot at every site,
subject to equality constraints: the start and the goal exactly (the first and last
coefficients), optional clamped end tangents (unit speed in u), and the pinned interior sites
(the key points) exactly, optionally with a tangent. With w = 1 and lambda = h^4 the fit is a
smoothing spline whose equivalent kernel has the half-width h (m), the smoothing length; a
local weight w makes the local smoothing length h w^(-1/4). (S) is banded: one banded Cholesky
solve per round, or with interior constraints (the key points) one banded KKT system
(:mod:`.kkt`); either way time and memory linear in the sites and in the key points.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sparse
from scipy.interpolate import BSpline
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded

from trackplan.planner.spline.kkt import solve_constrained
from trackplan.planner.spline.piecewise import clamped_knots, derivative_operator
from trackplan.planner.spline.sites import Sites

__all__ = ["DEGREE", "Fitter", "band_matvec"]

DEGREE = 3
_RELAX = 1e-10  # contradicting constraints: weight 1e10 of the data's (scaled rows)


def band_matvec(ab: np.ndarray, x: np.ndarray) -> np.ndarray:
    """M @ x for the symmetric matrix M (n, n) in upper band storage ab (4, n); x (n, r)."""
    y = ab[3][:, None] * x
    for k in range(1, 4):
        d = ab[3 - k, k:][:, None]
        y[:-k] += d * x[k:]
        y[k:] += d * x[:-k]
    return y


def _penalty_blocks(t: np.ndarray, u: np.ndarray, n: int) -> np.ndarray:
    """(m - 1, 4, 4) the bending penalty integral |r''|^2 over each site interval as a form on
    the four coefficients from the interval's first on.

    r'' = sum_r g_r hat_r with g = D c (D the second-derivative operator, row r on columns
    r .. r + 2), and integral over interval i of (g_i phi_i + g_{i+1} phi_{i+1})^2 is the
    h/6 [2, 1; 1, 2] form."""
    m = u.size
    D = derivative_operator(t, DEGREE, n, order=2).tocoo()
    Dr = np.zeros((m, 3))
    Dr[D.row, D.col - D.row] = D.data
    h = np.diff(u)
    a = np.zeros((m - 1, 4))
    b = np.zeros((m - 1, 4))
    a[:, :3] = Dr[:-1]
    b[:, 1:] = Dr[1:]
    return (h / 6.0)[:, None, None] * (
        2 * a[:, :, None] * a[:, None, :]
        + a[:, :, None] * b[:, None, :]
        + b[:, :, None] * a[:, None, :]
        + 2 * b[:, :, None] * b[:, None, :]
    )


class Fitter:
    """Solves (S) for given weights and constraints on fixed ``sites`` with the base smoothing
    length h0 (m; lambda = h0^4 times the multipliers). (S) is linear in the weights and in
    lambda, so the banded normal matrix is assembled each round from templates built once."""

    def __init__(self, sites: Sites, h0: float):
        self.sites = sites
        u = sites.u
        self.m = m = u.size
        self.n = n = m + 2
        self.t = clamped_knots(u, DEGREE)
        self.origin = sites.xy[0].copy()
        self.p = sites.xy - self.origin  # (m, 2) the data, relative to the start
        B = BSpline.design_matrix(u, self.t, DEGREE).tocsr()
        B.sort_indices()
        self.Bt = B.T.tocsr()
        spacing = np.zeros(m)
        spacing[:-1] += 0.5 * np.diff(u)
        spacing[1:] += 0.5 * np.diff(u)
        self.spacing = spacing
        self.lam0 = h0**4
        # data term: site j's basis values V[j, q] at columns first[j] + q
        counts = np.diff(B.indptr)
        first = B.indices[B.indptr[:-1]]
        local = B.indices - np.repeat(first, counts)
        V = np.zeros((m, 4))
        V[np.repeat(np.arange(m), counts), local] = B.data
        E = _penalty_blocks(self.t, u, n)
        qa, qb = np.triu_indices(4)
        self.d_idx = ((3 - (qb - qa))[None, :] * n + first[:, None] + qb[None, :]).ravel()
        self.d_val = (V[:, qa] * V[:, qb]).ravel()
        self.p_idx = ((3 - (qb - qa))[None, :] * n + np.arange(m - 1)[:, None] + qb).ravel()
        self.p_val = E[:, qa, qb].ravel()
        self.npair = qa.size
        self.kp_rows: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}

    def band(self, wd: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """(4, n) upper band of the normal matrix for weights wd (m,) and lambda (m - 1,)."""
        n = self.n
        flat = np.bincount(self.d_idx, self.d_val * np.repeat(wd, self.npair), minlength=4 * n)
        flat += np.bincount(self.p_idx, self.p_val * np.repeat(lam, self.npair), minlength=4 * n)
        return flat.reshape(4, n)

    def basis_rows(self, sites: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The basis at the sites, four coefficients wide: first (r,) the first column,
        values and first derivatives (each (r, 4)) on columns first .. first + 3 (every other
        column is zero there). Cached per site: the pinned sites recur round after round."""
        rows = sorted({j for j in sites if j not in self.kp_rows})
        if rows:
            x = self.sites.u[rows]
            dm = BSpline.design_matrix(x, self.t, DEGREE).tocsr()
            dm.sort_indices()
            first = dm.indices[dm.indptr[:-1]]
            V = np.zeros((len(rows), 5))
            local = dm.indices - np.repeat(first, np.diff(dm.indptr))
            V[np.repeat(np.arange(len(rows)), np.diff(dm.indptr)), local] = dm.data
            # B'_{i,3} = 3 (B_{i,2} / (t[i+3] - t[i]) - B_{i+1,2} / (t[i+4] - t[i+1])), the
            # degree-2 basis (n + 1 columns) on the same four-column window and the next
            d2m = BSpline.design_matrix(x, self.t, DEGREE - 1).tocsr()
            W = np.zeros((len(rows), 6))
            cnt = np.diff(d2m.indptr)
            W[np.repeat(np.arange(len(rows)), cnt),
              d2m.indices - np.repeat(first, cnt)] = d2m.data
            t, n = self.t, self.n
            cols = np.minimum(first[:, None] + np.arange(4), n - 1)
            span_a = t[cols + 3] - t[cols]
            span_b = t[cols + 4] - t[cols + 1]
            inv_a = np.where(span_a > 0, 1.0 / np.where(span_a > 0, span_a, 1.0), 0.0)
            inv_b = np.where(span_b > 0, 1.0 / np.where(span_b > 0, span_b, 1.0), 0.0)
            dd = 3.0 * (W[:, :4] * inv_a - W[:, 1:5] * inv_b)
            for q, j in enumerate(rows):
                self.kp_rows[j] = (int(first[q]), V[q, :4].copy(), dd[q].copy())
        if not sites:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 4)), np.zeros((0, 4))
        return (np.array([self.kp_rows[j][0] for j in sites], dtype=np.int64),
                np.array([self.kp_rows[j][1] for j in sites]),
                np.array([self.kp_rows[j][2] for j in sites]))

    def _fixed_ends(self, start_dir: np.ndarray | None, goal_dir: np.ndarray | None
                    ) -> tuple[np.ndarray, int, int]:
        """Coefficients (n, 2) with the fixed ones set (relative to the start), and the range
        a:b of the free ones."""
        n, t = self.n, self.t
        c = np.zeros((n, 2))
        c[n - 1] = self.p[-1]
        a, b = 1, n - 1
        if start_dir is not None:
            # r'(u0) = 3 (c1 - c0) / (t[4] - t[3]): a unit-speed tangent, as u is a chord length
            c[1] = c[0] + (t[4] - t[3]) / 3.0 * start_dir
            a = 2
        if goal_dir is not None and b - 1 >= a:
            c[n - 2] = c[n - 1] - (t[n] - t[n - 1]) / 3.0 * goal_dir
            b = n - 2
        return c, a, b

    def solve(self, w: np.ndarray, lam_mult: np.ndarray, start_dir: np.ndarray | None,
              goal_dir: np.ndarray | None, pinned_sites: list[int],
              pinned_dirs: Sequence[np.ndarray | None] | None = None) -> np.ndarray:
        """Coefficients (n, 2) in world m. w (m,) data weights, lam_mult (m - 1,) lambda
        multipliers, start_dir / goal_dir unit tangents (2,) or None, pinned_sites the interior
        sites the curve must interpolate, pinned_dirs their unit tangents (r'(u) there) or
        None."""
        wd = w * self.spacing
        ab = self.band(wd, self.lam0 * lam_mult)
        rhs = self.Bt @ (wd[:, None] * self.p)
        c, a, b = self._fixed_ends(start_dir, goal_dir)
        if b <= a:
            return c + self.origin
        rhs_f = (rhs - band_matvec(ab, c))[a:b]
        abf = ab[:, a:b]
        if pinned_dirs is None:
            pinned_dirs = [None] * len(pinned_sites)
        C, target = self._constraints(c, a, b, pinned_sites, pinned_dirs)
        if C.shape[0] == 0:
            cb = cholesky_banded(abf, lower=False)
            c[a:b] = cho_solve_banded((cb, False), rhs_f)
            return c + self.origin
        try:
            c[a:b] = solve_constrained(abf, rhs_f, C, target)
        except LinAlgError:
            # constraints that contradict one another (a tangent and two values on too few
            # free coefficients next to a clamped end): met in the least-squares sense
            c[a:b] = solve_constrained(abf, rhs_f, C, target, delta=_RELAX)
        return c + self.origin

    def _constraints(self, c: np.ndarray, a: int, b: int, pinned_sites: Sequence[int],
                     pinned_dirs: Sequence[np.ndarray | None]
                     ) -> tuple[sparse.csr_matrix, np.ndarray]:
        """The interpolation constraints on the free coefficients a:b: C (r, b - a) sparse,
        four nonzeros a row, and their targets (r, 2) (relative to the start), the fixed
        coefficients c (n, 2) moved to the target's side.

        A value row r(u_j) = p_j at every interior pinned site and a tangent row r'(u_j) =
        dir where it has one; a site pinned twice (two key points on one cell) is one
        constraint (the same row twice would make the system singular)."""
        dirs: dict[int, np.ndarray | None] = {}
        for j, d in zip(pinned_sites, pinned_dirs, strict=True):
            if 0 < j < self.m - 1 and (j not in dirs or dirs[j] is None):
                dirs[j] = d
        sites = list(dirs)
        tan = [j for j in sites if dirs[j] is not None]
        first, V, _ = self.basis_rows(sites)
        tfirst, _, D = self.basis_rows(tan)
        first = np.concatenate((first, tfirst))
        vals = np.vstack((V, D))
        goal = np.vstack((self.p[sites].reshape(-1, 2),
                          np.array([dirs[j] for j in tan], dtype=float).reshape(-1, 2)))
        cols = first[:, None] + np.arange(4)
        free = (cols >= a) & (cols < b)
        fixed = ~free & (vals != 0.0)
        q, e = np.nonzero(fixed)
        np.subtract.at(goal, q, vals[q, e][:, None] * c[cols[q, e]])
        keep = free & (vals != 0.0)
        live = keep.any(axis=1)  # a row on fixed coefficients only constrains nothing free
        idx = np.cumsum(live) - 1
        q, e = np.nonzero(keep & live[:, None])
        C = sparse.csr_matrix((vals[q, e], (idx[q], cols[q, e] - a)),
                              shape=(int(live.sum()), b - a))
        return C, goal[live]
