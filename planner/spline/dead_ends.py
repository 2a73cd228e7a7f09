"""Key points at the end of a dead end, settled before the first fit.

A key point where the route turns back on itself (its way in and its way out stay closer than
the 2 / kappa_max a U-turn needs, for more than twice that width on both sides) is passed in a
teardrop loop when there is room: the route's tip gives way to a half circle about the point,
eased onto the lane by two arcs of the same radius (every point of it at least the radius from
obstacles), of radius four smoothing lengths where that fits (a loop only a couple of smoothing
lengths across is one the fit cannot follow: its curvature piles up round by round until the
point is given up), else 1.3 / kappa_max. Otherwise the point is given up before the first fit
(docs/paper.md, step 4): smoothing only pulls such lanes together and never adds the loop
passing it would take, and rounds of smoothing around it would spread over the open space
beside it and stay on the turn left behind. The spur's sites then leave the fit, cut where the
lanes are 3 / kappa_max apart (2 / kappa_max if the chord between the cut's ends would pass an
obstacle), so the remaining half turn needs at most 2/3 kappa_max.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from trackplan.planner.errors import CurvatureInfeasible
from trackplan.planner.spline.sites import (
    MERGE_EPS,
    Sites,
    leave_out,
    replace_sites,
    spur,
    spur_cut,
    teardrop,
)
from trackplan.planner.spline.state import FitSettings, KeyPointState

__all__ = ["check_length_left", "settle_dead_ends"]


def settle_dead_ends(sites: Sites, keys: KeyPointState, cfg: FitSettings,
                     loops: list[int] | None, warnings: list[str]) -> Sites:
    """The sites with every dead-end key point's spur replaced by a teardrop loop (its index
    appended to ``loops``, a warning to ``warnings``) or, when ``loops`` is None or no loop
    fits, left out (the key point given up in ``keys``)."""
    u = sites.u
    clear_min = cfg.radius + cfg.soft_margin
    tree = cKDTree(sites.xy)  # one tree for every key point's spur test (rebuilt on an edit)
    for i in np.flatnonzero(keys.pinned):
        k = int(sites.kp_site[i])
        spur_gap = max(3 * cfg.resolution, cfg.u_turn)
        lo, hi = spur(sites.xy, k, spur_gap, tree=tree)
        if min(u[k] - u[lo], u[hi] - u[k]) <= 2.0 * spur_gap:
            continue
        loop, radius = None, cfg.loop_radius
        for radius in [] if loops is None else cfg.loop_radii:
            loop = teardrop(sites, k, radius, cfg.resolution, cfg.clearance, clear_min,
                            sites.kp_site[keys.pinned])
            if loop is not None:
                break
        if loop is not None:
            assert loops is not None
            loops.append(int(i))
            # Room for a loop at the dead end's end: the route's tip is replaced by a teardrop
            # through K, and K is passed.
            lo, hi, loop_xy, at = loop
            sites = replace_sites(sites, lo, hi, loop_xy, k, lo + 1 + at)
            u = sites.u
            tree = cKDTree(sites.xy)
            x, y = keys.xy[i]
            warnings.append(
                f"key point key_points[{i}] at ({x:.3f}, {y:.3f}) is at the end "
                f"of a dead end: the path turns there in a loop of radius "
                f"{radius:.4g} m instead of turning back"
            )
            continue
        keys.turned_back[i] = True
        keys.pinned[i] = False
        keys.removed_kappa[i] = np.inf
        lo, hi = spur_cut(sites, k, sites.kp_site[keys.pinned], cfg.clearance, clear_min,
                          cfg.cut_gaps, cfg.step)
        sites, _ = leave_out(sites, lo, hi, sites.kp_site[keys.pinned])
        check_length_left(sites, keys, int(i), cfg)
        u = sites.u
        tree = cKDTree(sites.xy)
    return sites


def check_length_left(sites: Sites, keys: KeyPointState, i: int, cfg: FitSettings) -> None:
    """CurvatureInfeasible when giving key point i up (its spur's sites cut) has left a route
    of no length: the start and the goal coincide and the route was only the way to the key
    point and back, which the robot cannot turn round in."""
    if sites.u[-1] > MERGE_EPS:
        return
    x, y = keys.xy[i]
    raise CurvatureInfeasible(
        f"key_points[{i}] at ({x:.3f}, {y:.3f}) is at the end of a dead end that the route goes "
        f"to and comes back from (the goal at the start): turning back there needs a U-turn "
        f"{cfg.u_turn:.4g} m wide (radius 1 / kappa_max = {1 / cfg.kappa_max:.4g} m), or a "
        f"teardrop loop of radius {cfg.loop_radius:.4g} m, which the lane does not leave room "
        "for, and without the key point there is no path left to drive",
        field="robot.omega_max")
