"""The penalised least-squares fit (S) of a cubic B-spline to the route's sites.

    sum_j w_j d_j |r(u_j) - p_j|^2  +  lambda * integral |r''(u)|^2 du            (S)

over the sites p_j (d_j their local spacing, so that the data term approximates an integral
and the fit does not depend on how densely the route is sampled), with one knot at every site,
subject to equality constraints: the start and the goal exactly (the first and last
coefficients), optional clamped end tangents (unit speed in u), and the pinned interior sites
(the key points) exactly, optionally with a tangent. With w = 1 and lambda = h^4 the fit is a
smoothing spline whose equivalent kernel has the half-width h (m), the smoothing length; a
local weight w makes the local smoothing length h w^(-1/4). (S) is banded: one banded Cholesky
solve per round, the few interior constraints by their Schur complement.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import BSpline
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded
from trackplan.planner.spline.piecewise import clamped_knots, derivative_operator
from trackplan.planner.spline.sites import Sites

__all__ = ["DEGREE", "Fitter", "band_matvec"]

DEGREE = 3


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
        self.kp_rows: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def band(self, wd: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """(4, n) upper band of the normal matrix for weights wd (m,) and lambda (m - 1,)."""
        n = self.n
        flat = np.bincount(self.d_idx, self.d_val * np.repeat(wd, self.npair), minlength=4 * n)
        flat += np.bincount(self.p_idx, self.p_val * np.repeat(lam, self.npair), minlength=4 * n)
        return flat.reshape(4, n)

    def basis_rows(self, sites: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Values and first derivatives (each (len(sites), n)) of the basis at the sites."""
        rows = [j for j in sites if j not in self.kp_rows]
        if rows:
            x = self.sites.u[rows]
            dm = BSpline.design_matrix(x, self.t, DEGREE).toarray()
            # B'_{i,3} = 3 (B_{i,2} / (t[i+3] - t[i]) - B_{i+1,2} / (t[i+4] - t[i+1]))
            d2 = BSpline.design_matrix(x, self.t, DEGREE - 1).toarray()  # (r, n + 1)
            t, n = self.t, self.n
            span_a = t[3 : n + 3] - t[0:n]
            span_b = t[4 : n + 4] - t[1 : n + 1]
            inv_a = np.where(span_a > 0, 1.0 / np.where(span_a > 0, span_a, 1.0), 0.0)
            inv_b = np.where(span_b > 0, 1.0 / np.where(span_b > 0, span_b, 1.0), 0.0)
            dd = 3.0 * (d2[:, :n] * inv_a - d2[:, 1 : n + 1] * inv_b)
            self.kp_rows.update(zip(rows, zip(dm, dd, strict=True), strict=True))
        return (np.array([self.kp_rows[j][0] for j in sites]),
                np.array([self.kp_rows[j][1] for j in sites]))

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
        cb = cholesky_banded(abf, lower=False)
        x = cho_solve_banded((cb, False), rhs_f)
        if pinned_dirs is None:
            pinned_dirs = [None] * len(pinned_sites)
        keep = [i for i, j in enumerate(pinned_sites) if 0 < j < self.m - 1]
        pinned_sites = [pinned_sites[i] for i in keep]
        pinned_dirs = [pinned_dirs[i] for i in keep]
        if pinned_sites:
            x = self._constrained(x, c, a, b, abf, cb, rhs_f, pinned_sites, pinned_dirs)
        c[a:b] = x
        return c + self.origin

    def _constrained(self, x: np.ndarray, c: np.ndarray, a: int, b: int, abf: np.ndarray,
                     cb: np.ndarray, rhs_f: np.ndarray, pinned_sites: list[int],
                     pinned_dirs: Sequence[np.ndarray | None]) -> np.ndarray:
        """The free coefficients x (b - a, 2) corrected to interpolate the pinned sites (and
        their tangents) through the KKT system's Schur complement; cb the Cholesky factor of
        the free block abf of the normal matrix, rhs_f its right-hand side."""
        n = self.n
        Bk, Dk = self.basis_rows(pinned_sites)
        tangent = [i for i, d in enumerate(pinned_dirs) if d is not None]
        rows = np.vstack((Bk, Dk[tangent]))
        goal = np.vstack((self.p[pinned_sites],
                          np.array([pinned_dirs[i] for i in tangent]).reshape(-1, 2)))
        C = rows[:, a:b]
        fixed = np.r_[0:a, b:n]
        target = goal - rows[:, fixed] @ c[fixed]
        Y = cho_solve_banded((cb, False), C.T)
        S = C @ Y
        try:
            mu = np.linalg.solve(S, C @ x - target)
        except LinAlgError:
            mu = np.linalg.lstsq(S, C @ x - target, rcond=None)[0]
        x = x - Y @ mu
        # one step of iterative refinement of the KKT system (weights span many decades)
        r1 = rhs_f - band_matvec(abf, x) - C.T @ mu
        r2 = target - C @ x
        dx0 = cho_solve_banded((cb, False), r1)
        dmu = np.linalg.lstsq(S, C @ dx0 - r2, rcond=None)[0]
        return x + dx0 - Y @ dmu
