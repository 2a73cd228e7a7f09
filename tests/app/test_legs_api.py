"""Turning on the spot, stops, reverse legs on the wire: every bad new field is a named 422,
the new problems carry their extensions, a docking plan's samples and key points say what
the robot does, and a real ``trackplan serve`` answers the same."""

from __future__ import annotations

import copy
import json
import math

import httpx
import pytest

from tests.app.test_api import client, problem_type, settings  # noqa: F401 - fixtures
from tests.app.test_server import server  # noqa: F401 - the fixture

CALL_TIMEOUT = 120.0  # s per call: a guard against a freeze, not a benchmark


def hall() -> dict:
    """A 6 m x 1.4 m hall, 0.1 m cells."""
    return {"resolution": 0.1, "rows": ["#" * 60] + ["#" + "." * 58 + "#"] * 12 + ["#" * 60]}


def body(**changes) -> dict:
    b = {"map": hall(), "start": {"x": 0.5, "y": 0.6}, "goal": {"x": 5.0, "y": 0.6},
         "robot": {"radius": 0.2, "v_min": 0.1, "v_max": 1.0, "omega_max": 1.0},
         "options": {"timing": "closed_form"}}
    b.update(copy.deepcopy(changes))
    return b


def docking() -> dict:
    """Leave facing north, stop 1.5 s at a pick point, back into the dock facing west."""
    return body(start={"x": 0.5, "y": 0.6, "theta": math.pi / 2},
                key_points=[{"x": 2.0, "y": 0.8, "stop": True, "dwell": 1.5},
                            {"x": 3.5, "y": 0.7}],
                goal={"x": 5.0, "y": 0.6, "theta": math.pi, "approach": "reverse"})


@pytest.mark.parametrize(("changes", "field"), [
    ({"goal": {"x": 5.0, "y": 0.6, "approach": "backwards"}}, "goal.approach"),
    ({"start": {"x": 0.5, "y": 0.6, "departure": 1}}, "start.departure"),
    ({"key_points": [{"x": 2.0, "y": 0.8, "approach": "sideways"}]}, "key_points[0].approach"),
    ({"key_points": [{"x": 2.0, "y": 0.8, "dwell": -1}]}, "key_points[0].dwell"),
    ({"key_points": [{"x": 2.0, "y": 0.8, "stop": "maybe"}]}, "key_points[0].stop"),
    ({"key_points": [{"x": 2.0, "y": 0.8, "theta": "north"}]}, "key_points[0].theta"),
    ({"options": {"rotate_in_place": "yes"}}, "options.rotate_in_place"),
    ({"options": {"strict_key_points": 2}}, "options.strict_key_points"),
    ({"start": {"x": 0.5, "y": 0.6, "approach": "reverse"}}, "start.approach"),
    ({"goal": {"x": 5.0, "y": 0.6, "departure": "reverse"}}, "goal.departure"),
])
def test_every_bad_new_field_is_a_named_422(client, changes, field):  # noqa: F811
    r = client.post("/v1/plans", json=body(**changes))
    assert r.status_code == 422 and problem_type(r) == "invalid-request"
    assert r.json()["field"] == field


def test_a_stop_without_an_acceleration_limit_is_named(client):  # noqa: F811
    b = body(key_points=[{"x": 2.0, "y": 0.8, "stop": True}])
    b["robot"]["a_max"] = None
    r = client.post("/v1/plans", json=b)
    assert r.status_code == 422 and problem_type(r) == "invalid-request"
    assert r.json()["field"] == "key_points[0].stop" and "a_max" in r.json()["detail"]


def check_new_problems(post) -> None:
    """heading-unreachable, key-point-removed and direction-conflict through ``post`` (a
    callable body -> response)."""
    b = body(start={"x": 0.5, "y": 0.6, "theta": math.pi}, options={"rotate_in_place": False})
    b["robot"]["v_min"] = 0.5  # kappa_max 2 1/m: no U-turn fits the hall
    r = post(b)
    assert r.status_code == 422 and problem_type(r) == "heading-unreachable"
    assert r.json()["field"] == "start.theta" and abs(r.json()["difference"]) > 1.0

    spur = ["#" * 60] * 10 + ["#" * 25 + "." * 8 + "#" * 27] * 22 \
        + ["#" + "." * 58 + "#"] * 7 + ["#" * 60]
    b = body(map={"resolution": 0.1, "rows": spur}, start={"x": 0.5, "y": 0.4},
             goal={"x": 5.5, "y": 0.4}, key_points=[{"x": 2.9, "y": 2.7}],
             options={"rotate_in_place": False, "strict_key_points": True,
                      "timing": "closed_form"})
    r = post(b)
    assert r.status_code == 422 and problem_type(r) == "key-point-removed"
    assert r.json()["index"] == 0 and r.json()["field"] == "key_points[0]"

    r = post(body(start={"x": 0.5, "y": 0.6, "departure": "reverse"},
                  goal={"x": 5.0, "y": 0.6, "approach": "forward"}))
    assert r.status_code == 422 and problem_type(r) == "direction-conflict"
    assert r.json()["leg"] == 0 and "key point" in r.json()["detail"]


def check_docking(answer: dict) -> None:
    samples = answer["trajectory"]["samples"]
    motions = {s["motion"] for s in samples}
    assert motions == {"forward", "reverse", "turn", "stop"}
    for s in samples:
        if s["motion"] in ("turn", "stop"):
            assert s["v"] == 0 and s["kappa"] == 0
        if s["motion"] == "reverse":
            assert s["v"] <= 0
    assert samples[0]["theta"] == pytest.approx(math.pi / 2, abs=1e-3)
    assert math.remainder(samples[-1]["theta"] - math.pi, 2 * math.pi) == \
        pytest.approx(0.0, abs=1e-3)
    stop, through = answer["key_points"]
    assert stop["departure"] - stop["arrival"] >= 1.5
    assert through["arrival"] == through["departure"] > stop["departure"]
    at = [s for s in samples if stop["arrival"] <= s["t"] <= stop["departure"]]
    assert all(math.hypot(s["x"] - 2.0, s["y"] - 0.8) < 1e-9 for s in at)


def test_new_problems_and_a_docking_plan_in_process(client):  # noqa: F811
    check_new_problems(lambda b: client.post("/v1/plans", json=b))
    r = client.post("/v1/plans", json=docking())
    assert r.status_code == 200, r.text
    check_docking(r.json())


@pytest.mark.slow
def test_new_problems_and_a_docking_plan_over_http(server):  # noqa: F811
    s = server()
    with httpx.Client(base_url=s.url, timeout=CALL_TIMEOUT) as c:
        check_new_problems(lambda b: c.post("/v1/plans", json=b))
        r = c.post("/v1/plans", json=docking())
        assert r.status_code == 200, r.text
        check_docking(r.json())


def test_the_readme_docking_example_plans_as_the_readme_says(client):  # noqa: F811
    from pathlib import Path

    from trackplan.app.schemas.convert import to_trajectory
    from trackplan.app.schemas.simulations import TrajectoryIn
    from trackplan.control.simulate import simulate
    from trackplan.control.tracking import SimRobot

    request = json.loads((Path(__file__).resolve().parents[2] / "docs" / "examples"
                          / "docking.json").read_text())
    r = client.post("/v1/plans", json=request)
    assert r.status_code == 200, r.text
    answer = r.json()
    samples = answer["trajectory"]["samples"]
    assert answer["report"]["duration"] == pytest.approx(24.00, abs=0.05)
    assert answer["report"]["length"] == pytest.approx(9.11, abs=0.02)
    pick, staging = answer["key_points"]
    assert pick["arrival"] == pytest.approx(8.00, abs=0.05)
    assert pick["departure"] == pytest.approx(11.00, abs=0.05)
    assert staging["arrival"] == staging["departure"] == pytest.approx(18.36, abs=0.05)
    assert {s["motion"] for s in samples} == {"forward", "reverse", "turn", "stop"}
    assert samples[0]["theta"] == pytest.approx(math.pi / 2, abs=1e-3)
    last = samples[-1]
    assert (last["x"], last["y"]) == (pytest.approx(7.5, abs=1e-9), pytest.approx(3.4, abs=1e-9))
    assert math.remainder(last["theta"] - math.pi, 2 * math.pi) == pytest.approx(0, abs=1e-3)
    assert min(s["v"] for s in samples) == pytest.approx(-0.8, abs=1e-3)
    backing = [s for s in samples if s["t"] > staging["departure"] and s["motion"] != "turn"]
    assert all(s["v"] <= 0 for s in backing)
    run = simulate(to_trajectory(TrajectoryIn.model_validate({"samples": samples})),
                   robot=SimRobot(v_min=0.0, v_max=0.8, omega_max=1.0), dt=0.005)
    assert run.metrics.max_error <= 2e-5
