"""The time no curvature-limited robot can beat: a taut string driven bang-coast-bang.

An oracle independent of the planner's search and fitter, used by ``python -m bench quality``
and by the geometry tests. Given the lethal mask of a costmap (cells whose centre is closer
than the robot's radius to an obstacle), it builds

1. the shortest route over the mask's free cells with 16-neighbour moves (the 8 king moves and
   the 8 knight moves), no corner cutting: a move is legal only when every cell its
   centre-to-centre segment passes through is free, leg by leg through the passed key points;
2. its taut string: line-of-sight shortcutting (the segment between two vertices is kept when
   samples every 1/8 cell along it lie in free cells), key points kept as fixed vertices, so
   the polyline hugs the obstacle corners;
3. the bang-coast-bang time of the polyline's length at v_max and a_max with given boundary
   speeds, ignoring every corner. No robot with a curvature limit reaches it.

Turning is reported as the sum of |heading change| at the polyline's vertices (rad), the
polyline's counterpart of the integral of |kappa| ds along a smooth path.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

# 16-neighbour moves (d_row, d_col); cells each move's segment crosses besides its ends.
_MOVES = np.array(
    [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1),
     (1, 2), (2, 1), (-1, 2), (-2, 1), (1, -2), (2, -1), (-1, -2), (-2, -1)],
    dtype=np.int64,
)


def _crossed_cells() -> np.ndarray:
    """(16, 2, 2) int: for each move the two intermediate cells its segment passes through.

    A diagonal (dr, dc) touches the corner shared with (dr, 0) and (0, dc): both must be free
    (no corner cutting). A knight move (1, 2) runs through (0, 1) and (1, 1); the others follow
    by symmetry. Straight moves cross nothing (their entries repeat the end cell).
    """
    out = np.zeros((16, 2, 2), dtype=np.int64)
    for m, (dr, dc) in enumerate(_MOVES):
        if abs(dr) + abs(dc) == 1:
            out[m] = [(dr, dc), (dr, dc)]
        elif abs(dr) == 1 and abs(dc) == 1:
            out[m] = [(dr, 0), (0, dc)]
        elif abs(dc) == 2:
            out[m] = [(0, dc // 2), (dr, dc // 2)]
        else:
            out[m] = [(dr // 2, 0), (dr // 2, dc)]
    return out


_CROSSED = _crossed_cells()


@njit(cache=True)
def _search16(free, start, goal, moves, crossed):  # pragma: no cover - compiled
    """A* with the Euclidean heuristic (admissible for these moves); returns the cell path
    (k, 2) from start to goal, or an empty array when none exists."""
    rows, cols = free.shape
    n = rows * cols
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    s = start[0] * cols + start[1]
    t = goal[0] * cols + goal[1]
    g[s] = 0.0
    heap = [(0.0, s)]
    while len(heap) > 0:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == t:
            break
        r, c = u // cols, u % cols
        for m in range(moves.shape[0]):
            rr, cc = r + moves[m, 0], c + moves[m, 1]
            if rr < 0 or cc < 0 or rr >= rows or cc >= cols or not free[rr, cc]:
                continue
            ok = True
            for j in range(2):
                ar, ac = r + crossed[m, j, 0], c + crossed[m, j, 1]
                if not free[ar, ac]:
                    ok = False
            if not ok:
                continue
            v = rr * cols + cc
            if closed[v]:
                continue
            step = math.sqrt(moves[m, 0] ** 2 + moves[m, 1] ** 2)
            if g[u] + step < g[v]:
                g[v] = g[u] + step
                parent[v] = u
                h = math.sqrt((rr - goal[0]) ** 2 + (cc - goal[1]) ** 2)
                heapq.heappush(heap, (g[v] + h, v))
    if not closed[t]:
        return np.zeros((0, 2), dtype=np.int64)
    k = 0
    v = t
    while v != -1:
        k += 1
        v = parent[v]
    out = np.zeros((k, 2), dtype=np.int64)
    v = t
    for i in range(k - 1, -1, -1):
        out[i, 0], out[i, 1] = v // cols, v % cols
        v = parent[v]
    return out


@njit(cache=True)
def _visible(free, a, b, step):  # pragma: no cover - compiled
    """True when every sample ``step`` cells apart on segment a-b (cell coordinates, cell
    (r, c) spans [r-0.5, r+0.5] x [c-0.5, c+0.5]) lies in a free cell."""
    dr, dc = b[0] - a[0], b[1] - a[1]
    length = math.sqrt(dr * dr + dc * dc)
    n = int(math.ceil(length / step)) + 1
    rows, cols = free.shape
    for i in range(n + 1):
        f = i / n
        r = int(math.floor(a[0] + f * dr + 0.5))
        c = int(math.floor(a[1] + f * dc + 0.5))
        if r < 0 or c < 0 or r >= rows or c >= cols or not free[r, c]:
            return False
    return True


@njit(cache=True)
def _taut(free, pts, step):  # pragma: no cover - compiled
    """Indices of the greedy line-of-sight shortcut of polyline ``pts`` (k, 2): from each
    kept vertex, the last vertex still visible before the first hidden one."""
    k = pts.shape[0]
    keep = [0]
    i = 0
    while i < k - 1:
        j = i + 1
        while j + 1 < k and _visible(free, pts[i], pts[j + 1], step):
            j += 1
        keep.append(j)
        i = j
    return np.array(keep, dtype=np.int64)


@dataclass(frozen=True)
class TautRoute:
    """The taut-string route through the route points.

    xy: (k, 2) m, the polyline's vertices in world coordinates (start, corners, key points,
    goal). length: m. turning: rad, the sum of |heading change| at the interior vertices.
    """

    xy: np.ndarray
    length: float
    turning: float


def taut_route(lethal: np.ndarray, points_rc: list[tuple[int, int]], resolution: float,
               origin_xy: tuple[float, float]) -> TautRoute:
    """The taut string through ``points_rc`` ((row, col) cells: start, key points, goal) on
    the free cells of ``lethal`` ((rows, cols) bool, True = the robot's centre may not be
    there); raises ValueError when a leg has no 16-neighbour route."""
    free = ~np.asarray(lethal, dtype=bool)
    vertices: list[np.ndarray] = []
    for leg, (a, b) in enumerate(zip(points_rc[:-1], points_rc[1:], strict=True)):
        cells = _search16(free, np.array(a, dtype=np.int64), np.array(b, dtype=np.int64),
                          _MOVES, _CROSSED)
        if cells.shape[0] == 0:
            raise ValueError(f"leg {leg}: no 16-neighbour route from {a} to {b}")
        pts = cells.astype(float)
        kept = pts[_taut(free, pts, 0.125)]
        vertices.append(kept if leg == 0 else kept[1:])
    rc = np.concatenate(vertices)
    xy = np.column_stack([origin_xy[0] + (rc[:, 1] + 0.5) * resolution,
                          origin_xy[1] + (rc[:, 0] + 0.5) * resolution])
    seg = np.diff(xy, axis=0)
    length = float(np.sum(np.hypot(seg[:, 0], seg[:, 1])))
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.angle(np.exp(1j * np.diff(heading)))
    return TautRoute(xy=xy, length=length, turning=float(np.sum(np.abs(turn))))


def bang_coast_bang(length: float, v_max: float, a_max: float | None, v_start: float,
                    v_end: float) -> float:
    """Shortest time (s) over ``length`` m with |v| <= v_max and |a| <= a_max from v_start to
    v_end (m/s), on a straight line; without a_max, length / v_max."""
    if a_max is None:
        return length / v_max
    peak = min(v_max, math.sqrt(a_max * length + 0.5 * (v_start**2 + v_end**2)))
    ramp = (2 * peak**2 - v_start**2 - v_end**2) / (2 * a_max)
    return (peak - v_start) / a_max + (peak - v_end) / a_max + max(length - ramp, 0.0) / v_max
