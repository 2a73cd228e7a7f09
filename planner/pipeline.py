"""``plan(problem) -> Plan``: the only place that knows the order of the stages.

inflation (costmap) -> search (A* route) -> smoothing (spline fit, key points, collision
repair, curvature check) -> velocity (nodes and their speed limits) -> timing (closed form
and NLP) -> trajectory (samples at sample_dt). The stages from search to timing run per leg
(the route split at its rest points, :mod:`.legs`), and the legs are joined with turns on
the spot and dwells. Each stage's wall time and every warning are recorded in the report.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import cachetools
import numpy as np

from trackplan.planner import anyangle, legs, search, spline, timing, zones
from trackplan.planner import costmap as costmap_stage
from trackplan.planner.errors import (
    CurvatureInfeasible,
    HeadingUnreachable,
    InvalidInput,
    KeyPointRemoved,
    NoPath,
    PathCollision,
    PointBlocked,
    TrackplanError,
)
from trackplan.planner.problem import (
    Direction,
    KeyPointResult,
    Peaks,
    Plan,
    PlanOptions,
    PlanReport,
    Point,
    Pose,
    Problem,
    RobotLimits,
    TimingReport,
)
from trackplan.planner.trajectory import Trajectory, replay_errors, time_at_arc

# Timing is solved on one of a few standard node counts so each worker process reuses a
# handful of compiled NLP solvers instead of building one per path length.
STANDARD_NODE_COUNTS = (100, 200, 500, 1000, 2000, 3000, 5000)
# Nodes are spaced at most this many cells apart; the curvature between nodes is bounded
# densely (SmoothPath.kappa_abs_max_between), so spacing trades only timing resolution.
NODE_SPACING_CELLS = 2.0
# Eq. (8) times each segment as a circular arc; on a spline segment whose curvature changes
# by dkappa/ds the arc model's relative error is about (dkappa/ds * ds^2)^2 / 360. Keeping
# dkappa/ds * ds^2 below this bound keeps it under 2e-7, so the NLP-vs-closed-form check
# (max_relative_dt_deviation <= 1e-6) measures the timing, not the discretisation.
ARC_MODEL_BOUND = 8.5e-3
# The search keeps this many cells beyond the robot radius where the map allows, so the
# smoothing spline can cut the grid path's corners without coming closer than the radius.
SEARCH_MARGIN_CELLS = 2.0
# Around a key point where the route turns back, the any-angle route keeps this much of the
# grid route (the larger of: turn radii 1 / kappa_max, cells): the teardrop loop of radius
# 1.3 / kappa_max and the spur cut at 3 / kappa_max are found on the grid route's cells.
DEAD_END_REACH_TURNS = 8.0
DEAD_END_REACH_CELLS = 20.0
# The any-angle and spline stages compare clearances with the radius (plus a margin of a few
# cells at most: a corner hugging an obstacle, a clearance gradient); they are given the
# clearance capped this many cells beyond the radius (exact below), which in open space
# saves the search for a nearest obstacle metres away.
GEOMETRY_CLEARANCE_CAP_CELLS = 8.0
# The smoothed path reported to clients is sampled this many cells apart.
SMOOTHED_SPACING_CELLS = 1.0
# Tolerances of the self-consistency check (docs/paper.md, note 10): the open-loop replay of
# (v, omega) must land on the returned poses.
REPLAY_THETA_TOL = 0.01  # rad
REPLAY_POSITION_TOL = 1e-3  # fraction of the path length
# rad: a heading the path is held to counts as met within this (docs/api.md, PlanRequest)
HEADING_MET = 1e-3

_COSTMAP_CACHE_SIZE = 4
_COSTMAP_CACHE: cachetools.LRUCache = cachetools.LRUCache(maxsize=_COSTMAP_CACHE_SIZE)
_COSTMAP_LOCK = threading.Lock()


class _PlanRun:
    """What one call of :func:`plan` shares across its legs and alternatives: the wall time
    per stage name (s; ``run(name)`` times a stage), the search's margin mask and the A*
    results by segment (:class:`search.SegmentMemo`), so that the dead-end alternative and
    a leg fitted again with held headings do not search their segments again."""

    def __init__(self, problem: Problem) -> None:
        self.times: dict[str, float] = {}
        self.searches = search.SegmentMemo()
        self._problem = problem
        self._margins: dict[tuple[int, float], tuple[costmap_stage.Costmap, np.ndarray]] = {}
        self._start = time.perf_counter()

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0

    def finish(self) -> dict[str, float]:
        return {**self.times, "total": time.perf_counter() - self._start}

    def margin_mask(self, cmap: costmap_stage.Costmap, margin: float) -> np.ndarray:
        """bool (rows, cols): lethal, and also within ``margin`` m beyond the radius, except
        in a window a cell wider than the margin around each of the plan's route points
        (start, every key point, goal: so a point near a wall can leave the band, whichever
        leg it ends). One array per costmap and margin in a plan, so the segment memo can key
        by it."""
        kept = self._margins.get((id(cmap), margin))
        if kept is None:
            problem, grid = self._problem, self._problem.grid
            margin_cells = int(np.ceil(margin / grid.resolution)) + 1
            wide = cmap.distance < problem.robot.radius + margin
            points = np.array([(problem.start.x, problem.start.y),
                               *((p.x, p.y) for p in problem.key_points),
                               (problem.goal.x, problem.goal.y)], dtype=float)
            for row, col in grid.world_to_cell(points):
                r0, c0 = max(row - margin_cells, 0), max(col - margin_cells, 0)
                wide[r0:row + margin_cells + 1, c0:col + margin_cells + 1] = False
            wide |= cmap.lethal
            kept = self._margins[id(cmap), margin] = (cmap, wide)  # cmap held: its id stays
        return kept[1]


def build_costmap(grid, robot: RobotLimits, options: PlanOptions,
                  zone_set: zones.ZoneSet | None = None) -> costmap_stage.Costmap:
    """The inflated costmap of ``grid`` for this robot's planning radius (its radius, or its
    footprint's inscribed radius) and these band settings, with
    the zone set's BLOCKED zones blocked before inflation and its search layers
    (planner/zones.py)."""
    cmap = costmap_stage.inflate(
        zones.blocked_with_zones(grid.blocked(unknown_is_free=options.unknown_is_free),
                                 zone_set, grid),
        grid.resolution,
        robot.planning_radius,
        origin=grid.origin,
        inflation_radius=options.inflation_radius,
        cost_scaling=options.cost_scaling,
    )
    return zones.with_search_layers(cmap, zone_set, grid)


def costmap_key(robot: RobotLimits, options: PlanOptions,
                zone_set: zones.ZoneSet | None = None) -> tuple:
    """What besides the map decides the costmap: the cache key's robot, band and zone part."""
    return (robot.planning_radius, options.inflation_radius, options.cost_scaling,
            options.unknown_is_free, zones.zones_hash(zone_set))


def inflated_costmap(problem: Problem) -> costmap_stage.Costmap:
    """The problem's costmap, cached per (map content, :func:`costmap_key`).

    A small per-process LRU: repeated plans on one site map skip the distance transform.
    """
    key = (problem.grid.content_hash(),
           *costmap_key(problem.robot, problem.options, problem.zones))
    with _COSTMAP_LOCK:
        cached = _COSTMAP_CACHE.get(key)  # a hit refreshes its recency
        if cached is not None:
            return cached
    result = build_costmap(problem.grid, problem.robot, problem.options, problem.zones)
    with _COSTMAP_LOCK:
        _COSTMAP_CACHE[key] = result
    return result


def node_count(length: float, resolution: float, max_abs_dkappa: float = 0.0) -> int:
    """Number of timing segments N for a path of ``length`` m on a ``resolution`` m grid.

    The smallest standard count that puts nodes at most NODE_SPACING_CELLS cells apart and
    keeps the arc model of eq. (8) accurate where curvature changes fastest
    (``max_abs_dkappa``, 1/m^2; see ARC_MODEL_BOUND).
    """
    spacing = NODE_SPACING_CELLS * resolution
    if max_abs_dkappa > 0:
        spacing = min(spacing, (ARC_MODEL_BOUND / max_abs_dkappa) ** 0.5)
    wanted = length / spacing
    for n in STANDARD_NODE_COUNTS:
        if n >= wanted:
            return n
    return STANDARD_NODE_COUNTS[-1]


def _route_with_margin(problem: Problem, cmap: costmap_stage.Costmap,
                       key_xy: list[tuple[float, float]], margin: float,
                       run: _PlanRun) -> search.Route:
    """The A* route, kept ``margin`` m beyond the radius where the map allows
    (:meth:`_PlanRun.margin_mask`). Falls back to the radius alone when the margin closes a
    passage; the errors of that second search are the ones reported."""
    ends = ((problem.start.x, problem.start.y), (problem.goal.x, problem.goal.y))
    try:
        return search.route(problem.grid, run.margin_mask(cmap, margin), ends[0], ends[1],
                            key_xy, cost=cmap.step_cost,
                            max_expansions=problem.options.max_expansions,
                            directions=cmap.directions, memo=run.searches)
    except (PointBlocked, NoPath):
        return search.route(problem.grid, cmap.lethal, ends[0], ends[1], key_xy,
                            cost=cmap.step_cost, max_expansions=problem.options.max_expansions,
                            distance=cmap.distance, directions=cmap.directions,
                            memo=run.searches)


def _geometry_clearance(problem: Problem, cmap: costmap_stage.Costmap) -> anyangle.Clearance:
    """The costmap's clearance for the any-angle and spline stages, capped
    GEOMETRY_CLEARANCE_CAP_CELLS beyond the radius."""
    return functools.partial(cmap.clearance_at, cap=problem.robot.radius
                             + GEOMETRY_CLEARANCE_CAP_CELLS * problem.grid.resolution)


def _fit(problem: Problem, cmap: costmap_stage.Costmap, found: search.Route,
         key_xy: list[tuple[float, float]]) -> spline.SplineFit:
    """The spline stage on a route."""
    return spline.fit_path(
        found.xy, found.waypoint_index, np.asarray(key_xy, dtype=float).reshape(-1, 2),
        (problem.start.x, problem.start.y), (problem.goal.x, problem.goal.y),
        start_heading=problem.start.theta, goal_heading=problem.goal.theta,
        resolution=problem.grid.resolution, kappa_max=problem.robot.kappa_max,
        clearance=_geometry_clearance(problem, cmap), radius=problem.robot.radius,
        smoothing=problem.options.smoothing,
    )


def _sites(problem: Problem, cmap: costmap_stage.Costmap, found: search.Route,
           key_xy: list[tuple[float, float]]) -> search.Route | None:
    """The any-angle route of ``found`` as the fitter's sites (a Route with the same cells),
    or None when its corners cannot be sized clear."""
    robot = problem.robot
    exact = np.array([(problem.start.x, problem.start.y), *key_xy,
                      (problem.goal.x, problem.goal.y)], dtype=float)
    sites = anyangle.anyangle_route(
        found, exact, _geometry_clearance(problem, cmap), radius=robot.radius,
        resolution=problem.grid.resolution,
        # wider than v_max / omega_max buys no speed (omega_max * rho >= v_max there)
        largest_turn=max(robot.v_max / robot.omega_max, 1.0 / robot.kappa_max),
        smallest_turn=1.0 / robot.kappa_max,
        # around a dead end the spline stage's teardrop and spur logic reads the grid route
        dead_end_reach=max(DEAD_END_REACH_TURNS / robot.kappa_max,
                           DEAD_END_REACH_CELLS * problem.grid.resolution),
    )
    if sites is None or not zones.sites_follow_route(cmap, problem.grid, found.cells, sites.xy):
        return None
    return search.Route(cells=found.cells, xy=sites.xy, waypoint_index=sites.waypoint_index,
                        length=found.length, expansions=found.expansions)


def _geometry(problem: Problem, cmap: costmap_stage.Costmap, key_xy: list[tuple[float, float]],
              run: _PlanRun, warnings: list[str]) -> tuple[search.Route, spline.SplineFit]:
    """The grid route and the fitted path: the fit on the any-angle route first; if that
    route has no clear corners or its fit fails, the fit on the grid route itself, then on a
    grid route that keeps a turn radius of clearance. Returns (grid route, fit); the errors
    of the first grid fit are the ones raised when all fail."""
    robot, res = problem.robot, problem.grid.resolution
    with run("search"):
        found = _route_with_margin(problem, cmap, key_xy, SEARCH_MARGIN_CELLS * res, run)
    with run("anyangle"):
        sites = _sites(problem, cmap, found, key_xy)
    fit: spline.SplineFit | None = None
    if sites is not None:
        try:
            with run("smoothing"):
                fit = _fit(problem, cmap, sites, key_xy)
        except (CurvatureInfeasible, PathCollision):
            pass  # the grid route's own fit below decides
    if fit is not None and _passed(fit) == len(key_xy):
        return found, fit
    try:
        with run("smoothing"):
            grid_fit = _fit(problem, cmap, found, key_xy)
        # the any-angle route only ever adds: it must pass as many key points
        return found, (fit if fit is not None and _passed(fit) >= _passed(grid_fit)
                       else grid_fit)
    except (CurvatureInfeasible, PathCollision) as first:
        if fit is not None:
            return found, fit
        # A route hugging obstacles can leave a turn no room; search once more keeping a
        # turn radius (1 / kappa_max) of clearance where the map allows, and fit that.
        roomy_margin = max(1.0 / robot.kappa_max, 2 * SEARCH_MARGIN_CELLS * res)
        with run("search"):
            found = _route_with_margin(problem, cmap, key_xy, roomy_margin, run)
        try:
            with run("smoothing"):
                fit = _fit(problem, cmap, found, key_xy)
        except (CurvatureInfeasible, PathCollision):
            raise first from None
        warnings.append(
            f"the shortest route left no room to turn ({first}); planned on a route keeping "
            f"{roomy_margin:.2f} m more clearance instead"
        )
        return found, fit


def _passed(fit: spline.SplineFit) -> int:
    """How many key points ``fit`` passes."""
    return sum(k.status == "passed" for k in fit.key_points)


def _arc_model_dkappa(problem: Problem, path: spline.SmoothPath) -> float:
    """max |dkappa/ds| (1/m^2) of the path where eq. (8) must match the NLP to 1e-6, else 0.

    That check holds when only speed and turn-rate limits act (no a_max, no alpha_max); with
    either set the two timings legitimately differ and nodes need only the base spacing.
    """
    if (problem.robot.a_max is not None or problem.robot.alpha_max is not None
            or problem.robot.jerk_max is not None):
        return 0.0
    res = problem.grid.resolution
    probe = np.linspace(0.0, path.length, max(2, int(path.length / res) * 4))
    return float(np.max(np.abs(path.dkappa_ds(probe))))


def node_density(path: spline.SmoothPath, robot: RobotLimits,
                 resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """(s (m,) m, W (m,) s): the cumulative weight of the timing nodes along the path, the
    integral of 1 / v_max + 1 / u(s) with u the spatial speed limit (docs/paper.md, step 5),
    and with alpha_max also sqrt(alpha_max / |dkappa/ds|), clipped to [v_min, v_max].

    Between nodes b = v^2 is linear, so where the limit dips (tight turns, where the robot is
    slow) the nodes must be close to follow it, while on straight runs they may be far apart.
    Equal steps of W put nodes evenly in time where u binds and evenly in length on straights
    (half the time-optimal spacing there: the 1 / v_max term)."""
    s = np.linspace(0.0, path.length, max(3, int(path.length / resolution) * 4 + 1))
    _, _, _, kappa, dkappa = path.evaluate_with_slope(s)
    with np.errstate(divide="ignore"):
        u = np.minimum(robot.v_max, robot.omega_max / np.abs(kappa))
        if robot.alpha_max is not None:
            # at constant speed alpha = dkappa/ds v^2: where kappa changes fast alpha_max
            # slows the robot as omega_max does in tight turns
            u = np.minimum(u, np.sqrt(robot.alpha_max / np.abs(dkappa)))
    u = np.clip(u, robot.v_min, robot.v_max)
    w = 1.0 / robot.v_max + 1.0 / u
    steps = 0.5 * (w[1:] + w[:-1]) * np.diff(s)
    return s, np.concatenate([[0.0], np.cumsum(steps)])


def timing_nodes(s: np.ndarray, weight: np.ndarray, n: int) -> np.ndarray:
    """(n + 1,) arc lengths, m, of n timing segments with equal steps of the cumulative
    weight (s, weight from :func:`node_density`)."""
    nodes = np.interp(np.linspace(0.0, weight[-1], n + 1), weight, s)
    nodes[0], nodes[-1] = s[0], s[-1]
    return nodes


def _check_distinct_ends(problem: Problem) -> None:
    dist = np.hypot(problem.goal.x - problem.start.x, problem.goal.y - problem.start.y)
    if not problem.key_points and dist < 1e-3:
        raise InvalidInput(
            f"the goal at ({problem.goal.x:.3f}, {problem.goal.y:.3f}) coincides with the start "
            "(closer than 1 mm) and there are no key points: there is no path to time",
            field="goal",
        )


def plan(problem: Problem, *, costmap: costmap_stage.Costmap | None = None) -> Plan:
    """Plan a timed, trackable trajectory for ``problem``.

    ``costmap`` may be passed by callers that cache inflation themselves (the service caches
    per stored map; it must be built for ``problem.zones``, see :func:`build_costmap`);
    otherwise :func:`inflated_costmap` is used.
    The route is split into legs at its rest points and joined with turns on the spot and
    dwells (:mod:`.legs`); a key point at a dead end is served by stopping and turning when
    that is faster than the loop (both are planned and timed), or when no plan passes it
    without turning on the spot.
    Raises the ``planner.errors`` exceptions of the stages. A robot with a footprint is
    planned as the disc of its inscribed radius and checked with the polygon
    (``planner/footprint_plan.py``).
    """
    if problem.robot.footprint is not None:
        from trackplan.planner.footprint_plan import plan_with_footprint

        return plan_with_footprint(problem, plan, costmap=costmap)
    _check_distinct_ends(problem)
    zones.check_problem(problem)
    run = _PlanRun(problem)
    with run("inflation"):
        cmap = costmap if costmap is not None else inflated_costmap(problem)
    split = legs.split(problem)
    _check_rests(problem, split)
    if len(split) > 1:
        with run("search"):
            _check_route(problem, cmap, run)
    best = _plan_through_dead_ends(problem, cmap, split, run)
    strict = [k for k in best.key_points if k.status == "removed"]
    if problem.options.strict_key_points and strict:
        i = best.key_points.index(strict[0])
        raise KeyPointRemoved(
            f"key_points[{i}] at ({strict[0].x:.3f}, {strict[0].y:.3f}) would be removed (the "
            f"path misses it by {strict[0].deviation:.3f} m: "
            f"{_removal_reason(best.warnings, i)}) and options.strict_key_points is set",
            index=i)
    return _finish(problem, best, run)


def _plan_through_dead_ends(problem: Problem, cmap: costmap_stage.Costmap,
                            split: list[legs.Leg], run: _PlanRun) -> _Planned:
    """The legs planned, and where the route turns back at a key point (a dead end) and the
    robot may stop and turn there, also planned stopping and turning there: the faster of
    the two. When the plan that drives through fails (no loop fits and giving the point up
    leaves no path, or it collides), the plan that stops and turns is the answer, with a
    warning; when that fails too, the first error stands."""
    try:
        best = _plan_legs(problem, cmap, split, run)
    except (CurvatureInfeasible, PathCollision) as first:
        dead = _route_dead_ends(problem, cmap, split, run)
        if not dead:
            raise
        try:
            turn = _plan_legs(problem, cmap, legs.split(problem, dead), run)
        except TrackplanError:
            raise first from None
        names = ", ".join(f"key_points[{i}]" for i in dead)
        note = (f"{names}: the route turns back there (a dead end) and no path passes it "
                f"without turning on the spot ({first}): the plan stops and turns there")
        return dataclasses.replace(turn, warnings=(*turn.warnings, note))
    if best.dead_ends:  # found only where the robot may stop and turn
        try:
            other = _plan_legs(problem, cmap, legs.split(problem, best.dead_ends), run)
        except TrackplanError:
            pass  # stopping there is an offer: the plan that drives through stands
        else:
            best = _dead_end_choice(best, other)
    return best


def _may_turn(problem: Problem) -> bool:
    """Whether the robot may stop and turn on the spot at a key point: allowed, and it has
    the acceleration limits a rest and a turn need."""
    robot = problem.robot
    return (problem.options.rotate_in_place and robot.a_max is not None
            and robot.alpha_max is not None)


def _route_dead_ends(problem: Problem, cmap: costmap_stage.Costmap, split: list[legs.Leg],
                     run: _PlanRun) -> tuple[int, ...]:
    """The inner key points where the legs' grid routes turn back (the run's memo has
    searched them), where the robot may stop and turn there; () where it may not."""
    if not _may_turn(problem):
        return ()
    margin = SEARCH_MARGIN_CELLS * problem.grid.resolution
    dead: list[int] = []
    for leg in split:
        if not leg.inner:
            continue
        sub = _leg_problem(problem, leg, (None, None), False)
        found = _route_with_margin(sub, cmap, [(p.x, p.y) for p in sub.key_points], margin, run)
        dead += [leg.inner[q] for q in legs.dead_ends(found.xy, found.waypoint_index,
                                                      _spur_gap(problem))]
    return tuple(dead)


@dataclass(frozen=True, eq=False)
class _LegPlan:
    """One leg's stages: its grid route, fit, timing nodes, limits, profile and report;
    ``reverse`` whether it is driven backwards (decided after all legs are fitted when it
    may go either way)."""

    leg: legs.Leg
    found: search.Route
    fit: spline.SplineFit
    s_nodes: np.ndarray
    nodes: timing.TimingPath
    limits: timing.TimingLimits
    profile: timing.SpeedProfile
    report: TimingReport
    reverse: bool | None


@dataclass(frozen=True, eq=False)
class _Planned:
    """The legs planned and joined: the trajectory, every key point's result, warnings, the
    legs, the turning and dwell time (s), and the inner key points found at dead ends."""

    trajectory: Trajectory
    key_points: tuple[KeyPointResult, ...]
    warnings: tuple[str, ...]
    legs: tuple[_LegPlan, ...]
    resting: float
    turns: int
    dead_ends: tuple[int, ...]


def _check_rests(problem: Problem, split: list[legs.Leg]) -> None:
    """InvalidInput naming the field when a rest point cannot be served: resting needs an
    acceleration limit; directions are resolved (DirectionConflict)."""
    for leg in split:
        legs.leg_direction(leg)
    if problem.robot.a_max is None and len(split) > 1:
        i = split[0].end_key
        assert i is not None
        p = problem.key_points[i]
        what = ("theta" if p.theta is not None else "approach" if p.approach is not None
                else "dwell" if p.dwell > 0 else "stop")
        raise InvalidInput(
            f"key_points[{i}].{what}: the robot comes to rest there, which needs robot.a_max "
            "(null is the paper's unbounded model, which never stops)",
            field=f"key_points[{i}].{what}")


def _check_route(problem: Problem, cmap: costmap_stage.Costmap, run: _PlanRun) -> None:
    """The whole route's search, so that a blocked point or a leg without a path is named
    as the problem numbers them before the legs are planned one by one (the legs then find
    their segments in the run's memo)."""
    _route_with_margin(problem, cmap, [(p.x, p.y) for p in problem.key_points],
                       SEARCH_MARGIN_CELLS * problem.grid.resolution, run)


def _dead_end_choice(loop: _Planned, turn: _Planned) -> _Planned:
    """The faster of a plan that loops through (or gives up) its dead-end key points and one
    that stops and turns on the spot there; the one passing more key points first."""
    def passed(p: _Planned) -> int:
        return sum(k.status == "passed" for k in p.key_points)

    pick_turn = (passed(turn), -turn.trajectory.duration) > (passed(loop),
                                                                -loop.trajectory.duration)
    names = ", ".join(f"key_points[{i}]" for i in loop.dead_ends)
    note = (f"{names}: the route turns back there (a dead end); stopping and turning on the "
            f"spot takes {turn.trajectory.duration:.3f} s in all, passing it without turning "
            f"on the spot {loop.trajectory.duration:.3f} s"
            + (f" and misses {passed(turn) - passed(loop)} key point(s)"
               if passed(turn) > passed(loop) else "")
            + f": the plan {'stops and turns' if pick_turn else 'drives through'}")
    chosen = turn if pick_turn else loop
    return dataclasses.replace(chosen, warnings=(*chosen.warnings, note))


def _removal_reason(warnings: tuple[str, ...], i: int) -> str:
    """The removal warning of key point i, or a generic reason."""
    for w in warnings:
        if f"key_points[{i}]" in w and "removed" in w:
            return w
    return "the curvature limit"


def _finish(problem: Problem, planned: _Planned, run: _PlanRun) -> Plan:
    """The Plan of the joined legs, its report aggregated over them (durations add up, the
    worst leg's deviation, turns and dwells counted in the durations)."""
    robot, res = problem.robot, problem.grid.resolution
    trajectory = planned.trajectory
    warnings = [*planned.warnings, *_replay_warnings(trajectory)]
    with run("trajectory"):
        smoothed = np.concatenate([lp.fit.path.dense(SMOOTHED_SPACING_CELLS * res)
                                   for lp in planned.legs])
        warnings.extend(zones.check_plan(problem, trajectory, smoothed))
    grid_path = np.concatenate([lp.found.xy if j == 0 else lp.found.xy[1:]
                                for j, lp in enumerate(planned.legs)])
    first = planned.legs[0]
    start_speed, end_speed = problem.options.boundary_speeds(robot)
    limits = dataclasses.replace(first.limits, start_speed=start_speed, end_speed=end_speed)
    report = PlanReport(
        length=float(sum(lp.fit.path.length for lp in planned.legs)),
        duration=trajectory.duration,
        max_abs_kappa=float(np.max(np.abs(trajectory.kappa))),
        kappa_max=robot.kappa_max,
        timing=_timing_report([lp.report for lp in planned.legs], planned.resting),
        stage_times=run.finish(),
        warnings=tuple(warnings),
        limits=limits.as_dict(),
        peaks=_peaks(planned, robot),
    )
    return Plan(trajectory=trajectory, grid_path=grid_path, smoothed=smoothed,
                key_points=planned.key_points, report=report)


def _timing_report(reports: list[TimingReport], resting: float) -> TimingReport:
    """One report for the legs' timings: counts and durations add up (the turning and dwell
    time ``resting`` s counted in both durations), the worst leg's deviation; method and
    status those of the first leg that differs from the first (a fallback shows)."""
    odd = next((r for r in reports if (r.method, r.status) != (reports[0].method,
                                                               reports[0].status)), reports[0])
    nlp = [r.nlp_duration for r in reports]
    dev = [r.max_relative_dt_deviation for r in reports]
    return TimingReport(
        method=odd.method, status=odd.status,
        iterations=sum(r.iterations for r in reports), points=sum(r.points for r in reports),
        solve_time=sum(r.solve_time for r in reports),
        closed_form_duration=sum(r.closed_form_duration for r in reports) + resting,
        nlp_duration=None if None in nlp else sum(nlp) + resting,  # type: ignore[arg-type]
        max_relative_dt_deviation=None if None in dev else max(dev),  # type: ignore[type-var]
    )


def _peaks(planned: _Planned, robot: RobotLimits) -> Peaks:
    """The largest values over the legs' timing models and the turns on the spot (alpha up
    to alpha_max, the wheels at the turn's peak rate)."""
    peaks = [timing.profile_peaks(lp.nodes, lp.limits, lp.profile) for lp in planned.legs]
    turn_alpha = robot.alpha_max if planned.turns and robot.alpha_max is not None else 0.0
    wheel = None
    if robot.wheel_speed_max is not None:
        assert robot.wheel_radius is not None and robot.track_width is not None
        omega = float(np.max(np.abs(planned.trajectory.omega[
            planned.trajectory.motion == legs.TURN]), initial=0.0))  # type: ignore[index]
        wheel = max([p.wheel_speed or 0.0 for p in peaks]
                    + [omega * 0.5 * robot.track_width / robot.wheel_radius])
    return Peaks(a=max(p.a for p in peaks), alpha=max([p.alpha for p in peaks] + [turn_alpha]),
                 jerk=max(p.jerk for p in peaks), wheel_speed=wheel)


def _plan_legs(problem: Problem, cmap: costmap_stage.Costmap, split: list[legs.Leg],
               run: _PlanRun) -> _Planned:
    """Every leg through the stages, in order (without turning on the spot a leg starts with
    the heading the last one ended with), their directions, and the joined trajectory."""
    warnings: list[str] = []
    planned: list[_LegPlan] = []
    heading: float | None = None
    for leg in split:
        lp = _plan_leg(problem, cmap, leg, heading, run, warnings)
        planned.append(lp)
        heading = None if lp.reverse is None else _tangents(lp)[1] + math.pi * lp.reverse
    reverse = _directions(problem, planned)
    planned = [dataclasses.replace(lp, reverse=rev) for lp, rev in zip(planned, reverse,
                                                                        strict=True)]
    with run("trajectory"):
        pieces, drive_times, resting, turns = _pieces(problem, planned)
        trajectory = legs.join(pieces, problem.options.sample_dt)
    may_turn = _may_turn(problem)
    dead = [lp.leg.inner[q] for lp in planned if may_turn
            for q in legs.dead_ends(lp.found.xy, lp.found.waypoint_index,
                                    _spur_gap(problem))]
    return _Planned(trajectory=trajectory,
                    key_points=_key_point_results(problem, planned, drive_times),
                    warnings=tuple(warnings), legs=tuple(planned), resting=resting,
                    turns=turns, dead_ends=tuple(dead))


def _spur_gap(problem: Problem) -> float:
    """m: lanes closer than this make a dead end (the spline stage's rule: a U-turn of radius
    1 / kappa_max, at least 3 cells)."""
    return max(3.0 * problem.grid.resolution, 2.0 / problem.robot.kappa_max)


def _tangents(lp: _LegPlan) -> tuple[float, float]:
    """The leg path's tangent (rad) at its start and its end."""
    theta = lp.fit.path.evaluate(np.array([0.0, lp.fit.path.length]))[2]
    return float(theta[0]), float(theta[1])


def _leg_ends(problem: Problem, leg: legs.Leg
              ) -> tuple[Pose | Point, Pose | Point, float | None, float | None]:
    """(start point, end point, start speed, end speed) of a leg: a Pose or Point each, and
    m/s or None; the robot is at rest at every rest point."""
    start_speed, end_speed = problem.options.boundary_speeds(problem.robot)
    a = problem.start if leg.start_key is None else problem.key_points[leg.start_key]
    b = problem.goal if leg.end_key is None else problem.key_points[leg.end_key]
    return (a, b, start_speed if leg.start_key is None else 0.0,
            end_speed if leg.end_key is None else 0.0)


def _heading_field(problem: Problem, leg: legs.Leg, end: int) -> str:
    key = leg.start_key if end == 0 else leg.end_key
    if key is None:
        return "start.theta" if end == 0 else "goal.theta"
    return (f"key_points[{key}].theta" if problem.key_points[key].theta is not None
            else f"key_points[{key}]")


def _plan_leg(problem: Problem, cmap: costmap_stage.Costmap, leg: legs.Leg,
              arriving: float | None, run: _PlanRun, warnings: list[str]) -> _LegPlan:
    """One leg through the stages. Where the robot may turn on the spot (allowed, and at
    rest) its end headings are free; elsewhere the fit is held to them (the heading the robot
    arrives with, ``arriving`` rad, at a rest point without its own) and HeadingUnreachable
    when it cannot meet them. A leg that may go either way and is held is tried forward,
    then in reverse."""
    a, b, v0, v1 = _leg_ends(problem, leg)
    if math.hypot(b.x - a.x, b.y - a.y) < 1e-3 and not leg.inner:
        where = "the start" if leg.start_key is None else f"key_points[{leg.start_key}]"
        field = "goal" if leg.end_key is None else f"key_points[{leg.end_key}]"
        raise InvalidInput(f"{field} at ({b.x:.3f}, {b.y:.3f}) coincides with {where} (closer "
                           "than 1 mm): there is no leg to drive between them", field=field)
    rotate = problem.options.rotate_in_place
    want0 = a.theta if a.theta is not None or leg.start_key is None else arriving
    held = (None if rotate and v0 == 0 else want0, None if rotate and v1 == 0 else b.theta)
    direction = legs.leg_direction(leg)
    tries = {"forward": [False], "reverse": [True], "any": [False, True]}[direction]
    undecided = direction == "any" and held == (None, None)
    for n, rev in enumerate(tries[:1] if undecided else tries):
        own: list[str] = []
        try:
            lp = _leg_stages(problem, _leg_problem(problem, leg, held, rev), cmap, leg, held,
                             None if undecided else rev, run, own)
        except HeadingUnreachable:
            if n == len(tries) - 1:
                raise
            continue
        if rotate and lp.reverse is not None:
            lp, own = _held_if_faster(problem, cmap, lp, own, (want0, b.theta), run)
        warnings.extend(own)
        return lp
    raise AssertionError("unreachable")  # pragma: no cover


def _leg_problem(problem: Problem, leg: legs.Leg, held: tuple[float | None, float | None],
                 reverse: bool) -> Problem:
    """The sub-problem of one leg: its ends, the key points it passes, its boundary speeds,
    the ``held`` robot headings (rad or None) as the path's (+ pi in reverse)."""
    a, b, v0, v1 = _leg_ends(problem, leg)
    flip = math.pi if reverse else 0.0
    return Problem(
        grid=problem.grid,
        start=Pose(a.x, a.y, None if held[0] is None else held[0] + flip),
        goal=Pose(b.x, b.y, None if held[1] is None else held[1] + flip),
        key_points=tuple(Point(problem.key_points[i].x, problem.key_points[i].y)
                         for i in leg.inner),
        robot=problem.robot,
        options=dataclasses.replace(problem.options, start_speed=v0, end_speed=v1),
        zones=problem.zones)


# A heading closer than this to the free path's tangent is also tried held in the path, which
# may be faster than turning to it on the spot; a larger one would bend the path into a loop.
HOLD_TRY_ANGLE = math.pi / 2


def _held_if_faster(problem: Problem, cmap: costmap_stage.Costmap, free: _LegPlan,
                    own: list[str], wanted: tuple[float | None, float | None],
                    run: _PlanRun) -> tuple[_LegPlan, list[str]]:
    """The leg with its end headings (``wanted``: the robot's, rad or None) held in the path
    where they are within HOLD_TRY_ANGLE of the free path's tangent, when that meets them and
    is faster than the free leg with its turns on the spot; else ``free`` (with ``own``, its
    warnings)."""
    rev = bool(free.reverse)
    tangents = _tangents(free)
    diffs: list[float | None] = [None if w is None else legs.wrap(w - t - (math.pi if rev
                                                                              else 0.0))
                                 for w, t in zip(wanted, tangents, strict=True)]
    tried = [w if d is not None and legs.HEADING_TOL <= abs(d) < HOLD_TRY_ANGLE else None
             for w, d in zip(wanted, diffs, strict=True)]
    hold = (tried[0], tried[1])
    if hold == (None, None):
        return free, own
    robot = problem.robot
    if robot.alpha_max is None:
        return free, own  # no turns to save: the turn itself needs alpha_max

    def turns(ds: list[float | None]) -> float:
        assert robot.alpha_max is not None
        return sum(legs.turn_time(d, legs.turn_rate_limit(robot), robot.alpha_max)
                   for d in ds if d is not None)

    mine: list[str] = []
    try:
        held = _leg_stages(problem, _leg_problem(problem, free.leg, hold, rev), cmap, free.leg,
                           hold, rev, run, mine)
    except TrackplanError:
        return free, own  # holding is an offer: the free leg stands
    flip = math.pi if rev else 0.0
    left = [None if h is not None or w is None else legs.wrap(w - t - flip)
            for h, w, t in zip(hold, wanted, _tangents(held), strict=True)]
    if held.profile.duration + turns(left) < free.profile.duration + turns(diffs):
        return held, mine
    return free, own


def _leg_stages(problem: Problem, sub: Problem, cmap: costmap_stage.Costmap, leg: legs.Leg,
                held: tuple[float | None, float | None], reverse: bool | None,
                run: _PlanRun, warnings: list[str]) -> _LegPlan:
    """The stages on a leg's sub-problem ``sub``; its warnings and errors renumbered to the
    problem's key points; HeadingUnreachable where a ``held`` heading (rad, the robot's) is
    not met to 1e-3 rad."""
    own: list[str] = []
    try:
        found, fit = _geometry(sub, cmap, [(p.x, p.y) for p in sub.key_points], run, own)
    except PointBlocked as exc:
        raise legs.renumbered_error(exc, leg) from None
    ends = fit.path.evaluate(np.array([0.0, fit.path.length]))[2]
    flip = math.pi if reverse else 0.0
    cusp = _cusp(fit.path, problem.grid.resolution) if held != (None, None) else 0.0
    for end, want in enumerate(held):
        if want is None:
            continue
        diff = legs.wrap(float(ends[end]) + flip - want)
        if abs(diff) <= HEADING_MET and abs(cusp) > HEADING_MET:
            diff = cusp  # met only by a cusp, where the curve's tangent flips: not driveable
        if abs(diff) > HEADING_MET:
            field = _heading_field(problem, leg, end)
            raise HeadingUnreachable(
                f"{field}: the path cannot meet the heading {want:.4f} rad there under "
                f"kappa_max {problem.robot.kappa_max:.4g} 1/m (its tangent there differs by "
                f"{diff:.4f} rad) and the robot may not turn on the spot (options."
                "rotate_in_place false, or it is moving there); allow turning on the spot, "
                "leave the heading free or move the point", field=field, difference=diff)
    own.extend(fit.warnings)
    s_nodes, nodes, limits, profile, report = _time_path(sub, fit.path, run, own)
    warnings.extend(legs.renumber(w, leg.inner) for w in own)
    return _LegPlan(leg=leg, found=found, fit=fit, s_nodes=s_nodes, nodes=nodes, limits=limits,
                    profile=profile, report=report, reverse=reverse)


def _cusp(path: spline.SmoothPath, resolution: float) -> float:
    """The largest turn (rad) of the path's tangent that its curvature does not account for
    (a cusp, where a fit held to a heading against the route reverses on itself); ~0 on a
    driveable path."""
    s = np.linspace(0.0, path.length, max(3, int(path.length / resolution) * 8 + 1))
    _, _, theta, kappa = path.evaluate(s)
    jump = np.diff(theta) - 0.5 * (kappa[1:] + kappa[:-1]) * np.diff(s)
    return float(jump[np.argmax(np.abs(jump))])


def _time_path(problem: Problem, path: spline.SmoothPath, run: _PlanRun,
               warnings: list[str]) -> tuple[np.ndarray, timing.TimingPath,
                                             timing.TimingLimits, timing.SpeedProfile,
                                             TimingReport]:
    """The velocity and timing stages on ``path``: (node arc lengths (N+1,) m, TimingPath,
    TimingLimits, SpeedProfile, TimingReport)."""
    robot, grid, opts = problem.robot, problem.grid, problem.options
    with run("velocity"):
        s_dense, weight = node_density(path, robot, grid.resolution)
        # the widest step (on straights, weight 2 / v_max per m) must stay within the spacing
        # node_count allows: count the path as the length the weights make it
        n = node_count(0.5 * robot.v_max * float(weight[-1]), grid.resolution,
                       _arc_model_dkappa(problem, path))
        if robot.a_max is None:
            # Without an acceleration limit the speed follows u(s) from node to node: nodes
            # crowded into a dip make the drop within one sample too sharp for the samples
            # to replay (drift warnings), for under 0.03 % of time. Evenly spaced, as many.
            weight = s_dense
        s_nodes = timing_nodes(s_dense, weight, n)
        nodes = zones.cap_timing_path(problem, path,
                                      timing.TimingPath.from_curve(path, s_nodes))
        start_speed, end_speed = opts.boundary_speeds(robot)
        limits = timing.TimingLimits.from_robot(robot, start_speed=start_speed,
                                                end_speed=end_speed)
    with run("timing"):
        profile, report, timing_warnings = timing.assign_time(
            nodes, limits, method=opts.timing, max_wall_time=opts.nlp_max_wall_time)
        warnings.extend(timing_warnings)
    return s_nodes, nodes, limits, profile, report


def _directions(problem: Problem, planned: list[_LegPlan]) -> list[bool]:
    """Whether each leg is driven in reverse: as decided, or for the legs that may go either
    way the choice with the least turning on the spot (:func:`legs.choose_reverse`)."""
    if all(lp.reverse is not None for lp in planned):
        return [bool(lp.reverse) for lp in planned]
    allowed: list[Direction] = ["any" if lp.reverse is None else
                                "reverse" if lp.reverse else "forward" for lp in planned]
    headings = [problem.start.theta,
                *(problem.key_points[lp.leg.end_key].theta for lp in planned[:-1]
                  if lp.leg.end_key is not None),
                problem.goal.theta]
    robot = problem.robot
    rate, alpha = legs.turn_rate_limit(robot), robot.alpha_max

    def cost(angle: float) -> float:
        return (legs.turn_time(angle, rate, alpha) if alpha is not None
                else abs(angle) / rate)

    return legs.choose_reverse([_tangents(lp) for lp in planned], allowed, headings, cost)


def _turn(problem: Problem, x: float, y: float, heading: float, target: float, s0: float,
          what: str) -> legs.RestPiece | None:
    """The turn on the spot from ``heading`` to the heading equal to ``target`` mod 2 pi
    nearest it (None below HEADING_TOL); InvalidInput without robot.alpha_max."""
    angle = legs.wrap(target - heading)
    if abs(angle) < legs.HEADING_TOL:
        return None
    robot = problem.robot
    if robot.alpha_max is None:
        raise InvalidInput(
            f"turning on the spot at {what} (by {angle:.4f} rad) needs robot.alpha_max (null is "
            "the paper's unbounded model); give one or set options.rotate_in_place false",
            field="robot.alpha_max")
    return legs.RestPiece(x, y, heading, s0,
                          turn=legs.Turn(angle, legs.turn_rate_limit(robot), robot.alpha_max))


def _pieces(problem: Problem, planned: list[_LegPlan]
            ) -> tuple[list[legs.DrivePiece | legs.RestPiece], list[tuple[float, float]], float,
                       int]:
    """The legs, turns and dwells in driving order: (pieces, per leg its (start, end) time
    s, the time spent at rest between the legs s, the number of turns on the spot)."""
    pieces: list[legs.DrivePiece | legs.RestPiece] = []
    drive_times: list[tuple[float, float]] = []
    clock = s0 = 0.0
    x, y = problem.start.x, problem.start.y
    heading = problem.start.theta
    for j, lp in enumerate(planned):
        t0, t1 = _tangents(lp)
        rev = bool(lp.reverse)
        h0 = t0 + (math.pi if rev else 0.0)
        if heading is None:
            heading = h0
        where = "the start" if lp.leg.start_key is None else f"key_points[{lp.leg.start_key}]"
        turn = _turn(problem, x, y, heading, h0, s0, where) if _can_turn(lp, 0, problem) \
            else None
        if turn is not None:
            pieces.append(turn)
            clock += turn.duration
            heading += turn.turn.angle  # type: ignore[union-attr]
        shift = 2.0 * math.pi * round((heading - h0) / (2.0 * math.pi))
        drive = legs.DrivePiece(lp.fit.path, lp.s_nodes, lp.profile.t, lp.profile.v,
                                lp.profile.a, rev, shift, s0)
        pieces.append(drive)
        drive_times.append((clock, clock + drive.duration))
        clock += drive.duration
        s0 += lp.fit.path.length
        heading = t1 + (math.pi if rev else 0.0) + shift
        x, y = (float(c[0]) for c in lp.fit.path.evaluate(np.array([lp.fit.path.length]))[:2])
        end = problem.goal if lp.leg.end_key is None else problem.key_points[lp.leg.end_key]
        where = "the goal" if lp.leg.end_key is None else f"key_points[{lp.leg.end_key}]"
        if end.theta is not None and _can_turn(lp, 1, problem):
            turn = _turn(problem, x, y, heading, end.theta, s0, where)
            if turn is not None:
                pieces.append(turn)
                clock += turn.duration
                heading += turn.turn.angle  # type: ignore[union-attr]
        dwell = getattr(end, "dwell", 0.0)
        if j < len(planned) - 1 and dwell > 0:
            pieces.append(legs.RestPiece(x, y, heading, s0, hold=dwell))
            clock += dwell
    resting = clock - sum(b - a for a, b in drive_times)
    turns = sum(isinstance(p, legs.RestPiece) and p.turn is not None for p in pieces)
    return pieces, drive_times, resting, turns


def _can_turn(lp: _LegPlan, end: int, problem: Problem) -> bool:
    """Whether the robot may turn on the spot at the leg's start (end 0) or end (1): allowed,
    and at rest there."""
    if not problem.options.rotate_in_place:
        return False
    return float(lp.profile.v[0 if end == 0 else -1]) == 0.0


def _key_point_results(problem: Problem, planned: list[_LegPlan],
                       drive_times: list[tuple[float, float]]) -> tuple[KeyPointResult, ...]:
    """Every key point's fate with its arrival and departure times (s): a rest point is
    reached at its leg's end and left when the next leg starts; a point driven through is
    passed at the time its arc length is reached (a removed one at its closest point's)."""
    out: dict[int, KeyPointResult] = {}
    for j, lp in enumerate(planned):
        prof = lp.profile
        for q, k in enumerate(lp.fit.key_points):
            t = drive_times[j][0] + float(time_at_arc(prof.t, lp.s_nodes, prof.v, prof.a,
                                                      np.array([k.s]))[0])
            out[lp.leg.inner[q]] = KeyPointResult(x=k.x, y=k.y, status=k.status,
                                                  deviation=k.deviation, arrival=t,
                                                  departure=t)
        i = lp.leg.end_key
        if i is not None:
            p = problem.key_points[i]
            ex, ey = (float(c[0]) for c in lp.fit.path.evaluate(
                np.array([lp.fit.path.length]))[:2])
            out[i] = KeyPointResult(x=p.x, y=p.y, status="passed",
                                    deviation=math.hypot(ex - p.x, ey - p.y),
                                    arrival=drive_times[j][1],
                                    departure=drive_times[j + 1][0])
    return tuple(out[i] for i in range(len(problem.key_points)))


def _replay_warnings(trajectory: Trajectory) -> list[str]:
    """A warning when open-loop replay of (v, omega) drifts from the returned poses."""
    theta_err, pos_err = replay_errors(trajectory)
    tol = REPLAY_POSITION_TOL * max(trajectory.length, 1e-9)
    if theta_err <= REPLAY_THETA_TOL and pos_err <= tol:
        return []
    return [
        f"open-loop replay of (v, omega) drifts {pos_err:.4f} m and {theta_err:.4f} rad from "
        f"the returned poses (tolerances {tol:.4f} m, {REPLAY_THETA_TOL} rad); use a smaller "
        "options.sample_dt"
    ]
