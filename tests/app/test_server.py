"""The service as it runs: a real uvicorn (``python -m app.cli serve``) on 127.0.0.1 with a random
free port, started and stopped by the tests with bounded waits; and the worker pool's admission
control, outer deadline and crash recovery on real processes."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from trackplan.app import schemas
from trackplan.app.errors import Overloaded, RequestDeadline
from trackplan.app.settings import Settings
from trackplan.app.workers import WorkerCrashed, WorkerPool

pytestmark = pytest.mark.slow  # real server processes; `make test` runs them, -m "not slow" skips

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT = 120.0  # s, bounded wait for /readyz (cold numba / CasADi on a busy machine)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``trackplan serve`` in a subprocess; stderr (the JSON logs) goes to a file."""

    def __init__(self, tmp: Path, db: Path | str, **env: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = tmp / f"server-{self.port}.log"
        self.env = {**os.environ, "TRACKPLAN_DB": str(db), "TRACKPLAN_WORKERS": "1",
                    "TRACKPLAN_LOG_LEVEL": "INFO", **env}
        self.proc: subprocess.Popen | None = None

    def start(self) -> Server:
        self._log = self.log.open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "trackplan.app.cli", "serve", "--host", "127.0.0.1", "--port",
             str(self.port)],
            cwd=REPO, env=self.env, stdout=self._log, stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, self.log.read_text()
            try:
                if httpx.get(f"{self.url}/readyz", timeout=2).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        self.stop()
        raise AssertionError(f"server not ready in {START_TIMEOUT} s:\n{self.log.read_text()}")

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 60.0) -> bool:
        """Signal the server and wait (bounded); True if it shut down cleanly: the lifespan's
        shutdown ran to its end. uvicorn re-raises the SIGTERM it caught once it is done, so
        the exit status is 0 or -SIGTERM."""
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._log.close()
        clean = self.proc.returncode in (0, -signal.SIGTERM) and any(
            e.get("message") == "stopped" for e in self.log_lines())
        return clean

    def log_lines(self) -> list[dict]:
        out = []
        for line in self.log.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
        return out


@pytest.fixture()
def server(tmp_path: Path):
    started: list[Server] = []

    def make(db: Path | str | None = None, **env: str) -> Server:
        s = Server(tmp_path, db or tmp_path / "maps.db", **env).start()
        started.append(s)
        return s

    yield make
    for s in started:
        if s.proc is not None and s.proc.poll() is None:
            s.stop()


def tiny_map() -> dict:
    return {"resolution": 0.1, "rows": ["." * 20] * 3 + ["....####............"] * 5
            + ["." * 20] * 4, "name": "tiny"}


def plan_request(map_spec: dict) -> dict:
    return {"map": map_spec, "start": {"x": 0.15, "y": 0.15}, "goal": {"x": 1.85, "y": 1.05},
            "robot": {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}}


def test_restart_keeps_the_maps_and_plans_by_map_id(server, tmp_path: Path) -> None:
    db = tmp_path / "keep.db"
    first = server(db)
    with httpx.Client(base_url=first.url, timeout=60) as c:
        created = c.post("/v1/maps", json=tiny_map())
        assert created.status_code == 201, created.text
        map_id = created.json()["map_id"]
        r = c.post("/v1/plans", json=plan_request({"map_id": map_id}),
                   headers={"X-Request-ID": "plan-before-restart"})
        assert r.status_code == 200, r.text
        assert r.headers["x-request-id"] == "plan-before-restart"
    assert first.stop()
    # One JSON access line per request, with its id, route, status and duration.
    access = [e for e in first.log_lines() if e.get("request_id") == "plan-before-restart"]
    assert len(access) == 1
    assert access[0]["route"] == "/v1/plans" and access[0]["status"] == 200
    assert access[0]["duration_ms"] > 0

    second = server(db)
    with httpx.Client(base_url=second.url, timeout=60) as c:
        info = c.get(f"/v1/maps/{map_id}")
        assert info.status_code == 200 and info.json()["name"] == "tiny"
        again = c.post("/v1/plans", json=plan_request({"map_id": map_id}))
        assert again.status_code == 200
        assert again.json()["trajectory"] == r.json()["trajectory"]


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    """One server for the tests that do not stop it (queue limit 2 for the concurrency test)."""
    tmp = tmp_path_factory.mktemp("shared")
    s = Server(tmp, tmp / "maps.db", TRACKPLAN_QUEUE_LIMIT="2", TRACKPLAN_RETRY_AFTER="2").start()
    yield s
    s.stop()


def test_ros_upload_over_http(shared: Server, shared_data: Path) -> None:
    s = shared
    folder = shared_data / "rosmaps" / "nav2_depot"
    with httpx.Client(base_url=s.url, timeout=60) as c:
        r = c.post("/v1/maps", files={
            "yaml": ("depot.yaml", (folder / "depot.yaml").read_bytes()),
            "image": ("depot.pgm", (folder / "depot.pgm").read_bytes())})
        assert r.status_code == 201, r.text
        assert (r.json()["cols"], r.json()["rows"], r.json()["name"]) == (604, 307, "depot")


def test_a_40_mb_body_gets_413_over_http(shared: Server) -> None:
    s = shared
    body = b" " * (40 * 1024 * 1024)
    with httpx.Client(base_url=s.url, timeout=60) as c:
        r = c.post("/v1/plans", content=body, headers={"content-type": "application/json"})
        assert r.status_code == 413
        assert r.headers["content-type"].startswith("application/problem+json")
        assert r.json()["type"].endswith("/payload-too-large")
        # The connection is still usable for the next request.
        assert c.get("/livez").status_code == 200


def test_eight_concurrent_clients_get_only_200_or_503(shared: Server) -> None:
    s = shared
    with httpx.Client(base_url=s.url, timeout=60) as c:
        map_id = c.post("/v1/maps", json=schemas.PLAN_REQUEST_EXAMPLE["map"]).json()["map_id"]
    request = {**schemas.PLAN_REQUEST_EXAMPLE, "map": {"map_id": map_id}}
    barrier = threading.Barrier(8)
    results: list[httpx.Response] = []
    lock = threading.Lock()

    def client() -> None:
        with httpx.Client(base_url=s.url, timeout=60) as c:
            barrier.wait(timeout=30)
            for _ in range(3):
                r = c.post("/v1/plans", json=request)
                with lock:
                    results.append(r)

    threads = [threading.Thread(target=client) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert len(results) == 24
    statuses = [r.status_code for r in results]
    assert set(statuses) <= {200, 503}, statuses
    assert 200 in statuses
    rejected = [r for r in results if r.status_code == 503]
    for r in rejected:
        assert r.headers["retry-after"] == "2"
        assert r.json()["type"].endswith("/overloaded")
        assert "TRACKPLAN_QUEUE_LIMIT" in r.json()["detail"]
    metrics = httpx.get(f"{s.url}/metrics", timeout=10).text
    line = [x for x in metrics.splitlines()
            if x.startswith('trackplan_rejected_total{reason="overloaded"}')]
    assert float(line[0].split()[-1]) == len(rejected) if line else not rejected


def test_sigterm_lets_the_in_flight_request_finish(server) -> None:
    # Without the warm-up the first plan builds its solvers: it is in flight long enough to
    # be seen by the poll below, on a big map that makes the plan itself slower too.
    s = server(TRACKPLAN_WARMUP="0")
    rows = ["." * 300] * 300
    request = {"map": {"resolution": 0.05, "rows": rows}, "start": {"x": 0.5, "y": 0.5},
               "goal": {"x": 14.5, "y": 14.5}, "key_points": [{"x": 1.0, "y": 14.0}],
               "robot": {"radius": 0.1, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}}
    outcome: dict[str, httpx.Response] = {}

    def post() -> None:
        outcome["r"] = httpx.post(f"{s.url}/v1/plans", json=request, timeout=60)

    t = threading.Thread(target=post)
    t.start()
    # Wait (bounded) until the request is admitted, then ask the server to stop.
    seen = False
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and t.is_alive() and not seen:
        seen = "trackplan_jobs_in_flight 1.0" in httpx.get(f"{s.url}/metrics", timeout=5).text
        time.sleep(0.005)
    assert seen, "the plan was never seen in flight"
    assert s.stop(signal.SIGTERM)
    t.join(timeout=60)
    assert outcome["r"].status_code == 200, outcome["r"].text
    assert outcome["r"].json()["trajectory"]["samples"][-1]["x"] == pytest.approx(14.5, abs=1e-6)


# -- the worker pool on real processes --------------------------------------------------------
def _pool(**changes) -> WorkerPool:
    base = {"db": ":memory:", "workers": 1, "warmup": False, "request_timeout": 30.0}
    return WorkerPool(Settings(**{**base, **changes}))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/status")
    return not (status.exists() and "zombie" in status.read_text())


def test_admission_rejects_past_the_limit_at_once() -> None:
    async def scenario() -> None:
        pool = _pool(queue_limit=1, retry_after=3)
        pool.start()
        try:
            await pool.warm()
            slow = asyncio.create_task(pool.run(time.sleep, 1.0))
            await asyncio.sleep(0.1)
            assert pool.admitted == 1
            with pytest.raises(Overloaded) as info:
                await pool.run(abs, -1)
            assert info.value.retry_after == 3
            await slow
            assert pool.admitted == 0
            assert await pool.run(abs, -2) == 2
        finally:
            pool.shutdown()

    asyncio.run(scenario())


def test_deadline_replaces_the_stuck_worker() -> None:
    async def scenario() -> None:
        pool = _pool(request_timeout=1.0)
        pool.start()
        try:
            old = await pool.warm()
            generation = pool.generation
            with pytest.raises(RequestDeadline):
                await pool.run(time.sleep, 60)
            assert pool.generation == generation + 1
            assert not any(_alive(pid) for pid in old)
            assert pool.admitted == 0
            assert await pool.run(abs, -5) == 5  # the new pool serves
            assert not set(pool.pids()) & set(old)
        finally:
            pool.shutdown()

    asyncio.run(scenario())


def test_a_killed_worker_is_replaced_and_its_job_retried_once() -> None:
    async def scenario() -> None:
        pool = _pool()
        pool.start()
        try:
            (pid,) = await pool.warm()
            job = asyncio.create_task(pool.run(time.sleep, 1.0))
            await asyncio.sleep(0.3)
            os.kill(pid, signal.SIGKILL)
            assert await job is None  # time.sleep's result, from the replacement worker
            assert pid not in pool.pids()
            # A job that kills every worker it runs on is given up after one retry.
            with pytest.raises(WorkerCrashed):
                await pool.run(os._exit, 3)
            assert pool.admitted == 0
            assert await pool.run(abs, -7) == 7
        finally:
            pool.shutdown()

    asyncio.run(scenario())


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc), so a test can clean up what it started."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def test_kill_9_of_the_server_loses_no_acknowledged_map(server, store_db: str) -> None:
    """On both backends (an SQLite file, a PostgreSQL database): every map the server answered
    201 for is there after kill -9 of the server and its workers and a restart."""
    db = store_db
    s = server(db)
    acked: list[tuple[int, str]] = []
    stop = threading.Event()

    def writer() -> None:
        with httpx.Client(base_url=s.url, timeout=10) as c:
            for i in range(10_000):
                if stop.is_set():
                    return
                rows = ["." * 16] * 4 + [format(i, "016b").replace("0", ".").replace("1", "#")]
                try:
                    r = c.post("/v1/maps", json={"resolution": 0.1, "rows": rows})
                except httpx.TransportError:
                    return  # the server died mid-request: not acknowledged
                if r.status_code == 201:
                    acked.append((i, r.json()["map_id"]))

    t = threading.Thread(target=writer)
    t.start()
    deadline = time.monotonic() + 60
    while len(acked) < 30 and time.monotonic() < deadline and t.is_alive():
        time.sleep(0.02)
    family = _descendants(s.proc.pid)
    s.proc.kill()  # SIGKILL: no shutdown, no flush
    s.proc.wait(timeout=10)
    stop.set()
    t.join(timeout=30)
    for pid in family:  # workers and the forkserver notice the parent's death; make sure
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)
    assert len(acked) >= 30, "the writer did not get going"

    again = server(db)
    with httpx.Client(base_url=again.url, timeout=30) as c:
        stored = {m["map_id"] for m in c.get("/v1/maps").json()["maps"]}
        for i, map_id in acked:
            assert map_id in stored, f"acknowledged map {i} ({map_id}) was lost"
        i, map_id = acked[-1]
        assert c.get(f"/v1/maps/{map_id}").json()["cols"] == 16


# -- POST /v1/plans/batch ---------------------------------------------------------------------
def _goal_request(map_spec: dict, goal: tuple[float, float], **extra) -> dict:
    return {**plan_request(map_spec), "goal": {"x": goal[0], "y": goal[1]}, **extra}


def test_a_batch_keeps_its_order_mixes_good_and_bad_plans_and_stores_the_good(
        shared: Server) -> None:
    s = shared
    with httpx.Client(base_url=s.url, timeout=120) as c:
        map_id = c.post("/v1/maps", json=tiny_map()).json()["map_id"]
        plans = [
            _goal_request(tiny_map(), (1.85, 1.05)),
            {k: v for k, v in plan_request(tiny_map()).items() if k != "robot"},  # invalid
            _goal_request({"map_id": "f" * 64}, (1.85, 1.05)),  # no such map
            {**plan_request({"map_id": map_id}), "start": {"x": 0.55, "y": 0.45}},  # in the wall
            _goal_request({"map_id": map_id}, (0.25, 1.05), options={"include": ["report"]}),
            _goal_request({"map_id": map_id}, (1.95, 0.15)),
        ]
        r = c.post("/v1/plans/batch", json={"plans": plans})
        assert r.status_code == 200, r.text
        assert r.headers["content-encoding"] == "gzip"  # httpx accepts gzip
        results = r.json()["results"]
        assert [x["status"] for x in results] == [200, 422, 404, 422, 200, 200]
        assert set(results[1]) == {"status", "problem"}
        assert results[1]["problem"]["field"] == "robot"
        assert results[2]["problem"]["type"].endswith("/map-not-found")
        assert results[3]["problem"]["type"].endswith("/start-blocked")
        # In order: each plan ends at its own request's goal (rest to rest by default).
        for i in (0, 5):
            last = results[i]["plan"]["trajectory"]["samples"][-1]
            goal = plans[i]["goal"]
            assert (last["x"], last["y"]) == pytest.approx((goal["x"], goal["y"]), abs=1e-6)
            assert last["v"] == pytest.approx(0.0, abs=1e-9)
        # options.include of the item applies.
        assert set(results[4]["plan"]) == {"plan_id", "report"}
        # Each problem is the one POST /v1/plans answers for that plan alone.
        for i in (1, 2, 3):
            single = c.post("/v1/plans", json=plans[i])
            assert single.status_code == results[i]["status"]
            assert single.json() == results[i]["problem"]
        # The planned items are stored: fetchable by plan_id, with their request.
        for i in (0, 4, 5):
            plan_id = results[i]["plan"]["plan_id"]
            stored = c.get(f"/v1/plans/{plan_id}")
            assert stored.status_code == 200
            assert stored.json()["report"] == results[i]["plan"]["report"]
            asked = c.get(f"/v1/plans/{plan_id}/request").json()
            assert asked["goal"]["x"] == plans[i]["goal"]["x"]
            assert asked["goal"]["y"] == plans[i]["goal"]["y"]
        assert c.get(f"/v1/plans/{results[0]['plan']['plan_id']}").json() == results[0]["plan"]


def test_a_batch_takes_1_to_64_plans_and_names_what_is_wrong(shared: Server) -> None:
    s = shared
    missing = _goal_request({"map_id": "e" * 64}, (1.85, 1.05))
    with httpx.Client(base_url=s.url, timeout=120) as c:
        r = c.post("/v1/plans/batch", json={"plans": [missing] * 64})
        assert r.status_code == 200, r.text
        results = r.json()["results"]
        assert len(results) == 64
        assert {x["status"] for x in results} == {404}
        for body, field in (({"plans": [missing] * 65}, "plans"), ({"plans": []}, "plans"),
                            ({}, "plans"), ({"plans": missing}, "plans"),
                            ({"plans": [missing], "plan": 1}, "plan")):
            r = c.post("/v1/plans/batch", json=body)
            assert r.status_code == 422, (body, r.text)
            assert r.headers["content-type"].startswith("application/problem+json")
            assert r.json()["type"].endswith("/invalid-request")
            assert r.json()["field"] == field, r.json()
        r = c.post("/v1/plans/batch", content=b'{"plans": [',
                   headers={"content-type": "application/json"})
        assert r.status_code == 422 and r.json()["field"] == "body"
        r = c.post("/v1/plans/batch", content=b"plans", headers={"content-type": "text/plain"})
        assert r.status_code == 415


def test_a_batch_under_a_busy_pool_still_answers_and_lets_other_requests_through(
        server) -> None:
    # One worker, two admissions: a slow plan holds the worker, then a batch and a second
    # single plan arrive. The batch counts once; its plans take turns with the other plan.
    s = server(TRACKPLAN_QUEUE_LIMIT="3")
    # the slow plan zigzags through eight key points across a 30 m hall: 1.5-2 s of work on an
    # idle 2-core machine (one key point on a 15 m hall, as before, now plans in 0.05 s and
    # was done before the batch arrived)
    rows = ["." * 600] * 600
    zigzag = [{"x": 2.0 + 3.3 * i, "y": 28.0 if i % 2 == 0 else 2.0} for i in range(8)]
    slow = {"map": {"resolution": 0.05, "rows": rows}, "start": {"x": 0.5, "y": 0.5},
            "goal": {"x": 29.5, "y": 29.5}, "key_points": zigzag,
            "robot": {"radius": 0.1, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}}
    with httpx.Client(base_url=s.url, timeout=120) as c:
        map_id = c.post("/v1/maps", json=tiny_map()).json()["map_id"]
    goals = [(1.85, 1.05), (1.95, 0.15), (0.25, 1.05), (1.5, 0.25), (1.05, 1.05), (0.15, 0.95)]
    batch = {"plans": [_goal_request({"map_id": map_id}, g) for g in goals] * 2}
    done: dict[str, tuple[float, httpx.Response]] = {}

    def post(name: str, path: str, body: dict) -> None:
        r = httpx.post(f"{s.url}{path}", json=body, timeout=120)
        done[name] = (time.monotonic(), r)

    def in_flight(n: int) -> bool:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if f"trackplan_jobs_in_flight {n}.0" in httpx.get(f"{s.url}/metrics").text:
                return True
            time.sleep(0.005)
        return False

    threads = [threading.Thread(target=post, args=("slow", "/v1/plans", slow))]
    threads[0].start()
    assert in_flight(1)
    threads.append(threading.Thread(target=post, args=("batch", "/v1/plans/batch", batch)))
    threads[1].start()
    assert in_flight(2)
    threads.append(threading.Thread(target=post, args=(
        "single", "/v1/plans", _goal_request({"map_id": map_id}, (1.85, 1.05)))))
    threads[2].start()
    for t in threads:
        t.join(timeout=120)
    assert set(done) == {"slow", "batch", "single"}
    assert done["slow"][1].status_code == 200, done["slow"][1].text
    assert done["single"][1].status_code == 200, done["single"][1].text
    r = done["batch"][1]
    assert r.status_code == 200, r.text
    results = r.json()["results"]
    assert len(results) == len(batch["plans"])
    for result, goal in zip(results, goals * 2, strict=True):
        assert result["status"] == 200, result
        last = result["plan"]["trajectory"]["samples"][-1]
        assert (last["x"], last["y"]) == pytest.approx(goal, abs=1e-6)
    # The single plan that came after the batch did not wait for all of its twelve plans.
    assert done["single"][0] < done["batch"][0]


def test_the_batch_examples_of_the_openapi_document_are_what_the_server_answers(
        shared: Server) -> None:
    with httpx.Client(base_url=shared.url, timeout=120) as c:
        op = c.get("/openapi.json").json()["paths"]["/v1/plans/batch"]["post"]
        (request,) = op["requestBody"]["content"]["application/json"]["examples"].values()
        (answer,) = op["responses"]["200"]["content"]["application/json"]["examples"].values()
        r = c.post("/v1/plans/batch", json=request["value"])
    assert r.status_code == 200, r.text
    got, shown = r.json()["results"], answer["value"]["results"]
    assert [x["status"] for x in got] == [x["status"] for x in shown] == [200, 404]
    assert got[1]["problem"] == shown[1]["problem"]
    assert got[0]["plan"]["plan_id"] == shown[0]["plan"]["plan_id"]
    assert got[0]["plan"]["report"]["length"] == pytest.approx(
        shown[0]["plan"]["report"]["length"], rel=1e-6)


def test_a_batch_answer_past_its_size_limit_names_the_stored_plan(tmp_path: Path,
                                                                   monkeypatch) -> None:
    """The service process holds at most ANSWER_LIMIT bytes of plans for one batch answer; a
    plan past it is a 422 resource-exhausted that names its plan_id, and that plan is stored
    (real workers; the limit lowered to about one and a half plans)."""
    from trackplan.app import batch
    from trackplan.app.plan_store import PlanStore

    db = tmp_path / "batch.db"
    items = [json.dumps(_goal_request(tiny_map(), g)).encode()
             for g in ((1.85, 1.05), (1.95, 0.15), (0.25, 1.05))]

    async def scenario() -> bytes:
        pool = _pool(db=str(db))
        pool.start()
        try:
            await pool.warm()
            first = await pool.execute(batch.workers.plan_job, items[0], raw=True)
            monkeypatch.setattr(batch, "ANSWER_LIMIT", int(len(first.body) * 1.5))
            return await batch.run_items(pool, items)
        finally:
            pool.shutdown()

    results = json.loads(asyncio.run(scenario()))["results"]
    assert [r["status"] for r in results] == [200, 422, 422]  # one worker: in order
    store = PlanStore(db)
    try:
        for r, goal_x in zip(results[1:], (1.95, 0.25), strict=True):
            problem = r["problem"]
            assert problem["type"].endswith("/resource-exhausted")
            assert problem["plan_id"] in problem["detail"]
            stored = json.loads(store.response(problem["plan_id"]))
            assert stored["plan_id"] == problem["plan_id"]
            assert stored["trajectory"]["samples"][-1]["x"] == pytest.approx(goal_x, abs=1e-6)
    finally:
        store.close()
