"""planner.anyangle: the taut string and its corner circles, against brute-force clearance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trackplan.planner import anyangle
from trackplan.planner.costmap import inflate_grid as inflate
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.search import route

RES = 0.1
# 30 x 40 cells of 0.1 m; a wall from the bottom edge up to row 19 in columns 18-21, so a
# route from the lower left to the lower right must climb over it.
ROWS = ["." * 40] * 10 + ["." * 18 + "@@@@" + "." * 18] * 20


def wall_grid() -> OccupancyGrid:
    return OccupancyGrid.from_rows(ROWS, resolution=RES)


def brute_clearance(grid: OccupancyGrid, xy: np.ndarray) -> np.ndarray:
    """Distance (m) from each point to the nearest blocked square or the map edge, by
    brute force over every blocked cell (the oracle: no tables, no compiled code)."""
    rows, cols = np.nonzero(grid.occupied)
    x0, y0 = cols * grid.resolution, rows * grid.resolution
    x1, y1 = x0 + grid.resolution, y0 + grid.resolution
    out = []
    for x, y in np.atleast_2d(xy):
        dx = np.maximum(np.maximum(x0 - x, x - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - y, y - y1), 0.0)
        edge = min(x, y, grid.cols * grid.resolution - x, grid.rows * grid.resolution - y)
        out.append(min(float(np.min(np.hypot(dx, dy))) if len(x0) else np.inf, edge))
    return np.array(out)


def plan_inputs(grid: OccupancyGrid, radius: float, points):
    cmap = inflate(grid, radius)
    found = route(grid, cmap.lethal, points[0], points[-1], points[1:-1])
    return cmap, found, np.array(points, dtype=float)


def test_open_floor_is_one_straight_run():
    grid = OccupancyGrid.from_rows(["." * 60] * 30, resolution=RES)
    points = [(0.55, 0.55), (5.45, 2.35)]
    cmap, found, exact = plan_inputs(grid, 0.2, points)
    verts, fixed = anyangle.taut_vertices(found.xy, found.waypoint_index, exact,
                                          cmap.clearance_at, 0.2, RES)
    np.testing.assert_allclose(verts, exact, atol=1e-12)
    assert fixed.tolist() == [True, True]
    assert found.length > np.hypot(*(exact[1] - exact[0])) + 0.3  # the grid route zigzags


def test_taut_string_is_clear_and_shorter_than_the_grid_route():
    grid = wall_grid()
    radius = 0.25
    cmap, found, exact = plan_inputs(grid, radius, [(0.5, 0.5), (3.5, 0.5)])
    verts, fixed = anyangle.taut_vertices(found.xy, found.waypoint_index, exact,
                                          cmap.clearance_at, radius, RES)
    length = float(np.sum(np.hypot(*np.diff(verts, axis=0).T)))
    assert length < found.length - 0.2
    # it climbs over the wall: at least as long as the two straight lines via the wall's top
    # corners inflated by the radius (a lower bound on any clear route)
    top = 2.0 + radius
    lower = math.hypot(1.8 - 0.5, top - 0.5) + 0.4 + math.hypot(3.5 - 2.2, top - 0.5)
    assert length >= lower - 1e-9
    for a, b in zip(verts[:-1], verts[1:], strict=True):
        f = np.linspace(0, 1, 200)[:, None]
        assert brute_clearance(grid, a + f * (b - a)).min() >= radius - 1e-9
    assert fixed[0] and fixed[-1] and not fixed[1:-1].any()


def test_circles_are_tangent_and_the_route_is_clear():
    grid = wall_grid()
    radius = 0.25
    cmap, found, exact = plan_inputs(grid, radius, [(0.5, 0.5), (3.5, 0.5)])
    verts, fixed = anyangle.taut_vertices(found.xy, found.waypoint_index, exact,
                                          cmap.clearance_at, radius, RES)
    sized = anyangle.size_corners(verts, fixed, cmap.clearance_at, radius, RES,
                                   largest=2.0, smallest=0.1)
    assert sized is not None
    pieces = sized.pieces
    arcs = [p for p in pieces if isinstance(p, anyangle.Arc)]
    assert arcs, "the route turns over the wall"
    for arc in arcs:
        assert 0.1 - 1e-12 <= arc.radius <= 2.0 + 1e-12
    # consecutive pieces join, and every run leaves and meets its circles at right angles
    ends = []
    for p in pieces:
        if isinstance(p, anyangle.Run):
            ends.append((p.a, p.b))
        else:
            a0, a1 = p.start, p.start + p.sweep
            ends.append((p.centre + p.radius * np.array([math.cos(a0), math.sin(a0)]),
                         p.centre + p.radius * np.array([math.cos(a1), math.sin(a1)])))
    for (_, b), (a, _) in zip(ends[:-1], ends[1:], strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
    for i, p in enumerate(pieces):
        if isinstance(p, anyangle.Arc):
            for run, touch in ((pieces[i - 1], pieces[i - 1].b), (pieces[i + 1], pieces[i + 1].a)):
                direction = run.b - run.a
                assert abs(np.dot(touch - p.centre, direction)) <= 1e-9 * np.hypot(*direction)
    samples = anyangle.sample_route(pieces, verts[-1], RES / 8)
    _, xy, _ = sized.dense(verts[-1], RES / 8)
    assert brute_clearance(grid, xy).min() >= radius - 1e-6
    np.testing.assert_allclose(xy[samples.breaks], samples.xy[samples.breaks], atol=1e-12)


def test_a_corner_in_open_space_gets_the_widest_circle():
    grid = OccupancyGrid.from_rows(["." * 80] * 80, resolution=RES)
    verts = np.array([(1.0, 1.0), (4.0, 4.0), (7.0, 1.0)])
    fixed = np.array([True, False, True])
    sized = anyangle.size_corners(verts, fixed, inflate(grid, 0.2).clearance_at, 0.2, RES,
                                   largest=1.5, smallest=0.1)
    assert sized is not None
    (arc,) = [p for p in sized.pieces if isinstance(p, anyangle.Arc)]
    assert arc.radius == pytest.approx(1.5)
    assert arc.sweep == pytest.approx(-math.pi / 2)  # a right turn of 90 degrees


def test_key_points_stay_on_the_route_exactly():
    grid = wall_grid()
    radius = 0.2
    points = [(0.5, 0.5), (1.0, 2.6), (3.5, 0.5)]
    cmap, found, exact = plan_inputs(grid, radius, points)
    out = anyangle.anyangle_route(found, exact, cmap.clearance_at, radius=radius,
                                  resolution=RES, largest_turn=1.0, smallest_turn=0.1)
    assert out is not None
    np.testing.assert_allclose(out.xy[out.waypoint_index], exact, atol=1e-12)
    assert np.all(np.diff(out.waypoint_index) > 0)
    steps = np.hypot(*np.diff(out.xy, axis=0).T)
    assert steps.max() <= 1.5 * RES  # a cell apart, a little more on the rounded stretches
    assert brute_clearance(grid, out.xy).min() >= radius - 1e-6


def test_no_clear_sizing_returns_none():
    # a run straight through a wall has no circle to shrink: no clear sizing exists
    grid = OccupancyGrid.from_rows(["." * 9 + "@@" + "." * 9] * 20, resolution=RES)
    verts = np.array([(0.3, 1.0), (1.7, 1.0)])
    fixed = np.array([True, True])
    sized = anyangle.size_corners(verts, fixed, inflate(grid, 0.2).clearance_at, 0.2, RES,
                                   largest=0.5, smallest=0.1)
    assert sized is None


@pytest.mark.parametrize("half_turn", [0.3, 0.65, 1.0])
def test_a_key_point_v_is_rounded_with_the_hermite_lobes_of_closed_form(half_turn):
    # An open floor, a key point at the tip of a symmetric V turning 2 * half_turn. The
    # rounding leaves each run on a cubic Hermite piece whose heading first swings outward by
    # delta before turning in: delta = atan(h sin(phi) / (4 - h cos(phi))) for a piece with
    # both end tangents h chords long (its heading is parallel to the chord where the cross
    # product of r'(u) with the chord vanishes, a quadratic in u; the RUN_REACH end shifts
    # this by under 1 %). The whole V turns 2 phi + 4 delta, the key point is met exactly on
    # the bisector, and the curvature there is sin(phi) (6 - 2 RUN_REACH) / (KEY_REACH^2 c).
    grid = OccupancyGrid.from_rows(["." * 120] * 120, resolution=RES)
    leg = 4.0
    tip = np.array([6.0, 2.0])
    into = np.array([math.cos(half_turn), -math.sin(half_turn)])  # heading onto the tip
    away = np.array([math.cos(half_turn), math.sin(half_turn)])   # heading after it
    verts = np.array([tip - leg * into, tip, tip + leg * away])
    fixed = np.array([anyangle.ROUTE_POINT] * 3, dtype=np.int8)
    largest = 1.0
    sized = anyangle.size_corners(verts, fixed, inflate(grid, 0.2).clearance_at, 0.2, RES,
                                  largest=largest, smallest=0.1)
    assert sized is not None
    samples, xy, _ = sized.dense(verts[-1], 0.0005)
    d = np.diff(xy, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    turning = float(np.sum(np.abs(np.diff(heading))))
    h = anyangle.KEY_REACH
    delta = math.atan(h * math.sin(half_turn) / (4 - h * math.cos(half_turn)))
    assert turning == pytest.approx(2 * half_turn + 4 * delta, rel=1e-2)
    assert turning > 2 * half_turn + 3.5 * delta  # the lobes are there, not skipped
    k = int(samples.breaks[1])
    np.testing.assert_allclose(xy[k], tip, atol=1e-12)
    assert heading[k] == pytest.approx(0.0, abs=2e-3)  # the bisector of the two runs
    chord = anyangle.KEY_POINT_WINDOW * largest
    step = np.hypot(*d.T)  # heading[i] is that of step i, from xy[i] to xy[i + 1]
    span = 0.5 * step[k - 2] + step[k - 1] + step[k] + 0.5 * step[k + 1]
    kappa_tip = (heading[k + 1] - heading[k - 2]) / span
    expected = math.sin(half_turn) * (6 - 2 * anyangle.RUN_REACH) / (h ** 2 * chord)
    assert kappa_tip == pytest.approx(expected, rel=2e-2)
