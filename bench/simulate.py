"""``python -m bench simulate``: the closed-loop simulator's speed.

Cases: the paper's Test 1 (60 s at dt = 0.01 s, 6000 steps, from (-2, -1, 3.56)); the same with
every disturbance on; Test 2 (the planned N-shaped trajectory on rough terrain of 0.5 m). Times
are medians of ``--runs`` runs of ``control.simulate.simulate`` after one warm-up (so numba's
compile or cache load is not timed), the reference built beforehand (its build time is a row
of its own). The baseline is the same loop in plain Python over the numpy functions of
``control.tracking`` and ``control.unicycle``, run once; its final error must match.

``--pictures DIR`` also writes the README's pictures: ``test1.png``, ``test2_plan.png`` and
``test2.png`` (seed 0).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.timer import median_ms
from trackplan.control.references import paper_test1, paper_test2
from trackplan.control.simulate import Disturbance, Gains, SimRobot, reference_at, simulate
from trackplan.control.tracking import control_law, saturate, tracking_error
from trackplan.control.unicycle import step

TEST1_ROBOT = SimRobot(v_min=0.5, v_max=1.5, omega_max=5.0)
TEST1_START = (-2.0, -1.0, 3.56)
TEST2_ROBOT = SimRobot(v_min=0.1, v_max=3.0, omega_max=math.pi / 4, wheel_radius=0.05)
TARGET_MS = 50.0



def python_loop_final_error(reference, robot, gains, dt, duration, pose) -> float:
    """The baseline: Test 1's loop step by step in Python over the numpy functions."""
    n = int(round(duration / dt))
    t = dt * np.arange(n + 1)
    xr, yr, thr, _, _ = reference_at(reference, t)
    _, _, _, vr, wr = reference_at(reference, np.append(t[:-1] + 0.5 * dt, t[-1]))
    x, y, th = pose
    for i in range(n):
        errs = tracking_error((x, y, th), (xr[i], yr[i], thr[i]))
        v, w = control_law(*errs, vr[i], wr[i], gains)
        v, w, _ = saturate(float(v), float(w), robot, vr[i])
        x, y, th = step((x, y, th), v, w, dt)
    return float(math.hypot(xr[-1] - x, yr[-1] - y))


def write_pictures(directory: Path) -> list[Path]:
    from trackplan import planner
    from trackplan.app.plot import plot_plan, plot_simulation
    from trackplan.planner.examples import paper_n_shape

    directory.mkdir(parents=True, exist_ok=True)
    ref1 = paper_test1(duration=60.0)
    run1 = simulate(ref1, robot=TEST1_ROBOT, duration=60.0, initial_pose=TEST1_START)
    problem = paper_n_shape()
    plan = planner.plan(problem)
    run2 = simulate(plan.trajectory, robot=TEST2_ROBOT,
                    disturbance=Disturbance(terrain_amplitude=0.5, seed=0))
    return [
        plot_simulation(ref1, run1, directory / "test1.png"),
        plot_plan(problem, plan, directory / "test2_plan.png"),
        plot_simulation(plan.trajectory, run2, directory / "test2.png"),
    ]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench simulate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=9, help="timed runs per case")
    parser.add_argument("--pictures", type=Path, default=None, metavar="DIR",
                        help="also write the Test 1 / Test 2 PNGs into DIR")
    args = parser.parse_args(argv)

    gains = Gains(0.5, 10.0, 5.0)
    t0 = time.perf_counter()
    ref1 = paper_test1(duration=60.0)
    build_ms = 1e3 * (time.perf_counter() - t0)
    noisy = Disturbance(position_noise=0.001, heading_noise=0.001, wheel_slip=0.05,
                        control_period=0.02, terrain_amplitude=0.1, seed=1)
    cases: list[tuple[str, Callable[[], object]]] = [
        ("Test 1: 60 s, dt 0.01 (6000 steps)",
         lambda: simulate(ref1, robot=TEST1_ROBOT, gains=gains, dt=0.01, duration=60.0,
                          initial_pose=TEST1_START)),
        ("Test 1 with every disturbance on",
         lambda: simulate(ref1, robot=TEST1_ROBOT, gains=gains, dt=0.01, duration=60.0,
                          initial_pose=TEST1_START, disturbance=noisy)),
    ]
    try:
        ref2 = paper_test2()
    except Exception as exc:  # the planner is another part's; report and go on
        print(f"<!-- Test 2 skipped: the planner failed: {exc} -->")
    else:
        steps = int(math.ceil(ref2.duration / 0.01))
        cases.append((f"Test 2: N shape, terrain 0.5 m ({steps} steps)",
                      lambda: simulate(ref2, robot=TEST2_ROBOT, dt=0.01,
                                       disturbance=Disturbance(terrain_amplitude=0.5))))

    print("| case | median ms | runs |")
    print("|---|---:|---:|")
    print(f"| build the Test 1 reference (60 s, 6001 samples) | {build_ms:.2f} | 1 |")
    first = None
    for name, fn in cases:
        fn()  # warm-up: numba compile or cache load
        ms = median_ms(fn, args.runs)
        first = ms if first is None else first
        print(f"| {name} | {ms:.2f} | {args.runs} |", flush=True)

    run = simulate(ref1, robot=TEST1_ROBOT, gains=gains, dt=0.01, duration=60.0,
                   initial_pose=TEST1_START)
    t0 = time.perf_counter()
    baseline_err = python_loop_final_error(ref1, TEST1_ROBOT, gains, 0.01, 60.0, TEST1_START)
    baseline_ms = 1e3 * (time.perf_counter() - t0)
    print(f"| baseline: Test 1 as a Python loop over the numpy functions | {baseline_ms:.1f} "
          "| 1 |")
    print()
    m = run.metrics
    print(f"Test 1 metrics: settling {m.settling_time} s, final error {m.final_error:.2e} m "
          f"(baseline loop {baseline_err:.2e} m), max {m.max_error:.3f} m, saturated "
          f"{100 * m.saturation_fraction:.2f} % of samples, bound violations "
          f"{m.bound_violations}")
    verdict = "meets" if first <= TARGET_MS else "MISSES"
    print(f"Test 1 median {first:.2f} ms {verdict} the {TARGET_MS:.0f} ms target "
          f"({first / TARGET_MS * 100:.0f} % of it); compiled speed-up over the Python loop: "
          f"{baseline_ms / first:.0f}x")
    if args.pictures is not None:
        for path in write_pictures(args.pictures):
            print(f"wrote {path}")
    agree = abs(baseline_err - m.final_error) <= 1e-6 + 1e-3 * m.final_error
    if not agree:
        print("baseline and compiled loop disagree", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
