"""``plan(problem) -> Plan``: the only place that knows the order of the stages.

inflation (costmap) -> search (A* route) -> smoothing (spline fit, key points, collision
repair, curvature check) -> velocity (nodes and their speed limits) -> timing (closed form
and NLP) -> trajectory (samples at sample_dt). Each stage's wall time and every warning
are recorded in the report.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import cachetools
import numpy as np

from trackplan.planner import anyangle, search, spline, timing, zones
from trackplan.planner import costmap as costmap_stage
from trackplan.planner.errors import (
    CurvatureInfeasible,
    InvalidInput,
    NoPath,
    PathCollision,
    PointBlocked,
)
from trackplan.planner.problem import (
    KeyPointResult,
    Plan,
    PlanOptions,
    PlanReport,
    Problem,
    RobotLimits,
)
from trackplan.planner.trajectory import Trajectory, arc_positions, replay_errors, sample_times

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
# The smoothed path reported to clients is sampled this many cells apart.
SMOOTHED_SPACING_CELLS = 1.0
# Tolerances of the self-consistency check (docs/paper.md, note 10): the open-loop replay of
# (v, omega) must land on the returned poses.
REPLAY_THETA_TOL = 0.01  # rad
REPLAY_POSITION_TOL = 1e-3  # fraction of the path length

_COSTMAP_CACHE_SIZE = 4
_COSTMAP_CACHE: cachetools.LRUCache = cachetools.LRUCache(maxsize=_COSTMAP_CACHE_SIZE)
_COSTMAP_LOCK = threading.Lock()


class _StageTimer:
    """Accumulates wall time per stage name, s."""

    def __init__(self) -> None:
        self.times: dict[str, float] = {}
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


def build_costmap(grid, robot: RobotLimits, options: PlanOptions,
                  zone_set: zones.ZoneSet | None = None) -> costmap_stage.Costmap:
    """The inflated costmap of ``grid`` for this robot radius and these band settings, with
    the zone set's BLOCKED zones blocked before inflation and its search layers
    (planner/zones.py)."""
    cmap = costmap_stage.inflate(
        zones.blocked_with_zones(grid.blocked(unknown_is_free=options.unknown_is_free),
                                 zone_set, grid),
        grid.resolution,
        robot.radius,
        origin=grid.origin,
        inflation_radius=options.inflation_radius,
        cost_scaling=options.cost_scaling,
    )
    return zones.with_search_layers(cmap, zone_set, grid)


def costmap_key(robot: RobotLimits, options: PlanOptions,
                zone_set: zones.ZoneSet | None = None) -> tuple:
    """What besides the map decides the costmap: the cache key's robot, band and zone part."""
    return (robot.radius, options.inflation_radius, options.cost_scaling,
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
                       key_xy: list[tuple[float, float]], margin: float) -> search.Route:
    """The A* route, kept ``margin`` m beyond the radius where the map allows.

    Around each route point the margin is lifted (a window a cell wider than the margin), so
    a point near a wall can leave the band; elsewhere the search stays out of it. Falls back
    to the radius alone when the margin closes a passage; the errors of that second search
    are the ones reported.
    """
    grid = problem.grid
    margin_cells = int(np.ceil(margin / grid.resolution)) + 1
    ends = ((problem.start.x, problem.start.y), (problem.goal.x, problem.goal.y))
    wide = cmap.distance < problem.robot.radius + margin
    points = np.array([ends[0], *key_xy, ends[1]], dtype=float)
    for row, col in grid.world_to_cell(points):
        r0, c0 = max(row - margin_cells, 0), max(col - margin_cells, 0)
        wide[r0:row + margin_cells + 1, c0:col + margin_cells + 1] = False
    wide |= cmap.lethal
    try:
        return search.route(grid, wide, ends[0], ends[1], key_xy, cost=cmap.step_cost,
                            max_expansions=problem.options.max_expansions,
                            directions=cmap.directions)
    except (PointBlocked, NoPath):
        return search.route(grid, cmap.lethal, ends[0], ends[1], key_xy, cost=cmap.step_cost,
                            max_expansions=problem.options.max_expansions,
                            distance=cmap.distance, directions=cmap.directions)


def _fit(problem: Problem, cmap: costmap_stage.Costmap, found: search.Route,
         key_xy: list[tuple[float, float]]) -> spline.SplineFit:
    """The spline stage on a route."""
    return spline.fit_path(
        found.xy, found.waypoint_index, np.asarray(key_xy, dtype=float).reshape(-1, 2),
        (problem.start.x, problem.start.y), (problem.goal.x, problem.goal.y),
        start_heading=problem.start.theta, goal_heading=problem.goal.theta,
        resolution=problem.grid.resolution, kappa_max=problem.robot.kappa_max,
        clearance=cmap.clearance_at, radius=problem.robot.radius,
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
        found, exact, cmap.clearance_at, radius=robot.radius,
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
              timer: _StageTimer, warnings: list[str]) -> tuple[search.Route, spline.SplineFit]:
    """The grid route and the fitted path: the fit on the any-angle route first; if that
    route has no clear corners or its fit fails, the fit on the grid route itself, then on a
    grid route that keeps a turn radius of clearance. Returns (grid route, fit); the errors
    of the first grid fit are the ones raised when all fail."""
    robot, res = problem.robot, problem.grid.resolution
    with timer("search"):
        found = _route_with_margin(problem, cmap, key_xy, SEARCH_MARGIN_CELLS * res)
    with timer("anyangle"):
        sites = _sites(problem, cmap, found, key_xy)
    fit: spline.SplineFit | None = None
    if sites is not None:
        try:
            with timer("smoothing"):
                fit = _fit(problem, cmap, sites, key_xy)
        except (CurvatureInfeasible, PathCollision):
            pass  # the grid route's own fit below decides
    if fit is not None and _passed(fit) == len(key_xy):
        return found, fit
    try:
        with timer("smoothing"):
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
        with timer("search"):
            found = _route_with_margin(problem, cmap, key_xy, roomy_margin)
        try:
            with timer("smoothing"):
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
    k = np.abs(path.evaluate(s)[3])
    with np.errstate(divide="ignore"):
        u = np.minimum(robot.v_max, robot.omega_max / k)
        if robot.alpha_max is not None:
            # at constant speed alpha = dkappa/ds v^2: where kappa changes fast alpha_max
            # slows the robot as omega_max does in tight turns
            u = np.minimum(u, np.sqrt(robot.alpha_max / np.abs(path.dkappa_ds(s))))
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
    per stored map); otherwise :func:`inflated_costmap` is used.
    Raises the ``planner.errors`` exceptions of the stages.
    """
    _check_distinct_ends(problem)
    zones.check_problem(problem)
    timer = _StageTimer()
    warnings: list[str] = []
    grid, robot, opts = problem.grid, problem.robot, problem.options

    with timer("inflation"):
        cmap = costmap if costmap is not None else inflated_costmap(problem)

    key_xy = [(p.x, p.y) for p in problem.key_points]
    found, fit = _geometry(problem, cmap, key_xy, timer, warnings)
    warnings.extend(fit.warnings)
    path = fit.path

    with timer("velocity"):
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

    with timer("timing"):
        profile, timing_report, timing_warnings = timing.assign_time(
            nodes, limits, method=opts.timing, max_wall_time=opts.nlp_max_wall_time)
        warnings.extend(timing_warnings)

    with timer("trajectory"):
        trajectory = _sample(path, s_nodes, profile, opts.sample_dt)
        warnings.extend(_replay_warnings(trajectory))
        smoothed = path.dense(SMOOTHED_SPACING_CELLS * grid.resolution)
        warnings.extend(zones.check_plan(problem, trajectory, smoothed))

    key_points = tuple(
        KeyPointResult(x=k.x, y=k.y, status=k.status, deviation=k.deviation)
        for k in fit.key_points
    )
    report = PlanReport(
        length=float(path.length),
        duration=trajectory.duration,
        max_abs_kappa=float(np.max(np.abs(trajectory.kappa))),
        kappa_max=robot.kappa_max,
        timing=timing_report,
        stage_times=timer.finish(),
        warnings=tuple(warnings),
        limits=limits.as_dict(),
        peaks=timing.profile_peaks(nodes, limits, profile),
    )
    return Plan(trajectory=trajectory, grid_path=found.xy, smoothed=smoothed,
                key_points=key_points, report=report)


def _sample(path: spline.SmoothPath, s_nodes: np.ndarray, profile: timing.SpeedProfile,
            sample_dt: float) -> Trajectory:
    """Samples at ``sample_dt`` (plus the end) of the path driven with ``profile``.

    omega = kappa * v (docs/paper.md, eq. (1)) with kappa read off the path at each sample's
    arc length, so theta is the exact integral of omega along the path.
    """
    t = sample_times(float(profile.t[-1]), sample_dt)
    s, v = arc_positions(profile.t, s_nodes, profile.v, profile.a, t)
    s[-1] = path.length
    v[-1] = profile.v[-1]
    x, y, theta, kappa = path.evaluate(s)
    return Trajectory(t=t, x=x, y=y, theta=theta, v=v, omega=kappa * v, kappa=kappa, s=s)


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
