"""Stored plans: the content address, the store (retention, paging, NORMAL writes), the schema
upgrade of a 0.1.0 file, and the HTTP resources in-process (TestClient, one worker): plan_id,
GET again byte for byte, the request, include, gzip, 404 plan-not-found, deleting the map."""

from __future__ import annotations

import copy
import gzip
import importlib.util
import json
import math
import sqlite3
from datetime import datetime
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.app.test_api import plan_body, problem_type, wait_ready
from trackplan.app import migrations, plan_store, schemas
from trackplan.app.errors import PlanNotFound
from trackplan.app.main import create_app
from trackplan.app.plan_store import PlanStore, assemble, canonical_request, plan_key
from trackplan.app.settings import Settings
from trackplan.app.store import MapStore

_MAKE_STORE = Path(__file__).resolve().parents[1] / "data" / "make_store_0_1_0.py"


def store_0_1_0(target: Path) -> Path:
    """A map store file exactly as trackplan 0.1.0 wrote it, at ``target`` (written by
    tests/data/make_store_0_1_0.py, which imports nothing of trackplan)."""
    spec = importlib.util.spec_from_file_location("make_store_0_1_0", _MAKE_STORE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.write_store(target)


def request(body: dict | None = None) -> schemas.PlanRequest:
    return schemas.PlanRequest.model_validate(body or plan_body())


# -- the content address ----------------------------------------------------------------------
def test_the_same_problem_spelled_differently_has_one_id() -> None:
    body = plan_body()
    spelled = json.loads(json.dumps(body))
    spelled["robot"] = dict(reversed(list(spelled["robot"].items())))
    spelled["robot"]["v_max"] = 1  # an integer for a float
    spelled["options"]["cost_scaling"] = 3.0  # a default, explicit
    spelled["options"]["include"] = ["report"]  # not part of the key
    assert plan_key(request(spelled)) == plan_key(request(body))
    assert len(plan_key(request(body))) == 64


def test_the_id_changes_with_the_problem_the_zones_and_the_version() -> None:
    base = plan_key(request())
    other = plan_body()
    other["goal"] = {"x": 3.4, "y": 0.5, "theta": None}
    assert plan_key(request(other)) != base
    assert plan_key(request(), zones_hash="zones:abc") != base
    assert plan_key(request(), version="0.0.0") != base
    assert "include" not in canonical_request(request())["options"]


def test_assemble_gives_the_models_own_json(tmp_path: Path) -> None:
    data = copy.deepcopy(schemas.examples.PLAN_RESPONSE_EXAMPLE)
    response = schemas.PlanResponse.model_validate(data)
    parts = plan_store.response_parts(response)
    assert assemble(response.plan_id, parts) == response.model_dump_json().encode()
    only = json.loads(assemble(response.plan_id, parts, ["report"]))
    assert set(only) == {"plan_id", "report"}


# -- the store --------------------------------------------------------------------------------
def _put(store: PlanStore, n: int, retention: int = 10_000) -> str:
    plan_id = f"plan-{n:03d}"
    store.put(plan_id, map_id="m", request_json=b'{"n": %d}' % n,
              parts={name: b"[%d]" % n for name in plan_store.PARTS}, length=n, duration=n,
              retention=retention)
    return plan_id


def test_retention_evicts_the_oldest_first(tmp_path: Path) -> None:
    store = PlanStore(tmp_path / "s.db")
    ids = [_put(store, n, retention=3) for n in range(5)]
    assert len(store) == 3
    for gone in ids[:2]:
        with pytest.raises(PlanNotFound):
            store.response(gone)
    assert json.loads(store.response(ids[4]))["trajectory"] == [4]
    # storing an existing plan again replaces its response and keeps its place
    store.put(ids[2], map_id="m", request_json=b"{}", parts={"report": b"1"}, length=0,
              duration=0, retention=3)
    _put(store, 5, retention=3)
    assert ids[2] not in store and ids[3] in store


def test_pages_cover_every_plan_once(tmp_path: Path) -> None:
    store = PlanStore(tmp_path / "s.db")
    ids = {_put(store, n) for n in range(7)}
    seen, after = [], None
    while True:
        records, after = store.page(3, after)
        seen += [r.plan_id for r in records]
        if after is None:
            break
    assert sorted(seen) == sorted(ids) and len(seen) == 7


def test_plans_write_normal_and_maps_full(tmp_path: Path) -> None:
    maps, plans = MapStore(tmp_path / "s.db"), PlanStore(tmp_path / "s.db")
    assert maps.connection().execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert plans.connection().execute("PRAGMA synchronous").fetchone()[0] == 1  # NORMAL
    assert plans.connection().execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_a_0_1_0_store_file_is_upgraded_in_place(tmp_path: Path) -> None:
    path = store_0_1_0(tmp_path / "old.db")
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == 1
        assert conn.execute("SELECT name FROM sqlite_master WHERE name = 'plans'").fetchone() \
            is None
    maps = MapStore(path)
    assert migrations.version(maps.connection()) == migrations.SCHEMA_VERSION == 3
    records = maps.list()
    assert {r.name for r in records} == {"api", None}
    for record in records:  # the 0.1.0 rows decode, and their ids are their content hashes
        assert maps.load(record.map_id).content_hash() == record.map_id
    plans = PlanStore(path)
    _put(plans, 1)
    assert len(plans) == 1
    maps.close()
    plans.close()
    conn = sqlite3.connect(path, isolation_level=None)
    assert migrations.migrate(conn) == (3, 3)
    assert conn.execute("SELECT name FROM sqlite_master WHERE name = 'zone_sets'").fetchone()


def test_a_newer_store_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "new.db"
    with sqlite3.connect(path) as conn:
        conn.execute("PRAGMA user_version = 99")
    with pytest.raises(migrations.StoreVersionError, match="99"):
        MapStore(path)


# -- over HTTP --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def client(tmp_path_factory):
    db = tmp_path_factory.mktemp("plans") / "store.db"
    settings = Settings(db=str(db), workers=1, max_cells=200_000, request_timeout=60,
                        plan_retention=50)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        wait_ready(c)
        yield c


@pytest.fixture(scope="module")
def planned(client: TestClient) -> tuple[dict, bytes]:
    body = plan_body()
    body["start"]["theta"] = 0.0
    response = client.post("/v1/plans", json=body)
    assert response.status_code == 200, response.text
    return body, response.content


def test_a_plan_is_stored_and_read_back_byte_for_byte(client, planned) -> None:
    body, content = planned
    plan = json.loads(content)
    assert plan["plan_id"] == plan_key(request(body))
    again = client.get(f"/v1/plans/{plan['plan_id']}")
    assert again.status_code == 200 and again.content == content
    listed = client.get("/v1/plans").json()
    assert plan["plan_id"] in [p["plan_id"] for p in listed["plans"]]


def test_the_request_as_planned_plans_to_the_same_id(client, planned) -> None:
    body, content = planned
    plan_id = json.loads(content)["plan_id"]
    stored = client.get(f"/v1/plans/{plan_id}/request").json()
    assert stored["start"] == body["start"] and stored["options"]["cost_scaling"] == 3.0
    assert plan_key(stored) == plan_id


def test_an_inline_map_is_stored_once_and_its_plans_outlive_it(client, planned) -> None:
    body, content = planned
    plan_id = json.loads(content)["plan_id"]
    map_id = client.get("/v1/plans").json()["plans"][0]["map_id"]
    assert client.get(f"/v1/maps/{map_id}").status_code == 200
    again = plan_body()
    again["goal"] = {"x": 3.3, "y": 0.5, "theta": None}
    assert client.post("/v1/plans", json=again).status_code == 200
    assert [m["map_id"] for m in client.get("/v1/maps").json()["maps"]].count(map_id) == 1
    assert client.delete(f"/v1/maps/{map_id}").status_code == 204
    assert client.get(f"/v1/plans/{plan_id}").content == content
    assert client.get(f"/v1/plans/{plan_id}/vda5050").status_code == 200


def test_include_picks_the_fields(client, planned) -> None:
    body, content = planned
    plan_id = json.loads(content)["plan_id"]
    small = copy.deepcopy(body)
    small["options"]["include"] = ["report"]
    answer = client.post("/v1/plans", json=small)
    assert answer.status_code == 200
    assert set(answer.json()) == {"plan_id", "report"} and answer.json()["plan_id"] == plan_id
    # the same problem planned again: its stored response is this run's
    assert client.get(f"/v1/plans/{plan_id}").json()["report"] == answer.json()["report"]
    got = client.get(f"/v1/plans/{plan_id}", params={"include": "path,key_points"}).json()
    assert set(got) == {"plan_id", "path", "key_points"}
    got = client.get(f"/v1/plans/{plan_id}?include=report&include=trajectory").json()
    assert set(got) == {"plan_id", "report", "trajectory"}
    bad = client.get(f"/v1/plans/{plan_id}", params={"include": "samples"})
    assert bad.status_code == 422 and problem_type(bad) == "invalid-request"
    assert bad.json()["field"] == "include"
    wrong = copy.deepcopy(body)
    wrong["options"]["include"] = ["samples"]
    assert client.post("/v1/plans", json=wrong).status_code == 422


def test_responses_are_gzipped_when_accepted(client, planned) -> None:
    plan_id = json.loads(planned[1])["plan_id"]
    # (a later POST of the same request replaced the stored run: read what is stored now)
    content = client.get(f"/v1/plans/{plan_id}", headers={"Accept-Encoding": "identity"}).content
    zipped = client.get(f"/v1/plans/{plan_id}", headers={"Accept-Encoding": "gzip"})
    assert zipped.headers["content-encoding"] == "gzip"
    assert zipped.content == content  # httpx decodes it
    assert int(zipped.headers["content-length"]) < len(content) / 2
    plain = client.get(f"/v1/plans/{plan_id}", headers={"Accept-Encoding": "identity"})
    assert "content-encoding" not in plain.headers and plain.content == content
    tiny = client.get("/livez", headers={"Accept-Encoding": "gzip"})
    assert "content-encoding" not in tiny.headers  # under the minimum size


@pytest.mark.parametrize("suffix", ["", "/request", "/vda5050", "/path", "/trajectory.csv"])
def test_an_unknown_plan_is_a_404_plan_not_found(client, suffix: str) -> None:
    response = client.get(f"/v1/plans/no-such-plan{suffix}")
    assert response.status_code == 404 and problem_type(response) == "plan-not-found"
    assert response.json()["field"] == "plan_id"
    assert response.json()["plan_id"] == "no-such-plan"


def test_delete_removes_a_plan(client, planned) -> None:
    body = plan_body()
    body["goal"] = {"x": 3.2, "y": 0.5, "theta": None}
    plan_id = client.post("/v1/plans", json=body).json()["plan_id"]
    assert client.delete(f"/v1/plans/{plan_id}").status_code == 204
    assert client.get(f"/v1/plans/{plan_id}").status_code == 404
    gone = client.delete(f"/v1/plans/{plan_id}")
    assert gone.status_code == 404 and problem_type(gone) == "plan-not-found"


def test_the_list_pages_with_a_cursor(client, planned) -> None:
    first = client.get("/v1/plans", params={"limit": 1}).json()
    assert len(first["plans"]) == 1 and first["next_cursor"]
    second = client.get("/v1/plans", params={"limit": 1, "cursor": first["next_cursor"]})
    assert second.status_code == 200
    assert second.json()["plans"][0]["plan_id"] != first["plans"][0]["plan_id"]
    bad = client.get("/v1/plans", params={"cursor": "nonsense"})
    assert bad.status_code == 422 and bad.json()["field"] == "cursor"


def test_gzip_bytes_are_a_gzip_stream(client, planned) -> None:
    plan_id = json.loads(planned[1])["plan_id"]
    content = client.get(f"/v1/plans/{plan_id}", headers={"Accept-Encoding": "identity"}).content
    with client.stream("GET", f"/v1/plans/{plan_id}",
                       headers={"Accept-Encoding": "gzip"}) as response:
        raw = b"".join(response.iter_raw())
    assert gzip.decompress(raw) == content


# -- exports over HTTP ------------------------------------------------------------------------
@pytest.mark.parametrize("version", ["2.0.0", "2.1.0", "3.0.0"])
def test_the_vda5050_export_validates_and_takes_its_header(client, planned, shared_data,
                                                           version) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from tests.planner.test_exports import SCHEMA_FILES, strict

    plan_id = json.loads(planned[1])["plan_id"]
    schema = json.loads((shared_data / "vda5050" / SCHEMA_FILES[version]).read_text())
    plain = client.get(f"/v1/plans/{plan_id}/vda5050", params={"version": version})
    assert plain.status_code == 200, plain.text
    order = plain.json()
    jsonschema.Draft202012Validator(strict(schema)).validate(order)
    assert order["orderId"] == plan_id and order["manufacturer"] == "trackplan"
    assert order["serialNumber"] == "unknown" and order["headerId"] == 0
    assert order["orderUpdateId"] == 0 and order["version"] == version
    map_id = client.get("/v1/plans").json()["plans"][-1]["map_id"]
    assert {n["nodePosition"]["mapId"] for n in order["nodes"]} == {map_id}
    assert datetime.fromisoformat(order["timestamp"].replace("Z", "+00:00")).tzinfo
    custom = client.get(f"/v1/plans/{plan_id}/vda5050", params={
        "version": version, "manufacturer": "acme", "serialNumber": "agv-7", "orderId": "o-9",
        "orderUpdateId": 3, "headerId": 12, "mapId": "hall-2"}).json()
    jsonschema.Draft202012Validator(strict(schema)).validate(custom)
    assert (custom["manufacturer"], custom["serialNumber"], custom["orderId"]) == (
        "acme", "agv-7", "o-9")
    assert (custom["orderUpdateId"], custom["headerId"]) == (3, 12)
    assert {n["nodePosition"]["mapId"] for n in custom["nodes"]} == {"hall-2"}


def test_export_queries_are_checked(client, planned) -> None:
    plan_id = json.loads(planned[1])["plan_id"]
    for params in ({"version": "1.1.0"}, {"orderUpdateId": -1}, {"headerId": "x"}):
        bad = client.get(f"/v1/plans/{plan_id}/vda5050", params=params)
        assert bad.status_code == 422 and problem_type(bad) == "invalid-request"


def test_the_csv_and_path_exports(client, planned) -> None:
    plan_id = json.loads(planned[1])["plan_id"]
    plan = client.get(f"/v1/plans/{plan_id}").json()
    samples = plan["trajectory"]["samples"]
    csv = client.get(f"/v1/plans/{plan_id}/trajectory.csv")
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.split("\r\n")
    assert lines[0] == "t,x,y,theta,v,omega,kappa,s" and len(lines) == len(samples) + 2
    assert [float(v) for v in lines[-2].split(",")] == [samples[-1][c] for c in
                                                       "t x y theta v omega kappa s".split()]
    path = client.get(f"/v1/plans/{plan_id}/path").json()
    assert path["header"]["frame_id"] == "map" and len(path["poses"]) == len(samples)
    q = path["poses"][0]["pose"]["orientation"]
    assert q["z"] == pytest.approx(math.sin(samples[0]["theta"] / 2), abs=1e-12)


def test_the_cli_prints_the_plan_id_writes_exports_and_stores_nothing(
        tmp_path, capsys, monkeypatch, shared_data) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from tests.planner.test_exports import SCHEMA_FILES, strict
    from trackplan.app.cli import main
    from trackplan.app.settings import get_settings

    db = tmp_path / "absent.db"
    monkeypatch.setenv("TRACKPLAN_DB", str(db))
    get_settings.cache_clear()
    body = plan_body()
    body["options"]["include"] = ["report"]
    req = tmp_path / "request.json"
    req.write_text(json.dumps(body))
    order_file, csv_file = tmp_path / "order.json", tmp_path / "plan.csv"
    try:
        code = main(["plan", str(req), "--vda5050", str(order_file), "--vda5050-version",
                     "3.0.0", "--csv", str(csv_file)])
    finally:
        get_settings.cache_clear()
    out, err = capsys.readouterr()
    assert code == 0, err
    answer = json.loads(out)
    assert set(answer) == {"plan_id", "report"}
    assert answer["plan_id"] == plan_key(request(body))
    schema = json.loads((shared_data / "vda5050" / SCHEMA_FILES["3.0.0"]).read_text())
    order = json.loads(order_file.read_text())
    jsonschema.Draft202012Validator(strict(schema)).validate(order)
    assert order["orderId"] == answer["plan_id"]
    assert csv_file.read_bytes().startswith(b"t,x,y,theta,v,omega,kappa,s\r\n")
    assert not db.exists()
