"""The HTTP service in-process (TestClient, one app with one worker process for the module):
routes, map uploads, each problem type with its status and detail, limits, the OpenAPI
document and the offline docs pages, request ids, metrics, settings."""

from __future__ import annotations

import base64
import copy
import io
import json
import logging
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from trackplan.app import schemas
from trackplan.app.logs import JsonFormatter
from trackplan.app.main import create_app
from trackplan.app.settings import Settings, SettingsError
from trackplan.planner.maps import OccupancyGrid

PROBLEM = "application/problem+json"
MAX_CELLS = 200_000


def problem_type(response) -> str:
    assert response.headers["content-type"].startswith(PROBLEM), response.text
    body = response.json()
    assert body["status"] == response.status_code
    assert {"type", "title", "status", "detail"} <= body.keys()
    return body["type"].rsplit("/", 1)[-1]


def wait_ready(client: TestClient, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if client.get("/readyz").status_code == 200:
            return
        time.sleep(0.1)
    raise AssertionError("the service did not become ready")


@pytest.fixture(scope="module")
def settings(tmp_path_factory) -> Settings:
    db = tmp_path_factory.mktemp("api") / "maps.db"
    return Settings(db=str(db), workers=1, max_cells=MAX_CELLS, request_timeout=60)


@pytest.fixture(scope="module")
def client(settings: Settings):
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        wait_ready(c)
        yield c


def plan_body(**changes) -> dict:
    body = copy.deepcopy(schemas.PLAN_REQUEST_EXAMPLE)
    body.update(changes)
    return body


def png_b64(pixels: np.ndarray) -> str:
    buf = io.BytesIO()
    Image.fromarray(pixels.astype(np.uint8), mode="L").save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


# -- health, metrics, ids ---------------------------------------------------------------------
def test_livez_and_readyz(client: TestClient) -> None:
    assert client.get("/livez").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["status"] == "ready"


def test_readyz_is_503_with_retry_after_while_draining(client: TestClient) -> None:
    state = client.app.state.service
    state.draining = True
    try:
        r = client.get("/readyz")
        assert r.status_code == 503 and problem_type(r) == "unavailable"
        assert int(r.headers["retry-after"]) >= 1
        assert "draining" in r.json()["detail"]
    finally:
        state.draining = False


def test_request_id_is_honoured_or_created(client: TestClient) -> None:
    assert client.get("/livez", headers={"X-Request-ID": "abc-123"}).headers[
        "x-request-id"] == "abc-123"
    made = client.get("/livez").headers["x-request-id"]
    assert re.fullmatch(r"[0-9a-f]{32}", made)
    # Something unfit for a log line is replaced, not echoed.
    odd = client.get("/livez", headers={"X-Request-ID": "a b\tc" * 40}).headers["x-request-id"]
    assert re.fullmatch(r"[0-9a-f]{32}", odd)
    # Problem responses carry it too.
    assert client.get("/nope", headers={"X-Request-ID": "r-404"}).headers[
        "x-request-id"] == "r-404"


def test_json_log_lines_carry_the_extra_fields() -> None:
    record = logging.LogRecord("trackplan.http", logging.INFO, __file__, 1, "GET %s %d",
                               ("/livez", 200), None)
    record.request_id, record.status, record.duration_ms = "rid", 200, 1.5
    line = JsonFormatter().format(record)
    assert "\n" not in line
    entry = json.loads(line)
    assert entry["message"] == "GET /livez 200" and entry["request_id"] == "rid"
    assert entry["status"] == 200 and entry["level"] == "INFO" and entry["ts"].endswith("Z")


def test_metrics_count_requests_by_route_and_status(client: TestClient) -> None:
    client.get("/livez")
    client.get("/v1/maps/does-not-exist")
    text = client.get("/metrics")
    assert text.status_code == 200 and text.headers["content-type"].startswith("text/plain")
    body = text.text
    assert re.search(r'trackplan_http_requests_total\{method="GET",route="/livez",'
                     r'status="200"\} [1-9]', body)
    # The path template, not the raw path, keeps the label set bounded.
    assert 'route="/v1/maps/{map_id}",status="404"' in body
    assert "trackplan_jobs_in_flight" in body and "trackplan_rejected_total" in body


# -- unknown routes, methods, bodies ----------------------------------------------------------
def test_unknown_route_and_method_are_problem_json(client: TestClient) -> None:
    r = client.get("/v2/nothing")
    assert r.status_code == 404 and problem_type(r) == "not-found"
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["path"] == "/v2/nothing" and "/v2/nothing" in r.json()["detail"]
    r = client.put("/v1/plans")  # GET lists the stored plans, POST plans
    assert r.status_code == 405 and problem_type(r) == "method-not-allowed"
    assert set(r.headers["allow"].split(", ")) == {"GET", "POST"}
    assert r.json()["method"] == "PUT"
    # GET and POST /v1/maps are two routes: Allow names the methods of both.
    r = client.put("/v1/maps")
    assert r.status_code == 405 and problem_type(r) == "method-not-allowed"
    assert {"GET", "POST"} <= set(r.headers["allow"].split(", "))
    r = client.post("/v1/maps/abc")
    assert r.status_code == 405 and {"GET", "DELETE"} <= set(r.json()["allow"])
    # The trailing-slash redirect still wins over the 404.
    r = client.get("/v1/maps/", follow_redirects=False)
    assert r.status_code == 307


def test_malformed_json_is_422_invalid_request(client: TestClient) -> None:
    r = client.post("/v1/plans", content=b'{"map": ', headers={"content-type": "application/json"})
    assert r.status_code == 422 and problem_type(r) == "invalid-request"
    assert "JSON" in r.json()["detail"]


def test_validation_errors_name_each_field(client: TestClient) -> None:
    body = plan_body()
    del body["robot"]["v_min"]
    body["key_points"] = [{"x": 1.0, "y": 1.0}, {"x": "far", "y": 1.0}]
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422 and problem_type(r) == "invalid-request"
    locs = {e["loc"] for e in r.json()["errors"]}
    assert {"robot.v_min", "key_points[1].x"} <= locs
    assert r.json()["field"] in locs and r.json()["field"] in r.json()["detail"]


def test_unknown_key_is_named(client: TestClient) -> None:
    r = client.post("/v1/plans", json=plan_body(colour="red"))
    assert r.status_code == 422 and "colour" in r.json()["detail"]


def test_a_40_mb_body_gets_413(client: TestClient) -> None:
    r = client.post("/v1/plans", content=b" " * (40 * 1024 * 1024),
                    headers={"content-type": "application/json"})
    assert r.status_code == 413 and problem_type(r) == "payload-too-large"
    assert r.json()["limit"] == 32 * 1024 * 1024
    assert str(32 * 1024 * 1024) in r.json()["detail"]


def test_a_streamed_body_without_length_is_cut_at_the_limit(client: TestClient) -> None:
    chunk = b" " * (1024 * 1024)

    def chunks():
        for _ in range(40):
            yield chunk

    r = client.post("/v1/maps", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413 and problem_type(r) == "payload-too-large"
    metrics = client.get("/metrics").text
    assert re.search(r'trackplan_rejected_total\{reason="payload_too_large"\} [1-9]', metrics)


# -- maps -------------------------------------------------------------------------------------
def test_store_rows_map_and_read_it_back(client: TestClient) -> None:
    spec = {"resolution": 0.1, "origin": {"x": 1.0, "y": 2.0, "yaw": 0.0},
            "rows": ["....", ".@@.", "...?"], "name": "tiny"}
    r = client.post("/v1/maps", json=spec)
    assert r.status_code == 201, r.text
    info = r.json()
    oracle = OccupancyGrid.from_rows(spec["rows"], 0.1, (1.0, 2.0, 0.0))
    assert info["map_id"] == oracle.content_hash()
    assert (info["rows"], info["cols"], info["name"]) == (3, 4, "tiny")
    assert info["origin"] == {"x": 1.0, "y": 2.0, "yaw": 0.0}
    assert r.headers["location"] == f"/v1/maps/{info['map_id']}"
    again = client.post("/v1/maps", json=spec)
    assert again.status_code == 201 and again.json()["map_id"] == info["map_id"]
    assert client.get(f"/v1/maps/{info['map_id']}").json() == info
    listed = [m["map_id"] for m in client.get("/v1/maps").json()["maps"]]
    assert listed.count(info["map_id"]) == 1


def test_delete_map_then_404(client: TestClient) -> None:
    r = client.post("/v1/maps", json={"resolution": 0.5, "rows": ["..@", "..."]})
    map_id = r.json()["map_id"]
    assert client.delete(f"/v1/maps/{map_id}").status_code == 204
    for call in (client.get, client.delete):
        gone = call(f"/v1/maps/{map_id}")
        assert gone.status_code == 404 and problem_type(gone) == "map-not-found"
        assert map_id in gone.json()["detail"] and gone.json()["field"] == "map_id"


def test_store_png_map_matches_the_library_reading(client: TestClient) -> None:
    pixels = np.full((6, 8), 254)
    pixels[0, :] = 0  # top row black: occupied at the highest y
    pixels[5, 7] = 205  # grey: unknown with the default thresholds
    b64 = png_b64(pixels)
    r = client.post("/v1/maps", json={"png_base64": b64, "resolution": 0.25})
    assert r.status_code == 201, r.text
    oracle = OccupancyGrid.from_image(base64.b64decode(b64), 0.25)
    assert r.json()["map_id"] == oracle.content_hash()
    assert oracle.occupied[-1].all() and not oracle.occupied[:-1].any()


def test_map_problems(client: TestClient) -> None:
    r = client.post("/v1/maps", json={"png_base64": base64.b64encode(b"not an image").decode(),
                                      "resolution": 0.1})
    assert r.status_code == 422 and problem_type(r) == "map-invalid"
    assert "image" in r.json()["detail"]
    r = client.post("/v1/maps", json={"resolution": 0.1, "rows": ["...", ".."]})
    assert r.status_code == 422 and problem_type(r) == "invalid-request"
    assert "row 1" in r.json()["detail"]
    r = client.post("/v1/maps", json={"resolution": 0.1, "rows": ["." * 500] * 500})
    assert r.status_code == 413 and problem_type(r) == "map-too-large"
    assert r.json()["cells"] == 250_000 and r.json()["limit"] == MAX_CELLS
    assert str(MAX_CELLS) in r.json()["detail"]
    r = client.post("/v1/maps", content=b"rows", headers={"content-type": "text/plain"})
    assert r.status_code == 415 and problem_type(r) == "about:blank"


def _pgm(pixels: np.ndarray) -> bytes:
    h, w = pixels.shape
    return f"P5\n# made by the test\n{w} {h}\n255\n".encode() + pixels.astype(np.uint8).tobytes()


def test_ros_upload_of_a_tiny_built_map(client: TestClient, tmp_path: Path) -> None:
    pixels = np.full((5, 7), 254)
    pixels[:, 3] = 0
    pixels[0, 0] = 205
    yaml_text = ("image: somewhere/else.pgm\nresolution: 0.2\norigin: [-1.0, 0.5, 0.0]\n"
                 "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    files = {"yaml": ("bay.yaml", yaml_text, "application/x-yaml"),
             "image": ("bay.pgm", _pgm(pixels), "image/x-portable-graymap")}
    r = client.post("/v1/maps", files=files)
    assert r.status_code == 201, r.text
    info = r.json()
    assert (info["rows"], info["cols"], info["resolution"]) == (5, 7, 0.2)
    assert info["origin"] == {"x": -1.0, "y": 0.5, "yaw": 0.0} and info["name"] == "bay"
    # Oracle: the library's own ROS loader on the same files written side by side.
    (tmp_path / "bay.pgm").write_bytes(_pgm(pixels))
    (tmp_path / "bay.yaml").write_text(yaml_text.replace("somewhere/else.pgm", "bay.pgm"))
    assert info["map_id"] == OccupancyGrid.from_ros_yaml(tmp_path / "bay.yaml").content_hash()


def test_ros_upload_problems_name_the_part(client: TestClient) -> None:
    image = ("m.pgm", _pgm(np.full((3, 3), 254)), "image/x-portable-graymap")
    r = client.post("/v1/maps", files={"image": image})
    assert r.status_code == 422 and problem_type(r) == "map-invalid"
    assert "yaml" in r.json()["detail"]
    r = client.post("/v1/maps", files={"yaml": ("m.yaml", "origin: [0, 0, 0]\n"), "image": image})
    assert r.status_code == 422 and "resolution" in r.json()["detail"]
    r = client.post("/v1/maps", files={"yaml": ("m.yaml", "resolution: 0.1\norigin: [0, 0]\n"),
                                       "image": image})
    assert r.status_code == 422 and "origin" in r.json()["detail"]
    r = client.post("/v1/maps", files={"yaml": ("m.yaml", "resolution: 0.1\norigin: [0, 0, 0]\n"),
                                       "image": ("m.pgm", b"P5 garbage")})
    assert r.status_code == 422 and problem_type(r) == "map-invalid"


def test_ros_upload_of_the_nav2_depot(client: TestClient, shared_data: Path) -> None:
    folder = shared_data / "rosmaps" / "nav2_depot"
    files = {"yaml": ("depot.yaml", (folder / "depot.yaml").read_bytes()),
             "image": ("depot.pgm", (folder / "depot.pgm").read_bytes())}
    r = client.post("/v1/maps", files=files)
    assert r.status_code == 201, r.text
    info = r.json()
    assert (info["cols"], info["rows"], info["resolution"]) == (604, 307, 0.05)
    assert info["map_id"] == OccupancyGrid.from_ros_yaml(folder / "depot.yaml").content_hash()


# -- plans and simulations --------------------------------------------------------------------
def check_plan(body: dict, request: dict) -> None:
    samples = body["trajectory"]["samples"]
    t = np.array([s["t"] for s in samples])
    assert np.all(np.diff(t) > 0)
    first, last = samples[0], samples[-1]
    assert abs(first["x"] - request["start"]["x"]) < 1e-6
    assert abs(last["x"] - request["goal"]["x"]) < 1e-6
    v = np.array([s["v"] for s in samples])
    robot = request["robot"]
    # The limits hold to 1e-6 relative (the JSON round trip and IPOPT's tolerance).
    assert v.max() <= robot["v_max"] * (1 + 1e-6)
    assert np.abs([s["omega"] for s in samples]).max() <= robot["omega_max"] * (1 + 1e-6)
    assert body["report"]["timing"]["method"] == request.get("options", {}).get("timing", "nlp")


def test_plan_with_an_inline_map(client: TestClient) -> None:
    request = plan_body()
    r = client.post("/v1/plans", json=request)
    assert r.status_code == 200, r.text
    check_plan(r.json(), request)
    assert r.json()["key_points"][0]["status"] in ("passed", "removed")
    metrics = client.get("/metrics").text
    assert re.search(r'trackplan_plan_stage_seconds_count\{stage="total"\} [1-9]', metrics)
    assert 'trackplan_timing_status_total{method="nlp",status="Solve_Succeeded"}' in metrics


def test_plan_by_map_id_equals_the_inline_plan(client: TestClient) -> None:
    request = plan_body(options={"timing": "closed_form", "sample_dt": 0.1})
    map_id = client.post("/v1/maps", json=request["map"]).json()["map_id"]
    inline = client.post("/v1/plans", json=request)
    stored = client.post("/v1/plans", json={**request, "map": {"map_id": map_id}})
    assert inline.status_code == stored.status_code == 200, stored.text
    a, b = inline.json(), stored.json()
    assert a["trajectory"] == b["trajectory"] and a["path"] == b["path"]


def test_plan_on_the_stored_depot(client: TestClient, shared_data: Path) -> None:
    folder = shared_data / "rosmaps" / "nav2_depot"
    files = {"yaml": ("depot.yaml", (folder / "depot.yaml").read_bytes()),
             "image": ("depot.pgm", (folder / "depot.pgm").read_bytes())}
    map_id = client.post("/v1/maps", files=files).json()["map_id"]
    request = {"map": {"map_id": map_id}, "start": {"x": 2.0, "y": 2.0},
               "goal": {"x": 25.0, "y": 12.0},
               "robot": {"radius": 0.2, "v_min": 0.1, "v_max": 1.0, "omega_max": 1.0}}
    grid = OccupancyGrid.from_ros_yaml(folder / "depot.yaml")
    free = ~grid.blocked()
    for p in (request["start"], request["goal"]):
        assert free[int(p["y"] / 0.05), int(p["x"] / 0.05)], "pick free test points"
    r = client.post("/v1/plans", json=request)
    assert r.status_code == 200, r.text
    check_plan(r.json(), request)
    # The straight line is a lower bound of the path length.
    assert r.json()["report"]["length"] >= ((25 - 2) ** 2 + (12 - 2) ** 2) ** 0.5


def test_unknown_map_id_is_404_naming_it(client: TestClient) -> None:
    r = client.post("/v1/plans", json=plan_body(map={"map_id": "no-such-map"}))
    assert r.status_code == 404 and problem_type(r) == "map-not-found"
    assert "no-such-map" in r.json()["detail"] and r.json()["map_id"] == "no-such-map"


WALL = 2.0, 0.5  # inside the example map's wall (x 1.8 .. 2.2 m, y 0 .. 1 m)


@pytest.mark.parametrize(
    ("changes", "slug", "named"),
    [
        ({"start": {"x": WALL[0], "y": WALL[1]}}, "start-blocked", "start"),
        ({"goal": {"x": WALL[0], "y": WALL[1]}}, "goal-blocked", "goal"),
        ({"key_points": [{"x": 1.0, "y": 1.0}, {"x": WALL[0], "y": WALL[1]}]},
         "key-point-blocked", "key_points[1]"),
        ({"start": {"x": -5.0, "y": 0.5}}, "start-blocked", "outside"),
        ({"options": {"max_expansions": 5}}, "deadline-exceeded", "max_expansions"),
    ],
)
def test_planning_problems_have_their_type_and_name_the_input(
    client: TestClient, changes: dict, slug: str, named: str
) -> None:
    r = client.post("/v1/plans", json=plan_body(**changes))
    assert r.status_code == 422 and problem_type(r) == slug, r.text
    assert named in r.json()["detail"]


def test_point_problems_carry_the_point(client: TestClient) -> None:
    r = client.post("/v1/plans", json=plan_body(key_points=[{"x": WALL[0], "y": WALL[1]}]))
    body = r.json()
    assert (body["x"], body["y"], body["index"]) == (WALL[0], WALL[1], 0)
    assert body["nearest_free"] > 0 and body["inside"] == "obstacle"
    near = body["nearest_free_point"]
    assert math.hypot(near["x"] - WALL[0], near["y"] - WALL[1]) == pytest.approx(
        body["nearest_free"])
    assert f"({near['x']:.2f}, {near['y']:.2f})" in body["detail"]
    assert "in an obstacle" in body["detail"]


def test_point_in_the_inflation_only_says_so(client: TestClient) -> None:
    # Beside the wall (x 1.8 .. 2.2 m, y < 1 m) on a free cell, within the 0.1 m radius.
    r = client.post("/v1/plans", json=plan_body(key_points=[{"x": 1.75, "y": 0.5}]))
    body = r.json()
    assert r.status_code == 422 and problem_type(r) == "key-point-blocked", r.text
    assert body["inside"] == "inflation" and "the inflation" in body["detail"]
    near = body["nearest_free_point"]
    assert near["x"] < 1.75 and body["nearest_free"] == pytest.approx(
        math.hypot(near["x"] - 1.75, near["y"] - 0.5))


def test_goal_unreachable_names_the_leg(client: TestClient) -> None:
    closed = plan_body(key_points=[])
    closed["map"]["rows"] = ["." * 18 + "####" + "." * 18 for _ in range(16)]
    r = client.post("/v1/plans", json=closed)
    assert r.status_code == 422 and problem_type(r) == "goal-unreachable", r.text
    assert r.json()["leg"] == 0 and "goal" in r.json()["detail"]


def test_curvature_infeasible_names_the_limit(client: TestClient) -> None:
    request = plan_body()
    request["robot"].update(v_min=1.0, v_max=1.0, omega_max=0.01)
    r = client.post("/v1/plans", json=request)
    assert r.status_code == 422 and problem_type(r) == "curvature-infeasible", r.text
    assert "kappa_max" in r.json()["detail"]


def test_simulation_of_the_paper_reference(client: TestClient) -> None:
    r = client.post("/v1/simulations", json=schemas.SIMULATION_REQUEST_EXAMPLE)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["metrics"]["bound_violations"] == 0
    assert body["samples"][0]["x"] == pytest.approx(-2.0)


def test_simulation_of_a_planned_trajectory(client: TestClient) -> None:
    plan = client.post("/v1/plans", json=plan_body()).json()
    request = {"trajectory": plan["trajectory"],
               "robot": {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}, "dt": 0.01}
    r = client.post("/v1/simulations", json=request)
    assert r.status_code == 200, r.text
    # Starting on the reference, the controller stays close to it.
    assert r.json()["metrics"]["max_error"] < 0.05


def test_simulation_needs_exactly_one_reference(client: TestClient) -> None:
    request = {**schemas.SIMULATION_REQUEST_EXAMPLE}
    del request["reference"]
    r = client.post("/v1/simulations", json=request)
    assert r.status_code == 422 and problem_type(r) == "invalid-request"
    assert "trajectory" in r.json()["detail"]


# -- OpenAPI and docs -------------------------------------------------------------------------
def test_openapi_declares_problem_responses_on_every_operation(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    assert "ProblemDocument" in doc["components"]["schemas"]
    operations = [(p, m, op) for p, item in doc["paths"].items() for m, op in item.items()]
    assert {("/v1/plans", "post"), ("/v1/simulations", "post"), ("/v1/maps", "post"),
            ("/v1/maps", "get"), ("/v1/maps/{map_id}", "get"), ("/v1/maps/{map_id}", "delete"),
            ("/livez", "get"), ("/readyz", "get"), ("/metrics", "get")} <= {
        (p, m) for p, m, _ in operations}
    for path, method, op in operations:
        errors = [code for code in op["responses"] if code[0] in "45"]
        assert "500" in errors, (path, method)
        for code in errors:
            content = op["responses"][code]["content"]
            assert list(content) == [PROBLEM], (path, method, code)
        if "503" in errors:
            assert "Retry-After" in op["responses"]["503"]["headers"]
    # tests/app/test_openapi_problems.py checks which types each operation lists.


def test_every_request_body_example_works(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    tried = 0
    for path, item in doc["paths"].items():
        for method, op in item.items():
            content = op.get("requestBody", {}).get("content", {})
            if "application/json" not in content:
                continue
            examples = content["application/json"].get("examples")
            assert examples, f"{method} {path} has no example"
            if "{map_id}" in path:  # a stored map's sub-resource: on the example map
                stored = client.post("/v1/maps", json=schemas.grid_map_example())
                path = path.replace("{map_id}", stored.json()["map_id"])
            for name, example in examples.items():
                r = client.request(method, path, json=example["value"])
                assert r.status_code in (200, 201), (path, name, r.text)
                tried += 1
    assert tried >= 4


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_docs_pages_load_nothing_from_another_host(client: TestClient, page: str) -> None:
    r = client.get(page)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    html = r.text
    assert not re.search(r"(src|href)\s*=\s*[\"']?(https?:)?//", html), html
    assert "validatorUrl" not in html or '"validatorUrl": null' in html
    assets = re.findall(r"(?:src|href)=\"(/[^\"]+)\"", html)
    assert any(a.endswith(".js") for a in assets)
    for asset in assets:
        got = client.get(asset)
        assert got.status_code == 200 and len(got.content) > 100, asset
    assert "/openapi.json" in html


# -- settings ---------------------------------------------------------------------------------
def test_settings_from_env_parse_and_default() -> None:
    s = Settings.from_env({"TRACKPLAN_DB": "/data/x.db", "TRACKPLAN_WORKERS": "3",
                           "TRACKPLAN_MAX_CELLS": "25e6", "TRACKPLAN_LOG_LEVEL": "debug",
                           "TRACKPLAN_WARMUP": "no"})
    assert (s.db, s.workers, s.max_cells, s.log_level, s.warmup) == (
        "/data/x.db", 3, 25_000_000, "DEBUG", False)
    assert s.admission_limit == 12
    d = Settings.from_env({})
    assert d.db == "trackplan.db" and d.max_body_bytes == 32 * 1024 * 1024 and d.workers >= 1


@pytest.mark.parametrize(
    ("name", "value"),
    [("TRACKPLAN_WORKERS", "zero"), ("TRACKPLAN_WORKERS", "0"), ("TRACKPLAN_QUEUE_LIMIT", "-1"),
     ("TRACKPLAN_REQUEST_TIMEOUT", "inf"), ("TRACKPLAN_MAX_CELLS", "2.5"),
     ("TRACKPLAN_LOG_LEVEL", "LOUD"), ("TRACKPLAN_WARMUP", "maybe")],
)
def test_bad_settings_name_the_variable(name: str, value: str) -> None:
    with pytest.raises(SettingsError) as info:
        Settings.from_env({name: value})
    assert name in str(info.value) and value in str(info.value)


def test_outer_deadline_is_a_problem_and_the_pool_is_replaced(client: TestClient) -> None:
    pool = client.app.state.service.pool
    saved, generation = pool.settings, pool.generation
    pool.settings = saved.model_copy(update={"request_timeout": 0.001})
    try:
        r = client.post("/v1/plans", json=plan_body())
    finally:
        pool.settings = saved
    assert r.status_code == 422 and problem_type(r) == "deadline-exceeded"
    assert "0.001 s" in r.json()["detail"]
    assert pool.generation == generation + 1
    assert client.post("/v1/plans", json=plan_body()).status_code == 200  # the new pool serves
    assert re.search(r"trackplan_worker_restarts_total [1-9]", client.get("/metrics").text)


def test_an_unexpected_error_is_a_generic_500_problem(settings: Settings) -> None:
    app = create_app(settings.model_copy(update={"warmup": False}))

    @app.get("/boom")
    async def boom() -> None:
        raise RuntimeError("secret internals")

    with TestClient(app, raise_server_exceptions=False) as c:
        r = c.get("/boom", headers={"X-Request-ID": "boom-1"})
    assert r.status_code == 500 and problem_type(r) == "internal-error"
    assert "secret" not in r.text and "Traceback" not in r.text
    assert r.headers["x-request-id"] == "boom-1"


def test_ros_upload_under_other_field_names(client: TestClient) -> None:
    yaml_text = "image: x.pgm\nresolution: 0.5\norigin: [0, 0, 0]\n"
    files = [("files", ("site.yaml", yaml_text)),
             ("files", ("site.pgm", _pgm(np.full((2, 3), 254))))]
    r = client.post("/v1/maps", files=files)
    assert r.status_code == 201, r.text
    assert (r.json()["rows"], r.json()["cols"], r.json()["name"]) == (2, 3, "site")
