"""Zone sets over HTTP on a real server (``trackplan serve``) with a real map (the nav2 depot,
uploaded as its ROS files; skipped without ../shared/data): bad zones and points in BLOCKED
zones are named problems, a stored zone set changes the plan (and its plan_id), the exports
echo its mapId, and deleting the map deletes it while its plans stay readable."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import httpx
import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from tests.app.test_server import Server

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def depot(tmp_path_factory, shared_data):
    tmp = tmp_path_factory.mktemp("zones")
    server = Server(tmp, tmp / "maps.db").start()
    folder = shared_data / "rosmaps" / "nav2_depot"
    with httpx.Client(base_url=server.url, timeout=120) as c:
        r = c.post("/v1/maps", files={
            "yaml": ("depot.yaml", (folder / "depot.yaml").read_bytes()),
            "image": ("depot.pgm", (folder / "depot.pgm").read_bytes())})
        assert r.status_code == 201, r.text
        body = json.loads((shared_data / "scenarios" / "nav2_depot.json").read_text())
        body["map"] = {"map_id": r.json()["map_id"]}
        body["key_points"] = []
        yield server, c, r.json()["map_id"], body
    server.stop()


def square(cx: float, cy: float, half: float) -> list[dict]:
    return [{"x": cx - half, "y": cy - half}, {"x": cx + half, "y": cy - half},
            {"x": cx + half, "y": cy + half}, {"x": cx - half, "y": cy + half}]


def problem(r: httpx.Response, status: int, slug: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    doc = r.json()
    assert doc["type"].endswith("/" + slug), doc
    return doc


def test_zones_over_http(depot) -> None:
    _server, c, map_id, body = depot
    url = f"/v1/maps/{map_id}/zones"
    problem(c.get(url), 404, "zones-not-found")
    problem(c.delete(url), 404, "zones-not-found")

    free = c.post("/v1/plans", json=body)
    assert free.status_code == 200, free.text
    samples = free.json()["trajectory"]["samples"]
    mid = samples[len(samples) // 4]
    blocked = square(mid["x"], mid["y"], 0.6)
    good = {"mapId": "depot-west", "zoneSetId": "v1", "zones": [
        {"zoneId": "spill", "zoneType": "BLOCKED", "vertices": blocked},
        {"zoneId": "dock", "zoneType": "ACTION", "entryActions": [], "duringActions": [],
         "exitActions": [{"actionType": "beep", "blockingType": "NONE"}],
         "vertices": square(1.0, 1.0, 0.3)}]}

    # bad zones: named by zone id and field
    bad = copy.deepcopy(good)
    bad["zones"][0]["vertices"] = blocked[:2]
    doc = problem(c.put(url, json=bad), 422, "zone-invalid")
    assert doc["zone_id"] == "spill" and doc["field"] == "zones[0].vertices"
    bad["zones"][0]["vertices"] = [blocked[0], blocked[2], blocked[1], blocked[3]]
    doc = problem(c.put(url, json=bad), 422, "zone-invalid")
    assert doc["zone_id"] == "spill" and "intersects itself" in doc["detail"]
    bad = copy.deepcopy(good)
    bad["zones"][1]["zoneType"] = "NO_GO"
    doc = problem(c.put(url, json=bad), 422, "zone-invalid")
    assert doc["zone_id"] == "dock" and doc["field"] == "zones[1].zoneType"
    bad = copy.deepcopy(good)
    del bad["zones"][1]["exitActions"]
    assert problem(c.put(url, json=bad), 422, "zone-invalid")["field"] == "zones[1].exitActions"
    bad = copy.deepcopy(good)
    bad["zones"][0]["vertices"][1] = {"x": 500.0, "y": mid["y"]}
    doc = problem(c.put(url, json=bad), 422, "zone-invalid")
    assert doc["field"] == "zones[0].vertices[1]" and "outside the map" in doc["detail"]
    assert problem(c.put(url, content=b"{not json",
                         headers={"content-type": "application/json"}), 422,
                   "invalid-request")["field"] == "body"
    nan = json.dumps(good).replace('"v1"', '"v1", "note": NaN').encode()
    assert problem(c.put(url, content=nan, headers={"content-type": "application/json"}), 422,
                   "invalid-request")["field"] == "body"
    problem(c.put("/v1/maps/nope/zones", json=good), 404, "map-not-found")
    problem(c.get(url), 404, "zones-not-found")  # nothing bad was stored

    put = c.put(url, json=good)
    assert put.status_code == 200 and put.json() == good
    assert c.get(url).json() == good

    # a point inside the BLOCKED zone
    inside = copy.deepcopy(body)
    inside["goal"] = {"x": mid["x"], "y": mid["y"]}
    doc = problem(c.post("/v1/plans", json=inside), 422, "point-in-blocked-zone")
    assert doc["field"] == "goal" and doc["zone_id"] == "spill"

    zoned = c.post("/v1/plans", json=body)
    assert zoned.status_code == 200, zoned.text
    plan = zoned.json()
    assert plan["plan_id"] != free.json()["plan_id"]  # the zone set is part of the address
    xy = np.array([[p["x"], p["y"]] for p in plan["trajectory"]["samples"]])
    poly = MplPath([(v["x"], v["y"]) for v in blocked])
    radius = body["robot"]["radius"]
    assert not poly.contains_points(xy).any()
    # the disc: no sample within the radius of the square (its edges sampled densely)
    edge = np.vstack([np.linspace([v["x"], v["y"]], [w["x"], w["y"]], 400)
                      for v, w in zip(blocked, blocked[1:] + blocked[:1], strict=True)])
    d = np.min(np.hypot(xy[:, None, 0] - edge[None, :, 0], xy[:, None, 1] - edge[None, :, 1]),
               axis=1)
    assert np.min(d) >= radius - 3e-3
    order = c.get(f"/v1/plans/{plan['plan_id']}/vda5050", params={"version": "3.0.0"})
    assert order.status_code == 200, order.text
    assert {n["nodePosition"]["mapId"] for n in order.json()["nodes"]} == {"depot-west"}
    free_order = c.get(f"/v1/plans/{free.json()['plan_id']}/vda5050").json()
    assert free_order["nodes"][0]["nodePosition"]["mapId"] == "depot-west"  # the map's set now

    # zones in a request are for inline maps only
    with_ref = dict(body, zones=good)
    assert problem(c.post("/v1/plans", json=with_ref), 422, "invalid-request")["field"] == "zones"

    assert c.delete(url).status_code == 204
    problem(c.get(url), 404, "zones-not-found")
    assert c.put(url, json=good).status_code == 200
    assert c.delete(f"/v1/maps/{map_id}").status_code == 204
    problem(c.get(url), 404, "map-not-found")
    problem(c.put(url, json=good), 404, "map-not-found")
    assert c.get(f"/v1/plans/{plan['plan_id']}").status_code == 200  # plans stay readable


def test_inline_map_with_zones(depot, shared_data: Path) -> None:
    _server, c, _map_id, _body = depot
    body = json.loads((shared_data / "scenarios" / "synthetic_warehouse.json").read_text())
    body.update(start={"x": 8.5, "y": 5.0}, goal={"x": 8.5, "y": 17.0}, key_points=[])
    body["zones"] = {"mapId": "hall", "zoneSetId": "one-way", "zones": [
        {"zoneId": "down-only", "zoneType": "DIRECTED", "direction": -1.5707963267948966,
         "directedLimitation": "RESTRICTED",
         "vertices": [{"x": 7.0, "y": 7.0}, {"x": 10.0, "y": 7.0}, {"x": 10.0, "y": 15.0},
                      {"x": 7.0, "y": 15.0}]}]}
    r = c.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    s = r.json()["trajectory"]["samples"]
    xy = np.array([[p["x"], p["y"]] for p in s])
    mid = 0.5 * (xy[1:] + xy[:-1])
    inside = MplPath([(7, 7), (10, 7), (10, 15), (7, 15)]).contains_points(mid)
    assert not np.any(np.diff(xy[:, 1])[inside] > 1e-9)  # never upwards in the zone
    assert r.json()["report"]["length"] > 17.0  # round another aisle, not 12 m straight up
    body["zones"]["zones"][0]["vertices"] = body["zones"]["zones"][0]["vertices"][:2]
    doc = problem(c.post("/v1/plans", json=body), 422, "zone-invalid")
    assert doc["field"] == "zones.zones[0].vertices" and doc["zone_id"] == "down-only"
