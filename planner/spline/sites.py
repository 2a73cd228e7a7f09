"""The route's sites: the points the spline is fitted to, and the edits made to them.

The sites are the route's cell centres with the start, the key points and the goal put in
exactly, parametrised by their cumulative chord u (m). A key point at the end of a dead end
(the way there and the way back closer than a U-turn needs) is either passed in a teardrop loop
(:func:`teardrop`, :func:`replace_sites`) or given up, and then the spur's sites leave the fit
(:func:`spur_cut`, :func:`leave_out`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from trackplan.planner.errors import InvalidInput

__all__ = [
    "MERGE_EPS",
    "Clearance",
    "Sites",
    "chord_parameter",
    "leave_out",
    "replace_sites",
    "route_sites",
    "spur",
    "spur_cut",
    "teardrop",
    "v_teardrop",
]

# (n, 2) world m -> (n,) m to the nearest obstacle
Clearance = Callable[[np.ndarray], np.ndarray]

MERGE_EPS = 1e-6  # m: consecutive route sites closer than this are one site


@dataclass(frozen=True)
class Sites:
    """The fit's data: xy (m, 2) world m, start first, goal last; u (m,) their cumulative
    chord, m; kp_site (n_kp,) the site of each key point."""

    xy: np.ndarray
    u: np.ndarray
    kp_site: np.ndarray


def chord_parameter(xy: np.ndarray) -> np.ndarray:
    """Cumulative chord length (m,) m of the points xy (m, 2), 0 at the first."""
    return np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))


def _check_route(grid_xy: np.ndarray, wi: np.ndarray, n_kp: int) -> None:
    k = grid_xy.shape[0]
    if k < 1:
        raise InvalidInput("the grid path is empty", field="grid_path")
    if wi.size != n_kp + 2:
        raise InvalidInput(
            f"waypoint_index has {wi.size} entries, expected {n_kp + 2} "
            "(start, every key point, goal)"
        )
    if wi[0] != 0 or wi[-1] != k - 1 or np.any(np.diff(wi) < 0):
        raise InvalidInput(
            f"waypoint_index must rise from 0 to {k - 1} (the grid path's ends), got {wi.tolist()}"
        )


def route_sites(grid_xy: np.ndarray, waypoint_index: np.ndarray, key_points_xy: np.ndarray,
                start_xy: Sequence[float] | np.ndarray,
                goal_xy: Sequence[float] | np.ndarray) -> Sites:
    """Cell centres grid_xy (k, 2) m with the start, the key points (n_kp, 2) and the goal put
    in EXACTLY at their cells (waypoint_index (n_kp + 2,) into grid_xy), consecutive duplicates
    merged."""
    grid_xy = np.asarray(grid_xy, dtype=float).reshape(-1, 2)
    kps = np.asarray(key_points_xy, dtype=float).reshape(-1, 2)
    wi = np.asarray(waypoint_index, dtype=int).ravel()
    _check_route(grid_xy, wi, kps.shape[0])
    exact = [np.asarray(start_xy, float)] + list(kps) + [np.asarray(goal_xy, float)]
    if not all(np.all(np.isfinite(p)) for p in exact) or not np.all(np.isfinite(grid_xy)):
        raise InvalidInput("start, goal, key points and grid path must be finite")
    pieces = [exact[0][None, :]]
    wp_pos = [0]
    n = 1
    for j in range(1, wi.size):
        cells = grid_xy[wi[j - 1] + 1 : wi[j]]
        pieces.append(cells)
        n += cells.shape[0]
        pieces.append(exact[j][None, :])
        wp_pos.append(n)
        n += 1
    xy = np.concatenate(pieces)
    step = np.hypot(*np.diff(xy, axis=0).T)
    keep = np.concatenate(([True], step > MERGE_EPS))
    new_index = np.cumsum(keep) - 1
    xy = xy[keep]
    wp_site = new_index[np.asarray(wp_pos)]
    if xy.shape[0] < 2:
        raise InvalidInput(
            f"start {tuple(exact[0])} and goal {tuple(exact[-1])} coincide and no key point "
            "lies between them: there is no path to smooth",
            field="goal",
        )
    # the merged runs at the ends keep the exact start and goal
    xy[0] = exact[0]
    xy[-1] = exact[-1]
    return Sites(xy=xy, u=chord_parameter(xy), kp_site=wp_site[1:-1])


def spur(xy: np.ndarray, k: int, gap: float, limit: int = 4000,
         tree: cKDTree | None = None) -> tuple[int, int]:
    """The sites lo < k < hi of the out-and-back spur ending at site k of xy (m, 2): going back
    from k and forward from k, the stretch where the way out and the way back stay within
    ``gap`` m (each way looked along for at most ``limit`` sites).

    ``tree`` optionally a k-d tree of all of xy (for many calls on the same sites): then
    only the sites near the spur are looked at, with the same result."""
    if tree is not None:
        return k - _lane_run(xy, tree, k, -1, gap, limit), k + _lane_run(xy, tree, k, 1, gap,
                                                                         limit)
    a = xy[max(0, k - limit) : k + 1][::-1]  # k, k-1, ...
    b = xy[k : k + limit + 1]  # k, k+1, ...
    # the spur is where the lanes are close, excluding the trivial match near k itself
    if b.shape[0] > 1:
        back = cKDTree(b[1:]).query(a, k=1, distance_upper_bound=gap)[0] < gap
    else:
        back = np.zeros(a.shape[0], bool)
    if a.shape[0] > 1:
        fwd = cKDTree(a[1:]).query(b, k=1, distance_upper_bound=gap)[0] < gap
    else:
        fwd = np.zeros(b.shape[0], bool)
    nb = int(np.argmin(back)) if not back.all() else a.shape[0] - 1
    nf = int(np.argmin(fwd)) if not fwd.all() else b.shape[0] - 1
    return k - nb, k + nf


def _lane_run(xy: np.ndarray, tree: cKDTree, k: int, step: int, gap: float,
              limit: int) -> int:
    """How many sites :func:`spur` walks from k in direction step (-1 back, +1 forward)
    before a site has no site of the other way (k + 1 .. k + limit forward, k - limit .. k - 1
    back) within ``gap``, via the k-d tree ``tree`` of all of xy.

    The walk is tested in blocks doubling in length. For each block, the other way's sites
    within gap (and a hair, from the tree's ball query) are the only ones that can be
    within gap; the test itself is spur's own (a k-d tree query on them, strict < gap), so
    the answer is the same to the last bit."""
    m = xy.shape[0]
    lo, hi = (k + 1, min(m - 1, k + limit)) if step < 0 else (max(0, k - limit), k - 1)
    last = min(k, limit) if step < 0 else min(m - 1 - k, limit)  # the walk's last index
    start, block = 0, 16
    while start <= last:
        stop = min(last, start + block - 1)
        pts = xy[k + step * np.arange(start, stop + 1)]
        near = np.zeros(pts.shape[0], dtype=bool)
        if hi >= lo:
            cand = np.unique(np.concatenate(
                [np.asarray(c, dtype=np.int64) for c in
                 tree.query_ball_point(pts, gap * (1 + 1e-9) + 1e-12)] + [np.zeros(0, np.int64)]))
            cand = cand[(cand >= lo) & (cand <= hi)]
            if cand.size:
                near = cKDTree(xy[cand]).query(pts, k=1, distance_upper_bound=gap)[0] < gap
        if not near.all():
            return start + int(np.argmin(near))
        start, block = stop + 1, 2 * block
    return last

def spur_cut(sites: Sites, k: int, kept: np.ndarray, clearance: Clearance, clear_min: float,
             gaps: Sequence[float], ds: float) -> tuple[int, int]:
    """The sites lo <= k <= hi bounding the stretch of the spur ending at site k to leave out:
    for the first of ``gaps`` (m, widest first) whose cut leaves a chord from lo to hi at least
    ``clear_min`` (m) from obstacles (sampled every ``ds`` m); the spur stops short of the
    ``kept`` key points' sites. (k - 1, k + 1), only site k left out, when no gap gives a clear
    chord."""
    for gap in gaps:
        lo, hi = spur(sites.xy, k, gap)
        lo = max([lo, *kept[kept < k].tolist()])
        hi = min([hi, *kept[kept > k].tolist()])
        if hi - lo <= 1:
            return k - 1, k + 1
        a, b = sites.xy[lo], sites.xy[hi]
        n = int(math.ceil(math.hypot(*(b - a)) / ds)) + 2
        chord = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        if np.all(np.asarray(clearance(chord), dtype=float) >= clear_min):
            return lo, hi
    return k - 1, k + 1


def _arc(cx: float, cy: float, R: float, a0: float, a1: float, n: int) -> np.ndarray:
    """(n, 2) points of the circle of radius R about (cx, cy) from angle a0 to a1 (rad)."""
    a = np.linspace(a0, a1, n)
    return np.column_stack((cx + R * np.cos(a), cy + R * np.sin(a)))


def _teardrop_pieces(R: float, step: float) -> list[np.ndarray]:
    """The teardrop's four arcs (each (n_i, 2), in its local frame, see :func:`teardrop`),
    points about ``step`` m apart; consecutive pieces share no point."""
    xe = (1.0 + math.sqrt(3.0)) * R
    n60 = max(3, int(math.ceil(R * math.pi / 3.0 / step)) + 1)
    n150 = max(5, int(math.ceil(R * 5.0 * math.pi / 6.0 / step)) + 1)
    d2r = math.pi / 180.0
    return [_arc(xe, R, R, -90 * d2r, -150 * d2r, n60),  # off the lane, turning right
            _arc(R, 0.0, R, 30 * d2r, 180 * d2r, n150)[1:],  # left, round to K
            _arc(R, 0.0, R, 180 * d2r, 330 * d2r, n150)[1:],  # and on round
            _arc(xe, -R, R, 150 * d2r, 90 * d2r, n60)[1:]]  # back onto the lane


def teardrop(sites: Sites, k: int, R: float, res: float, clearance: Clearance,
             clear_min: float, kept: np.ndarray
             ) -> tuple[int, int, np.ndarray, int] | None:
    """A teardrop loop of radius R (m) through the key point at site k, the end of a dead end.

    In the frame with K at the origin and x back along the spur's lane: the circle of radius R
    about (R, 0) (K is its far end, passed across the lane), entered and left by arcs of radius
    R about ((1 + sqrt 3) R, +-R), tangent to the lane at ((1 + sqrt 3) R, 0) and to the
    circle. (lo, hi, xy (n, 2), at): the route's sites lo < j < hi give way to the loop's
    points xy, spaced about ``res`` (m), K being xy[at]; None when the lanes there are not one
    lane (way in and out more than 2.5 cells apart, or bent), a ``kept`` key point's site is
    inside, or a point of the loop is closer than ``clear_min`` (m) to an obstacle."""
    u, xy = sites.u, sites.xy
    xe = (1.0 + math.sqrt(3.0)) * R
    lo = int(np.searchsorted(u, u[k] - xe, side="right")) - 1
    hi = int(np.searchsorted(u, u[k] + xe, side="left"))
    if lo < 0 or hi > u.size - 1 or np.any((kept > lo) & (kept < hi) & (kept != k)):
        return None
    K = xy[k]
    if math.dist(xy[lo], xy[hi]) > 2.5 * res:
        return v_teardrop(sites, k, R, res, clearance, clear_min, kept)
    d = 0.5 * (xy[lo] + xy[hi]) - K
    if np.hypot(*d) < 0.8 * xe:
        return None
    d = d / np.hypot(*d)
    nrm = np.array([-d[1], d[0]])

    def world(local: np.ndarray) -> np.ndarray:
        return K + local[:, :1] * d + local[:, 1:] * nrm

    fine = world(np.vstack(_teardrop_pieces(R, 0.25 * res)))
    if np.any(np.asarray(clearance(fine), dtype=float) < clear_min):
        return None
    parts = _teardrop_pieces(R, res)
    local = np.vstack(parts)
    at = parts[0].shape[0] + parts[1].shape[0] - 1  # the last point of the second piece: K
    local[at] = 0.0
    # the loop's ends are the lane's point ~ lo/hi: leave them to the route's sites
    return lo, hi, world(local[1:-1]), at - 1


# A V-shaped dead end (way in and way out straight lines meeting at the key point) is looped
# when its lanes part at most this angle (rad): the spur test (lanes within a U-turn's width
# for twice that length) lets through V's of up to ~15 degrees.
V_LOOP_ANGLE = math.radians(30.0)


def _v_teardrop_pieces(R: float, beta: float, step: float) -> tuple[list[np.ndarray], float]:
    """The V teardrop's four arcs (see :func:`v_teardrop`) in its local frame, points about
    ``step`` m apart (consecutive pieces share no point), and t (m): how far along each lane
    from K the loop leaves it."""
    cb, sb = math.cos(beta), math.sin(beta)
    t = R * cb + R * math.sqrt(cb * cb - 2.0 * sb + 2.0)
    c1 = np.array([t * cb - R * sb, t * sb + R * cb])  # the entry arc's centre
    phi = math.atan2(c1[1], c1[0] - R)  # where the circle about (R, 0) meets the entry arc
    a_lane = beta - 0.5 * math.pi  # the entry arc's angle at the lane
    a_touch = phi - math.pi  # ... and where it meets the circle (clockwise from a_lane)
    sweep_in = (a_lane - a_touch) % (2.0 * math.pi)

    def n(length: float) -> int:
        return max(3, int(math.ceil(length / step)) + 1)

    n_in, n_half = n(R * sweep_in), n(R * (math.pi - phi))
    c2 = np.array([c1[0], -c1[1]])
    return [_arc(c1[0], c1[1], R, a_lane, a_lane - sweep_in, n_in),
            _arc(R, 0.0, R, phi, math.pi, n_half)[1:],
            _arc(R, 0.0, R, math.pi, 2.0 * math.pi - phi, n_half)[1:],
            _arc(c2[0], c2[1], R, -a_touch, -a_touch - sweep_in, n_in)[1:]
            ], t


def v_teardrop(sites: Sites, k: int, R: float, res: float, clearance: Clearance,
               clear_min: float, kept: np.ndarray
               ) -> tuple[int, int, np.ndarray, int] | None:
    """:func:`teardrop` where the way in and the way out are two straight lanes meeting at K
    at a small angle 2 beta (a V, such as the any-angle route's taut string makes at a key
    point it must go to and come back from): in the frame with K at the origin, x along the
    V's bisector and the way in on the +y side, the circle of radius R about (R, 0), entered
    and left by arcs of radius R tangent to each lane and to the circle. Same result; None
    also when the lanes part wider than V_LOOP_ANGLE or are not straight to within a cell."""
    u, xy = sites.u, sites.xy
    K = xy[k]
    xe = (1.0 + math.sqrt(3.0)) * R
    ends = [int(np.searchsorted(u, u[k] - xe, side="right")) - 1,
            int(np.searchsorted(u, u[k] + xe, side="left"))]
    a, b = (xy[j] - K for j in ends)
    if min(np.hypot(*a), np.hypot(*b)) < 0.8 * xe:
        return None
    a, b = a / np.hypot(*a), b / np.hypot(*b)
    beta = 0.5 * math.acos(max(-1.0, min(1.0, float(a @ b))))
    if not 1e-9 < beta <= 0.5 * V_LOOP_ANGLE:
        return None
    parts, t = _v_teardrop_pieces(R, beta, res)
    lo = int(np.searchsorted(u, u[k] - t, side="right")) - 1
    hi = int(np.searchsorted(u, u[k] + t, side="left"))
    if lo < 0 or hi > u.size - 1 or np.any((kept > lo) & (kept < hi) & (kept != k)):
        return None
    for lane, span in ((a, xy[lo:k]), (b, xy[k + 1:hi + 1])):
        off = span - K
        if np.max(np.abs(off[:, 0] * lane[1] - off[:, 1] * lane[0])) > res:
            return None  # the lane bends before the loop leaves it
    d = (a + b) / np.hypot(*(a + b))
    nrm = a - (a @ d) * d
    nrm = nrm / np.hypot(*nrm)

    def world(local: np.ndarray) -> np.ndarray:
        return K + local[:, :1] * d + local[:, 1:] * nrm

    fine = world(np.vstack(_v_teardrop_pieces(R, beta, 0.25 * res)[0]))
    if np.any(np.asarray(clearance(fine), dtype=float) < clear_min):
        return None
    local = np.vstack(parts)
    at = parts[0].shape[0] + parts[1].shape[0] - 1  # the last point of the second piece: K
    local[at] = 0.0
    return lo, hi, world(local[1:-1]), at - 1


def replace_sites(sites: Sites, lo: int, hi: int, new_xy: np.ndarray, k: int,
                  new_k: int) -> Sites:
    """The sites with lo + 1 .. hi - 1 replaced by new_xy (n, 2) m (the key point at site k,
    which lies in that range, moves to new_k), re-parametrised."""
    xy = np.vstack((sites.xy[: lo + 1], new_xy, sites.xy[hi:]))
    shift = new_xy.shape[0] - (hi - lo - 1)
    kp = np.where(sites.kp_site >= hi, sites.kp_site + shift, sites.kp_site)
    kp = np.where(sites.kp_site == k, new_k, kp)
    xy[new_k] = sites.xy[k]  # exactly K
    return Sites(xy=xy, u=chord_parameter(xy), kp_site=kp)


def leave_out(sites: Sites, lo: int, hi: int, kept: np.ndarray) -> tuple[Sites, np.ndarray]:
    """The sites without lo + 1 .. hi - 1, re-parametrised (a parameter stretch with no way to
    go would be a cusp), and the (m,) mask of the sites kept. ``kept`` key points' sites stay."""
    m = sites.u.size
    keep = np.ones(m, dtype=bool)
    keep[lo + 1 : hi] = False
    if math.dist(sites.xy[lo], sites.xy[hi]) < MERGE_EPS:
        # the way out leaves from the way in's cell: one site of the two
        fixed = {0, m - 1, *np.asarray(kept).tolist()}
        if hi not in fixed:
            keep[hi] = False
        elif lo not in fixed:
            keep[lo] = False
    new_index = np.cumsum(keep) - 1
    xy = sites.xy[keep]
    return Sites(xy=xy, u=chord_parameter(xy), kp_site=new_index[sites.kp_site]), keep
