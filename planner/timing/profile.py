"""Speeds at the nodes and what follows from them: segment times, accelerations, and the
forward-backward profile, the time-optimal speeds under speed and acceleration limits.

Between nodes the acceleration is constant, ``a_i = (b_{i+1} - b_i) / (2 ds_i)`` with
``b_i = v_i^2``, so the segment time is ``dt_i = 2 ds_i / (v_i + v_{i+1})``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trackplan.planner.problem import Peaks


def node_segment_times(ds: np.ndarray, v: np.ndarray) -> np.ndarray:
    """dt_i = 2 ds_i / (v_i + v_{i+1}), s (np.ndarray (N,)): the exact time of segment i at the
    constant acceleration a_i between node speeds v (np.ndarray (N+1,), m/s)."""
    v = np.asarray(v, dtype=float)
    return 2.0 * np.asarray(ds, dtype=float) / (v[:-1] + v[1:])


def segment_accelerations(ds: np.ndarray, v: np.ndarray) -> np.ndarray:
    """a_i = (v_{i+1}^2 - v_i^2) / (2 ds_i), m/s^2 (np.ndarray (N,))."""
    b = np.square(np.asarray(v, dtype=float))
    return np.diff(b) / (2.0 * np.asarray(ds, dtype=float))


def angular_accelerations(
    kappa: np.ndarray, dkappa_ds: np.ndarray, v: np.ndarray, a: np.ndarray
) -> np.ndarray:
    """alpha = d omega / dt = dkappa/ds v^2 + kappa a at both ends of every segment, rad/s^2.

    kappa, dkappa_ds, v: np.ndarray (N+1,) at the nodes (1/m, 1/m^2, m/s); a: np.ndarray (N,)
    the segments' constant accelerations (m/s^2). Returns np.ndarray (N, 2): column 0 at node i
    with a_i, column 1 at node i+1 with a_i (a jumps at the nodes, so both one-sided values
    count). This is what the NLP bounds with alpha_max.
    """
    kappa = np.asarray(kappa, dtype=float)
    dk = np.asarray(dkappa_ds, dtype=float)
    b = np.square(np.asarray(v, dtype=float))
    a = np.asarray(a, dtype=float)
    return np.stack([dk[:-1] * b[:-1] + kappa[:-1] * a, dk[1:] * b[1:] + kappa[1:] * a], axis=1)


def point_angular_accelerations(path, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """alpha = dkappa/ds b + kappa a_i (rad/s^2, np.ndarray (N, Q)) at every constraint point
    of ``path`` (a TimingPath), with b = v^2 interpolated linearly from the node speeds v
    (N+1,) m/s and the segments' constant accelerations a (N,) m/s^2."""
    b = np.square(np.asarray(v, dtype=float))
    b_pts = (1.0 - path.lam) * b[:-1, None] + path.lam * b[1:, None]
    return path.dkappa_pts * b_pts + path.kappa_pts * np.asarray(a, dtype=float)[:, None]


def segment_jerks(dt: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(a_{i+1} - a_i) / ((dt_i + dt_{i+1}) / 2), m/s^3 (np.ndarray (N-1,)): the change of the
    constant segment accelerations a (N,) m/s^2 over the time between the segments' midpoints
    (segment times dt (N,) s)."""
    dt = np.asarray(dt, dtype=float)
    return np.diff(np.asarray(a, dtype=float)) / (0.5 * (dt[:-1] + dt[1:]))



def forward_backward(
    s: np.ndarray,
    u: np.ndarray,
    *,
    a_max: float | None,
    v_start: float | None = None,
    v_end: float | None = None,
) -> np.ndarray:
    """The time-optimal speeds under v <= u and |d(v^2)/ds| <= 2 a_max (forward-backward pass).

    s: np.ndarray (N+1,), m, node arc lengths; u: np.ndarray (N+1,), m/s, node speed limits.
    a_max: m/s^2, or None (no acceleration limit: v = u except at fixed ends).
    v_start, v_end: m/s or None; a given end speed replaces u at that node.
    Returns v: np.ndarray (N+1,), m/s. It is the pointwise largest profile meeting the limits,
    hence the exact optimum of the NLP when only v and a_max constraints are active. A fixed
    end speed that the limits do not allow shows as v[0] < v_start (or v[-1] < v_end).

    b_i = min_{j <= i} (b_j + 2 a_max (s_i - s_j)) is a cumulative minimum of b - 2 a_max s,
    so both passes are vectorized.
    """
    s = np.asarray(s, dtype=float)
    b = np.square(np.asarray(u, dtype=float))
    if v_start is not None:
        b[0] = v_start**2
    if v_end is not None:
        b[-1] = v_end**2
    if a_max is None:
        return np.sqrt(b)
    two_a_s = 2.0 * a_max * s
    b = two_a_s + np.minimum.accumulate(b - two_a_s)  # forward: acceleration limit
    b = np.minimum.accumulate((b + two_a_s)[::-1])[::-1] - two_a_s  # backward: braking
    return np.sqrt(np.maximum(b, 0.0))


# A node within this fraction of its upper bound (of the acceleration limit, for a segment)
# counts as on it: the forward-backward passes reach a bound to rounding, ~1e-15.
ACTIVE_RTOL = 1e-9


def forward_backward_multipliers(
    ds: np.ndarray,
    b: np.ndarray,
    ub2: np.ndarray,
    *,
    a_max: float | None,
    start_fixed: bool,
    end_fixed: bool,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The KKT multipliers of the forward-backward profile as the optimum of the NLP
    min T(b) = sum 2 ds_i / (sqrt(b_i) + sqrt(b_{i+1})) s.t. b <= ub2, |a_i| <= a_max.

    ds: (N,) m; b: (N+1,) m^2/s^2, the profile (:func:`forward_backward` squared); ub2: (N+1,)
    m^2/s^2 the upper bounds; a fixed end's b is a parameter of T (its multiplier takes up
    what its neighbours pass to it, of either sign). Returns (mu (N+1,) s / (m^2/s^2), the
    bounds' multipliers, >= 0; lam (N,) s / (m/s^2), the rows' multipliers, > 0 where
    a_i = a_max, < 0 where a_i = -a_max, else 0) with grad T + J_a^T lam + mu = 0, which
    with b feasible is the whole KKT system; None when b is not such an optimum (a node
    neither on its bound nor held by a tight neighbouring segment, or at rest without being
    fixed).

    Why it has a closed form: every node below its bound is held there by a segment at
    +-a_max from a lower neighbour (the profile is the pointwise largest feasible one), so
    each node's pull -dT/db_j > 0 travels down a monotone run of tight segments to a node on
    its bound or a fixed end, which takes the run's sum as its multiplier.
    """
    ds = np.asarray(ds, dtype=float)
    b = np.asarray(b, dtype=float)
    n = ds.size
    fixed = np.zeros(n + 1, dtype=bool)
    fixed[0], fixed[-1] = start_fixed, end_fixed
    root = np.sqrt(np.maximum(b, 0.0))
    if np.any((root == 0.0) & ~fixed):
        return None  # dT/db is infinite at rest
    with np.errstate(divide="ignore"):
        inv = np.where(fixed, 0.0, 1.0 / root)
    pair = np.square(root[:-1] + root[1:])
    pull = np.zeros(n + 1)
    pull[:-1] += ds * inv[:-1] / pair
    pull[1:] += ds * inv[1:] / pair
    anchor = fixed | (b >= np.asarray(ub2, dtype=float) * (1.0 - ACTIVE_RTOL))
    held_left = np.zeros(n + 1, dtype=bool)  # by segment j-1 at +a_max
    held_right = np.zeros(n + 1, dtype=bool)  # by segment j at -a_max
    if a_max is not None:
        step = np.diff(b) / (2.0 * a_max * ds)
        held_left[1:] = step >= 1.0 - ACTIVE_RTOL
        held_right[:-1] = step <= -(1.0 - ACTIVE_RTOL)
    held_left &= ~anchor
    held_right &= ~anchor & ~held_left
    if not np.all(anchor | held_left | held_right):
        return None
    index = np.arange(n + 1)
    # a held-left run j..m passes sum(pull[j..m]) through segment j-1 (a suffix sum up to
    # the run's end); a held-right run k..j passes sum(pull[k..j]) through segment j
    suffix = np.concatenate([np.cumsum(pull[::-1])[::-1], [0.0]])
    run_end = np.minimum.accumulate(np.where(held_left, n + 1, index)[::-1])[::-1]
    into_left = suffix[index] - suffix[run_end]
    prefix = np.concatenate([[0.0], np.cumsum(pull)])
    run_start = np.maximum.accumulate(np.where(held_right, -1, index))
    into_right = prefix[index + 1] - prefix[run_start + 1]
    lam = np.where(held_left[1:], 2.0 * ds * into_left[1:], 0.0)
    lam = np.where(held_right[:-1], -2.0 * ds * into_right[:-1], lam)
    mu = np.where(anchor, pull, 0.0)
    mu[:-1] += np.where(anchor[:-1] & held_left[1:], into_left[1:], 0.0)
    mu[1:] += np.where(anchor[1:] & held_right[:-1], into_right[:-1], 0.0)
    return mu, lam


def speed_lower_bounds(
    s: np.ndarray,
    v_min: float,
    *,
    a_max: float | None,
    v_start: float | None = None,
    v_end: float | None = None,
) -> np.ndarray:
    """Lower speed bound per node, m/s (np.ndarray (N+1,)): v_min, except on the ramps from a
    start speed below v_min (or to an end speed below it), where the speed may dip only as far
    as a_max forces: lb_i^2 = min(v_min^2, v_start^2 + 2 a_max (s_i - s_0), likewise from the
    end)."""
    s = np.asarray(s, dtype=float)
    lb2 = np.full(s.size, v_min**2)
    if a_max is not None:
        if v_start is not None:
            lb2 = np.minimum(lb2, v_start**2 + 2.0 * a_max * (s - s[0]))
        if v_end is not None:
            lb2 = np.minimum(lb2, v_end**2 + 2.0 * a_max * (s[-1] - s))
    return np.sqrt(lb2)


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """Speeds and times at the path's nodes.

    v: np.ndarray (N+1,), m/s, node speeds. t: np.ndarray (N+1,), s, node times, t[0] = 0.
    dt: np.ndarray (N,), s, segment times. a: np.ndarray (N,), m/s^2, constant acceleration
    on each segment, (v_{i+1}^2 - v_i^2) / (2 ds_i).
    method: "nlp", "closed_form" or "forward_backward" (the NLP's fallback).
    status: IPOPT's return_status, "reachability_optimal" / "barrier_certified" (an optimum
    proven without IPOPT, see :mod:`.barrier`), or "closed_form". iterations: IPOPT
    iterations, or the barrier method's Newton steps (0 without NLP). solve_time: s, wall
    time of the method's own computation.
    """

    v: np.ndarray
    t: np.ndarray
    dt: np.ndarray
    a: np.ndarray
    method: str
    status: str
    iterations: int
    solve_time: float

    @classmethod
    def from_speeds(cls, ds: np.ndarray, v: np.ndarray, dt: np.ndarray, *, method: str,
                    status: str, iterations: int, solve_time: float) -> SpeedProfile:
        """The profile of node speeds v (N+1,) m/s with segment times dt (N,) s on segments
        ds (N,) m: node times are the running sum of dt, accelerations follow from v."""
        t = np.concatenate([[0.0], np.cumsum(dt)])
        return cls(v=v, t=t, dt=dt, a=segment_accelerations(ds, v), method=method,
                   status=status, iterations=iterations, solve_time=solve_time)

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(self.t[-1])


def profile_peaks(path, limits, profile: SpeedProfile) -> Peaks:
    """The largest |a| (m/s^2), |alpha| (rad/s^2, at every constraint point), jerk (m/s^3,
    :func:`segment_jerks`) and wheel speed (rad/s, at every constraint point, None without the
    wheel fields) of ``profile`` on ``path`` (a TimingPath) under ``limits`` (TimingLimits)."""
    a = profile.a
    alpha = point_angular_accelerations(path, profile.v, a)
    jerk = segment_jerks(profile.dt, a) if a.size > 1 else np.zeros(1)
    wheel = None
    if limits.wheels:
        b = np.square(profile.v)
        b_pts = (1.0 - path.lam) * b[:-1, None] + path.lam * b[1:, None]
        wheel = float(np.max(limits.wheel_speeds(np.sqrt(b_pts), path.kappa_pts)))
    return Peaks(a=float(np.max(np.abs(a))), alpha=float(np.max(np.abs(alpha))),
                 jerk=float(np.max(np.abs(jerk))), wheel_speed=wheel)
