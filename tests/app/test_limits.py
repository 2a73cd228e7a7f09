"""The robot limits on the wire: omitted and null differ (documented defaults against the
paper's unbounded model), the wheel fields come together, every bad value is a named 422, and
the report echoes the limits enforced and the peaks reached."""

from __future__ import annotations

import copy

import pytest
from fastapi.testclient import TestClient

from tests.app.test_api import problem_type, wait_ready
from trackplan.app import schemas
from trackplan.app.main import create_app
from trackplan.app.settings import Settings
from trackplan.planner.problem import AT_REST_IF_A_MAX


def body(robot: dict | None = None, options: dict | None = None, drop=()) -> dict:
    out = copy.deepcopy(schemas.PLAN_REQUEST_EXAMPLE)
    for name in drop:
        out["robot"].pop(name, None)
    out["robot"].update(robot or {})
    out["options"].update(options or {})
    return out


def problem_of(data: dict):
    return schemas.to_problem(schemas.PlanRequest.model_validate(data))


def test_omitted_acceleration_limits_take_the_documented_defaults():
    robot = problem_of(body(drop=("a_max", "alpha_max"))).robot
    assert (robot.a_max, robot.alpha_max) == (0.5, 1.0)
    # the example sends explicit nulls: the paper's unbounded model
    robot = problem_of(body()).robot
    assert (robot.a_max, robot.alpha_max) == (None, None)
    assert problem_of(body({"a_max": 0.8})).robot.a_max == 0.8


def test_omitted_boundary_speeds_are_rest_when_a_max_is_in_force():
    defaulted = problem_of(body(drop=("a_max",)))
    assert defaulted.options.start_speed is AT_REST_IF_A_MAX
    assert defaulted.options.boundary_speeds(defaulted.robot) == (0.0, 0.0)
    given = problem_of(body({"a_max": 1.0}))
    assert given.options.boundary_speeds(given.robot) == (0.0, 0.0)
    # no a_max in force: free; an explicit null is free whatever a_max is
    free = problem_of(body())
    assert free.options.boundary_speeds(free.robot) == (None, None)
    null = problem_of(body({"a_max": 1.0}, {"start_speed": None, "end_speed": 0.2}))
    assert null.options.boundary_speeds(null.robot) == (None, 0.2)


def test_the_new_robot_fields_reach_the_library():
    robot = problem_of(body({"jerk_max": 2.0, "wheel_radius": 0.05, "track_width": 0.4,
                             "wheel_speed_max": 20.0})).robot
    assert (robot.jerk_max, robot.wheel_radius, robot.track_width, robot.wheel_speed_max) == (
        2.0, 0.05, 0.4, 20.0)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    db = tmp_path_factory.mktemp("limits") / "maps.db"
    settings = Settings(db=str(db), workers=1, request_timeout=60)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        wait_ready(c)
        yield c


@pytest.mark.parametrize(("robot", "field"), [
    ({"jerk_max": 0}, "robot.jerk_max"),
    ({"jerk_max": -1.0}, "robot.jerk_max"),
    ({"jerk_max": "fast"}, "robot.jerk_max"),
    ({"wheel_radius": 0.0, "track_width": 0.4, "wheel_speed_max": 10.0}, "robot.wheel_radius"),
    ({"wheel_radius": 0.05, "track_width": -0.4, "wheel_speed_max": 10.0}, "robot.track_width"),
    ({"wheel_radius": 0.05, "track_width": 0.4, "wheel_speed_max": 0}, "robot.wheel_speed_max"),
    ({"wheel_radius": 0.05}, "robot.track_width"),
    ({"track_width": 0.4, "wheel_speed_max": 10.0}, "robot.wheel_radius"),
    ({"wheel_speed_max": 10.0}, "robot.wheel_radius"),
    ({"a_max": 0}, "robot.a_max"),
    ({"alpha_max": -1.0}, "robot.alpha_max"),
])
def test_bad_limits_are_named_422s(client, robot, field):
    r = client.post("/v1/plans", json=body(robot))
    assert r.status_code == 422, r.text
    assert problem_type(r) == "invalid-request"
    assert r.json()["field"] == field


def test_an_alpha_limit_that_cannot_hold_is_a_named_422(client):
    r = client.post("/v1/plans", json=body({"a_max": 1.0, "alpha_max": 1e-4}))
    assert r.status_code == 422, r.text
    doc = r.json()
    assert doc["field"] == "robot.alpha_max"
    assert "s = " in doc["detail"]


def test_report_echoes_limits_and_peaks(client):
    r = client.post("/v1/plans", json=body(
        {"wheel_radius": 0.05, "track_width": 0.3, "wheel_speed_max": 30.0},
        drop=("a_max", "alpha_max")))
    assert r.status_code == 200, r.text
    report = r.json()["report"]
    assert report["limits"] == {
        "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785, "a_max": 0.5, "alpha_max": 1.0,
        "jerk_max": None, "wheel_radius": 0.05, "track_width": 0.3, "wheel_speed_max": 30.0,
        "start_speed": 0.0, "end_speed": 0.0}
    peaks = report["peaks"]
    assert 0 < peaks["a"] <= 0.5 * (1 + 1e-6)
    assert 0 <= peaks["alpha"] <= 1.0 * (1 + 1e-6)
    assert 0 < peaks["wheel_speed"] <= 30.0 * (1 + 1e-6)
    samples = r.json()["trajectory"]["samples"]
    assert samples[0]["v"] == 0.0 and samples[-1]["v"] == 0.0  # rest to rest by default
