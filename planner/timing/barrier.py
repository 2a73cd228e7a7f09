"""A log-barrier Newton method for the timing NLP's chain structure, in compiled code, and the
proof that its point is the NLP's optimum (docs/paper.md, the NLP over b = v^2).

The problem is the NLP of :mod:`.nlp` over b = v^2 at the nodes: minimise
T(b) = sum_i 2 ds_i / (sqrt(b_i) + sqrt(b_{i+1})) (convex) subject to lo_i <= b_i <= hi_i (every
node's interval over the feasible profiles, :func:`.reach.marginal_sets`) and the rows
c0 b_i + c1 b_{i+1} <= d of every segment (:func:`.reach.pair_rows`: a_max, alpha_max at each
constraint point). Every term couples at most two neighbouring nodes, so the Newton system of
the barrier function T / t_ref - mu (sum log(row slacks) + sum log(box slacks)) is
tridiagonal and each step costs O(N) (the Thomas algorithm); mu falls by MU_FACTOR after each
centring, from MU_START to MU_END, and the last centre is polished by full Newton steps. The
rows that cannot bind on their segment's polygon are left out (:func:`support_rows`). The start
must be strictly feasible: every row has a positive bound, so c b (0 < c < 1) of a feasible b
is strictly inside every row and under every upper bound; the reachability pass's profile
scaled by START_SCALE, kept off the lower bounds, is taken when it is strictly feasible (else
there is no barrier point and the caller solves with IPOPT).

The point is not trusted as it is: :func:`duality_gap` proves how far above the optimum its
duration can be, from its multipliers (weak duality, the stationarity residual bounded over
the node intervals), checking every row and bound at it; the caller takes it only when that
bound is within IPOPT's tolerance.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from trackplan.planner.timing.reach import PairRows, _clip, polygon_buffers

MU_START = 1e-4
MU_END = 1e-10
MU_FACTOR = 0.01
# Newton steps per barrier parameter at most (a centring that has not converged by then
# hands on to the next parameter; the last one must converge), and in all.
CENTRE_STEPS = 30
TOTAL_STEPS = 400
# A centring ends when half the squared Newton decrement is below this (the last one), or
# below LOOSE_TOL (the others: only the last centre is taken).
CENTRE_TOL = 1e-10
LOOSE_TOL = 1e-3
# The start: the feasible profile scaled by this.
START_SCALE = 1.0 - 1e-3
# Fraction of the way to the boundary a step may go.
TO_BOUNDARY = 0.99


@numba.njit(cache=True)
def _phi(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu):  # pragma: no cover - compiled
    """The barrier function at b, or inf outside the strict interior (rows: segment seg (K,),
    w0 b_seg + w1 b_seg+1 <= 1). The slacks' logarithms are summed as the logarithm of
    their product, taken whenever the product leaves [1e-250, 1e250]."""
    n = ds.size
    total = 0.0
    for i in range(n):
        total += 2.0 * ds[i] / (np.sqrt(b[i]) + np.sqrt(b[i + 1]))
    total /= t_ref
    logs = 0.0
    prod = 1.0
    for i in range(n + 1):
        if fixed[i]:
            continue
        up = hi[i] - b[i]
        down = b[i] - lo[i]
        if up <= 0.0 or down <= 0.0:
            return np.inf
        prod *= up * down
        if prod < 1e-250 or prod > 1e250:
            logs += np.log(prod)
            prod = 1.0
    for k in range(seg.size):
        i = seg[k]
        slack = 1.0 - (w0[k] * b[i] + w1[k] * b[i + 1])
        if slack <= 0.0:
            return np.inf
        prod *= slack
        if prod < 1e-250 or prod > 1e250:
            logs += np.log(prod)
            prod = 1.0
    return total - mu * (logs + np.log(prod))


@numba.njit(cache=True)
def _newton_system(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu, g, dd, ee):  # pragma: no cover
    """Fill the gradient g (N+1,) and the tridiagonal Hessian (diagonal dd (N+1,), off
    diagonal ee (N,)) of the barrier function at b."""
    n = ds.size
    g[:] = 0.0
    dd[:] = 0.0
    ee[:] = 0.0
    r = np.sqrt(b)
    for i in range(n):
        s = r[i] + r[i + 1]
        c2 = ds[i] / (t_ref * s * s)  # d/db_i of the segment's time is -c2 / r_i
        c3 = c2 / s
        if not fixed[i]:
            q = 1.0 / r[i]
            g[i] -= c2 * q
            dd[i] += (c3 + 0.5 * c2 * q) * q * q
        if not fixed[i + 1]:
            q = 1.0 / r[i + 1]
            g[i + 1] -= c2 * q
            dd[i + 1] += (c3 + 0.5 * c2 * q) * q * q
        if not fixed[i] and not fixed[i + 1]:
            ee[i] += c3 / (r[i] * r[i + 1])
    for k in range(seg.size):
        i = seg[k]
        a0, a1 = w0[k], w1[k]
        slack = 1.0 - (a0 * b[i] + a1 * b[i + 1])
        q = mu / slack
        q2 = q / slack
        g[i] += q * a0
        g[i + 1] += q * a1
        dd[i] += q2 * a0 * a0
        dd[i + 1] += q2 * a1 * a1
        ee[i] += q2 * a0 * a1
    for i in range(n + 1):
        if fixed[i]:
            g[i] = 0.0
            dd[i] = 1.0
            if i > 0:
                ee[i - 1] = 0.0
            if i < n:
                ee[i] = 0.0
            continue
        up = hi[i] - b[i]
        down = b[i] - lo[i]
        g[i] += mu / up - mu / down
        dd[i] += mu / (up * up) + mu / (down * down)


@numba.njit(cache=True)
def _thomas(dd, ee, rhs):  # pragma: no cover - compiled
    """x with (tridiagonal: diagonal dd, off diagonal ee) x = rhs."""
    n = dd.size
    cp = np.empty(n)
    x = rhs.copy()
    piv = dd[0]
    cp[0] = ee[0] / piv if n > 1 else 0.0
    x[0] = x[0] / piv
    for i in range(1, n):
        piv = dd[i] - ee[i - 1] * cp[i - 1]
        if i < n - 1:
            cp[i] = ee[i] / piv
        x[i] = (x[i] - ee[i - 1] * x[i - 1]) / piv
    for i in range(n - 2, -1, -1):
        x[i] -= cp[i] * x[i + 1]
    return x


@numba.njit(cache=True)
def _max_step(seg, w0, w1, lo, hi, fixed, b, dx):  # pragma: no cover - compiled
    """The largest step along dx (at most 1 / TO_BOUNDARY) that keeps every slack positive."""
    n = b.size - 1
    step = 1.0 / TO_BOUNDARY
    for i in range(n + 1):
        if fixed[i]:
            continue
        if dx[i] > 0.0:
            step = min(step, (hi[i] - b[i]) / dx[i])
        elif dx[i] < 0.0:
            step = min(step, (lo[i] - b[i]) / dx[i])
    for k in range(seg.size):
        i = seg[k]
        rate = w0[k] * dx[i] + w1[k] * dx[i + 1]
        if rate > 0.0:
            slack = 1.0 - (w0[k] * b[i] + w1[k] * b[i + 1])
            step = min(step, slack / rate)
    return step


@numba.njit(cache=True)
def _newton_step(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu):  # pragma: no cover
    """The Newton step of the barrier function at b."""
    n1 = b.size
    g = np.empty(n1)
    dd = np.empty(n1)
    ee = np.empty(n1 - 1)
    _newton_system(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu, g, dd, ee)
    return _thomas(dd, ee, -g)


@numba.njit(cache=True)
def _barrier(seg, w0, w1, ds, lo, hi, fixed, b0, t_ref):  # pragma: no cover - compiled
    """(b, mu at the end, Newton steps, converged) of the barrier method from b0."""
    n1 = b0.size
    b = b0.copy()
    g = np.empty(n1)
    dd = np.empty(n1)
    ee = np.empty(n1 - 1)
    mu = MU_START
    steps = 0
    phi = _phi(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu)
    while True:
        centred = False
        for _ in range(CENTRE_STEPS):
            _newton_system(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu, g, dd, ee)
            dx = _thomas(dd, ee, -g)
            decrement = -np.dot(g, dx)
            if not np.isfinite(decrement):
                return b, mu, steps, False
            if 0.5 * decrement <= (CENTRE_TOL if mu <= MU_END else LOOSE_TOL):
                centred = True
                break
            step = min(1.0, TO_BOUNDARY * _max_step(seg, w0, w1, lo, hi, fixed, b, dx))
            while True:
                trial = b + step * dx
                phi_t = _phi(seg, w0, w1, ds, lo, hi, fixed, trial, t_ref, mu)
                if phi_t <= phi - 0.25 * step * decrement or step < 1e-12:
                    break
                step *= 0.5
            if step < 1e-12:
                return b, mu, steps, False
            b = trial
            phi = phi_t
            steps += 1
            if steps >= TOTAL_STEPS:
                return b, mu, steps, False
        if mu <= MU_END:
            # only the last centring must converge (the certificate takes its point)
            return b, mu, steps, centred
        mu = max(mu * MU_FACTOR, MU_END)
        phi = _phi(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu)


# Full Newton steps at the last barrier parameter after its centring (each taken only when
# it stays strictly inside): the multipliers of the Newton step leave a stationarity residual
# of the size of the step, and the duality gap bounds it over the node intervals.
POLISH_STEPS = 2


@numba.njit(cache=True)
def _polish(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu):  # pragma: no cover - compiled
    """b after up to POLISH_STEPS full Newton steps that keep every slack positive, and how
    many were taken."""
    taken = 0
    for _ in range(POLISH_STEPS):
        dx = _newton_step(seg, w0, w1, ds, lo, hi, fixed, b, t_ref, mu)
        if not np.all(np.isfinite(dx)) or _max_step(seg, w0, w1, lo, hi, fixed, b, dx) <= 1.0:
            break
        b = b + dx
        taken += 1
    return b, taken


# A node whose interval is narrower than this (relative) is held at its upper end.
FIXED_RTOL = 1e-9


@numba.njit(cache=True)
def _support(c0, c1, d, lo, hi, tol):  # pragma: no cover - compiled
    """(N, R) bool: the rows of each segment that touch the polygon its box [lo_i, hi_i] x
    [lo_i+1, hi_i+1] and all its rows cut out (within tol of their bound)."""
    n, r = c0.shape
    keep = np.zeros((n, r), dtype=np.bool_)
    px, py, qx, qy = polygon_buffers(r)
    for i in range(n):
        px[0], px[1], px[2], px[3] = lo[i], hi[i], hi[i], lo[i]
        py[0], py[1], py[2], py[3] = lo[i + 1], lo[i + 1], hi[i + 1], hi[i + 1]
        m = 4
        for j in range(r):
            if m > 0:
                m = _clip(px, py, m, c0[i, j] / d[i, j], c1[i, j] / d[i, j], qx, qy)
                px[:m] = qx[:m]
                py[:m] = qy[:m]
        for j in range(r):
            w0, w1 = c0[i, j] / d[i, j], c1[i, j] / d[i, j]
            for k in range(m):
                if w0 * px[k] + w1 * py[k] >= 1.0 - tol:
                    keep[i, j] = True
                    break
    return keep


# A row within this (relative) of its bound on the polygon its segment's box and rows cut out
# is carried (the others cannot bind).
SUPPORT_TOL = 1e-9


def support_rows(rows: PairRows, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N, R) bool: the rows (bound d > 0) that reach their bound on their segment's feasible
    polygon (the node box [lo, hi] (N+1,) cut by all of the segment's rows); the others hold
    strictly wherever the carried ones and the box do, so leaving them out changes nothing."""
    return _support(np.ascontiguousarray(rows.c0), np.ascontiguousarray(rows.c1),
                    np.ascontiguousarray(rows.d), np.asarray(lo, dtype=float),
                    np.asarray(hi, dtype=float), SUPPORT_TOL)


@dataclass(frozen=True)
class BarrierPoint:
    """The barrier method's end point b (N+1,) m^2/s^2, strictly inside the node box and the
    rows, with its multiplier estimates (mu over each slack; objective T / t_ref): lam_rows
    (N, R) for the rows (0 for rows left out), lam_up and lam_down (N+1,) for the upper and
    lower node bounds (0 at a fixed node); fixed (N+1,) bool, the nodes held at their upper
    end; t_ref s; steps, the Newton steps taken."""

    b: np.ndarray
    lam_rows: np.ndarray
    lam_up: np.ndarray
    lam_down: np.ndarray
    fixed: np.ndarray
    t_ref: float
    steps: int


def _start(lo: np.ndarray, hi: np.ndarray, fixed: np.ndarray,
           b_feasible: np.ndarray) -> np.ndarray:
    """b_feasible scaled by START_SCALE, kept (1 - START_SCALE) of the width off either end of
    every node's interval; a fixed node at its upper end."""
    gap = (1.0 - START_SCALE) * (hi - lo)
    b0 = np.minimum(np.maximum(START_SCALE * b_feasible, lo + gap), hi - gap)
    return np.where(fixed, hi, b0)


def barrier_point(ds: np.ndarray, rows: PairRows, lo: np.ndarray, hi: np.ndarray,
                  b_feasible: np.ndarray) -> BarrierPoint | None:
    """The barrier method's end point in the node box [lo, hi] (N+1,) m^2/s^2 (every node's
    interval over the feasible profiles, :func:`.reach.marginal_sets`) under the rows that can
    bind (:func:`support_rows`), started from the feasible b_feasible (N+1,) (module
    doc); None when that start is not strictly feasible or the method does not converge."""
    ds = np.asarray(ds, dtype=float)
    keep = support_rows(rows, lo, hi)
    seg, col = np.nonzero(keep)
    w0 = (rows.c0 / rows.d)[seg, col]
    w1 = (rows.c1 / rows.d)[seg, col]
    fixed = hi - lo <= FIXED_RTOL * np.maximum(hi, 1e-300)
    b0 = _start(lo, hi, fixed, b_feasible)
    if np.any(b0[1:] + b0[:-1] <= 0):
        return None
    t_ref = float(np.mean(2.0 * ds / (np.sqrt(b0[:-1]) + np.sqrt(b0[1:]))))
    args = (seg, w0, w1, ds, lo, hi, fixed)
    if not np.isfinite(_phi(*args, b0, t_ref, MU_START)):
        return None
    b, mu, steps, ok = _barrier(*args, b0, t_ref)
    if not ok:
        return None
    b, polished = _polish(*args, b, t_ref, mu)
    steps += polished
    # the multipliers of the Newton step at b (mu / slack to first order along it), with
    # which the stationarity residual is the objective's own second-order term only
    dx = _newton_step(*args, b, t_ref, mu)
    slack = 1.0 - (w0 * b[seg] + w1 * b[seg + 1])
    lam_rows = np.zeros(rows.c0.shape)
    lam_rows[seg, col] = np.maximum(mu / slack * (1.0 + (w0 * dx[seg] + w1 * dx[seg + 1])
                                                  / slack), 0.0)
    free = ~fixed
    up, down = (hi - b)[free], (b - lo)[free]
    lam_up = np.zeros(b.size)
    lam_down = np.zeros(b.size)
    lam_up[free] = np.maximum(mu / up * (1.0 + dx[free] / up), 0.0)
    lam_down[free] = np.maximum(mu / down * (1.0 - dx[free] / down), 0.0)
    return BarrierPoint(b=b, lam_rows=lam_rows, lam_up=lam_up, lam_down=lam_down,
                        fixed=fixed, t_ref=t_ref, steps=steps)


def duration_gradient(ds: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N+1,) s / (m^2/s^2): the gradient of T(b) = sum 2 ds / (sqrt b_i + sqrt b_i+1) (inf
    at b_i = 0)."""
    root = np.sqrt(b)
    pair = root[:-1] + root[1:]
    with np.errstate(divide="ignore"):
        term = -ds / pair**2
        grad = np.zeros(b.size)
        grad[:-1] += term / root[:-1]
        grad[1:] += term / root[1:]
    return grad


def duality_gap(ds: np.ndarray, rows: PairRows, lo: np.ndarray, hi: np.ndarray,
                point: BarrierPoint) -> float:
    """A proven bound (s) on T(point.b) - T*, T* the least duration over every profile in the
    box [lo, hi] (N+1,) that meets every row; inf when point.b is not in that set.

    For y feasible, convexity gives T(y) >= T(b) + g.(y - b) with g = grad T(b). Write
    g = r - sum_k lam_k w_k - lam_up + lam_down (r the stationarity residual of the
    multipliers, all >= 0, in units of T / t_ref): each row has w_k.(y - b) <= s_k (its slack
    at b), each bound y_i - b_i <= hi_i - b_i and b_i - y_i <= b_i - lo_i, so
    T(y) >= T(b) - t_ref (sum lam s + sum_i r_i (b_i - lo_i) over r_i > 0
    + sum_i |r_i| (hi_i - b_i) over r_i < 0). A fixed node (lo = hi, or nearly) adds
    |g_i| (hi_i - lo_i)."""
    b = point.b
    w0, w1 = rows.c0 / rows.d, rows.c1 / rows.d
    slack = 1.0 - (w0 * b[:-1, None] + w1 * b[1:, None])
    if np.any(slack < 0) or np.any(b > hi) or np.any(b < lo):
        return float("inf")
    lam = point.lam_rows
    grad = duration_gradient(ds, b) / point.t_ref
    resid = grad + point.lam_up - point.lam_down
    resid[:-1] += np.sum(lam * w0, axis=1)
    resid[1:] += np.sum(lam * w1, axis=1)
    # r_i (y_i - b_i) >= -r_i (b_i - lo_i) for r_i > 0, -|r_i| (hi_i - b_i) for r_i < 0
    width = np.where(resid > 0, b - lo, hi - b)
    free = ~point.fixed
    exact = hi == lo  # b_i = hi_i for every feasible profile: no term (g_i may be inf there)
    gap = (float(np.sum(lam * slack)) + float(np.sum(point.lam_up[free] * (hi - b)[free]))
           + float(np.sum(point.lam_down[free] * (b - lo)[free]))
           + float(np.sum(np.abs(resid[free]) * width[free]))
           + float(np.sum(np.abs(grad[~free & ~exact]) * (hi - lo)[~free & ~exact])))
    return gap * point.t_ref


def warm_up() -> None:
    """Compile the barrier method's functions (or load them from numba's cache) on a tiny
    problem, so the first alpha plan of a process does not pay for it (the service's worker
    warm-up calls this; its plan is too simple to need the barrier method)."""
    ds = np.full(2, 0.1)
    ones = np.ones((2, 1))
    rows = PairRows(c0=ones.copy(), c1=ones.copy(), d=ones.copy())
    lo, hi = np.full(3, 0.01), np.full(3, 0.5)
    point = barrier_point(ds, rows, lo, hi, np.full(3, 0.4))
    if point is not None:
        duality_gap(ds, rows, lo, hi, point)
