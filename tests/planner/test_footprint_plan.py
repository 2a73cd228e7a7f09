"""Planning with robot.footprint (planner/footprint_plan.py), checked independently.

The oracle is brute-force polygon sampling: points laid densely inside the polygon (a lattice
of a third of a cell, plus its edges and vertices), moved to each pose and to poses
interpolated finely between samples, mapped to cells by floor division and looked up in the
blocked grid. It shares no code with planner/footprint.py (its own even-odd point-in-polygon
test, its own transform). A clear trajectory must have no sampled point in a blocked cell or
off the map; a collision the planner reports must be one the sampling finds.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from trackplan.planner import plan
from trackplan.planner.errors import NoPath, PathCollision
from trackplan.planner.footprint import check_trajectory, check_turn, rectangle_footprint
from trackplan.planner.footprint_plan import blocked_grid
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.problem import Point, Pose, Problem, RobotLimits

AGV = [(0.6, 0.4), (-0.6, 0.4), (-0.6, -0.4), (0.6, -0.4)]  # 1.2 m x 0.8 m
LIMITS = {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}


# ------------------------------------------------------------------ the brute-force oracle
def _inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Even-odd test of points (n, 2) against a polygon (k, 2)."""
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    ax, ay = poly[:, 0][None, :], poly[:, 1][None, :]
    bx, by = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    crosses = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = ax + (y - ay) * (bx - ax) / (by - ay)
    return (np.count_nonzero(crosses & (x < xc), axis=1) % 2) == 1


def body_points(poly, spacing: float) -> np.ndarray:
    """Points (m, 2) in the robot frame densely covering the closed polygon."""
    poly = np.asarray(poly, dtype=float)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    gx = np.arange(lo[0], hi[0] + spacing, spacing)
    gy = np.arange(lo[1], hi[1] + spacing, spacing)
    lattice = np.array(np.meshgrid(gx, gy)).reshape(2, -1).T
    edges = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / spacing)) + 1)
        edges.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.vstack([lattice[_inside(poly, lattice)], *edges])


def sampled_hits(grid: OccupancyGrid, poly, poses: np.ndarray, *,
                 unknown_is_free: bool = False) -> np.ndarray:
    """(n,) bool: whether some sampled point of the body at each pose (x, y, theta) lies in
    a blocked cell or off the map."""
    assert grid.origin[2] == 0.0
    blocked = grid.blocked(unknown_is_free=unknown_is_free)
    res = grid.resolution
    pts = body_points(poly, res / 3.0)
    out = np.zeros(len(poses), dtype=bool)
    for start in range(0, len(poses), 256):
        chunk = poses[start:start + 256]
        c, s = np.cos(chunk[:, 2])[:, None], np.sin(chunk[:, 2])[:, None]
        wx = chunk[:, 0][:, None] + c * pts[:, 0] - s * pts[:, 1]
        wy = chunk[:, 1][:, None] + s * pts[:, 0] + c * pts[:, 1]
        col = np.floor((wx - grid.origin[0]) / res).astype(np.int64)
        row = np.floor((wy - grid.origin[1]) / res).astype(np.int64)
        off = (row < 0) | (row >= blocked.shape[0]) | (col < 0) | (col >= blocked.shape[1])
        hit = off.copy()
        ok = ~off
        hit[ok] = blocked[row[ok], col[ok]]
        out[start:start + len(chunk)] = hit.any(axis=1)
    return out


def fine_poses(traj, step: float) -> np.ndarray:
    """The trajectory's poses with poses interpolated between samples, so consecutive poses
    are at most ``step`` m apart in position and step / 0.72 rad in heading."""
    xs, ys, ths = [traj.x[:1]], [traj.y[:1]], [traj.theta[:1]]
    for i in range(len(traj) - 1):
        d = math.hypot(traj.x[i + 1] - traj.x[i], traj.y[i + 1] - traj.y[i])
        dth = abs(traj.theta[i + 1] - traj.theta[i])
        m = max(1, int(math.ceil(max(d / step, dth * 0.72 / step))))
        f = np.arange(1, m + 1) / m
        xs.append(traj.x[i] + f * (traj.x[i + 1] - traj.x[i]))
        ys.append(traj.y[i] + f * (traj.y[i + 1] - traj.y[i]))
        ths.append(traj.theta[i] + f * (traj.theta[i + 1] - traj.theta[i]))
    return np.column_stack([np.concatenate(xs), np.concatenate(ys), np.concatenate(ths)])


def test_the_oracle_sees_a_body_in_a_wall(aisle):
    # the AGV across the aisle (heading pi / 2 in a 1.0 m wide aisle) sticks into both walls;
    # along it, it fits; in the open room it fits at any heading
    poses = np.array([[4.0, 2.0, math.pi / 2], [4.0, 2.0, 0.0], [1.5, 2.0, 0.7]])
    assert sampled_hits(aisle, AGV, poses).tolist() == [True, False, False]


# ------------------------------------------------------------------ the aisle
def test_agv_planned_through_an_aisle_a_disc_around_it_cannot_pass(aisle):
    start, goal = Pose(1.2, 1.0), Pose(6.8, 3.0)
    # the disc around the 1.2 x 0.8 m AGV (radius 0.72 m) does not fit the 1.0 m aisle
    with pytest.raises(NoPath):
        plan(Problem(grid=aisle, start=start, goal=goal, robot=RobotLimits(radius=0.721, **LIMITS)))
    result = plan(Problem(grid=aisle, start=start, goal=goal,
                          robot=RobotLimits(footprint=AGV, **LIMITS)))
    traj = result.trajectory
    assert (traj.x[0], traj.y[0]) == pytest.approx((1.2, 1.0), abs=1e-6)
    assert (traj.x[-1], traj.y[-1]) == pytest.approx((6.8, 3.0), abs=1e-6)
    # through the aisle (x from 3 to 5 m, y from 1.5 to 2.5 m), not around it
    assert np.any((traj.x > 3.5) & (traj.x < 4.5))
    hits = sampled_hits(aisle, AGV, fine_poses(traj, aisle.resolution / 4))
    assert not hits.any()
    assert "footprint" in result.report.stage_times
    assert result.key_points == ()  # guide points of the repair are not reported
    # the disc of the inscribed radius alone (what the search runs on) does collide: the
    # polygon check is what made the difference
    disc = plan(Problem(grid=aisle, start=start, goal=goal,
                        robot=RobotLimits(radius=0.4, **LIMITS)))
    assert sampled_hits(aisle, AGV, fine_poses(disc.trajectory, aisle.resolution / 4)).any()
    assert any("repaired" in w for w in result.report.warnings)


def test_a_footprint_that_cannot_pass_is_refused_by_name(bend):
    # a 2.0 m x 0.8 m robot cannot take the right-angled bend of the 1.0 m corridor (a
    # rectangle of width w passes a corner of two corridors of width a only if it is shorter
    # than 2 (a sqrt 2 - w) = 1.23 m, even sliding freely); its inscribed disc can
    long_robot = rectangle_footprint(2.0, 0.8)
    start, goal = Pose(1.6, 1.0), Pose(4.0, 5.0)
    disc = plan(Problem(grid=bend, start=start, goal=goal,
                        robot=RobotLimits(radius=long_robot.inscribed_radius, **LIMITS)))
    with pytest.raises(PathCollision) as info:
        plan(Problem(grid=bend, start=start, goal=goal,
                     robot=RobotLimits(footprint=long_robot, **LIMITS)))
    exc = info.value
    assert exc.field == "robot.footprint"
    assert exc.t is not None and 0 <= exc.t <= disc.trajectory.duration
    # the place named is where the disc's plan (the first attempt) really collides
    near = fine_poses(disc.trajectory, bend.resolution / 4)
    hit_poses = near[sampled_hits(bend, long_robot.vertices, near)]
    assert len(hit_poses)
    assert np.min(np.hypot(hit_poses[:, 0] - exc.x, hit_poses[:, 1] - exc.y)) < 0.1


def test_a_start_the_footprint_fits_at_no_heading_is_refused(aisle):
    # in the middle of the 1.0 m aisle a 1.02 m wide robot fits at no heading; the AGV fits
    # only along the aisle, not facing across it as asked
    wide = rectangle_footprint(1.2, 1.02)
    with pytest.raises(PathCollision) as info:
        plan(Problem(grid=aisle, start=Pose(4.0, 2.0), goal=Pose(6.8, 3.0),
                     robot=RobotLimits(footprint=wide, **LIMITS)))
    assert info.value.field == "start"
    assert sampled_hits(aisle, wide.vertices, np.array(
        [[4.0, 2.0, th] for th in np.linspace(-math.pi, math.pi, 72, endpoint=False)])).all()
    with pytest.raises(PathCollision) as info:
        plan(Problem(grid=aisle, start=Pose(4.0, 2.0, math.pi / 2), goal=Pose(6.8, 3.0),
                     robot=RobotLimits(footprint=AGV, **LIMITS)))
    assert info.value.field == "start"
    assert (info.value.x, info.value.y, info.value.t) == (4.0, 2.0, 0.0)


def test_radius_beside_a_footprint_is_ignored_with_a_warning():
    grid = OccupancyGrid.from_rows(["." * 40] * 30, resolution=0.1)  # a 4 m x 3 m room
    problem = Problem(grid=grid, start=Pose(1.0, 1.5), goal=Pose(3.0, 1.5),
                      robot=RobotLimits(radius=0.9, footprint=AGV, **LIMITS))
    result = plan(problem)
    assert any("robot.radius (0.9 m) was ignored" in w for w in result.report.warnings)
    # the same plan as without the radius
    alone = plan(dataclasses.replace(problem, robot=RobotLimits(footprint=AGV, **LIMITS)))
    np.testing.assert_array_equal(result.trajectory.x, alone.trajectory.x)
    assert not any("ignored" in w for w in alone.report.warnings)


def test_key_points_with_a_footprint_are_reported_as_given(aisle):
    problem = Problem(grid=aisle, start=Pose(1.0, 1.0), goal=Pose(2.0, 3.0),
                      key_points=(Point(2.2, 1.5),), robot=RobotLimits(footprint=AGV, **LIMITS))
    result = plan(problem)
    assert [(k.x, k.y) for k in result.key_points] == [(2.2, 1.5)]
    assert not sampled_hits(aisle, AGV, fine_poses(result.trajectory, aisle.resolution / 4)).any()


# ------------------------------------------------------------------ turns in place
def test_samples_turning_on_the_spot_are_checked_as_the_turn(aisle):
    """A trajectory whose samples share a position while the heading changes (a turn in
    place, as the pipeline returns them) is checked for the area the turn sweeps: in the
    aisle the AGV can face along it but not turn across it, in the room it can turn."""
    fp = rectangle_footprint(1.2, 0.8)
    grid = blocked_grid(Problem(grid=aisle, start=Pose(0, 0), goal=Pose(1, 1)))
    headings = np.linspace(0.0, math.pi / 2, 25)
    for (x, y), collides in (((4.0, 2.0), True), ((1.5, 2.0), False)):
        poses = np.column_stack([np.full(25, x), np.full(25, y), headings])
        first = check_trajectory(fp, poses, grid)
        assert (first >= 0) == collides
        assert check_turn(fp, x, y, 0.0, math.pi / 2, grid) == collides
        # the oracle, turning in steps of 0.5 mrad: the first colliding heading lies in the
        # interval the check names (or later: the check is conservative by a quarter cell)
        fine = np.linspace(0.0, math.pi / 2, 3000)
        hits = sampled_hits(aisle, fp.vertices, np.column_stack(
            [np.full(fine.size, x), np.full(fine.size, y), fine]))
        assert hits.any() == collides
        if collides:
            assert headings[first] <= fine[np.argmax(hits)] + 1e-12


# ------------------------------------------------------------------ a real map
@pytest.mark.slow
def test_agv_on_the_aws_warehouse_clear_by_sampling(shared_data):
    from trackplan.app import schemas, service

    body = json.loads((shared_data / "scenarios" / "aws_small_warehouse.json").read_text())
    # the scenario's start is 0.59 m from a shelf: the AGV fits there only along it, and its
    # route leaves across it; 0.3 m further east it fits facing its route (bench footprint)
    body["start"]["x"] += 0.3
    body["robot"].pop("radius")
    body["robot"]["footprint"] = [list(p) for p in AGV]
    request = schemas.PlanRequest.model_validate(body)
    problem, result = service.plan_request(request)
    traj = result.trajectory
    grid = problem.grid
    poses = fine_poses(traj, grid.resolution / 2)
    assert not sampled_hits(grid, AGV, poses, unknown_is_free=problem.options.unknown_is_free).any()
    # ... while the unshifted start is refused by name, at t = 0
    body["start"]["x"] -= 0.3
    with pytest.raises(PathCollision) as info:
        service.plan_request(schemas.PlanRequest.model_validate(body))
    assert info.value.t == 0.0
    start = np.array([[body["start"]["x"], body["start"]["y"], 0.0]])
    assert sampled_hits(grid, AGV, start).all()  # facing east (its route) it is in the shelf
