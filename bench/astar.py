"""``python -m bench astar``: the compiled A* beside a textbook heapq A*.

Cases: synthetic square maps of random rectangles searched corner to corner (1000x1000 with
300 rectangles; 2000x2000 with 1200 of the same sizes), and each ROS map in
``../shared/data/rosmaps`` inflated by a 0.3 m robot radius, between two far-apart free cells
of its largest free region, plain and with the inflation cost band. Times are medians of
``--runs`` runs after one warm-up (so numba's compile or cache load is not timed), wall clock
and this thread's CPU time (the machine is shared); the baseline runs in the same process,
fewer times (pure Python has no warm-up to skip). bytes/cell is the peak of the numpy memory
the search allocates (tracemalloc) over the number of cells. Both searches must agree on the
cost (the length without a cost band).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from bench.baseline import astar_heapq
from trackplan.planner.search import astar

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
RADIUS = 0.3


@dataclass(frozen=True)
class Case:
    name: str
    occupied: np.ndarray
    start: tuple[int, int]
    goal: tuple[int, int]
    cost: np.ndarray | None = None


def rectangles_map(side: int, count: int, seed: int) -> Case:
    """A side x side map of ``count`` random axis-aligned rectangles (sides 5..59 cells),
    corner to corner. Seeds are tried in turn from ``seed`` until the corners connect."""
    for attempt in range(seed, seed + 1000):
        rng = np.random.default_rng(attempt)
        occ = np.zeros((side, side), dtype=bool)
        r0 = rng.integers(0, side, count)
        c0 = rng.integers(0, side, count)
        hs = rng.integers(5, 60, count)
        ws = rng.integers(5, 60, count)
        for r, c, h, w in zip(r0, c0, hs, ws, strict=True):
            occ[r:r + h, c:c + w] = True
        occ[:3, :3] = False
        occ[-3:, -3:] = False
        # Without corner cutting, 8-connected reachability is 4-connected reachability.
        labels, _ = ndimage.label(~occ)
        if labels[0, 0] == labels[-1, -1]:
            return Case(f"rectangles {side}x{side} ({count}, seed {attempt})", occ,
                        (0, 0), (side - 1, side - 1))
    raise RuntimeError("no connected rectangle map found")


def far_apart(free: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]]:
    """Two cells of the largest 4-connected free region, at opposite ends of whichever
    diagonal spans it farther."""
    labels, n = ndimage.label(free)
    if n == 0:
        raise RuntimeError("map has no free cell")
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    cells = np.argwhere(labels == np.argmax(sizes))
    best = None
    for key in (cells[:, 0] + cells[:, 1], cells[:, 0] - cells[:, 1]):
        a, b = cells[np.argmin(key)], cells[np.argmax(key)]
        d = float(np.hypot(*(a - b)))
        if best is None or d > best[0]:
            best = (d, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])))
    return best[1], best[2]


def ros_cases() -> list[Case]:
    from trackplan.planner.costmap import inflate_grid
    from trackplan.planner.maps import OccupancyGrid

    cases = []
    for yaml in sorted((SHARED / "rosmaps").glob("*/*.yaml")):
        grid = OccupancyGrid.from_ros_yaml(yaml)
        costmap = inflate_grid(grid, RADIUS)
        start, goal = far_apart(~costmap.lethal)
        name = f"{yaml.parent.name} r={RADIUS} m"
        cases.append(Case(name, costmap.lethal, start, goal))
        cases.append(Case(f"{name} + cost band", costmap.lethal, start, goal, costmap.cost))
    return cases


def median_ms(fn: Callable[[], object], runs: int) -> tuple[float, float]:
    """Median wall and CPU (this thread's) milliseconds of ``runs`` calls. The CPU time
    leaves out the time other processes held the machine's cores."""
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu)


def peak_bytes_per_cell(case: Case) -> float:
    tracemalloc.start()
    try:
        astar(case.occupied, case.start, case.goal, cost=case.cost)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / case.occupied.size


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench astar", description=__doc__)
    parser.add_argument("--runs", type=int, default=7, help="timed runs of the compiled A*")
    parser.add_argument("--baseline-runs", type=int, default=3,
                        help="timed runs of the heapq baseline below 1.5 M cells (1 above)")
    parser.add_argument("--no-baseline", action="store_true", help="skip the heapq baseline")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    cases = [rectangles_map(1000, 300, args.seed), rectangles_map(2000, 1200, args.seed)]
    if (SHARED / "rosmaps").is_dir():
        cases += ros_cases()
    else:
        print(f"<!-- {SHARED / 'rosmaps'} absent: ROS maps skipped -->")

    print("| map | cells | start -> goal (row, col) | length (cells) | median ms | cpu ms "
          "| expansions | bytes/cell | baseline ms | baseline expansions | speed-up |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    status = 0
    for case in cases:
        res = astar(case.occupied, case.start, case.goal, cost=case.cost)  # warm-up
        ms, cpu = median_ms(lambda c=case: astar(c.occupied, c.start, c.goal, cost=c.cost),
                            args.runs)
        per_cell = peak_bytes_per_cell(case)
        base_ms, base_exp, speedup = "-", "-", "-"
        if not args.no_baseline:
            # Pure Python has no warm-up to skip, so every baseline run is timed.
            runs = args.baseline_runs if case.occupied.size < 1_500_000 else 1
            out = []
            b, _ = median_ms(lambda c=case, out=out: out.append(
                astar_heapq(c.occupied, c.start, c.goal, c.cost)), max(1, runs))
            _, cost, expansions = out[0]
            if abs(cost - res.cost) > 1e-6 * max(1.0, res.cost):
                print(f"<!-- {case.name}: baseline cost {cost} != {res.cost} -->")
                status = 1
            base_exp = f"{expansions:,}"
            base_ms, speedup = f"{b:.0f}", f"{b / ms:.0f}x"
        print(f"| {case.name} | {case.occupied.size:,} | {case.start} -> {case.goal} "
              f"| {res.length:.2f} | {ms:.1f} | {cpu:.1f} | {res.expansions:,} | {per_cell:.1f} "
              f"| {base_ms} | {base_exp} | {speedup} |", flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
