"""app.schemas: docs/api.md's bodies validate, every error names its field, converters are exact."""

from __future__ import annotations

import base64
import copy
import io
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image
from pydantic import BaseModel, TypeAdapter, ValidationError

from trackplan.app import schemas
from trackplan.app.errors import MapNotFound, problem_for
from trackplan.planner.errors import InvalidInput, MapTooLarge
from trackplan.planner.problem import (
    KeyPointResult,
    Plan,
    PlanOptions,
    PlanReport,
    Problem,
    TimingReport,
)
from trackplan.planner.trajectory import Trajectory

# ---- the bodies of docs/api.md, verbatim ---------------------------------------------------
API_PLAN_REQUEST = json.loads("""
{
  "map": {
    "resolution": 0.05,
    "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0},
    "rows": ["..........", "...@@.....", ".........."]
  },
  "start": {"x": 0.1, "y": 0.1, "theta": null},
  "goal": {"x": 0.45, "y": 0.1, "theta": null},
  "key_points": [{"x": 0.3, "y": 0.05}],
  "robot": {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785,
            "a_max": null, "alpha_max": null},
  "options": {"timing": "nlp", "sample_dt": 0.05}
}
""")

API_PLAN_RESPONSE = json.loads("""
{
  "plan_id": "9c1d7e0b5a3f42d8b6e4a2c0f1e3d5b7a9c8e6f4d2b0a1c3e5f7d9b8a6c4e2f0",
  "trajectory": {"samples": [
    {"t": 0.0, "x": 0.1, "y": 0.1, "theta": 0.0, "v": 1.0, "omega": 0.0, "kappa": 0.0, "s": 0.0,
     "motion": "forward"}
  ]},
  "path": {"grid": [[0.1, 0.1]], "smoothed": [[0.1, 0.1]]},
  "key_points": [{"x": 0.3, "y": 0.05, "status": "passed", "deviation": 0.0,
                  "arrival": 0.2, "departure": 0.2}],
  "report": {
    "length": 0.0, "duration": 0.0, "max_abs_kappa": 0.0, "kappa_max": 7.85,
    "timing": {"method": "nlp", "status": "Solve_Succeeded", "iterations": 12, "points": 1000,
               "solve_time": 0.01, "closed_form_duration": 0.0, "nlp_duration": 0.0,
               "max_relative_dt_deviation": 0.0},
    "stage_times": {"search": 0.0, "smoothing": 0.0, "timing": 0.0, "total": 0.0},
    "warnings": [],
    "limits": {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785, "a_max": 0.5, "alpha_max": 1.0,
               "jerk_max": null, "wheel_radius": null, "track_width": null,
               "wheel_speed_max": null, "start_speed": 0.0, "end_speed": 0.0},
    "peaks": {"a": 0.5, "alpha": 0.8, "jerk": 4.2, "wheel_speed": null}
  }
}
""")

# docs/api.md writes the trajectory as a placeholder string; the test puts two real samples there.
API_SIMULATION_REQUEST = json.loads("""
{
  "trajectory": {"samples": ["...as returned by /v1/plans..."]},
  "reference": null,
  "initial_pose": {"x": -2.0, "y": -1.0, "theta": 3.56},
  "robot": {"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0},
  "controller": {"c1": 0.5, "c2": 10.0, "c3": 5.0},
  "dt": 0.01, "duration": 60.0,
  "disturbance": {"position_noise": 0.0, "heading_noise": 0.0, "seed": 0}
}
""")

API_SIMULATION_RESPONSE = json.loads("""
{
  "samples": [{"t": 0.0, "x": -2.0, "y": -1.0, "theta": 3.56, "v": 0.5, "omega": -5.0,
               "x_ref": 0.0, "y_ref": 0.0, "theta_ref": 0.0, "error": 2.236}],
  "metrics": {"rms_error": 0.0, "max_error": 0.0, "final_error": 0.0,
              "settling_time": 10.2, "saturation_fraction": 0.01, "bound_violations": 0}
}
""")

SAMPLES = API_PLAN_RESPONSE["trajectory"]["samples"] + [
    {"t": 0.1, "x": 0.2, "y": 0.1, "theta": 0.0, "v": 1.0, "omega": 0.0, "kappa": 0.0, "s": 0.1}
]


def sim_request_body() -> dict:
    body = copy.deepcopy(API_SIMULATION_REQUEST)
    body["trajectory"]["samples"] = copy.deepcopy(SAMPLES)
    return body


def test_api_plan_request_validates_and_round_trips():
    req = schemas.PlanRequest.model_validate(API_PLAN_REQUEST)
    assert isinstance(req.map, schemas.RowsMap)
    assert req.map.rows == API_PLAN_REQUEST["map"]["rows"]
    assert req.start.theta is None and req.key_points[0].x == 0.3
    assert req.options.timing == "nlp" and req.robot.a_max is None
    again = schemas.PlanRequest.model_validate_json(req.model_dump_json())
    assert again == req


def test_api_plan_response_validates_and_round_trips():
    resp = schemas.PlanResponse.model_validate(API_PLAN_RESPONSE)
    dumped = json.loads(resp.model_dump_json())
    assert dumped == API_PLAN_RESPONSE


def test_api_simulation_bodies_validate():
    req = schemas.SimulationRequest.model_validate(sim_request_body())
    assert req.reference is None and len(req.trajectory.samples) == 2
    assert req.initial_pose.theta == 3.56 and req.controller.c2 == 10.0
    resp = schemas.SimulationResponse.model_validate(API_SIMULATION_RESPONSE)
    dumped = json.loads(resp.model_dump_json())
    assert dumped["metrics"] == API_SIMULATION_RESPONSE["metrics"]
    assert dumped["samples"] == API_SIMULATION_RESPONSE["samples"]
    assert dumped["warnings"] == []


def test_module_examples_validate():
    schemas.PlanRequest.model_validate(schemas.PLAN_REQUEST_EXAMPLE)
    schemas.SimulationRequest.model_validate(schemas.SIMULATION_REQUEST_EXAMPLE)


def _models() -> list[type[BaseModel]]:
    return [v for v in vars(schemas).values()
            if isinstance(v, type) and issubclass(v, BaseModel)
            and v.__module__.startswith(schemas.__name__ + ".")
            and v not in (schemas.RequestModel, schemas.ResponseModel)]


def test_every_model_is_documented_and_request_examples_validate():
    for model in _models():
        assert model.__doc__ and model.__doc__.strip(), model.__name__
        examples = model.model_json_schema().get("examples", [])
        for example in examples:
            model.model_validate(example)
    without = [m.__name__ for m in _models() if not m.model_json_schema().get("examples")]
    assert without == []


def test_request_fields_have_descriptions():
    missing = []
    requests = [m for m in _models() if issubclass(m, schemas.RequestModel)]
    assert len(requests) >= 15
    for model in requests:
        for name, info in model.model_fields.items():
            if not info.description:
                missing.append(f"{model.__name__}.{name}")
    assert missing == []


# ---- the map forms ---------------------------------------------------------------------------
def png_b64(pixels: np.ndarray) -> str:
    buf = io.BytesIO()
    Image.fromarray(pixels.astype(np.uint8), mode="L").save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


MAP_ADAPTER = TypeAdapter(schemas.MapSpec)


def test_map_forms_are_told_apart_by_key():
    assert isinstance(MAP_ADAPTER.validate_python(
        {"resolution": 1, "rows": ["."]}), schemas.RowsMap)
    assert isinstance(MAP_ADAPTER.validate_python(
        {"resolution": 1, "png_base64": png_b64(np.zeros((2, 2)))}), schemas.PngMap)
    assert isinstance(MAP_ADAPTER.validate_python({"map_id": "m1"}), schemas.MapRef)
    for bad in ({"resolution": 1}, {"map_id": "a", "rows": ["."]}, "rows", None):
        with pytest.raises(ValidationError) as info:
            MAP_ADAPTER.validate_python(bad)
        assert info.value.errors()[0]["type"] == "map_form"


def test_inline_map_spec_refuses_map_id():
    adapter = TypeAdapter(schemas.InlineMapSpec)
    assert isinstance(adapter.validate_python({"resolution": 1, "rows": ["."]}), schemas.RowsMap)
    with pytest.raises(ValidationError):
        adapter.validate_python({"map_id": "m1"})


def test_rows_map_to_grid_has_row_zero_lowest():
    spec = schemas.RowsMap(resolution=0.5, origin={"x": 1.0, "y": -2.0, "yaw": 0.0},
                           rows=["@...", "..?.", "...#"])
    grid = schemas.to_grid(spec)
    # top row first in the text, row 0 = lowest y in the grid
    expected = np.array([[False, False, False, True],
                         [False, False, False, False],
                         [True, False, False, False]])
    np.testing.assert_array_equal(grid.occupied, expected)
    assert grid.resolution == 0.5
    assert tuple(grid.origin) == (1.0, -2.0, 0.0)


def test_png_map_to_grid():
    pixels = np.full((3, 5), 255)
    pixels[0, :] = 0  # top image row black: occupied, the highest y
    spec = schemas.PngMap(png_base64=png_b64(pixels), resolution=0.1)
    grid = schemas.to_grid(spec)
    assert grid.occupied.shape == (3, 5)
    np.testing.assert_array_equal(grid.occupied[-1], True)
    np.testing.assert_array_equal(grid.occupied[:-1], False)
    negated = schemas.to_grid(spec.model_copy(update={"negate": True}))
    np.testing.assert_array_equal(negated.occupied[:-1], True)


def test_map_ref_resolves_through_the_store():
    spec = schemas.MapRef(map_id="abc")
    grid = schemas.to_grid(schemas.RowsMap(resolution=1, rows=[".."]))
    calls = []

    def resolve(map_id):
        calls.append(map_id)
        return grid

    assert schemas.to_grid(spec, resolve_map=resolve) is grid
    assert calls == ["abc"]
    with pytest.raises(MapNotFound) as info:
        schemas.to_grid(spec)
    assert "abc" in str(info.value)
    assert problem_for(info.value)[0] == 404


def test_map_cell_limit():
    spec = schemas.RowsMap(resolution=1, rows=["." * 30] * 20)
    with pytest.raises(MapTooLarge) as info:
        schemas.to_grid(spec, max_cells=599)
    assert info.value.cells == 600 and info.value.limit == 599
    assert problem_for(info.value)[0] == 413
    assert schemas.to_grid(spec, max_cells=600).occupied.shape == (20, 30)


# ---- every validation error names its field --------------------------------------------------
def _plan(**changes) -> dict:
    body = copy.deepcopy(API_PLAN_REQUEST)
    for path, value in changes.items():
        *parents, last = path.split("__")
        node = body
        for part in parents:
            node = node[int(part)] if part.isdigit() else node[part]
        if value is _DELETE:
            del node[last]
        else:
            node[int(last) if last.isdigit() else last] = value
    return body


_DELETE = object()

PLAN_ERRORS = [
    (_plan(key_points=[{"x": 0.3, "y": 0.05}] * 2 + [{"x": "far", "y": 0.0}]),
     "key_points[2].x"),
    (_plan(key_points=[{"x": 0.3}]), "key_points[0].y"),
    (_plan(map__rows=["..", "..", "..", ".x"]), "map.rows[3]"),
    (_plan(map__rows=["..", "...", ".."]), "map.rows"),
    (_plan(map__rows=[]), "map.rows"),
    (_plan(map__rows=["", ""]), "map.rows[0]"),
    (_plan(map__resolution=0), "map.resolution"),
    (_plan(map__resolution=_DELETE), "map.resolution"),
    (_plan(map__origin__yaw="north"), "map.origin.yaw"),
    (_plan(map__colour="red"), "map.colour"),
    (_plan(map={"png_base64": "not base64!", "resolution": 0.05}), "map.png_base64"),
    (_plan(map={"png_base64": "AAAA", "resolution": 0.05, "free_thresh": 0.9,
                "occupied_thresh": 0.5}), "map.free_thresh"),
    (_plan(map={"png_base64": "AAAA", "resolution": 0.05, "mode": "fancy"}), "map.mode"),
    (_plan(map={"map_id": ""}), "map.map_id"),
    (_plan(map={"rows": ["."], "resolution": 1, "map_id": "x"}), "map"),
    (_plan(start__x=float("nan")), "start.x"),
    (_plan(start__y=float("inf")), "start.y"),
    (_plan(start__x=1e300), "start.x"),
    (_plan(goal__theta="left"), "goal.theta"),
    (_plan(start__x="0.1"), "start.x"),  # strict: a string is not a number
    (_plan(start__y=True), "start.y"),  # nor is a boolean
    (_plan(options__unknown_is_free="yes"), "options.unknown_is_free"),
    (_plan(options__sample_dt=5e-324), "options.sample_dt"),
    (_plan(goal=_DELETE), "goal"),
    (_plan(gaol={"x": 0, "y": 0}), "gaol"),
    (_plan(robot__v_min=0), "robot.v_min"),
    (_plan(robot__v_min=-1), "robot.v_min"),
    (_plan(robot__v_max=0.05), "robot.v_max"),
    (_plan(robot__omega_max=0), "robot.omega_max"),
    (_plan(robot__omega_max=_DELETE), "robot.omega_max"),
    (_plan(robot__radius=-0.1), "robot.radius"),
    (_plan(robot__a_max=0), "robot.a_max"),
    (_plan(robot__alpha_max=-2), "robot.alpha_max"),
    (_plan(options__timing="fast"), "options.timing"),
    (_plan(options__sample_dt=0), "options.sample_dt"),
    (_plan(options__sample_dt=11), "options.sample_dt"),
    (_plan(options__smoothin=1.0), "options.smoothin"),
    (_plan(options__start_speed=-1), "options.start_speed"),
    (_plan(options__start_speed=0), "options.start_speed"),  # rest needs a_max
    (_plan(options__end_speed=2.0), "options.end_speed"),  # above v_max
    (_plan(options__max_expansions=0), "options.max_expansions"),
    (_plan(key_points=[{"x": 0.1, "y": 0.1}] * (schemas.MAX_KEY_POINTS + 1)), "key_points"),
]


@pytest.mark.parametrize(("body", "loc"), PLAN_ERRORS, ids=[c[1] for c in PLAN_ERRORS])
def test_plan_request_errors_name_the_field(body, loc):
    with pytest.raises(ValidationError) as info:
        schemas.PlanRequest.model_validate(body)
    status, doc = problem_for(info.value)
    assert status == 422
    assert doc["type"].endswith("/invalid-request")
    assert doc["field"] == loc, doc
    assert doc["detail"].startswith(loc + ": ")
    assert doc["errors"][0]["loc"] == loc


def test_rest_speeds_allowed_with_a_max():
    req = schemas.PlanRequest.model_validate(
        _plan(robot__a_max=0.5, options__start_speed=0, options__end_speed=0))
    assert req.options.start_speed == 0.0 and req.options.end_speed == 0.0


def test_row_error_says_which_character_and_column():
    with pytest.raises(ValidationError) as info:
        schemas.PlanRequest.model_validate(_plan(map__rows=["..........", "...@@..x.."]))
    _, doc = problem_for(info.value)
    msgs = {e["loc"]: e["msg"] for e in doc["errors"]}
    assert "'x'" in msgs["map.rows[1]"] and "column 7" in msgs["map.rows[1]"]
    with pytest.raises(ValidationError) as info:
        schemas.PlanRequest.model_validate(_plan(map__rows=["..........", "...@@.....", "...."]))
    assert "row 2 has 4 cells" in problem_for(info.value)[1]["detail"]


def _sim(**changes) -> dict:
    body = sim_request_body()
    for key, value in changes.items():
        *parents, last = key.split("__")
        node = body
        for part in parents:
            node = node[int(part)] if part.isdigit() else node[part]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value
    return body


SIM_ERRORS = [
    (_sim(reference="paper_test1"), "reference"),  # both given
    (_sim(trajectory=_DELETE), "trajectory"),  # neither given
    (_sim(trajectory=None, reference="paper_test3"), "reference"),
    (_sim(dt=0), "dt"),
    (_sim(dt=1.5), "dt"),
    (_sim(duration=-1), "duration"),
    (_sim(duration=3601), "duration"),
    (_sim(duration=3000, dt=0.001), "duration"),  # 3e6 steps
    (_sim(robot__v_max=0.1), "robot.v_max"),
    (_sim(robot__omega_max=-1), "robot.omega_max"),
    (_sim(robot__wheel_speed_max=10.0), "robot.wheel_speed_max"),
    (_sim(controller__c2=0), "controller.c2"),
    (_sim(robot__wheel_radius=5e-324, robot__track_width=0.4), "robot.wheel_radius"),
    (_sim(output_dt=0), "output_dt"),
    (_sim(initial_pose__theta=None), "initial_pose.theta"),
    (_sim(disturbance__wheel_slip=1.0), "disturbance.wheel_slip"),
    (_sim(disturbance__seed=-1), "disturbance.seed"),
    (_sim(disturbance__gust=1), "disturbance.gust"),
    (_sim(trajectory={"samples": [SAMPLES[0]]}), "trajectory.samples"),
    (_sim(trajectory={"samples": [SAMPLES[0], SAMPLES[0]]}), "trajectory.samples[1].t"),
    (_sim(trajectory={"samples": [SAMPLES[0], {**SAMPLES[1], "v": "fast"}]}),
     "trajectory.samples[1].v"),
]


@pytest.mark.parametrize(("body", "loc"), SIM_ERRORS, ids=[c[1] for c in SIM_ERRORS])
def test_simulation_request_errors_name_the_field(body, loc):
    with pytest.raises(ValidationError) as info:
        schemas.SimulationRequest.model_validate(body)
    status, doc = problem_for(info.value)
    assert status == 422 and doc["field"] == loc, doc


@settings(max_examples=40, deadline=None)
@given(st.lists(st.text(alphabet=".@#OT?x", min_size=1, max_size=6), min_size=1, max_size=5))
def test_rows_validation_matches_a_direct_check(rows):
    # oracle: the rule as docs/api.md states it, written out independently
    ok = all(set(r) <= set(".@#OT?") for r in rows) and len({len(r) for r in rows}) == 1
    body = {"resolution": 0.1, "rows": rows}
    try:
        spec = MAP_ADAPTER.validate_python(body)
    except ValidationError:
        assert not ok
    else:
        assert ok
        grid = schemas.to_grid(spec)
        blocked = np.array([[c in "@#OT" for c in r] for r in rows[::-1]])
        np.testing.assert_array_equal(grid.occupied, blocked)


# ---- converters ------------------------------------------------------------------------------
def test_to_problem_carries_every_field():
    body = _plan(robot__a_max=0.5, robot__alpha_max=1.5, robot__radius=0.02,
                 options={"timing": "closed_form", "sample_dt": 0.02, "start_speed": 0.0,
                          "end_speed": 0.2, "smoothing": 0.3, "inflation_radius": 0.4,
                          "cost_scaling": 2.0, "unknown_is_free": True,
                          "nlp_max_wall_time": 1.5, "max_expansions": 10_000},
                 start__theta=1.0,
                 key_points=[{"x": 0.3, "y": 0.05}, {"x": 0.2, "y": 0.1}])
    req = schemas.PlanRequest.model_validate(body)
    problem = schemas.to_problem(req)
    assert isinstance(problem, Problem)
    assert (problem.start.x, problem.start.y, problem.start.theta) == (0.1, 0.1, 1.0)
    assert problem.goal.theta is None
    assert [(p.x, p.y) for p in problem.key_points] == [(0.3, 0.05), (0.2, 0.1)]
    r = problem.robot
    assert (r.radius, r.v_min, r.v_max, r.omega_max, r.a_max, r.alpha_max) == (
        0.02, 0.1, 1.0, 0.785, 0.5, 1.5)
    assert problem.options == PlanOptions(**body["options"])
    assert problem.grid.occupied.shape == (3, 10)


def test_options_mirror_plan_options():
    # every library option is reachable from the request, with the same default
    defaults = schemas.OptionsIn()
    for name, value in PlanOptions().__dict__.items():
        # an omitted boundary speed is the library's "at rest if a_max" default
        got = (defaults.boundary_speed(name) if name in ("start_speed", "end_speed")
               else getattr(defaults, name))
        assert got == value, name


def _line_trajectory(n: int = 11) -> Trajectory:
    t = np.linspace(0.0, 1.0, n)
    x = t * 2.0
    zeros = np.zeros(n)
    return Trajectory(t=t, x=x, y=zeros, theta=zeros, v=np.full(n, 2.0), omega=zeros,
                      kappa=zeros, s=x)


def _fake_plan(nlp_duration=1.0, deviation=0.001) -> Plan:
    traj = _line_trajectory()
    timing = TimingReport(method="nlp", status="Solve_Succeeded", iterations=7, points=11,
                          solve_time=0.004, closed_form_duration=1.05,
                          nlp_duration=nlp_duration, max_relative_dt_deviation=deviation)
    report = PlanReport(length=2.0, duration=1.0, max_abs_kappa=0.0, kappa_max=7.85,
                        timing=timing, stage_times={"search": 0.001, "total": 0.01},
                        warnings=("key point 1 removed",))
    return Plan(trajectory=traj, grid_path=np.array([[0.0, 0.0], [2.0, 0.0]]),
                smoothed=np.column_stack([traj.x, traj.y]),
                key_points=(KeyPointResult(x=1.0, y=0.0, status="passed", deviation=0.0),
                            KeyPointResult(x=1.5, y=0.3, status="removed", deviation=0.3)),
                report=report)


def test_plan_response_from_plan():
    plan = _fake_plan()
    resp = schemas.plan_response(plan, plan_id="p")
    samples = resp.trajectory.samples
    assert len(samples) == 11
    for name in ("t", "x", "y", "theta", "v", "omega", "kappa", "s"):
        np.testing.assert_array_equal([getattr(s, name) for s in samples],
                                      getattr(plan.trajectory, name))
    assert resp.path.grid == [(0.0, 0.0), (2.0, 0.0)]
    assert len(resp.path.smoothed) == 11
    assert [k.status for k in resp.key_points] == ["passed", "removed"]
    assert resp.report.timing.iterations == 7 and resp.report.warnings == ["key point 1 removed"]
    assert resp.report.stage_times == {"search": 0.001, "total": 0.01}
    text = resp.model_dump_json()
    assert schemas.PlanResponse.model_validate_json(text) == resp


def test_plan_response_missing_numbers_become_null():
    resp = schemas.plan_response(_fake_plan(nlp_duration=None, deviation=float("nan")),
                                   plan_id="p")
    dumped = json.loads(resp.model_dump_json())
    assert dumped["report"]["timing"]["nlp_duration"] is None
    assert dumped["report"]["timing"]["max_relative_dt_deviation"] is None


def test_to_trajectory_derives_kappa_and_s():
    # a quarter circle of radius 2 at v = 1: kappa = omega / v = 0.5, s = chord sums
    n = 50
    t = np.linspace(0.0, math.pi, n)
    x, y = 2 * np.sin(t / 2), 2 - 2 * np.cos(t / 2)
    samples = [{"t": float(ti), "x": float(xi), "y": float(yi), "theta": float(ti / 2),
                "v": 1.0, "omega": 0.5} for ti, xi, yi in zip(t, x, y, strict=True)]
    traj = schemas.to_trajectory(schemas.TrajectoryIn.model_validate({"samples": samples}))
    np.testing.assert_allclose(traj.kappa, 0.5)
    chords = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    np.testing.assert_allclose(traj.s, chords, rtol=1e-12)
    assert abs(traj.s[-1] - math.pi) < 1e-3  # arc length pi within the chord error
    given_ = [dict(s, kappa=0.25, s=float(i)) for i, s in enumerate(samples)]
    traj2 = schemas.to_trajectory(schemas.TrajectoryIn.model_validate({"samples": given_}))
    np.testing.assert_array_equal(traj2.kappa, 0.25)
    np.testing.assert_array_equal(traj2.s, np.arange(n))


def test_to_trajectory_zero_speed_has_zero_kappa():
    samples = [{"t": 0.0, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.0, "omega": 0.3},
               {"t": 1.0, "x": 0.0, "y": 0.0, "theta": 0.3, "v": 0.0, "omega": 0.3}]
    traj = schemas.to_trajectory(schemas.TrajectoryIn.model_validate({"samples": samples}))
    np.testing.assert_array_equal(traj.kappa, 0.0)


def test_simulation_args():
    from trackplan.control.simulate import Disturbance, Gains, SimRobot

    body = _sim(robot={"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0, "wheel_radius": 0.1,
                       "track_width": 0.4, "wheel_speed_max": 20.0},
                disturbance={"position_noise": 0.01, "heading_noise": 0.02, "wheel_slip": 0.1,
                             "control_period": 0.05, "terrain_amplitude": 0.5, "seed": 7})
    req = schemas.SimulationRequest.model_validate(body)
    args = schemas.simulation_args(req)
    assert args["robot"] == SimRobot(0.5, 1.5, 5.0, 0.1, 0.4, 20.0)
    assert args["gains"] == Gains(0.5, 10.0, 5.0)
    assert args["disturbance"] == Disturbance(0.01, 0.02, 0.1, 0.05, 0.5, 7)
    assert args["initial_pose"] == (-2.0, -1.0, 3.56)
    assert (args["dt"], args["duration"]) == (0.01, 60.0)


def test_simulation_args_step_limit_with_reference_duration():
    body = _sim(duration=None, dt=0.001)
    req = schemas.SimulationRequest.model_validate(body)
    long_ref = Trajectory(t=np.array([0.0, 2000.0]), x=np.zeros(2), y=np.zeros(2),
                          theta=np.zeros(2), v=np.zeros(2), omega=np.zeros(2),
                          kappa=np.zeros(2), s=np.zeros(2))
    with pytest.raises(InvalidInput) as info:
        schemas.simulation_args(req, long_ref)
    assert info.value.field == "dt"
    assert schemas.simulation_args(req, _line_trajectory())["duration"] is None


def test_simulation_response_and_thinning():
    from trackplan.control.references import builtin
    from trackplan.control.simulate import simulate

    req = schemas.SimulationRequest.model_validate(
        {"reference": "paper_test1", "robot": {"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0},
         "initial_pose": {"x": -2.0, "y": -1.0, "theta": 3.56}, "dt": 0.01, "duration": 1.0})
    ref = builtin("paper_test1")
    result = simulate(ref, **schemas.simulation_args(req, ref))
    resp = schemas.simulation_response(result)
    assert len(resp.samples) == result.t.size
    assert resp.samples[0].x == -2.0 and resp.samples[0].theta == 3.56
    np.testing.assert_array_equal([s.error for s in resp.samples], result.error)
    assert resp.metrics.bound_violations == 0
    assert resp.metrics.max_error == pytest.approx(float(np.max(result.error)))
    thin = schemas.simulation_response(result, output_dt=0.1)
    times = np.array([s.t for s in thin.samples])
    assert times[0] == 0.0 and times[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(times, np.linspace(0.0, 1.0, 11), atol=1e-9)
    assert thin.metrics == resp.metrics


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 400), st.floats(0.001, 0.1), st.floats(0.001, 2.0))
def test_output_indices_cover_the_run(n, dt, output_dt):
    t = dt * np.arange(n)
    idx = schemas.output_indices(t, output_dt)
    assert idx[0] == 0 and idx[-1] == n - 1
    assert np.all(np.diff(idx) > 0)
    # no returned gap is much wider than output_dt (or one step when output_dt < dt)
    gaps = np.diff(t[idx])
    assert np.all(gaps <= max(output_dt, dt) + dt + 1e-9)


def test_output_indices_with_a_tiny_output_dt_return_every_step():
    t = 0.01 * np.arange(1000)
    np.testing.assert_array_equal(schemas.output_indices(t, 5e-324), np.arange(1000))
    np.testing.assert_array_equal(schemas.output_indices(t, None), np.arange(1000))
