"""planner.exports: VDA 5050 orders validate against the official schemas of 2.0.0, 2.1.0 and
3.0.0, their NURBS evaluated independently (our own de Boor, below) stay within 1 cm of the
plan, and the CSV and nav_msgs/Path exports say what they should."""

from __future__ import annotations

import copy
import json
import math
from datetime import UTC, datetime

import numpy as np
import pytest

from trackplan.planner import Point, Pose, Problem, RobotLimits, plan
from trackplan.planner.exports import (
    CSV_COLUMNS,
    Waypoint,
    fit_nurbs,
    nav_path,
    order,
    trajectory_csv,
)
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.problem import PlanOptions

SCHEMA_FILES = {"2.0.0": "order.schema.v2.0.0.json", "2.1.0": "order.schema.v2.1.0.json",
                "3.0.0": "order.schema.v3.0.json"}
TOLERANCE = 0.01  # m: the bound on the NURBS


# -- an independent evaluation ----------------------------------------------------------------
def de_boor(knots: list[float], control: list[tuple[float, float]], weights: list[float],
            degree: int, u: float) -> np.ndarray:
    """A point of the NURBS at u by de Boor's algorithm on homogeneous coordinates."""
    n = len(control)
    k = int(np.searchsorted(knots, u, side="right")) - 1
    k = min(max(k, degree), n - 1)
    d = [np.array([control[j][0] * weights[j], control[j][1] * weights[j], weights[j]])
         for j in range(k - degree, k + 1)]
    for r in range(1, degree + 1):
        for j in range(degree, r - 1, -1):
            i = j + k - degree
            span = knots[i + degree - r + 1] - knots[i]
            a = 0.0 if span == 0 else (u - knots[i]) / span
            d[j] = (1 - a) * d[j - 1] + a * d[j]
    return d[degree][:2] / d[degree][2]


def curve_points(trajectory: dict, count: int = 2000) -> np.ndarray:
    knots = trajectory["knotVector"]
    control = [(c["x"], c["y"]) for c in trajectory["controlPoints"]]
    weights = [c.get("weight", 1.0) for c in trajectory["controlPoints"]]
    return np.array([de_boor(knots, control, weights, trajectory.get("degree", 1), u)
                     for u in np.linspace(0.0, 1.0, count)])


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    a, b = polyline[:-1], polyline[1:]
    d = b - a
    out = np.empty(len(points))
    for i, q in enumerate(points):
        t = np.clip(((q - a) * d).sum(1) / np.maximum((d * d).sum(1), 1e-300), 0, 1)
        out[i] = np.min(np.hypot(*(a + t[:, None] * d - q).T))
    return out


# -- a plan to export -------------------------------------------------------------------------
def wall_plan(timing: str = "closed_form"):
    rows = ["." * 40 for _ in range(6)] + ["." * 18 + "####" + "." * 18 for _ in range(10)]
    problem = Problem(
        grid=OccupancyGrid.from_rows(rows, resolution=0.1),
        start=Pose(0.5, 0.5, 0.3), goal=Pose(3.5, 0.5, -2.0),
        key_points=(Point(2.0, 1.3),),
        robot=RobotLimits(radius=0.1, v_min=0.1, v_max=1.0, omega_max=0.785, a_max=0.5),
        options=PlanOptions(timing=timing, start_speed=0.0, end_speed=0.0))
    return problem, plan(problem)


@pytest.fixture(scope="module")
def planned():
    return wall_plan()


def waypoints_of(problem, result) -> list[Waypoint]:
    nodes = [Waypoint("start", problem.start.x, problem.start.y, problem.start.theta)]
    nodes += [Waypoint(f"kp{i}", k.x, k.y) for i, k in enumerate(result.key_points)
              if k.status == "passed"]
    return nodes + [Waypoint("goal", problem.goal.x, problem.goal.y, problem.goal.theta)]


def export(problem, result, version: str = "2.1.0") -> dict:
    return order(result.smoothed, result.trajectory, waypoints_of(problem, result),
                 version=version, map_id="site-a", order_id="o-1",
                 timestamp=datetime(2026, 12, 15, 12, 0, 0, 120000, tzinfo=UTC))


def strict(schema: dict) -> dict:
    """The schema with ``additionalProperties: false`` on every object that lists its
    properties: a member the version does not define fails too."""
    schema = copy.deepcopy(schema)

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "object" and "properties" in node:
                node.setdefault("additionalProperties", False)
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(schema)
    return schema


# -- the tests --------------------------------------------------------------------------------
@pytest.mark.parametrize("version", sorted(SCHEMA_FILES))
def test_orders_validate_against_the_official_schema(planned, shared_data, version) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((shared_data / "vda5050" / SCHEMA_FILES[version]).read_text())
    message = export(*planned, version=version)
    jsonschema.Draft202012Validator(schema).validate(message)
    jsonschema.Draft202012Validator(strict(schema)).validate(message)
    assert message["version"] == version and message["orderId"] == "o-1"
    assert message["timestamp"] == "2026-12-15T12:00:00.120Z"
    nodes, edges = message["nodes"], message["edges"]
    assert [n["nodeId"] for n in nodes] == ["start", "kp0", "goal"]
    assert [n["sequenceId"] for n in nodes] == [0, 2, 4]
    assert [e["sequenceId"] for e in edges] == [1, 3]
    assert all(x["released"] is True for x in nodes + edges)
    assert all(n["nodePosition"]["mapId"] == "site-a" for n in nodes)
    assert nodes[0]["nodePosition"]["theta"] == pytest.approx(0.3)
    assert nodes[2]["nodePosition"]["theta"] == pytest.approx(-2.0)
    assert "theta" not in nodes[1]["nodePosition"]
    speed = "maximumSpeed" if version == "3.0.0" else "maxSpeed"
    assert all(speed in e for e in edges)
    if version != "3.0.0":
        assert [(e["startNodeId"], e["endNodeId"]) for e in edges] == [("start", "kp0"),
                                                                        ("kp0", "goal")]


def test_each_edge_reproduces_the_plan_within_1_cm(planned) -> None:
    problem, result = planned
    message = export(problem, result)
    traj = result.trajectory
    samples = np.column_stack([traj.x, traj.y])
    path = np.asarray(result.smoothed)
    curves = []
    for node, edge, nxt in zip(message["nodes"], message["edges"], message["nodes"][1:],
                               strict=False):
        nurbs = edge["trajectory"]
        knots, count = nurbs["knotVector"], len(nurbs["controlPoints"])
        assert nurbs["degree"] == 3 and len(knots) == count + 4
        assert knots[:4] == [0.0] * 4 and knots[-4:] == [1.0] * 4
        assert all(0.0 <= a <= b <= 1.0 for a, b in zip(knots, knots[1:], strict=False))
        points = curve_points(nurbs)
        for end, at in ((node, points[0]), (nxt, points[-1])):  # the edge meets its nodes
            pos = end["nodePosition"]
            assert math.hypot(pos["x"] - at[0], pos["y"] - at[1]) < 1e-9
        # every point of the curve is near the planned path ...
        assert distance_to_polyline(points[::5], path).max() < TOLERANCE
        curves.append(points)
    # ... and every planned sample near the curve (curve points 1 mm apart or closer)
    allc = np.vstack(curves)
    gap = np.min(np.hypot(samples[:, None, 0] - allc[None, :, 0],
                          samples[:, None, 1] - allc[None, :, 1]), axis=1)
    print(f"largest sample-to-NURBS distance: {gap.max() * 1000:.3f} mm")
    assert gap.max() < TOLERANCE
    lengths = sum(e["length"] for e in message["edges"])
    assert lengths == pytest.approx(traj.length, abs=0.01)
    speeds = [e["maxSpeed"] for e in message["edges"]]
    assert max(speeds) == pytest.approx(float(np.abs(traj.v).max()))
    assert all(0 < s <= problem.robot.v_max * (1 + 1e-6) for s in speeds)


def test_a_real_site_route_stays_within_1_cm(shared_data) -> None:
    from trackplan.app import schemas, service

    body = json.loads((shared_data / "scenarios" / "nav2_depot.json").read_text())
    request = schemas.PlanRequest.model_validate(body)
    problem, result = service.plan_request(request)
    message = export(problem, result, version="3.0.0")
    samples = np.column_stack([result.trajectory.x, result.trajectory.y])
    allc = np.vstack([curve_points(e["trajectory"], 4000) for e in message["edges"]])
    gap = np.array([np.min(np.hypot(*(allc - q).T)) for q in samples])
    print(f"depot: {len(message['edges'])} edges, "
          f"{sum(len(e['trajectory']['controlPoints']) for e in message['edges'])} control "
          f"points, largest sample-to-NURBS distance {gap.max() * 1000:.3f} mm")
    assert gap.max() < TOLERANCE
    assert distance_to_polyline(allc[::7], np.asarray(result.smoothed)).max() < TOLERANCE


def test_fit_of_a_tight_circle_and_degenerate_paths() -> None:
    s = np.linspace(0, 1.5 * math.pi, 3000)
    circle = np.column_stack([0.2 * np.cos(s), 0.2 * np.sin(s)])
    nurbs = fit_nurbs(circle, tolerance=0.001)
    assert nurbs.max_error <= 0.001
    trajectory = {"degree": 3, "knotVector": nurbs.knots.tolist(),
                  "controlPoints": [{"x": x, "y": y} for x, y in nurbs.control_points]}
    radius = np.hypot(*curve_points(trajectory).T)
    assert np.abs(radius - 0.2).max() < 0.002
    point = fit_nurbs(np.array([[1.0, 2.0]]))
    assert point.control_points.shape == (4, 2) and point.max_error == 0.0
    line = fit_nurbs(np.array([[0.0, 0.0], [1.0, 0.0]]))
    assert line.max_error < 1e-9


def test_csv_has_the_header_and_one_line_per_sample(planned) -> None:
    _problem, result = planned
    text = trajectory_csv(result.trajectory)
    lines = text.split("\r\n")
    assert lines[0] == ",".join(CSV_COLUMNS) == "t,x,y,theta,v,omega,kappa,s"
    assert lines[-1] == "" and len(lines) - 2 == len(result.trajectory)
    first = [float(v) for v in lines[1].split(",")]
    assert first == [float(getattr(result.trajectory, c)[0]) for c in CSV_COLUMNS]
    labelled = trajectory_csv(result.trajectory, ["forward"] * len(result.trajectory))
    assert labelled.split("\r\n")[0].endswith(",s,motion")


def test_nav_path_poses_carry_unit_quaternions_of_the_heading(planned) -> None:
    _problem, result = planned
    stamp = datetime(2026, 12, 15, 12, 0, tzinfo=UTC)
    msg = nav_path(result.trajectory, stamp=stamp)
    assert msg["header"]["frame_id"] == "map"
    assert msg["header"]["stamp"] == {"sec": int(stamp.timestamp()), "nanosec": 0}
    assert len(msg["poses"]) == len(result.trajectory)
    for pose, theta in zip(msg["poses"], result.trajectory.theta, strict=True):
        q = pose["pose"]["orientation"]
        assert q["x"] == 0.0 and q["y"] == 0.0 and q["w"] >= 0.0
        assert math.isclose(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2, 1.0)
        yaw = 2 * math.atan2(q["z"], q["w"])
        assert math.isclose(math.cos(yaw), math.cos(theta), abs_tol=1e-12)
        assert math.isclose(math.sin(yaw), math.sin(theta), abs_tol=1e-12)
        assert pose["header"]["frame_id"] == "map"
    times = [p["header"]["stamp"]["sec"] + p["header"]["stamp"]["nanosec"] * 1e-9
             for p in msg["poses"]]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))


def test_a_reversed_leg_is_marked_with_the_orientation_fields(shared_data) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from trackplan.planner.trajectory import Trajectory

    n = 41
    x = np.linspace(0.0, 2.0, n)
    traj = Trajectory(t=np.linspace(0.0, 4.0, n), x=x, y=np.zeros(n), theta=np.full(n, math.pi),
                      v=np.full(n, -0.5), omega=np.zeros(n), kappa=np.zeros(n), s=x.copy())
    path = np.column_stack([np.linspace(0.0, 2.0, 21), np.zeros(21)])
    for version in SCHEMA_FILES:
        message = order(path, traj, [Waypoint("a", 0.0, 0.0, math.pi), Waypoint("b", 2.0, 0.0)],
                        version=version, map_id="m", order_id="o")
        schema = json.loads((shared_data / "vda5050" / SCHEMA_FILES[version]).read_text())
        jsonschema.Draft202012Validator(strict(schema)).validate(message)
        edge = message["edges"][0]
        assert edge["orientation"] == pytest.approx(math.pi)
        assert edge["orientationType"] == "TANGENTIAL"
        assert edge["maximumSpeed" if version == "3.0.0" else "maxSpeed"] == 0.5
        assert edge["length"] == pytest.approx(2.0)
        assert message["nodes"][0]["nodePosition"]["theta"] == pytest.approx(math.pi)
