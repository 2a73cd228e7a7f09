"""Reachability over b = v^2, as TOPP-RA computes it: backward controllable sets, then a
forward greedy pass, in compiled code.

Every constraint of the timing problem couples at most two neighbouring nodes and is linear in
their b: ``c0 b_i + c1 b_{i+1} <= d`` per row of segment i (a_max, alpha_max at each constraint
point), besides the node box ``lb2_i <= b_i <= ub2_i``. The controllable set K_i (the b_i from
which the rest of the path can still be driven) is an interval: K_N is node N's box, and K_i
is node i's box cut by the projection of segment i's rows onto b_i with b_{i+1} in K_{i+1}.
The projection is exact Fourier-Motzkin elimination of b_{i+1}: every pair of an upper and a
lower bound on b_{i+1} gives one bound on b_i (|upper| x |lower| products, no LP). The forward
pass then takes, from b_0 = max K_0, the largest b_{i+1} in K_{i+1} that segment i's rows allow.

The result is feasible by construction and near time-optimal (exactly optimal under speed and
a_max limits alone, where it is the forward-backward profile); it is the NLP's warm start with
alpha_max, its fallback, and a test oracle. An empty K_i names where the limits cannot hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

# Rows with |c1| below this (relative to the row's largest coefficient) bound b_i alone.
_FLAT = 1e-12
# Relative slack of the interval tests, against rounding in the eliminated pairs.
_SLACK = 1e-12


@numba.njit(cache=True)
def _project(c0, c1, d, lo_next, hi_next, lo, hi):  # pragma: no cover - compiled
    """[lo, hi] of b_i cut by rows c0 b_i + c1 b_{i+1} <= d with b_{i+1} in [lo_next, hi_next]
    (Fourier-Motzkin elimination of b_{i+1}); lo > hi when empty."""
    m = c0.size
    # the interval of b_{i+1} enters as two rows with c0 = 0
    for j in range(-2, m):
        if j == -2:
            a0, a1, dj = 0.0, 1.0, hi_next
        elif j == -1:
            a0, a1, dj = 0.0, -1.0, -lo_next
        else:
            a0, a1, dj = c0[j], c1[j], d[j]
        scale = max(abs(a0), abs(a1))
        if scale == 0.0:
            continue
        if abs(a1) <= _FLAT * scale:
            if a0 > 0:
                hi = min(hi, dj / a0)
            elif a0 < 0:
                lo = max(lo, dj / a0)
            continue
        if a1 < 0:
            continue
        # a1 > 0: b_{i+1} <= (dj - a0 b_i) / a1; pair it with every lower bound on b_{i+1}
        for k in range(-2, m):
            if k == -2:
                continue
            if k == -1:
                e0, e1, dk = 0.0, -1.0, -lo_next
            else:
                e0, e1, dk = c0[k], c1[k], d[k]
            if not e1 < -_FLAT * max(abs(e0), abs(e1)):
                continue
            # (-e1) * row j + a1 * row k eliminates b_{i+1}: g b_i <= h
            g = -e1 * a0 + a1 * e0
            h = -e1 * dj + a1 * dk
            tol = _SLACK * (abs(e1 * dj) + abs(a1 * dk) + 1e-300)
            if g > 0:
                hi = min(hi, (h + tol) / g)
            elif g < 0:
                lo = max(lo, (h + tol) / g)
            elif h < -tol:
                return 1.0, 0.0
    return lo, hi


@numba.njit(cache=True)
def _step(c0, c1, d, x, lo_next, hi_next):  # pragma: no cover - compiled
    """The largest b_{i+1} in [lo_next, hi_next] the rows allow at b_i = x (clipped into
    [lo_next, the rows' lower bound] if rounding leaves no room)."""
    hi = hi_next
    lo = lo_next
    for j in range(c0.size):
        scale = max(abs(c0[j]), abs(c1[j]))
        if scale == 0.0 or abs(c1[j]) <= _FLAT * scale:
            continue
        bound = (d[j] - c0[j] * x) / c1[j]
        if c1[j] > 0:
            hi = min(hi, bound)
        else:
            lo = max(lo, bound)
    return max(hi, lo) if hi < lo else hi


@numba.njit(cache=True)
def _controllable(c0, c1, d, lb2, ub2, klo, khi):  # pragma: no cover - compiled
    """Fill klo, khi (N+1,) with the backward controllable sets; the failing node or -1."""
    n = c0.shape[0]
    klo[n], khi[n] = lb2[n], ub2[n]
    for i in range(n - 1, -1, -1):
        lo, hi = _project(c0[i], c1[i], d[i], klo[i + 1], khi[i + 1], lb2[i], ub2[i])
        if lo > hi * (1.0 + 1e-9) + 1e-12:
            return i
        klo[i], khi[i] = lo, max(lo, hi)
    return -1


@numba.njit(cache=True)
def _reach(c0, c1, d, lb2, ub2):  # pragma: no cover - compiled
    """(b (N+1,), failing node or -1): backward controllable sets, forward greedy pass."""
    n = c0.shape[0]
    klo = np.empty(n + 1)
    khi = np.empty(n + 1)
    fail = _controllable(c0, c1, d, lb2, ub2, klo, khi)
    if fail >= 0:
        return np.zeros(n + 1), fail
    b = np.empty(n + 1)
    b[0] = khi[0]
    for i in range(n):
        b[i + 1] = _step(c0[i], c1[i], d[i], b[i], klo[i + 1], khi[i + 1])
    return b, -1


@numba.njit(cache=True)
def _marginals(c0, c1, d, lb2, ub2):  # pragma: no cover - compiled
    """(lo, hi (N+1,), failing node or -1): the controllable sets cut by the forward
    reachable sets, i.e. every node's interval of b over all feasible profiles."""
    n = c0.shape[0]
    lo = np.empty(n + 1)
    hi = np.empty(n + 1)
    fail = _controllable(c0, c1, d, lb2, ub2, lo, hi)
    if fail >= 0:
        return lo, hi, fail
    for i in range(n):
        # the same elimination with the roles swapped: b_i in its interval, b_{i+1} kept
        a, b = _project(c1[i], c0[i], d[i], lo[i], hi[i], lo[i + 1], hi[i + 1])
        lo[i + 1], hi[i + 1] = min(a, hi[i + 1]), max(min(a, hi[i + 1]), b)
    return lo, hi, -1


@numba.njit(cache=True)
def _clip(px, py, m, w0, w1, qx, qy):  # pragma: no cover - compiled
    """The convex polygon px, py (m vertices, in order) cut by w0 x + w1 y <= 1, into qx, qy;
    its vertex count."""
    out = 0
    for k in range(m):
        x0, y0 = px[k], py[k]
        x1, y1 = px[(k + 1) % m], py[(k + 1) % m]
        f0 = w0 * x0 + w1 * y0 - 1.0
        f1 = w0 * x1 + w1 * y1 - 1.0
        if f0 <= 0.0:
            qx[out], qy[out] = x0, y0
            out += 1
        if (f0 <= 0.0) != (f1 <= 0.0):
            t = f0 / (f0 - f1)
            qx[out], qy[out] = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
            out += 1
    return out


@numba.njit(cache=True)
def polygon_buffers(r):  # pragma: no cover - compiled
    """Scratch vertex arrays (px, py, qx, qy) for a segment's box cut by up to r rows (each
    cut adds at most one vertex)."""
    cap = 2 * r + 8
    return np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap)


@numba.njit(cache=True)
def _needed(c0, c1, d, lo0, hi0, lo1, hi1, tol):  # pragma: no cover - compiled
    """(N, R) bool: the rows of each segment i that its box [lo0_i, hi0_i] x [lo1_i, hi1_i]
    and the segment's other kept rows do not imply (within tol of the row's bound), by
    greedy elimination."""
    n, r = c0.shape
    keep = np.zeros((n, r), dtype=np.bool_)
    px, py, qx, qy = polygon_buffers(r)
    w0 = np.empty(r)
    w1 = np.empty(r)
    for i in range(n):
        bx = (lo0[i], hi0[i], hi0[i], lo0[i])
        by = (lo1[i], lo1[i], hi1[i], hi1[i])
        for j in range(r):
            w0[j], w1[j] = c0[i, j] / d[i, j], c1[i, j] / d[i, j]
            for k in range(4):
                if w0[j] * bx[k] + w1[j] * by[k] > 1.0 + tol:
                    keep[i, j] = True
                    break
        for j in range(r):
            if not keep[i, j]:
                continue
            # the box cut by every other kept row: does it keep row j?
            for k in range(4):
                px[k], py[k] = bx[k], by[k]
            m = 4
            for k in range(r):
                if k != j and keep[i, k] and m > 0:
                    m = _clip(px, py, m, w0[k], w1[k], qx, qy)
                    px[:m] = qx[:m]
                    py[:m] = qy[:m]
            worst = -np.inf
            for k in range(m):
                worst = max(worst, w0[j] * px[k] + w1[j] * py[k])
            if worst <= 1.0 + tol:
                keep[i, j] = False
    return keep


@dataclass(frozen=True)
class PairRows:
    """Rows ``c0 b_i + c1 b_{i+1} <= d`` of every segment: c0, c1, d np.ndarray (N, R)."""

    c0: np.ndarray
    c1: np.ndarray
    d: np.ndarray


def pair_rows(ds: np.ndarray, a_max: float | None, alpha_max: float | None,
              lam: np.ndarray | None = None, kappa_pts: np.ndarray | None = None,
              dkappa_pts: np.ndarray | None = None) -> PairRows:
    """The a_max rows (|b_{i+1} - b_i| <= 2 a_max ds_i) and, with alpha_max, two rows per
    constraint point (|dkappa/ds ((1 - lam) b_i + lam b_{i+1}) + kappa a_i| <= alpha_max,
    a_i = (b_{i+1} - b_i) / (2 ds_i)). ds (N,) m; lam, kappa_pts, dkappa_pts (N, Q)."""
    ds = np.asarray(ds, dtype=float)
    c0, c1, d = [], [], []
    if a_max is not None:
        inv = 1.0 / (2.0 * ds)
        c0 += [-inv, inv]
        c1 += [inv, -inv]
        d += [np.full(ds.size, a_max)] * 2
    if alpha_max is not None:
        assert lam is not None and kappa_pts is not None and dkappa_pts is not None
        k_term = kappa_pts / (2.0 * ds[:, None])
        p0 = dkappa_pts * (1.0 - lam) - k_term
        p1 = dkappa_pts * lam + k_term
        for q in range(lam.shape[1]):
            c0 += [p0[:, q], -p0[:, q]]
            c1 += [p1[:, q], -p1[:, q]]
            d += [np.full(ds.size, alpha_max)] * 2
    if not c0:
        empty = np.zeros((ds.size, 0))
        return PairRows(empty, empty, empty)
    return PairRows(np.column_stack(c0), np.column_stack(c1), np.column_stack(d))


def reachable_profile(rows: PairRows, lb2: np.ndarray, ub2: np.ndarray) -> tuple[np.ndarray, int]:
    """(b (N+1,) m^2/s^2, -1) the greedy profile under the node box [lb2, ub2] (N+1,) and the
    segment rows; or (zeros, i) when no profile exists from node i on (K_i is empty)."""
    b, fail = _reach(np.ascontiguousarray(rows.c0), np.ascontiguousarray(rows.c1),
                     np.ascontiguousarray(rows.d), np.asarray(lb2, dtype=float),
                     np.asarray(ub2, dtype=float))
    return np.clip(b, lb2, ub2), int(fail)


def marginal_sets(rows: PairRows, lb2: np.ndarray, ub2: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, int]:
    """(lo, hi (N+1,) m^2/s^2, -1): every node's interval of b over the feasible profiles
    (the backward controllable sets cut by the forward reachable ones; exact on a chain of
    pair rows), or (lo, hi, i) when no profile exists from node i on."""
    lo, hi, fail = _marginals(np.ascontiguousarray(rows.c0), np.ascontiguousarray(rows.c1),
                              np.ascontiguousarray(rows.d), np.asarray(lb2, dtype=float),
                              np.asarray(ub2, dtype=float))
    return lo, hi, int(fail)


def needed_rows(rows: PairRows, lo: np.ndarray, hi: np.ndarray, tol: float = 1e-10
                ) -> np.ndarray:
    """(N, R) bool: the rows (bound d > 0) not implied by the node box [lo, hi] (N+1,) and
    the segment's other kept rows, to tol relative to the row's bound. The rows left out hold
    at every b in the box that meets the kept ones, so a problem carrying only the kept rows
    (and the box) has the same feasible set."""
    if rows.c0.shape[1] == 0:
        return np.zeros(rows.c0.shape, dtype=bool)
    if np.any(rows.d <= 0):
        raise ValueError("needed_rows takes rows with a positive bound d")
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    return segment_needed_rows(rows, lo[:-1], hi[:-1], lo[1:], hi[1:], tol)


def segment_needed_rows(rows: PairRows, lo0: np.ndarray, hi0: np.ndarray, lo1: np.ndarray,
                        hi1: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """:func:`needed_rows` with each segment's own box [lo0, hi0] x [lo1, hi1] (N,) each."""
    if rows.c0.shape[1] == 0:
        return np.zeros(rows.c0.shape, dtype=bool)
    if np.any(rows.d <= 0):
        raise ValueError("needed_rows takes rows with a positive bound d")
    box = [np.ascontiguousarray(a, dtype=float) for a in (lo0, hi0, lo1, hi1)]
    return _needed(np.ascontiguousarray(rows.c0), np.ascontiguousarray(rows.c1),
                   np.ascontiguousarray(rows.d), box[0], box[1], box[2], box[3], float(tol))
