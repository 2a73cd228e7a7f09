"""The clearance and curvature checks of a fitted curve, and their error messages.

Collision safety: the continuous curve is sampled every <= resolution / 8 of arc length and the
clearance is evaluated there. Curvature (docs/paper.md, step 4 and eq. (2)): |kappa| <=
kappa_max on the same samples, kappa = (x' y'' - y' x'') / (x'^2 + y'^2)^(3/2) (note 4).
A check re-samples only the knot intervals whose coefficients moved since the last round; the
others keep their samples (a B-spline piece lies in the hull of its coefficients).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trackplan.planner.errors import (
    CurvatureInfeasible,
    GoalBlocked,
    InvalidInput,
    KeyPointBlocked,
    PathCollision,
    StartBlocked,
)
from trackplan.planner.spline.piecewise import PiecewisePolynomial, curvature, subdivide
from trackplan.planner.spline.sites import Clearance

__all__ = [
    "Check",
    "check_exact_points",
    "check_samples",
    "collision_error",
    "curvature_error",
    "curvature_room_error",
    "runs",
]


@dataclass
class Check:
    """The check samples of one curve: u (n,) their parameters, xy (n, 2) m, kappa (n,) 1/m
    (inf where undefined), clear (n,) m to the nearest obstacle; t, c, per the knots,
    coefficients and samples per knot interval checked (to re-use unchanged intervals)."""

    u: np.ndarray
    xy: np.ndarray
    kappa: np.ndarray
    clear: np.ndarray
    t: np.ndarray | None = None
    c: np.ndarray | None = None
    per: np.ndarray | None = None


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs (first, last) of True in mask (n,), both ends included."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def _clearance_at(clearance: Clearance, xy: np.ndarray) -> np.ndarray:
    """clearance(xy) (n,) m at xy (n, 2), its shape checked."""
    clear = np.asarray(clearance(xy), dtype=float).ravel()
    if clear.shape != (xy.shape[0],):
        raise InvalidInput(f"clearance returned shape {clear.shape}, expected ({xy.shape[0]},)")
    return clear


def _samples_per_interval(spline: PiecewisePolynomial, breaks: np.ndarray,
                          step: float) -> np.ndarray:
    """Samples (b - 1,) per knot interval, at most 1.5 step (m) of arc length apart.

    From a bound on each interval's arc length: |r'| <= |p1| + 2 |p2| h + 3 |p3| h^2. (u is a
    chord length of the route, so the curve's speed is about 1 or less and the bound is
    close.)"""
    h = np.diff(breaks)
    norm = np.hypot(spline.P[..., 0], spline.P[..., 1])  # (intervals, 4)
    bound = h * (norm[:, 1] + 2.0 * norm[:, 2] * h + 3.0 * norm[:, 3] * h * h)
    return np.maximum(2, np.ceil(np.maximum(h, bound / 1.5) / step).astype(int))


def _peak_kappa(spline: PiecewisePolynomial, u: np.ndarray, kappa: np.ndarray,
                floor: float) -> np.ndarray:
    """kappa (n,) with every local maximum of |kappa| above ``floor`` (1/m) replaced by the
    largest |kappa| (its sign kept) on 32 steps between its two neighbouring samples.

    Between samples a sharp peak is under-read by O(spacing^2), which can exceed the fit's
    margin under kappa_max (0.1 %); 16 times denser, that error falls 256-fold."""
    a = np.abs(kappa)
    j = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] >= a[2:]) & (a[1:-1] > floor)) + 1
    if not j.size:
        return kappa
    frac = np.linspace(0.0, 1.0, 33)
    ua, ub = u[j - 1], u[j + 1]
    _, d1, d2 = spline.jet((ua[:, None] + (ub - ua)[:, None] * frac).ravel())
    dense = np.abs(curvature(d1, d2)).reshape(j.size, frac.size)
    dense = np.where(np.isfinite(dense), dense, np.inf)
    out = kappa.copy()
    out[j] = np.sign(kappa[j]) * np.maximum(a[j], dense.max(axis=1))
    return out


def check_samples(t: np.ndarray, c: np.ndarray, breaks: np.ndarray, step: float,
                  clearance: Clearance, prev: Check | None = None, eps: float = 0.0,
                  peak_floor: float = np.inf) -> Check:
    """The cubic (t, c) (knots, coefficients (n, 2) m) sampled every <= 1.5 step (m) of arc
    length over its distinct knots ``breaks``, with clearance and kappa; at every local
    maximum of |kappa| above ``peak_floor`` (1/m) the peak between its neighbours (see
    :func:`_peak_kappa`).

    With ``prev`` (a check of the same knots) the knot intervals whose four coefficients all
    moved less than ``eps`` (m) keep prev's samples: the curve there moved less than eps (a
    B-spline piece lies in the hull of its coefficients), so its clearance changed by less
    than eps and its curvature by ~ eps / interval^2."""
    spline = PiecewisePolynomial(t, c)
    per = _samples_per_interval(spline, breaks, step)
    u = subdivide(breaks, per)
    i = np.append(np.repeat(np.arange(per.size), per), per.size - 1)
    n = u.size
    todo = np.ones(n, dtype=bool)
    if (prev is not None and prev.t is t and prev.per is not None and prev.c is not None
            and prev.per.shape == per.shape):
        moved = np.max(np.abs(c - prev.c), axis=1) >= eps  # (n_coef,)
        # interval q uses coefficients q .. q + 3
        window = np.asarray(np.lib.stride_tricks.sliding_window_view(moved, 4).any(axis=1))
        changed = window[: per.size] | (per != prev.per)
        todo = np.append(changed[i[:-1]], True)
    if todo.all():
        xy, d1, d2 = spline.jet(u, i)
        kappa = curvature(d1, d2)
        clear = _clearance_at(clearance, xy)
    else:
        assert prev is not None and prev.per is not None
        # an unchanged interval has the same samples, at its old offset in prev's arrays
        off = np.cumsum(per) - per
        off_prev = np.cumsum(prev.per) - prev.per
        src_idx = np.arange(n)
        src_idx[:-1] += (off_prev - off)[i[:-1]]
        keep = ~todo
        xy, kappa, clear = np.empty((n, 2)), np.empty(n), np.empty(n)
        xy[keep], kappa[keep], clear[keep] = (prev.xy[src_idx[keep]], prev.kappa[src_idx[keep]],
                                              prev.clear[src_idx[keep]])
        j = np.flatnonzero(todo)
        xy_j, d1, d2 = spline.jet(u[j], i[j])
        xy[j] = xy_j
        kappa[j] = curvature(d1, d2)
        clear[j] = _clearance_at(clearance, xy_j)
    kappa = np.where(np.isfinite(kappa), kappa, np.inf)
    if np.isfinite(peak_floor):
        kappa = _peak_kappa(spline, u, kappa, peak_floor)
    return Check(u=u, xy=xy, kappa=kappa, clear=clear, t=t, c=c, per=per)


def check_exact_points(clearance: Clearance, radius: float, start: np.ndarray,
                       goal: np.ndarray, kps: np.ndarray) -> None:
    """Raise StartBlocked / GoalBlocked / KeyPointBlocked if the start (2,), the goal (2,) or a
    key point (n_kp, 2), all m, is closer than ``radius`` (m) to an obstacle.

    The curve passes these points exactly, so each must itself keep the radius: a point in a
    free cell can still be up to half a cell diagonal closer to an obstacle than the cell's
    centre."""
    pts = np.vstack((start, goal, kps))
    c = np.asarray(clearance(pts), dtype=float).ravel()
    for j in np.flatnonzero(c < radius):
        x, y = float(pts[j, 0]), float(pts[j, 1])
        what = ("start", "goal")[j] if j < 2 else f"key_points[{j - 2}]"
        msg = (f"{what} ({x:.3f}, {y:.3f}) is {c[j]:.4f} m from an obstacle, closer than the "
               f"robot radius {radius:.4g} m: the path cannot pass it exactly")
        if j == 0:
            raise StartBlocked(msg, x=x, y=y, field="start")
        if j == 1:
            raise GoalBlocked(msg, x=x, y=y, field="goal")
        raise KeyPointBlocked(msg, index=int(j) - 2, x=x, y=y)


def collision_error(check: Check, a: int, b: int, radius: float, repairs: int,
                    kappa_max: float | None = None) -> PathCollision:
    """The PathCollision for the check samples a..b closer than ``radius`` (m) after
    ``repairs`` repairs; kappa_max (1/m) given when the curvature check smoothed there."""
    j = a + int(np.argmin(check.clear[a : b + 1]))
    x, y = float(check.xy[j, 0]), float(check.xy[j, 1])
    why = (
        "could not keep it clear"
        if kappa_max is None
        else f"could not keep it clear while also keeping |kappa| <= kappa_max {kappa_max:.4g} "
        "1/m (the turns there need more room than the map leaves)"
    )
    return PathCollision(
        f"the smoothed path passes {check.clear[j]:.4f} m from an obstacle at ({x:.3f}, {y:.3f}), "
        f"closer than the robot radius {radius:.4g} m, and {repairs} local repairs (down to "
        f"interpolating the grid cells there) {why}",
        x=x,
        y=y,
    )


def curvature_room_error(check: Check, a: int, b: int, radius: float, kappa_max: float,
                         need: float) -> CurvatureInfeasible:
    """The CurvatureInfeasible for the collision on check samples a..b where following the
    grid path would need |kappa| up to ``need`` (1/m) > kappa_max (1/m)."""
    j = a + int(np.argmin(check.clear[a : b + 1]))
    x, y = float(check.xy[j, 0]), float(check.xy[j, 1])
    return CurvatureInfeasible(
        f"near ({x:.3f}, {y:.3f}) the path cannot keep both |kappa| <= kappa_max = omega_max / "
        f"v_min = {kappa_max:.4g} 1/m and the robot radius {radius:.4g} m from obstacles: "
        f"following the grid path closely enough to stay clear there needs |kappa| up to "
        f"{need:.4g} 1/m, and the curve smoothed towards kappa_max passes {check.clear[j]:.4f} m "
        f"from an obstacle (the turn needs more room than the map leaves there; a turn of "
        f"radius 1 / kappa_max = {1.0 / kappa_max:.4g} m)",
        field="robot.omega_max",
    )


def curvature_error(check: Check, j: int, kappa_max: float) -> CurvatureInfeasible:
    """The CurvatureInfeasible for the curvature at check sample j over kappa_max (1/m)."""
    x, y = float(check.xy[j, 0]), float(check.xy[j, 1])
    return CurvatureInfeasible(
        f"the path's curvature {abs(check.kappa[j]):.4g} 1/m at ({x:.3f}, {y:.3f}) exceeds "
        f"kappa_max = omega_max / v_min = {kappa_max:.4g} 1/m and more local smoothing cannot "
        "bring it down (a turn too tight for the robot there)",
        field="robot.omega_max",
    )
