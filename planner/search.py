"""Optimal 8-connected grid search (A*) and the start -> key points -> goal route.

:func:`astar` works on a bare boolean array in that array's own (row, col) index frame, as
docs/api.md fixes it; :func:`route` works in world coordinates on an
:class:`~trackplan.planner.maps.OccupancyGrid` and its inflated (lethal) mask, leg by leg.

Move rules (the MovingAI benchmark's): 8 neighbours, step length 1 straight and sqrt(2)
diagonal, and a diagonal move only when both orthogonal neighbours it passes are free (no
corner cutting). The heuristic is the octile distance, which is exact on an empty grid and
therefore admissible and consistent, so the first time the goal leaves the open list its
g-score is optimal.

Optional step costs: with a ``cost`` array (float, >= 0, the grid's shape) a step from cell
a to cell b costs ``length * (1 + (cost[a] + cost[b]) / 2)``. The multiplier is >= 1, so the
octile heuristic stays admissible and consistent, and the mean of the two ends makes the
cost symmetric (a path costs the same in both directions).

The hot loop is compiled with numba and works on flat cell indices. Its working memory is a
fixed set of arrays of one entry per cell, allocated up front by the Python wrapper
(:data:`BYTES_PER_CELL` bytes per cell, 30): g-scores (float64), an indexed binary heap with
decrease-key (per entry its f float64, its g as float32 for tie-breaking, its cell int32; per
cell its heap position int32), the direction each cell was entered from (uint8) and its state
(uint8: unseen, open, closed). Only the state array is zeroed; the others are read only where
the state says they were written, so untouched pages of ``np.empty`` never cost physical
memory. The kernel releases the GIL, so threads can search in parallel: :func:`route`
searches its segments at once on up to the process's cores where their working memory
together stays under :data:`PARALLEL_SEARCH_BYTES` (the answers, expansions and errors are
those of the segment-by-segment search).
"""

from __future__ import annotations

import concurrent.futures
import math
import os
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from trackplan.planner.errors import (
    DeadlineExceeded,
    GoalBlocked,
    InvalidInput,
    KeyPointBlocked,
    NoPath,
    PointBlocked,
    StartBlocked,
    TrackplanError,
)

SQRT2 = math.sqrt(2.0)

# Working arrays per cell: g float64; the heap's f float64, g float32 (for tie-breaking without
# a second memory access) and cell int32; each cell's heap position int32; entry direction
# uint8; state uint8.
BYTES_PER_CELL = 8 + 8 + 4 + 4 + 4 + 1 + 1

# Two f-scores closer than this (relative) count as equal, and the larger g then wins (ties
# broken toward the goal). Without costs every f is a + b*sqrt(2) with integers a, b below
# the grid's diameter; two different such values differ by more than ~1/(3 b) (> 3e-5 for
# b < 1e4), while summation rounding stays near 1e-12 relative, so 1e-11 separates real
# differences from rounding noise and keeps the search exactly optimal.
_TIE_RTOL = 1e-11

# Kernel status codes.
_FOUND, _NO_PATH, _DEADLINE = 0, 1, 2
_UNSEEN, _OPEN, _CLOSED = 0, 1, 2


@dataclass(frozen=True, eq=False)
class SearchResult:
    """An optimal grid path.

    cells: int64, shape (k, 2), (row, col) from start to goal inclusive (k = 1 when
        start == goal).
    length: path length in cells, 1 per straight step and sqrt(2) per diagonal step (the
        geometric length even when a cost array was used).
    cost: the weighted cost that was minimised; equals ``length`` without a cost array.
    expansions: number of cells whose neighbours were examined (the goal is not expanded).
    """

    cells: np.ndarray
    length: float
    cost: float
    expansions: int


@dataclass(frozen=True, eq=False)
class Route:
    """A grid path through the start, the key points in order, and the goal.

    cells: int64, shape (k, 2), (row, col) of the joined legs; a leg's first cell is not
        repeated where it joins the previous leg.
    xy: float64, shape (k, 2), world coordinates (m) of the cell centres.
    waypoint_index: int64, shape (n_key_points + 2,), index into ``cells`` of the start,
        each key point and the goal (non-decreasing; equal for zero-length legs).
    length: path length in m (geometric, sum of the legs).
    expansions: total A* expansions over all legs.
    """

    cells: np.ndarray
    xy: np.ndarray
    waypoint_index: np.ndarray
    length: float
    expansions: int


# --------------------------------------------------------------------------- kernel


# Indices below are unsigned (np.uint64) where it matters: numba then skips the code that
# handles negative (wrap-around) indices on every array access, about 20 % of the loop.
_ONE = np.uint64(1)


@njit(cache=True, inline="always")
def _before(fa, ga, fb, gb):
    """Heap order: smaller f first; on equal f (to rounding) the larger g, i.e. nearer the
    goal. Branch-free, as the heap descent's direction is unpredictable. ``fb`` is always a
    real entry's f, so the tolerance stays finite when ``fa`` is the +inf sentinel."""
    d = fa - fb
    tol = _TIE_RTOL * (1.0 + abs(fb))
    return (d < -tol) | ((abs(d) <= tol) & (ga > gb))


@njit(cache=True)
def _sift_up(i, f, gk, cell, heap_f, heap_g, heap_i, pos):
    """Place the entry (f, gk, cell) at heap slot i or above it."""
    i = np.uint64(i)
    while i > 0:
        p = (i - _ONE) >> _ONE
        if not _before(f, gk, heap_f[p], heap_g[p]):
            break
        heap_f[i] = heap_f[p]
        heap_g[i] = heap_g[p]
        moved = heap_i[p]
        heap_i[i] = moved
        pos[np.uint64(moved)] = i
        i = p
    heap_f[i] = f
    heap_g[i] = gk
    heap_i[i] = cell
    pos[np.uint64(cell)] = i


@njit(cache=True)
def _sift_down(size, f, gk, cell, heap_f, heap_g, heap_i, pos):
    """Refill the root after a pop with the entry (f, gk, cell), Floyd's way: walk the hole
    down to a leaf along the better child (one comparison per level; slot ``size`` holds
    +inf so a lone left child needs no test), then sift the entry up from there."""
    size = np.uint64(size)
    i = np.uint64(0)
    child = _ONE
    while child < size:
        right = child + _ONE
        child += np.uint64(_before(heap_f[right], heap_g[right], heap_f[child], heap_g[child]))
        heap_f[i] = heap_f[child]
        heap_g[i] = heap_g[child]
        moved = heap_i[child]
        heap_i[i] = moved
        pos[np.uint64(moved)] = i
        i = child
        child = i + i + _ONE
    _sift_up(i, f, gk, cell, heap_f, heap_g, heap_i, pos)


@njit(cache=True)
def _octile(r, c, gr, gc):
    dr = abs(r - gr)
    dc = abs(c - gc)
    if dr < dc:
        return (dc - dr) + 1.4142135623730951 * dr
    return (dr - dc) + 1.4142135623730951 * dc


@njit(cache=True, inline="always")
def _direction_rule(kind, c, s, mx, my, rules):
    """(allowed, added cost per unit length) of a move along the unit vector (mx, my) at a
    cell with direction rule ``kind`` (planner/zones.py's codes) and direction (c, s)."""
    dot = mx * c + my * s
    if kind == 0:
        return True, 0.0
    if kind == 1:  # DIRECTED SOFT: a cost against the direction
        return True, rules[0] * max(0.0, -dot)
    if kind == 2:  # DIRECTED RESTRICTED: never against it
        return dot > rules[1], 0.0
    if kind == 3:  # DIRECTED STRICT: only along it
        return dot >= rules[2], 0.0
    if kind == 4:  # BIDIRECTED SOFT: a cost across the axis
        return True, rules[0] * math.sqrt(max(0.0, 1.0 - dot * dot))
    return abs(dot) >= rules[2], 0.0  # BIDIRECTED RESTRICTED: along the axis only


@njit(cache=True, inline="always")
def _move_weight(length, a, b, use_cost, cost, use_dir, dkind, dcos, dsin, mx, my, rules):
    """(allowed, weight) of the move of ``length`` cells from flat cell a to b along the unit
    vector (mx, my): the length, scaled by the mean clearance cost of both cells with
    ``use_cost``; with ``use_dir`` the direction rules of both cells may forbid it or add
    their SOFT cost (see :func:`_direction_rule`)."""
    w = length
    if use_cost:
        w *= 1.0 + 0.5 * (cost[a] + cost[b])
    if use_dir:
        ok_a, extra_a = _direction_rule(dkind[a], dcos[a], dsin[a], mx, my, rules)
        ok_b, extra_b = _direction_rule(dkind[b], dcos[b], dsin[b], mx, my, rules)
        if not (ok_a and ok_b):
            return False, 0.0
        w += length * 0.5 * (extra_a + extra_b)
    return True, w


@njit(cache=True, nogil=True)
def _kernel(occ, cost, use_cost, width, start, goal, max_exp,
            g, heap_f, heap_g, heap_i, pos, came, state, dkind, dcos, dsin, use_dir, rules):
    """A* over flat indices of the row-major grid ``occ`` (bool, flat); returns
    (status, expansions). The heap arrays have one slot more than there are cells (the
    +inf sentinel); ``state`` must come in zeroed (all unseen). With ``use_dir`` the
    per-cell direction rules (dkind, dcos, dsin, flat; rules = (soft weight, restricted
    minimum cosine, strict minimum cosine)) judge every move at both of its cells."""
    n = occ.size
    height = n // width
    gr = goal // width
    gcol = goal - gr * width
    # Direction codes (stored in ``came``): 4 straight moves, then 4 diagonal ones. The flat
    # offsets are unsigned: adding a "negative" one wraps around to the right index.
    dr = (1, -1, 0, 0, 1, 1, -1, -1)
    dc = (0, 0, 1, -1, 1, -1, 1, -1)
    off = (np.uint64(width), np.uint64(-width), np.uint64(1), np.uint64(-1),
           np.uint64(width + 1), np.uint64(width - 1), np.uint64(1 - width),
           np.uint64(-1 - width))
    step = (1.0, 1.0, 1.0, 1.0, 1.4142135623730951, 1.4142135623730951,
            1.4142135623730951, 1.4142135623730951)
    # unit vector of each move in the grid frame (x along the columns, y along the rows)
    h = 0.7071067811865476
    mx = (0.0, 0.0, 1.0, -1.0, h, -h, h, -h)
    my = (1.0, -1.0, 0.0, 0.0, h, h, -h, -h)
    target = np.uint64(goal)

    g[np.uint64(start)] = 0.0
    state[np.uint64(start)] = _OPEN
    heap_f[0] = _octile(start // width, start % width, gr, gcol)
    heap_g[0] = 0.0
    heap_i[0] = start
    heap_f[1] = np.inf
    pos[np.uint64(start)] = 0
    size = 1
    expansions = 0
    free = np.zeros(8, dtype=np.bool_)
    while size > 0:
        cur = np.uint64(heap_i[0])
        size -= 1
        if size > 0:
            last_f = heap_f[size]
            heap_f[size] = np.inf
            _sift_down(size, last_f, heap_g[size], heap_i[size], heap_f, heap_g, heap_i, pos)
        state[cur] = _CLOSED
        if cur == target:
            return _FOUND, expansions
        if expansions >= max_exp:
            return _DEADLINE, expansions
        expansions += 1

        r = np.int64(cur) // width
        c = np.int64(cur) - r * width
        gcur = g[cur]
        # A diagonal needs both of the orthogonal neighbours it passes free (no corner cut).
        free[0] = r + 1 < height and not occ[cur + off[0]]
        free[1] = r > 0 and not occ[cur + off[1]]
        free[2] = c + 1 < width and not occ[cur + off[2]]
        free[3] = c > 0 and not occ[cur + off[3]]
        free[4] = free[0] and free[2] and not occ[cur + off[4]]
        free[5] = free[0] and free[3] and not occ[cur + off[5]]
        free[6] = free[1] and free[2] and not occ[cur + off[6]]
        free[7] = free[1] and free[3] and not occ[cur + off[7]]
        for d in range(8):
            if not free[d]:
                continue
            nb = cur + off[d]
            s = state[nb]
            if s == _CLOSED:
                continue
            ok, w = _move_weight(step[d], cur, nb, use_cost, cost, use_dir, dkind, dcos, dsin,
                                 mx[d], my[d], rules)
            if not ok:
                continue
            gn = gcur + w
            if s == _UNSEEN:
                g[nb] = gn
                came[nb] = d
                state[nb] = _OPEN
                size += 1
                heap_f[size] = np.inf
                _sift_up(size - 1, gn + _octile(r + dr[d], c + dc[d], gr, gcol), gn,
                         np.int64(nb), heap_f, heap_g, heap_i, pos)
            elif gn < g[nb]:
                g[nb] = gn
                came[nb] = d
                _sift_up(pos[nb], gn + _octile(r + dr[d], c + dc[d], gr, gcol), gn,
                         np.int64(nb), heap_f, heap_g, heap_i, pos)
    return _NO_PATH, expansions


@njit(cache=True, nogil=True)
def _trace(came, width, start, goal):
    """Walk the entry directions back from the goal: (k, 2) int64 (row, col), start first,
    and the number of diagonal steps."""
    dr = (1, -1, 0, 0, 1, 1, -1, -1)
    dc = (0, 0, 1, -1, 1, -1, 1, -1)
    k = 1
    cur = goal
    while cur != start:
        d = came[cur]
        cur -= dr[d] * width + dc[d]
        k += 1
    out = np.empty((k, 2), dtype=np.int64)
    cur = goal
    diagonal = 0
    for i in range(k - 1, -1, -1):
        r = cur // width
        out[i, 0] = r
        out[i, 1] = cur - r * width
        if i > 0:
            d = came[cur]
            if d >= 4:
                diagonal += 1
            cur -= dr[d] * width + dc[d]
    return out, diagonal


# --------------------------------------------------------------------------- astar


def _cell(point: Any, name: str) -> tuple[int, int]:
    try:
        arr = np.asarray(point)
        ok = arr.shape == (2,) and np.issubdtype(arr.dtype, np.integer)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InvalidInput(f"{name} must be a (row, col) pair of ints, got {point!r}", field=name)
    return int(arr[0]), int(arr[1])


def _blocked_cell(kind: type[PointBlocked], name: str, cell: tuple[int, int],
                  occupied: np.ndarray) -> PointBlocked:
    """The error for a start or goal cell outside the array or on a blocked cell; x, y are
    the column and row (the array's own frame), nearest_free in cells."""
    r, c = cell
    h, w = occupied.shape
    found = _nearest_free_cells(occupied, cell)
    nearest = None if found is None else found[1]
    point = None if found is None else (float(found[0][1]), float(found[0][0]))
    tail = ("" if found is None else
            f"; the nearest free cell is (row, col) = ({found[0][0]}, {found[0][1]}), "
            f"{found[1]:.2f} cells away")
    if not (0 <= r < h and 0 <= c < w):
        what, where = f"is outside the {h}x{w} array", "outside"
    else:
        what, where = "is on a blocked cell", "obstacle"
    return kind(f"{name} (row, col) = ({r}, {c}) {what}{tail}",
                x=float(c), y=float(r), nearest_free=nearest, nearest_free_point=point,
                inside=where, field=name)


def _nearest_free_cells(occupied: np.ndarray,
                        cell: tuple[int, int]) -> tuple[tuple[int, int], float] | None:
    free = np.argwhere(~occupied)
    if free.size == 0:
        return None
    d2 = ((free - np.asarray(cell)) ** 2).sum(axis=1)
    j = int(np.argmin(d2))
    return (int(free[j, 0]), int(free[j, 1])), float(np.sqrt(d2[j]))


def _check_cost(cost: Any, shape: tuple[int, int]) -> np.ndarray:
    cost = np.asarray(cost)
    if cost.shape != shape:
        raise InvalidInput(f"cost has shape {cost.shape}, the grid {shape}", field="cost")
    if not np.issubdtype(cost.dtype, np.floating) or cost.dtype not in (np.float32, np.float64):
        cost = cost.astype(np.float64)
    if not np.isfinite(cost).all() or (cost < 0).any():
        raise InvalidInput("cost must be finite and >= 0 everywhere", field="cost")
    return np.ascontiguousarray(cost).ravel()


def _direction_arrays(directions: Any, shape: tuple[int, int]
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's flat direction arrays and rule constants (1-entry dummies without)."""
    from trackplan.planner import zones

    rules = np.array([zones.SOFT_WEIGHT, zones.RESTRICTED_MIN_COS,
                      math.cos(zones.STRICT_TOLERANCE) - 1e-9])
    if directions is None:
        return np.zeros(1, np.uint8), np.zeros(1), np.zeros(1), rules
    if directions.kind.shape != shape:
        raise InvalidInput(f"directions have shape {directions.kind.shape}, the grid {shape}",
                           field="directions")
    return (np.ascontiguousarray(directions.kind, dtype=np.uint8).ravel(),
            np.ascontiguousarray(directions.cos, dtype=np.float64).ravel(),
            np.ascontiguousarray(directions.sin, dtype=np.float64).ravel(), rules)


def astar(
    occupied: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    cost: np.ndarray | None = None,
    max_expansions: int | None = None,
    directions: Any = None,
) -> SearchResult:
    """Optimal 8-connected path on ``occupied`` from ``start`` to ``goal`` (both (row, col)).

    occupied: bool, shape (rows, cols); True is blocked. cost: optional float array of the
    same shape, >= 0, scaling each step by ``1 + (cost[a] + cost[b]) / 2``. max_expansions:
    raise :class:`DeadlineExceeded` rather than expand more cells than this. directions:
    optional :class:`~trackplan.planner.zones.DirectionField` of the same shape: a move is
    allowed only where the rules of both its cells allow it, and each adds half its SOFT
    cost (>= 0, so the heuristic stays admissible).

    Raises StartBlocked / GoalBlocked (outside the array or blocked; x, y are the column and
    row, ``nearest_free`` in cells, ``nearest_free_point`` its (column, row)), NoPath,
    DeadlineExceeded, InvalidInput.
    """
    occ = np.asarray(occupied)
    if occ.ndim != 2 or occ.size == 0:
        raise InvalidInput(f"occupied must be a non-empty 2-D array, got shape {occ.shape}",
                           field="occupied")
    occ = np.ascontiguousarray(occ, dtype=np.bool_)
    height, width = occ.shape
    s = _cell(start, "start")
    t = _cell(goal, "goal")
    for kind, name, cell in ((StartBlocked, "start", s), (GoalBlocked, "goal", t)):
        r, c = cell
        if not (0 <= r < height and 0 <= c < width) or occ[r, c]:
            raise _blocked_cell(kind, name, cell, occ)
    if max_expansions is None:
        budget = np.iinfo(np.int64).max
    elif isinstance(max_expansions, int | np.integer) and max_expansions >= 0:
        budget = int(max_expansions)
    else:
        raise InvalidInput(f"max_expansions must be an int >= 0 or None, got {max_expansions!r}",
                           field="max_expansions")
    use_cost = cost is not None
    flat_cost = _check_cost(cost, occ.shape) if use_cost else np.zeros(1, dtype=np.float64)

    n = occ.size
    if n >= np.iinfo(np.int32).max:
        raise InvalidInput(f"occupied has {n} cells; the search indexes at most 2**31 - 2",
                           field="occupied")
    g = np.empty(n, dtype=np.float64)
    heap_f = np.empty(n + 1, dtype=np.float64)
    heap_g = np.empty(n + 1, dtype=np.float32)
    heap_i = np.empty(n + 1, dtype=np.int32)
    pos = np.empty(n, dtype=np.int32)
    came = np.empty(n, dtype=np.uint8)
    state = np.zeros(n, dtype=np.uint8)
    si = s[0] * width + s[1]
    ti = t[0] * width + t[1]
    dkind, dcos, dsin, rules = _direction_arrays(directions, occ.shape)
    status, expansions = _kernel(occ.ravel(), flat_cost, use_cost, width, si, ti, budget,
                                 g, heap_f, heap_g, heap_i, pos, came, state,
                                 dkind, dcos, dsin, directions is not None, rules)
    if status == _DEADLINE:
        raise DeadlineExceeded(
            f"A* from {s} to {t} (row, col) stopped after max_expansions = {budget} expansions",
            field="max_expansions")
    if status == _NO_PATH:
        raise NoPath(f"no path from (row, col) = {s} to {t}: the goal is not reachable "
                     f"({expansions} cells reachable)")
    cells, diagonal = _trace(came, width, si, ti)
    straight = len(cells) - 1 - diagonal
    length = straight + SQRT2 * diagonal
    return SearchResult(cells=cells, length=float(length),
                        cost=float(g[ti]) if use_cost else float(length),
                        expansions=int(expansions))


# --------------------------------------------------------------------------- route


class SegmentMemo:
    """The A* results of one plan's route segments, so that a plan that searches the same
    segment again (the dead-end alternative splits the route into other legs; a leg is
    fitted again with held headings) pays for it once.

    Keyed by the identity of the arrays searched on and the two end cells. The memo holds a
    reference to every array it keyed by, so no id is reused while it lives; make one per
    plan (the arrays of a cached costmap are fine: they are not written). Only successful
    searches are kept: a NoPath or DeadlineExceeded is raised again by searching again, as
    is a DeadlineExceeded for a budget below the expansions the kept search needed.
    """

    def __init__(self) -> None:
        self._results: dict[tuple[int, int, int, tuple[int, int], tuple[int, int]],
                            SearchResult] = {}
        self._held: list[Any] = []

    def astar(self, occupied: np.ndarray, start: tuple[int, int], goal: tuple[int, int], *,
              cost: np.ndarray | None = None, max_expansions: int | None = None,
              directions: Any = None) -> SearchResult:
        """:func:`astar`, or the result of the same search earlier in this memo's plan."""
        key = (id(occupied), id(cost), id(directions), (int(start[0]), int(start[1])),
               (int(goal[0]), int(goal[1])))
        found = self._results.get(key)
        if found is None or (max_expansions is not None and found.expansions > max_expansions):
            # searching again gives the same answer, or the same DeadlineExceeded for a
            # smaller budget than the search needed
            found = astar(occupied, start, goal, cost=cost, max_expansions=max_expansions,
                          directions=directions)
            self._held.extend((occupied, cost, directions))
            self._results[key] = found
        return found




def _world_point(point: Any, name: str) -> tuple[float, float]:
    """(x, y) in m of a pair, an (x, y, theta) triple, or an object with ``x`` and ``y``."""
    try:
        if hasattr(point, "x") and hasattr(point, "y"):
            values = np.array([point.x, point.y], dtype=float)
        else:
            values = np.asarray(point, dtype=float)
            ok_shape = values.ndim == 1 and len(values) in (2, 3)
            values = values[:2] if ok_shape else np.array([np.nan, np.nan])
        ok = bool(np.isfinite(values).all())
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InvalidInput(f"{name} must be a finite (x, y) point in m, got {point!r}", field=name)
    return float(values[0]), float(values[1])


def _describe(name: str, xy: tuple[float, float]) -> str:
    """``the start at (x, y)``, ``the goal at ...`` or ``key_points[i] at ...`` (m)."""
    where = f"at ({xy[0]:.2f}, {xy[1]:.2f})"
    return f"the {name} {where}" if name in ("start", "goal") else f"{name} {where}"


def _nearest_free_m(grid: Any, lethal: np.ndarray,
                    xy: tuple[float, float]) -> tuple[tuple[float, float], float] | None:
    """The non-lethal cell centre nearest ``xy`` (world, m) and its distance in m, or None
    when every cell is lethal (error path only)."""
    free = np.argwhere(~lethal)
    if free.size == 0:
        return None
    centres = np.asarray(grid.cell_to_world(free), dtype=float).reshape(-1, 2)
    d = np.hypot(centres[:, 0] - xy[0], centres[:, 1] - xy[1])
    j = int(np.argmin(d))
    return (float(centres[j, 0]), float(centres[j, 1])), float(d[j])


def _where_blocked(grid: Any, cell: np.ndarray, in_map: bool,
                   distance: np.ndarray | None) -> str:
    """``"outside"`` the map, in an ``"obstacle"`` (a blocked cell: the costmap's distance
    is 0 there, or without it the grid's ``occupied``), or only in the ``"inflation"``."""
    if not in_map:
        return "outside"
    r, c = int(cell[0]), int(cell[1])
    if distance is not None:
        return "obstacle" if distance[r, c] <= 0 else "inflation"
    occupied = getattr(grid, "occupied", None)
    unknown = getattr(grid, "unknown", None)
    blocked = (occupied is not None and bool(occupied[r, c])) or (
        unknown is not None and bool(unknown[r, c]))
    return "obstacle" if blocked else "inflation"


_WHERE = {"outside": "is outside the map", "obstacle": "is in an obstacle",
          "inflation": "is free but within the robot radius of an obstacle (the inflation)"}


def _check_route_points(grid: Any, lethal: np.ndarray, named: list, cells: np.ndarray,
                        inside: np.ndarray, distance: np.ndarray | None) -> None:
    """StartBlocked, GoalBlocked or KeyPointBlocked for the first of the route's ``named``
    points ((name, (x, y) m) pairs, at ``cells``, ``inside`` the map or not) that lies off
    the map or in a lethal cell, with where it lies and the nearest free point."""
    for j, (name, p) in enumerate(named):
        if inside[j] and not lethal[cells[j, 0], cells[j, 1]]:
            continue
        found = _nearest_free_m(grid, lethal, p)
        where = _where_blocked(grid, cells[j], bool(inside[j]), distance)
        point, dist = found if found is not None else (None, None)
        tail = ("" if found is None else
                f"; the nearest free point is ({found[0][0]:.2f}, {found[0][1]:.2f}), "
                f"{found[1]:.2f} m away")
        msg = f"{_describe(name, p)} {_WHERE[where]}{tail}"
        x, y = float(p[0]), float(p[1])
        kind: type[PointBlocked] = {"start": StartBlocked, "goal": GoalBlocked}.get(
            name, KeyPointBlocked)
        extra: dict[str, Any] = {"index": j - 1} if kind is KeyPointBlocked else {"field": name}
        raise kind(msg, x=x, y=y, nearest_free=dist, nearest_free_point=point, inside=where,
                   **extra)


# The segments of a route are searched at once on up to this many threads (the kernel releases
# the GIL), where their working memory together stays under PARALLEL_SEARCH_BYTES: a route
# across a warehouse takes about half the wall time on two cores; a map too large for two
# searches' working memory at once is searched one segment at a time.
PARALLEL_SEARCH_BYTES = 256 * 2**20
_POOL_LOCK = threading.Lock()
_POOLS: dict[int, concurrent.futures.ThreadPoolExecutor] = {}  # by thread count
# a forked child (a worker process) cannot use its parent's threads: it makes its own pools
os.register_at_fork(after_in_child=_POOLS.clear)


_THREADS: list[int | None] = [None]  # limit_search_threads's value


def limit_search_threads(threads: int | None) -> None:
    """Search at most ``threads`` segments of a route at once in this process (None: as many
    as its cores). A process that is one of a pool sized to the cores (the service's
    workers) sets 1: its neighbours already keep every core busy, and more threads than
    cores only slow every plan down."""
    if threads is not None and threads < 1:
        raise ValueError("threads must be >= 1 or None")
    _THREADS[0] = threads


def _search_threads(segments: int, cells: int) -> int:
    """How many segments to search at once: up to the cores this process may use (or its
    limit_search_threads), within PARALLEL_SEARCH_BYTES of working memory."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        cores = os.cpu_count() or 1
    if _THREADS[0] is not None:
        cores = min(cores, _THREADS[0])
    return max(1, min(segments, cores, PARALLEL_SEARCH_BYTES // max(1, cells * BYTES_PER_CELL)))


def _searched_ahead(search: Any, occupied: np.ndarray, segments: list, *, cost: Any,
                    max_expansions: int | None, directions: Any
                    ) -> dict[int, SearchResult | TrackplanError]:
    """Each segment's search (a SearchResult, or the NoPath / DeadlineExceeded it raised)
    with the whole budget, run concurrently by segment index; {} when one thread would do
    (the caller then searches segment by segment, stopping at the first failure). A
    DeadlineExceeded with the whole budget, or a NoPath, is final for any smaller budget."""
    threads = _search_threads(len(segments), int(occupied.size))
    if threads < 2:
        return {}

    def one(segment: tuple) -> SearchResult | TrackplanError:
        try:
            return search(occupied, *segment, cost=cost, max_expansions=max_expansions,
                          directions=directions)
        except (NoPath, DeadlineExceeded) as exc:
            return exc

    with _POOL_LOCK:
        pool = _POOLS.get(threads)
        if pool is None:
            pool = _POOLS[threads] = concurrent.futures.ThreadPoolExecutor(
                max_workers=threads, thread_name_prefix="trackplan-search")
    return dict(enumerate(pool.map(one, segments)))


def route(
    grid: Any,
    lethal: np.ndarray,
    start_xy: Any,
    goal_xy: Any,
    key_points_xy: Any = (),
    *,
    cost: np.ndarray | None = None,
    max_expansions: int | None = None,
    distance: np.ndarray | None = None,
    directions: Any = None,
    memo: SegmentMemo | None = None,
) -> Route:
    """Optimal grid route start -> each key point in order -> goal, in world coordinates.

    grid: a :class:`~trackplan.planner.maps.OccupancyGrid` (only its world <-> cell conversions,
    ``in_bounds`` and ``resolution`` are used). lethal: bool, the grid's shape, True where
    the robot may not be (obstacles inflated by its radius). start_xy, goal_xy: (x, y) in m
    (a pair or an object with ``x`` and ``y``); key_points_xy: a sequence of such points.
    cost: optional step-cost array (see :func:`astar`). max_expansions: budget for the whole
    route, over all legs. distance: optional, the costmap's distance (m) from each cell to
    the nearest blocked cell (0 on one); read only to say whether a blocked route point is in
    an obstacle or only in the inflation (without it, the grid's ``occupied`` and
    ``unknown`` say). directions: optional per-cell direction rules (see :func:`astar`).
    memo: optional :class:`SegmentMemo` of this plan: a segment searched before on the same
    arrays is not searched again (the answer is the same; its expansions are charged to
    ``max_expansions`` as if it were).

    Raises StartBlocked, GoalBlocked, KeyPointBlocked(index=i) for a point outside the map or
    in a lethal cell (message with its world coordinates, whether it lies in an obstacle or
    the inflation, and the nearest free cell centre with its distance; the same as the
    attributes ``inside``, ``nearest_free_point``, ``nearest_free``); NoPath(leg=i) naming
    both ends of the unreachable leg; DeadlineExceeded.
    """
    lethal = np.ascontiguousarray(np.asarray(lethal), dtype=np.bool_)
    shape = tuple(getattr(grid, "shape", lethal.shape))
    if lethal.ndim != 2 or lethal.shape != shape:
        raise InvalidInput(f"lethal has shape {lethal.shape}, the map {shape}", field="lethal")
    named = [("start", _world_point(start_xy, "start"))]
    named += [(f"key_points[{i}]", _world_point(p, f"key_points[{i}]"))
              for i, p in enumerate(() if key_points_xy is None else key_points_xy)]
    named.append(("goal", _world_point(goal_xy, "goal")))

    xy = np.array([p for _, p in named], dtype=float)
    cells = np.asarray(grid.world_to_cell(xy), dtype=np.int64).reshape(-1, 2)
    inside = np.asarray(grid.in_bounds(cells), dtype=bool).reshape(-1)
    _check_route_points(grid, lethal, named, cells, inside, distance)

    search = memo.astar if memo is not None else astar
    segments = [(tuple(cells[k]), tuple(cells[k + 1])) for k in range(len(named) - 1)]
    ahead = _searched_ahead(search, lethal, segments, cost=cost,
                            max_expansions=max_expansions, directions=directions)
    budget = max_expansions
    pieces = [cells[:1]]
    waypoint_index = [0]
    length = 0.0
    expansions = 0
    for leg, (a, b) in enumerate(segments):
        try:
            res = ahead.get(leg)
            if isinstance(res, TrackplanError):
                raise res
            if res is None or (budget is not None and res.expansions > budget):
                # not searched ahead, or over what is left of the budget: as astar fails
                res = search(lethal, a, b, cost=cost, max_expansions=budget,
                             directions=directions)
        except NoPath:
            raise NoPath(f"no path from {_describe(*named[leg])} to "
                         f"{_describe(*named[leg + 1])}", leg=leg,
                         field=named[leg + 1][0]) from None
        except DeadlineExceeded:
            raise DeadlineExceeded(
                f"the route ran out of its A* budget (max_expansions = {max_expansions}) on "
                f"the leg from {_describe(*named[leg])} to {_describe(*named[leg + 1])}",
                field="max_expansions") from None
        expansions += res.expansions
        if budget is not None:
            budget -= res.expansions
        pieces.append(res.cells[1:])
        waypoint_index.append(waypoint_index[-1] + len(res.cells) - 1)
        length += res.length
    joined = np.concatenate(pieces, axis=0)
    return Route(
        cells=joined,
        xy=np.asarray(grid.cell_to_world(joined), dtype=float).reshape(-1, 2),
        waypoint_index=np.asarray(waypoint_index, dtype=np.int64),
        length=float(length * grid.resolution),
        expansions=int(expansions),
    )
