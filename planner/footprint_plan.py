"""Planning a robot with a footprint: the disc of its inscribed radius, checked with the polygon
(docs/paper.md, "Planning with a footprint"; docs/api.md, PlanRequest).

A robot given as a polygon (``RobotLimits.footprint``, docs/api.md, robot.footprint) is planned
in three steps:

1. the search, the costmap and the spline stage run on the disc of the footprint's inscribed
   radius (the largest disc about the centre of rotation inside the polygon), so an aisle the
   polygon fits through lengthwise stays open, where its circumscribed disc would close it;
2. the whole returned trajectory is checked with the polygon: at every sample and between
   samples (``planner.footprint.check_trajectory``: the unicycle arc between consecutive
   samples, a pure rotation between samples that share a position, so turns in place are
   covered by the area they sweep), never missing a collision of that motion;
3. on a collision the plan is repaired by planning again on routes that keep more clearance.
   First the disc stays the inscribed one, but the search pays ZONE_PENALTY times more for
   steps in the zone closer than :func:`zone_radius` to an obstacle (where the polygon may
   touch one, plus room to finish turning), so the route keeps out of it where the map allows
   and crosses it by the shortest way where it must: straight into an aisle, along its axis.
   Guide points where that route enters and leaves each stretch of the zone make the spline
   follow it (:func:`guide_points`; they are not reported as key points). Then the plan is
   tried as discs growing from the inscribed towards the circumscribed radius
   (:data:`REPAIR_FRACTIONS`), as far as the map lets them through. The first plan whose
   trajectory passes the polygon check is returned, with a warning saying how it was
   repaired. When none passes (or a wider disc no longer fits the map),
   :class:`~trackplan.planner.errors.PathCollision` names the footprint and where the first
   plan's motion meets a blocked cell (x, y m and t s).

A circle (no footprint) never comes here: ``planner.pipeline.plan`` is unchanged for it. The
maps and the costmap know nothing of footprints; this module only replaces the robot's radius
in the problem it hands to the pipeline.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

import cachetools
import numpy as np

from trackplan.planner import search, zones
from trackplan.planner.costmap import Costmap
from trackplan.planner.errors import NoPath, PathCollision, PointBlocked, TrackplanError
from trackplan.planner.footprint import (
    DEFAULT_TOLERANCE_CELLS,
    BlockedGrid,
    Footprint,
    check_trajectory,
    colliding_poses,
    motion_steps,
)
from trackplan.planner.problem import Plan, Point, Pose, Problem

#: The repair's discs, as fractions of the way from the inscribed to the circumscribed radius.
REPAIR_FRACTIONS = (1.0 / 3.0, 2.0 / 3.0, 1.0)
#: The step-cost multiplier the first repair adds inside the circumscribed radius of
#: obstacles (:func:`zone_costmap`): a step there costs this many times more than elsewhere.
ZONE_PENALTY = 20.0

_GRID_CACHE_SIZE = 4
_GRID_CACHE: cachetools.LRUCache = cachetools.LRUCache(maxsize=_GRID_CACHE_SIZE)
_GRID_LOCK = threading.Lock()

PlanFn = Callable[..., Plan]


def blocked_grid(problem: Problem) -> BlockedGrid:
    """The cells the body may not overlap (unknown cells as the search treats them, and the
    zone set's BLOCKED zones, planner/zones.py), cached per (map content, unknown_is_free,
    zone set hash) in a small per-process LRU."""
    unknown_is_free = problem.options.unknown_is_free
    key = (problem.grid.content_hash(), unknown_is_free, zones.zones_hash(problem.zones))
    with _GRID_LOCK:
        cached = _GRID_CACHE.get(key)
        if cached is not None:
            return cached
    result = BlockedGrid.build(zones.body_blocked(problem), problem.grid.resolution,
                               problem.grid.origin)
    with _GRID_LOCK:
        _GRID_CACHE[key] = result
    return result


@dataclasses.dataclass(frozen=True)
class FootprintHit:
    """Where a trajectory's motion meets a blocked cell: the interval from sample ``index`` to
    ``index + 1``, at about (x m, y m, theta rad) and time t s."""

    index: int
    x: float
    y: float
    theta: float
    t: float


def first_collision(footprint: Footprint, trajectory, grid: BlockedGrid) -> FootprintHit | None:
    """The first place the footprint, moved along ``trajectory`` (its samples and the motion
    between them), may meet a blocked cell of ``grid``; None when the whole motion is clear.

    The interval comes from :func:`~trackplan.planner.footprint.check_trajectory`; the place
    inside it is the first of its steps (positions and headings interpolated between the two
    samples) that meets a cell grown by the check's tolerance, else the interval's middle.
    """
    poses = np.column_stack([trajectory.x, trajectory.y, trajectory.theta])
    i = check_trajectory(footprint, poses, grid)
    if i < 0:
        return None
    t = np.asarray(trajectory.t, dtype=float)
    if len(poses) == 1:
        x0, y0, th0 = (float(c) for c in poses[0])
        return FootprintHit(0, x0, y0, th0, float(t[0]))
    tol = DEFAULT_TOLERANCE_CELLS * grid.resolution
    m = int(motion_steps(poses[i:i + 2], footprint.circumscribed_radius, tol)[0])
    f = np.linspace(0.0, 1.0, m + 1)
    steps = poses[i] + f[:, None] * (poses[i + 1] - poses[i])
    hits = np.flatnonzero(colliding_poses(footprint, steps, grid, pad=tol))
    j = float(f[hits[0]]) if hits.size else 0.5
    x, y, theta = poses[i] + j * (poses[i + 1] - poses[i])
    return FootprintHit(i, float(x), float(y), float(theta), float(t[i] + j * (t[i + 1] - t[i])))


def zone_radius(footprint: Footprint) -> float:
    """m, how far from obstacles the zone of :func:`zone_costmap` reaches: the circumscribed
    radius R (closer than R the polygon may touch an obstacle at some heading) plus R minus
    the inscribed radius, room for the robot to finish turning into a passage's direction
    before it is within R of the passage's walls."""
    return 2.0 * footprint.circumscribed_radius - footprint.inscribed_radius


def zone_costmap(cmap: Costmap, radius: float) -> Costmap:
    """``cmap`` with the step cost raised by ZONE_PENALTY on the cells closer than the
    circumscribed radius to an obstacle (where the polygon may touch one, whatever its
    heading; nav2 calls them possibly inscribed): the search then keeps out of that zone where
    the map allows and crosses it by the shortest way where it must (straight into an aisle,
    along its axis). Lethal cells stay lethal (cost 0, never entered)."""
    zone = (np.asarray(cmap.distance) < radius) & ~np.asarray(cmap.lethal)
    penalty = np.float32(ZONE_PENALTY) * zone
    cost = np.asarray(cmap.cost, dtype=np.float32) + penalty
    cost.flags.writeable = False
    # the search steps on search_cost where site zones weigh it (planner/zones.py): the
    # penalty goes on both, so neither hides the other
    search_cost = None
    if cmap.search_cost is not None:
        search_cost = np.asarray(cmap.search_cost, dtype=np.float32) + penalty
        search_cost.flags.writeable = False
    return dataclasses.replace(cmap, cost=cost, search_cost=search_cost)


def guide_points(problem: Problem, zone: Costmap,
                 radius: float) -> tuple[tuple[Point, ...], list[int]]:
    """The key points of a route that avoids the zone of :func:`zone_costmap`: the problem's
    own, in order, with a guide point added where the zone-avoiding grid route enters and
    where it leaves each stretch of the zone at least a footprint long (the route crosses the
    zone by the shortest way, so between those two points it runs along the passage). The
    spline then follows that crossing instead of cutting into the passage at an angle.
    Returns (key points, the indices of the problem's own key points among them)."""
    grid = problem.grid
    key_xy = [(p.x, p.y) for p in problem.key_points]
    route = search.route(grid, zone.lethal, (problem.start.x, problem.start.y),
                         (problem.goal.x, problem.goal.y), key_xy, cost=zone.cost,
                         max_expansions=problem.options.max_expansions)
    cells = route.cells
    inside = np.asarray(zone.distance)[cells[:, 0], cells[:, 1]] < radius
    # the route's points that must stay: the ends and the problem's key points
    fixed = [int(i) for i in route.waypoint_index]
    min_run = max(2, int(np.ceil(radius / grid.resolution)))
    guides: list[int] = []
    edges = np.flatnonzero(np.diff(inside.astype(np.int8)))
    starts = ([0] if inside[0] else []) + [int(e) + 1 for e in edges if inside[e + 1]]
    for a in starts:
        b = a
        while b + 1 < len(inside) and inside[b + 1]:
            b += 1
        if b - a + 1 < min_run:
            continue
        for j in (a - 1, b + 1):
            if 0 < j < len(cells) - 1:
                guides.append(j)
    spacing = max(2, int(np.ceil(0.5 * radius / grid.resolution)))
    kept: list[int] = []
    for j in sorted(set(guides)):
        if all(abs(j - f) > spacing for f in fixed) and (not kept or j - kept[-1] > spacing):
            kept.append(j)
    own = list(problem.key_points)
    merged: list[tuple[int, int, Point]] = [
        (fixed[1 + i], 0, p) for i, p in enumerate(own)]
    merged += [(j, 1, Point(float(route.xy[j, 0]), float(route.xy[j, 1]))) for j in kept]
    merged.sort(key=lambda item: (item[0], item[1]))
    points = tuple(p for _, _, p in merged)
    own_index = [k for k, (_, guide, _) in enumerate(merged) if not guide]
    return points, own_index


def _attempts(problem: Problem) -> list[tuple[str | None, Problem, bool]]:
    """The disc problems to try after the plain one, in order, each with the warning that
    says how it differs from the plain one and whether it runs on the zone route of
    :func:`guide_points`."""
    robot = problem.robot
    fp = robot.footprint
    assert fp is not None
    r_in, r_out = fp.inscribed_radius, fp.circumscribed_radius

    def disc(radius: float) -> Problem:
        return dataclasses.replace(
            problem, robot=dataclasses.replace(robot, radius=radius, footprint=None))

    attempts: list[tuple[str | None, Problem, bool]] = [(None, disc(r_in), False)]
    attempts.append((
        f"a route that keeps {zone_radius(fp):.3f} m from obstacles where the map allows "
        "and crosses closer places by the shortest way", disc(r_in), True))
    for frac in REPAIR_FRACTIONS:
        radius = r_in + frac * (r_out - r_in)
        if radius > r_in:
            attempts.append((f"planned as a disc of radius {radius:.3f} m", disc(radius), False))
    return attempts


#: Headings tried where a start or goal heading is free (every 5 degrees).
END_HEADINGS = 72


def fitting_headings(footprint: Footprint, grid: BlockedGrid, pose: Pose) -> np.ndarray:
    """The headings (rad) at which the footprint at ``pose`` meets no blocked cell (exact
    test): the pose's own heading when it has one, else END_HEADINGS headings in [-pi, pi)."""
    if pose.theta is not None:
        headings = np.array([pose.theta], dtype=float)
    else:
        headings = np.linspace(-np.pi, np.pi, END_HEADINGS, endpoint=False)
    poses = np.column_stack([np.full_like(headings, pose.x), np.full_like(headings, pose.y),
                             headings])
    return headings[~colliding_poses(footprint, poses, grid)]


def _check_ends(footprint: Footprint, grid: BlockedGrid, problem: Problem) -> None:
    """PathCollision (naming ``start`` or ``goal``) when the footprint fits there at no
    heading (at the given one, when the pose has one): no route can repair that."""
    for name, pose, t in (("start", problem.start, 0.0), ("goal", problem.goal, None)):
        if fitting_headings(footprint, grid, pose).size:
            continue
        facing = (f"facing {pose.theta:.3f} rad" if pose.theta is not None
                  else f"at any of {END_HEADINGS} headings 5 degrees apart")
        raise PathCollision(
            f"the footprint does not fit at the {name} ({pose.x:.3f}, {pose.y:.3f}) {facing}: "
            "it meets a blocked cell (or leaves the map) there", x=pose.x, y=pose.y, t=t,
            field=name)


def plan_with_footprint(problem: Problem, plan_disc: PlanFn, *, costmap=None) -> Plan:
    """Plan ``problem`` (whose robot has a footprint) with ``plan_disc`` (the pipeline's plan
    for a disc robot) as the module docstring describes.

    ``costmap``: the inflated costmap of the inscribed disc and the problem's band settings
    (``pipeline.build_costmap`` builds it from the robot's ``planning_radius``), used by the
    first attempt only. Raises the pipeline's errors of the first attempt, or PathCollision
    (field ``robot.footprint``, with x, y and t of the first plan's collision) when no attempt
    keeps the footprint clear.
    """
    started = time.perf_counter()
    robot = problem.robot
    fp = robot.footprint
    assert fp is not None
    notes: list[str] = []
    if robot.radius > 0:
        notes.append(
            f"robot.radius ({robot.radius:g} m) was ignored: robot.footprint is given, and the "
            f"search planned with its inscribed radius ({fp.inscribed_radius:.3f} m)")
    check_time = time.perf_counter()
    grid = blocked_grid(problem)
    _check_ends(fp, grid, problem)
    check_time = time.perf_counter() - check_time
    first_hit: FootprintHit | None = None
    for k, (how, disc_problem, zone) in enumerate(_attempts(problem)):
        cmap = costmap if k == 0 else None
        own_index: list[int] | None = None
        try:
            if zone:
                from trackplan.planner.pipeline import inflated_costmap

                base = costmap if costmap is not None else inflated_costmap(disc_problem)
                cmap = zone_costmap(base, zone_radius(fp))
                guided, own_index = guide_points(disc_problem, cmap, zone_radius(fp))
                disc_problem = dataclasses.replace(disc_problem, key_points=guided)
            result = plan_disc(disc_problem, costmap=cmap)
            if own_index is not None:
                result = dataclasses.replace(
                    result, key_points=tuple(result.key_points[i] for i in own_index))
        except TrackplanError as exc:
            if k == 0:
                raise
            # a repair that fails (a budget, the timing, a curve) leaves the next one to try;
            # a wider disc that no longer fits ends the repair: wider ones fit no better
            if isinstance(exc, PointBlocked | NoPath) and \
                    disc_problem.robot.radius > fp.inscribed_radius:
                break
            continue
        t0 = time.perf_counter()
        hit = first_collision(fp, result.trajectory, grid)
        check_time += time.perf_counter() - t0
        if hit is None:
            if how is not None:
                assert first_hit is not None
                notes.append(
                    f"the footprint met a blocked cell near ({first_hit.x:.3f}, "
                    f"{first_hit.y:.3f}) at t = {first_hit.t:.2f} s on the route planned with "
                    f"its inscribed radius; repaired: {how}")
            return _with_notes(result, notes, check_time, started)
        if first_hit is None:
            first_hit = hit
    assert first_hit is not None  # the first attempt either raised or was checked
    hint = ""
    if first_hit.index == 0 and problem.start.theta is None:
        fits = fitting_headings(fp, grid, problem.start)
        if fits.size:
            hint = (f"; at the start it fits facing only some headings (e.g. {fits[0]:.3f} "
                    "rad), not the route's")
    raise PathCollision(
        f"the footprint ({len(fp.vertices)} vertices, inscribed radius "
        f"{fp.inscribed_radius:.3f} m, circumscribed {fp.circumscribed_radius:.3f} m) meets a "
        f"blocked cell near ({first_hit.x:.3f}, {first_hit.y:.3f}) at t = {first_hit.t:.2f} s "
        f"(heading {first_hit.theta:.3f} rad), and no route keeping more clearance (crossing "
        "narrow places by the shortest way, discs up to the circumscribed radius) keeps it "
        f"clear{hint}",
        x=first_hit.x, y=first_hit.y, t=first_hit.t, field="robot.footprint")


def _with_notes(result: Plan, notes: list[str], check_time: float, started: float) -> Plan:
    """``result`` with ``notes`` added to its warnings and the footprint stage's time (and the
    whole wall time, failed attempts included) in its stage times."""
    report = result.report
    stage_times = {k: v for k, v in report.stage_times.items() if k != "total"}
    stage_times["footprint"] = check_time
    stage_times["total"] = time.perf_counter() - started
    report = dataclasses.replace(report, warnings=(*report.warnings, *notes),
                                 stage_times=stage_times)
    return dataclasses.replace(result, report=report)
