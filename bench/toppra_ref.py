"""TOPP-RA (the ``toppra`` package, a dev dependency) as the yardstick of the timing stage.

The path is theta over s (a cubic spline through the given points), as 4 "joints":
q = (s, theta, s + theta W / 2, s - theta W / 2), so joint velocities are v, omega and (with
wheel limits, track width W) the wheels' rim speeds; joint accelerations are a and alpha.
TOPP-RA enforces the limits at its grid points only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from trackplan.planner.timing import TimingLimits
from trackplan.planner.trajectory import FIELDS, Trajectory

BIG = 1e6


@dataclass(frozen=True)
class ToppraResult:
    """duration s; solve_time s (controllable sets and forward pass); v (m,) m/s at grid s."""

    duration: float
    solve_time: float
    s: np.ndarray
    v: np.ndarray


def toppra_timing(s: np.ndarray, theta: np.ndarray, limits: TimingLimits,
                  gridpoints: np.ndarray) -> ToppraResult:
    """TOPP-RA on theta(s) (points s (n,) m strictly increasing, theta (n,) rad) at
    ``gridpoints`` (m,) m, with ``limits``' v_max, omega_max, a_max, alpha_max, wheels and
    boundary speeds (None: free)."""
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("ERROR")
    half_w = 0.5 * (limits.track_width or 0.0)
    q = np.column_stack([s, theta, s + half_w * theta, s - half_w * theta])
    path = toppra.SplineInterpolator(s, q)
    rim = (limits.wheel_radius * limits.wheel_speed_max if limits.wheels else BIG)
    vlim = np.array([[-limits.v_max, limits.v_max], [-limits.omega_max, limits.omega_max],
                     [-rim, rim], [-rim, rim]])
    cons = [constraint.JointVelocityConstraint(vlim)]
    if limits.a_max is not None or limits.alpha_max is not None:
        alim = np.array([limits.a_max or BIG, limits.alpha_max or BIG, BIG, BIG])
        cons.append(constraint.JointAccelerationConstraint(
            alim, discretization_scheme=constraint.DiscretizationType.Collocation))
    instance = algo.TOPPRA(cons, path, gridpoints=gridpoints, solver_wrapper="seidel")
    t0 = time.perf_counter()
    end = limits.end_speed
    k = instance.compute_controllable_sets(end or 0.0, limits.v_max if end is None else end)
    start = limits.start_speed if limits.start_speed is not None else float(np.sqrt(k[0, 1]))
    instance.compute_controllable_sets = lambda lo, hi: k  # reuse the sets just computed
    _, sd, _ = instance.compute_parameterization(start, end or 0.0)
    solve_time = time.perf_counter() - t0
    if sd is None or not np.all(np.isfinite(sd)):
        raise RuntimeError("TOPP-RA found no parameterization")
    grid = np.asarray(gridpoints, dtype=float)
    duration = float(np.sum(2.0 * np.diff(grid) / (sd[:-1] + sd[1:])))
    return ToppraResult(duration=duration, solve_time=solve_time, s=grid, v=sd)


def yardstick(trajectory, limits: TimingLimits, points: int = 6000) -> ToppraResult:
    """TOPP-RA on the returned geometry: theta over s of the trajectory's samples (repeated
    arc lengths, as at rest, dropped), ``points`` grid points."""
    s = np.asarray(trajectory.s, dtype=float)
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    s, theta = s[keep], np.asarray(trajectory.theta, dtype=float)[keep]
    return toppra_timing(s, theta, limits, np.linspace(s[0], s[-1], points))


def legs_duration(trajectory, limits: TimingLimits, points: int = 6000) -> float:
    """s: TOPP-RA's time (:func:`yardstick`) for each driving stretch of ``trajectory``, from
    rest to rest between the samples where the robot stands or turns on the spot (s constant),
    plus the time spent there as planned (a turn is the closed-form rest-to-rest rotation, a
    dwell is what was asked). One stretch, with the limits' boundary speeds, for a plan
    without rests."""
    moving = np.diff(np.asarray(trajectory.s, dtype=float)) > 1e-9
    total, i, n = 0.0, 0, len(trajectory)
    while i < n - 1:
        j = i
        while j < n - 1 and moving[j] == moving[i]:
            j += 1
        if moving[i]:
            piece = Trajectory(**{f: getattr(trajectory, f)[i:j + 1] for f in FIELDS})
            ends = replace(limits, start_speed=0.0 if i > 0 else limits.start_speed,
                           end_speed=0.0 if j < n - 1 else limits.end_speed)
            total += yardstick(piece, ends, points).duration
        else:
            total += float(trajectory.t[j] - trajectory.t[i])
        i = j
    return total
