"""``python -m bench service``: latency and throughput of ``POST /v1/plans`` over HTTP.

A real ``trackplan serve`` is started as a subprocess on a free loopback port with its default
settings (``TRACKPLAN_WORKERS`` = the core count) and a fresh map store in a temporary folder.
The nav2 depot map (``../shared/data/rosmaps/nav2_depot``) is uploaded once as a ROS map; every
plan then refers to it by ``map_id`` (robot radius 0.2 m, v in [0.1, 1.0] m/s, omega_max
1 rad/s, NLP timing). Route endpoints are the free cells of the largest free region nearest to
fixed fractions of the map's extent, so the requests are deterministic and need no hand-picked
coordinates; the clients cycle through the pairs.

``--scenario NAME`` instead posts the plan request ``../shared/data/scenarios/NAME.json`` as a
client sends it (its map inline), with ``--alpha-max`` replacing its robot's alpha_max (e.g.
``--scenario synthetic_warehouse --alpha-max 1.0``, target at 8 clients >= 10 plans/s).

For 1, 4 and 8 concurrent clients (threads, one keep-alive connection each) a bounded number
of requests is sent after a warm-up. Reported per level: requests, 200s, 503s (admission
control, expected past the queue limit), other statuses (must be 0), p50 and p95 latency of
the 200s and plans/s (200s over the level's wall time). Target on the 2-core machine: at 4
clients >= 10 plans/s with p95 <= 1 s.

Batches: the same 32 requests (the pairs cycled) as one ``POST /v1/plans/batch`` against 32
single ``POST /v1/plans`` calls, from one client and from 4, on the same server in the same run;
rounds alternate between the three forms and the table gives each form's median wall time and
plans/s (every answer and every batch result must be 200).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from scipy import ndimage

from bench.cluster import Replica
from trackplan.planner.costmap import inflate
from trackplan.planner.maps import OccupancyGrid

REPO = Path(__file__).resolve().parents[1]
DEPOT = REPO.parent / "shared" / "data" / "rosmaps" / "nav2_depot"
SCENARIOS = REPO.parent / "shared" / "data" / "scenarios"
ROBOT = {"radius": 0.2, "v_min": 0.1, "v_max": 1.0, "omega_max": 1.0}
# (start, goal) as fractions of the map's (width, height)
PAIRS = (((0.07, 0.15), (0.85, 0.75)), ((0.15, 0.85), (0.9, 0.2)), ((0.2, 0.5), (0.7, 0.3)),
         ((0.5, 0.15), (0.3, 0.8)), ((0.9, 0.5), (0.1, 0.4)), ((0.6, 0.8), (0.4, 0.2)))
LEVELS = (1, 4, 8)
BATCH_SIZE = 32


def route_points(grid: OccupancyGrid, radius: float) -> list[tuple[tuple[float, float], ...]]:
    """World (x, y) of each PAIRS endpoint: the nearest cell of the largest free region."""
    free = ~inflate(grid.blocked(), grid.resolution, radius, origin=grid.origin).lethal
    labels, count = ndimage.label(free)
    sizes = ndimage.sum(free, labels, index=np.arange(1, count + 1))
    region = np.argwhere(labels == 1 + int(np.argmax(sizes)))
    rows, cols = grid.shape

    def nearest(fx: float, fy: float) -> tuple[float, float]:
        target = np.array([fy * rows, fx * cols])
        r, c = region[np.argmin(np.sum((region - target) ** 2, axis=1))]
        ox, oy, _ = grid.origin
        return (ox + (c + 0.5) * grid.resolution, oy + (r + 0.5) * grid.resolution)

    return [(nearest(*a), nearest(*b)) for a, b in PAIRS]


def stop_server(proc: subprocess.Popen) -> None:
    """SIGTERM (the service drains), SIGKILL after 60 s."""
    proc.terminate()
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()


def start_server(folder: Path, env: dict[str, str]) -> tuple[subprocess.Popen, str]:
    """A ``trackplan serve`` on loopback with its store in ``folder``, ready: (process, URL)."""
    server = Replica(folder, {"TRACKPLAN_DB": str(folder / "bench.db"), **env},
                     name="server").start().wait_ready()
    assert server.proc is not None
    return server.proc, server.url


def run_level(url: str, requests: list[dict], clients: int, total: int) -> dict:
    """Send ``total`` requests from ``clients`` threads; latencies of the 200s, status counts."""
    lock = threading.Lock()
    next_index = [0]
    latencies: list[float] = []
    statuses: dict[int, int] = {}
    retry_after_missing = [0]

    def client() -> None:
        with httpx.Client(base_url=url, timeout=120) as c:
            while True:
                with lock:
                    i = next_index[0]
                    if i >= total:
                        return
                    next_index[0] += 1
                t0 = time.perf_counter()
                r = c.post("/v1/plans", json=requests[i % len(requests)])
                elapsed = time.perf_counter() - t0
                with lock:
                    statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
                    if r.status_code == 200:
                        latencies.append(elapsed)
                    elif r.status_code == 503 and "retry-after" not in r.headers:
                        retry_after_missing[0] += 1
                if r.status_code == 503:
                    # A polite client honours Retry-After; a short pause keeps the bench quick.
                    time.sleep(0.05)

    t0 = time.perf_counter()
    threads = [threading.Thread(target=client) for _ in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    ok = statuses.get(200, 0)
    return {
        "clients": clients, "requests": total, "ok": ok, "rejected": statuses.get(503, 0),
        "other": {s: n for s, n in statuses.items() if s not in (200, 503)},
        "p50": statistics.median(latencies) if latencies else float("nan"),
        "p95": float(np.percentile(latencies, 95)) if latencies else float("nan"),
        "rate": ok / wall, "wall": wall, "retry_after_missing": retry_after_missing[0],
    }


def batch_rounds(url: str, requests: list[dict], rounds: int) -> dict[str, list[float]]:
    """Wall times (s) of BATCH_SIZE plans as one batch, as single calls from one client and
    from 4 clients, alternating, ``rounds`` times each; raises on any status but 200."""
    plans = [requests[i % len(requests)] for i in range(BATCH_SIZE)]
    walls: dict[str, list[float]] = {"batch": [], "single, 1 client": [],
                                     "single, 4 clients": []}
    with httpx.Client(base_url=url, timeout=600) as c:
        for _ in range(rounds):
            t0 = time.perf_counter()
            r = c.post("/v1/plans/batch", json={"plans": plans})
            wall = time.perf_counter() - t0
            statuses = {x["status"] for x in r.json()["results"]} if r.status_code == 200 else {}
            if r.status_code != 200 or statuses != {200}:
                raise RuntimeError(f"batch answered {r.status_code} {statuses}: {r.text[:300]}")
            walls["batch"].append(wall)
            for clients in (1, 4):
                row = run_level(url, plans, clients, BATCH_SIZE)
                if row["ok"] != BATCH_SIZE:
                    raise RuntimeError(f"single calls: {row['ok']} of {BATCH_SIZE} were 200")
                walls[f"single, {clients} client{'s' if clients > 1 else ''}"].append(
                    row["wall"])
    return walls


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench service", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--requests", type=int, default=40,
                        help="requests per client level, at least 10 per client (default 40)")
    parser.add_argument("--workers", type=int, default=None,
                        help="TRACKPLAN_WORKERS for the server (default: its own default)")
    parser.add_argument("--scenario", default=None,
                        help="post this scenario file's request instead of the depot plans")
    parser.add_argument("--alpha-max", type=float, default=None,
                        help="with --scenario: the robot's alpha_max (rad/s^2)")
    parser.add_argument("--batch-rounds", type=int, default=5,
                        help="rounds of the batch measurement (default 5; 0 skips it)")
    args = parser.parse_args(argv)
    if args.scenario is not None:
        return scenario_main(args)
    if not (DEPOT / "depot.yaml").is_file():
        print(f"bench service: the depot map is missing ({DEPOT})", file=sys.stderr)
        return 2
    grid = OccupancyGrid.from_ros_yaml(DEPOT / "depot.yaml")
    pairs = route_points(grid, ROBOT["radius"])
    env = {} if args.workers is None else {"TRACKPLAN_WORKERS": str(args.workers)}
    with tempfile.TemporaryDirectory(prefix="trackplan-bench-") as tmp:
        proc, url = start_server(Path(tmp), env)
        try:
            with httpx.Client(base_url=url, timeout=120) as c:
                r = c.post("/v1/maps", files={
                    "yaml": ("depot.yaml", (DEPOT / "depot.yaml").read_bytes()),
                    "image": ("depot.pgm", (DEPOT / "depot.pgm").read_bytes())})
                r.raise_for_status()
                map_id = r.json()["map_id"]
                requests = [{"map": {"map_id": map_id}, "start": {"x": s[0], "y": s[1]},
                             "goal": {"x": g[0], "y": g[1]}, "robot": ROBOT,
                             "options": {"timing": "nlp"}} for s, g in pairs]
                # Warm-up: every worker builds its solvers and caches the depot's costmap.
                warm = run_level(url, requests, 2, 4 * len(requests))
                if warm["other"]:
                    print(f"bench service: warm-up failed with {warm['other']}", file=sys.stderr)
                    return 1
            rows = [run_level(url, requests, n, max(args.requests, 10 * n)) for n in LEVELS]
            walls = batch_rounds(url, requests, args.batch_rounds) if args.batch_rounds else {}
        finally:
            stop_server(proc)
    print(f"POST /v1/plans on the nav2 depot by map_id ({grid.shape[1]} x {grid.shape[0]} "
          f"cells), {os.cpu_count()} cores, server workers = "
          f"{args.workers or 'default (core count)'}\n")
    status = print_rows(rows)
    if walls:
        print_batch(walls, args.batch_rounds)
    return status


def scenario_main(args: argparse.Namespace) -> int:
    """The levels with one scenario file's request (its map inline), alpha_max replaced."""
    import json

    path = SCENARIOS / f"{args.scenario}.json"
    if not path.is_file():
        print(f"bench service: no scenario file {path}", file=sys.stderr)
        return 2
    body = json.loads(path.read_text())
    if args.alpha_max is not None:
        body["robot"]["alpha_max"] = args.alpha_max
    env = {} if args.workers is None else {"TRACKPLAN_WORKERS": str(args.workers)}
    with tempfile.TemporaryDirectory(prefix="trackplan-bench-") as tmp:
        proc, url = start_server(Path(tmp), env)
        try:
            warm = run_level(url, [body], 2, 8)
            if warm["other"]:
                print(f"bench service: warm-up failed with {warm['other']}", file=sys.stderr)
                return 1
            rows = [run_level(url, [body], n, max(args.requests, 10 * n)) for n in LEVELS]
        finally:
            stop_server(proc)
    print(f"POST /v1/plans with {path.name} as a client sends it (map inline), robot.alpha_max "
          f"= {body['robot'].get('alpha_max')}, {os.cpu_count()} cores, server workers = "
          f"{args.workers or 'default (core count)'}\n")
    return print_rows(rows)


def print_rows(rows: list[dict]) -> int:
    """Print the levels' table; 1 if any status other than 200 / 503 (or a 503 without
    Retry-After) came back."""
    print("| clients | requests | 200 | 503 | other | p50 (ms) | p95 (ms) | plans/s |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    bad = 0
    for row in rows:
        other = sum(row["other"].values())
        bad += other + row["retry_after_missing"]
        print(f"| {row['clients']} | {row['requests']} | {row['ok']} | {row['rejected']} | "
              f"{other} | {row['p50'] * 1000:.0f} | {row['p95'] * 1000:.0f} | "
              f"{row['rate']:.1f} |")
    if bad:
        print(f"\nunexpected statuses: {[r['other'] for r in rows]}", file=sys.stderr)
    return 1 if bad else 0


def print_batch(walls: dict[str, list[float]], rounds: int) -> None:
    """Print the batch table: wall times (s) per form against 32 single calls, 1 client."""
    print(f"\n{BATCH_SIZE} plans (the same requests), median of {rounds} "
          "rounds; the last column: against 32 single calls from one client\n")
    print("| form | median wall (s) | plans/s | vs single, 1 client |")
    print("|---|---:|---:|---:|")
    base = statistics.median(walls["single, 1 client"])
    for form, times in walls.items():
        wall = statistics.median(times)
        label = ("one POST /v1/plans/batch" if form == "batch"
                 else f"{BATCH_SIZE} POST /v1/plans, {form[8:]}")
        print(f"| {label} | {wall:.2f} | {BATCH_SIZE / wall:.1f} | {base / wall:.2f}x |")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main(sys.argv[1:]))
