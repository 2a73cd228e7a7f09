"""app.errors: every failure class -> its own RFC 9457 type, status, and a detail naming it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException

from trackplan.app import errors
from trackplan.app.errors import (
    PROBLEM_BASE,
    PROBLEM_TYPES,
    MapNotFound,
    NotReady,
    Overloaded,
    PayloadTooLarge,
    PlanNotFound,
    RequestDeadline,
    ResourceExhausted,
    StoreFull,
    UnreadableBody,
    format_loc,
    problem_for,
    problem_headers,
)
from trackplan.planner import errors as pe

# (exception, slug, status, substring the detail must contain, extensions expected)
CASES = [
    (pe.InvalidInput("robot.v_min must be > 0, got -1", field="robot.v_min"),
     "invalid-request", 422, "robot.v_min", {"field": "robot.v_min"}),
    (pe.MapError("map row 3 has an unknown character 'x' at column 4", field="map.rows[3]"),
     "map-invalid", 422, "row 3", {"field": "map.rows[3]"}),
    (pe.MapTooLarge("the map rows have 6000 x 6000 cells", cells=36_000_000, limit=25_000_000),
     "map-too-large", 413, "6000 x 6000", {"cells": 36_000_000, "limit": 25_000_000,
                                           "field": "map"}),
    (pe.StartBlocked("start (0.1, 0.2) is in an occupied cell", x=0.1, y=0.2,
                     nearest_free=0.05, field="start"),
     "start-blocked", 422, "start", {"x": 0.1, "y": 0.2, "nearest_free": 0.05,
                                     "nearest_free_point": None, "field": "start"}),
    (pe.StartBlocked("start (0.1, 0.2) is in the inflation", x=0.1, y=0.2, nearest_free=0.05,
                     nearest_free_point=(0.15, 0.2), inside="inflation", field="start"),
     "start-blocked", 422, "inflation", {"nearest_free": 0.05, "inside": "inflation",
                                         "nearest_free_point": {"x": 0.15, "y": 0.2}}),
    (pe.GoalBlocked("goal (5.0, 5.0) is outside the map", x=5.0, y=5.0, field="goal"),
     "goal-blocked", 422, "goal", {"x": 5.0, "y": 5.0, "nearest_free": None,
                                   "nearest_free_point": None, "field": "goal"}),
    (pe.KeyPointBlocked("key_points[2] (1.0, 2.0) is blocked", index=2, x=1.0, y=2.0,
                        nearest_free=0.3),
     "key-point-blocked", 422, "key_points[2]", {"index": 2, "x": 1.0, "y": 2.0,
                                                 "field": "key_points[2]"}),
    (pe.PointBlocked("a point (1, 1) is blocked", x=1.0, y=1.0),
     "point-blocked", 422, "(1, 1)", {"x": 1.0, "y": 1.0}),
    (pe.NoPath("leg 1 (key_points[0] -> goal) has no collision-free path", leg=1),
     "goal-unreachable", 422, "leg 1", {"leg": 1}),
    (pe.PathCollision("the smoothed path hits an obstacle at (2.5, 1.0)", x=2.5, y=1.0),
     "path-collision", 422, "(2.5, 1.0)", {"x": 2.5, "y": 1.0}),
    (pe.CurvatureInfeasible("curvature 12.1 1/m exceeds kappa_max 7.85 near key_points[0]"),
     "curvature-infeasible", 422, "kappa_max", {}),
    (pe.SolverFailed("the timing NLP failed: Infeasible_Problem_Detected",
                     status="Infeasible_Problem_Detected"),
     "solver-failed", 422, "timing NLP", {"solver_status": "Infeasible_Problem_Detected"}),
    (pe.DeadlineExceeded("A* exceeded options.max_expansions = 1000"),
     "deadline-exceeded", 422, "max_expansions", {}),
    (RequestDeadline(30.0), "deadline-exceeded", 422, "30 s", {"deadline": 30.0}),
    (ResourceExhausted(600_000_000), "resource-exhausted", 422, "TRACKPLAN_WORKER_MEMORY",
     {"limit": 600_000_000}),
    (MemoryError("Unable to allocate 3.26 GiB"), "resource-exhausted", 422, "memory", {}),
    (MapNotFound("abc123"), "map-not-found", 404, "abc123",
     {"map_id": "abc123", "field": "map.map_id"}),
    (PlanNotFound("p-42"), "plan-not-found", 404, "p-42", {"plan_id": "p-42", "field": "plan_id"}),
    (errors.ZonesNotFound("m-1"), "zones-not-found", 404, "m-1",
     {"map_id": "m-1", "field": "map_id"}),
    (pe.ZoneInvalid("zone 'z' (zones[0]): needs 3 vertices", zone_id="z",
                    field="zones[0].vertices"), "zone-invalid", 422, "3 vertices",
     {"zone_id": "z", "field": "zones[0].vertices"}),
    (pe.PointInBlockedZone("the goal at (1.000, 2.000) is inside BLOCKED zone 'rack'", x=1.0,
                           y=2.0, zone_id="rack", field="goal"), "point-in-blocked-zone", 422,
     "'rack'", {"zone_id": "rack", "field": "goal", "x": 1.0, "y": 2.0}),
    (pe.ZoneViolated("heads 180.0 degrees inside DIRECTED RESTRICTED zone 'one-way'",
                     zone_id="one-way", field="zones.zones[2]"), "zone-violated", 422,
     "one-way", {"zone_id": "one-way", "field": "zones.zones[2]"}),
    (PayloadTooLarge(limit=1024, size=4096), "payload-too-large", 413, "1024", {"limit": 1024}),
    (Overloaded(retry_after=2.5), "overloaded", 503, "capacity", {"retry_after": 2.5}),
    (NotReady(), "unavailable", 503, "not ready", {"retry_after": 1.0}),
    (StoreFull(limit=4096, used=4000, size=200), "store-full", 507, "TRACKPLAN_STORE_MAX_BYTES",
     {"limit": 4096, "used": 4000, "size": 200}),
    (UnreadableBody("it is not UTF-8 text (byte 7)"), "invalid-request", 422, "UTF-8",
     {"field": "body"}),
    (errors.RouteNotFound("GET", "/v2/x"), "not-found", 404, "/v2/x",
     {"method": "GET", "path": "/v2/x"}),
    (errors.MethodNotAllowed("PUT", "/v1/maps", ["POST", "GET", "HEAD"]), "method-not-allowed",
     405, "GET, HEAD, POST", {"method": "PUT", "allow": ["GET", "HEAD", "POST"]}),
]


@pytest.mark.parametrize(("exc", "slug", "status", "needle", "ext"), CASES,
                         ids=[c[1] + ":" + type(c[0]).__name__ for c in CASES])
def test_problem_for_each_class(exc, slug, status, needle, ext):
    got_status, body = problem_for(exc)
    assert got_status == status == body["status"]
    assert body["type"] == PROBLEM_BASE + slug
    assert body["title"] == PROBLEM_TYPES[slug][1]
    assert PROBLEM_TYPES[slug][0] == status
    assert needle in body["detail"]
    for key, value in ext.items():
        assert key in body, key
        assert body[key] == value, key
    json.dumps(body)  # serializable as is


def test_every_type_is_distinct_and_declared():
    slugs = {c[1] for c in CASES} | {"internal-error"}
    assert slugs == set(PROBLEM_TYPES)
    assert all(100 <= s <= 599 for s, _ in PROBLEM_TYPES.values())
    uris = {errors.problem_type(slug) for slug in PROBLEM_TYPES}
    assert len(uris) == len(PROBLEM_TYPES)


def test_unexpected_error_is_500_without_leaking():
    secret = "/home/op/.secret token=abc"
    status, body = problem_for(RuntimeError(secret))
    assert status == 500
    assert body["type"].endswith("/internal-error")
    assert "secret" not in json.dumps(body) and "RuntimeError" not in json.dumps(body)
    assert problem_for(KeyError("x"))[0] == 500
    assert problem_for(ZeroDivisionError())[0] == 500


def test_numpy_extensions_are_plain_json():
    exc = pe.StartBlocked("start blocked", x=np.float64(1.5), y=np.float32(2.0),
                          nearest_free=np.float64(np.inf))
    _, body = problem_for(exc)
    text = json.dumps(body, allow_nan=False)
    assert json.loads(text)["x"] == 1.5
    assert body["nearest_free"] is None  # non-finite becomes null


def test_retry_after_header():
    assert problem_headers(Overloaded(retry_after=2.2)) == {"Retry-After": "3"}
    assert problem_headers(Overloaded(retry_after=0.01)) == {"Retry-After": "1"}
    assert problem_headers(NotReady(retry_after=5)) == {"Retry-After": "5"}
    assert problem_headers(pe.NoPath("no path")) == {}
    assert problem_headers(RuntimeError()) == {}


def test_json_decode_error():
    with pytest.raises(json.JSONDecodeError) as info:
        json.loads('{"map": ')
    status, body = problem_for(info.value)
    assert status == 422
    assert body["type"].endswith("/invalid-request")
    assert "not valid JSON" in body["detail"] and body["field"] == "body"


def test_missing_request_file_names_it(tmp_path):
    missing = tmp_path / "nope.json"
    with pytest.raises(FileNotFoundError) as info:
        missing.read_text()
    status, body = problem_for(info.value)
    assert status == 422
    assert str(missing) in body["detail"]


def test_request_validation_error_from_fastapi():
    exc = RequestValidationError([
        {"type": "string_type", "loc": ("body", "map", "map_form:rows", "rows", 3),
         "msg": "Input should be a valid string", "input": 1},
        {"type": "missing", "loc": ("body", "robot"), "msg": "Field required", "input": {}},
    ])
    status, body = problem_for(exc)
    assert status == 422
    assert body["field"] == "map.rows[3]"
    assert [e["loc"] for e in body["errors"]] == ["map.rows[3]", "robot"]
    assert body["detail"].startswith("map.rows[3]: Input should be a valid string")
    assert "1 more error" in body["detail"]


def test_request_validation_json_invalid():
    exc = RequestValidationError([
        {"type": "json_invalid", "loc": ("body", 12), "msg": "JSON decode error",
         "input": {}, "ctx": {"error": "Expecting value"}},
    ])
    status, body = problem_for(exc)
    assert status == 422 and body["field"] == "body"
    assert "Expecting value" in body["detail"]


def test_http_exception_keeps_status_and_headers():
    exc = HTTPException(status_code=405, detail="Method Not Allowed", headers={"Allow": "POST"})
    status, body = problem_for(exc)
    assert status == 405 and body["type"] == "about:blank"
    assert body["title"] == "Method Not Allowed"
    assert problem_headers(exc) == {"Allow": "POST"}
    assert problem_for(HTTPException(status_code=404))[1]["title"] == "Not Found"


@pytest.mark.parametrize(("loc", "path"), [
    (("key_points", 2, "x"), "key_points[2].x"),
    (("body", "map", "map_form:rows", "rows", 3), "map.rows[3]"),
    (("body",), ""),
    (("robot", "v_max"), "robot.v_max"),
    ((0,), "[0]"),
])
def test_format_loc(loc, path):
    assert format_loc(loc) == path


def test_response_build_error_is_not_a_client_error():
    from trackplan.app.schemas import ResponseBuildError

    assert problem_for(ResponseBuildError("PlanResponse did not validate"))[0] == 500
