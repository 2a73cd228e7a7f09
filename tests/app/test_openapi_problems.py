"""Each operation of the OpenAPI document lists only the problem types it can answer
(app/main.py ROUTE_PROBLEMS), and what the server answers is what the document says."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from trackplan.app import schemas
from trackplan.app.errors import PROBLEM_BASE, PROBLEM_TYPES
from trackplan.app.main import ROUTE_PROBLEMS, create_app

PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app()) as c:
        yield c


@pytest.fixture(scope="module")
def doc(client):
    return client.get("/openapi.json").json()


def documented(doc: dict, method: str, path: str) -> dict[str, set[str]]:
    """status -> the problem slugs the document lists for it (415: about:blank)."""
    out: dict[str, set[str]] = {}
    for code, response in doc["paths"][path][method]["responses"].items():
        if code[0] not in "45":
            continue
        media = response["content"][PROBLEM]
        out[code] = set(media.get("examples", {})) or {"about:blank"}
    return out


def test_every_operation_has_its_own_list(doc) -> None:
    operations = {(m, p) for p, item in doc["paths"].items() for m in item}
    assert operations == set(ROUTE_PROBLEMS), "add the new operation to main.ROUTE_PROBLEMS"
    for (method, path), slugs in ROUTE_PROBLEMS.items():
        listed = documented(doc, method, path)
        expected: dict[str, set[str]] = {}
        for slug in (*slugs, "internal-error"):
            expected.setdefault(str(PROBLEM_TYPES[slug][0]), set()).add(slug)
        if "requestBody" in doc["paths"][path][method]:
            expected["415"] = {"about:blank"}
        assert listed == expected, (method, path)
        for code, response in doc["paths"][path][method]["responses"].items():
            if code[0] in "45" and code != "415":
                assert all(f"`{s}`" in response["description"] for s in expected[code])
        assert ("503" in listed) == ("Retry-After" in doc["paths"][path][method][
            "responses"].get("503", {}).get("headers", {}))


def test_operations_do_not_list_what_they_cannot_answer(doc) -> None:
    assert "map-not-found" not in documented(doc, "post", "/v1/simulations").get("404", set())
    assert "404" not in documented(doc, "post", "/v1/simulations")
    assert "store-full" not in str(doc["paths"]["/v1/plans"])
    assert set(documented(doc, "get", "/livez")) == {"500"}
    assert "400" not in str(sorted(r for item in doc["paths"].values() for op in item.values()
                                   for r in op["responses"]))


def test_every_problem_type_is_some_operations_or_the_descriptions(doc) -> None:
    listed = {s for (_, _), slugs in ROUTE_PROBLEMS.items() for s in slugs} | {"internal-error"}
    for slug in set(PROBLEM_TYPES) - listed:
        assert f"`{slug}`" in doc["info"]["description"], slug


def _slug(r) -> str:
    t = r.json()["type"]
    return t[len(PROBLEM_BASE):] if t.startswith(PROBLEM_BASE) else t


JSON = {"content-type": "application/json"}


@pytest.mark.parametrize(("method", "path", "kwargs"), [
    ("post", "/v1/plans", {"content": b'{"map": ', "headers": JSON}),
    ("post", "/v1/simulations", {"content": b"{", "headers": JSON}),
    ("post", "/v1/maps", {"content": b"[1,", "headers": JSON}),
    ("post", "/v1/plans", {"content": b"x", "headers": {"content-type": "text/plain"}}),
    ("post", "/v1/plans", {"json": {**schemas.PLAN_REQUEST_EXAMPLE, "map": {"map_id": "nope"}}}),
    ("post", "/v1/plans", {"json": {**schemas.PLAN_REQUEST_EXAMPLE,
                                    "key_points": [{"x": 2.0, "y": 0.5}]}}),
    ("get", "/v1/maps", {"params": {"limit": "0"}}),
    ("get", "/v1/maps/{map_id}", {}),
    ("delete", "/v1/maps/{map_id}", {}),
    ("get", "/v1/maps/{map_id}/image", {"params": {"radius": "-1"}}),
    ("get", "/v1/maps/{map_id}/image", {}),
])
def test_what_the_server_answers_is_documented(client, doc, method, path, kwargs) -> None:
    url = path.replace("{map_id}", "0" * 64)
    r = client.request(method.upper(), url, **kwargs)
    assert r.status_code >= 400 and r.headers["content-type"].startswith(PROBLEM)
    listed = documented(doc, method, path)
    assert str(r.status_code) in listed, (r.status_code, r.text)
    assert _slug(r) in listed[str(r.status_code)], (r.status_code, r.text)


def test_malformed_json_is_documented_as_422_invalid_request(doc) -> None:
    for path in ("/v1/plans", "/v1/simulations", "/v1/maps"):
        example = doc["paths"][path]["post"]["responses"]["422"]["content"][PROBLEM][
            "examples"]["invalid-request"]["value"]
        assert example["status"] == 422 and example["field"] == "body"
        assert "JSON" in example["detail"]


def test_unknown_routes_and_methods_are_their_own_types(client) -> None:
    r = client.get("/v1/nothing")
    assert r.status_code == 404 and _slug(r) == "not-found"
    r = client.delete("/v1/plans")
    assert r.status_code == 405 and _slug(r) == "method-not-allowed"
    assert r.headers["allow"] == "GET, POST"  # GET lists the stored plans
