"""fit_path: the spline stage from the route to the smoothed path and the key points' fates.

The stage runs, in order: the route's sites (:mod:`.sites`), the exact points' clearance
(:mod:`.checks`), the dead-end key points (:mod:`.dead_ends`), the repair/refine rounds
(:mod:`.refine`), the quintic polish (:mod:`.polish`), and the report on every key point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from trackplan.planner.errors import CurvatureInfeasible, PathCollision
from trackplan.planner.spline import polish
from trackplan.planner.spline.checks import check_exact_points
from trackplan.planner.spline.dead_ends import settle_dead_ends
from trackplan.planner.spline.path import SmoothPath
from trackplan.planner.spline.refine import Refiner, unit
from trackplan.planner.spline.sites import Clearance, route_sites
from trackplan.planner.spline.state import FitSettings, KeyPointState

__all__ = ["KeyPointFit", "SplineFit", "fit_path"]

_KP_TOLERANCE = 1e-3  # m: a key point counts as passed within this


@dataclass(frozen=True)
class KeyPointFit:
    """What the spline did with key point ``index`` at (x, y) m: status "passed" or "removed";
    ``deviation`` (m) the smallest distance between the point and the final curve, ``s`` (m) the
    arc length of the closest point."""

    index: int
    x: float
    y: float
    status: Literal["passed", "removed"]
    deviation: float
    s: float


@dataclass(frozen=True, eq=False)
class SplineFit:
    """The spline stage's result: the path, each key point's fate (in input order), warnings,
    the largest |kappa| (1/m) on the dense check sampling, how many local collision repairs
    were applied and how many fit-and-check rounds ran."""

    path: SmoothPath
    key_points: tuple[KeyPointFit, ...]
    warnings: tuple[str, ...]
    max_abs_kappa: float
    repairs: int
    rounds: int = 1  # fit-and-check rounds used


def fit_path(
    grid_xy: np.ndarray,
    waypoint_index: np.ndarray,
    key_points_xy: np.ndarray,
    start_xy: Sequence[float] | np.ndarray,
    goal_xy: Sequence[float] | np.ndarray,
    *,
    start_heading: float | None = None,
    goal_heading: float | None = None,
    resolution: float,
    kappa_max: float,
    clearance: Clearance,
    radius: float,
    smoothing: float | None = None,
) -> SplineFit:
    """Smooth the grid path into a C2 parametric cubic, then polish it into a quintic with C2
    kappa(s) when that keeps every guarantee (the package docstring; docs/paper.md, steps 2-4).

    grid_xy (k, 2): world centres (m) of the route's cells, start cell to goal cell.
    waypoint_index (n_kp + 2,): index into grid_xy of the start's, each key point's and the
    goal's cell. key_points_xy (n_kp, 2) world m; start_xy, goal_xy (2,) world m, passed exactly;
    start_heading, goal_heading rad or None. resolution m/cell; kappa_max 1/m; clearance a
    callable (n, 2) -> (n,) m to the nearest obstacle; radius m; smoothing the smoothing length
    h in m (None: 2 * resolution).

    Raises InvalidInput (malformed route), StartBlocked / GoalBlocked / KeyPointBlocked (the
    exact point itself is closer than ``radius`` to an obstacle), PathCollision (no local repair
    keeps the curve ``radius`` off obstacles; x, y say where), CurvatureInfeasible (|kappa| >
    kappa_max cannot be removed; the message gives where and the curvature found).

    A dead-end key point is first tried in a teardrop loop; if the fit with the loops fails,
    it is fitted again with those key points given up (a loop is an offer, not a must).
    """
    cfg = FitSettings.checked(resolution, kappa_max, clearance, radius, smoothing)
    args = (grid_xy, waypoint_index, key_points_xy, start_xy, goal_xy, start_heading,
            goal_heading, cfg)
    loops: list[int] = []  # the key points the first fit passes in a loop
    try:
        return _fit(*args, loops=loops)
    except (CurvatureInfeasible, PathCollision):
        if not loops:
            raise
    return _fit(*args, loops=None)


def _fit(grid_xy: np.ndarray, waypoint_index: np.ndarray, key_points_xy: np.ndarray,
         start_xy: Sequence[float] | np.ndarray, goal_xy: Sequence[float] | np.ndarray,
         start_heading: float | None, goal_heading: float | None, cfg: FitSettings, *,
         loops: list[int] | None) -> SplineFit:
    """fit_path's body. ``loops`` None: no teardrop loops; else a list the indices of the key
    points passed in a loop are appended to."""
    kps = np.asarray(key_points_xy, dtype=float).reshape(-1, 2)
    sites = route_sites(grid_xy, waypoint_index, kps, start_xy, goal_xy)
    check_exact_points(cfg.clearance, cfg.radius, sites.xy[0], sites.xy[-1], kps)
    keys = KeyPointState.initial(kps, sites)
    warnings: list[str] = []
    sites = settle_dead_ends(sites, keys, cfg, loops, warnings)
    refiner = Refiner(cfg, sites, keys, {"start": unit(start_heading), "goal": unit(goal_heading)},
                      {"start": start_heading, "goal": goal_heading}, warnings)
    refiner.run()
    path, max_abs_kappa = _final_path(refiner)
    fits = _key_point_fits(path, refiner, warnings)
    return SplineFit(
        path=path,
        key_points=tuple(fits),
        warnings=tuple(warnings),
        max_abs_kappa=max_abs_kappa,
        repairs=refiner.repairs,
        rounds=refiner.rounds,
    )


def _final_path(refiner: Refiner) -> tuple[SmoothPath, float]:
    """The checked cubic as a path, or its polish when that keeps every guarantee, and its max
    |kappa| (1/m) on the check sampling."""
    cfg, fitter, keys, sites, u = (refiner.cfg, refiner.fitter, refiner.keys, refiner.sites,
                                   refiner.u)
    c, check = refiner.c, refiner.check
    assert c is not None and check is not None
    pinned_u = u[keys.pinned_sites(sites)]
    tan_u = u[[int(sites.kp_site[i]) for i in np.flatnonzero(keys.pinned)
               if keys.dirs[i] is not None]]
    polished = polish.polished_path(
        fitter.t, c, np.concatenate(([u[0]], pinned_u, [u[-1]])),
        np.concatenate(([u[0]], tan_u, [u[-1]])), cfg.resolution, cfg.step,
        cfg.clearance, cfg.radius, cfg.soft_margin, cfg.kappa_max)
    if polished is not None:
        return polished
    # the cubic itself: built only when the polish is refused (it costs a whole path's table)
    return (SmoothPath.from_bspline(fitter.t, c, spacing=cfg.step),
            float(np.max(np.abs(check.kappa))))


def _removed_reason(keys: KeyPointState, i: int, cfg: FitSettings) -> str:
    """Why key point i was given up, for its warning."""
    if keys.turned_back[i]:
        return (
            f"the route turns back there (a dead end), its way in and way out closer than "
            f"the {cfg.u_turn:.4g} m a U-turn of radius 1 / kappa_max = {1 / cfg.kappa_max:.4g} m "
            f"needs, and no teardrop loop of radius {cfg.loop_radius:.4g} m through "
            "it fits there (smoothing alone cannot add a loop)"
        )
    return (f"passing it needs |kappa| {keys.removed_kappa[i]:.4g} 1/m > kappa_max "
            f"{cfg.kappa_max:.4g} 1/m")


def _key_point_fits(path: SmoothPath, refiner: Refiner,
                    warnings: list[str]) -> list[KeyPointFit]:
    """What became of every key point on the final path (warnings appended where one is
    missed); the passed ones located on the path in one vectorised call."""
    keys = refiner.keys
    passed = np.flatnonzero(np.isnan(keys.removed_kappa))
    at: dict[int, tuple[float, float, float]] = {}
    if passed.size:
        s_passed = path.s_at_u(refiner.u[refiner.sites.kp_site[passed]])
        px, py, _, _ = path.evaluate(s_passed)
        at = {int(i): (float(s_passed[q]), px[q], py[q]) for q, i in enumerate(passed)}
    return [_key_point_fit(path, refiner, i, at.get(i), warnings)
            for i in range(keys.xy.shape[0])]


def _key_point_fit(path: SmoothPath, refiner: Refiner, i: int,
                   at: tuple[float, float, float] | None,
                   warnings: list[str]) -> KeyPointFit:
    """What became of key point i on the final path (a warning appended where it is missed);
    ``at`` (s m, x m, y m) the path's point at its site, None when it was given up."""
    keys = refiner.keys
    x, y = keys.xy[i]
    if at is None:
        dev, s = path.closest((x, y))
        warnings.append(
            f"key point key_points[{i}] at ({x:.3f}, {y:.3f}) removed: "
            f"{_removed_reason(keys, i, refiner.cfg)}; the path misses it by {dev:.3f} m"
        )
        return KeyPointFit(i, float(x), float(y), "removed", dev, s)
    s, px, py = at
    dev = float(math.hypot(px - x, py - y))
    if dev <= _KP_TOLERANCE:
        return KeyPointFit(i, float(x), float(y), "passed", dev, s)
    # cannot happen by construction; never report it passed
    dev, s = path.closest((x, y))
    status: Literal["passed", "removed"] = "passed" if dev <= _KP_TOLERANCE else "removed"
    if status == "removed":
        warnings.append(f"key point key_points[{i}] at ({x:.3f}, {y:.3f}) is "
                        f"missed by {dev:.3f} m")
    return KeyPointFit(i, float(x), float(y), status, dev, s)
