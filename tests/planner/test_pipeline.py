"""End-to-end planning: the invariants every returned trajectory must satisfy.

Oracles are independent of the stages: obstacle distances by brute force over the occupied
cells' squares, open-loop integration of (v, omega), and the limits themselves.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from trackplan.planner import PlanOptions, Point, Pose, Problem, RobotLimits, plan
from trackplan.planner.errors import CurvatureInfeasible, NoPath, PathCollision, PointBlocked
from trackplan.planner.examples import paper_n_shape
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.trajectory import replay_errors

TOL = 1e-6


def obstacle_distance(grid: OccupancyGrid, xy: np.ndarray) -> np.ndarray:
    """Brute force: distance from each point (n, 2) to the nearest occupied cell square, m.
    Only for small maps with origin yaw 0."""
    rows, cols = np.nonzero(grid.occupied)
    if rows.size == 0:
        return np.full(len(xy), np.inf)
    r = grid.resolution
    x0 = grid.origin[0] + cols * r
    y0 = grid.origin[1] + rows * r
    px, py = xy[:, 0:1], xy[:, 1:2]
    dx = np.maximum(np.maximum(x0 - px, px - (x0 + r)), 0.0)
    dy = np.maximum(np.maximum(y0 - py, py - (y0 + r)), 0.0)
    return np.min(np.hypot(dx, dy), axis=1)


def densify(x: np.ndarray, y: np.ndarray, per_interval: int = 4) -> np.ndarray:
    """Points on the straight segments between consecutive samples, (m, 2)."""
    f = np.linspace(0.0, 1.0, per_interval, endpoint=False)
    px = (x[:-1, None] + f * (x[1:, None] - x[:-1, None])).ravel()
    py = (y[:-1, None] + f * (y[1:, None] - y[:-1, None])).ravel()
    return np.column_stack([np.append(px, x[-1]), np.append(py, y[-1])])


def assert_trackable(problem: Problem, result) -> None:
    """The invariants every plan keeps: limits, clearance, key points, open-loop self-replay."""
    traj, robot = result.trajectory, problem.robot
    assert np.all(np.diff(traj.t) > 0)
    assert traj.t[0] == 0.0
    start_speed, end_speed = problem.options.boundary_speeds(problem.robot)
    ramps = start_speed is not None or end_speed is not None
    if not ramps:
        assert traj.v.min() >= robot.v_min - TOL
    assert traj.v.max() <= robot.v_max + TOL
    assert np.abs(traj.omega).max() <= robot.omega_max * (1 + TOL)
    assert np.abs(traj.kappa).max() <= robot.kappa_max * (1 + TOL)
    if robot.a_max is not None:
        accel = np.diff(traj.v) / np.diff(traj.t)
        assert np.abs(accel).max() <= robot.a_max * (1 + 1e-4)
    # start and goal exact
    assert math.hypot(traj.x[0] - problem.start.x, traj.y[0] - problem.start.y) < 1e-9
    assert math.hypot(traj.x[-1] - problem.goal.x, traj.y[-1] - problem.goal.y) < 1e-9
    # clearance of samples and of the segments between them
    pts = densify(traj.x, traj.y)
    assert obstacle_distance(problem.grid, pts).min() >= robot.radius - TOL
    # key points passed within 1 mm or reported removed, with an honest deviation
    assert len(result.key_points) == len(problem.key_points)
    dense = result.smoothed
    for given_kp, kp in zip(problem.key_points, result.key_points, strict=True):
        assert (kp.x, kp.y) == (given_kp.x, given_kp.y)
        true_dev = np.hypot(dense[:, 0] - kp.x, dense[:, 1] - kp.y).min()
        assert kp.deviation <= true_dev + problem.grid.resolution
        if kp.status == "passed":
            assert kp.deviation <= 1e-3
        else:
            assert kp.status == "removed"
            assert any("key point" in w for w in result.report.warnings)
    # self-consistency: open-loop replay of (v, omega) reproduces the poses
    theta_err, pos_err = replay_errors(traj)
    assert theta_err <= 0.01
    assert pos_err <= 1e-3 * traj.length


def test_paper_n_shape_end_to_end():
    problem = paper_n_shape()
    result = plan(problem)
    assert_trackable(problem, result)
    assert [k.status for k in result.key_points] == ["passed"] * 3
    assert result.report.kappa_max == pytest.approx((math.pi / 4) / 0.1)
    timing = result.report.timing
    assert timing.method == "nlp"
    assert timing.max_relative_dt_deviation <= 1e-6
    assert result.report.duration == pytest.approx(timing.nlp_duration, rel=1e-3)
    # Any curve through the waypoints in order is at least as long as their polyline
    # (6 m up, two 4.24 m diagonals, 6 m up), and a good one is not much longer.
    polyline = 6 + 2 * math.hypot(3, 3) + 6
    assert polyline - 1e-6 <= result.report.length <= 1.1 * polyline
    for stage in ("search", "smoothing", "timing", "total"):
        assert stage in result.report.stage_times


def test_closed_form_timing_matches_nlp_duration():
    problem = paper_n_shape(options=PlanOptions(timing="closed_form"))
    result = plan(problem)
    assert_trackable(problem, result)
    timing = result.report.timing
    assert timing.method == "closed_form"
    assert timing.closed_form_duration == pytest.approx(result.report.duration, rel=1e-3)


def test_straight_corridor_time_is_length_over_v_max():
    rows = ["#" * 40] + ["#" + "." * 38 + "#"] * 5 + ["#" * 40]
    grid = OccupancyGrid.from_rows(rows, resolution=0.1)
    problem = Problem(grid=grid, start=Pose(0.35, 0.35), goal=Pose(3.65, 0.35),
                      robot=RobotLimits(radius=0.1, v_min=0.1, v_max=1.0, omega_max=1.0,
                                        a_max=None, alpha_max=None))
    result = plan(problem)
    assert_trackable(problem, result)
    assert result.report.length == pytest.approx(3.3, abs=1e-6)
    assert result.report.duration == pytest.approx(3.3 / 1.0, rel=1e-6)


def test_acceleration_limit_and_rest_to_rest():
    problem = paper_n_shape(options=PlanOptions(start_speed=0.0, end_speed=0.0))
    problem = Problem(grid=problem.grid, start=problem.start, goal=problem.goal,
                      key_points=problem.key_points,
                      robot=RobotLimits(v_min=0.1, v_max=3.0, omega_max=math.pi / 4, a_max=0.5,
                                        alpha_max=None),
                      options=problem.options)
    result = plan(problem)
    assert_trackable(problem, result)
    assert result.trajectory.v[0] == pytest.approx(0.0, abs=1e-6)
    assert result.trajectory.v[-1] == pytest.approx(0.0, abs=1e-6)


def test_headings_are_honoured():
    base = paper_n_shape()
    problem = Problem(grid=base.grid, start=Pose(1.0, 1.0, math.pi / 2),
                      goal=Pose(7.0, 7.0, math.pi / 2), key_points=base.key_points,
                      robot=base.robot)
    result = plan(problem)
    assert_trackable(problem, result)
    assert result.trajectory.theta[0] == pytest.approx(math.pi / 2, abs=1e-6)
    assert math.remainder(result.trajectory.theta[-1] - math.pi / 2, 2 * math.pi) == \
        pytest.approx(0.0, abs=1e-6)


def test_plan_across_the_projects_ros_map(project_data):
    """Over the wall through the gap at the top of tests/data's corridor, from and to rest."""
    grid = OccupancyGrid.from_ros_yaml(project_data / "rosmaps" / "corridor.yaml")
    problem = Problem(grid=grid, start=Pose(0.0, 0.0), goal=Pose(2.4, 0.0),
                      key_points=(Point(1.025, 1.2),),
                      robot=RobotLimits(radius=0.1, v_min=0.1, v_max=1.0, omega_max=1.0,
                                        a_max=0.5),
                      options=PlanOptions(start_speed=0.0, end_speed=0.0))
    result = plan(problem)
    assert_trackable(problem, result)
    assert [k.status for k in result.key_points] == ["passed"]
    assert result.trajectory.v[0] == 0.0 and result.trajectory.v[-1] == pytest.approx(0.0)
    assert result.trajectory.y.max() > 1.0  # it went over the wall, not through it


def test_plan_across_nav2_depot(shared_data):
    grid = OccupancyGrid.from_ros_yaml(shared_data / "rosmaps/nav2_depot/depot.yaml")
    problem = Problem(grid=grid, start=Pose(2.0, 2.5), goal=Pose(27.0, 12.0),
                      key_points=(Point(14.0, 8.0),),
                      robot=RobotLimits(radius=0.25, v_min=0.1, v_max=1.0, omega_max=1.0,
                                        a_max=0.5))
    result = plan(problem)
    traj = result.trajectory
    assert np.all(np.diff(traj.t) > 0)
    assert traj.v.max() <= 1.0 + TOL and np.abs(traj.omega).max() <= 1.0 + TOL
    from trackplan.planner.costmap import inflate

    cmap = inflate(grid.blocked(), grid.resolution, 0.0, origin=grid.origin)
    assert cmap.clearance_at(densify(traj.x, traj.y)).min() >= 0.25 - TOL
    theta_err, pos_err = replay_errors(traj)
    assert theta_err <= 0.01 and pos_err <= 1e-3 * traj.length


@st.composite
def random_problems(draw):
    """A 30x30 map at 0.1 m with a few random boxes, random free start, goal, key points."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    occ = np.zeros((30, 30), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for _ in range(draw(st.integers(0, 5))):
        r, c = rng.integers(2, 26, size=2)
        h, w = rng.integers(1, 6, size=2)
        occ[r:r + h, c:c + w] = True
    grid = OccupancyGrid(occupied=occ, resolution=0.1)
    free = np.argwhere(~occ)
    picks = free[rng.choice(len(free), size=2 + draw(st.integers(0, 3)), replace=False)]
    xy = grid.cell_to_world(picks) + rng.uniform(-0.04, 0.04, size=(len(picks), 2))
    a_max = draw(st.sampled_from([None, 0.5, 2.0]))
    robot = RobotLimits(radius=draw(st.sampled_from([0.0, 0.1, 0.15])), v_min=0.1,
                        v_max=draw(st.sampled_from([0.5, 1.0, 2.0])),
                        omega_max=draw(st.sampled_from([0.5, 1.0, 3.0])), a_max=a_max,
                        alpha_max=None)
    # Replay from samples measures the integrator's error as much as the trajectory's: it
    # shrinks like sample_dt^2, while the 0.1 % tolerance shrinks with the path. Random paths
    # are short (often under 1 m) and turn hard at full speed, so they are sampled at 0.005 s; the
    # N-shape and the depot plan above are checked at the default 0.05 s.
    return Problem(grid=grid, start=Pose(*xy[0]), goal=Pose(*xy[1]),
                   key_points=tuple(Point(*p) for p in xy[2:]), robot=robot,
                   options=PlanOptions(sample_dt=0.005))


# A random map can make a problem truly infeasible (a point in the inflated band, a walled-off
# goal, a turn in a corridor narrower than the turn radius): those must be refused by name,
# saying where. How often they occur is held down separately below.
REFUSALS = (PointBlocked, NoPath, CurvatureInfeasible, PathCollision)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_problems())
def test_random_plans_are_trackable(problem):
    try:
        result = plan(problem)
    except REFUSALS as exc:
        assert re.search(r"\(-?\d+\.\d+, -?\d+\.\d+\)", str(exc)), str(exc)  # says where
        assume(False)
        return
    assert_trackable(problem, result)


def test_random_open_maps_almost_always_plan():
    """On roomy random maps (few boxes, turn radius 0.1 m, radius one cell) nearly every
    problem whose points are reachable gets a plan: refusals are for real infeasibility."""
    planned = refused = 0
    rng = np.random.default_rng(7)
    for _ in range(40):
        occ = np.zeros((40, 40), dtype=bool)
        occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
        for _ in range(3):
            r, c = rng.integers(5, 30, size=2)
            occ[r:r + rng.integers(2, 6), c:c + rng.integers(2, 6)] = True
        grid = OccupancyGrid(occupied=occ, resolution=0.1)
        free = np.argwhere(~occ)
        xy = grid.cell_to_world(free[rng.choice(len(free), size=4, replace=False)])
        problem = Problem(grid=grid, start=Pose(*xy[0]), goal=Pose(*xy[1]),
                          key_points=tuple(Point(*p) for p in xy[2:]),
                          robot=RobotLimits(radius=0.1, v_min=0.1, v_max=1.0, omega_max=1.0,
                                            a_max=None, alpha_max=None),
                          options=PlanOptions(sample_dt=0.005))
        try:
            result = plan(problem)
        except (PointBlocked, NoPath):
            continue
        except (CurvatureInfeasible, PathCollision):
            refused += 1
            continue
        assert_trackable(problem, result)
        planned += 1
    assert planned >= 20
    assert refused <= 0.1 * (planned + refused), (planned, refused)
