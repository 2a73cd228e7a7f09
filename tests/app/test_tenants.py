"""Tenants and API keys: the keys file (format, comments, bad lines named by number), the
constant-time lookup, and over HTTP on a real ``trackplan serve`` with two tenants, on both
backends (an SQLite file, a PostgreSQL database): 401 without or with a wrong key (with
WWW-Authenticate), 403 on another tenant's map or plan, the same map under two tenants as two
resources, listings of one's own only, health/metrics/docs/viewer open."""

from __future__ import annotations

import copy
from pathlib import Path

import httpx
import pytest

from tests.app.test_server import Server
from trackplan.app import schemas
from trackplan.app.settings import SettingsError
from trackplan.app.tenants import KeyRing, load_keys

KEY_A = "site-a-key-0123456789abcdef"
KEY_B = "c2l0ZS1iLWtleS1mZWRjYmE5ODc2NTQzMjEw=="
KEYS_FILE = f"""# tenant   key
site-a  {KEY_A}

   # rotation: a second key for site-a
site-a  site-a-next-key-00000000
site-b\t{KEY_B}
"""


def write_keys(tmp_path: Path, text: str = KEYS_FILE) -> Path:
    path = tmp_path / "api-keys"
    path.write_text(text)
    return path


# -- the file ---------------------------------------------------------------------------------
def test_the_keys_file_maps_each_key_to_its_tenant(tmp_path: Path) -> None:
    ring = load_keys(write_keys(tmp_path))
    assert ring.tenants == {"site-a", "site-b"}
    assert ring.tenant_for(KEY_A) == "site-a"
    assert ring.tenant_for("site-a-next-key-00000000") == "site-a"
    assert ring.tenant_for(KEY_B) == "site-b"
    for wrong in ("", KEY_A[:-1], KEY_A + "x", KEY_A.upper(), "site-a"):
        assert ring.tenant_for(wrong) is None, wrong


@pytest.mark.parametrize(("text", "line", "why"), [
    ("site-a only-one-field-here-but-no-key\nlonely\n", 2, "two fields"),
    ("site-a key-with-sixteen-chars extra\n", 1, "two fields"),
    ("# ok\n-bad-tenant 0123456789abcdef0123\n", 2, "tenant name"),
    ("site-a short\n", 1, "16-512"),
    ("site-a 0123456789abcdef0123\nsite-b 0123456789abcdef0123\n", 2, "already listed"),
    ("site-a 0123456789abcdef\u00e9123\n", 1, "16-512"),
])
def test_a_bad_line_is_a_startup_error_naming_it(tmp_path: Path, text: str, line: int,
                                                 why: str) -> None:
    with pytest.raises(SettingsError) as info:
        load_keys(write_keys(tmp_path, text))
    message = str(info.value)
    assert f"line {line}:" in message and why in message and "TRACKPLAN_API_KEYS_FILE" in message
    assert "0123456789abcdef0123" not in message  # a key is never repeated


def test_an_empty_or_missing_file_is_a_startup_error(tmp_path: Path) -> None:
    with pytest.raises(SettingsError, match="no keys"):
        load_keys(write_keys(tmp_path, "# nothing yet\n\n"))
    with pytest.raises(SettingsError, match="cannot read"):
        load_keys(tmp_path / "absent")


def test_the_lookup_compares_every_key(monkeypatch) -> None:
    """Constant time: hmac.compare_digest runs once per key whatever the presented key is
    (a match does not stop the loop), always on SHA-256 digests of equal length."""
    import hashlib
    import hmac

    from trackplan.app import tenants

    ring = KeyRing(tuple((hashlib.sha256(f"key-number-{i:08d}".encode()).digest(), f"t{i}")
                         for i in range(5)))
    calls: list[tuple[int, int]] = []
    real = hmac.compare_digest

    def counting(a: bytes, b: bytes) -> bool:
        calls.append((len(a), len(b)))
        return real(a, b)

    monkeypatch.setattr(tenants.hmac, "compare_digest", counting)
    for key in ("key-number-00000000", "key-number-00000004", "nothing like it", "x" * 400):
        calls.clear()
        ring.tenant_for(key)
        assert calls == [(32, 32)] * 5, key
    assert ring.tenant_for("key-number-00000003") == "t3"


# -- over HTTP --------------------------------------------------------------------------------
def tiny_map(name: str = "tiny") -> dict:
    return {"resolution": 0.1, "rows": ["." * 20] * 3 + ["....####............"] * 5
            + ["." * 20] * 4, "name": name}


def plan_on(map_id: str) -> dict:
    body = copy.deepcopy(schemas.PLAN_REQUEST_EXAMPLE)
    body["map"] = {"map_id": map_id}
    body["start"] = {"x": 0.15, "y": 0.15, "theta": None}
    body["goal"] = {"x": 1.85, "y": 1.05, "theta": None}
    body.pop("key_points", None)
    body["robot"] = {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}
    body["options"] = {"timing": "closed_form", "sample_dt": 0.05}
    return body


@pytest.fixture()
def tenant_server(tmp_path: Path, store_db: str):
    s = Server(tmp_path, store_db, TRACKPLAN_API_KEYS_FILE=str(write_keys(tmp_path))).start()
    yield s
    s.stop()


def _type(r: httpx.Response) -> str:
    return r.json()["type"].rsplit("/", 1)[-1]


@pytest.mark.slow
def test_two_tenants_on_a_real_server(tenant_server: Server) -> None:
    url = tenant_server.url
    a = httpx.Client(base_url=url, timeout=60, headers={"Authorization": f"Bearer {KEY_A}"})
    b = httpx.Client(base_url=url, timeout=60, headers={"Authorization": f"bearer {KEY_B}"})
    anon = httpx.Client(base_url=url, timeout=60)
    with a, b, anon:
        # open without a key: health, metrics, docs, the viewer's page
        for path in ("/livez", "/readyz", "/metrics", "/docs", "/openapi.json", "/viewer"):
            assert anon.get(path).status_code == 200, path
        # /v1 needs a valid key: 401 with WWW-Authenticate otherwise, before any routing
        for headers in ({}, {"Authorization": "Bearer wrong-key-0123456789"},
                        {"Authorization": f"Basic {KEY_A}"}, {"Authorization": "Bearer"}):
            for method, path in (("GET", "/v1/maps"), ("POST", "/v1/plans"),
                                 ("GET", "/v1/no-such-route")):
                r = anon.request(method, path, headers=headers)
                assert r.status_code == 401, (method, path, headers)
                assert _type(r) == "unauthorized"
                assert r.headers["www-authenticate"].startswith("Bearer")
                assert r.headers["content-type"] == "application/problem+json"

        # the same map under two tenants: two resources with the same content-addressed id
        made_a = a.post("/v1/maps", json=tiny_map("a's"))
        assert made_a.status_code == 201, made_a.text
        map_id = made_a.json()["map_id"]
        assert b.get("/v1/maps").json()["maps"] == []
        for r in (b.get(f"/v1/maps/{map_id}"), b.delete(f"/v1/maps/{map_id}"),
                  b.get(f"/v1/maps/{map_id}/image")):
            assert r.status_code == 403 and _type(r) == "forbidden", r.text
            assert r.json()["id"] == map_id
        r = b.post("/v1/plans", json=plan_on(map_id))
        assert r.status_code == 403 and r.json()["field"] == "map.map_id", r.text
        zones = {"mapId": "hall", "zoneSetId": "v1", "zones": [
            {"zoneId": "z", "zoneType": "BLOCKED",
             "vertices": [{"x": 1.2, "y": 0.2}, {"x": 1.5, "y": 0.2}, {"x": 1.5, "y": 0.5}]}]}
        for r in (b.put(f"/v1/maps/{map_id}/zones", json=zones),
                  b.get(f"/v1/maps/{map_id}/zones"), b.delete(f"/v1/maps/{map_id}/zones")):
            assert r.status_code == 403 and _type(r) == "forbidden", r.text
        put = a.put(f"/v1/maps/{map_id}/zones", json=zones)
        assert put.status_code == 200, put.text
        made_b = b.post("/v1/maps", json=tiny_map("b's"))
        assert made_b.status_code == 201 and made_b.json()["map_id"] == map_id
        none = b.get(f"/v1/maps/{map_id}/zones")  # b's copy of the map has no zone set
        assert none.status_code == 404 and _type(none) == "zones-not-found"
        assert a.get(f"/v1/maps/{map_id}/zones").json()["zoneSetId"] == "v1"
        assert [m["name"] for m in a.get("/v1/maps").json()["maps"]] == ["a's"]
        assert [m["name"] for m in b.get("/v1/maps").json()["maps"]] == ["b's"]

        # plans: the same request under each tenant is one plan_id, two stored plans
        assert a.delete(f"/v1/maps/{map_id}/zones").status_code == 204
        plan_a = a.post("/v1/plans", json=plan_on(map_id))
        assert plan_a.status_code == 200, plan_a.text
        plan_id = plan_a.json()["plan_id"]
        assert b.get(f"/v1/plans/{plan_id}").status_code == 403
        assert b.get(f"/v1/plans/{plan_id}/trajectory.csv").status_code == 403
        assert b.get("/v1/plans").json()["plans"] == []
        plan_b = b.post("/v1/plans", json=plan_on(map_id))
        assert plan_b.status_code == 200 and plan_b.json()["plan_id"] == plan_id
        assert b.delete(f"/v1/plans/{plan_id}").status_code == 204
        assert b.get(f"/v1/plans/{plan_id}").status_code == 403  # a's is still there
        assert a.get(f"/v1/plans/{plan_id}").content == plan_a.content
        assert a.get(f"/v1/plans/{plan_id}/trajectory.csv").text.startswith("t,x,y,theta")

        # a deletes its map; b's copy stays; an unknown id is 404 for anyone
        assert a.delete(f"/v1/maps/{map_id}").status_code == 204
        assert a.get(f"/v1/maps/{map_id}").status_code == 403  # only b holds it now
        assert b.get(f"/v1/maps/{map_id}").json()["name"] == "b's"
        assert b.delete(f"/v1/maps/{map_id}").status_code == 204
        missing = a.get(f"/v1/maps/{map_id}")
        assert missing.status_code == 404 and _type(missing) == "map-not-found"
    log = tenant_server.log.read_text()
    assert KEY_A not in log and KEY_B not in log
    assert ":secret@" not in log  # the PostgreSQL URL's password (tests/pgserver.py)


def test_the_new_settings_are_checked(tmp_path: Path) -> None:
    from trackplan.app.main import create_app
    from trackplan.app.settings import Settings

    for bad in ("0", "101", "two"):
        with pytest.raises(SettingsError, match="TRACKPLAN_DB_POOL_SIZE"):
            Settings.from_env({"TRACKPLAN_DB_POOL_SIZE": bad})
    assert Settings.from_env({}).db_pool_size == 4 and Settings.from_env({}).api_keys_file is None
    broken = write_keys(tmp_path, f"site-a {KEY_A}\nsite-b\n")
    with pytest.raises(SettingsError, match="line 2"):  # at start, before serving anything
        create_app(Settings(api_keys_file=str(broken), workers=1))
