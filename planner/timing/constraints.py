"""The timing problem's constraints: speed bounds at the nodes, and the check of a solution.

A profile of node speeds v (N+1,) is feasible when lb <= v <= u at every node, the fixed end
speeds hold, |a_i| <= a_max on every segment and |alpha| <= alpha_max at both ends of every
segment (alpha = dkappa/ds v^2 + kappa a = d omega / dt, linear in b = v^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from trackplan.planner.timing.limits import TimingLimits
from trackplan.planner.timing.path import TimingPath
from trackplan.planner.timing.profile import (
    angular_accelerations,
    segment_accelerations,
    speed_lower_bounds,
)
from trackplan.planner.velocity import speed_limits

# Relative tolerance of the constraint check on an NLP or fallback solution.
CONSTRAINT_RTOL = 1e-6


@dataclass(frozen=True, eq=False)
class SpeedBounds:
    """Node speed bounds, m/s, each np.ndarray (N+1,).

    upper: u_i, v_max or omega_max / kappa_abs_max_i (docs/paper.md, step 5).
    lower: lb_i, v_min, relaxed only on the ramps from / to an end speed below v_min.
    """

    upper: np.ndarray
    lower: np.ndarray


def speed_bounds(path: TimingPath, limits: TimingLimits) -> SpeedBounds:
    """The bounds at the path's nodes. Raises CurvatureInfeasible where |kappa| > kappa_max."""
    upper = speed_limits(path.kappa_abs_max, limits.v_min, limits.v_max, limits.omega_max,
                         s=path.s)
    lower = speed_lower_bounds(path.s, limits.v_min, a_max=limits.a_max,
                               v_start=limits.start_speed, v_end=limits.end_speed)
    return SpeedBounds(upper=upper, lower=lower)


def _first_place(mask: np.ndarray, what: str, s: np.ndarray) -> list[str]:
    """[message at the first s where mask holds, with the count], or [] when it holds nowhere."""
    if not np.any(mask):
        return []
    i = int(np.argmax(mask))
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


def constraint_violations(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds,
                          v: np.ndarray, *, rtol: float = CONSTRAINT_RTOL) -> list[str]:
    """Every constraint that the node speeds v (N+1,) m/s break, as messages naming the limit
    and where (empty: feasible). Bounds are checked to ``rtol`` relative."""
    s = path.s
    v = np.asarray(v, dtype=float)
    out = _first_place(v > bounds.upper * (1 + rtol), "speed above the v_max / omega_max limit", s)
    out += _first_place(v < bounds.lower * (1 - rtol), "speed below v_min", s)
    out += _end_speed_errors(v, limits, rtol)
    a = segment_accelerations(path.ds, v)
    if limits.a_max is not None:
        out += _first_place(np.abs(a) > limits.a_max * (1 + rtol),
                            f"|a| above a_max = {limits.a_max} m/s^2", s[:-1])
    if limits.alpha_max is not None:
        alpha = np.max(np.abs(angular_accelerations(path.kappa, path.dkappa_ds, v, a)), axis=1)
        out += _first_place(alpha > limits.alpha_max * (1 + rtol),
                            f"|alpha| above alpha_max = {limits.alpha_max} rad/s^2", s[:-1])
    return out
