"""Two replicas on one PostgreSQL store behind nginx, as ``docker compose --profile postgres``
and deploy/k8s run them, proven on loopback with the real processes: the tests' PostgreSQL
server (tests/pgserver.py), two ``trackplan serve`` and an nginx running deploy/nginx.conf's
upstream and retry settings (bench/cluster.py). The same test runs on one shared SQLite file
(``docker compose --profile scale``, one host).

A map uploaded through one replica is planned on through the other; during a burst of uploads
through nginx one replica is killed with ``kill -9``; every upload that was acknowledged (201)
is then readable, grid for grid, through the survivor. The only failures allowed are 502/503
answers to uploads that the killed replica had in flight (nginx's access log names the
replica each request went to); reads in the burst are idempotent, so nginx retries them on the
other replica and none fails. The test skips, saying why, where PostgreSQL or nginx cannot run.
"""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from bench.cluster import Nginx, Replica, nginx_bin, start_replicas

pytestmark = pytest.mark.slow  # real PostgreSQL, nginx and two servers; `make test` runs it

COLS, ROWS = 24, 12
CLIENTS = 4
BURST = 40  # uploads in the burst
KILL_AFTER = 10  # acknowledged burst uploads before the kill -9


@pytest.fixture()
def replica_db(store_db: str) -> str:
    """The replicas' shared store (tests/conftest.py's ``store_db``): a new PostgreSQL database
    on the session's server (as deploy/k8s and ``docker compose --profile postgres`` run
    them), or one SQLite file on one host (``docker compose --profile scale``)."""
    if nginx_bin() is None:
        pytest.skip("nginx is not installed")
    return store_db


def grid_rows(i: int) -> list[str]:
    """A distinct grid for each i: row 5 carries i's bits as walls, the rest is free."""
    bits = [(i >> k) & 1 for k in range(COLS - 4)]
    wall = ".." + "".join("#" if b else "." for b in bits) + ".."
    return ["." * COLS] * 5 + [wall] + ["." * COLS] * (ROWS - 6)


def stored_grid(client: httpx.Client, map_id: str) -> np.ndarray:
    """The stored map's occupied cells, read back from its PNG (0 = occupied), top row first."""
    r = client.get(f"/v1/maps/{map_id}/image")
    assert r.status_code == 200, r.text
    return np.asarray(Image.open(io.BytesIO(r.content))) == 0


def expected_grid(rows: list[str]) -> np.ndarray:
    return np.array([[c == "#" for c in row] for row in rows])


def _env(db: str) -> dict[str, str]:
    # One worker each (the bench's layout); no warm-up: the test is about failover, and the
    # first plan builds its solver either way. The queue is deep enough that the survivor,
    # taking the whole burst, never sheds load (a 503 "overloaded" would be a failure here).
    return {"TRACKPLAN_DB": db, "TRACKPLAN_WORKERS": "1", "TRACKPLAN_WARMUP": "0",
            "TRACKPLAN_QUEUE_LIMIT": "32", "TRACKPLAN_LOG_LEVEL": "WARNING"}


def _plan_checks(body: dict, rows: list[str], start: tuple, goal: tuple) -> None:
    """The trajectory starts and ends where asked; the grid path crosses no occupied cell."""
    samples = body["trajectory"]["samples"]
    first, last = samples[0], samples[-1]
    assert np.hypot(first["x"] - start[0], first["y"] - start[1]) < 1e-6
    assert np.hypot(last["x"] - goal[0], last["y"] - goal[1]) < 1e-6
    occupied = expected_grid(rows)[::-1]  # row 0 = lowest y
    for x, y in body["path"]["grid"]:
        assert not occupied[int(y / 0.1), int(x / 0.1)], (x, y)


def test_two_replicas_behind_nginx_survive_kill_9(replica_db: str, tmp_path: Path) -> None:
    a, b = start_replicas(tmp_path, [_env(replica_db), _env(replica_db)])
    nginx: Nginx | None = None
    try:
        nginx = Nginx(tmp_path, [a.address, b.address]).start()
        _prove(a, b, nginx)
    finally:
        if nginx is not None:
            nginx.stop()
        for r in (a, b):
            r.stop()


def _prove(a: Replica, b: Replica, nginx: Nginx) -> None:
    uploaded: dict[str, list[str]] = {}  # map_id -> rows, every acknowledged upload
    with httpx.Client(base_url=a.url, timeout=60) as ca, \
            httpx.Client(base_url=b.url, timeout=120) as cb:
        # Through one, then the other: the store is shared, not the replica's own.
        rows = grid_rows(0b1111111111110000)
        r = ca.post("/v1/maps", json={"resolution": 0.1, "rows": rows, "name": "first"})
        assert r.status_code == 201, r.text
        first = r.json()["map_id"]
        uploaded[first] = rows
        assert cb.get(f"/v1/maps/{first}").json()["name"] == "first"
        start, goal = (0.15, 0.15), (2.25, 1.05)
        r = cb.post("/v1/plans", json={
            "map": {"map_id": first}, "start": {"x": start[0], "y": start[1]},
            "goal": {"x": goal[0], "y": goal[1]},
            "robot": {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}})
        assert r.status_code == 200, r.text
        _plan_checks(r.json(), rows, start, goal)

    results, t_dead = _burst(a, nginx, uploaded)
    log = {line["request_id"]: line for line in nginx.access_log()}
    failed = [res for res in results if res["status"] not in (200, 201)]
    for res in failed:
        line = log[res["rid"]]
        # Only uploads, only as the gateway's 502/503, only where the killed replica had them.
        assert res["method"] == "POST" and res["status"] in (502, 503), res
        assert "/problems/unavailable" in res["body"]  # deploy/nginx.conf's problem+json
        assert line["upstream"] == a.address, (res, line)
        assert res["started"] < t_dead, (res, t_dead)
    assert len(failed) <= CLIENTS  # at most one request in flight per client at the kill
    reads = [res for res in results if res["method"] == "GET"]
    assert reads and all(res["status"] == 200 for res in reads)
    retried = [line for line in log.values() if "," in line["upstream"]]
    print(f"burst: {len(results)} requests, {len(failed)} failed on the killed replica, "
          f"{len(retried)} passed on by nginx after a failed try: "
          f"{[(line['method'], line['status'], line['upstream']) for line in retried]}")
    # The acknowledged maps: each one there through the survivor, cell for cell.
    with httpx.Client(base_url=b.url, timeout=60) as cb:
        for map_id, rows in uploaded.items():
            info = cb.get(f"/v1/maps/{map_id}")
            assert info.status_code == 200, (map_id, info.text)
            assert (info.json()["rows"], info.json()["cols"]) == (ROWS, COLS)
            assert np.array_equal(stored_grid(cb, map_id), expected_grid(rows)), map_id
        listed, cursor = set(), None
        while True:
            page = cb.get("/v1/maps", params={"limit": 1000, **({"cursor": cursor} if cursor
                                                                 else {})}).json()
            listed |= {m["map_id"] for m in page["maps"]}
            cursor = page["next_cursor"]
            if cursor is None:
                break
        assert set(uploaded) <= listed
    # A client retries what failed: through nginx now, with one replica left, it is stored.
    with httpx.Client(base_url=nginx.url, timeout=60) as cn:
        for res in failed:
            r = cn.post("/v1/maps", json={"resolution": 0.1, "rows": res["rows"]})
            assert r.status_code in (200, 201), r.text
            assert np.array_equal(stored_grid(cn, r.json()["map_id"]),
                                  expected_grid(res["rows"]))
        # and a map uploaded through the replica that is gone is planned on through nginx
        r = cn.post("/v1/plans", json={
            "map": {"map_id": first}, "start": {"x": 0.15, "y": 0.15},
            "goal": {"x": 2.25, "y": 1.05},
            "robot": {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}})
        assert r.status_code == 200, r.text


def _burst(a: Replica, nginx: Nginx, uploaded: dict[str, list[str]]):
    """BURST uploads from CLIENTS threads through nginx, each followed by a read of a map
    already acknowledged; ``a`` is killed once KILL_AFTER uploads are acknowledged."""
    lock = threading.Lock()
    todo = list(range(1, BURST + 1))
    results: list[dict] = []
    acked = threading.Event()
    acknowledged = [0]

    def client(k: int) -> None:
        with httpx.Client(base_url=nginx.url, timeout=60) as c:
            while True:
                with lock:
                    if not todo:
                        return
                    i = todo.pop(0)
                    known = list(uploaded)
                rows = grid_rows(i)
                rid = f"burst-upload-{i}"
                started = time.monotonic()
                r = c.post("/v1/maps", json={"resolution": 0.1, "rows": rows},
                           headers={"X-Request-ID": rid})
                with lock:
                    results.append({"rid": rid, "method": "POST", "status": r.status_code,
                                    "started": started, "rows": rows, "body": r.text})
                    if r.status_code == 201:
                        uploaded[r.json()["map_id"]] = rows
                        acknowledged[0] += 1
                        if acknowledged[0] >= KILL_AFTER:
                            acked.set()
                read = known[i % len(known)]
                rid = f"burst-read-{i}"
                r = c.get(f"/v1/maps/{read}", headers={"X-Request-ID": rid})
                with lock:
                    results.append({"rid": rid, "method": "GET", "status": r.status_code,
                                    "started": time.monotonic(), "body": r.text})

    threads = [threading.Thread(target=client, args=(k,)) for k in range(CLIENTS)]
    for t in threads:
        t.start()
    assert acked.wait(timeout=120), "the burst did not get going"
    a.kill()
    t_dead = time.monotonic()
    for t in threads:
        t.join(timeout=300)
        assert not t.is_alive()
    assert len([r for r in results if r["method"] == "POST"]) == BURST
    return results, t_dead
