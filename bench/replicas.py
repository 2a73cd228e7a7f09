"""``python -m bench replicas``: what scaling out by replicas costs, on one machine.

On 2 cores more replicas cannot add throughput; this shows the overhead instead. Two layouts
with the same number of worker processes serve the same load, started side by side and
measured in alternating rounds of the same run:

- baseline: one ``trackplan serve`` with ``TRACKPLAN_WORKERS=2``, clients connect to it directly;
- replicas: two ``trackplan serve`` with ``TRACKPLAN_WORKERS=1`` each, behind an nginx running
  deploy/nginx.conf's settings (bench/cluster.py renders it for loopback).

All three servers share one store: a PostgreSQL server started for the run (tests/pgserver.py,
the tests' own; as deploy/k8s and ``docker compose --profile postgres`` run it), or with
``--sqlite`` (or where PostgreSQL cannot start here) one SQLite file. The load is the depot scenario
(``../shared/data/scenarios/nav2_depot.json``: its map uploaded once, then its plan request by
``map_id``) from 8 clients (threads, one keep-alive connection each, as ``bench service``).
Every server's queue limit is 16, so no layout sheds load (a 503 is counted and reported).

Reported: plans/s of each layout in each round, their medians, and the ratio replicas /
baseline (target >= 90 %).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

import httpx

from bench.cluster import Nginx, nginx_bin, start_replicas
from bench.service import run_level
from tests import pgserver

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO.parent / "shared" / "data" / "scenarios" / "nav2_depot.json"
CLIENTS = 8
TARGET = 0.90


def _upload_and_request(url: str, scenario: dict) -> dict:
    """Store the scenario's map through ``url``; the scenario's request by ``map_id``."""
    with httpx.Client(base_url=url, timeout=120) as c:
        r = c.post("/v1/maps", json=scenario["map"])
        r.raise_for_status()
        return {**scenario, "map": {"map_id": r.json()["map_id"]}}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench replicas", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5, help="rounds per layout (default 5)")
    parser.add_argument("--requests", type=int, default=80,
                        help="plans per round, at least 2 per client (default 80)")
    parser.add_argument("--sqlite", action="store_true",
                        help="share one SQLite file instead of a PostgreSQL server")
    args = parser.parse_args(argv)
    if not SCENARIO.is_file():
        print(f"bench replicas: the depot scenario is missing ({SCENARIO})", file=sys.stderr)
        return 2
    if nginx_bin() is None:
        print("bench replicas: nginx is not installed", file=sys.stderr)
        return 2
    scenario = json.loads(SCENARIO.read_text())
    requests = max(args.requests, 2 * CLIENTS)
    with tempfile.TemporaryDirectory(prefix="trackplan-bench-replicas-") as tmp, \
            contextlib.ExitStack() as stack:
        folder = Path(tmp)
        db, store = str(folder / "bench.db"), "one SQLite file (--sqlite)"
        if not args.sqlite:
            try:
                pg = pgserver.start()
            except pgserver.Unavailable as exc:
                store = f"one SQLite file (no PostgreSQL: {exc})"
            else:
                stack.callback(pg.stop)
                db, store = pg.database(), f"PostgreSQL {pg.bindir.parent.name}"
        base = {"TRACKPLAN_DB": db, "TRACKPLAN_QUEUE_LIMIT": "16",
                "TRACKPLAN_LOG_LEVEL": "WARNING"}
        servers = start_replicas(folder, [{**base, "TRACKPLAN_WORKERS": "2"},
                                          {**base, "TRACKPLAN_WORKERS": "1"},
                                          {**base, "TRACKPLAN_WORKERS": "1"}])
        for s in servers:
            stack.callback(s.stop)
        single, pair = servers[0], servers[1:]
        nginx = Nginx(folder, [r.address for r in pair]).start()
        stack.callback(nginx.stop)
        layouts = {"baseline": single.url, "replicas": nginx.url}
        request = _upload_and_request(single.url, scenario)
        # Warm-up: every worker builds its solvers and caches the depot's costmap.
        for url in layouts.values():
            warm = run_level(url, [request], 4, 8 * CLIENTS // 2)
            if warm["other"] or warm["ok"] == 0:
                print(f"bench replicas: warm-up failed: {warm}", file=sys.stderr)
                return 1
        rows: dict[str, list[dict]] = {name: [] for name in layouts}
        for _ in range(args.rounds):
            for name, url in layouts.items():
                rows[name].append(run_level(url, [request], CLIENTS, requests))
    rates = {name: [r["rate"] for r in level] for name, level in rows.items()}
    medians = {name: statistics.median(v) for name, v in rates.items()}
    p50 = {name: statistics.median(r["p50"] for r in level) for name, level in rows.items()}
    ratio = medians["replicas"] / medians["baseline"]
    print(f"POST /v1/plans, the depot scenario by map_id, {CLIENTS} clients, "
          f"{requests} plans per round, {args.rounds} rounds per layout (alternating), "
          f"{os.cpu_count()} cores, store: {store}\n")
    print("| layout | plans/s per round | median plans/s | median p50 (ms) | 503 | other |")
    print("|---|---|---:|---:|---:|---:|")
    for name, label in (("baseline", "1 replica x 2 workers, direct"),
                        ("replicas", "2 replicas x 1 worker, nginx")):
        rejected = sum(r["rejected"] for r in rows[name])
        other = sum(sum(r["other"].values()) for r in rows[name])
        print(f"| {label} | {', '.join(f'{x:.1f}' for x in rates[name])} | "
              f"{medians[name]:.1f} | {p50[name] * 1000:.0f} | {rejected} | {other} |")
    print(f"\nreplicas / baseline = {ratio:.1%} (target >= {TARGET:.0%})")
    bad = sum(sum(r["other"].values()) for level in rows.values() for r in level)
    if bad:
        print(f"unexpected statuses: {[r['other'] for lv in rows.values() for r in lv]}",
              file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main(sys.argv[1:]))
