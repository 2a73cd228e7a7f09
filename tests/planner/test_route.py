"""route(): legs start -> key points -> goal on a real OccupancyGrid, joins, errors in m."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trackplan.planner.errors import (
    DeadlineExceeded,
    GoalBlocked,
    InvalidInput,
    KeyPointBlocked,
    NoPath,
    StartBlocked,
)
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.problem import Point
from trackplan.planner.search import Route, astar, route

# 6 rows x 10 cols of 0.5 m, lower-left corner at (1, -2). A wall in column 5, grid rows 1-3
# (text rows 2-4, top first). Cell (row, col) has its centre at
# x = 1 + 0.5 (col + 0.5), y = -2 + 0.5 (row + 0.5).
ROWS = [
    "..........",
    "..........",
    ".....@....",
    ".....@....",
    ".....@....",
    "..........",
]


def walled(yaw: float = 0.0) -> OccupancyGrid:
    return OccupancyGrid.from_rows(ROWS, resolution=0.5, origin=(1.0, -2.0, yaw))


def assert_joined(grid: OccupancyGrid, lethal: np.ndarray, r: Route, points) -> None:
    """Legal 8-connected steps with no repeats and no corner cuts; waypoints where asked;
    each leg optimal (equal to A* between its ends); lengths and xy consistent."""
    cells = r.cells
    steps = np.diff(cells, axis=0)
    assert (np.abs(steps).max(axis=1, initial=1) == 1).all(), "repeated cell or a jump"
    assert not lethal[cells[:, 0], cells[:, 1]].any()
    diag = (steps != 0).all(axis=1)
    a, d = cells[:-1][diag], steps[diag]
    assert not lethal[a[:, 0] + d[:, 0], a[:, 1]].any()
    assert not lethal[a[:, 0], a[:, 1] + d[:, 1]].any()
    wanted = grid.world_to_cell(np.asarray(points, dtype=float))
    assert r.waypoint_index.dtype == np.int64
    assert r.waypoint_index.shape == (len(points),)
    assert r.waypoint_index[0] == 0 and r.waypoint_index[-1] == len(cells) - 1
    np.testing.assert_array_equal(cells[r.waypoint_index], wanted)
    total = 0.0
    for i in range(len(points) - 1):
        lo, hi = r.waypoint_index[i], r.waypoint_index[i + 1]
        leg = astar(lethal, tuple(wanted[i]), tuple(wanted[i + 1]))
        np.testing.assert_array_equal(cells[lo:hi + 1], leg.cells)
        total += leg.length
    assert r.length == pytest.approx(total * grid.resolution, rel=1e-12)
    geometric = (len(steps) - diag.sum() + math.sqrt(2) * diag.sum()) * grid.resolution
    assert r.length == pytest.approx(geometric, rel=1e-12)
    np.testing.assert_allclose(r.xy, grid.cell_to_world(cells), atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_route_through_key_points(yaw: float) -> None:
    grid = walled(yaw)
    lethal = grid.blocked()
    centres = grid.cell_to_world(np.array([[0, 0], [5, 4], [0, 9], [5, 9]]))
    start, k0, k1, goal = (tuple(p) for p in centres)
    r = route(grid, lethal, start, goal, [k0, k1])
    assert_joined(grid, lethal, r, [start, k0, k1, goal])
    assert r.expansions > 0


def test_no_key_points_is_one_astar_leg() -> None:
    grid = walled()
    lethal = grid.blocked()
    r = route(grid, lethal, (1.3, -1.7), (5.9, 0.9))
    leg = astar(lethal, (0, 0), (5, 9))
    np.testing.assert_array_equal(r.cells, leg.cells)
    assert r.waypoint_index.tolist() == [0, len(leg.cells) - 1]
    assert r.expansions == leg.expansions
    assert r.length == pytest.approx(leg.length * 0.5, rel=1e-12)


def test_zero_length_legs() -> None:
    grid = walled()
    lethal = grid.blocked()
    start, goal = (1.3, -1.7), (5.9, 0.9)
    # A key point equal to the start, the same key point twice, one in the goal's cell.
    points = [start, (1.4, -1.6), (3.0, 0.8), (3.0, 0.8), (5.8, 0.8)]
    r = route(grid, lethal, start, goal, points[1:])
    assert_joined(grid, lethal, r, [*points, goal])
    wi = r.waypoint_index.tolist()
    assert wi[0] == wi[1] == 0 and wi[2] == wi[3] and wi[4] == wi[5] == len(r.cells) - 1
    # Everything in one cell: a single-cell route of length 0.
    r = route(grid, lethal, start, (1.26, -1.74), [start, start])
    assert r.cells.tolist() == [[0, 0]] and r.length == 0.0
    assert r.waypoint_index.tolist() == [0, 0, 0, 0] and r.expansions == 0


def test_points_as_objects_with_x_and_y() -> None:
    grid = walled()
    lethal = grid.blocked()
    a = route(grid, lethal, Point(1.3, -1.7), Point(5.9, 0.9), [Point(3.0, 0.8)])
    b = route(grid, lethal, (1.3, -1.7), (5.9, 0.9), np.array([[3.0, 0.8]]))
    np.testing.assert_array_equal(a.cells, b.cells)


def test_cost_is_passed_to_every_leg() -> None:
    grid = OccupancyGrid.from_rows(["." * 9] * 5, resolution=1.0)
    lethal = grid.blocked()
    # Every cell but those of row 0 costs 10: the straight row-2 route (8 steps x 11 = 88)
    # loses to dropping to row 0 and back (34 sqrt2 + 4, about 52).
    cost = np.full(lethal.shape, 10.0)
    cost[0] = 0.0
    r = route(grid, lethal, (0.5, 2.5), (8.5, 2.5), cost=cost)
    plain = route(grid, lethal, (0.5, 2.5), (8.5, 2.5))
    assert plain.cells[:, 0].tolist() == [2] * 9 and plain.length == pytest.approx(8.0)
    assert 0 in r.cells[:, 0], "the weighted route should use the free row"
    assert r.length > plain.length


# --------------------------------------------------------------------------- errors


def test_start_outside_names_world_coordinates() -> None:
    grid = walled()
    with pytest.raises(StartBlocked) as err:
        route(grid, grid.blocked(), (0.0, 0.0), (5.9, 0.9))
    e = err.value
    # Nearest free centres: (1.25, 0.25) or (1.25, -0.25), both sqrt(1.25^2 + 0.25^2) away.
    assert e.nearest_free == pytest.approx(math.hypot(1.25, 0.25))
    assert e.nearest_free_point in ((1.25, 0.25), (1.25, -0.25)) and e.inside == "outside"
    px, py = e.nearest_free_point
    assert str(e) == ("the start at (0.00, 0.00) is outside the map; "
                      f"the nearest free point is ({px:.2f}, {py:.2f}), 1.27 m away")
    assert (e.x, e.y, e.field) == (0.0, 0.0, "start")


def test_key_point_in_wall_names_its_index() -> None:
    grid = walled()
    with pytest.raises(KeyPointBlocked) as err:
        route(grid, grid.blocked(), (1.3, -1.7), (5.9, 0.9), [(2.0, 0.5), (3.8, -0.7)])
    e = err.value
    # (3.8, -0.7) lies in wall cell (2, 5); the nearest free centre is (4.25, -0.75).
    assert e.index == 1 and e.field == "key_points[1]"
    assert e.nearest_free == pytest.approx(math.hypot(0.45, 0.05))
    assert e.nearest_free_point == pytest.approx((4.25, -0.75)) and e.inside == "obstacle"
    assert str(e) == ("key_points[1] at (3.80, -0.70) is in an obstacle; "
                      "the nearest free point is (4.25, -0.75), 0.45 m away")


def test_key_point_outside_and_goal_blocked() -> None:
    grid = walled()
    with pytest.raises(KeyPointBlocked, match=r"key_points\[0\] at \(9\.00, 9\.00\) is outside"):
        route(grid, grid.blocked(), (1.3, -1.7), (5.9, 0.9), [(9.0, 9.0)])
    with pytest.raises(GoalBlocked, match=r"the goal at \(3\.75, -1\.25\) is in an obstacle"):
        route(grid, grid.blocked(), (1.3, -1.7), (3.75, -1.25))


def test_inflated_cells_count_as_blocked() -> None:
    grid = walled()
    lethal = grid.blocked()
    lethal[0, 0] = True  # as if inflated: free on the map, lethal for the robot
    with pytest.raises(StartBlocked, match=r"the start at \(1\.30, -1\.70\) is free but "
                       r"within the robot radius of an obstacle \(the inflation\)") as err:
        route(grid, lethal, (1.3, -1.7), (5.9, 0.9))
    assert err.value.inside == "inflation"
    # With the costmap's distance (0 on blocked cells) the same answer.
    distance = np.where(grid.blocked(), 0.0, 1.0)
    with pytest.raises(StartBlocked) as err:
        route(grid, lethal, (1.3, -1.7), (5.9, 0.9), distance=distance)
    assert err.value.inside == "inflation"
    distance[0, 0] = 0.0
    with pytest.raises(StartBlocked) as err:
        route(grid, lethal, (1.3, -1.7), (5.9, 0.9), distance=distance)
    assert err.value.inside == "obstacle"


def test_no_map_free_cell_gives_no_distance() -> None:
    grid = OccupancyGrid.from_rows(["@@", "@@"], resolution=1.0)
    with pytest.raises(StartBlocked) as err:
        route(grid, grid.blocked(), (0.5, 0.5), (1.5, 1.5))
    assert err.value.nearest_free is None and err.value.nearest_free_point is None
    assert str(err.value) == "the start at (0.50, 0.50) is in an obstacle"


def test_unreachable_leg_names_both_ends() -> None:
    rows = [
        "..........",
        "......@@@.",
        "......@.@.",
        "......@@@.",
        "..........",
    ]
    grid = OccupancyGrid.from_rows(rows, resolution=1.0, origin=(0.0, 0.0, 0.0))
    lethal = grid.blocked()
    inside = (7.5, 2.5)  # the walled-in cell
    with pytest.raises(NoPath) as err:
        route(grid, lethal, (0.5, 0.5), (9.5, 0.5), [(2.5, 4.5), inside, (9.5, 4.5)])
    assert err.value.leg == 1 and err.value.field == "key_points[1]"
    assert str(err.value) == ("no path from key_points[0] at (2.50, 4.50) "
                              "to key_points[1] at (7.50, 2.50)")
    with pytest.raises(NoPath) as err:
        route(grid, lethal, (0.5, 0.5), inside)
    assert err.value.leg == 0
    assert str(err.value) == "no path from the start at (0.50, 0.50) to the goal at (7.50, 2.50)"


def test_budget_covers_the_whole_route() -> None:
    grid = walled()
    lethal = grid.blocked()
    start, k0, goal = (1.3, -1.7), (5.9, 0.9), (1.3, 0.9)
    full = route(grid, lethal, start, goal, [k0])
    first = route(grid, lethal, start, k0)
    assert route(grid, lethal, start, goal, [k0], max_expansions=full.expansions).length \
        == full.length
    with pytest.raises(DeadlineExceeded) as err:
        route(grid, lethal, start, goal, [k0], max_expansions=first.expansions + 1)
    assert "on the leg from key_points[0] at (5.90, 0.90) to the goal at (1.30, 0.90)" in str(
        err.value)
    assert err.value.field == "max_expansions"


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (((float("nan"), 0.0), (5.9, 0.9), ()), "start"),
        (((1.3, -1.7), "goal", ()), "goal"),
        (((1.3, -1.7), (5.9, 0.9), [(1.0, 1.0), (None, 2.0)]), "key_points[1]"),
    ],
)
def test_malformed_points_name_the_field(args, field) -> None:
    grid = walled()
    with pytest.raises(InvalidInput) as err:
        route(grid, grid.blocked(), *args)
    assert err.value.field == field
    assert str(err.value).startswith(f"{field} must be a finite (x, y) point in m")


def test_array_points_must_be_flat_pairs_or_triples() -> None:
    grid = walled()
    lethal = grid.blocked()
    a = route(grid, lethal, np.array([1.3, -1.7, 0.5]), (5.9, 0.9))
    b = route(grid, lethal, (1.3, -1.7), (5.9, 0.9))
    np.testing.assert_array_equal(a.cells, b.cells)
    with pytest.raises(InvalidInput, match=r"start must be a finite \(x, y\) point"):
        route(grid, lethal, np.array([[1.3, -1.7], [2.0, 0.0]]), (5.9, 0.9))
    with pytest.raises(InvalidInput, match=r"goal must be a finite \(x, y\) point"):
        route(grid, lethal, (1.3, -1.7), (5.9,))


def test_route_on_an_inflated_costmap_keeps_clearance() -> None:
    from trackplan.planner.costmap import inflate_grid

    # A 0.4 x 0.8 m block in the middle of a 6 x 4 m room; start and goal on either side.
    rows = ["." * 60] * 16 + ["." * 28 + "@" * 4 + "." * 28] * 8 + ["." * 60] * 16
    grid = OccupancyGrid.from_rows(rows, resolution=0.1)
    cm = inflate_grid(grid, 0.25, inflation_radius=1.0)
    start, goal = (0.55, 2.05), (5.45, 2.05)
    plain = route(grid, cm.lethal, start, goal)
    banded = route(grid, cm.lethal, start, goal, cost=cm.cost)
    clearance = [cm.distance[r.cells[:, 0], r.cells[:, 1]].min() for r in (plain, banded)]
    for r in (plain, banded):
        assert not cm.lethal[r.cells[:, 0], r.cells[:, 1]].any()
    assert clearance[0] >= 0.25 - 1e-6
    # The plain route grazes the inflated block; the band trades length for clearance.
    assert clearance[1] > clearance[0] + 0.1
    assert banded.length > plain.length


def test_lethal_mask_must_match_the_map() -> None:
    grid = walled()
    with pytest.raises(InvalidInput, match=r"lethal has shape \(5, 10\), the map \(6, 10\)"):
        route(grid, grid.blocked()[:5], (1.3, -1.7), (5.9, 0.9))
    assert route(grid, grid.blocked(), (1.3, -1.7), (5.9, 0.9), None).waypoint_index.size == 2


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_segments_searched_at_once_give_the_sequential_answers(monkeypatch, threads) -> None:
    # The same routes, expansion counts and errors (which leg, which kind) whether the
    # segments are searched one by one or ahead on threads, each with the whole budget.
    from trackplan.planner import search

    rng = np.random.default_rng(5)
    rows = ["".join("@" if rng.random() < 0.2 else "." for _ in range(90)) for _ in range(70)]
    grid = OccupancyGrid.from_rows(rows, resolution=0.1)
    lethal = grid.occupied.copy()
    free = np.argwhere(~lethal)
    chosen = free[rng.choice(len(free), 5, replace=False)]
    pts = [tuple(p) for p in np.asarray(grid.cell_to_world(chosen), dtype=float)]
    cost = rng.random(lethal.shape)

    def outcome(**kw):
        try:
            r = route(grid, lethal, pts[0], pts[-1], pts[1:-1], cost=cost, **kw)
        except (NoPath, DeadlineExceeded) as exc:
            return type(exc).__name__, str(exc)
        return r.cells.tolist(), r.expansions

    def both(**kw):
        monkeypatch.setattr(search, "_search_threads", lambda n, cells: 1)
        alone = outcome(**kw)
        monkeypatch.setattr(search, "_search_threads", lambda n, cells: min(n, threads))
        return alone, outcome(**kw)

    whole = both()
    assert whole[0] == whole[1] and isinstance(whole[0][1], int)
    total = whole[0][1]
    for budget in (total, total - 1, total // 2, 10):
        alone, ahead = both(max_expansions=budget)
        assert alone == ahead
    assert both(max_expansions=total - 1)[0][0] == "DeadlineExceeded"
    lethal[:, 45] = True  # a wall: some leg has no path
    alone, ahead = both()
    assert alone == ahead and alone[0] == "NoPath"
