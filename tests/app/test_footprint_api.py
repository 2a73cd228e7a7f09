"""robot.footprint and the simulator's a_max / alpha_max over HTTP (TestClient, one worker).

Independent checks: the footprint plan's samples against brute-force polygon sampling of the
map (tests/planner/test_footprint_plan.py's oracle); the simulator's returned commands against
the limits themselves (consecutive commands differ by at most a_max dt and alpha_max dt, v = 0
while the reference turns on the spot) on a reference built here by integrating a unicycle.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tests.app.test_api import problem_type, wait_ready
from tests.planner.test_footprint_plan import AGV, fine_poses, sampled_hits
from trackplan.app import schemas
from trackplan.app.main import create_app
from trackplan.app.settings import Settings
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.trajectory import Trajectory

LIMITS = {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    db = tmp_path_factory.mktemp("footprint") / "maps.db"
    settings = Settings(db=str(db), workers=1, request_timeout=60)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        wait_ready(c)
        yield c


def _rows(grid: OccupancyGrid) -> list[str]:
    blocked = grid.occupied
    return ["".join("#" if b else "." for b in row) for row in blocked[::-1]]


def _map(grid: OccupancyGrid) -> dict:
    return {"resolution": grid.resolution, "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0},
            "rows": _rows(grid)}


def _request(grid: OccupancyGrid, start, goal, robot: dict) -> dict:
    return {"map": _map(grid), "start": {"x": start[0], "y": start[1], "theta": None},
            "goal": {"x": goal[0], "y": goal[1], "theta": None}, "robot": robot}


def test_footprint_plan_through_the_aisle(client: TestClient, aisle) -> None:
    robot = {**LIMITS, "radius": 0.5, "footprint": [list(p) for p in AGV]}
    r = client.post("/v1/plans", json=_request(aisle, (1.2, 1.0), (6.8, 3.0), robot))
    assert r.status_code == 200, r.text
    body = r.json()
    warnings = body["report"]["warnings"]
    assert any("robot.radius (0.5 m) was ignored" in w for w in warnings)
    samples = body["trajectory"]["samples"]
    traj = Trajectory(**{k: np.array([p[k] for p in samples]) for k in
                         ("t", "x", "y", "theta", "v", "omega", "kappa", "s")})
    assert not sampled_hits(aisle, AGV, fine_poses(traj, aisle.resolution / 4)).any()
    # a disc of the AGV's circumscribed radius does not pass
    disc = {**LIMITS, "radius": 0.721}
    r = client.post("/v1/plans", json=_request(aisle, (1.2, 1.0), (6.8, 3.0), disc))
    assert r.status_code == 422 and problem_type(r) == "goal-unreachable"


def test_footprint_that_cannot_pass_is_a_path_collision(client: TestClient, bend) -> None:
    robot = {**LIMITS, "footprint": [[1.0, 0.4], [-1.0, 0.4], [-1.0, -0.4], [1.0, -0.4]]}
    r = client.post("/v1/plans", json=_request(bend, (1.6, 1.0), (4.0, 5.0), robot))
    assert r.status_code == 422 and problem_type(r) == "path-collision", r.text
    body = r.json()
    assert body["field"] == "robot.footprint"
    assert {"x", "y", "t"} <= body.keys() and body["t"] >= 0
    assert 0 <= body["x"] <= 5.0 and 0 <= body["y"] <= 6.5


@pytest.mark.parametrize(("footprint", "field"), [
    ([[0.5, 0.5], [-0.5, 0.5]], "robot.footprint"),  # too few vertices
    ([[0.5, 0.5], [0.5, 0.5], [-0.5, 0.5], [0.0, -0.5]], "robot.footprint[1]"),  # repeated
    ([[0.5, 0.5], [-0.5, -0.5], [-0.5, 0.5], [0.5, -0.5]], "robot.footprint"),  # a bow tie
    ([[1.5, 0.5], [0.5, 0.5], [0.5, -0.5], [1.5, -0.5]], "robot.footprint"),  # origin outside
    ([[0.5, 0.5], [-0.5, 0.5, 1.0], [0.0, -0.5]], "robot.footprint[1]"),  # not a pair
    ([[0.5, "a"], [-0.5, 0.5], [0.0, -0.5]], "robot.footprint[0][1]"),
])
def test_malformed_footprints_are_named(client: TestClient, aisle, footprint, field) -> None:
    robot = {**LIMITS, "footprint": footprint}
    r = client.post("/v1/plans", json=_request(aisle, (1.2, 1.0), (2.0, 3.0), robot))
    assert r.status_code == 422 and problem_type(r) == "invalid-request", r.text
    body = r.json()
    assert body["field"] == field or any(e["loc"] == field for e in body.get("errors", [])), body


# ------------------------------------------------------------------ the simulator's limits
def _turn_and_stop_reference(dt: float = 0.05) -> dict:
    """Drive 1 m (ramps at 0.5 m/s^2), stop for 0.5 s, turn on the spot by about 1.2 rad
    (omega ramps at 1 rad/s^2), drive on: samples of an exactly integrated unicycle."""
    fine = 0.001
    t = np.arange(0.0, 9.0 + fine / 2, fine)
    v = np.interp(t, [0, 1, 2, 3, 3.5, 6.0, 6.5, 7.5, 9.0], [0, .5, .5, 0, 0, 0, 0, .5, .5])
    w = np.interp(t, [0, 3.5, 4.0, 5.5, 6.0, 9.0], [0, 0, .5, .5, 0, 0])
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * fine)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] * np.cos(theta[1:])
                                                + v[:-1] * np.cos(theta[:-1])) * fine)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] * np.sin(theta[1:])
                                                + v[:-1] * np.sin(theta[:-1])) * fine)])
    step = round(dt / fine)
    idx = np.arange(0, t.size, step)
    return {"samples": [{"t": float(t[i]), "x": float(x[i]), "y": float(y[i]),
                         "theta": float(theta[i]), "v": float(v[i]), "omega": float(w[i])}
                        for i in idx]}


def _simulate(client: TestClient, robot: dict, **extra) -> dict:
    request = {"trajectory": _turn_and_stop_reference(), "dt": 0.01,
               "robot": {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785, **robot}, **extra}
    r = client.post("/v1/simulations", json=request)
    assert r.status_code == 200, r.text
    return r.json()


def test_simulator_acceleration_limits_on_the_wire(client: TestClient) -> None:
    a_max, alpha_max, dt = 0.5, 1.0, 0.01
    body = _simulate(client, {"a_max": a_max, "alpha_max": alpha_max})
    assert body["metrics"]["bound_violations"] == 0
    s = body["samples"]
    t = np.array([p["t"] for p in s])
    v = np.array([p["v"] for p in s])
    w = np.array([p["omega"] for p in s])
    span = np.diff(t)
    assert np.all(np.abs(np.diff(v)) <= a_max * span * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(np.diff(w)) <= alpha_max * span * (1 + 1e-9) + 1e-12)
    # on the spot (the reference's v = 0 while it turns) the robot does not drive
    turning = (t > 4.0) & (t < 5.5)
    assert np.all(np.abs(v[turning]) <= 1e-9) and np.all(np.abs(w[turning]) > 0.3)
    # it tracks: within a few cm of the reference throughout
    assert body["metrics"]["max_error"] < 0.05
    # started 0.2 m and 0.5 rad off the reference, the law's feedback asks for steps: without
    # the limits the commands jump, with them they ramp
    off = {"initial_pose": {"x": 0.0, "y": 0.2, "theta": 0.5}}
    free = _simulate(client, {}, **off)
    w_free = np.array([p["omega"] for p in free["samples"]])
    assert np.max(np.abs(np.diff(w_free))) > 1.2 * alpha_max * dt
    limited = _simulate(client, {"a_max": a_max, "alpha_max": alpha_max}, **off)
    s = limited["samples"]
    t = np.array([p["t"] for p in s])
    assert np.all(np.abs(np.diff([p["v"] for p in s])) <= a_max * np.diff(t) * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(np.diff([p["omega"] for p in s]))
                  <= alpha_max * np.diff(t) * (1 + 1e-9) + 1e-12)


def test_simulator_limits_default_to_none(client: TestClient) -> None:
    request = copy.deepcopy(schemas.SIMULATION_REQUEST_EXAMPLE)
    request["duration"] = 5.0
    omitted = client.post("/v1/simulations", json=request).json()
    request["robot"] = {**request["robot"], "a_max": None, "alpha_max": None}
    null = client.post("/v1/simulations", json=request).json()
    assert omitted["samples"] == null["samples"] and omitted["metrics"] == null["metrics"]
    request["robot"]["a_max"] = 0.0
    r = client.post("/v1/simulations", json=request)
    assert r.status_code == 422 and r.json()["field"] == "robot.a_max"
    # the paper's Test 1 starts 2.24 m off the reference, turning as fast as it may: with an
    # alpha_max its first commands ramp instead
    request["robot"] = {**request["robot"], "a_max": None, "alpha_max": 2.0}
    limited = client.post("/v1/simulations", json=request).json()
    w = np.array([p["omega"] for p in limited["samples"]])
    t = np.array([p["t"] for p in limited["samples"]])
    assert np.all(np.abs(np.diff(w)) <= 2.0 * np.diff(t) * (1 + 1e-9) + 1e-12)
    assert not math.isclose(limited["metrics"]["rms_error"], omitted["metrics"]["rms_error"])
