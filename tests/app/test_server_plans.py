"""Stored plans on a real ``trackplan serve`` (loopback, one worker): a 0.1.0 store file is
upgraded when the server opens it, plans are stored and exported, answers are gzipped on the
wire, and the retention bound evicts the oldest plan."""

from __future__ import annotations

import copy
import gzip
import time
from pathlib import Path

import httpx
import pytest

from tests.app.test_plan_store import store_0_1_0
from tests.app.test_server import server  # noqa: F401 - the fixture
from trackplan.app import schemas

pytestmark = pytest.mark.slow

CALL_TIMEOUT = 60.0  # s per call: a guard against a freeze, not a benchmark


def plan_request(goal_x: float) -> dict:
    body = copy.deepcopy(schemas.PLAN_REQUEST_EXAMPLE)
    body["goal"] = {"x": goal_x, "y": 0.5, "theta": None}
    body["options"] = {"timing": "closed_form", "sample_dt": 0.05}
    return body


def test_plans_on_a_real_server_over_an_upgraded_0_1_0_file(server, tmp_path: Path) -> None:  # noqa: F811
    db = store_0_1_0(tmp_path / "old.db")
    s = server(db, TRACKPLAN_PLAN_RETENTION="2")
    with httpx.Client(base_url=s.url, timeout=CALL_TIMEOUT) as c:
        assert {m["name"] for m in c.get("/v1/maps").json()["maps"]} == {"api", None}
        ids = []
        for goal_x in (3.5, 3.4, 3.3):
            started = time.monotonic()
            r = c.post("/v1/plans", json=plan_request(goal_x))
            assert r.status_code == 200, r.text
            assert time.monotonic() - started < CALL_TIMEOUT
            ids.append(r.json()["plan_id"])
        assert len(set(ids)) == 3
        gone = c.get(f"/v1/plans/{ids[0]}")
        assert gone.status_code == 404 and gone.json()["type"].endswith("/plan-not-found")
        with c.stream("GET", f"/v1/plans/{ids[2]}",
                      headers={"Accept-Encoding": "gzip"}) as raw:
            assert raw.headers["content-encoding"] == "gzip"
            body = gzip.decompress(b"".join(raw.iter_raw()))
        assert body == c.get(f"/v1/plans/{ids[2]}",
                             headers={"Accept-Encoding": "identity"}).content
        order = c.get(f"/v1/plans/{ids[2]}/vda5050", params={"version": "3.0.0"})
        assert order.status_code == 200 and order.json()["orderId"] == ids[2]
        assert c.get(f"/v1/plans/{ids[2]}/trajectory.csv").text.startswith("t,x,y,theta")
        assert c.delete(f"/v1/plans/{ids[2]}").status_code == 204
        assert [p["plan_id"] for p in c.get("/v1/plans").json()["plans"]] == [ids[1]]
    assert s.stop()
