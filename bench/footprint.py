"""``python -m bench footprint``: what a polygon footprint costs beside the circle.

The case: the AWS small-warehouse plan request of ``../shared/data/scenarios``, planned whole
(``service.plan_request``: search, smoothing, timing, samples) twice: with
``robot.footprint`` a 1.2 x 0.8 m rectangle, and with ``robot.radius`` the rectangle's
inscribed radius (0.4 m, the disc the search runs on when a footprint is given). The ratio of
their medians is the issue's target (<= 1.30). One change to the scenario: its start
(-5.39, -2.01) is 0.59 m from a shelf face, where a 1.2 m long robot fits only facing along the
shelf (+-y) while the route leaves facing east, so the rectangle is refused there
(path-collision at t = 0, rightly); both plans start 0.3 m further east (START_SHIFT), where
the rectangle fits facing its route.

Then the parts, on the circle's trajectory resampled to 2000 poses evenly in time:

- the polygon check (``planner.footprint.colliding_poses``, exact, every pose tested, no early
  exit) against the map's blocked cells;
- the circle check of the inscribed radius: the costmap's exact clearance at the poses
  (``Costmap.clearance_at``) compared with the radius; the costmap itself is built by the plan
  anyway, so it is not counted (its build time is a row of its own);
- the whole trajectory's motion check (``check_trajectory``, every sample interval cut by the
  spacing rule, default tolerance a quarter cell), which is what a plan with a footprint adds,
  timed on the map (it stops at the first hit) and on a clear map of the same size (every
  step tested: the cost of a plan that passes);
- building the blocked-cell table (``BlockedGrid``), once per map.

Medians of ``--runs`` runs after one warm-up (numba compile or cache load not timed); the
two whole plans are timed ``--plan-runs`` times each, alternating, after a warm-up of each
(the costmap, shared by both since the disc is the same, and the NLP solver cached); the
ratio is given of the medians and as the median of the back-to-back pairs' ratios (on a
shared machine the load drifts between runs). Exits 1 when both are over the target. Skips,
saying so, when the shared data is absent.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bench.timer import median_ms
from trackplan.app import schemas, service
from trackplan.planner.footprint import (
    BlockedGrid,
    check_trajectory,
    colliding_poses,
    motion_steps,
    rectangle_footprint,
)
from trackplan.planner.pipeline import build_costmap, inflated_costmap

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SCENARIO = SHARED / "scenarios" / "aws_small_warehouse.json"
LENGTH, WIDTH = 1.2, 0.8  # m
POSES = 2000
TARGET = 1.30  # the rectangle's whole plan may take at most 1.3 times the circle's
START_SHIFT = 0.3  # m east of the scenario's start (see the module docstring)



def resample(traj, count: int) -> np.ndarray:
    """(count, 3) poses evenly in time along a trajectory (x, y, theta interpolated)."""
    t = np.linspace(traj.t[0], traj.t[-1], count)
    return np.column_stack([np.interp(t, traj.t, traj.x), np.interp(t, traj.t, traj.y),
                            np.interp(t, traj.t, traj.theta)])


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench footprint", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=15, help="timed runs per check")
    parser.add_argument("--plan-runs", type=int, default=11,
                        help="timed runs of each whole plan")
    args = parser.parse_args(argv)
    if not SCENARIO.is_file():
        print(f"<!-- bench footprint skipped: {SCENARIO} is absent -->")
        return 0

    fp = rectangle_footprint(LENGTH, WIDTH)
    body = json.loads(SCENARIO.read_text())
    body["start"]["x"] += START_SHIFT
    body["robot"].pop("radius", None)
    disc_body = copy.deepcopy(body)
    disc_body["robot"]["radius"] = fp.inscribed_radius
    rect_body = copy.deepcopy(body)
    rect_body["robot"]["footprint"] = fp.vertices.tolist()
    request = schemas.PlanRequest.model_validate(disc_body)
    rect_request = schemas.PlanRequest.model_validate(rect_body)
    problem, result = service.plan_request(request)  # warm-up (compiles, solver cache)
    _, rect_result = service.plan_request(rect_request)
    disc_times: list[float] = []
    rect_times: list[float] = []
    stage_ms: list[float] = []
    for _ in range(args.plan_runs):
        disc_times.append(median_ms(lambda: service.plan_request(request), 1))
        t0 = time.perf_counter()
        _, rect_result = service.plan_request(rect_request)
        rect_times.append(1e3 * (time.perf_counter() - t0))
        stage_ms.append(1e3 * rect_result.report.stage_times["footprint"])
    plan_ms = statistics.median(disc_times)
    rect_ms = statistics.median(rect_times)
    paired = statistics.median(r / d for r, d in zip(rect_times, disc_times, strict=True))
    traj = result.trajectory
    grid = problem.grid
    costmap = inflated_costmap(problem)
    blocked = BlockedGrid.from_occupancy(grid, unknown_is_free=problem.options.unknown_is_free)
    poses = resample(traj, POSES)
    samples = np.column_stack([traj.x, traj.y, traj.theta])
    r_in = fp.inscribed_radius

    def circle() -> np.ndarray:
        return costmap.clearance_at(poses[:, :2]) < r_in

    def polygon() -> np.ndarray:
        return colliding_poses(fp, poses, blocked)

    def motion() -> int:
        return check_trajectory(fp, samples, blocked)

    # the same work on a clear map of the same size: every step tested (a plan whose motion
    # collides stops at the first hit, which is cheaper)
    clear = BlockedGrid.build(np.zeros_like(blocked.blocked), grid.resolution, grid.origin)

    def motion_full() -> int:
        return check_trajectory(fp, samples, clear)

    def table() -> BlockedGrid:
        return BlockedGrid.from_occupancy(grid, unknown_is_free=problem.options.unknown_is_free)

    def fresh_costmap() -> object:
        return build_costmap(grid, problem.robot, problem.options)

    for fn in (circle, polygon, motion, motion_full):
        fn()
    circle_ms = median_ms(circle, args.runs)
    polygon_ms = median_ms(polygon, args.runs)
    motion_ms = median_ms(motion, args.runs)
    full_ms = median_ms(motion_full, args.runs)
    table_ms = median_ms(table, max(3, args.runs // 3))
    costmap_ms = median_ms(fresh_costmap, 3)
    tested = int(motion_steps(samples, fp.circumscribed_radius,
                              0.25 * grid.resolution).sum()) + 1
    hit = motion()
    circle_hits = int(circle().sum())
    polygon_hits = int(polygon().sum())
    added = table_ms + full_ms

    print(f"AWS small warehouse, {grid.rows} x {grid.cols} cells of {grid.resolution} m; the "
          f"plan as a circle of r = {r_in:g} m: {traj.length:.1f} m, {traj.duration:.1f} s, "
          f"{len(traj)} samples. Footprint {LENGTH} x {WIDTH} m (R = "
          f"{fp.circumscribed_radius:.3f} m).\n")
    print("| case | median ms | per pose us | notes |")
    print("|---|---:|---:|---|")
    print(f"| circle check, r = {r_in:g} m, {POSES} poses (clearance_at) | {circle_ms:.2f} | "
          f"{1e3 * circle_ms / POSES:.2f} | {circle_hits} poses closer than r |")
    print(f"| polygon check, {POSES} poses (exact, no early exit) | {polygon_ms:.2f} | "
          f"{1e3 * polygon_ms / POSES:.2f} | {polygon_hits} poses touch a blocked cell |")
    print(f"| polygon / circle, same poses | {polygon_ms / circle_ms:.2f} x | | |")
    print(f"| motion check of the whole trajectory, every step ({len(traj)} samples, "
          f"{tested} poses) | {full_ms:.2f} | {1e3 * full_ms / tested:.2f} | on a clear map "
          "of the same size |")
    print(f"| motion check of the whole trajectory on the map | {motion_ms:.2f} | | first "
          f"hit: {'none' if hit < 0 else f'interval {hit} of {len(traj) - 1}'} |")
    print(f"| blocked-cell table, once per map | {table_ms:.2f} | | |")
    print(f"| inflated costmap, built afresh (the plan caches it per map) | {costmap_ms:.2f} | | |")
    print(f"| footprint added to the plan (table + full motion check) | {added:.2f} | | "
          f"{100 * added / plan_ms:.1f} % of the circle's plan |")
    print(f"| the whole plan, circle r = {r_in:g} m (service.plan_request) | {plan_ms:.0f} | | "
          f"{args.plan_runs} runs, {result.trajectory.length:.2f} m |")
    print(f"| the whole plan, {LENGTH} x {WIDTH} m rectangle | {rect_ms:.0f} | | "
          f"{args.plan_runs} runs, {rect_result.trajectory.length:.2f} m, "
          f"{len(rect_result.report.warnings)} warnings |")
    print(f"| of which the footprint stage (report.stage_times.footprint) | "
          f"{statistics.median(stage_ms):.2f} | | end checks, motion check |")
    ratio = rect_ms / plan_ms
    print(f"| rectangle / circle, whole plan (ratio of the medians) | {ratio:.2f} x | | "
          f"target <= {TARGET:.2f} |")
    print(f"| rectangle / circle, median of the {args.plan_runs} back-to-back pairs | "
          f"{paired:.2f} x | | the load of a shared machine drifts less within a pair |")
    return 0 if min(ratio, paired) <= TARGET else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
