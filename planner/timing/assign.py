"""The timing stage's entry point: speeds and times for a path's nodes, with a report."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from trackplan.planner.errors import InvalidInput, SolverFailed
from trackplan.planner.problem import TimingReport
from trackplan.planner.timing import nlp
from trackplan.planner.timing.closed_form import closed_form_segment_times
from trackplan.planner.timing.constraints import (
    SpeedBounds,
    constraint_violations,
    speed_bounds,
)
from trackplan.planner.timing.limits import TimingLimits
from trackplan.planner.timing.path import TimingPath
from trackplan.planner.timing.profile import (
    SpeedProfile,
    forward_backward,
    node_segment_times,
    point_angular_accelerations,
    segment_accelerations,
    segment_jerks,
)
from trackplan.planner.timing.reach import marginal_sets, pair_rows, reachable_profile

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


def _alpha_error(path: TimingPath, limits: TimingLimits, node: int) -> InvalidInput:
    """The named error where no speed profile meets alpha_max from ``node`` on."""
    s = path.s[node]
    near = np.abs(path.s_pts - s) <= 2.0 * float(np.max(path.ds))
    dk = float(np.max(np.abs(path.dkappa_pts[near]))) if np.any(near) else 0.0
    at_v_min = dk * limits.v_min**2
    assert limits.alpha_max is not None  # only called where alpha_max is in force
    why = (f"|dkappa/ds| = {dk:.4g} 1/m^2 there needs |alpha| >= {at_v_min:.4g} rad/s^2 "
           f"even at v_min = {limits.v_min} m/s" if at_v_min > limits.alpha_max
           else "the turn rate cannot change fast enough between the speed limits there")
    x, y = path.xy_at(node)
    return InvalidInput(
        f"robot.alpha_max = {limits.alpha_max} rad/s^2 cannot hold near ({x:.3f}, {y:.3f}) "
        f"(s = {s:.4f} m along the path): {why}", field="robot.alpha_max")


def warm_start(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds,
               v_fb: np.ndarray) -> np.ndarray:
    """Node speeds (N+1,) m/s that meet every limit but jerk: the forward-backward profile
    v_fb without alpha_max (there it is the exact optimum), else the reachability pass.
    Raises InvalidInput naming robot.alpha_max (and where) when alpha_max cannot hold."""
    if limits.alpha_max is None:
        return v_fb
    lb2, ub2 = nlp.squared_bounds(bounds, limits)
    rows = pair_rows(path.ds, limits.a_max, limits.alpha_max, path.lam, path.kappa_pts,
                     path.dkappa_pts)
    b, fail = reachable_profile(rows, lb2, ub2)
    if fail >= 0:
        raise _alpha_error(path, limits, fail)
    return np.sqrt(b)


def jerk_scaled(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds,
                v: np.ndarray) -> np.ndarray | None:
    """v scaled down until the jerk limit holds (b -> c b scales a by c and the jerk by
    c^1.5), or None when that takes a speed below its lower bound."""
    if limits.jerk_max is None or path.n < 2:
        return v
    jerk = np.max(np.abs(segment_jerks(node_segment_times(path.ds, v),
                                       segment_accelerations(path.ds, v))))
    if jerk <= limits.jerk_max:
        return v
    scaled = v * (limits.jerk_max / jerk) ** (1.0 / 3.0) * (1.0 - 1e-9)
    if np.any(scaled < bounds.lower * (1 - 1e-9)):
        return None
    return scaled


# With alpha_max the NLP is solved inside a trust box around the warm start: every node's b
# within TRUST_RADIUS (relative, at least TRUST_RADIUS v_min^2) of the reachability pass's,
# cut by its interval over the feasible profiles (reach.marginal_sets). The box leaves out
# most rows (those it implies, nlp.pair_problem: on the scenario files about one in ten
# segments keeps an alpha row) and IPOPT starts nearer its optimum. The problem is convex,
# so a solution that touches no trust bound is the optimum of the whole problem; one that
# does is solved again in a box TRUST_GROWTH times as wide, the last time in the exact
# intervals alone. Measured on the scenario files: the optimum moves b by at most 0.5 %.
TRUST_RADIUS = 0.02
TRUST_GROWTH = 10.0
TRUST_ROUNDS = 3
# Rows per segment the trust box aims at (it narrows around segments that keep more).
TRUST_SLOTS = 2
TRUST_SHRINK = 0.1
TRUST_SHRINKS = 4
# A node within this fraction of its trust box's width from a trust bound touches it.
TRUST_TOUCH = 1e-4


def _trust_box(rows, lo: np.ndarray, hi: np.ndarray, b: np.ndarray,
               width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box b -+ width (N+1,) cut by [lo, hi], narrowed (by TRUST_SHRINK, at most
    TRUST_SHRINKS times) at the nodes of segments that keep more than TRUST_SLOTS rows in
    it."""
    width = width.copy()
    for _ in range(TRUST_SHRINKS):
        tlo, thi = np.maximum(lo, b - width), np.minimum(hi, b + width)
        count = np.count_nonzero(nlp.pair_problem(rows, tlo, thi).used, axis=1)
        many = count > TRUST_SLOTS
        if not np.any(many):
            break
        width[:-1][many] *= TRUST_SHRINK
        width[1:][many] *= TRUST_SHRINK
    return np.maximum(lo, b - width), np.minimum(hi, b + width)


def _trust_touched(b: np.ndarray, lo: np.ndarray, hi: np.ndarray, tlo: np.ndarray,
                   thi: np.ndarray) -> bool:
    """Whether b (N+1,) sits on a bound of the trust box [tlo, thi] that is not a bound of
    the exact intervals [lo, hi]."""
    width = np.maximum(thi - tlo, 1e-300)
    at_hi = (thi < hi) & (thi - b <= TRUST_TOUCH * width)
    at_lo = (tlo > lo) & (b - tlo <= TRUST_TOUCH * width)
    return bool(np.any(at_hi | at_lo))


def _solve(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds, v_warm: np.ndarray,
           max_wall_time: float) -> nlp.NlpResult:
    """The NLP's solution. With alpha_max: the barrier method's point with a proven duality
    gap (nlp.solve_certified); else IPOPT on the nodes the warm start may have placed wrong
    (nlp.solve_active_nlp); if that certifies no optimum, the whole NLP in trust boxes around
    the warm start (see TRUST_RADIUS), each round with IPOPT's whole max_wall_time. With
    jerk_max too the warm start breaks the jerk limit, so no box around it need hold a
    feasible profile: the whole NLP in the exact node intervals."""
    if limits.alpha_max is None:
        return nlp.solve_nlp(path, limits, bounds, v_warm=v_warm, max_wall_time=max_wall_time)
    if limits.jerk_max is not None:
        return nlp.solve_nlp(path, limits, bounds, v_warm=v_warm, max_wall_time=max_wall_time)
    certified = nlp.solve_certified(path, limits, bounds, v_warm, max_wall_time=max_wall_time)
    if certified is not None:
        return certified
    active = nlp.solve_active_nlp(path, limits, bounds, v_warm, max_wall_time=max_wall_time)
    if active is not None:
        return active
    lb2, ub2 = nlp.squared_bounds(bounds, limits)
    lo, hi, fail = marginal_sets(nlp.alpha_rows(path, limits), lb2, ub2)
    assert fail < 0  # the warm start exists
    b_warm = np.clip(np.square(v_warm), lo, hi)
    reach = np.maximum(b_warm, limits.v_min**2)
    rows = nlp.alpha_rows(path, limits)
    radius, spent, iterations = TRUST_RADIUS, 0.0, 0
    for round_ in range(TRUST_ROUNDS):
        last = round_ == TRUST_ROUNDS - 1
        if last:
            tlo, thi = lo, hi
        else:
            tlo, thi = _trust_box(rows, lo, hi, b_warm, radius * reach)
        result = nlp.solve_nlp(path, limits, bounds, v_warm=v_warm, box=(tlo, thi),
                               max_wall_time=max_wall_time)
        spent += result.solve_time
        iterations += result.iterations
        result = replace(result, solve_time=spent, iterations=iterations)
        if last or not result.success or not _trust_touched(np.square(result.v), lo, hi,
                                                            tlo, thi):
            return result
        radius *= TRUST_GROWTH
    raise AssertionError("unreachable")  # pragma: no cover


def _nlp_speeds(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds,
                v_warm: np.ndarray, max_wall_time: float
                ) -> tuple[np.ndarray, str, nlp.NlpResult, list[str]]:
    """(v, method used, the solve, warnings): the NLP's speeds, or the warm start (scaled
    under a jerk limit) as the fallback when the solve fails and it meets every constraint;
    else SolverFailed."""
    result = _solve(path, limits, bounds, v_warm, max_wall_time)
    broken = constraint_violations(path, limits, bounds, result.v) if result.success else []
    if result.success and not broken:
        return result.v, "nlp", result, []
    fallback = jerk_scaled(path, limits, bounds, v_warm)
    fb_broken = (constraint_violations(path, limits, bounds, fallback) if fallback is not None
                 else ["jerk above jerk_max even with every speed scaled down to v_min"])
    why = f"IPOPT status {result.status}" + (
        f", solution breaks: {broken[0]}" if broken else "")
    if fb_broken:
        field = next((f"robot.{name}" for name in ("alpha_max", "jerk_max")
                      if name in fb_broken[0]), None)
        raise SolverFailed(
            f"the timing NLP failed ({why}) and the fallback profile breaks a "
            f"constraint: {fb_broken[0]}", status=result.status, field=field)
    assert fallback is not None  # else fb_broken names the jerk
    used = "reachability" if limits.alpha_max is not None else "forward_backward"
    warning = (
        f"timing NLP did not solve ({why} after {result.iterations} iterations, "
        f"{result.solve_time:.3f} s); using the {used.replace('_', '-')} profile, which meets "
        "every constraint")
    return fallback, used, result, [warning]


def _unenforced_warnings(path: TimingPath, limits: TimingLimits, v: np.ndarray) -> list[str]:
    """What the closed form (v, omega, wheels and a_max only) leaves to chance, by name."""
    out = []
    a = segment_accelerations(path.ds, v)
    if limits.alpha_max is not None:
        alpha = float(np.max(np.abs(point_angular_accelerations(path, v, a))))
        out.append(f"options.timing = closed_form does not enforce robot.alpha_max = "
                   f"{limits.alpha_max} rad/s^2 (this plan reaches |alpha| = {alpha:.4g} "
                   "rad/s^2); use options.timing = nlp")
    if limits.jerk_max is not None and path.n > 1:
        jerk = float(np.max(np.abs(segment_jerks(node_segment_times(path.ds, v), a))))
        out.append(f"options.timing = closed_form does not enforce robot.jerk_max = "
                   f"{limits.jerk_max} m/s^3 (this plan reaches {jerk:.4g} m/s^3); use "
                   "options.timing = nlp")
    return out


def assign_time(
    path: TimingPath,
    limits: TimingLimits,
    *,
    method: str = "nlp",
    max_wall_time: float = 5.0,
) -> tuple[SpeedProfile, TimingReport, list[str]]:
    """Give the path's nodes speeds and times (docs/paper.md, steps 5 and 6, and the NLP).

    method "closed_form": the spatial speeds u (step 5, made exact between the nodes, see
    :mod:`.constraints`), or with a_max or fixed end speeds the forward-backward profile under
    u (the paper never enforces a_max, note 6), each segment timed by eq. (8) at its mean
    speed; it warns by name about an alpha_max or jerk_max it does not enforce. method "nlp":
    IPOPT, warm-started from the forward-backward profile (without alpha_max, where that is
    the optimum) or the reachability pass (:mod:`.reach`); if it fails or times out, that warm
    start when it meets every constraint (with a warning naming the solver status), else
    SolverFailed. max_wall_time: s, IPOPT's limit.

    The report always carries ``closed_form_duration`` (the closed-form method's profile timed
    by eq. (8)), ``nlp_duration`` (None only if the NLP failed) and
    ``max_relative_dt_deviation`` = max_i |dt_i - dt_cf_i| / dt_cf_i between the NLP's segment
    times and the closed form's; it is <= 1e-6 when neither a_max nor alpha_max is set (and
    with a_max alone too, the NLP optimum then being the forward-backward profile), and
    legitimately larger with alpha_max or jerk_max.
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

    t0 = time.perf_counter()
    try:
        v_warm = warm_start(path, limits, bounds, v_fb)
        warm_time = time.perf_counter() - t0
        v, used, result, warnings = _nlp_speeds(path, limits, bounds, v_warm, max_wall_time)
    except (SolverFailed, InvalidInput):
        if method == "nlp":
            raise
        # the closed form does not need the NLP's limits to hold: report no NLP duration
        v, used, result, warnings, warm_time = v_fb, "none", None, [], 0.0
    dt = node_segment_times(path.ds, v)
    nlp_duration = float(np.sum(dt)) if used == "nlp" else None
    deviation = float(np.max(np.abs(dt - dt_cf) / dt_cf)) if used == "nlp" else None
    if method == "closed_form":
        profile = SpeedProfile.from_speeds(path.ds, v_fb, dt_cf, method="closed_form",
                                           status="closed_form", iterations=0,
                                           solve_time=cf_time)
        report = TimingReport(
            method="closed_form", status="closed_form", iterations=0, points=path.n + 1,
            solve_time=cf_time, closed_form_duration=closed_form_duration,
            nlp_duration=nlp_duration, max_relative_dt_deviation=deviation,
        )
        return profile, report, _unenforced_warnings(path, limits, v_fb)

    assert result is not None
    solve_time = result.solve_time + warm_time
    profile = SpeedProfile.from_speeds(path.ds, v, dt, method=used, status=result.status,
                                       iterations=result.iterations, solve_time=solve_time)
    report = TimingReport(
        method=used, status=result.status, iterations=result.iterations, points=path.n + 1,
        solve_time=solve_time, closed_form_duration=closed_form_duration,
        nlp_duration=nlp_duration,
        max_relative_dt_deviation=float(np.max(np.abs(dt - dt_cf) / dt_cf)),
    )
    return profile, report, warnings
