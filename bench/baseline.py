"""A textbook A* with :mod:`heapq`, the benchmark's baseline. Never used by the product.

The same problem as :func:`planner.search.astar`: 8 neighbours, no corner cutting, octile
heuristic, optional step-cost multiplier ``1 + (cost[a] + cost[b]) / 2``, ties toward the goal
(heap entries ``(f, -g, cell)``). Written the usual way: Python lists for g and parents, lazy
deletion of stale heap entries, a ``bytearray`` of closed flags.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

SQRT2 = math.sqrt(2.0)


def astar_heapq(
    occupied: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    cost: np.ndarray | None = None,
) -> tuple[float, float, int]:
    """(path length in cells, minimised cost, expansions); raises LookupError when there is
    no path."""
    height, width = occupied.shape
    occ = occupied.ravel().tolist()
    c = cost.ravel().tolist() if cost is not None else None
    n = height * width
    s = start[0] * width + start[1]
    t = goal[0] * width + goal[1]
    gr, gc = goal

    g = [math.inf] * n
    parent = [-1] * n
    closed = bytearray(n)
    g[s] = 0.0
    dr0, dc0 = abs(start[0] - gr), abs(start[1] - gc)
    heap = [(abs(dr0 - dc0) + SQRT2 * min(dr0, dc0), -0.0, s)]
    expansions = 0
    while heap:
        _, _, cur = heapq.heappop(heap)
        if closed[cur]:
            continue
        closed[cur] = 1
        if cur == t:
            break
        expansions += 1
        r, col = divmod(cur, width)
        up = r + 1 < height and not occ[cur + width]
        down = r > 0 and not occ[cur - width]
        right = col + 1 < width and not occ[cur + 1]
        left = col > 0 and not occ[cur - 1]
        moves = []
        if up:
            moves.append((1, 0, 1.0))
        if down:
            moves.append((-1, 0, 1.0))
        if right:
            moves.append((0, 1, 1.0))
        if left:
            moves.append((0, -1, 1.0))
        if up and right:
            moves.append((1, 1, SQRT2))
        if up and left:
            moves.append((1, -1, SQRT2))
        if down and right:
            moves.append((-1, 1, SQRT2))
        if down and left:
            moves.append((-1, -1, SQRT2))
        for dr, dc, step in moves:
            nb = cur + dr * width + dc
            if occ[nb] or closed[nb]:
                continue
            w = step if c is None else step * (1.0 + 0.5 * (c[cur] + c[nb]))
            gn = g[cur] + w
            if gn < g[nb]:
                g[nb] = gn
                parent[nb] = cur
                hr, hc = abs(r + dr - gr), abs(col + dc - gc)  # octile heuristic, inlined
                h = hr - hc + SQRT2 * hc if hr > hc else hc - hr + SQRT2 * hr
                heapq.heappush(heap, (gn + h, -gn, nb))
    else:
        raise LookupError(f"no path from {start} to {goal}")
    length = 0.0
    cur = t
    while cur != s:
        p = parent[cur]
        length += SQRT2 if abs(cur - p) not in (1, width) else 1.0
        cur = p
    return length, g[t], expansions
