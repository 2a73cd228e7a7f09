"""Inflation: the robot radius and a clearance cost band around obstacles.

A disc robot of radius r centred at a point touches a blocked cell iff the point is closer
than r to that cell's SQUARE (side = resolution). So the distance used here is the exact
Euclidean distance from a point to the nearest blocked square, not the centre-to-centre
distance ``scipy.ndimage.distance_transform_edt`` returns (which overestimates it by 0.5 to
0.71 cells and would let the robot's body clip corners).

That distance is separable: from a cell centre, the per-axis gap to a square ``d`` cells away
is ``max(|d| - 1/2, 0)``, so (in quarter-cell^2 units, all integers, exact)

    D4(r, c) = min over blocked (r', c') of  g(r - r') + g(c - c'),   g(d) = (2|d| - 1)^2, g(0) = 0.

Pass 1 finds, per column, the nearest blocked row (a monotone 1-D problem, two sweeps); pass 2
is a 1-D min-plus transform along each row whose kernel is a parabola shifted by half a cell on
either side, done with the lower-envelope method of Felzenszwalb & Huttenlocher (the algorithm
behind exact EDTs) evaluated at the odd half-cell positions. Both are short compiled loops.
Pass 1's table is kept: with it :meth:`Costmap.clearance_at` gets the exact distance from ANY
point by scanning columns outward from the point's own (about 2 d / resolution columns, O(1)
each). Memory: 14 bytes per cell kept (int32 column table, bool tie flag, float32 distance and
cost, bool lethal) plus 1 byte temporary.

Outside the map counts as blocked: the grid is padded by one ring of blocked cells before the
transform, so cells within the radius of the map edge are lethal too (the robot's body must
stay on the map it was given).

The cost band follows nav2's inflation layer: ``cost = exp(-cost_scaling * (d - radius))``
for ``radius <= d <= inflation_radius`` (nav2 scales the same law to 252..0), normalised to
(0, 1]; the search multiplies its step costs by ``1 + cost``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from trackplan.planner.errors import InvalidInput, MapError
from trackplan.planner.maps import OccupancyGrid, _check_origin, _check_resolution

DEFAULT_BAND = 0.5
"""m: the cost band's width beyond the radius when ``inflation_radius`` is None."""

_TINY = float(np.finfo(np.float32).tiny)


@dataclass(frozen=True, eq=False)
class Costmap:
    """The inflated map the search and the collision checks use.

    lethal: bool (rows, cols): blocked, or the cell centre is closer than ``radius`` to a
        blocked cell's square (or to the map edge). Equivalently ``clearance_at(centre) <
        radius`` or the cell is blocked (the latter matters only for radius 0).
    cost: float32 (rows, cols): ``exp(-cost_scaling * (distance - radius))`` in (0, 1] where
        ``radius <= distance <= inflation_radius``; 0 farther away and 0 on lethal cells (they
        are never entered).
    distance: float32 (rows, cols), m: from each cell centre to the nearest blocked square or
        the map edge (0 inside blocked cells).
    resolution: m per cell. origin: (x m, y m, yaw rad) of the lower-left corner of [0, 0].
    radius: m, the robot radius the map was inflated by. inflation_radius: m, outer edge of the
        band. cost_scaling: 1/m, decay rate of the band.
    col_nearest: int32 (rows + 2, cols + 2): in the grid padded by one blocked ring, the row
        of the nearest blocked cell in each padded cell's column. col_tie: bool, same shape,
        True when another blocked cell is equally far on the other side. (None: computed from
        ``distance == 0`` on first use.) col_block_gap: int32 (rows + 2, ceil((cols + 2) /
        GAP_BLOCK)): per padded row, the least row gap, in cells, between that row's cells and
        the nearest blocked cell of any column in each block of GAP_BLOCK columns (None:
        computed with the column tables on first use); clearance_at skips a block whose gap
        and column distance together cannot beat the best found.
    search_cost: float32 (rows, cols) or None: ``cost`` with the PENALTY / PRIORITY zones'
        additions (planner/zones.py, search_costs); None without such zones.
    directions: a planner.zones.DirectionField (the DIRECTED / BIDIRECTED rules per cell) or
        None.
    zone_cells: bool (rows, cols) or None: the cells of the zones that weigh or rule the
        search (PENALTY, PRIORITY, DIRECTED, BIDIRECTED), None without such zones.
    """

    lethal: np.ndarray
    cost: np.ndarray
    distance: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    radius: float
    inflation_radius: float | None = None
    cost_scaling: float = 3.0
    col_nearest: np.ndarray | None = None
    col_tie: np.ndarray | None = None
    search_cost: np.ndarray | None = None
    col_block_gap: np.ndarray | None = None
    directions: Any = None
    zone_cells: np.ndarray | None = None

    @property
    def step_cost(self) -> np.ndarray:
        """The search's step-cost array: ``search_cost`` (the band with the zones' costs,
        planner/zones.py) when set, else ``cost``."""
        return self.cost if self.search_cost is None else self.search_cost

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return self.lethal.shape  # type: ignore[return-value]

    def clearance_at(self, xy: np.ndarray, cap: float | None = None) -> np.ndarray:
        """(n, 2) world x, y in m -> (n,) float64 m: distance to the nearest blocked square.

        Points outside the map give 0 (outside counts as blocked), as do points inside blocked
        cells. Exact up to float rounding (the squares are the cells as closed squares of
        side ``resolution``); at a cell centre it equals ``distance`` to float32 precision.
        ``cap`` (m): the distance where it is below cap, else cap (the same value to the last
        bit below it): the search for the nearest square stops at cap, so in open space a
        point costs the cap's width of columns instead of its whole clearance's.
        """
        pts = np.asarray(xy, dtype=np.float64)
        if pts.ndim == 1 and pts.shape[0] == 2:
            pts = pts.reshape(1, 2)
        if pts.size == 0:
            return np.zeros(0)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise InvalidInput(f"xy must have shape (n, 2), got {pts.shape}", field="xy")
        if not np.isfinite(pts).all():
            raise InvalidInput("xy contains a non-finite coordinate (nan or inf)", field="xy")
        if self.col_nearest is None or self.col_tie is None:
            col_nearest, col_tie = _column_tables(np.asarray(self.distance) == 0)
            object.__setattr__(self, "col_nearest", col_nearest)
            object.__setattr__(self, "col_tie", col_tie)
        if self.col_block_gap is None:
            gap = _block_gaps(self.col_nearest, GAP_BLOCK)
            gap.flags.writeable = False
            object.__setattr__(self, "col_block_gap", gap)
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = pts[:, 0] - ox, pts[:, 1] - oy
        u = (c * dx + s * dy) / self.resolution
        v = (-s * dx + c * dy) / self.resolution
        out = np.zeros(len(pts))
        limit = np.inf if cap is None else max(float(cap), 0.0) / self.resolution
        _clearance_kernel(u, v, self.col_nearest, self.col_tie, self.col_block_gap, GAP_BLOCK,
                          out, limit * limit, self.distance, 1.0 / self.resolution)
        return out * self.resolution if cap is None else np.minimum(out * self.resolution, cap)

    def nearest_free(self, cell: tuple[int, int]) -> tuple[tuple[int, int], float]:
        """The non-lethal cell whose centre is nearest the centre of ``cell`` (row, col), and
        that distance in m. ``cell`` may lie outside the map. Raises MapError when every cell
        is lethal."""
        r0, c0 = int(cell[0]), int(cell[1])
        rows, cols = self.shape
        if 0 <= r0 < rows and 0 <= c0 < cols and not self.lethal[r0, c0]:
            return (r0, c0), 0.0
        # Grow a square window: a cell outside a window of half-width k is more than k away,
        # so a best candidate at <= k inside the window is the global best.
        k = max(1, r0 - rows + 1, -r0, c0 - cols + 1, -c0)
        while True:
            rlo, rhi = max(r0 - k, 0), min(r0 + k, rows - 1)
            clo, chi = max(c0 - k, 0), min(c0 + k, cols - 1)
            free = ~self.lethal[rlo : rhi + 1, clo : chi + 1]
            whole = rlo == 0 and clo == 0 and rhi == rows - 1 and chi == cols - 1
            if free.any():
                rr, cc = np.nonzero(free)
                d2 = (rr + rlo - r0) ** 2 + (cc + clo - c0) ** 2
                j = int(np.argmin(d2))
                if whole or d2[j] <= k * k:
                    best = (int(rr[j] + rlo), int(cc[j] + clo))
                    return best, math.sqrt(float(d2[j])) * self.resolution
            elif whole:
                raise MapError(
                    f"no free cell: every cell is blocked or within the robot radius "
                    f"{self.radius:g} m of an obstacle or the map edge",
                    field="robot.radius",
                )
            k *= 2


def inflate(
    blocked: np.ndarray,
    resolution: float,
    radius: float,
    *,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    inflation_radius: float | None = None,
    cost_scaling: float = 3.0,
) -> Costmap:
    """Inflate ``blocked`` (bool (rows, cols), row 0 = lowest y) by a robot ``radius`` (m).

    inflation_radius: m, outer edge of the cost band (None: radius + 0.5 m; equal to radius:
    no band). cost_scaling: 1/m, > 0. Radius 0 gives lethal == blocked. Pure: callers cache
    the result per (map, radius, band).
    """
    blocked = _check_blocked(blocked)
    resolution = _check_resolution(resolution)
    origin = _check_origin(origin)
    radius = _check_length(radius, "radius", "robot.radius")
    if inflation_radius is None:
        inflation_radius = radius + DEFAULT_BAND
    inflation_radius = _check_length(
        inflation_radius, "inflation_radius", "options.inflation_radius"
    )
    if inflation_radius < radius:
        raise InvalidInput(
            f"inflation_radius {inflation_radius:g} m must be >= the robot radius {radius:g} m",
            field="options.inflation_radius",
        )
    cost_scaling = _check_length(cost_scaling, "cost_scaling", "options.cost_scaling")
    if cost_scaling <= 0:
        raise InvalidInput(
            f"cost_scaling must be > 0, got {cost_scaling:g}", field="options.cost_scaling"
        )
    rows, cols = blocked.shape
    col_nearest, col_tie = _column_tables(blocked)
    distance = np.empty((rows, cols), dtype=np.float32)
    cost = np.empty((rows, cols), dtype=np.float32)
    lethal = np.empty((rows, cols), dtype=bool)
    _row_transform(
        col_nearest, resolution, radius, inflation_radius, cost_scaling, distance, cost, lethal
    )
    for a in (lethal, cost, distance, col_nearest, col_tie):
        a.flags.writeable = False
    return Costmap(
        lethal=lethal,
        cost=cost,
        distance=distance,
        resolution=resolution,
        origin=origin,
        radius=radius,
        inflation_radius=inflation_radius,
        cost_scaling=cost_scaling,
        col_nearest=col_nearest,
        col_tie=col_tie,
    )


def inflate_grid(
    grid: OccupancyGrid,
    radius: float,
    *,
    unknown_is_free: bool = False,
    inflation_radius: float | None = None,
    cost_scaling: float = 3.0,
) -> Costmap:
    """:func:`inflate` applied to ``grid.blocked(unknown_is_free)`` in the grid's frame."""
    return inflate(
        grid.blocked(unknown_is_free=unknown_is_free),
        grid.resolution,
        radius,
        origin=grid.origin,
        inflation_radius=inflation_radius,
        cost_scaling=cost_scaling,
    )


# -------------------------------------------------------------------- kernels
def _column_tables(blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pad ``blocked`` (rows, cols) by a blocked ring and run pass 1 on it."""
    rows, cols = blocked.shape
    padded = np.ones((rows + 2, cols + 2), dtype=bool)
    padded[1:-1, 1:-1] = blocked
    index = np.int32 if rows + 2 < 2**31 else np.int64
    col_nearest = np.empty(padded.shape, dtype=index)
    col_tie = np.empty(padded.shape, dtype=bool)
    _column_nearest(padded, col_nearest, col_tie)
    return col_nearest, col_tie


@numba.njit(cache=True, nogil=True)
def _column_nearest(padded, col_nearest, col_tie):
    """Pass 1: for every padded cell, the nearest blocked row in its column.

    padded: bool (R, C) with a blocked outer ring, so every column has a blocked cell.
    col_nearest: int (R, C) out. col_tie: bool (R, C) out, True when a second blocked cell
    lies equally far on the other side (at row 2 r - col_nearest). Row-wise sweeps keep the
    memory access contiguous.
    """
    R, C = padded.shape
    last = np.zeros(C, dtype=np.int64)
    for r in range(R):
        for c in range(C):
            if padded[r, c]:
                last[c] = r
            col_nearest[r, c] = last[c]
    for r in range(R - 1, -1, -1):
        for c in range(C):
            if padded[r, c]:
                last[c] = r
            down = col_nearest[r, c]
            col_tie[r, c] = last[c] != down and last[c] - r == r - down
            if last[c] - r < r - down:
                col_nearest[r, c] = last[c]


@numba.njit(cache=True, nogil=True)
def _row_transform(col_nearest, resolution, radius, band, scaling, distance, cost, lethal):
    """Pass 2: exact squared distances from every interior cell centre (module doc).

    Along each row, D4(c) = min(f(c), E(2c - 1), E(2c + 1)) with f(q) = g(r - col_nearest) and
    E(t) = min_q f(q) + (t - 2q)^2, the lower envelope of parabolas centred at 2q
    (Felzenszwalb & Huttenlocher), queried at the odd half-cell positions. Writes distance
    (m), lethal and cost for the (R-2, C-2) interior.
    """
    R, C = col_nearest.shape
    f = np.empty(C, dtype=np.int64)
    v = np.empty(C, dtype=np.int64)
    z = np.empty(C + 1, dtype=np.float64)
    e_val = np.empty(C + 1, dtype=np.int64)
    for r in range(1, R - 1):
        for c in range(C):
            d = abs(r - col_nearest[r, c])
            f[c] = 0 if d == 0 else (2 * d - 1) * (2 * d - 1)
        k = 0
        v[0] = 0
        z[0] = -np.inf
        z[1] = np.inf
        for q in range(1, C):
            # z[0] = -inf stops the pop loop at k = 0 (every f is finite thanks to the ring).
            p = v[k]
            s = ((f[q] + 4 * q * q) - (f[p] + 4 * p * p)) / (4.0 * (q - p))
            while s <= z[k]:
                k -= 1
                p = v[k]
                s = ((f[q] + 4 * q * q) - (f[p] + 4 * p * p)) / (4.0 * (q - p))
            k += 1
            v[k] = q
            z[k] = s
            z[k + 1] = np.inf
        k = 0
        for j in range(C + 1):
            t = 2 * j - 1
            while z[k + 1] < t:
                k += 1
            q = v[k]
            e_val[j] = f[q] + (t - 2 * q) * (t - 2 * q)
        for c in range(1, C - 1):
            best = min(f[c], e_val[c], e_val[c + 1])
            dist = math.sqrt(best) * 0.5 * resolution
            distance[r - 1, c - 1] = dist
            is_lethal = best == 0 or dist < radius
            lethal[r - 1, c - 1] = is_lethal
            if is_lethal or dist > band:
                cost[r - 1, c - 1] = 0.0
            else:
                cost[r - 1, c - 1] = max(math.exp(-scaling * (dist - radius)), _TINY)


# Columns per block of Costmap.col_block_gap: far from obstacles the scan of clearance_at
# steps a block at a time (about 2 d / GAP_BLOCK steps for a clearance of d cells, not 2 d).
GAP_BLOCK = 8


@numba.njit(cache=True, nogil=True)
def _block_gaps(col_nearest, block):
    """(R, ceil(C / block)) int32: for every padded row r and block of ``block`` columns, the
    least max(|col_nearest[r, c] - r| - 1, 0) over the block's columns: no blocked square of
    those columns is nearer than that many rows to any point of a cell of row r (the nearest
    blocked cell of a column by rows is the nearest for every point of the cell)."""
    R, C = col_nearest.shape
    nb = (C + block - 1) // block
    out = np.empty((R, nb), dtype=np.int32)
    for r in range(R):
        for b in range(nb):
            least = R
            for c in range(b * block, min((b + 1) * block, C)):
                g = abs(col_nearest[r, c] - r) - 1
                if g < least:
                    least = g
            out[r, b] = max(least, 0)
    return out


@numba.njit(cache=True, nogil=True)
def _clearance_kernel(u, v, col_nearest, col_tie, block_gap, block, out, cap2, distance,
                      inv_res):
    """Exact point-to-square distance in cells for points (u, v) in grid cell units, or
    sqrt(cap2) where it is not below that (cap2 in cells^2; inf for no cap).

    Scans columns outward from the point's own, each giving its nearest blocked square from
    pass 1 in O(1) (the nearest row by cell count is also nearest to any point of the cell,
    except for ties, which col_tie resolves); a direction stops once its column gap alone
    exceeds the best distance so far (at first the cap). At each block boundary the block's
    least row gap (block_gap) bounds every column of the block from below: a block that
    cannot beat the best is passed over whole, which keeps the answer exact. With a cap, a
    point whose cell centre is farther than the cap plus half a cell diagonal from every
    blocked square (``distance``, m, times inv_res, 1/m) is at least the cap away (the
    distance is 1-Lipschitz): no scan.
    """
    R, C = col_nearest.shape
    rows, cols = R - 2, C - 2
    for i in range(u.shape[0]):
        ui, vi = u[i], v[i]
        if not (0.0 <= ui < cols and 0.0 <= vi < rows):
            out[i] = 0.0
            continue
        # Padded indices of the point's cell; padded cell (qr, qc) covers u in [qc - 1, qc],
        # v in [qr - 1, qr].
        pr = int(math.floor(vi)) + 1
        pc = int(math.floor(ui)) + 1
        best = cap2
        # half the cell diagonal (0.70711), and float32's rounding of the centre's distance
        low = distance[pr - 1, pc - 1] * inv_res * (1.0 - 1e-6) - 0.7072
        if low > 0.0 and low * low >= cap2:
            out[i] = math.sqrt(cap2)
            continue
        for step in (1, -1):
            qc = pc if step == 1 else pc - 1
            while 0 <= qc < C:
                gu = max(qc - 1 - ui, ui - qc, 0.0)
                if gu * gu >= best:
                    break
                # entering a block at its near edge (for this direction): skip it whole when
                # even its nearest column at its least row gap is no better than the best
                if (qc % block == 0) if step == 1 else (qc % block == block - 1):
                    gb = block_gap[pr, qc // block]
                    if gu * gu + gb * gb >= best:
                        qc += step * block
                        continue
                qr = col_nearest[pr, qc]
                gv = max(qr - 1 - vi, vi - qr, 0.0)
                if col_tie[pr, qc]:
                    other = 2 * pr - qr
                    gv = min(gv, max(other - 1 - vi, vi - other, 0.0))
                d2 = gu * gu + gv * gv
                if d2 < best:
                    best = d2
                qc += step
        out[i] = math.sqrt(best)


# ----------------------------------------------------------------- validation
def _check_blocked(blocked: object) -> np.ndarray:
    a = np.asarray(blocked)
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise MapError(f"blocked must be a non-empty 2-D array, got shape {a.shape}", field="map")
    if a.dtype != np.bool_:
        raise MapError(f"blocked must be a bool array, got dtype {a.dtype}", field="map")
    return a


def _check_length(value: object, name: str, field: str) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be a number of m, got {value!r}", field=field) from None
    if isinstance(value, bool) or not math.isfinite(x) or x < 0:
        raise InvalidInput(f"{name} must be finite and >= 0, got {value!r}", field=field)
    return x
