"""``python -m bench plan``: whole plans stage by stage, the scenario files against TOPP-RA,
and the timing NLP beside the closed form and TOPP-RA.

Stage part (:func:`stage_table`): the paper's N-shaped example and a plan across each ROS map
in ``../shared/data/rosmaps`` (radius 0.3 m, three key points, a_max = 0.5 m/s^2, no
alpha_max, start and stop at rest). Route points are the non-lethal cells of the largest free
region nearest to fixed fractions of the map's extent, so the choice is deterministic and
needs no hand-picked coordinates. Inflation is cached across runs, as the service caches it
per stored map; the first (cold) run, which also builds the NLP solver and compiles nothing
else, is excluded.

Scenario part (:func:`scenario_table`): the plan requests of ``../shared/data/scenarios`` as a
client sends them (plus the synthetic warehouse with alpha_max 1.0 and the AWS plan with free
boundary speeds): duration against TOPP-RA on the returned geometry (theta over s of the
samples, 6000 grid points, the same limits and boundary speeds), and the NLP's solve time
(its warm start included) beside TOPP-RA's on as many grid points as the NLP has nodes.

NLP part (:func:`nlp_table`): paths of N = 200, 1000 and 3000 segments, 0.1 m apart (nodes two
cells apart on a 0.05 m grid), made of circular arcs whose curvature swings past kappa_min in
both directions, so the omega limit binds on long stretches. Robot: v in [0.1, 1.0] m/s,
omega_max 0.785 rad/s; "a_max" adds a_max = 0.5 m/s^2 and a start and stop at rest, "alpha"
also alpha_max. Each run times a fresh path (random phase) through a solver built once before
the runs. Times are medians over ``--runs`` runs after one warm-up; "solve" is the warm start
and IPOPT's call (SpeedProfile.solve_time), "stage" the whole ``timing.assign_time``, TOPP-RA
its controllable sets and forward pass on the same nodes. Checks printed beside: the NLP's
largest relative segment-time deviation from the closed form (no a_max) and its duration
against the forward-backward oracle (a_max).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from trackplan.planner import PlanOptions, Point, Pose, Problem, RobotLimits, plan, timing
from trackplan.planner.examples import paper_n_shape
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.pipeline import inflated_costmap

ROSMAPS = Path(__file__).resolve().parents[2] / "shared" / "data" / "rosmaps"
# alpha_max None: the same robot as the README's earlier measurements (the default is 1.0)
ROS_ROBOT = RobotLimits(radius=0.3, v_min=0.1, v_max=1.0, omega_max=1.0, a_max=0.5,
                        alpha_max=None)
ROS_OPTIONS = PlanOptions(start_speed=0.0, end_speed=0.0)
# start, three key points, goal as fractions of the map's (width, height)
ROUTE_FRACTIONS = ((0.1, 0.15), (0.35, 0.8), (0.6, 0.25), (0.8, 0.75), (0.9, 0.2))
STAGES = ("inflation", "search", "smoothing", "velocity", "timing", "trajectory", "total")

SIZES = (200, 1000, 3000)
SPACING = 0.1  # m between timing nodes
LIMITS = {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}
A_MAX = 0.5
ALPHA_MAX = 0.3
SCENARIOS = ("n_shape", "nav2_depot", "aws_small_warehouse", "nav2_warehouse",
             "synthetic_warehouse")
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def bench_path(n: int, phase: float) -> timing.TimingPath:
    """assign_time's path: n circular-arc segments SPACING apart, starting at heading phase."""
    s = np.linspace(0.0, n * SPACING, n + 1)
    kappa = 2.0 * np.sin(s / 2.5 + phase) + 0.3 * np.sin(s / 0.7)
    return timing.TimingPath.from_arcs(s, kappa, theta0=phase)


def _assign(path: timing.TimingPath, *, method: str = "nlp", **limits):
    t0 = time.perf_counter()
    profile, report, warnings = timing.assign_time(
        path, timing.TimingLimits(**LIMITS, **limits), method=method)
    return profile, report, warnings, time.perf_counter() - t0


def _case(n: int, runs: int, rng: np.random.Generator, **kwargs) -> dict[str, float]:
    """Median times (s) and the worst checks over the runs of one configuration."""
    t0 = time.perf_counter()
    builds = timing.solver_builds()
    _assign(bench_path(n, 0.0), **kwargs)  # warm-up, builds the solver if not cached
    build = time.perf_counter() - t0 if timing.solver_builds() > builds else 0.0
    solve, stage, iters, dev, fb_err, statuses = [], [], [], 0.0, 0.0, set()
    tp: list[float] = []
    for _ in range(runs):
        path = bench_path(n, float(rng.uniform(0, 2 * np.pi)))
        profile, report, warnings, wall = _assign(path, **kwargs)
        if kwargs.get("a_max") is not None:
            tp.append(_toppra_time(path, {k: v for k, v in kwargs.items() if k != "method"}))
        solve.append(profile.solve_time)
        stage.append(wall)
        iters.append(profile.iterations)
        statuses.add(report.status)
        if kwargs.get("method", "nlp") == "nlp" and "alpha_max" not in kwargs:
            dev = max(dev, report.max_relative_dt_deviation)
            u = timing.speed_bounds(path, timing.TimingLimits(**LIMITS, **kwargs)).upper
            fb = timing.forward_backward(path.s, u, a_max=kwargs.get("a_max"),
                                         v_start=kwargs.get("start_speed"),
                                         v_end=kwargs.get("end_speed"))
            oracle = float(np.sum(timing.node_segment_times(path.ds, fb)))
            fb_err = max(fb_err, abs(profile.duration / oracle - 1.0))
    return {"solve": statistics.median(solve), "stage": statistics.median(stage),
            "iters": statistics.median(iters), "build": build, "dev": dev, "fb": fb_err,
            "status": "/".join(sorted(statuses)),
            "toppra": statistics.median(tp) if tp else float("nan")}


def nlp_table(runs: int = 15, sizes: tuple[int, ...] = SIZES, seed: int = 0) -> str:
    """The markdown table of NLP solve times beside the closed form's, at each size."""
    rng = np.random.default_rng(seed)
    rest = {"a_max": A_MAX, "start_speed": 0.0, "end_speed": 0.0}
    lines = [
        f"Timing stage, median of {runs} runs (ms); solver built once per size, warm-started "
        "from forward-backward.",
        "",
        "| N | closed form | NLP solve | NLP stage | iters | max dt dev. | "
        "NLP solve, a_max | NLP stage, a_max | iters | vs forward-backward | TOPP-RA, a_max | "
        "NLP solve, alpha | iters | TOPP-RA, alpha | build (s) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    alpha = {**rest, "alpha_max": ALPHA_MAX}
    statuses: set[str] = set()
    for n in sizes:
        cf = _case(n, runs, rng, method="closed_form")
        free = _case(n, runs, rng)
        acc = _case(n, runs, rng, **rest)
        ang = _case(n, runs, rng, **alpha)
        statuses |= {free["status"], acc["status"], ang["status"]}
        lines.append(
            f"| {n} | {cf['stage'] * 1e3:.2f} | {free['solve'] * 1e3:.1f} | "
            f"{free['stage'] * 1e3:.1f} | {free['iters']:.0f} | {free['dev']:.1e} | "
            f"{acc['solve'] * 1e3:.1f} | {acc['stage'] * 1e3:.1f} | {acc['iters']:.0f} | "
            f"{acc['fb']:.1e} | {acc['toppra'] * 1e3:.1f} | {ang['solve'] * 1e3:.1f} | "
            f"{ang['iters']:.0f} | {ang['toppra'] * 1e3:.1f} | "
            f"{free['build'] + acc['build'] + ang['build']:.2f} |"
        )
    lines += ["", f"IPOPT status: {', '.join(sorted(statuses))}. Closed form: eq. (8) on the "
              "spatial speeds; a_max: a_max = 0.5 m/s^2, from and to rest; alpha: also "
              f"alpha_max = {ALPHA_MAX} rad/s^2. NLP solve includes its warm start "
              "(forward-backward, or the reachability pass with alpha); TOPP-RA (seidel) on "
              "the same nodes and limits, controllable sets and forward pass."]
    return "\n".join(lines)


def _toppra_time(path: timing.TimingPath, limits: dict) -> float:
    """TOPP-RA's solve time (s) on the path's own nodes, or nan without toppra."""
    try:
        from bench.toppra_ref import toppra_timing
    except ImportError:  # pragma: no cover - toppra is a dev dependency
        return float("nan")
    try:
        result = toppra_timing(path.s, path.theta, timing.TimingLimits(**LIMITS, **limits),
                               path.s)
    except (ImportError, RuntimeError):
        return float("nan")
    return result.solve_time


def route_points(grid: OccupancyGrid, robot: RobotLimits) -> list[tuple[float, float]]:
    """World points of the largest non-lethal region nearest to ROUTE_FRACTIONS, m."""
    probe = Problem(grid=grid, start=Pose(0, 0), goal=Pose(1, 1), robot=robot)
    free = ~inflated_costmap(probe).lethal
    labels, count = ndimage.label(free, structure=np.ones((3, 3)))
    if count == 0:
        raise ValueError("the map has no free cell")
    largest = 1 + int(np.argmax(ndimage.sum(free, labels, index=range(1, count + 1))))
    cells = np.argwhere(labels == largest)
    points = []
    for fx, fy in ROUTE_FRACTIONS:
        target = np.array([fy * (grid.rows - 1), fx * (grid.cols - 1)])
        best = cells[np.argmin(np.sum((cells - target) ** 2, axis=1))]
        points.append(tuple(grid.cell_to_world(best[None, :])[0]))
    return points


def stage_cases() -> list[tuple[str, Problem]]:
    """The N-shaped example and one problem per ROS map that is present."""
    cases = [("paper N-shape (160x160)", paper_n_shape())]
    for yaml_path in sorted(ROSMAPS.glob("*/*.yaml")):
        grid = OccupancyGrid.from_ros_yaml(yaml_path)
        pts = route_points(grid, ROS_ROBOT)
        cases.append((f"{yaml_path.parent.name} ({grid.cols}x{grid.rows})", Problem(
            grid=grid, start=Pose(*pts[0]), goal=Pose(*pts[-1]),
            key_points=tuple(Point(*p) for p in pts[1:-1]), robot=ROS_ROBOT,
            options=ROS_OPTIONS)))
    return cases


def stage_table(runs: int = 7) -> str:
    """The markdown table of median stage times (ms) of whole plans."""
    lines = [
        f"Whole plans, median of {runs} runs after a cold one (ms); inflation cached.",
        "",
        "| case | length (m) | duration (s) | nodes | " + " | ".join(STAGES) + " | cold total |",
        "|---|---:|---:|---:|" + "---:|" * len(STAGES) + "---:|",
    ]
    for name, problem in stage_cases():
        t0 = time.perf_counter()
        result = plan(problem)
        cold = time.perf_counter() - t0
        times = {stage: [] for stage in STAGES}
        for _ in range(runs):
            result = plan(problem)
            for stage in STAGES:
                times[stage].append(result.report.stage_times.get(stage, 0.0))
        cells = " | ".join(f"{statistics.median(times[s]) * 1e3:.1f}" for s in STAGES)
        lines.append(f"| {name} | {result.report.length:.2f} | {result.report.duration:.2f} | "
                     f"{result.report.timing.points} | {cells} | {cold * 1e3:.0f} |")
    return "\n".join(lines)


def scenario_problem(name: str, robot: dict | None = None,
                     options: dict | None = None) -> Problem:
    """The scenario file as a client sends it, with robot / options fields replaced."""
    from trackplan.app import schemas

    body = json.loads((SHARED / "scenarios" / f"{name}.json").read_text())
    body["robot"].update(robot or {})
    body.setdefault("options", {}).update(options or {})
    return schemas.to_problem(schemas.PlanRequest.model_validate(body))


def scenario_cases() -> list[tuple[str, Problem]]:
    """The scenario files as given, the synthetic warehouse's alpha variant, and the AWS plan
    with free boundary speeds."""
    cases = [(name, scenario_problem(name)) for name in SCENARIOS]
    cases.append(("synthetic_warehouse, alpha_max 1.0",
                  scenario_problem("synthetic_warehouse", {"alpha_max": 1.0})))
    cases.append(("aws_small_warehouse, free ends",
                  scenario_problem("aws_small_warehouse", None,
                                   {"start_speed": None, "end_speed": None})))
    return cases


def scenario_table(runs: int = 3) -> str:
    """Durations against TOPP-RA on the returned geometry, and solve times side by side."""
    from bench.toppra_ref import legs_duration, toppra_timing

    lines = [
        f"Scenario files: median of {runs} runs after a cold one. TOPP-RA duration: on theta(s) "
        "of the samples, 6000 grid points, the same limits and boundary speeds (limits at its "
        "grid points only; the NLP keeps them between nodes too). Solve times: the NLP incl. "
        "its warm start, TOPP-RA on as many grid points as the NLP has nodes.",
        "",
        "| case | nodes | duration (s) | TOPP-RA (s) | vs TOPP-RA | NLP solve (ms) | iters | "
        "TOPP-RA solve (ms) | timing stage (ms) | total (ms) | method |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, problem in scenario_cases():
        result = plan(problem)
        solve, stage, total, tp = [], [], [], []
        for _ in range(runs):
            result = plan(problem)
            rep = result.report
            solve.append(rep.timing.solve_time)
            stage.append(rep.stage_times["timing"])
            total.append(rep.stage_times["total"])
            limits = timing.TimingLimits(**rep.limits)
            s = np.asarray(result.trajectory.s)
            keep = np.concatenate([[True], np.diff(s) > 1e-9])
            tp.append(toppra_timing(s[keep], np.asarray(result.trajectory.theta)[keep], limits,
                                    np.linspace(0.0, s[-1], rep.timing.points)).solve_time)
        ref = legs_duration(result.trajectory, timing.TimingLimits(**result.report.limits))
        rep = result.report
        lines.append(
            f"| {name} | {rep.timing.points} | {rep.duration:.2f} | {ref:.2f} | "
            f"{rep.duration / ref - 1:+.2%} | {statistics.median(solve) * 1e3:.1f} | "
            f"{rep.timing.iterations} | {statistics.median(tp) * 1e3:.1f} | "
            f"{statistics.median(stage) * 1e3:.1f} | {statistics.median(total) * 1e3:.0f} | "
            f"{rep.timing.method} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench plan", description=__doc__)
    parser.add_argument("--runs", type=int, default=15, help="timed runs per case")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES),
                        help="numbers of timing segments N")
    parser.add_argument("--part", choices=("all", "stages", "nlp", "scenarios"), default="all")
    args = parser.parse_args(argv)
    if args.part in ("all", "stages"):
        print(stage_table(runs=max(3, args.runs // 2)), end="\n\n", flush=True)
    if args.part in ("all", "scenarios") and SHARED.is_dir():
        print(scenario_table(runs=max(3, args.runs // 5)), end="\n\n", flush=True)
    if args.part in ("all", "nlp"):
        print(nlp_table(runs=args.runs, sizes=tuple(args.sizes)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
