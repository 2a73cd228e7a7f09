"""The timing stage's entry point: speeds and times for a path's nodes, with a report."""

from __future__ import annotations

import time

import numpy as np
from trackplan.planner.errors import InvalidInput, SolverFailed
from trackplan.planner.problem import TimingReport
from trackplan.planner.timing import nlp
from trackplan.planner.timing.closed_form import closed_form_segment_times
from trackplan.planner.timing.constraints import SpeedBounds, constraint_violations, speed_bounds
from trackplan.planner.timing.limits import TimingLimits
from trackplan.planner.timing.path import TimingPath
from trackplan.planner.timing.profile import SpeedProfile, forward_backward, node_segment_times

METHODS = ("nlp", "closed_form")


def _check_options(method: str, max_wall_time: float) -> None:
    if method not in METHODS:
        raise InvalidInput(f'options.timing must be "nlp" or "closed_form", got {method!r}',
                           field="options.timing")
    if max_wall_time is None or not (np.isfinite(max_wall_time) and max_wall_time > 0):
        raise InvalidInput(f"options.nlp_max_wall_time must be > 0, got {max_wall_time!r}",
                           field="options.nlp_max_wall_time")


def _check_end_speed(name: str, speed: float | None, limit: float, where: str,
                     limits: TimingLimits) -> None:
    """A fixed end speed (m/s) that needs a_max, or exceeds the node's speed limit (m/s)."""
    if speed is None:
        return
    if speed < limits.v_min and limits.a_max is None:
        what = ("0 (from / to rest)" if speed == 0
                else f"{speed} m/s, below v_min = {limits.v_min} m/s,")
        raise InvalidInput(
            f"{name} = {what} needs an acceleration limit: set robot.a_max", field=name)
    if speed > limit * (1 + 1e-12):
        raise InvalidInput(
            f"{name} = {speed} m/s exceeds the speed limit {limit:.6g} m/s {where} "
            "(v_max, or omega_max / |kappa| there)", field=name)


def _check_end_speeds(path: TimingPath, limits: TimingLimits, upper: np.ndarray) -> None:
    _check_end_speed("options.start_speed", limits.start_speed, upper[0], "at the start",
                     limits)
    _check_end_speed("options.end_speed", limits.end_speed, upper[-1], "at the goal", limits)
    if limits.start_speed == 0 and limits.end_speed == 0 and path.n < 2:
        raise InvalidInput("starting and stopping at rest needs at least 3 timing nodes",
                           field="options.end_speed")


def _check_reachable(s: np.ndarray, v_fb: np.ndarray, limits: TimingLimits) -> None:
    """A fixed end speed the acceleration limit cannot connect to the rest of the path."""
    tol = 1e-9
    start_speed, end_speed, a_max = limits.start_speed, limits.end_speed, limits.a_max
    if start_speed is not None and v_fb[0] < start_speed - tol * max(start_speed, 1.0):
        i = int(np.argmax(v_fb[1:] < v_fb[0] + tol)) + 1
        raise InvalidInput(
            f"options.start_speed = {start_speed} m/s cannot be braked to the speed limit "
            f"ahead (at most {v_fb[0]:.6g} m/s can be, with a_max = {a_max} m/s^2; "
            f"tight near s = {s[i]:.4f} m)", field="options.start_speed")
    if end_speed is not None and v_fb[-1] < end_speed - tol * max(end_speed, 1.0):
        raise InvalidInput(
            f"options.end_speed = {end_speed} m/s cannot be reached at the goal with a_max = "
            f"{a_max} m/s^2 (at most {v_fb[-1]:.6g} m/s)", field="options.end_speed")


def _nlp_speeds(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds, v_fb: np.ndarray,
                max_wall_time: float) -> tuple[np.ndarray, str, nlp.NlpResult, list[str]]:
    """(v, method used, the solve, warnings): the NLP's speeds, or the forward-backward
    fallback v_fb when the solve fails and v_fb meets every constraint; else SolverFailed."""
    result = nlp.solve_nlp(path, limits, bounds, v_warm=v_fb, max_wall_time=max_wall_time)
    broken = constraint_violations(path, limits, bounds, result.v) if result.success else []
    if result.success and not broken:
        return result.v, "nlp", result, []
    fb_broken = constraint_violations(path, limits, bounds, v_fb)
    why = f"IPOPT status {result.status}" + (
        f", solution breaks: {broken[0]}" if broken else "")
    if fb_broken:
        raise SolverFailed(
            f"the timing NLP failed ({why}) and the forward-backward fallback breaks a "
            f"constraint: {fb_broken[0]}", status=result.status,
            field="robot.alpha_max" if "alpha_max" in fb_broken[0] else None)
    warning = (
        f"timing NLP did not solve ({why} after {result.iterations} iterations, "
        f"{result.solve_time:.3f} s); using the forward-backward profile, which meets "
        "every constraint")
    return v_fb, "forward_backward", result, [warning]


def assign_time(
    path: TimingPath,
    limits: TimingLimits,
    *,
    method: str = "nlp",
    max_wall_time: float = 5.0,
) -> tuple[SpeedProfile, TimingReport, list[str]]:
    """Give the path's nodes speeds and times (docs/paper.md, steps 5 and 6, and the NLP).

    method "closed_form": the spatial speeds u (step 5), or with a_max or fixed end speeds the
    forward-backward profile under u (the paper never enforces a_max, note 6), each segment
    timed by eq. (8) at its mean speed. method "nlp": IPOPT; if it fails or times out, the
    forward-backward profile when it meets every constraint (with a warning naming the solver
    status), else SolverFailed. max_wall_time: s, IPOPT's limit.

    The report always carries ``closed_form_duration`` (the closed-form method's profile timed
    by eq. (8)). For "nlp", ``max_relative_dt_deviation`` = max_i |dt_i - dt_cf_i| / dt_cf_i
    between the returned profile's segment times and that closed form's; it is <= 1e-6 when
    neither a_max nor alpha_max is set (and with a_max alone too, the NLP optimum then being
    the forward-backward profile), and legitimately larger with alpha_max.
    Returns (profile, report, warnings).
    """
    _check_options(method, max_wall_time)
    bounds = speed_bounds(path, limits)
    _check_end_speeds(path, limits, bounds.upper)

    # The closed-form method: paper steps 5 + 6, plus a_max / end speeds by forward-backward.
    t0 = time.perf_counter()
    v_fb = forward_backward(path.s, bounds.upper, a_max=limits.a_max,
                            v_start=limits.start_speed, v_end=limits.end_speed)
    _check_reachable(path.s, v_fb, limits)
    dt_cf = closed_form_segment_times(path.theta, path.kappa_seg, path.dx, path.dy,
                                      0.5 * (v_fb[:-1] + v_fb[1:]))
    cf_time = time.perf_counter() - t0
    closed_form_duration = float(np.sum(dt_cf))

    if method == "closed_form":
        profile = SpeedProfile.from_speeds(path.ds, v_fb, dt_cf, method="closed_form",
                                           status="closed_form", iterations=0,
                                           solve_time=cf_time)
        report = TimingReport(
            method="closed_form", status="closed_form", iterations=0, points=path.n + 1,
            solve_time=cf_time, closed_form_duration=closed_form_duration,
            nlp_duration=None, max_relative_dt_deviation=None,
        )
        return profile, report, []

    v, used, result, warnings = _nlp_speeds(path, limits, bounds, v_fb, max_wall_time)
    dt = node_segment_times(path.ds, v)
    profile = SpeedProfile.from_speeds(path.ds, v, dt, method=used, status=result.status,
                                       iterations=result.iterations,
                                       solve_time=result.solve_time)
    report = TimingReport(
        method=used, status=result.status, iterations=result.iterations, points=path.n + 1,
        solve_time=result.solve_time, closed_form_duration=closed_form_duration,
        nlp_duration=float(np.sum(dt)) if used == "nlp" else None,
        max_relative_dt_deviation=float(np.max(np.abs(dt - dt_cf) / dt_cf)),
    )
    return profile, report, warnings
