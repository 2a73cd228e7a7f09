"""The worker pool's guards against a real ``trackplan serve`` on loopback: a memory budget
per worker, heavy work (decoding uploads, validating large bodies) kept out of the service
process, cache byte bounds, queue wait apart from compute, workers that die with the service,
and a visible drain on SIGTERM that exits 0.

The bounds are generous (a noisy 2-core machine): they guard against a freeze or a runaway
process, they are not benchmarks. Every server is stopped by the test that started it, and
every loop is bounded.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import threading
import time
import zlib
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.app.test_server import Server, _alive

pytestmark = pytest.mark.slow

MB = 1_000_000


# -- helpers ----------------------------------------------------------------------------------
@pytest.fixture()
def server(tmp_path: Path):
    started: list[Server] = []

    def make(db: Path | None = None, **env: str) -> Server:
        s = Server(tmp_path, db or tmp_path / f"maps-{len(started)}.db", **env).start()
        started.append(s)
        return s

    yield make
    for s in started:
        if s.proc is not None and s.proc.poll() is None:
            s.stop()


@pytest.fixture()
def big_map(tmp_path: Path) -> tuple[Path, str]:
    """A map store holding one empty 5000 x 5000 map (25 M cells, the default limit), written
    directly; planning on it with the costmap cache off builds a 25 M-cell costmap each time,
    a job of one to a few seconds that no other stage's speed changes."""
    from trackplan.app.store import MapStore
    from trackplan.planner.maps import OccupancyGrid

    db = tmp_path / "big.db"
    store = MapStore(db)
    try:
        record = store.put(OccupancyGrid(occupied=np.zeros((5000, 5000), dtype=bool),
                                         resolution=0.05))
    finally:
        store.close()
    return db, record.map_id


def big_plan(map_id: str) -> dict:
    return {"map": {"map_id": map_id}, "start": {"x": 1.0, "y": 1.0}, "goal": {"x": 2.0, "y": 1.5},
            "robot": {"radius": 0.2, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785},
            "options": {"timing": "closed_form"}}


def status_bytes(pid: int, key: str) -> int:
    """A ``/proc/<pid>/status`` size field (VmRSS, VmHWM) in bytes; 0 once the process is
    gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc; processes that vanish meanwhile are skipped)."""
    children: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            children.setdefault(_parent(int(name)), []).append(int(name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def worker_pids(s: Server) -> set[int]:
    """The server's worker processes: the forkserver's children."""
    assert s.proc is not None
    family = descendants(s.proc.pid)
    servers = [p for p in family if "forkserver" in cmdline(p) and
               _parent(p) == s.proc.pid]
    return {p for p in family if _parent(p) in servers and _alive(p)}


def _parent(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return -1


def metric(s: Server, name: str) -> float:
    text = httpx.get(f"{s.url}/metrics", timeout=10).text
    total = 0.0
    for line in text.splitlines():
        if line.startswith(name) and not line.startswith("#"):
            total += float(line.split()[-1])
    return total


def maze_rows(n: int) -> list[str]:
    """An n x n serpentine maze (n odd): free rows joined by one gap that alternates ends, so
    the only path runs through every row (about n^2 / 2 cells long)."""
    rows = []
    for r in range(n):
        if r % 2 == 0:
            rows.append("." * n)
        else:
            row = ["#"] * n
            row[n - 1 if (r // 2) % 2 == 0 else 0] = "."
            rows.append("".join(row))
    return rows[::-1]  # top row first


def maze_plan(n: int, res: float = 0.05) -> dict:
    return {"map": {"resolution": res, "rows": maze_rows(n)},
            "start": {"x": res / 2, "y": res / 2},
            "goal": {"x": res / 2, "y": (n - 0.5) * res},
            "robot": {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}}


def quick_plan() -> dict:
    rows = ["." * 20] * 3 + ["....####............"] * 5 + ["." * 20] * 4
    return {"map": {"resolution": 0.1, "rows": rows}, "start": {"x": 0.15, "y": 0.15},
            "goal": {"x": 1.85, "y": 1.05},
            "robot": {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785},
            "options": {"timing": "closed_form"}}


def png_rgba16(width: int, height: int) -> bytes:
    """A white 16-bit RGBA PNG, written by hand (Pillow writes no 16-bit RGBA): a few hundred
    kB that decode to width x height x 8 bytes."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    line = b"\0" + b"\xff" * (width * 8)
    z = zlib.compressobj(9)
    parts = [z.compress(line) for _ in range(height)]
    parts.append(z.flush())
    header = struct.pack(">IIBBBBB", width, height, 16, 6, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", b"".join(parts))
            + chunk(b"IEND", b""))


def trajectory_body(samples: int) -> bytes:
    """A simulation request whose trajectory is ``samples`` samples of a straight line (about
    116 bytes each), simulated for 1 s only: the cost is in parsing and validating the body."""
    parts = [
        f'{{"t":{i * 0.01:.2f},"x":{i * 0.01:.6f},"y":0.000001,"theta":0.000001,'
        f'"v":1.000000,"omega":0.000001,"kappa":0.0,"s":{i * 0.01:.6f}}}'
        for i in range(samples)
    ]
    return (b'{"trajectory":{"samples":[' + ",".join(parts).encode()
            + b']},"duration":1.0,"output_dt":0.5,'
              b'"robot":{"v_max":2.0,"omega_max":2.0,"v_min":0.0}}')


class Poller:
    """Polls ``/livez`` (bounded loop) and samples the service process's RSS while a test
    loads the server; ``worst`` is the slowest /livez answer (s), ``failures`` the ones that
    were not 200 or did not come within 5 s."""

    def __init__(self, s: Server, interval: float = 0.1) -> None:
        self.s, self.interval = s, interval
        self.latencies: list[float] = []
        self.failures = 0
        self.peak_rss = 0
        self.worker_peak = 0
        self.workers = worker_pids(s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        assert self.s.proc is not None
        with httpx.Client(base_url=self.s.url, timeout=5) as c:
            for _ in range(100_000):
                if self._stop.is_set():
                    return
                t0 = time.monotonic()
                try:
                    ok = c.get("/livez").status_code == 200
                except httpx.TransportError:
                    ok = False
                self.latencies.append(time.monotonic() - t0)
                self.failures += not ok
                self.peak_rss = max(self.peak_rss, status_bytes(self.s.proc.pid, "VmRSS"))
                for pid in worker_pids(self.s):
                    self.worker_peak = max(self.worker_peak, status_bytes(pid, "VmRSS"))
                time.sleep(self.interval)

    def __enter__(self) -> Poller:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=30)

    @property
    def worst(self) -> float:
        return max(self.latencies, default=0.0)


def run_concurrently(calls) -> list:
    """Run each zero-argument callable in its own thread (bounded join); their results."""
    results: list = [None] * len(calls)

    def runner(i, call):
        try:
            results[i] = call()
        except Exception as exc:  # reported by the assertions on the results
            results[i] = exc

    threads = [threading.Thread(target=runner, args=(i, c)) for i, c in enumerate(calls)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=240)
    assert not any(t.is_alive() for t in threads), "a request hung"
    return results


# -- 2. the memory budget -----------------------------------------------------------------------
def test_a_job_past_the_memory_budget_is_422_and_only_its_worker_is_replaced(server) -> None:
    """The A* maze (3001 x 3001 serpentine, gigabytes unbounded) under a 1 GB budget: 422
    resource-exhausted within seconds, the other worker serves on, a new worker takes the
    place of the one that ran out."""
    budget = 1000 * MB
    s = server(TRACKPLAN_WORKERS="2", TRACKPLAN_WORKER_MEMORY="1GB",
               TRACKPLAN_REQUEST_TIMEOUT="120")
    before = worker_pids(s)
    assert len(before) == 2
    body = json.dumps(maze_plan(3001)).encode()
    with Poller(s) as poll, httpx.Client(base_url=s.url, timeout=180) as c:
        t0 = time.monotonic()
        big, small = run_concurrently([
            lambda: c.post("/v1/plans", content=body,
                           headers={"content-type": "application/json"}),
            lambda: [httpx.post(f"{s.url}/v1/plans", json=quick_plan(), timeout=60)
                     for _ in range(3)],
        ])
        elapsed = time.monotonic() - t0
    assert big.status_code == 422, big.text
    problem = big.json()
    assert problem["type"].endswith("/resource-exhausted")
    assert problem["limit"] == budget and "TRACKPLAN_WORKER_MEMORY" in problem["detail"]
    assert elapsed < 60, elapsed
    assert [r.status_code for r in small] == [200, 200, 200]
    # No worker ever held much more than its budget (sampled every 0.1 s).
    assert poll.worker_peak < budget * 1.15, poll.worker_peak
    assert poll.failures == 0 and poll.worst < 1.0, poll.worst
    # One worker replaced, the other untouched; the replacement serves. The replaced one may
    # still be tearing down its gigabytes when its successor starts: wait for both.
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(worker_pids(s)) != 2:
        time.sleep(0.2)
    after = worker_pids(s)
    assert len(after) == 2 and len(before & after) == 1, (before, after)
    assert metric(s, "trackplan_worker_restarts_total") == 1
    assert metric(s, "trackplan_resource_exhausted_total") == 1
    for _ in range(2):
        assert httpx.post(f"{s.url}/v1/plans", json=quick_plan(), timeout=60).status_code == 200
    print(f"\nmaze under a 1 GB budget: 422 in {elapsed:.1f} s; worker peak "
          f"{poll.worker_peak / MB:.0f} MB; /livez worst {poll.worst * 1000:.0f} ms")


# -- 3. heavy work out of the service process -------------------------------------------------
def test_uploads_and_large_bodies_keep_the_service_process_small(server) -> None:
    """8 concurrent uploads of 200 kB PNGs that decode to 5000 x 5000 16-bit RGBA and 4
    concurrent 28 MB simulation trajectories: the service process stays under 400 MB and
    /livez answers within a second throughout."""
    s = server(TRACKPLAN_WORKERS="2", TRACKPLAN_QUEUE_LIMIT="12", TRACKPLAN_QUEUE_TIMEOUT="120",
               TRACKPLAN_REQUEST_TIMEOUT="120")
    assert s.proc is not None
    png = png_rgba16(5000, 5000)
    assert len(png) < 1 * MB
    yaml_text = b"resolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
    trajectory = trajectory_body(240_000)
    assert 26 * MB < len(trajectory) < 32 * 1024 * 1024
    baseline = status_bytes(s.proc.pid, "VmRSS")

    def upload(i: int):
        # Each image differs in one byte of its name only; the content is the same map.
        return httpx.post(f"{s.url}/v1/maps", timeout=240, files={
            "yaml": (f"big{i}.yaml", yaml_text), "image": (f"big{i}.png", png)})

    def simulate():
        return httpx.post(f"{s.url}/v1/simulations", content=trajectory, timeout=240,
                          headers={"content-type": "application/json"})

    with Poller(s, interval=0.05) as poll:
        t0 = time.monotonic()
        results = run_concurrently([lambda i=i: upload(i) for i in range(8)]
                                   + [simulate for _ in range(4)])
        elapsed = time.monotonic() - t0
    statuses = [r.status_code if isinstance(r, httpx.Response) else repr(r) for r in results]
    assert statuses == [201] * 8 + [200] * 4, [
        r.text[:300] if isinstance(r, httpx.Response) else r for r in results]
    assert {r.json()["cols"] for r in results[:8]} == {5000}
    peak = status_bytes(s.proc.pid, "VmHWM")
    assert peak < 400 * MB, (baseline, peak)
    assert poll.failures == 0, poll.failures
    assert poll.worst < 1.0, poll.worst
    print(f"\n8 uploads + 4 x {len(trajectory) / MB:.0f} MB simulations in {elapsed:.1f} s: "
          f"service RSS {baseline / MB:.0f} MB before, peak {peak / MB:.0f} MB; /livez worst "
          f"{poll.worst * 1000:.0f} ms over {len(poll.latencies)} polls")


def test_the_costmap_cache_is_bounded_by_bytes(server, big_map) -> None:
    """Six plans on one stored 25 M-cell map with six robot radii (six costmaps of ~350 MB):
    with TRACKPLAN_COSTMAP_CACHE_BYTES = 800 MB the worker keeps at most two of them, so its
    resident size stops growing (unbounded it would keep all six, 2.1 GB)."""
    db, map_id = big_map
    s = server(db, TRACKPLAN_WORKERS="1", TRACKPLAN_COSTMAP_CACHE_BYTES="800MB",
               TRACKPLAN_REQUEST_TIMEOUT="120")
    (worker,) = worker_pids(s)
    sizes = []
    with httpx.Client(base_url=s.url, timeout=180) as c:
        for i in range(6):
            request = big_plan(map_id)
            request["robot"]["radius"] = 0.1 + 0.05 * i
            r = c.post("/v1/plans", json=request)
            assert r.status_code == 200, r.text
            sizes.append(status_bytes(worker, "VmRSS"))
    assert worker_pids(s) == {worker}
    # Unbounded, each plan would keep another ~350 MB; bounded, plans 3..6 add little.
    assert sizes[-1] - sizes[1] < 300 * MB, [round(x / MB) for x in sizes]
    assert max(sizes) < 1600 * MB, [round(x / MB) for x in sizes]
    print(f"\nworker RSS after each plan (MB): {[round(x / MB) for x in sizes]}")


# -- 5. deadlines and workers -----------------------------------------------------------------
def test_queue_wait_is_not_compute_time(server, big_map) -> None:
    """Two jobs past the compute deadline and an innocent plan queued behind them: the two are
    422 deadline-exceeded and only their workers replaced; the queued plan waits for a
    replacement (longer than the deadline) and succeeds."""
    db, map_id = big_map
    s = server(db, TRACKPLAN_WORKERS="2", TRACKPLAN_REQUEST_TIMEOUT="0.5",
               TRACKPLAN_QUEUE_TIMEOUT="60", TRACKPLAN_COSTMAP_CACHE="0")

    def queued():
        time.sleep(0.2)  # behind the two slow ones
        t0 = time.monotonic()
        r = httpx.post(f"{s.url}/v1/plans", json=quick_plan(), timeout=120)
        return r, time.monotonic() - t0

    stuck1, stuck2, (innocent, waited) = run_concurrently([
        lambda: httpx.post(f"{s.url}/v1/plans", json=big_plan(map_id), timeout=120),
        lambda: httpx.post(f"{s.url}/v1/plans", json=big_plan(map_id), timeout=120),
        queued,
    ])
    for r in (stuck1, stuck2):
        assert r.status_code == 422, r.text
        assert r.json()["type"].endswith("/deadline-exceeded") and "0.5 s" in r.json()["detail"]
    assert innocent.status_code == 200, innocent.text
    assert waited > 0.5, waited  # it waited past the others' deadline and was not charged
    assert metric(s, "trackplan_worker_restarts_total") == 2
    assert metric(s, "trackplan_deadline_exceeded_total") == 2
    print(f"\nthe queued plan waited {waited:.1f} s behind two stuck jobs and got 200")


def test_a_job_that_never_started_is_503_and_replaces_nothing(server, big_map) -> None:
    """One worker busy for a second or more, a queue timeout of 0.5 s: the plan behind it is
    503 overloaded with Retry-After, and the busy worker is left alone."""
    db, map_id = big_map
    s = server(db, TRACKPLAN_WORKERS="1", TRACKPLAN_REQUEST_TIMEOUT="60",
               TRACKPLAN_QUEUE_TIMEOUT="0.5", TRACKPLAN_RETRY_AFTER="3",
               TRACKPLAN_COSTMAP_CACHE="0")
    (worker,) = worker_pids(s)

    def late():
        # queue behind the busy job only once it is admitted (a fixed sleep let the quick plan
        # overtake it now and then), then give it a moment to reach the worker
        deadline = time.monotonic() + 30
        while metric(s, "trackplan_jobs_in_flight") < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.1)
        t0 = time.monotonic()
        r = httpx.post(f"{s.url}/v1/plans", json=quick_plan(), timeout=60)
        return r, time.monotonic() - t0

    # the costmap alone (cache off) takes 0.5-2 s: the busy plan also drives 130 m through a
    # key point (about 1.3 s more), so the queue timeout surely runs out behind it
    busy_plan = {**big_plan(map_id), "key_points": [{"x": 30.0, "y": 60.0}],
                 "goal": {"x": 60.0, "y": 1.5}}
    busy, (rejected, took) = run_concurrently([
        lambda: httpx.post(f"{s.url}/v1/plans", json=busy_plan, timeout=120),
        late,
    ])
    assert busy.status_code == 200, busy.text
    assert rejected.status_code == 503, rejected.text
    assert rejected.json()["type"].endswith("/overloaded")
    assert "TRACKPLAN_QUEUE_TIMEOUT" in rejected.json()["detail"]
    assert rejected.headers["retry-after"] == "3"
    assert 0.4 < took < 5.0, took
    assert worker_pids(s) == {worker}
    assert metric(s, "trackplan_worker_restarts_total") == 0
    assert metric(s, "trackplan_deadline_exceeded_total") == 0
    assert metric(s, 'trackplan_rejected_total{reason="queue_timeout"}') == 1


def test_kill_9_of_the_server_takes_the_forkserver_and_the_workers_along(server) -> None:
    """kill -9 of the service process while one worker is busy with a plan that takes many
    seconds (a 101 x 101 serpentine maze: smoothing and refinement) and the other idle: every
    process it started is gone within 5 s."""
    s = server(TRACKPLAN_WORKERS="2", TRACKPLAN_REQUEST_TIMEOUT="120")
    assert s.proc is not None
    family = descendants(s.proc.pid)
    assert len(worker_pids(s)) == 2 and len(family) >= 3
    busy = threading.Thread(target=lambda: _ignore(lambda: httpx.post(
        f"{s.url}/v1/plans", json=maze_plan(101), timeout=120)))
    busy.start()
    time.sleep(1.0)  # the job is running now
    s.proc.kill()
    s.proc.wait(timeout=10)
    t0 = time.monotonic()
    while time.monotonic() < t0 + 5.0 and any(_alive(p) for p in family):
        time.sleep(0.05)
    gone_after = time.monotonic() - t0
    left = [p for p in family if _alive(p)]
    for pid in left:  # clean up before failing
        os.kill(pid, signal.SIGKILL)
    busy.join(timeout=60)
    assert not left, f"still running 5 s after kill -9: {[cmdline(p)[:80] for p in left]}"
    print(f"\n{len(family)} processes gone {gone_after:.2f} s after kill -9 of the server")


def _ignore(call) -> None:
    try:
        call()
    except httpx.TransportError:
        pass


def test_sigterm_drains_visibly_and_exits_0(server, big_map) -> None:
    """SIGTERM with a job running and one queued: /readyz answers 503 "draining" while the
    running job finishes (200), the queued one and new ones get 503 with Retry-After at once,
    and the process exits 0 after the drain."""
    db, map_id = big_map
    s = server(db, TRACKPLAN_WORKERS="1", TRACKPLAN_RETRY_AFTER="2",
               TRACKPLAN_COSTMAP_CACHE="0")
    assert s.proc is not None
    out: dict[str, httpx.Response] = {}

    def post(key: str, body: dict) -> None:
        out[key] = httpx.post(f"{s.url}/v1/plans", json=body, timeout=60)

    running = threading.Thread(target=post, args=("running", big_plan(map_id)))
    running.start()
    time.sleep(0.3)
    queued = threading.Thread(target=post, args=("queued", quick_plan()))
    queued.start()
    time.sleep(0.2)
    t0 = time.monotonic()
    s.proc.send_signal(signal.SIGTERM)
    seen: list[int] = []
    new_job = None
    with httpx.Client(base_url=s.url, timeout=5) as c:
        for _ in range(400):
            if not running.is_alive():
                break
            try:
                r = c.get("/readyz")
            except httpx.TransportError:
                break
            seen.append(r.status_code)
            if r.status_code == 503 and new_job is None:
                assert "draining" in r.json()["detail"]
                new_job = c.post("/v1/plans", json=quick_plan())
            time.sleep(0.02)
    running.join(timeout=60)
    queued.join(timeout=60)
    code = s.proc.wait(timeout=60)
    took = time.monotonic() - t0
    assert 503 in seen and 200 not in seen[seen.index(503):], seen
    assert new_job is not None and new_job.status_code == 503, new_job
    assert new_job.json()["type"].endswith("/unavailable") and new_job.headers["retry-after"]
    assert out["queued"].status_code == 503, out["queued"].text
    assert out["queued"].headers["retry-after"] == "2"
    assert out["running"].status_code == 200, out["running"].text
    assert code == 0, code
    assert took < 30, took
    assert s.stop()  # closes the log; the process is already gone
    assert any(e.get("message") == "drained" for e in s.log_lines())
    print(f"\nSIGTERM: {seen.count(503)} /readyz 503 answers while draining; exit {code} "
          f"after {took:.1f} s")


# -- the pool's guards in-process (real worker processes, deterministic jobs) ------------------
def touch_shared_memory(size: int) -> int:
    """A job that grows its resident size without any allocation the data rlimit counts:
    shared anonymous memory, every page written."""
    import mmap

    buf = mmap.mmap(-1, size)
    for offset in range(0, size, mmap.PAGESIZE):
        buf[offset] = 1
    time.sleep(5)
    return len(buf)


def _pool(**changes):
    from trackplan.app.settings import Settings
    from trackplan.app.workers import WorkerPool

    base = {"db": ":memory:", "workers": 1, "warmup": False, "request_timeout": 30.0}
    return WorkerPool(Settings(**{**base, **changes}))


def test_pool_memory_budget_by_rlimit_and_by_the_rss_watchdog() -> None:
    import asyncio

    from trackplan.app.errors import ResourceExhausted

    async def scenario() -> None:
        pool = _pool(worker_memory=600 * MB, workers=2)
        pool.start()
        try:
            first = set(await pool.warm())
            # An allocation past the budget fails in the worker (RLIMIT_DATA): MemoryError.
            t0 = time.monotonic()
            with pytest.raises(ResourceExhausted) as info:
                await pool.run(bytearray, 2_000_000_000)
            assert info.value.limit == 600 * MB and time.monotonic() - t0 < 10
            # Memory the rlimit does not count is caught by the resident-size watchdog.
            t0 = time.monotonic()
            with pytest.raises(ResourceExhausted):
                await pool.run(touch_shared_memory, 1_000_000_000)
            assert time.monotonic() - t0 < 10
            assert pool.generation == 3  # two replacements, one each
            await pool.warm()
            assert len(set(pool.pids()) & first) == 0
            assert await pool.run(abs, -3) == 3
        finally:
            pool.shutdown()

    asyncio.run(scenario())


def test_pool_queue_timeout_is_503_and_kills_nothing() -> None:
    import asyncio

    from trackplan.app.errors import Overloaded

    async def scenario() -> None:
        pool = _pool(queue_timeout=0.3, retry_after=4)
        pool.start()
        try:
            (pid,) = await pool.warm()
            slow = asyncio.create_task(pool.run(time.sleep, 1.5))
            await asyncio.sleep(0.1)
            t0 = time.monotonic()
            with pytest.raises(Overloaded) as info:
                await pool.run(abs, -1)
            assert 0.25 < time.monotonic() - t0 < 2.0
            assert info.value.retry_after == 4 and "TRACKPLAN_QUEUE_TIMEOUT" in str(info.value)
            assert await slow is None
            assert pool.pids() == [pid] and pool.generation == 1
        finally:
            pool.shutdown()

    asyncio.run(scenario())


def test_memory_settings_defaults_units_and_checks() -> None:
    from trackplan.app.settings import (
        GIB,
        MIN_WORKER_MEMORY,
        Settings,
        SettingsError,
        byte_size,
        default_worker_memory,
    )

    # The derived budget fits the workers beside 1 GiB for the service process and the system.
    assert default_worker_memory(2, available=24 * GIB) == int(23 * GIB * 0.9 / 2)
    assert default_worker_memory(8, available=2 * GIB) == MIN_WORKER_MEMORY
    s = Settings(workers=2)
    assert s.worker_memory_limit is not None and s.worker_memory_limit >= MIN_WORKER_MEMORY
    assert s.costmap_cache_limit == s.worker_memory_limit // 4
    assert s.map_cache_limit == s.worker_memory_limit // 8
    assert Settings.from_env({"TRACKPLAN_WORKER_MEMORY": "0"}).worker_memory_limit is None
    assert Settings.from_env({"TRACKPLAN_QUEUE_TIMEOUT": "2.5"}).queue_timeout == 2.5
    assert [byte_size(v) for v in ("600MB", "2GiB", "1.5G", "512k", "1e9", "4096")] == [
        600 * MB, 2 * GIB, 3 * GIB // 2, 512 * 1024, 10**9, 4096]
    explicit = Settings.from_env({"TRACKPLAN_WORKER_MEMORY": "4GB",
                                  "TRACKPLAN_COSTMAP_CACHE_BYTES": "1GB",
                                  "TRACKPLAN_MAP_CACHE_BYTES": "100MB"})
    assert (explicit.worker_memory_limit, explicit.costmap_cache_limit,
            explicit.map_cache_limit) == (4000 * MB, 1000 * MB, 100 * MB)
    for name, value in (("TRACKPLAN_WORKER_MEMORY", "lots"), ("TRACKPLAN_WORKER_MEMORY", "-1GB"),
                        ("TRACKPLAN_WORKER_MEMORY", "100000000"),
                        ("TRACKPLAN_MAP_CACHE_BYTES", "12XB"), ("TRACKPLAN_QUEUE_TIMEOUT", "0")):
        with pytest.raises(SettingsError) as info:
            Settings.from_env({name: value})
        assert name in str(info.value) and value in str(info.value)
    # Caches that would take more than half of a worker's budget are refused at start.
    with pytest.raises(SettingsError) as info:
        Settings.from_env({"TRACKPLAN_WORKER_MEMORY": "1GB",
                           "TRACKPLAN_COSTMAP_CACHE_BYTES": "800MB"})
    assert "TRACKPLAN_COSTMAP_CACHE_BYTES" in str(info.value)
