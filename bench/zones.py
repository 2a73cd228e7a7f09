"""``python -m bench zones``: what a zone set costs a plan.

The case: the scenario plan requests of ``../shared/data/scenarios`` (``--scenarios``, default
the nav2 depot and the AWS small warehouse), each planned without zones and with a zone set
of one zone of each planned type (BLOCKED, SPEED_LIMIT, PENALTY, PRIORITY, DIRECTED SOFT,
BIDIRECTED RESTRICTED), squares of 1 m placed along the plain plan's route (so every one of
them matters) plus ``--extra`` PENALTY squares spread over the map (the raster's and the cost
array's scaling). Rows, medians of ``--runs`` runs after one warm-up:

- the costmap (inflation, plus with zones the BLOCKED raster before it and the search layers
  after it), built uncached;
- the whole plan (``planner.plan`` on a costmap built for it, the build included).

Skips, saying so, when the shared data is absent.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.timer import median_ms
from trackplan.app import schemas
from trackplan.planner import pipeline, plan, zones

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"



def square(cx: float, cy: float, half: float = 0.5) -> list[dict]:
    return [{"x": cx - half, "y": cy - half}, {"x": cx + half, "y": cy - half},
            {"x": cx + half, "y": cy + half}, {"x": cx - half, "y": cy + half}]


def zone_set(problem, route: np.ndarray, extra: int) -> zones.ZoneSet:
    """One zone of each planned type along ``route`` (away from its ends), ``extra``
    PENALTY squares on a lattice over the map."""
    kinds = [("BLOCKED", {}), ("SPEED_LIMIT", {"maximumSpeed": 0.3}),
             ("PENALTY", {"penaltyFactor": 0.5}), ("PRIORITY", {"priorityFactor": 0.5}),
             ("DIRECTED", {"direction": 0.0, "directedLimitation": "SOFT"}),
             ("BIDIRECTED", {"direction": 0.0, "bidirectedLimitation": "RESTRICTED"})]
    out = []
    at = np.linspace(0.2, 0.8, len(kinds))
    for (kind, fields), f in zip(kinds, at, strict=True):
        x, y = route[int(f * (len(route) - 1))]
        half = 0.3 if kind == "BLOCKED" else 0.5
        out.append({"zoneId": kind.lower(), "zoneType": kind, "vertices": square(x, y, half),
                    **fields})
    grid = problem.grid
    w, h = grid.size
    side = max(1, int(np.ceil(np.sqrt(extra))))
    for i in range(extra):
        cx = grid.origin[0] + (i % side + 0.5) * w / side
        cy = grid.origin[1] + (i // side + 0.5) * h / side
        out.append({"zoneId": f"lattice-{i}", "zoneType": "PENALTY", "penaltyFactor": 0.1,
                    "vertices": square(cx, cy, 0.2)})
    return zones.parse_zone_set({"mapId": "bench", "zoneSetId": "bench", "zones": out})


def run(name: str, runs: int, extra: int) -> list[str]:
    body = json.loads((SHARED / "scenarios" / f"{name}.json").read_text())
    problem = schemas.to_problem(schemas.PlanRequest.model_validate(body))
    plain = plan(problem)
    zs = zone_set(problem, np.column_stack([plain.trajectory.x, plain.trajectory.y]), extra)
    zoned_problem = replace(problem, zones=zs)
    rows = []
    for label, prob in (("without zones", problem), (f"{len(zs.zones)} zones", zoned_problem)):
        cm = median_ms(lambda p=prob: pipeline.build_costmap(p.grid, p.robot, p.options,
                                                             p.zones), runs, warm_up=True)

        def planned(p=prob):
            cmap = pipeline.build_costmap(p.grid, p.robot, p.options, p.zones)
            return plan(p, costmap=cmap)

        total = median_ms(planned, runs, warm_up=True)
        rows.append(f"| {name} | {label} | {cm:.0f} | {total:.0f} |")
    return rows


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench zones")
    parser.add_argument("--scenarios", nargs="+", default=["nav2_depot", "aws_small_warehouse"])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--extra", type=int, default=100)
    args = parser.parse_args(argv)
    if not (SHARED / "scenarios").is_dir():
        print(f"bench zones: skipped, {SHARED} is absent", file=sys.stderr)
        return 0
    print("| scenario | zone set | costmap ms | plan ms |")
    print("|---|---|---|---|")
    for name in args.scenarios:
        for row in run(name, args.runs, args.extra):
            print(row, flush=True)
    return 0
