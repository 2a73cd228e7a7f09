"""``python -m bench quality``: how close plans come to the time no robot can beat.

For each plan request in ``../shared/data/scenarios/`` (rest to rest as the files say) and for
seeded random routes on the ROS maps, the plan's duration is set against the lower bound of
:mod:`bench.lower_bound`: the taut string through start, passed key points and goal (shortest
16-neighbour route at the robot's clearance, then line-of-sight shortcutting), driven
bang-coast-bang at v_max and a_max with the plan's own boundary speeds. Also reported: the
total turning of the plan (sum of |heading change| between samples, the integral of |kappa| ds)
against the taut polyline's, and the mean speed. Targets (rest to rest): duration / bound at
most 1.2 on synthetic_warehouse and nav2_depot, 1.3 on nav2_warehouse, 1.8 on
aws_small_warehouse; turning at most 1.5 x the taut string's + 0.5 rad per key point; median
at most 1.3 over the random routes.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from bench.lower_bound import bang_coast_bang, taut_route
from trackplan.app import schemas, service
from trackplan.planner import PlanOptions, Point, Pose, Problem, RobotLimits, plan
from trackplan.planner.errors import TrackplanError
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.pipeline import inflated_costmap

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SCENARIOS = ("synthetic_warehouse", "nav2_depot", "aws_small_warehouse", "nav2_warehouse")
TARGETS = {"synthetic_warehouse": 1.2, "nav2_depot": 1.2, "aws_small_warehouse": 1.8,
           "nav2_warehouse": 1.3}
ROS_MAPS = ("nav2_depot", "nav2_warehouse", "aws_small_warehouse_002")
RANDOM_ROBOT = RobotLimits(radius=0.3, v_min=0.1, v_max=1.0, omega_max=1.0, a_max=0.5)
RANDOM_OPTIONS = PlanOptions(start_speed=0.0, end_speed=0.0)
MIN_LEG = 4.0  # m: random route points at least this far apart (straight line)


@dataclass(frozen=True)
class Quality:
    """One plan against its bound: durations s, turning rad, speed m/s."""

    name: str
    length: float
    duration: float
    bound: float
    turning: float
    taut_turning: float
    key_points: int
    mean_speed: float

    @property
    def ratio(self) -> float:
        return self.duration / self.bound

    @property
    def turning_budget(self) -> float:
        """rad: the target's allowance, 1.5 x the taut string's + 0.5 per key point."""
        return 1.5 * self.taut_turning + 0.5 * self.key_points


def measure(name: str, problem: Problem, result) -> Quality:
    """The plan ``result`` of ``problem`` against the taut-string bound."""
    grid, traj = problem.grid, result.trajectory
    lethal = inflated_costmap(problem).lethal
    passed = [k for k in result.key_points if k.status == "passed"]
    xy = [(problem.start.x, problem.start.y), *[(k.x, k.y) for k in passed],
          (problem.goal.x, problem.goal.y)]
    cells = [tuple(int(v) for v in c) for c in grid.world_to_cell(np.array(xy))]
    taut = taut_route(lethal, cells, grid.resolution, grid.origin[:2])
    bound = bang_coast_bang(taut.length, problem.robot.v_max, problem.robot.a_max,
                            float(abs(traj.v[0])), float(abs(traj.v[-1])))
    turning = float(np.sum(np.abs(np.diff(traj.theta))))
    return Quality(name=name, length=float(traj.length), duration=float(traj.duration),
                   bound=bound, turning=turning, taut_turning=taut.turning,
                   key_points=len(passed), mean_speed=float(traj.length / traj.duration))


def scenario_quality(name: str) -> Quality:
    """Plan ``../shared/data/scenarios/<name>.json`` as a client would and measure it."""
    body = json.loads((SHARED / "scenarios" / f"{name}.json").read_text())
    request = schemas.PlanRequest.model_validate(body)
    problem, result = service.plan_request(request)
    return measure(name, problem, result)


def random_problems(count: int, seed: int) -> list[tuple[str, Problem]]:
    """``count`` seeded start / key point / goal routes spread over the three ROS maps, each
    point a non-lethal cell of the map's largest free region, legs >= MIN_LEG apart."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, Problem]] = []
    for i in range(count):
        map_name = ROS_MAPS[i % len(ROS_MAPS)]
        grid = OccupancyGrid.from_ros_yaml(next((SHARED / "rosmaps" / map_name).glob("*.yaml")))
        probe = Problem(grid=grid, start=Pose(0, 0), goal=Pose(1, 1), robot=RANDOM_ROBOT)
        free = ~inflated_costmap(probe).lethal
        labels, _ = ndimage.label(free)
        biggest = np.argmax(np.bincount(labels.ravel())[1:]) + 1
        rc = np.argwhere(labels == biggest)
        while True:
            pick = rc[rng.choice(len(rc), size=3, replace=False)]
            xy = grid.cell_to_world(pick)
            if all(np.hypot(*(xy[j + 1] - xy[j])) >= MIN_LEG for j in range(2)):
                break
        out.append((f"{map_name} #{i}", Problem(
            grid=grid, start=Pose(*xy[0]), goal=Pose(*xy[2]), key_points=(Point(*xy[1]),),
            robot=RANDOM_ROBOT, options=RANDOM_OPTIONS)))
    return out


def random_quality(count: int, seed: int) -> tuple[list[Quality], list[str]]:
    """Measured random routes, and the named refusals (``name: error``)."""
    measured, refused = [], []
    for name, problem in random_problems(count, seed):
        try:
            measured.append(measure(name, problem, plan(problem)))
        except TrackplanError as exc:
            refused.append(f"{name}: {type(exc).__name__}: {exc}")
    return measured, refused


def _row(q: Quality, target: float | None) -> str:
    ok = "" if target is None else (" ok" if q.ratio <= target else " MISSED")
    t_ok = "ok" if q.turning <= q.turning_budget else "MISSED"
    tgt = "" if target is None else f"{target:.1f}"
    return (f"| {q.name} | {q.length:.1f} | {q.duration:.1f} | {q.bound:.1f} | "
            f"{q.ratio:.2f}{ok} | {tgt} | {q.turning:.2f} | {q.taut_turning:.2f} | "
            f"{q.turning_budget:.2f} {t_ok} | {q.mean_speed:.2f} |")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench quality", description=__doc__)
    parser.add_argument("--random", type=int, default=24, help="random routes (0: none)")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)
    if not SHARED.is_dir():
        print(f"bench quality: {SHARED} is absent (the scenarios live there)", file=sys.stderr)
        return 2
    print("| scenario | length (m) | duration (s) | bound (s) | ratio | target | turning (rad) "
          "| taut (rad) | turning budget | mean speed (m/s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in SCENARIOS:
        print(_row(scenario_quality(name), TARGETS[name]), flush=True)
    if args.random:
        measured, refused = random_quality(args.random, args.seed)
        ratios = [q.ratio for q in measured]
        print(f"\nRandom routes (seed {args.seed}, {args.random} routes over "
              f"{', '.join(ROS_MAPS)}; one key point; radius 0.3 m, v 0.1-1.0 m/s, "
              "omega 1 rad/s, a_max 0.5, rest to rest):")
        if ratios:
            print(f"median ratio {statistics.median(ratios):.2f}, worst {max(ratios):.2f}, "
                  f"turning over budget {sum(q.turning > q.turning_budget for q in measured)}"
                  f" of {len(measured)}; refused {len(refused)}")
        for line in refused:
            print(f"- refused {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
