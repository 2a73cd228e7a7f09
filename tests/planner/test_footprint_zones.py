"""A robot with a footprint keeps its whole body out of BLOCKED zones, as a disc does: the
footprint checks run on the map's blocked cells joined with the zones' (planner/zones.py,
body_blocked), checked here by sampling the polygon densely at every pose against the zone
polygon (matplotlib's point-in-polygon), independently of the planner's rasters."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from tests.planner.test_footprint_plan import AGV, LIMITS, body_points, fine_poses, sampled_hits
from trackplan.planner import plan, zones
from trackplan.planner.problem import Pose, Problem, RobotLimits


def _body_in_polygon(poses: np.ndarray, vertices: list[dict], body=AGV) -> np.ndarray:
    """(n,) bool: some sampled point of the robot's body (its footprint, robot frame) at each
    pose lies in the polygon."""
    poly = MplPath(np.array([(v["x"], v["y"]) for v in vertices]))
    pts = body_points(body, 0.01)
    out = np.zeros(len(poses), dtype=bool)
    for i, (x, y, th) in enumerate(poses):
        c, s = math.cos(th), math.sin(th)
        world = np.column_stack([x + c * pts[:, 0] - s * pts[:, 1],
                                 y + s * pts[:, 0] + c * pts[:, 1]])
        out[i] = poly.contains_points(world).any()
    return out


def test_a_footprint_goes_around_a_blocked_zone_on_its_route():
    from trackplan.planner.maps import OccupancyGrid

    # an empty 8 m x 5 m hall with walls round it, 5 cm cells
    rows = ["#" * 160] + ["#" + "." * 158 + "#"] * 98 + ["#" * 160]
    grid = OccupancyGrid.from_rows(rows, 0.05)
    problem = Problem(grid=grid, start=Pose(1.5, 2.5, 0.0), goal=Pose(6.5, 2.5, 0.0),
                      robot=RobotLimits(footprint=AGV, **LIMITS))
    free = plan(problem)
    # a 0.4 m pallet square on the straight route, halfway
    cx, cy, h = 4.0, 2.5, 0.2
    vertices = [{"x": cx - h, "y": cy - h}, {"x": cx + h, "y": cy - h},
                {"x": cx + h, "y": cy + h}, {"x": cx - h, "y": cy + h}]
    assert _body_in_polygon(fine_poses(free.trajectory, 0.01), vertices).any()
    zone_set = zones.parse_zone_set({"mapId": "site", "zoneSetId": "z", "zones": [
        {"zoneId": "pallet", "zoneType": "BLOCKED", "vertices": vertices}]})
    result = plan(dataclasses.replace(problem, zones=zone_set))
    after = fine_poses(result.trajectory, 0.01)
    assert not _body_in_polygon(after, vertices).any()
    assert result.report.length > free.report.length


SMALL_AGV = [(0.35, 0.25), (-0.35, 0.25), (-0.35, -0.25), (0.35, -0.25)]  # 0.7 m x 0.5 m


@pytest.mark.slow
def test_a_footprint_keeps_out_of_a_blocked_zone_on_the_depot(shared_data):
    from tests.planner.test_zones_plan import scenario

    problem = scenario(shared_data, "nav2_depot")
    robot = dataclasses.replace(problem.robot, radius=0.0, footprint=SMALL_AGV)
    problem = dataclasses.replace(problem, robot=robot)
    free = plan(problem)
    traj = free.trajectory
    i = int(np.argmin(np.abs(traj.s - 0.25 * traj.s[-1])))
    cx, cy, h = float(traj.x[i]), float(traj.y[i]), 0.3
    vertices = [{"x": cx - h, "y": cy - h}, {"x": cx + h, "y": cy - h},
                {"x": cx + h, "y": cy + h}, {"x": cx - h, "y": cy + h}]
    assert _body_in_polygon(fine_poses(traj, 0.01), vertices, SMALL_AGV).any()
    zone_set = zones.parse_zone_set({"mapId": "depot", "zoneSetId": "z", "zones": [
        {"zoneId": "spill", "zoneType": "BLOCKED", "vertices": vertices}]})
    result = plan(dataclasses.replace(problem, zones=zone_set))
    assert not _body_in_polygon(fine_poses(result.trajectory, 0.01), vertices, SMALL_AGV).any()
    # and the body stays off the map's own blocked cells, by the same sampling
    poses = fine_poses(result.trajectory, 0.01)
    assert not sampled_hits(problem.grid, SMALL_AGV, poses).any()
