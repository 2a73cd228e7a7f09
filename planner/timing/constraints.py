"""The timing problem's constraints: speed bounds at the nodes, and the check of a solution.

Between the nodes b = v^2 is linear in s, so the speed limit (v_max, omega_max / |kappa| and the
wheel limit, docs/paper.md step 5) must hold for the interpolated b at every constraint point
of the segment, not only at its nodes. The node bounds do this with a box per segment: with
U_j^2 the squared limit at the segment's constraint points and c(lam) the chord between its two
end values, every b under the corner v_min^2 + t (U_end^2 - v_min^2) keeps its chord under
U_j^2 for t = min_j (U_j^2 - v_min^2) / (c(lam_j) - v_min^2) (at most 1). This loses only the
chord's sag below a smoothly changing limit (second order in ds), where the former bound of the
largest |kappa| of both neighbouring segments lost first order, and it keeps the node bounds a
box, so the forward-backward profile stays the exact optimum under speed and a_max limits.

A profile of node speeds v (N+1,) is feasible when lb <= v <= u at every node, the fixed end
speeds hold, |a_i| <= a_max on every segment, |alpha| <= alpha_max at every constraint point
(alpha = dkappa/ds b + kappa a = d omega / dt, linear in b) and the jerk between segments
stays under jerk_max.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trackplan.planner.errors import InvalidInput
from trackplan.planner.timing.limits import TimingLimits
from trackplan.planner.timing.path import TimingPath
from trackplan.planner.timing.profile import (
    node_segment_times,
    point_angular_accelerations,
    segment_accelerations,
    segment_jerks,
    speed_lower_bounds,
)
from trackplan.planner.velocity import speed_limits

# Relative tolerance of the constraint check on an NLP or fallback solution.
CONSTRAINT_RTOL = 1e-6
# Relative tolerance of alpha_max at the constraint points: the NLP may carry rows at only
# some of them (the others then hold to this, the samples' tolerance; see assign.py).
ALPHA_RTOL = 1e-3
# Factor on the estimated sag (see sag_corrected): the second divided difference can
# under-read f'' where it changes fast (near a sharp peak of |kappa|).
SAG_SAFETY = 4.0


@dataclass(frozen=True, eq=False)
class SpeedBounds:
    """Node speed bounds, m/s, each np.ndarray (N+1,), and the limit at the constraint points.

    upper: u_i, the box bound that keeps the speed limit between the nodes (module doc).
    lower: lb_i, v_min, relaxed only on the ramps from / to an end speed below v_min.
    points: np.ndarray (N, Q), m/s, the speed limit at each segment's constraint points.
    """

    upper: np.ndarray
    lower: np.ndarray
    points: np.ndarray


def sag_corrected(s: np.ndarray, f: np.ndarray) -> np.ndarray:
    """f (N, Q) at the constraint points s (N, Q), lowered by the sag a chord can have under
    it: on each stretch between consecutive points (h apart) a linear function that meets f
    at both ends exceeds it inside by up to h^2 / 8 max f''; f'' is estimated by the second
    divided difference at the stretch's two ends (only where positive), and each point takes
    the larger correction of its two stretches. What remains is third order in h."""
    n, q = f.shape
    idx = np.arange(n)[:, None] * (q - 1) + np.arange(q)[None, :]
    fs = np.concatenate([f[:, :-1].ravel(), [f[-1, -1]]])
    ss = np.concatenate([s[:, :-1].ravel(), [s[-1, -1]]])
    keep = np.concatenate([[True], np.diff(ss) > 1e-12 * max(1.0, abs(ss[-1]))])
    us, uf = ss[keep], fs[keep]
    corr = np.zeros(us.size)
    if us.size >= 3:
        slope = np.diff(uf) / np.diff(us)
        second = np.zeros(us.size)
        second[1:-1] = 2.0 * np.diff(slope) / (us[2:] - us[:-2])
        curv = np.maximum(np.maximum(second[:-1], second[1:]), 0.0)  # per stretch
        sag = SAG_SAFETY * curv * np.diff(us) ** 2 / 8.0
        corr[:-1] = np.maximum(corr[:-1], sag)
        corr[1:] = np.maximum(corr[1:], sag)
    pos = np.cumsum(keep) - 1
    return (fs - corr[pos])[idx]


def point_speed_limits(path: TimingPath, limits: TimingLimits) -> np.ndarray:
    """(N, Q) m/s, the speed limit at the constraint points (v_max, omega_max / |kappa|, the
    wheels), lowered by the sag a linear b can have between the points (:func:`sag_corrected`,
    never below v_min). Raises CurvatureInfeasible where |kappa| > kappa_max, and
    InvalidInput naming robot.wheel_speed_max where the wheels cannot turn fast enough for
    v_min."""
    k = np.abs(path.kappa_pts)
    u = speed_limits(k.ravel(), limits.v_min, limits.v_max, limits.omega_max,
                     s=path.s_pts.ravel()).reshape(k.shape)
    if limits.wheels:
        wheel = limits.speed_limit(k)
        slow = wheel < limits.v_min * (1 - 1e-12)
        if np.any(slow):
            i = np.unravel_index(int(np.argmin(wheel)), wheel.shape)
            raise InvalidInput(
                f"robot.wheel_speed_max = {limits.wheel_speed_max} rad/s cannot hold at "
                f"v_min = {limits.v_min} m/s at s = {path.s_pts[i]:.4f} m (|kappa| = "
                f"{k[i]:.4g} 1/m needs {limits.wheel_speeds(limits.v_min, k[i]):.4g} rad/s "
                "on the outer wheel)", field="robot.wheel_speed_max")
        u = np.minimum(u, wheel)
    u2 = sag_corrected(path.s_pts, np.square(u))
    return np.sqrt(np.maximum(u2, limits.v_min**2))


def segment_box_factors(lam: np.ndarray, u2: np.ndarray, floor2: float) -> np.ndarray:
    """(N,) t in [0, 1] per segment: the largest factor with chord <= u2 at every point of the
    segment for the corner floor2 + t (u2_end - floor2) (module doc). lam, u2: (N, Q) fractions
    and squared limits (m^2/s^2), floor2: v_min^2."""
    chord = (1.0 - lam) * u2[:, :1] + lam * u2[:, -1:]
    excess = chord - floor2
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(excess > 0, (u2 - floor2) / excess, np.inf)
    return np.clip(np.min(ratio, axis=1), 0.0, 1.0)


def speed_bounds(path: TimingPath, limits: TimingLimits) -> SpeedBounds:
    """The bounds at the path's nodes (module doc). Raises CurvatureInfeasible where
    |kappa| > kappa_max at a constraint point."""
    points = point_speed_limits(path, limits)
    u2 = np.square(points)
    floor2 = limits.v_min**2
    t = segment_box_factors(path.lam, u2, floor2)
    left = floor2 + t * (u2[:, 0] - floor2)  # node i, as segment i allows it
    right = floor2 + t * (u2[:, -1] - floor2)  # node i + 1, as segment i allows it
    upper2 = np.empty(path.n + 1)
    upper2[0], upper2[-1] = left[0], right[-1]
    upper2[1:-1] = np.minimum(right[:-1], left[1:])
    upper2 = _capped(path, limits, upper2)
    lower = speed_lower_bounds(path.s, limits.v_min, a_max=limits.a_max,
                               v_start=limits.start_speed, v_end=limits.end_speed)
    return SpeedBounds(upper=np.sqrt(np.maximum(upper2, floor2)), lower=lower, points=points)


def _capped(path: TimingPath, limits: TimingLimits, upper2: np.ndarray) -> np.ndarray:
    """upper2 (N+1,) m^2/s^2 lowered to the path's per-node cap v_cap^2 (a lower node bound
    only lowers the chord of b between the nodes, so the box stays exact). InvalidInput
    naming v_cap where it is below v_min."""
    cap = path.v_cap
    if not np.any(np.isfinite(cap)):
        return upper2
    low = cap < limits.v_min * (1 - 1e-12)
    if np.any(low):
        i = int(np.argmax(low))
        raise InvalidInput(f"the speed cap {cap[i]:g} m/s at s = {path.s[i]:.4f} m is below "
                           f"v_min = {limits.v_min} m/s", field="v_cap")
    return np.minimum(upper2, np.square(cap))


def _first_place(mask: np.ndarray, what: str, s: np.ndarray) -> list[str]:
    """[message at the first s where mask holds, with the count], or [] when it holds nowhere."""
    if not np.any(mask):
        return []
    i = np.unravel_index(int(np.argmax(mask)), mask.shape)
    return [f"{what} at s = {s[i]:.4f} m ({int(np.count_nonzero(mask))} place(s))"]


def _end_speed_errors(v: np.ndarray, limits: TimingLimits, rtol: float) -> list[str]:
    """Messages for the fixed end speeds that v (N+1,) m/s misses."""
    out = []
    v_start, v_end = limits.start_speed, limits.end_speed
    if v_start is not None and abs(v[0] - v_start) > rtol * max(v_start, 1.0):
        out.append(f"start speed {v[0]:.6g} m/s instead of options.start_speed = {v_start}")
    if v_end is not None and abs(v[-1] - v_end) > rtol * max(v_end, 1.0):
        out.append(f"end speed {v[-1]:.6g} m/s instead of options.end_speed = {v_end}")
    return out


def point_speeds_squared(path: TimingPath, v: np.ndarray) -> np.ndarray:
    """(N, Q) m^2/s^2, b = v^2 interpolated linearly to the constraint points."""
    b = np.square(np.asarray(v, dtype=float))
    return (1.0 - path.lam) * b[:-1, None] + path.lam * b[1:, None]


def constraint_violations(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds,
                          v: np.ndarray, *, rtol: float = CONSTRAINT_RTOL,
                          alpha_rtol: float = ALPHA_RTOL) -> list[str]:
    """Every constraint that the node speeds v (N+1,) m/s break, as messages naming the limit
    and where (empty: feasible). Bounds are checked to ``rtol`` relative, alpha_max at the
    constraint points to ``alpha_rtol``."""
    s = path.s
    v = np.asarray(v, dtype=float)
    out = _first_place(v > bounds.upper * (1 + rtol), "speed above the v_max / omega_max limit", s)
    b_pts = point_speeds_squared(path, v)
    out += _first_place(b_pts > np.square(bounds.points) * (1 + 2 * rtol),
                        "speed above the v_max / omega_max limit between nodes", path.s_pts)
    out += _first_place(v < bounds.lower * (1 - rtol), "speed below v_min", s)
    out += _end_speed_errors(v, limits, rtol)
    a = segment_accelerations(path.ds, v)
    if limits.a_max is not None:
        out += _first_place(np.abs(a) > limits.a_max * (1 + rtol),
                            f"|a| above a_max = {limits.a_max} m/s^2", s[:-1])
    if limits.alpha_max is not None:
        alpha = np.abs(point_angular_accelerations(path, v, a))
        out += _first_place(alpha > limits.alpha_max * (1 + max(rtol, alpha_rtol)),
                            f"|alpha| above alpha_max = {limits.alpha_max} rad/s^2", path.s_pts)
    if limits.jerk_max is not None and path.n > 1:
        jerk = np.abs(segment_jerks(node_segment_times(path.ds, v), a))
        out += _first_place(jerk > limits.jerk_max * (1 + rtol),
                            f"jerk above jerk_max = {limits.jerk_max} m/s^3", s[1:-1])
    return out
