"""Zone costs and direction rules in the search: A* stays optimal (scipy's Dijkstra on the
same documented step costs, built independently here) and its routes obey the rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from trackplan.planner import search, zones
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.pipeline import build_costmap
from trackplan.planner.problem import PlanOptions, RobotLimits

RES = 0.5
MOVES = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]


def rect(x0, y0, x1, y1):
    return [{"x": x0, "y": y0}, {"x": x1, "y": y0}, {"x": x1, "y": y1}, {"x": x0, "y": y1}]


def zone_set() -> dict:
    return {"mapId": "test", "zoneSetId": "search", "zones": [
        {"zoneId": "pen", "zoneType": "PENALTY", "penaltyFactor": 0.6,
         "vertices": rect(2, 2, 8, 9)},
        {"zoneId": "pri", "zoneType": "PRIORITY", "priorityFactor": 0.8,
         "vertices": [{"x": 10.1, "y": 1.1}, {"x": 19.1, "y": 2.1}, {"x": 16.3, "y": 8.4}]},
        {"zoneId": "soft", "zoneType": "DIRECTED", "direction": 0.3,
         "directedLimitation": "SOFT", "vertices": rect(2.2, 11, 9, 19)},
        {"zoneId": "restricted", "zoneType": "DIRECTED", "direction": math.pi / 2,
         "directedLimitation": "RESTRICTED", "vertices": rect(10.2, 10.2, 14.6, 19)},
        {"zoneId": "strict", "zoneType": "DIRECTED", "direction": -2.5,
         "directedLimitation": "STRICT", "vertices": rect(15, 10, 19.5, 14)},
        {"zoneId": "bisoft", "zoneType": "BIDIRECTED", "direction": 1.0,
         "bidirectedLimitation": "SOFT", "vertices": rect(15, 15, 19.5, 19.5)},
        {"zoneId": "birestricted", "zoneType": "BIDIRECTED", "direction": 0.0,
         "bidirectedLimitation": "RESTRICTED", "vertices": rect(0.2, 0.2, 1.8, 19.8)},
    ]}


def _centres_in(zone: dict, grid: OccupancyGrid) -> np.ndarray:
    rows, cols = np.mgrid[0:grid.rows, 0:grid.cols]
    centres = np.column_stack([(cols.ravel() + 0.5) * RES, (rows.ravel() + 0.5) * RES])
    poly = MplPath([(v["x"], v["y"]) for v in zone["vertices"]])
    return poly.contains_points(centres).reshape(grid.shape)


def _rule(zone: dict | None, mx: float, my: float) -> tuple[bool, float]:
    """The documented rule (docs/api.md, Zones) of a move along (mx, my) in a cell of zone."""
    if zone is None or zone["zoneType"] not in ("DIRECTED", "BIDIRECTED"):
        return True, 0.0
    ang = math.atan2(my, mx) - zone["direction"]
    off = abs(math.atan2(math.sin(ang), math.cos(ang)))  # [0, pi]
    kind = zone.get("directedLimitation") or zone["bidirectedLimitation"]
    if zone["zoneType"] == "DIRECTED":
        if kind == "SOFT":
            return True, zones.SOFT_WEIGHT * max(0.0, -math.cos(off))
        if kind == "RESTRICTED":
            return off < math.pi / 2 - 1e-5, 0.0
        return off <= math.pi / 4 + 1e-6, 0.0
    axis = min(off, math.pi - off)
    if kind == "SOFT":
        return True, zones.SOFT_WEIGHT * math.sin(axis)
    return axis <= math.pi / 4 + 1e-6, 0.0


def _graph(grid, band, data):
    """The directed graph of every allowed move and its documented cost."""
    h, w = grid.shape
    blocked = np.asarray(grid.occupied)
    keep = np.ones(grid.shape)
    extra = np.zeros(grid.shape)
    owner = np.full(grid.shape, -1)
    has_priority = any(z["zoneType"] == "PRIORITY" for z in data["zones"])
    for i, z in enumerate(data["zones"]):
        inside = _centres_in(z, grid)
        if z["zoneType"] == "PRIORITY":
            keep[inside] = np.minimum(keep[inside], 1 - z["priorityFactor"])
        elif z["zoneType"] == "PENALTY":
            extra[inside] = np.maximum(extra[inside], 1000.0 ** z["penaltyFactor"] - 1)
        else:
            owner[inside] = i
    cost = (band + (zones.PRIORITY_BAND if has_priority else 0.0)) * keep + extra
    rows, cols, weights = [], [], []
    for r in range(h):
        for c in range(w):
            if blocked[r, c]:
                continue
            for dr, dc in MOVES:
                r2, c2 = r + dr, c + dc
                if not (0 <= r2 < h and 0 <= c2 < w) or blocked[r2, c2]:
                    continue
                if dr and dc and (blocked[r + dr, c] or blocked[r, c + dc]):
                    continue
                length = math.hypot(dr, dc)
                mx, my = dc / length, dr / length
                za = data["zones"][owner[r, c]] if owner[r, c] >= 0 else None
                zb = data["zones"][owner[r2, c2]] if owner[r2, c2] >= 0 else None
                ok_a, ea = _rule(za, mx, my)
                ok_b, eb = _rule(zb, mx, my)
                if not (ok_a and ok_b):
                    continue
                wgt = length * (1 + 0.5 * (cost[r, c] + cost[r2, c2])) + length * 0.5 * (ea + eb)
                rows.append(r * w + c)
                cols.append(r2 * w + c2)
                weights.append(wgt)
    return csr_matrix((weights, (rows, cols)), shape=(h * w, h * w))


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(11)
    occ = rng.random((40, 40)) < 0.08
    grid = OccupancyGrid(occ, resolution=RES)
    data = zone_set()
    zs = zones.parse_zone_set(data)
    cmap = build_costmap(grid, RobotLimits(radius=0.0), PlanOptions(), zs)
    assert cmap.directions is not None and cmap.search_cost is not None
    graph = _graph(grid, np.asarray(cmap.cost, dtype=float), data)
    return grid, data, zs, cmap, graph


def test_astar_with_zones_is_optimal(world):
    grid, data, zs, cmap, graph = world
    rng = np.random.default_rng(5)
    free = np.argwhere(~cmap.lethal)
    starts = free[rng.choice(len(free), 6, replace=False)]
    dist = dijkstra(graph, directed=True, indices=[int(r * grid.cols + c) for r, c in starts])
    checked = 0
    for i, s in enumerate(starts):
        for g in free[rng.choice(len(free), 8, replace=False)]:
            want = dist[i, g[0] * grid.cols + g[1]]
            if not np.isfinite(want):
                with pytest.raises(search.NoPath):
                    search.astar(cmap.lethal, tuple(s), tuple(g), cost=cmap.step_cost,
                                 directions=cmap.directions)
                continue
            got = search.astar(cmap.lethal, tuple(s), tuple(g), cost=cmap.step_cost,
                               directions=cmap.directions)
            assert got.cost == pytest.approx(want, rel=1e-5), (s, g)
            assert got.cost >= got.length - 1e-9  # never below the plain distance
            checked += 1
    assert checked >= 30


def test_routes_obey_restricted_and_strict(world):
    grid, data, zs, cmap, graph = world
    rng = np.random.default_rng(8)
    free = np.argwhere(~cmap.lethal)
    owner = cmap.directions.zone_index
    seen = set()
    for _ in range(40):
        s, g = free[rng.choice(len(free), 2, replace=False)]
        try:
            res = search.astar(cmap.lethal, tuple(s), tuple(g), cost=cmap.step_cost,
                               directions=cmap.directions)
        except search.NoPath:
            continue
        cells = res.cells
        for a, b in zip(cells[:-1], cells[1:], strict=True):
            d = b - a
            for cell in (a, b):
                k = owner[cell[0], cell[1]]
                if k < 0:
                    continue
                ok, _ = _rule(data["zones"][k], d[1] / np.hypot(*d), d[0] / np.hypot(*d))
                assert ok, (data["zones"][k]["zoneId"], a, b)
                seen.add(data["zones"][k]["zoneId"])
    assert {"restricted", "birestricted"} <= seen


def test_penalty_one_is_crossed_only_without_a_detour():
    occ = np.zeros((20, 40), dtype=bool)
    occ[10, :] = True  # a wall with two gaps
    occ[10, 5] = occ[10, 35] = False
    grid = OccupancyGrid(occ, resolution=RES)
    data = {"mapId": "m", "zoneSetId": "s", "zones": [
        {"zoneId": "wet-floor", "zoneType": "PENALTY", "penaltyFactor": 1.0,
         "vertices": rect(1.0, 4.0, 4.0, 6.0)}]}
    zs = zones.parse_zone_set(data)
    cmap = build_costmap(grid, RobotLimits(radius=0.0), PlanOptions(), zs)
    res = search.astar(cmap.lethal, (2, 5), (17, 5), cost=cmap.step_cost)
    assert not np.any(res.cells[:, 1] == 5) or np.all(res.cells[res.cells[:, 0] == 10][:, 1] == 35)
    assert 35 in res.cells[res.cells[:, 0] == 10][:, 1]
    occ[10, 35] = False
    occ[10, 30:] = True  # only the penalised gap is left
    grid = OccupancyGrid(occ, resolution=RES)
    cmap = build_costmap(grid, RobotLimits(radius=0.0), PlanOptions(), zs)
    res = search.astar(cmap.lethal, (2, 5), (17, 5), cost=cmap.step_cost)
    assert 5 in res.cells[res.cells[:, 0] == 10][:, 1]
