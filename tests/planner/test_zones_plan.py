"""Zones in whole plans on the reference maps (../shared/data; skipped without it): a BLOCKED
zone across the shortest route is gone around with the robot's disc clear of it (brute
force), a SPEED_LIMIT zone caps the speed exactly there (samples at 0.01 s), a RESTRICTED
DIRECTED zone in an aisle sends the robot the other way round, other zone types are warned
about, and points in BLOCKED zones are refused by name."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from trackplan.app import schemas
from trackplan.planner import plan, zones
from trackplan.planner.errors import PointInBlockedZone, ZoneInvalid
from trackplan.planner.problem import Point, Pose

pytestmark = pytest.mark.slow

_PLANS: dict = {}


def scenario(shared_data, name: str, **options):
    body = json.loads((shared_data / "scenarios" / f"{name}.json").read_text())
    body.setdefault("options", {}).update(options)
    return schemas.to_problem(schemas.PlanRequest.model_validate(body))


def baseline(shared_data, name: str, **options):
    key = (name, tuple(sorted(options.items())))
    if key not in _PLANS:
        problem = scenario(shared_data, name, **options)
        _PLANS[key] = (problem, plan(problem))
    return _PLANS[key]


def square(cx: float, cy: float, half: float) -> list[dict]:
    return [{"x": cx - half, "y": cy - half}, {"x": cx + half, "y": cy - half},
            {"x": cx + half, "y": cy + half}, {"x": cx - half, "y": cy + half}]


def zone_set(*zone_list: dict) -> zones.ZoneSet:
    return zones.parse_zone_set({"mapId": "site", "zoneSetId": "test", "zones": list(zone_list)})


def brute_distance(xy: np.ndarray, vertices: list[dict]) -> np.ndarray:
    """Distance (m) from each point to the closed polygon, independently: 0 inside
    (matplotlib's point-in-polygon), else the nearest of the edges sampled every 0.5 mm."""
    poly = np.array([(v["x"], v["y"]) for v in vertices])
    inside = MplPath(poly).contains_points(xy)
    edges = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        n = max(2, int(np.hypot(*(b - a)) / 5e-4) + 1)
        edges.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    pts = np.vstack(edges)
    out = np.empty(len(xy))
    for i in range(0, len(xy), 2000):
        d = np.hypot(xy[i:i + 2000, None, 0] - pts[None, :, 0],
                     xy[i:i + 2000, None, 1] - pts[None, :, 1])
        out[i:i + 2000] = d.min(axis=1)
    return np.where(inside, 0.0, out)


def test_blocked_zone_across_the_route_is_gone_around(shared_data):
    problem, free = baseline(shared_data, "nav2_depot", sample_dt=0.01)
    traj = free.trajectory
    i = len(traj) // 4
    cx, cy = float(traj.x[i]), float(traj.y[i])
    vertices = square(cx, cy, 0.6)
    zs = zone_set({"zoneId": "spill", "zoneType": "BLOCKED", "vertices": vertices})
    before = np.column_stack([traj.x, traj.y])
    assert np.min(brute_distance(before, vertices)) == 0.0  # the zone is across the route
    result = plan(replace(problem, zones=zs))
    after = result.trajectory
    pts = np.vstack([np.column_stack([after.x, after.y]), result.smoothed])
    # 0.01 s samples at <= 1 m/s are <= 1 cm apart: the disc between them is covered to 5 mm
    gap = float(np.max(np.hypot(np.diff(after.x), np.diff(after.y))))
    clearance = brute_distance(pts, vertices)
    assert np.min(clearance) >= problem.robot.radius - 5e-4, np.min(clearance)
    assert np.min(clearance) - gap / 2 >= problem.robot.radius - 6e-3
    assert result.report.length > free.report.length


def test_speed_limit_zone_caps_the_speed_there(shared_data):
    problem, free = baseline(shared_data, "nav2_depot", sample_dt=0.01)
    traj = free.trajectory
    fast = np.flatnonzero(traj.v > 0.95 * problem.robot.v_max)
    i = int(fast[len(fast) // 2])
    cap = 0.3
    vertices = square(float(traj.x[i]), float(traj.y[i]), 1.0)
    zs = zone_set({"zoneId": "crossing", "zoneType": "SPEED_LIMIT", "maximumSpeed": cap,
                   "vertices": vertices})
    result = plan(replace(problem, zones=zs))
    t = result.trajectory
    xy = np.column_stack([t.x, t.y])
    dist = brute_distance(xy, vertices)
    inside = dist == 0.0
    assert inside.sum() > 100
    assert np.max(np.abs(t.v[inside])) <= cap * (1 + 1e-6)
    # exactly there: the speed comes down to the cap inside, and is not held down far away
    assert np.max(t.v[inside]) >= 0.98 * cap
    a_max = problem.robot.a_max
    reach = (problem.robot.v_max**2 - cap**2) / (2 * a_max) + 0.5
    far = dist > reach
    assert np.max(t.v[far]) >= 0.95 * problem.robot.v_max
    # slowing down before it within a_max (finite differences of the 0.01 s samples)
    accel = np.diff(t.v) / np.diff(t.t)
    assert np.max(np.abs(accel)) <= a_max * (1 + 1e-3)
    entry = int(np.argmax(inside))
    assert t.v[max(entry - 1, 0)] <= cap * (1 + 1e-3)
    assert result.report.duration > free.report.duration


def _aisle_problem(shared_data):
    """The synthetic warehouse's first aisle (x in [7.5, 9.5]), from its bottom to its top."""
    problem = scenario(shared_data, "synthetic_warehouse")
    return replace(problem, start=Pose(8.5, 5.0), goal=Pose(8.5, 17.0), key_points=())


def test_restricted_directed_aisle_forces_the_other_way(shared_data):
    problem = _aisle_problem(shared_data)
    straight = plan(problem)
    assert straight.report.length < 12.5  # straight up the aisle
    vertices = [{"x": 7.0, "y": 7.0}, {"x": 10.0, "y": 7.0}, {"x": 10.0, "y": 15.0},
                {"x": 7.0, "y": 15.0}]
    zs = zone_set({"zoneId": "one-way-down", "zoneType": "DIRECTED",
                   "direction": -math.pi / 2, "directedLimitation": "RESTRICTED",
                   "vertices": vertices})
    result = plan(replace(problem, zones=zs))
    t = result.trajectory
    # the heading of travel of every step whose midpoint is in the zone: never upwards
    mid = np.column_stack([0.5 * (t.x[1:] + t.x[:-1]), 0.5 * (t.y[1:] + t.y[:-1])])
    step = np.column_stack([np.diff(t.x), np.diff(t.y)])
    moving = np.hypot(step[:, 0], step[:, 1]) > 1e-6
    in_zone = (brute_distance(mid, vertices) == 0.0) & moving
    assert not np.any(step[in_zone, 1] > 0)
    # the way round: out of the aisle, up another one, back in from the top
    assert result.report.length > straight.report.length + 5.0
    assert np.min(t.x) < 7.5 or np.max(t.x) > 9.5


def test_other_zone_types_are_reported(shared_data):
    problem = _aisle_problem(shared_data)
    zs = zone_set({"zoneId": "handover", "zoneType": "RELEASE", "releaseLossBehavior": "STOP",
                   "vertices": square(8.5, 11.0, 0.5)},
                  {"zoneId": "elsewhere", "zoneType": "LINE_GUIDED",
                   "vertices": square(30.0, 10.0, 0.5)})
    result = plan(replace(problem, zones=zs))
    crossing = [w for w in result.report.warnings if "zone" in w]
    assert len(crossing) == 1 and "'handover'" in crossing[0]


def test_points_in_blocked_zones_are_refused(shared_data):
    problem = _aisle_problem(shared_data)
    problem = replace(problem, key_points=(Point(8.5, 11.0),))
    zs = zone_set({"zoneId": "pallet", "zoneType": "BLOCKED", "vertices": square(8.5, 11.0, 0.3)})
    with pytest.raises(PointInBlockedZone) as err:
        plan(replace(problem, zones=zs))
    assert err.value.field == "key_points[0]" and err.value.zone_id == "pallet"
    zs = zone_set({"zoneId": "far", "zoneType": "BLOCKED", "vertices": square(50.0, 11.0, 0.3)})
    with pytest.raises(ZoneInvalid) as err2:
        plan(replace(problem, zones=zs))
    assert err2.value.field == "zones.zones[0].vertices[0]"
