"""The spline stage (docs/paper.md, steps 2-4) against geometric oracles.

Grid paths are built here the way A* builds them on an empty 8-connected grid (diagonal steps,
then straight ones), and obstacles are exact boxes and discs, so every clearance is exact.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from trackplan.planner import PlanOptions, Point, Pose, Problem, RobotLimits, plan
from trackplan.planner.errors import (
    CurvatureInfeasible,
    GoalBlocked,
    InvalidInput,
    KeyPointBlocked,
    PathCollision,
)
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.spline import SmoothPath, SplineFit, fit_path, polish
from trackplan.planner.trajectory import TURN

FREE = 1e9  # clearance of an empty map


def empty_map(p: np.ndarray) -> np.ndarray:
    return np.full(len(p), FREE)


def boxes_and_discs(boxes=(), discs=()):
    """Exact distance (m) to the nearest of some boxes (x0, y0, x1, y1) and discs (x, y, r)."""

    def clearance(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        d = np.full(len(p), FREE)
        for x0, y0, x1, y1 in boxes:
            dx = np.maximum.reduce([x0 - p[:, 0], np.zeros(len(p)), p[:, 0] - x1])
            dy = np.maximum.reduce([y0 - p[:, 1], np.zeros(len(p)), p[:, 1] - y1])
            d = np.minimum(d, np.hypot(dx, dy))
        for cx, cy, r in discs:
            d = np.minimum(d, np.maximum(np.hypot(p[:, 0] - cx, p[:, 1] - cy) - r, 0.0))
        return d

    return clearance


def octile_route(cells):
    """8-connected cell path through the given integer cells (diagonal first, like A*), plus the
    index of each given cell in it."""
    out = [tuple(cells[0])]
    index = [0]
    for q in cells[1:]:
        c = np.array(out[-1])
        q = np.array(q)
        while np.any(c != q):
            c = c + np.sign(q - c)
            out.append(tuple(int(v) for v in c))
        index.append(len(out) - 1)
    return np.array(out), np.array(index)


def route(points, res, key_points=()):
    """World route through start, key points and goal (world m): the grid path (k, 2) of cell
    centres and the waypoint index (start, key points, goal)."""
    pts = [points[0], *key_points, points[1]]
    cells = [tuple(int(math.floor(v / res)) for v in p) for p in pts]
    grid, index = octile_route(cells)
    return (grid + 0.5) * res, index


def fit(start, goal, key_points=(), *, res=0.05, kappa_max=5.0, clearance=empty_map,
        radius=0.0, grid=None, index=None, **kw) -> SplineFit:
    if grid is None:
        grid, index = route([start, goal], res, key_points)
    return fit_path(grid, index, np.array(key_points, dtype=float).reshape(-1, 2), start, goal,
                    resolution=res, kappa_max=kappa_max, clearance=clearance, radius=radius, **kw)


def dense_check(path: SmoothPath, ds: float):
    s = np.linspace(0.0, path.length, max(3, int(math.ceil(path.length / ds)) + 1))
    return s, *path.evaluate(s)


def assert_path_valid(result: SplineFit, kappa_max: float, key_points=()):
    path = result.path
    s, x, y, theta, kappa = dense_check(path, 0.002)
    assert np.all(np.isfinite(kappa))
    assert np.max(np.abs(kappa)) <= kappa_max * (1 + 1e-9)
    for kp, k in zip(result.key_points, key_points, strict=True):
        assert (kp.x, kp.y) == (pytest.approx(k[0]), pytest.approx(k[1]))
        px, py, _, _ = path.evaluate(np.array([kp.s]))
        if kp.status == "passed":
            assert math.hypot(px[0] - k[0], py[0] - k[1]) <= 1e-3
            assert kp.deviation <= 1e-3
        else:
            assert kp.status == "removed"


# ----------------------------------------------------------------------------------------------
# oracles


def test_circle_curvature_is_one_over_radius():
    R = 2.0
    phi = np.linspace(0.0, 1.5 * np.pi, 600)  # a dense circle, 3/4 of it
    grid = np.column_stack((R * np.cos(phi), R * np.sin(phi)))
    res = 0.05
    result = fit_path(grid, np.array([0, len(grid) - 1]), np.zeros((0, 2)), grid[0], grid[-1],
                      resolution=res, kappa_max=5.0, clearance=empty_map, radius=0.0)
    path = result.path
    assert path.length == pytest.approx(1.5 * np.pi * R, rel=2e-3)
    s = np.linspace(1.0, path.length - 1.0, 400)  # 10 h away from the free ends
    x, y, theta, kappa = path.evaluate(s)
    np.testing.assert_allclose(kappa, 1.0 / R, rtol=5e-3)  # counter-clockwise: positive
    np.testing.assert_allclose(np.hypot(x, y), R, atol=2e-3)


def test_clockwise_circle_has_negative_curvature():
    R = 1.5
    phi = np.linspace(0.0, -np.pi, 300)
    grid = np.column_stack((R * np.cos(phi), R * np.sin(phi)))
    result = fit_path(grid, np.array([0, len(grid) - 1]), np.zeros((0, 2)), grid[0], grid[-1],
                      resolution=0.05, kappa_max=5.0, clearance=empty_map, radius=0.0)
    s = np.linspace(1.0, result.path.length - 1.0, 100)
    np.testing.assert_allclose(result.path.evaluate(s)[3], -1.0 / R, rtol=5e-3)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, -1.0), (1.0, 1.0), (-1.0, 1.0)])
def test_straight_corridor_has_zero_curvature_and_exact_length(direction):
    res = 0.05
    d = np.array(direction) / np.hypot(*direction)
    start = np.array([0.525, 0.525])  # on a cell centre; the run stays on centres
    n = 60
    cells = np.floor(start / res).astype(int) + np.outer(np.arange(n), np.sign(direction))
    grid = (cells + 0.5) * res
    goal = grid[-1] + 0.3 * res * d  # exact goal inside its cell, on the line
    result = fit_path(grid, np.array([0, n - 1]), np.zeros((0, 2)), start, goal,
                      resolution=res, kappa_max=1.0, clearance=empty_map, radius=0.0)
    assert result.path.length == pytest.approx(np.linalg.norm(goal - start), abs=1e-9)
    s, x, y, theta, kappa = dense_check(result.path, 0.01)
    assert np.max(np.abs(kappa)) < 1e-9
    np.testing.assert_allclose(theta, math.atan2(d[1], d[0]), atol=1e-9)
    # the points lie on the line, in order
    np.testing.assert_allclose((x - start[0]) * d[1] - (y - start[1]) * d[0], 0.0, atol=1e-9)
    assert result.warnings == () and result.repairs == 0


def test_start_goal_exact_and_key_points_passed():
    start, goal = (0.13, 0.27), (6.91, 3.08)
    kps = [(2.02, 2.03), (4.01, 0.44), (5.7, 2.2)]
    result = fit(start, goal, kps, kappa_max=4.0)
    path = result.path
    x, y, _, _ = path.evaluate(np.array([0.0, path.length]))
    assert abs(x[0] - start[0]) <= 1e-9 and abs(y[0] - start[1]) <= 1e-9
    assert abs(x[1] - goal[0]) <= 1e-9 and abs(y[1] - goal[1]) <= 1e-9
    assert [k.status for k in result.key_points] == ["passed"] * 3
    assert [k.index for k in result.key_points] == [0, 1, 2]
    assert_path_valid(result, 4.0, kps)
    assert result.warnings == ()
    # key points in route order along the path, and independently: the dense curve's nearest
    # sample to each key point is within the sampling step of it
    assert np.all(np.diff([k.s for k in result.key_points]) > 0)
    xy = path.dense(0.001)
    for k in kps:
        assert np.min(np.hypot(*(xy - k).T)) <= 1e-3


def test_headings_are_honoured_when_feasible():
    start, goal = (0.2, 0.2), (3.0, 2.0)
    h0, h1 = 0.3, 1.2
    result = fit(start, goal, kappa_max=3.0, start_heading=h0, goal_heading=h1)
    path = result.path
    _, _, theta, _ = path.evaluate(np.array([0.0, path.length]))
    assert _angle_diff(theta[0], h0) <= 1e-6
    assert _angle_diff(theta[1], h1) <= 1e-6
    assert result.warnings == ()
    assert_path_valid(result, 3.0)


def test_infeasible_start_heading_is_dropped_with_a_warning():
    # the route leaves along +x, the robot faces -x: no curvature-bounded path turns back here
    start, goal = (0.2, 0.2), (3.0, 0.2)
    result = fit(start, goal, kappa_max=1.0, start_heading=math.pi)
    assert any("start heading" in w for w in result.warnings)
    assert_path_valid(result, 1.0)
    x, y, _, _ = result.path.evaluate(np.array([0.0]))
    assert (x[0], y[0]) == (pytest.approx(0.2, abs=1e-9), pytest.approx(0.2, abs=1e-9))


def _angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# ----------------------------------------------------------------------------------------------
# collision safety


def corner_route():
    """A route below a box that turns left around its corner and up its right side, one
    cell's margin beyond the inflation (as A* with a cost band would). Returns (resolution,
    radius, clearance, route cells (k, 2), waypoint index of start and goal)."""
    res, radius = 0.05, 0.2
    clearance = boxes_and_discs(boxes=[(4.0, 1.0, 5.0, 2.0)])
    y_run, x_run = 0.775, 5.225
    pts = [(x, y_run) for x in np.arange(0.025, x_run, res)]
    pts += [(x_run, y) for y in np.arange(y_run, 6.0, res)]
    grid = np.array(pts)
    return res, radius, clearance, grid, np.array([0, len(grid) - 1])


def test_corner_cut_into_an_obstacle_is_repaired():
    res, radius, clearance, grid, index = corner_route()
    assert np.all(clearance(grid) >= radius)  # A*'s precondition
    kw = dict(resolution=res, kappa_max=5.0, radius=radius, smoothing=0.5)
    # heavy smoothing alone would cut the corner into the box ...
    loose = fit_path(grid, index, np.zeros((0, 2)), grid[0], grid[-1], clearance=empty_map, **kw)
    assert np.min(clearance(loose.path.dense(0.25 * res))) < radius
    # ... the collision check repairs it locally
    result = fit_path(grid, index, np.zeros((0, 2)), grid[0], grid[-1], clearance=clearance, **kw)
    assert result.repairs >= 1
    assert np.min(clearance(result.path.dense(0.25 * res))) >= radius
    assert np.min(clearance(result.path.dense(0.01 * res))) >= radius - 1e-4
    assert_path_valid(result, 5.0)
    # the repair is local: far from the corner the path is as smooth as before
    far = np.array([[1.0, grid[0, 1]], [grid[-1, 0], 5.0]])  # on the two straight runs
    for q in far:
        assert result.path.closest(q)[0] == pytest.approx(loose.path.closest(q)[0], abs=1e-3)


def test_unrepairable_collision_names_the_place():
    res, radius = 0.05, 0.2
    # an obstacle the grid path itself runs into (its precondition is broken on purpose):
    # no amount of local repair can keep the curve clear
    clearance = boxes_and_discs(discs=[(1.5, 0.5, 0.1)])
    with pytest.raises(PathCollision) as err:
        fit((0.2, 0.525), (3.0, 0.525), res=res, clearance=clearance, radius=radius)
    e = err.value
    assert math.hypot(e.x - 1.5, e.y - 0.5) <= 0.35
    assert f"({e.x:.3f}, {e.y:.3f})" in str(e)
    assert "radius" in str(e)


def test_exact_points_closer_than_the_radius_are_refused_by_name():
    # free cells whose exact points sit near an obstacle: the curve cannot pass them safely
    res, radius = 0.1, 0.2
    clearance = boxes_and_discs(boxes=[(2.0, 0.6, 3.0, 1.0)])
    start, K, goal = (0.15, 0.35), (2.55, 0.45), (4.15, 0.35)  # K is 0.15 m below the box
    with pytest.raises(KeyPointBlocked) as err:
        fit(start, goal, [K], res=res, clearance=clearance, radius=radius)
    assert err.value.index == 0 and err.value.field == "key_points[0]"
    assert "(2.550, 0.450)" in str(err.value)
    with pytest.raises(GoalBlocked, match=r"goal \(2\.450, 0\.450\)"):
        fit(start, (2.45, 0.45), res=res, clearance=clearance, radius=radius)


# ----------------------------------------------------------------------------------------------
# curvature check


def test_key_point_that_forces_too_much_curvature_is_removed():
    # With heading 0 at both ends, any curve through K needs |kappa| >= ~0.256 1/m (four arcs
    # of one radius rising 0.6 m over 3 m and back); kappa_max = 0.2 makes K impossible while
    # a straight line is not.
    start, goal, K = (0.0, 0.0), (6.0, 0.0), (3.0, 0.6)
    result = fit(start, goal, [K], res=0.05, kappa_max=0.2, start_heading=0.0, goal_heading=0.0)
    kp = result.key_points[0]
    assert kp.status == "removed"
    assert any("key_points[0]" in w and "removed" in w for w in result.warnings)
    xy = result.path.dense(0.0005)
    oracle = np.min(np.hypot(*(xy - K).T))
    assert kp.deviation == pytest.approx(oracle, abs=1e-3)
    assert kp.deviation > 0.05
    x, y, _, _ = result.path.evaluate(np.array([kp.s]))
    assert math.hypot(x[0] - K[0], y[0] - K[1]) == pytest.approx(kp.deviation, abs=1e-6)
    assert_path_valid(result, 0.2, [K])
    # the headings were feasible without K and are kept
    _, _, theta, _ = result.path.evaluate(np.array([0.0, result.path.length]))
    assert np.max(np.abs(theta)) <= 1e-6
    assert not any("heading" in w for w in result.warnings)


def test_key_point_at_the_end_of_a_spur_is_removed_and_the_spur_left_out():
    # a T of corridors: along y = 0.125 with a 2 m dead-end spur 0.65 m wide up to K. Going
    # there and back needs a U-turn of radius 0.5 m, which does not fit: K is given up and the
    # path runs straight past the spur.
    res, radius = 0.05, 0.05
    clearance = boxes_and_discs(boxes=[(-1.0, -1.0, 7.0, -0.3), (-1.0, 0.55, 2.8, 3.0),
                                       (3.45, 0.55, 7.0, 3.0), (2.8, 2.5, 3.45, 3.0)])
    start, goal, K = (0.125, 0.125), (6.125, 0.125), (3.125, 2.125)
    via = [start, (3.125, 0.125), K, (3.125, 0.125), goal]
    grid, index = octile_route([tuple(int(v // res) for v in p) for p in via])
    grid = (grid + 0.5) * res
    assert np.all(clearance(grid) >= radius)
    result = fit_path(grid, index[[0, 2, 4]], np.array([K]), start, goal, resolution=res,
                      kappa_max=2.0, clearance=clearance, radius=radius)
    assert np.min(clearance(result.path.dense(0.25 * res))) >= radius
    kp = result.key_points[0]
    assert kp.status == "removed"
    assert any("key_points[0]" in w for w in result.warnings)
    assert kp.deviation == pytest.approx(2.0, abs=0.02)  # from the corridor's centre line
    xy = result.path.dense(0.01)
    assert np.max(np.abs(xy[:, 1] - 0.125)) <= 0.02
    assert result.path.length == pytest.approx(6.0, abs=0.01)
    assert_path_valid(result, 2.0, [K])


def test_smoothing_override_sets_the_smoothing_length():
    # on a staircase at slope 1/3, a longer smoothing length leaves less curvature
    res = 0.05
    grid, index = route([(0.1, 0.1), (6.1, 2.1)], res)
    kappas = []
    for h in (0.05, 0.1, 0.4):
        r = fit_path(grid, index, np.zeros((0, 2)), (0.1, 0.1), (6.1, 2.1), resolution=res,
                     kappa_max=1e3, clearance=empty_map, radius=0.0, smoothing=h)
        kappas.append(r.max_abs_kappa)
    assert kappas[0] > kappas[1] > kappas[2]
    default = fit_path(grid, index, np.zeros((0, 2)), (0.1, 0.1), (6.1, 2.1), resolution=res,
                       kappa_max=1e3, clearance=empty_map, radius=0.0)
    assert default.max_abs_kappa == pytest.approx(kappas[1], rel=1e-9)  # h = 2 resolution
    with pytest.raises(InvalidInput, match="smoothing"):
        fit_path(grid, index, np.zeros((0, 2)), (0.1, 0.1), (6.1, 2.1), resolution=res,
                 kappa_max=1.0, clearance=empty_map, radius=0.0, smoothing=-1.0)


@pytest.mark.parametrize("kappa_max", [7.85, 2.0])
def test_sharp_key_points_of_an_n_are_passed(kappa_max):
    # the paper's N: 135-degree turns at the key points. Passing a vertex with bounded
    # curvature needs an overshoot; 2 1/m (radius 0.5 m) still fits on a 6 m N.
    kps = [(0.5, 6.5), (6.5, 0.5), (6.5, 6.5)]
    result = fit((0.5, 0.5), (7.5, 7.5), kps, res=0.05, kappa_max=kappa_max)
    assert [k.status for k in result.key_points] == ["passed"] * 3
    assert result.warnings == ()
    assert_path_valid(result, kappa_max, kps)


def test_sharp_corners_are_smoothed_locally_until_kappa_fits():
    # a zig-zag of 90-degree corners: the default smoothing is far too tight for kappa_max = 1
    res = 0.05
    corners = [(0.1, 0.1), (6.0, 0.1), (6.0, 6.0), (12.0, 6.0)]
    grid, index = route([corners[0], corners[-1]], res, corners[1:-1])
    index = np.array([0, len(grid) - 1])
    loose = fit_path(grid, index, np.zeros((0, 2)), corners[0], corners[-1], resolution=res,
                     kappa_max=100.0, clearance=empty_map, radius=0.0)
    assert loose.max_abs_kappa > 3.0
    result = fit_path(grid, index, np.zeros((0, 2)), corners[0], corners[-1], resolution=res,
                      kappa_max=1.0, clearance=empty_map, radius=0.0)
    assert_path_valid(result, 1.0)
    assert result.max_abs_kappa <= 1.0
    # locally: the straight middle of each leg is untouched
    assert result.path.closest((2.0, 0.125))[0] <= 1e-3  # cell centres
    assert result.path.closest((6.025, 3.0))[0] <= 1e-3


def test_impossible_curvature_raises_naming_the_place():
    # a U-turn between two lanes one cell apart: no smoothing can turn with radius 1 m there
    res = 0.05
    pts = [(x, 0.025) for x in np.arange(0.025, 2.0, res)]
    pts += [(x, 0.075) for x in np.arange(pts[-1][0], 0.0, -res)]
    grid = np.array(pts)
    with pytest.raises(CurvatureInfeasible) as err:
        fit_path(grid, np.array([0, len(grid) - 1]), np.zeros((0, 2)), grid[0], grid[-1],
                 resolution=res, kappa_max=1.0, clearance=empty_map, radius=0.0)
    msg = str(err.value)
    assert "kappa_max" in msg and "1/m at (" in msg


# ----------------------------------------------------------------------------------------------
# the arc-length parametrisation


def _loop_fit():
    # around a square twice... a self-crossing loop: the route comes back across itself
    res = 0.05
    kps = [(3.0, 0.2), (3.0, 3.0), (1.0, 3.0), (1.0, -1.0)]
    return fit((0.2, 0.2), (4.0, -1.0), kps, res=res, kappa_max=3.0), kps


def test_loop_is_handled_and_theta_is_continuous():
    result, kps = _loop_fit()
    assert_path_valid(result, 3.0, kps)
    assert all(k.status == "passed" for k in result.key_points)
    s, x, y, theta, kappa = dense_check(result.path, 0.005)
    assert np.max(np.abs(np.diff(theta))) < 0.05  # no 2 pi jumps
    assert theta[-1] - theta[0] > 1.5 * np.pi  # it winds more than a half turn: unwrapped
    # theta matches atan2 of the derivative, by central differences of the positions
    h = 1e-5
    si = s[1:-1]
    xp, yp, _, _ = result.path.evaluate(si + h)
    xm, ym, _, _ = result.path.evaluate(si - h)
    fd = np.arctan2(yp - ym, xp - xm)
    assert np.max(np.abs((theta[1:-1] - fd + np.pi) % (2 * np.pi) - np.pi)) < 1e-6
    # unit speed in s: the parametrisation is by arc length
    np.testing.assert_allclose(np.hypot(xp - xm, yp - ym) / (2 * h), 1.0, atol=1e-6)


def test_integral_of_kappa_reproduces_theta():
    result, _ = _loop_fit()
    path = result.path
    # integrate kappa(s) by Gauss-Legendre on each knot interval (kappa is smooth inside)
    s_knots = path.s_at_u(np.unique(path.knots))
    gx, gw = np.polynomial.legendre.leggauss(10)
    a, b = s_knots[:-1], s_knots[1:]
    nodes = (0.5 * (a + b))[:, None] + (0.5 * (b - a))[:, None] * gx
    kappa = path.evaluate(nodes.ravel())[3].reshape(nodes.shape)
    integral = np.cumsum(0.5 * (b - a) * (kappa @ gw))
    theta = path.evaluate(s_knots)[2]
    np.testing.assert_allclose(integral, theta[1:] - theta[0], atol=1e-6)


def test_dkappa_ds_matches_finite_differences():
    result, _ = _loop_fit()
    path = result.path
    s_knots = path.s_at_u(np.unique(path.knots))
    s = 0.5 * (s_knots[:-1] + s_knots[1:])  # mid-interval: kappa is smooth there
    h = 1e-5
    fd = (path.evaluate(s + h)[3] - path.evaluate(s - h)[3]) / (2 * h)
    np.testing.assert_allclose(path.dkappa_ds(s), fd, atol=1e-3 * max(1.0, np.max(np.abs(fd))))


def test_kappa_abs_max_between_covers_the_intervals():
    result, _ = _loop_fit()
    path = result.path
    nodes = np.linspace(0.0, path.length, 40)
    kmax = path.kappa_abs_max_between(nodes)
    assert kmax.shape == nodes.shape
    for i in range(nodes.size):
        lo, hi = nodes[max(i - 1, 0)], nodes[min(i + 1, nodes.size - 1)]
        true = np.max(np.abs(path.evaluate(np.linspace(lo, hi, 20001))[3]))  # ~40 um sampling
        assert kmax[i] == pytest.approx(true, rel=1e-4)
        assert kmax[i] >= true * (1 - 1e-9)  # never below what sampling finds
    assert np.all(kmax >= np.abs(path.evaluate(nodes)[3]) - 1e-12)
    # nodes about as far apart as the path's own sampling: a peak between two nodes is found
    nodes = np.arange(2.0, 4.0, 0.99 * path.spacing)
    kmax = path.kappa_abs_max_between(nodes)
    s_knots = path.s_at_u(np.unique(path.knots))  # |kappa| may peak at a kink there
    for i in range(1, nodes.size - 1):
        lo, hi = nodes[i - 1], nodes[i + 1]
        s = np.concatenate((np.linspace(lo, hi, 401), s_knots[(s_knots > lo) & (s_knots < hi)]))
        true = np.max(np.abs(path.evaluate(s)[3]))
        assert kmax[i] == pytest.approx(true, rel=1e-6)


def test_dense_includes_both_ends_and_respects_the_step():
    result, _ = _loop_fit()
    xy = result.path.dense(0.1)
    assert np.allclose(xy[0], (0.2, 0.2), atol=1e-9) and np.allclose(xy[-1], (4.0, -1.0))
    steps = np.hypot(*np.diff(xy, axis=0).T)
    assert np.max(steps) <= 0.1 + 1e-9


# ----------------------------------------------------------------------------------------------
# degenerate inputs


def test_one_cell_path_is_a_straight_segment():
    res = 0.1
    grid = np.array([[0.05, 0.05]])
    start, goal = (0.01, 0.02), (0.09, 0.07)
    result = fit_path(grid, np.array([0, 0]), np.zeros((0, 2)), start, goal, resolution=res,
                      kappa_max=2.0, clearance=empty_map, radius=0.0)
    assert result.path.length == pytest.approx(math.dist(start, goal), abs=1e-12)
    assert result.max_abs_kappa < 1e-9


def test_two_cell_path_with_headings_is_a_hermite_curve():
    res = 0.1
    grid = np.array([[0.05, 0.05], [0.15, 0.05]])
    result = fit_path(grid, np.array([0, 1]), np.zeros((0, 2)), (0.02, 0.05), (0.18, 0.05),
                      resolution=res, kappa_max=2.0, clearance=empty_map, radius=0.0,
                      start_heading=0.0, goal_heading=0.0)
    assert result.path.length == pytest.approx(0.16, abs=1e-12)
    assert result.max_abs_kappa < 1e-9


def test_key_point_equal_to_start_and_duplicate_cells():
    res = 0.05
    start, goal = (0.3, 0.3), (2.0, 1.0)
    grid, index = route([start, goal], res, [start, (1.0, 0.3)])
    # A* legs joined without dropping the shared cells: consecutive duplicates
    grid = np.insert(grid, [index[2]] * 2, grid[index[2]], axis=0)
    index = np.array([0, 0, index[2] + 2, len(grid) + 1])
    grid = np.vstack([grid, grid[-1:], grid[-1:]])
    result = fit_path(grid, index, np.array([start, (1.0, 0.3)]), start, goal, resolution=res,
                      kappa_max=4.0, clearance=empty_map, radius=0.0)
    assert [k.status for k in result.key_points] == ["passed", "passed"]
    assert result.key_points[0].s == pytest.approx(0.0, abs=1e-9)
    assert_path_valid(result, 4.0, [start, (1.0, 0.3)])


def test_u_turn_with_room_is_smooth():
    # out along y = 0.125, round the far end through one key point, back along y = 2.125
    res = 0.05
    start, goal, K = (0.125, 0.125), (0.125, 2.125), (4.6, 1.125)
    via = [start, (4.0, 0.125), K, (4.0, 2.125), goal]
    grid, index = octile_route([tuple(int(v // res) for v in p) for p in via])
    grid = (grid + 0.5) * res
    result = fit_path(grid, index[[0, 2, 4]], np.array([K]), start, goal, resolution=res,
                      kappa_max=1.5, clearance=empty_map, radius=0.0)
    assert_path_valid(result, 1.5, [K])
    assert result.key_points[0].status == "passed"


def test_malformed_route_is_rejected():
    grid = np.array([[0.05, 0.05], [0.15, 0.05], [0.25, 0.05]])
    with pytest.raises(InvalidInput, match="waypoint_index"):
        fit_path(grid, np.array([0, 1]), np.zeros((1, 2)), grid[0], grid[-1], resolution=0.1,
                 kappa_max=1.0, clearance=empty_map, radius=0.0)
    with pytest.raises(InvalidInput, match="waypoint_index"):
        fit_path(grid, np.array([0, 1]), np.zeros((0, 2)), grid[0], grid[-1], resolution=0.1,
                 kappa_max=1.0, clearance=empty_map, radius=0.0)
    with pytest.raises(InvalidInput, match="coincide"):
        fit_path(grid[:1], np.array([0, 0]), np.zeros((0, 2)), grid[0], grid[0], resolution=0.1,
                 kappa_max=1.0, clearance=empty_map, radius=0.0)


# ----------------------------------------------------------------------------------------------
# property: random routes through random key points on an empty map


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    pts=st.lists(
        st.tuples(st.floats(0.0, 12.0), st.floats(0.0, 12.0)), min_size=2, max_size=5
    ),
    kappa_max=st.floats(1.0, 8.0),
    res=st.sampled_from([0.05, 0.1, 0.2]),
)
def test_random_routes_respect_kappa_and_pass_key_points(pts, kappa_max, res):
    pts = [np.array(p) for p in pts]
    legs = [np.linalg.norm(b - a) for a, b in zip(pts, pts[1:], strict=False)]
    assume(min(legs) > 1.0)
    turns = []
    for a, b, c in zip(pts, pts[1:], pts[2:], strict=False):
        u, v = b - a, c - b
        turns.append(math.acos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1)))
    # Smoothing rounds corners and never adds a loop, so a route that turns back on itself
    # within a few turning radii cannot become a curvature-bounded curve (that raises
    # CurvatureInfeasible, tested above); keep each corner, and each pair of corners, open.
    assume(all(t < math.radians(120) for t in turns))
    assume(all(a + b < math.radians(150) for a, b in zip(turns, turns[1:], strict=False)))
    start, goal, kps = pts[0], pts[-1], pts[1:-1]
    result = fit(start, goal, kps, res=res, kappa_max=kappa_max)
    assert_path_valid(result, kappa_max, kps)
    x, y, _, _ = result.path.evaluate(np.array([0.0, result.path.length]))
    np.testing.assert_allclose([x[0], y[0]], start, atol=1e-9)
    np.testing.assert_allclose([x[1], y[1]], goal, atol=1e-9)
    for k in result.key_points:
        if k.status == "removed":
            assert any(f"key_points[{k.index}]" in w for w in result.warnings)


def astar_cells(free: np.ndarray, a, b):
    """8-connected A* without corner cutting on free[row=y, col=x]; None when unreachable."""
    h_, w_ = free.shape

    def h(c):
        dx, dy = abs(c[0] - b[0]), abs(c[1] - b[1])
        return max(dx, dy) + (math.sqrt(2) - 1) * min(dx, dy)

    g, prev, heap = {a: 0.0}, {}, [(h(a), a)]
    while heap:
        _, c = heapq.heappop(heap)
        if c == b:
            out = [b]
            while out[-1] != a:
                out.append(prev[out[-1]])
            return out[::-1]
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                n = (c[0] + dx, c[1] + dy)
                if (dx, dy) == (0, 0) or not (0 <= n[0] < w_ and 0 <= n[1] < h_):
                    continue
                if not free[n[1], n[0]] or (dx and dy and not (free[c[1], n[0]]
                                                                and free[n[1], c[0]])):
                    continue
                ng = g[c] + math.hypot(dx, dy)
                if ng < g.get(n, math.inf):
                    g[n], prev[n] = ng, c
                    heapq.heappush(heap, (ng + h(n), n))
    return None


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), kappa_max=st.sampled_from([2.0, 4.0, 7.85]))
def test_random_maps_give_safe_paths_or_named_errors(seed, kappa_max):
    # boxes on a 6 m x 6 m map at 0.1 m, A* between random free points through key points
    res, radius, size = 0.1, 0.2, 6.0
    rng = np.random.default_rng(seed)
    boxes = [(x, y, x + w, y + h) for x, y, w, h in
             zip(*rng.uniform(0, size, (2, 5)), *rng.uniform(0.3, 1.5, (2, 5)), strict=True)]
    walls = [(-1, -1, size + 1, 0), (-1, size, size + 1, size + 1),
             (-1, -1, 0, size + 1), (size, -1, size + 1, size + 1)]
    clearance = boxes_and_discs(boxes=boxes + walls)
    n = int(size / res)
    centres = (np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1) + 0.5) * res
    free = (clearance(centres.reshape(-1, 2)) >= radius).reshape(n, n)
    cells = np.argwhere(free)[:, ::-1]  # (x, y)
    assume(len(cells) > 10)
    picks = cells[rng.choice(len(cells), 4, replace=False)]
    pts = [(c + rng.uniform(0.05, 0.95, 2)) * res for c in picks]
    assume(all(clearance(np.array([p]))[0] >= radius for p in pts))
    route_cells, index = [tuple(picks[0])], [0]
    for a, b in zip(picks, picks[1:], strict=False):
        leg = astar_cells(free, tuple(a), tuple(b))
        assume(leg is not None)
        route_cells += leg[1:]
        index.append(len(route_cells) - 1)
    grid = (np.array(route_cells) + 0.5) * res
    try:
        result = fit_path(grid, np.array(index), np.array(pts[1:-1]), pts[0], pts[-1],
                          resolution=res, kappa_max=kappa_max, clearance=clearance,
                          radius=radius)
    except (CurvatureInfeasible, PathCollision) as err:
        assert "(" in str(err)  # says where
        return
    assert np.min(clearance(result.path.dense(0.25 * res))) >= radius
    assert_path_valid(result, kappa_max, pts[1:-1])
    x, y, _, _ = result.path.evaluate(np.array([0.0, result.path.length]))
    np.testing.assert_allclose([x[0], y[0], x[1], y[1]], [*pts[0], *pts[-1]], atol=1e-9)


# ----------------------------------------------------------------------------------------------
# regressions: dead ends next to open space, curvature-forced collisions, kinks of |kappa|


def _dead_end_case(half_width):
    """The AWS warehouse's geometry at its 0.02 m cells: a route east with a jog, a diagonal
    into a 2.4 m dead end (down to K, 0.31 m above its end wall, and back up on the same
    cells), then back west 0.3 m above the way in. The dead end is 2 * half_width wide beyond
    the robot radius 0.3 m."""
    K = (1.63, -3.0)
    clearance = boxes_and_discs(boxes=[
        (-5.0, -10.0, 10.0, K[1] - 0.31), (-5.0, -10.0, K[0] - 0.3 - half_width, -1.2),
        (K[0] + 0.3 + half_width, -10.0, 10.0, -1.2)])
    via = [(0.01, 0.01), (0.51, 0.01), (0.91, -0.07), (1.21, -0.21), (1.63, -0.63), K,
           (1.63, -0.41), (0.91, 0.31), (-0.5, 0.31)]
    return K, clearance, via


def test_dead_end_key_point_beside_open_space_is_given_up_and_the_turn_left_is_smooth():
    # The way in and out of the dead end are one lane and a loop of radius 1.3 / kappa_max
    # (0.13 m) does not fit in it (0.12 m each side), so K is given up; the smoothing must not
    # stay on the hairpin left beside it (0.3 m between the lanes, room for a half turn at
    # 6.7 1/m): over-smoothed, that hairpin closes up and its curvature exceeds kappa_max in
    # open space.
    res, radius, kappa_max = 0.02, 0.3, 10.0
    K, clearance, via = _dead_end_case(0.12)
    grid, index = octile_route([tuple(int(math.floor(v / res)) for v in p) for p in via])
    grid = (grid + 0.5) * res
    assert np.all(clearance(grid) >= radius)
    start, goal = via[0], via[-1]
    result = fit_path(grid, index[[0, 5, 8]], np.array([K]), start, goal, resolution=res,
                      kappa_max=kappa_max, clearance=clearance, radius=radius)
    assert_path_valid(result, kappa_max, [K])
    assert np.min(clearance(result.path.dense(0.25 * res))) >= radius
    kp = result.key_points[0]
    assert kp.status == "removed"
    assert any("key_points[0]" in w and "turns back" in w for w in result.warnings)
    xy = result.path.dense(0.001)
    assert kp.deviation == pytest.approx(np.min(np.hypot(*(xy - K).T)), abs=2e-3)
    x, y, _, _ = result.path.evaluate(np.array([0.0, result.path.length]))
    np.testing.assert_allclose([x[0], y[0], x[1], y[1]], [*start, *goal], atol=1e-9)
    # the path stays out of the dead end: it turns where the lanes part
    assert np.min(xy[:, 1]) > -1.0


def test_dead_end_key_point_with_room_for_a_loop_is_passed_in_a_teardrop():
    # The same dead end 1.5 m wide: K is passed in a loop of radius 0.13 m about it, crossing
    # the dead end (heading along x at K), within the curvature limit and clear of the walls.
    res, radius, kappa_max = 0.02, 0.3, 10.0
    K, clearance, via = _dead_end_case(0.75)
    grid, index = octile_route([tuple(int(math.floor(v / res)) for v in p) for p in via])
    grid = (grid + 0.5) * res
    start, goal = via[0], via[-1]
    result = fit_path(grid, index[[0, 5, 8]], np.array([K]), start, goal, resolution=res,
                      kappa_max=kappa_max, clearance=clearance, radius=radius)
    assert_path_valid(result, kappa_max, [K])
    assert np.min(clearance(result.path.dense(0.25 * res))) >= radius
    kp = result.key_points[0]
    assert kp.status == "passed" and kp.deviation <= 1e-3
    assert any("key_points[0]" in w and "loop" in w for w in result.warnings)
    _, _, theta, _ = result.path.evaluate(np.array([kp.s]))
    assert abs(math.cos(theta[0])) >= 0.95  # across the dead end, not along it
    # the loop stays within the dead end's width about K
    xy = result.path.dense(0.005)
    deep = xy[:, 1] < -2.0
    assert np.max(np.abs(xy[deep, 0] - K[0])) <= 0.75


def test_turn_too_tight_for_the_space_left_by_the_map_is_curvature_infeasible():
    # A 3 m room at 0.1 m cells, kappa_max 5 (radius 0.2 m), robot radius 0.15 m: the route
    # leaves along a 0.1 m wide lane under a box and turns up beside the box's end. With the
    # curvature limit kept the curve swings wide into the box; following the cells to clear it
    # needs about 9 1/m. That is the curvature limit's failure, named with kappa_max.
    res, radius, kappa_max = 0.1, 0.15, 5.0
    occ = np.zeros((30, 30), dtype=bool)
    occ[0] = occ[-1] = occ[:, 0] = occ[:, -1] = True
    occ[5:7, 6:11] = True
    occ[4, 17:22] = True
    occ[4:6, 25:] = True
    clearance = boxes_and_discs(boxes=[(c * res, r * res, (c + 1) * res, (r + 1) * res)
                                       for r, c in np.argwhere(occ)])
    grid, _ = octile_route([(6, 2), (5, 2), (4, 3), (4, 10), (8, 14), (8, 20), (3, 25)])
    grid = (grid + 0.5) * res
    assert np.all(clearance(grid) >= radius)
    start, goal = (0.6823, 0.2778), (0.3852, 2.5763)
    with pytest.raises(CurvatureInfeasible) as err:
        fit_path(grid, np.array([0, len(grid) - 1]), np.zeros((0, 2)), start, goal,
                 resolution=res, kappa_max=kappa_max, clearance=clearance, radius=radius)
    msg = str(err.value)
    assert "kappa_max" in msg and "5 1/m" in msg and "radius 0.15 m" in msg
    assert err.value.field == "robot.omega_max"
    # where: near the box's lower left corner (0.6, 0.5), beside which the turn is made
    x, y = (float(v) for v in msg.split("near (")[1].split(")")[0].split(", "))
    assert math.hypot(x - 0.6, y - 0.5) <= 0.3


def test_curvature_limit_too_small_for_the_map_is_curvature_infeasible():
    # The service's example map (4 m x 1.6 m at 0.1 m, a wall x 1.8-2.2 up to y = 1.0) with
    # kappa_max = 0.01 1/m (a 100 m turn radius): going over the wall through K cannot be done
    # and it is the curvature limit that says so, not the collision the wide curve would have.
    res, radius, kappa_max = 0.1, 0.1, 0.01
    boxes = [(1.8, 0.0, 2.2, 1.0), (-1.0, -1.0, 0.0, 2.6), (4.0, -1.0, 5.0, 2.6),
             (-1.0, -1.0, 5.0, 0.0), (-1.0, 1.6, 5.0, 2.6)]
    clearance = boxes_and_discs(boxes=boxes)
    n_x, n_y = 40, 16
    centres = (np.stack(np.meshgrid(np.arange(n_x), np.arange(n_y)), -1) + 0.5) * res
    free = (clearance(centres.reshape(-1, 2)) >= radius).reshape(n_y, n_x)
    start, K, goal = (0.5, 0.5), (2.0, 1.3), (3.5, 0.5)
    cells = [tuple(int(v / res) for v in p) for p in (start, K, goal)]
    leg1, leg2 = astar_cells(free, cells[0], cells[1]), astar_cells(free, cells[1], cells[2])
    route_cells = leg1 + leg2[1:]
    grid = (np.array(route_cells) + 0.5) * res
    index = np.array([0, len(leg1) - 1, len(route_cells) - 1])
    with pytest.raises(CurvatureInfeasible, match="kappa_max") as err:
        fit_path(grid, index, np.array([K]), start, goal, resolution=res, kappa_max=kappa_max,
                 clearance=clearance, radius=radius)
    assert "0.01 1/m" in str(err.value) and "(" in str(err.value)


@pytest.mark.parametrize("seed", range(4))
def test_kappa_abs_max_between_finds_peaks_just_past_a_knot(seed):
    # |kappa| has a kink at every knot (kappa' jumps there); a peak just past the kink was
    # read from the samples' parabola across the kink, up to 2 % low. The oracle: bounded
    # scalar maximisation inside every knot interval of each node window, and the knots.
    rng = np.random.default_rng(seed)
    u = np.cumsum(np.r_[0.0, rng.uniform(0.05, 0.15, 9)])
    t = np.r_[[u[0]] * 3, u, [u[-1]] * 3]
    c = np.cumsum(rng.normal([0.1, 0.0], 0.04, (12, 2)), axis=0)
    path = SmoothPath.from_bspline(t, c, spacing=0.0125)
    nodes = np.arange(0.0, path.length, 0.0125 * rng.uniform(0.8, 3.0))
    kmax = path.kappa_abs_max_between(nodes)
    s_knots = path.s_at_u(np.unique(t))

    def neg_abs_kappa(s):
        return -abs(path.evaluate(np.array([s]))[3][0])

    for i in range(1, nodes.size - 1):
        lo, hi = nodes[i - 1], nodes[i + 1]
        cuts = np.r_[lo, s_knots[(s_knots > lo) & (s_knots < hi)], hi]
        best = max(-neg_abs_kappa(s) for s in cuts)
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            edges = np.linspace(a, b, 4)
            for a2, b2 in zip(edges[:-1], edges[1:], strict=True):
                r = minimize_scalar(neg_abs_kappa, bounds=(a2, b2), method="bounded",
                                    options={"xatol": 1e-12})
                best = max(best, -r.fun)
        assert kmax[i] >= best * (1 - 1e-9)
        assert kmax[i] <= best * (1 + 1e-9)


# ----------------------------------------------------------------------------------------------
# the quintic polish: kappa(s) smooth at the sample scale


def _degree(path: SmoothPath) -> int:
    return len(path.knots) - len(path.coefficients) - 1


def _staircase_arc(res=0.02, radius=3.0, sweep=1.5 * np.pi):
    """An 8-connected cell route along three quarters of a circle (a long coherent turn: the
    smoothing residuals all point outwards)."""
    ang = np.linspace(0.0, sweep, 400)
    pts = np.column_stack((radius * np.cos(ang), radius * np.sin(ang))) + 5.0
    cells = [tuple(int(math.floor(v / res)) for v in p) for p in pts]
    cells = [c for i, c in enumerate(cells) if i == 0 or c != cells[i - 1]]
    grid, _ = octile_route(cells)
    grid = (grid + 0.5) * res
    return grid, np.array([0, len(grid) - 1])


def _trapezoid_heading_error(path: SmoothPath, ds: float) -> float:
    """Largest |theta(s) - (theta(0) + trapezoid integral of kappa)| over samples every ds: what
    a replay of omega = kappa v sampled on that grid accumulates."""
    s = np.linspace(0.0, path.length, int(path.length / ds) + 1)
    _, _, theta, kappa = path.evaluate(s)
    steps = 0.5 * (kappa[1:] + kappa[:-1]) * np.diff(s)
    trap = theta[0] + np.concatenate(([0.0], np.cumsum(steps)))
    return float(np.max(np.abs(trap - theta)))


def test_polished_kappa_replays_by_trapezoid_on_a_long_turn(monkeypatch):
    res = 0.02
    grid, index = _staircase_arc(res)
    kw = dict(res=res, kappa_max=2.0, grid=grid, index=index)
    result = fit(tuple(grid[0]), tuple(grid[-1]), **kw)
    assert _degree(result.path) == 5
    assert_path_valid(result, 2.0)
    # samples about one knot apart (the worst case for a kinked kappa) and a few cells apart
    for f in (0.9, 1.0, 1.1, 1.5, 2.5):
        assert _trapezoid_heading_error(result.path, f * res) <= 0.004
    # the unpolished cubic, on the same route, drifts: its kinks add up along the turn
    monkeypatch.setattr(polish, "polished_path", lambda *a, **k: None)
    cubic = fit(tuple(grid[0]), tuple(grid[-1]), **kw)
    assert _degree(cubic.path) == 3
    assert _trapezoid_heading_error(cubic.path, 1.1 * res) > 0.01
    # and the polish moved the curve by far less than a cell
    d = [result.path.closest(q)[0] for q in cubic.path.dense(0.5)]
    assert max(d) <= 0.05 * res


def test_polished_dkappa_ds_is_continuous_at_the_knots():
    res = 0.02
    grid, index = _staircase_arc(res, sweep=0.5 * np.pi)
    path = fit(tuple(grid[0]), tuple(grid[-1]), res=res, kappa_max=2.0, grid=grid,
               index=index).path
    assert _degree(path) == 5
    s_knots = path.s_at_u(np.unique(path.knots))[1:-1]
    eps = 1e-6
    left, right = path.dkappa_ds(s_knots - eps), path.dkappa_ds(s_knots + eps)
    scale = np.max(np.abs(path.dkappa_ds(np.linspace(0.0, path.length, 2000))))
    assert np.max(np.abs(left - right)) <= 1e-3 * scale


def test_polish_that_would_collide_is_dropped_for_the_checked_cubic(monkeypatch):
    # the repaired corner of test_corner_cut_into_an_obstacle_is_repaired, with a polish so
    # wide (30 cells) that it would cut the corner into the box again
    res, radius, clearance, grid, index = corner_route()
    kw = dict(resolution=res, kappa_max=5.0, radius=radius, smoothing=0.5)
    monkeypatch.setattr(polish, "POLISH_H_CELLS", 30.0)
    wide = polish.quintic_polish  # the polish itself does cut the corner ...
    result = fit_path(grid, index, np.zeros((0, 2)), grid[0], grid[-1], clearance=clearance, **kw)
    cubic_t = result.path.knots
    tq, cq = wide(cubic_t, result.path.coefficients, result.path.knots[[0, -1]],
                  result.path.knots[[0, -1]], 30.0 * res)
    cut = SmoothPath.from_bspline(tq, cq, spacing=res / 8)
    assert np.min(clearance(cut.dense(0.25 * res))) < radius
    # ... so the fit returns the checked cubic, clear of the box
    assert _degree(result.path) == 3
    assert np.min(clearance(result.path.dense(0.25 * res))) >= radius
    assert_path_valid(result, 5.0)


def test_polish_keeps_exact_points_and_headings():
    start, goal = (0.3, 0.3), (5.0, 2.5)
    kps = [(2.0, 1.2), (3.5, 2.2)]
    result = fit(start, goal, kps, res=0.02, kappa_max=4.0, start_heading=0.3,
                 goal_heading=-0.4)
    path = result.path
    assert _degree(path) == 5
    x, y, theta, _ = path.evaluate(np.array([0.0, path.length]))
    assert (x[0], y[0]) == start and (x[1], y[1]) == pytest.approx(goal, abs=1e-9)
    assert _angle_diff(theta[0], 0.3) <= 1e-6 and _angle_diff(theta[1], -0.4) <= 1e-6
    assert [kp.status for kp in result.key_points] == ["passed", "passed"]
    assert_path_valid(result, 4.0, kps)


def _lane(a, b, step):
    """Points about ``step`` m apart on the segment a -> b (world m), a included, b not."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(1, int(math.ceil(math.dist(a, b) / step)))
    return a + np.linspace(0.0, 1.0, n + 1)[:-1, None] * (b - a)


@pytest.mark.parametrize("half_angle_deg", [0.0, 3.0, 6.0, 10.0])
def test_dead_end_in_open_space_on_a_fine_grid_is_passed_in_a_loop(half_angle_deg):
    # A key point the route goes to and comes back from, in open space on 0.03 m cells
    # (kappa_max 10: the teardrop of 1.3 / kappa_max = 0.13 m is only about two smoothing
    # lengths across there): straight lanes meeting at K, one lane (0 degrees, the goal 0.5 m
    # short of the start) as the grid route has it, or a narrow V as the any-angle route's
    # taut string makes it. K is passed, in a loop (heading across the V's bisector at K),
    # with |kappa| <= kappa_max.
    res, kappa_max = 0.03, 10.0
    beta = math.radians(half_angle_deg)
    K = np.array([1.0, 2.0])
    start = K + 3.0 * np.array([math.cos(beta), math.sin(beta)])
    goal = K + 2.5 * np.array([math.cos(beta), -math.sin(beta)])
    sites = np.vstack((_lane(start, K, res), _lane(K, goal, res), goal))
    k = int(np.argmin(np.hypot(*(sites - K).T)))
    result = fit_path(sites, np.array([0, k, len(sites) - 1]), K[None], start, goal,
                      resolution=res, kappa_max=kappa_max, clearance=empty_map, radius=0.3)
    assert_path_valid(result, kappa_max, [K])
    kp = result.key_points[0]
    assert kp.status == "passed"
    assert any("key_points[0]" in w and "loop" in w for w in result.warnings)
    _, _, theta, _ = result.path.evaluate(np.array([kp.s]))
    assert abs(math.cos(theta[0])) <= 0.1  # across the bisector (the x axis), not along it
    # the loop turns once round, and the path rejoins the lanes: it ends where it should
    x, y, _, _ = result.path.evaluate(np.array([0.0, result.path.length]))
    np.testing.assert_allclose([x[0], y[0], x[1], y[1]], [*start, *goal], atol=1e-9)


def test_out_and_back_route_whose_dead_end_is_given_up_is_curvature_infeasible():
    # The goal at the start and the only key point at the end of a lane 0.1 m wider than the
    # robot (radius 0.3 m, kappa_max 10: a U-turn needs 0.2 m, no loop fits): giving the key
    # point up leaves no path at all. Without turning on the spot that is a named error
    # saying so, not a numerical failure of the fit on a route of no length; with it, the
    # robot drives there, stops, turns round and drives back.
    rows = ["@" * 80] * 3 + ["@" + "." * 78 + "@"] * 14 + ["@" * 80] * 3
    grid = OccupancyGrid.from_rows(rows, resolution=0.05)

    def problem(rotate):
        return Problem(grid=grid, start=Pose(0.5, 0.5), goal=Pose(0.5, 0.5),
                       key_points=(Point(3.5, 0.5),),
                       robot=RobotLimits(radius=0.3, v_min=0.1, v_max=1.0, omega_max=1.0,
                                         a_max=0.5, alpha_max=1.0),
                       options=PlanOptions(rotate_in_place=rotate))

    with pytest.raises(CurvatureInfeasible, match=r"key_points\[0\].*dead end") as err:
        plan(problem(False))
    assert err.value.field == "robot.omega_max"
    result = plan(problem(True))
    traj = result.trajectory
    assert result.key_points[0].status == "passed"
    assert any("no path passes it without turning on the spot" in w
               for w in result.report.warnings)
    # out 3 m and back 3 m along the lane, one half turn on the spot at the key point
    turning = traj.motion == TURN
    assert turning.any() and np.all(traj.v[turning] == 0.0)
    turned = np.unwrap(traj.theta)
    assert abs(abs(turned[-1] - turned[0]) - math.pi) < 1e-3
    assert result.report.length == pytest.approx(6.0, abs=0.05)
    assert np.hypot(traj.x[-1] - 0.5, traj.y[-1] - 0.5) < 1e-6
    far = int(np.argmax(traj.x))
    assert np.hypot(traj.x[far] - 3.5, traj.y[far] - 0.5) < 1e-6
