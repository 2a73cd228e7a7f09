"""``python -m bench scale``: what a plan costs as the key points grow to the request maximum.

The map is an empty 1000 x 1000 grid at 0.05 m (50 m x 50 m); the robot the default limits
with a 0.2 m radius (kappa_max = 0.785 / 0.1 = 7.85 1/m); default plan options (NLP timing).
Two layouts of the start, the key points and the goal, both seeded and deterministic:

- ``serpentine`` (the target case): an inspection round, points 1.4 m apart along a
  boustrophedon of rows 1.4 m apart that covers the map (33 points a row, 31 rows for 1000
  points), each jittered by up to 0.25 m across its row; the first n key points of that round,
  the point before them the start and the point after them the goal. The path grows about
  1.4 m per key point (1.4 km, 28 000 cells, for 1000).
- ``random`` (the hostile case): start, key points and goal uniform over [1, 49]^2 m, so
  every leg crosses half the map: ~26 m a key point (26 km, ~500 000 cells, for 1000), and
  at most every key point a sharp turn. Its cost is linear in the path but the path is
  long: every round re-checks most of it, and one key point is given up a round at most,
  so 1000 of them can outlast the rounds (a named CurvatureInfeasible, its cost reported).

Each run is a fresh process (so the peak resident set is that plan's own, numba's cache and
the imports included; "RSS growth" is the peak over the resident set before the plan), after
one warm-up plan in that process on the 10-key-point case (so numba's cache load and the NLP
solver's build are not timed). Times are the plan's own stage times (wall clock) and the
process's CPU time over the plan (the machine may be shared), medians over ``--runs`` runs
(each run a fresh process); the peak is the largest of the runs. ``--limit-mb`` caps each
run's address space (a run that would take the machine's memory fails instead).
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time

import numpy as np

from trackplan.planner import PlanOptions, Point, Pose, Problem, RobotLimits, plan
from trackplan.planner.errors import TrackplanError
from trackplan.planner.maps import OccupancyGrid

SIDE = 1000  # cells
RESOLUTION = 0.05  # m/cell
ROBOT = RobotLimits(radius=0.2, v_min=0.1, v_max=1.0, omega_max=0.785)
SPACING = 1.4  # m between serpentine points, and between its rows
MARGIN = 2.0  # m from the map's edge to the serpentine
JITTER = 0.25  # m, the largest sideways offset of a serpentine point
KEY_POINTS = (10, 100, 1000)
LAYOUTS = ("serpentine", "random")


def serpentine(count: int, seed: int = 0) -> np.ndarray:
    """(count, 2) world m: points SPACING apart along rows SPACING apart, alternating in
    direction, jittered across their row by up to JITTER (seeded)."""
    extent = SIDE * RESOLUTION
    xs = np.arange(MARGIN, extent - MARGIN + 1e-9, SPACING)
    rows = int(np.ceil(count / xs.size))
    ys = MARGIN + SPACING * np.arange(rows)
    if ys[-1] > extent - MARGIN:
        raise ValueError(f"{count} points do not fit a serpentine on the map")
    pts = [np.column_stack((xs if r % 2 == 0 else xs[::-1], np.full(xs.size, y)))
           for r, y in enumerate(ys)]
    out = np.vstack(pts)[:count]
    rng = np.random.default_rng(seed)
    out[:, 1] += rng.uniform(-JITTER, JITTER, count)
    return out


def route(layout: str, n_kp: int, seed: int = 0) -> np.ndarray:
    """(n_kp + 2, 2) world m: the start, the key points and the goal of a layout."""
    if layout == "serpentine":
        return serpentine(n_kp + 2, seed)
    if layout == "random":
        rng = np.random.default_rng(seed)
        extent = SIDE * RESOLUTION
        return rng.uniform(1.0, extent - 1.0, (n_kp + 2, 2))
    raise ValueError(f"unknown layout {layout!r} (have: {', '.join(LAYOUTS)})")


def problem(layout: str, n_kp: int, seed: int = 0) -> Problem:
    """The plan request of ``n_kp`` key points on the empty map (module docstring)."""
    grid = OccupancyGrid(occupied=np.zeros((SIDE, SIDE), dtype=bool), resolution=RESOLUTION)
    pts = route(layout, n_kp, seed)
    return Problem(grid=grid, start=Pose(*pts[0]), goal=Pose(*pts[-1]),
                   key_points=tuple(Point(*p) for p in pts[1:-1]), robot=ROBOT,
                   options=PlanOptions())


def _rss_mb() -> float:
    """This process's resident set now, MB (Linux)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def measure(layout: str, n_kp: int) -> dict[str, object]:
    """One plan in this process after a warm-up: stage times (s), peak RSS (MB), outcome."""
    plan(problem(layout, 10))
    request = problem(layout, n_kp)
    before = _rss_mb()
    t0, cpu0 = time.perf_counter(), time.process_time()
    try:
        result = plan(request)
        outcome, times = "ok", dict(result.report.stage_times)
        passed = sum(k.status == "passed" for k in result.key_points)
        outcome += f", {passed}/{n_kp} passed, {result.report.length:.0f} m"
    except (MemoryError, TrackplanError) as exc:  # a named failure still has a cost
        outcome = f"{type(exc).__name__}: {str(exc)[:90]}"
        times = {"total": time.perf_counter() - t0}
    times["cpu"] = time.process_time() - cpu0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"times": times, "peak_mb": peak, "growth_mb": peak - before, "outcome": outcome}


def _run_child(layout: str, n_kp: int, limit_mb: int) -> dict:
    cmd = [sys.executable, "-m", "bench", "scale", "--one", layout, str(n_kp)]
    preexec = None
    if limit_mb:
        limit = limit_mb * 2**20

        def preexec() -> None:
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    out = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=preexec)
    if out.returncode != 0:
        tail = (out.stderr.strip().splitlines() or ["?"])[-1]
        return {"times": {}, "peak_mb": float("nan"), "growth_mb": float("nan"),
                "outcome": f"failed: {tail[:120]}"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(layouts: tuple[str, ...], sizes: tuple[int, ...], runs: int, limit_mb: int) -> str:
    """The markdown table: per layout and key-point count, median smoothing and total time,
    the largest peak RSS and its growth over the runs."""
    lines = [
        f"Empty {SIDE} x {SIDE} map at {RESOLUTION} m; median of {runs} runs, each a fresh "
        f"process after a warm-up plan" + (f"; address space limit {limit_mb} MB" if limit_mb
                                           else ""),
        "",
        "| layout | key points | smoothing (s) | search (s) | timing (s) | total (s) | "
        "total CPU (s) | peak RSS (MB) | RSS growth (MB) | outcome |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for layout in layouts:
        for n in sizes:
            res = [_run_child(layout, n, limit_mb) for _ in range(runs)]

            def med(stage: str, res: list[dict] = res) -> str:
                vals = [r["times"][stage] for r in res if stage in r["times"]]
                return f"{statistics.median(vals):.2f}" if vals else "-"

            peak = max(r["peak_mb"] for r in res)
            growth = max(r["growth_mb"] for r in res)
            lines.append(f"| {layout} | {n} | {med('smoothing')} | {med('search')} | "
                         f"{med('timing')} | {med('total')} | {med('cpu')} | {peak:.0f} | "
                         f"{growth:.0f} | {res[-1]['outcome']} |")
            print(lines[-1], file=sys.stderr, flush=True)
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench scale", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3, help="runs (fresh processes) per case")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(KEY_POINTS),
                        help="numbers of key points")
    parser.add_argument("--layouts", nargs="+", choices=LAYOUTS, default=["serpentine"])
    parser.add_argument("--limit-mb", type=int, default=0,
                        help="address-space limit of each run, MB (0: none)")
    parser.add_argument("--one", nargs=2, metavar=("LAYOUT", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(measure(args.one[0], int(args.one[1]))))
        return 0
    print(table(tuple(args.layouts), tuple(args.sizes), args.runs, args.limit_mb))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
