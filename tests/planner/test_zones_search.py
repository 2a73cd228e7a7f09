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


def _edge_distance(zone: dict, grid: OccupancyGrid) -> np.ndarray:
    """(rows, cols) m: from each cell centre to the polygon's boundary (edges sampled every
    0.5 mm; exact to that)."""
    rows, cols = np.mgrid[0:grid.rows, 0:grid.cols]
    centres = np.column_stack([(cols.ravel() + 0.5) * RES, (rows.ravel() + 0.5) * RES])
    v = np.array([(p["x"], p["y"]) for p in zone["vertices"]])
    pts = np.vstack([a + np.linspace(0, 1, int(np.hypot(*(b - a)) / 5e-4) + 2)[:, None] * (b - a)
                     for a, b in zip(v, np.roll(v, -1, axis=0), strict=True)])
    out = np.empty(len(centres))
    for i in range(0, len(centres), 200):
        d = np.hypot(centres[i:i + 200, None, 0] - pts[None, :, 0],
                     centres[i:i + 200, None, 1] - pts[None, :, 1])
        out[i:i + 200] = d.min(axis=1)
    return out.reshape(grid.shape)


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
    # RESTRICTED / STRICT rules reach DIRECTION_MARGIN_CELLS beyond their polygon, into
    # cells no direction zone holds, in the set's order
    for i, z in enumerate(data["zones"]):
        limitation = z.get("directedLimitation") or z.get("bidirectedLimitation")
        if limitation in (None, "SOFT"):
            continue
        near = (_edge_distance(z, grid) <= zones.DIRECTION_MARGIN_CELLS * RES + 1e-9) & ~(
            _centres_in(z, grid))
        owner[near & (owner < 0)] = i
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


@pytest.mark.parametrize(("zone_type", "fields"), [
    ("PENALTY", {"penaltyFactor": 1.0}),
    ("DIRECTED", {"direction": math.pi, "directedLimitation": "RESTRICTED"}),
])
def test_the_taut_route_does_not_cut_through_zones_the_search_went_round(zone_type, fields):
    """On an open floor the any-angle route, pulled taut on obstacles alone, would run
    straight through the zone between start and goal; the plan goes round it as the search
    did (the smoothed curve may clip a PENALTY zone's corner by a cell or two; a one-way zone
    driven against is never entered)."""
    from trackplan.planner import plan
    from trackplan.planner.problem import Pose, Problem

    grid = OccupancyGrid(np.zeros((100, 100), dtype=bool), resolution=0.1)
    zs = zones.parse_zone_set({"mapId": "m", "zoneSetId": "s", "zones": [
        {"zoneId": "z", "zoneType": zone_type, "vertices": rect(4, 3, 6, 7), **fields}]})
    result = plan(Problem(grid=grid, start=Pose(1, 5), goal=Pose(9, 5),
                          robot=RobotLimits(radius=0.2), zones=zs))
    xy = np.column_stack([result.trajectory.x, result.trajectory.y])
    inside = MplPath([(4, 3), (6, 3), (6, 7), (4, 7)]).contains_points(xy)
    assert result.report.length > 9.0  # round it: straight through would be 8 m
    if zone_type == "DIRECTED":
        assert not inside.any()
    else:
        assert inside.mean() < 0.05
        depth = np.max(np.minimum.reduce([xy[inside, 0] - 4, 6 - xy[inside, 0],
                                          xy[inside, 1] - 3, 7 - xy[inside, 1]]), initial=0.0)
        assert depth <= 0.2
