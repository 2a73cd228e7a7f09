"""The timing NLP with alpha_max on the nodes the reachability pass may have placed wrong.

The reachability pass (:mod:`.reach`) drives most nodes at the largest b any feasible profile
allows there (its interval's upper end, :func:`.reach.marginal_sets`; 96 % of the nodes on
the synthetic warehouse's alpha variant, all of them on the AWS plan). The time decreases in
every b, so those nodes are usually where the optimum has them too: they are fixed, and IPOPT
solves the others ("free": those below their upper end, FREE_MARGIN neighbours on either side,
and the runs of nodes tied to them by rows active at the warm start), each within a trust box
around the warm start. The problem is convex, so the solution is the optimum of the whole
problem when it touches no trust bound and the KKT conditions hold at the fixed nodes too: at
each, the Lagrangian's gradient must push b up against its upper bound (its multiplier >= 0,
the rows' multipliers taken from the solve, to KKT_RTOL). Otherwise the touched boxes grow and
the fixed nodes that break KKT are freed, and the round is solved again (ACTIVE_ROUNDS at
most; then the caller solves the whole problem). With every node at its upper end the warm
start is the optimum (the pointwise largest feasible profile) and nothing is solved.

The reduced NLP packs the free nodes' runs into one chain of M nodes (M from PACKED_SIZES, so
the cached solvers are few): each run with its fixed neighbour at either end, the runs joined
by segments of zero length, the chain padded with fixed nodes. A fixed node is a variable held
at 1 whose b and sqrt(b) come from parameters, so nothing evaluates sqrt(b) at rest. Only the
rows of the packed segments that their node boxes do not imply are carried
(:func:`.reach.needed_rows`, exact): at a fixed node the box is a point, and in a trust box
most rows cannot bind.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from trackplan.planner.timing.reach import PairRows, segment_needed_rows

# Chain lengths the packed solvers are built for (a longer chain takes the whole NLP).
PACKED_SIZES = (32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024, 1536, 2048, 3072, 4096)
# Rows per packed segment the solvers carry (the fewest that hold the segment needing most).
PACKED_SLOTS = (1, 2, 3, 4, 6, 9, 12, 17)
# Rounds of growing trust boxes and freeing fixed nodes before giving up.
ACTIVE_ROUNDS = 4
# A fixed node whose Lagrangian gradient pushes b down by more than KKT_RTOL of the
# objective's own push up is freed (IPOPT's multipliers are accurate to its tolerance).
KKT_RTOL = 1e-2
# The first round frees the nodes below their upper ends and FREE_MARGIN neighbours on either
# side (the optimum also slows down a few nodes ahead of where the greedy pass had to: on the
# synthetic warehouse's alpha variant up to 6); each fixed node that breaks KKT is freed with
# FREE_GROWTH neighbours on either side.
FREE_MARGIN = 4
FREE_GROWTH = 8
# A solution that breaks a row by more than this (relative; IPOPT relaxes the bounds by 1e-9)
# is not taken.
ROW_RTOL = 1e-7
# A row this close (relative) to its bound at the warm start ties its segment's two nodes.
ACTIVE_RTOL = 1e-6
# The free nodes move within TRUST_RADIUS (relative) of the warm start; a solution on a
# trust bound (within TRUST_TOUCH of the box's width) is solved again in a box TRUST_GROWTH
# times as wide there.
TRUST_RADIUS = 0.02
TRUST_GROWTH = 10.0
TRUST_TOUCH = 1e-4
# A warm-start node this close (relative) to its interval's upper end is fixed there.
AT_UPPER_RTOL = 1e-9


def build_packed(m: int, q: int, ipopt: dict[str, object]) -> ca.Function:
    """The packed NLP over m nodes and m - 1 segments with q row slots each, as a CasADi
    nlpsol. x (m,) = b / b_ref at free nodes, 1 at fixed ones. p = [free (m), beta (m),
    root (m), ds (m - 1), b_ref, t_ref, w0 ((m - 1) q), w1 ((m - 1) q)]: a fixed node's b
    is beta and its sqrt(b) root; each row is w0 b_k + w1 b_{k+1} (b in m^2/s^2)."""
    x = ca.SX.sym("x", m)
    free = ca.SX.sym("free", m)
    beta = ca.SX.sym("beta", m)
    root_fixed = ca.SX.sym("root", m)
    ds = ca.SX.sym("ds", m - 1)
    b_ref = ca.SX.sym("b_ref")
    t_ref = ca.SX.sym("t_ref")
    w0 = ca.SX.sym("w0", m - 1, q)
    w1 = ca.SX.sym("w1", m - 1, q)
    b = free * (b_ref * x) + (1 - free) * beta
    root = free * ca.sqrt(b_ref * x) + (1 - free) * root_fixed
    f = ca.sum1(2.0 * ds / (root[:-1] + root[1:])) / t_ref
    g = ca.vec(w0 * ca.repmat(b[:-1], 1, q) + w1 * ca.repmat(b[1:], 1, q))
    p = ca.vertcat(free, beta, root_fixed, ds, b_ref, t_ref, ca.vec(w0), ca.vec(w1))
    opts: dict[str, Any] = {"print_time": False, "calc_lam_p": False, "ipopt": ipopt}
    return ca.nlpsol(f"timing_packed_{m}_{q}", "ipopt", {"x": x, "p": p, "f": f, "g": g}, opts)


@dataclass(frozen=True)
class Packed:
    """One packed problem: node (M,) the path node of each chain node (-1: padding), free
    (M,) bool, seg (M-1,) the path segment of each chain segment (-1: a joint), the rows
    (row (M-1, q) the path row of each slot, -1 unused), t_ref s (the packed segments'
    mean time at the warm start, the objective's unit) and the solver's arguments."""

    node: np.ndarray
    free: np.ndarray
    seg: np.ndarray
    row: np.ndarray
    q: int
    t_ref: float
    args: dict[str, np.ndarray]


def _runs(free: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of every run of consecutive True in free."""
    edges = np.diff(np.concatenate([[0], free.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def row_values(rows: PairRows, b: np.ndarray) -> np.ndarray:
    """(N, P): the largest of each point's two rows, over its bound (<= 1: held), at b."""
    value = (rows.c0 * b[:-1, None] + rows.c1 * b[1:, None]) / rows.d
    return np.maximum(value[:, 0::2], value[:, 1::2])


def pack(ds: np.ndarray, rows: PairRows, lo: np.ndarray, hi: np.ndarray, b_warm: np.ndarray,
         free: np.ndarray, b_ref: float) -> Packed | None:
    """The packed problem of the free nodes (free (N+1,) bool) between lo and hi, the other
    nodes at b_warm, carrying the rows the boxes do not imply; None if the chain is longer
    than PACKED_SIZES allows."""
    n = ds.size
    node_list: list[int] = []
    seg_list: list[int] = []
    for first, last in _runs(free):
        a, z = max(first - 1, 0), min(last + 1, n)
        if node_list:
            seg_list.append(-1)
        node_list += list(range(a, z + 1))
        seg_list += list(range(a, z))
    size = next((s for s in PACKED_SIZES if s >= len(node_list)), None)
    if size is None or not node_list:
        return None
    node = np.full(size, -1)
    node[:len(node_list)] = node_list
    seg = np.full(size - 1, -1)
    seg[:len(seg_list)] = seg_list
    real = node >= 0
    used = seg >= 0
    seg_ds = np.zeros(size - 1)
    seg_ds[used] = ds[seg[used]]
    is_free = np.zeros(size, dtype=bool)
    is_free[real] = free[node[real]]
    beta = np.ones(size)
    beta[real] = np.where(is_free[real], 1.0, b_warm[node[real]])
    box_lo = np.where(is_free, 0.0, beta)
    box_hi = box_lo.copy()
    box_lo[real & is_free] = lo[node[real & is_free]]
    box_hi[real & is_free] = hi[node[real & is_free]]
    # the packed segments' rows, and which of them the node boxes do not imply
    sub = PairRows(rows.c0[seg[used]], rows.c1[seg[used]], rows.d[seg[used]])
    left = np.flatnonzero(used)
    keep = segment_needed_rows(sub, box_lo[left], box_hi[left], box_lo[left + 1],
                               box_hi[left + 1])
    point = keep[:, 0::2] | keep[:, 1::2]
    count = int(np.max(np.count_nonzero(point, axis=1))) if point.size else 0
    q = next(c for c in PACKED_SLOTS if c >= max(count, 1))
    order = np.argsort(~point, axis=1, kind="stable")[:, :q]
    take = np.take_along_axis
    slot_used = take(point, order, axis=1)
    d = take(sub.d[:, 0::2], order, axis=1)
    w0 = np.zeros((size - 1, q))
    w1 = np.zeros((size - 1, q))
    glo = np.full((size - 1, q), -1.0)
    ghi = np.full((size - 1, q), 1.0)
    row = np.full((size - 1, q), -1)
    w0[used] = np.where(slot_used, take(sub.c0[:, 0::2], order, axis=1) / d, 0.0)
    w1[used] = np.where(slot_used, take(sub.c1[:, 0::2], order, axis=1) / d, 0.0)
    # a kept row keeps only its needed sides; an unused slot is the zero row in [-1, 1]
    # (a row without bounds would make IPOPT's KKT matrix singular)
    glo[used] = np.where(slot_used & ~take(keep[:, 1::2], order, axis=1), -np.inf, -1.0)
    ghi[used] = np.where(slot_used & ~take(keep[:, 0::2], order, axis=1), np.inf, 1.0)
    row[used] = np.where(slot_used, order, -1)
    # the objective is the packed segments' time over their mean time at the warm start, so
    # each node's gradient is of order 1 and IPOPT's absolute tolerances are relative to it
    b_chain = np.where(real, b_warm[np.maximum(node, 0)], 1.0)
    pair = np.sqrt(b_chain[:-1]) + np.sqrt(b_chain[1:])
    t_ref = max(float(np.sum(2.0 * seg_ds[pair > 0] / pair[pair > 0])), 1e-12) / max(
        int(np.count_nonzero(used)), 1)
    x0 = np.ones(size)
    x0[is_free] = np.clip(b_warm[node[is_free]], box_lo[is_free], box_hi[is_free]) / b_ref
    lbx = np.where(is_free, box_lo / b_ref, 1.0)
    ubx = np.where(is_free, box_hi / b_ref, 1.0)
    p = np.concatenate([is_free.astype(float), beta, np.sqrt(beta), seg_ds, [b_ref, t_ref],
                        w0.ravel(order="F"), w1.ravel(order="F")])
    args = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": glo.ravel(order="F"),
            "ubg": ghi.ravel(order="F")}
    return Packed(node=node, free=is_free, seg=seg, row=row, q=q, t_ref=t_ref, args=args)


def unpack(packed: Packed, x: np.ndarray, b_warm: np.ndarray, b_ref: float) -> np.ndarray:
    """The path's b (N+1,): the solution at the free nodes, b_warm elsewhere."""
    b = b_warm.copy()
    free = packed.free
    b[packed.node[free]] = x[free] * b_ref
    return b


def kkt_breaks(packed: Packed, ds: np.ndarray, rows: PairRows, b: np.ndarray,
               lam_g: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """(N+1,) bool: the fixed nodes (fixed (N+1,) bool, each at its interval's upper end)
    where the Lagrangian's gradient does not push b up, at the solution b (N+1,) with the
    packed rows' multipliers lam_g (CasADi's, for g rows in column-major slot order)."""
    root = np.sqrt(b)
    pair = root[:-1] + root[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        term = -ds / (pair**2)  # d/db_i of 2 ds / (sqrt b_i + sqrt b_j) is term / sqrt(b_i)
        grad = np.zeros(b.size)
        grad[:-1] += term / root[:-1]
        grad[1:] += term / root[1:]
    grad /= packed.t_ref
    push = np.abs(grad)  # the objective's own push up, the scale of the test
    lam = np.asarray(lam_g, dtype=float).reshape(packed.row.shape, order="F")
    seg, row = packed.seg, packed.row
    for k in range(seg.size):
        i = seg[k]
        if i < 0:
            continue
        for j in range(packed.q):
            r = row[k, j]
            if r < 0 or lam[k, j] == 0.0:
                continue
            c0, c1, d = rows.c0[i, 2 * r], rows.c1[i, 2 * r], rows.d[i, 2 * r]
            grad[i] += lam[k, j] * c0 / d
            grad[i + 1] += lam[k, j] * c1 / d
    # the multiplier of the upper bound b_i <= hi_i is -grad, >= 0 at a KKT point
    out = fixed & np.isfinite(grad) & (grad > KKT_RTOL * push)
    return out


def solve_active(ds: np.ndarray, rows: PairRows, lo: np.ndarray, hi: np.ndarray,
                 b_warm: np.ndarray, b_ref: float, solver_for,
                 ) -> tuple[np.ndarray, str, bool, int, float] | None:
    """(b (N+1,), status, success, iterations, solve time s) of the rounds, or None when they
    do not certify an optimum (the chain grew too long, a row broke, or ACTIVE_ROUNDS ran
    out). solver_for(m, q) gives the cached packed solver; it is called under the caller's
    lock.

    Each round solves the packed NLP over the free nodes, each within its trust box (the
    warm start -+ TRUST_RADIUS, cut by its interval). The answer is a solution that touches
    no trust bound (so it is optimal among the free nodes: the problem is convex) with KKT
    holding at every fixed node; otherwise the touched boxes grow, the fixed nodes that
    break KKT are freed with their neighbours, and the round is solved again."""
    movable = hi > lo * (1 + AT_UPPER_RTOL) + 1e-300
    # nodes tied by rows active at the warm start move together
    tied = np.any(row_values(rows, b_warm) >= 1.0 - ACTIVE_RTOL, axis=1)
    free = _spread(_dilate(movable & (b_warm < hi * (1 - AT_UPPER_RTOL)), FREE_MARGIN),
                   tied) & movable
    reach = np.maximum(b_warm, np.min(hi[hi > 0]) if np.any(hi > 0) else 1.0)
    radius = np.full(b_warm.size, TRUST_RADIUS)
    spent, iterations = 0.0, 0
    for _ in range(ACTIVE_ROUNDS):
        if not np.any(free):
            # every node at the largest b any feasible profile allows: the optimum
            return b_warm.copy(), "reachability_optimal", True, iterations, spent
        tlo = np.maximum(lo, b_warm - radius * reach)
        thi = np.minimum(hi, b_warm + radius * reach)
        packed = pack(ds, rows, tlo, thi, b_warm, free, b_ref)
        if packed is None:
            return None
        solver = solver_for(packed.node.size, packed.q)
        t0 = time.perf_counter()
        out = solver(**packed.args)
        spent += time.perf_counter() - t0
        stats = solver.stats()
        iterations += int(stats.get("iter_count", 0))
        status = str(stats.get("return_status", "unknown"))
        b = np.clip(unpack(packed, np.asarray(out["x"]).ravel(), b_warm, b_ref), lo, hi)
        if not bool(stats.get("success", False)):
            return b, status, False, iterations, spent
        if np.any(row_values(rows, b) > 1.0 + ROW_RTOL):
            return None
        width = thi - tlo
        touched = free & (((thi < hi) & (thi - b <= TRUST_TOUCH * width))
                          | ((tlo > lo) & (b - tlo <= TRUST_TOUCH * width)))
        breaks = kkt_breaks(packed, ds, rows, b, np.asarray(out["lam_g"]).ravel(),
                            movable & ~free)
        if not np.any(breaks) and not np.any(touched):
            return b, status, True, iterations, spent
        radius[_dilate(touched, FREE_GROWTH)] *= TRUST_GROWTH
        free = free | (_spread(_dilate(breaks, FREE_GROWTH), tied) & movable)
    return None


def _dilate(mask: np.ndarray, k: int) -> np.ndarray:
    """mask (n,) bool with every True spread to k neighbours on either side."""
    out = mask.copy()
    for j in range(1, k + 1):
        out[:-j] |= mask[j:]
        out[j:] |= mask[:-j]
    return out


def _spread(mask: np.ndarray, tied: np.ndarray) -> np.ndarray:
    """mask (N+1,) bool spread over the runs of nodes joined by tied (N,) segments."""
    comp = np.concatenate([[0], np.cumsum(~tied)])
    return np.isin(comp, comp[mask])
