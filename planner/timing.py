"""Time along the path: the paper's closed form (eq. 8) and the CasADi / IPOPT NLP.

Discretisation (shared by both methods, so they can be compared exactly):

- the path is given at N + 1 nodes with arc length ``s`` (strictly increasing); segment i
  joins node i and i + 1, ``ds_i = s[i+1] - s[i]``;
- speeds live at the nodes, ``b_i = v_i^2``; between nodes the acceleration is constant,
  ``a_i = (b_{i+1} - b_i) / (2 ds_i)``, so the segment time is ``dt_i = 2 ds_i / (v_i + v_{i+1})``;
- node speed upper bound ``u_i`` from :func:`planner.velocity.speed_limits` of the largest
  |kappa| around node i (PAPER.md step 5).

Closed form (PAPER.md eq. 8, note 5): segment i is a circular arc of curvature
``kappa_seg_i`` with initial heading theta_i and chord (dx_i, dy_i), driven at the segment's
mean speed vbar_i = (v_i + v_{i+1}) / 2 with omega_i = kappa_seg_i * vbar_i.

NLP: minimise sum_i 2 ds_i / (sqrt(b_i) + sqrt(b_{i+1})) subject to
``lb_i <= b_i <= u_i^2`` (lb_i = v_min^2, relaxed only on start-from-rest / stop-at-rest ramps),
optional ``|b_{i+1} - b_i| <= 2 a_max ds_i`` and optional ``|alpha| <= alpha_max`` with
alpha = dkappa/ds * v^2 + kappa * a (= d omega / dt, linear in b), and optional fixed end speeds.
With only v and a_max limits active, :func:`forward_backward` is its exact optimum (the
pointwise largest feasible b, and the time decreases in every b_i): it is the independent
oracle in the tests, the NLP's warm start, and the fallback when IPOPT fails.

Solvers are built once per (N, active constraints, wall-time limit) and cached per process
(see :func:`solver_builds`); CasADi functions are not thread-safe, so every build and solve
holds one module lock. Worker processes each have their own cache (ARCHITECTURE.md).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

import casadi as ca
import numpy as np
from trackplan.planner.errors import InvalidInput, SolverFailed
from trackplan.planner.problem import TimingReport
from trackplan.planner.velocity import speed_limits

# --- closed form -----------------------------------------------------------------------------

# Below this |kappa * chord| eq. (8)'s difference arcsin(.) - theta loses digits to
# cancellation (relative error ~ 1e-16 / |kappa chord|), so it is evaluated through the exact
# identity arcsin(p) - arcsin(q) = 2 atan((p - q) / (sqrt(1 - p^2) + sqrt(1 - q^2))), whose
# kappa -> 0 limit is the straight-segment time chord / (v cos theta).
_EQ8_SMALL_TURN = 1e-4


def _atan_over(z: np.ndarray) -> np.ndarray:
    """atan(z) / z, with its limit 1 at z = 0."""
    small = np.abs(z) < 1e-6
    zs = np.where(small, 1.0, z)
    return np.where(small, 1.0 - z * z / 3.0, np.arctan(zs) / zs)


def closed_form_segment_times(
    theta: np.ndarray,
    kappa_seg: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    vbar: np.ndarray,
) -> np.ndarray:
    """Segment times by PAPER.md eq. (8): dt = (arcsin(kappa dx + sin theta) - theta) / omega.

    theta: np.ndarray (N+1,) or (N,), rad, heading at each segment's start (any unwrapping).
    kappa_seg: np.ndarray (N,), 1/m, signed curvature of each segment's arc.
    dx, dy: np.ndarray (N,), m, the segment's chord.
    vbar: np.ndarray (N,), m/s > 0, the speed the segment is driven at; omega = kappa_seg * vbar.
    Returns dt: np.ndarray (N,), s.

    Eq. (8) is derived from x alone (eq. 7), so in world axes it fails where the heading passes
    +-pi/2 on the segment (the arcsin argument leaves [-1, 1], or arcsin returns the wrong
    branch): PAPER.md note 5. It is therefore evaluated in each segment's chord frame (x along
    the chord, dx' = |chord|, theta' = theta - atan2(dy, dx)). A circular arc is symmetric
    about its chord, so theta' = -kappa L / 2 and the argument kappa dx' + sin theta' =
    sin(kappa L / 2) is in [-1, 1] for any heading and either turn direction; for arcs under
    180 degrees arcsin returns the end heading kappa L / 2 directly, and for longer ones
    (|theta'| > pi/2) the other branch sign(kappa) pi - arcsin(.) is taken. Rounding can push
    the argument of a segment that is not exactly an arc past +-1; it is clipped.
    omega = 0 (and |kappa chord| < 1e-4, where the literal form cancels) uses the identity
    described at ``_EQ8_SMALL_TURN``, whose limit is chord / (v cos theta').
    """
    kappa_seg = np.asarray(kappa_seg, dtype=float)
    n = kappa_seg.size
    theta = np.asarray(theta, dtype=float)[:n]
    dx = np.asarray(dx, dtype=float)
    dy = np.asarray(dy, dtype=float)
    vbar = np.asarray(vbar, dtype=float)
    chord = np.hypot(dx, dy)
    th = np.angle(np.exp(1j * (theta - np.arctan2(dy, dx))))  # theta' in (-pi, pi]
    k = kappa_seg
    turn = k * chord
    arg = np.clip(turn + np.sin(th), -1.0, 1.0)
    cos_th = np.cos(th)

    # Eq. (8) as written, in the chord frame.
    end = np.where(cos_th >= 0.0, np.arcsin(arg), np.sign(k) * np.pi - np.arcsin(arg))
    omega = k * vbar
    literal = (np.abs(turn) >= _EQ8_SMALL_TURN) | (cos_th < 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        dt_literal = (end - th) / omega

    # Small turn / straight: arcsin(arg) - th = 2 atan(turn / d), d = sqrt(1-arg^2) + cos th.
    d = np.sqrt(np.maximum(1.0 - arg * arg, 0.0)) + np.maximum(cos_th, 0.0)
    d = np.where(d > 0.0, d, 1.0)
    dt_small = 2.0 * chord * _atan_over(turn / d) / (d * vbar)
    return np.where(literal, dt_literal, dt_small)


def arc_segment_times(ds: np.ndarray, vbar: np.ndarray) -> np.ndarray:
    """Segment times as arc length over speed, ds / vbar, s (np.ndarray (N,)); the closed form
    eq. (8) is this for a circular arc (PAPER.md note 5)."""
    return np.asarray(ds, dtype=float) / np.asarray(vbar, dtype=float)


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


# --- forward-backward ------------------------------------------------------------------------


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


# --- the NLP ---------------------------------------------------------------------------------

# IPOPT settings. tol 1e-10 puts the interior solution within ~1e-9 relative of active bounds,
# well inside the 1e-6 segment-time agreement with the closed form. bound_relax_factor 0: by
# default IPOPT relaxes every bound by 1e-8 absolute, and projecting b back into its bounds
# then changes a_i = (b_{i+1} - b_i) / (2 ds_i) by up to 1e-8 / (2 ds), ~1e-6 of a_max on
# fine paths; unrelaxed, the solution meets the limits to rounding. The warm start from the
# forward-backward profile, usually the optimum or close to it, is kept where it is (small
# warm_start_* pushes, small mu_init) instead of being pushed 1e-2 into the interior; with the
# adaptive mu strategy IPOPT then needs 2-5 iterations (monotone: 6; cold start: 11-19), see
# ``python -m bench plan``.
IPOPT_OPTIONS: dict[str, object] = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-10,
    "acceptable_tol": 1e-8,
    "max_iter": 500,
    "mu_strategy": "adaptive",
    "mu_init": 1e-6,
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "honor_original_bounds": "yes",
    "bound_relax_factor": 0.0,
}

# Relative tolerance of the constraint check on an NLP or fallback solution.
CONSTRAINT_RTOL = 1e-6
# Most solvers kept per process (each holds its CasADi graph and IPOPT state).
SOLVER_CACHE_SIZE = 32

_SOLVERS: OrderedDict[tuple, ca.Function] = OrderedDict()
_SOLVER_LOCK = threading.Lock()
_BUILDS = 0


def solver_builds() -> int:
    """How many NLP solvers this process has built (a cache hit does not count)."""
    return _BUILDS


def clear_solver_cache() -> None:
    """Forget every cached solver (the build counter keeps counting)."""
    with _SOLVER_LOCK:
        _SOLVERS.clear()


def _build_solver(n: int, accel: bool, alpha: bool, start_fixed: bool, end_fixed: bool,
                  max_wall_time: float) -> ca.Function:
    """The NLP over N = n segments as a CasADi nlpsol, parametric in the path.

    x = b (N+1,); p = [ds (N), b_start, b_end] plus, with alpha, [kappa (N+1), dkappa_ds (N+1)].
    Every bound (u^2, v_min^2 and the ramps, fixed end speeds, a_max, alpha_max) is an
    lbx / ubx / lbg / ubg number of the call, so one solver serves every path with N segments.
    g rows: [a_i = (b_{i+1} - b_i) / (2 ds_i) (N) if accel] + [alpha at node i (N), alpha at
    node i+1 (N), both with a_i, if alpha].
    A fixed end speed enters the objective as the parameter b_start (b_end), not as the (fixed)
    variable: at rest, b = 0, d sqrt(b) / db is infinite, and IPOPT evaluates the gradient of
    fixed variables too.
    """
    b = ca.SX.sym("b", n + 1)
    ds = ca.SX.sym("ds", n)
    b_ends = ca.SX.sym("b_ends", 2)
    params = [ds, b_ends]
    b_obj = ca.vertcat(b_ends[0] if start_fixed else b[0], b[1:n], b_ends[1] if end_fixed else b[n])
    root = ca.sqrt(b_obj)
    # Total time, exact for constant acceleration between nodes.
    f = ca.sum1(2.0 * ds / (root[:-1] + root[1:]))
    # Rows in physical units (a in m/s^2, alpha in rad/s^2), not 2 a ds: IPOPT relaxes every
    # bound by bound_relax_factor * max(1, |bound|) absolute, which is then small relative to
    # the limit.
    a = (b[1:] - b[:-1]) / (2.0 * ds)
    rows = []
    if accel:
        rows.append(a)
    if alpha:
        kappa = ca.SX.sym("kappa", n + 1)
        dkappa = ca.SX.sym("dkappa", n + 1)
        params += [kappa, dkappa]
        rows.append(dkappa[:-1] * b[:-1] + kappa[:-1] * a)
        rows.append(dkappa[1:] * b[1:] + kappa[1:] * a)
    g = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    nlp = {"x": b, "p": ca.vertcat(*params), "f": f, "g": g}
    # No parametric sensitivities: d f / d b_start is infinite at rest, and nobody uses them.
    opts = {"print_time": False, "calc_lam_p": False,
            "ipopt": {**IPOPT_OPTIONS, "max_wall_time": max_wall_time}}
    return ca.nlpsol(f"timing_{n}", "ipopt", nlp, opts)


def _solver(key: tuple) -> ca.Function:
    """The cached solver for key = (n, accel, alpha, start_fixed, end_fixed, max_wall_time)
    (the caller holds _SOLVER_LOCK)."""
    global _BUILDS
    solver = _SOLVERS.get(key)
    if solver is None:
        solver = _build_solver(*key)
        _BUILDS += 1
        _SOLVERS[key] = solver
        while len(_SOLVERS) > SOLVER_CACHE_SIZE:
            _SOLVERS.popitem(last=False)
    else:
        _SOLVERS.move_to_end(key)
    return solver


@dataclass(frozen=True)
class NlpResult:
    """One IPOPT solve. v: np.ndarray (N+1,) m/s (clipped to the bounds); status: IPOPT's
    return_status; success: CasADi's success flag; iterations; solve_time: wall time, s."""

    v: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_time: float


def solve_nlp(
    s: np.ndarray,
    u: np.ndarray,
    lb: np.ndarray,
    *,
    a_max: float | None = None,
    alpha_max: float | None = None,
    kappa: np.ndarray | None = None,
    dkappa_ds: np.ndarray | None = None,
    v_start: float | None = None,
    v_end: float | None = None,
    v_warm: np.ndarray | None = None,
    max_wall_time: float = 5.0,
) -> NlpResult:
    """Minimise the travel time over the nodes with IPOPT (the solver is cached, see module doc).

    s, u, lb: np.ndarray (N+1,): node arc length m, speed upper and lower bounds m/s.
    kappa, dkappa_ds: np.ndarray (N+1,) signed, needed when alpha_max is set.
    v_start, v_end: fixed end speeds m/s or None. v_warm: warm start (N+1,) m/s (default:
    forward-backward). Does not raise on solver failure: check ``success``.
    """
    s = np.asarray(s, dtype=float)
    n = s.size - 1
    ds = np.diff(s)
    ub2 = np.square(np.asarray(u, dtype=float))
    lb2 = np.minimum(np.square(np.asarray(lb, dtype=float)), ub2)
    if v_start is not None:
        lb2[0] = ub2[0] = v_start**2
    if v_end is not None:
        lb2[-1] = ub2[-1] = v_end**2
    if v_warm is None:
        v_warm = forward_backward(s, u, a_max=a_max, v_start=v_start, v_end=v_end)
    x0 = np.clip(np.square(v_warm), lb2, ub2)

    params = [ds, [lb2[0], lb2[-1]]]
    lbg, ubg = [], []
    if a_max is not None:
        lbg.append(np.full(n, -a_max))
        ubg.append(np.full(n, a_max))
    if alpha_max is not None:
        params += [np.asarray(kappa, dtype=float), np.asarray(dkappa_ds, dtype=float)]
        lbg.append(np.full(2 * n, -alpha_max))
        ubg.append(np.full(2 * n, alpha_max))
    args = {"x0": x0, "p": np.concatenate(params), "lbx": lb2, "ubx": ub2}
    if lbg:
        args["lbg"] = np.concatenate(lbg)
        args["ubg"] = np.concatenate(ubg)

    with _SOLVER_LOCK:
        solver = _solver((n, a_max is not None, alpha_max is not None, v_start is not None,
                          v_end is not None, float(max_wall_time)))
        t0 = time.perf_counter()
        out = solver(**args)
        solve_time = time.perf_counter() - t0
        stats = solver.stats()
    b = np.clip(np.asarray(out["x"], dtype=float).ravel(), lb2, ub2)
    return NlpResult(
        v=np.sqrt(b),
        status=str(stats.get("return_status", "unknown")),
        success=bool(stats.get("success", False)) and bool(np.all(np.isfinite(b))),
        iterations=int(stats.get("iter_count", 0)),
        solve_time=solve_time,
    )


def constraint_violations(
    s: np.ndarray,
    v: np.ndarray,
    u: np.ndarray,
    lb: np.ndarray,
    *,
    a_max: float | None = None,
    alpha_max: float | None = None,
    kappa: np.ndarray | None = None,
    dkappa_ds: np.ndarray | None = None,
    v_start: float | None = None,
    v_end: float | None = None,
    rtol: float = CONSTRAINT_RTOL,
) -> list[str]:
    """Every constraint of the NLP that the node speeds ``v`` (N+1,) break, as messages naming
    the limit and where (empty: feasible). Bounds are checked to ``rtol`` relative."""
    s = np.asarray(s, dtype=float)
    v = np.asarray(v, dtype=float)
    ds = np.diff(s)
    out: list[str] = []

    def first(mask: np.ndarray, what: str, index_s: np.ndarray) -> None:
        if np.any(mask):
            i = int(np.argmax(mask))
            out.append(f"{what} at s = {index_s[i]:.4f} m ({int(np.count_nonzero(mask))} place(s))")

    first(v > u * (1 + rtol), "speed above the v_max / omega_max limit", s)
    first(v < lb * (1 - rtol), "speed below v_min", s)
    if v_start is not None and abs(v[0] - v_start) > rtol * max(v_start, 1.0):
        out.append(f"start speed {v[0]:.6g} m/s instead of options.start_speed = {v_start}")
    if v_end is not None and abs(v[-1] - v_end) > rtol * max(v_end, 1.0):
        out.append(f"end speed {v[-1]:.6g} m/s instead of options.end_speed = {v_end}")
    a = segment_accelerations(ds, v)
    if a_max is not None:
        first(np.abs(a) > a_max * (1 + rtol), f"|a| above a_max = {a_max} m/s^2", s[:-1])
    if alpha_max is not None:
        alpha = np.max(np.abs(angular_accelerations(kappa, dkappa_ds, v, a)), axis=1)
        first(alpha > alpha_max * (1 + rtol), f"|alpha| above alpha_max = {alpha_max} rad/s^2",
              s[:-1])
    return out


# --- the stage -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """Speeds and times at the path's nodes.

    v: np.ndarray (N+1,), m/s, node speeds. t: np.ndarray (N+1,), s, node times, t[0] = 0.
    dt: np.ndarray (N,), s, segment times. a: np.ndarray (N,), m/s^2, constant acceleration
    on each segment, (v_{i+1}^2 - v_i^2) / (2 ds_i).
    method: "nlp", "closed_form" or "forward_backward" (the NLP's fallback).
    status: IPOPT's return_status, or "closed_form". iterations: IPOPT iterations (0 without
    NLP). solve_time: s, wall time of the method's own computation.
    """

    v: np.ndarray
    t: np.ndarray
    dt: np.ndarray
    a: np.ndarray
    method: str
    status: str
    iterations: int
    solve_time: float

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(self.t[-1])


def _profile(ds, v, dt, method, status, iterations, solve_time) -> SpeedProfile:
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return SpeedProfile(v=v, t=t, dt=dt, a=segment_accelerations(ds, v), method=method,
                        status=status, iterations=iterations, solve_time=solve_time)


def _as_array(name: str, value, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise InvalidInput(f"{name} must have shape ({size},), got {arr.shape}", field=name)
    if not np.all(np.isfinite(arr)):
        raise InvalidInput(f"{name} must be finite", field=name)
    return arr


def _check_end_speed(name: str, speed: float | None, limit: float, where: str, *,
                     v_min: float, a_max: float | None) -> None:
    if speed is None:
        return
    if not (np.isfinite(speed) and speed >= 0):
        raise InvalidInput(f"{name} must be finite and >= 0, got {speed!r}", field=name)
    if speed < v_min and a_max is None:
        what = "0 (from / to rest)" if speed == 0 else f"{speed} m/s, below v_min = {v_min} m/s,"
        raise InvalidInput(
            f"{name} = {what} needs an acceleration limit: set robot.a_max", field=name)
    if speed > limit * (1 + 1e-12):
        raise InvalidInput(
            f"{name} = {speed} m/s exceeds the speed limit {limit:.6g} m/s {where} "
            "(v_max, or omega_max / |kappa| there)", field=name)


def assign_time(
    s: np.ndarray,
    theta: np.ndarray,
    kappa_seg: np.ndarray,
    kappa: np.ndarray,
    dkappa_ds: np.ndarray,
    kappa_abs_max: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    *,
    v_min: float,
    v_max: float,
    omega_max: float,
    a_max: float | None = None,
    alpha_max: float | None = None,
    start_speed: float | None = None,
    end_speed: float | None = None,
    method: str = "nlp",
    max_wall_time: float = 5.0,
) -> tuple[SpeedProfile, TimingReport, list[str]]:
    """Give the path's nodes speeds and times (PAPER.md steps 5 and 6, and the NLP).

    s: (N+1,) m, strictly increasing. theta: (N+1,) rad, heading at the nodes. kappa_seg: (N,)
    1/m, (theta_{i+1} - theta_i) / ds_i. kappa, dkappa_ds: (N+1,) signed curvature 1/m and its
    arc-length derivative 1/m^2 at the nodes (alpha constraint). kappa_abs_max: (N+1,) 1/m,
    the largest |kappa| around each node (speed bound). dx, dy: (N,) m, segment chords.

    method "closed_form": the spatial speeds u (step 5), or with a_max or fixed end speeds the
    forward-backward profile under u (the paper never enforces a_max, note 6), each segment
    timed by eq. (8) at its mean speed. method "nlp": IPOPT; if it fails or times out, the
    forward-backward profile when it meets every constraint (with a warning naming the solver
    status), else SolverFailed.

    The report always carries ``closed_form_duration`` (the closed-form method's profile timed
    by eq. 8). For "nlp", ``max_relative_dt_deviation`` = max_i |dt_i - dt_cf_i| / dt_cf_i
    between the returned profile's segment times and that closed form's; it is <= 1e-6 when
    neither a_max nor alpha_max is set (and with a_max alone too, the NLP optimum then being
    the forward-backward profile), and legitimately larger with alpha_max.
    Returns (profile, report, warnings).
    """
    if method not in ("nlp", "closed_form"):
        raise InvalidInput(f'options.timing must be "nlp" or "closed_form", got {method!r}',
                           field="options.timing")
    s = np.asarray(s, dtype=float)
    if s.ndim != 1 or s.size < 2:
        raise InvalidInput("the path needs at least 2 timing nodes", field="s")
    n = s.size - 1
    s = _as_array("s", s, n + 1)
    ds = np.diff(s)
    if np.any(ds <= 0):
        i = int(np.argmax(ds <= 0))
        raise InvalidInput(f"arc length must increase strictly; it does not at node {i + 1} "
                           f"(s = {s[i + 1]:.6g} m)", field="s")
    theta = _as_array("theta", theta, n + 1)
    kappa_seg = _as_array("kappa_seg", kappa_seg, n)
    kappa = _as_array("kappa", kappa, n + 1)
    dkappa_ds = _as_array("dkappa_ds", dkappa_ds, n + 1)
    kappa_abs_max = _as_array("kappa_abs_max", kappa_abs_max, n + 1)
    dx = _as_array("dx", dx, n)
    dy = _as_array("dy", dy, n)
    if max_wall_time is None or not (np.isfinite(max_wall_time) and max_wall_time > 0):
        raise InvalidInput(f"options.nlp_max_wall_time must be > 0, got {max_wall_time!r}",
                           field="options.nlp_max_wall_time")

    u = speed_limits(kappa_abs_max, v_min, v_max, omega_max, s=s)
    _check_end_speed("options.start_speed", start_speed, u[0], "at the start",
                     v_min=v_min, a_max=a_max)
    _check_end_speed("options.end_speed", end_speed, u[-1], "at the goal",
                     v_min=v_min, a_max=a_max)
    if start_speed == 0 and end_speed == 0 and n < 2:
        raise InvalidInput("starting and stopping at rest needs at least 3 timing nodes",
                           field="options.end_speed")

    # The closed-form method: paper steps 5 + 6, plus a_max / end speeds by forward-backward.
    t0 = time.perf_counter()
    v_fb = forward_backward(s, u, a_max=a_max, v_start=start_speed, v_end=end_speed)
    _check_reachable(s, v_fb, start_speed, end_speed, a_max)
    dt_cf = closed_form_segment_times(theta, kappa_seg, dx, dy, 0.5 * (v_fb[:-1] + v_fb[1:]))
    cf_time = time.perf_counter() - t0
    closed_form_duration = float(np.sum(dt_cf))
    warnings: list[str] = []

    if method == "closed_form":
        profile = _profile(ds, v_fb, dt_cf, "closed_form", "closed_form", 0, cf_time)
        report = TimingReport(
            method="closed_form", status="closed_form", iterations=0, points=n + 1,
            solve_time=cf_time, closed_form_duration=closed_form_duration,
            nlp_duration=None, max_relative_dt_deviation=None,
        )
        return profile, report, warnings

    lb = speed_lower_bounds(s, v_min, a_max=a_max, v_start=start_speed, v_end=end_speed)
    limits = dict(a_max=a_max, alpha_max=alpha_max, kappa=kappa, dkappa_ds=dkappa_ds,
                  v_start=start_speed, v_end=end_speed)
    result = solve_nlp(s, u, lb, v_warm=v_fb, max_wall_time=max_wall_time, **limits)
    broken = constraint_violations(s, result.v, u, lb, **limits) if result.success else []
    if result.success and not broken:
        v, used = result.v, "nlp"
    else:
        fb_broken = constraint_violations(s, v_fb, u, lb, **limits)
        why = f"IPOPT status {result.status}" + (
            f", solution breaks: {broken[0]}" if broken else "")
        if fb_broken:
            raise SolverFailed(
                f"the timing NLP failed ({why}) and the forward-backward fallback breaks a "
                f"constraint: {fb_broken[0]}", status=result.status,
                field="robot.alpha_max" if "alpha_max" in fb_broken[0] else None)
        v, used = v_fb, "forward_backward"
        warnings.append(
            f"timing NLP did not solve ({why} after {result.iterations} iterations, "
            f"{result.solve_time:.3f} s); using the forward-backward profile, which meets "
            "every constraint")
    dt = node_segment_times(ds, v)
    duration = float(np.sum(dt))
    nlp_duration = duration if used == "nlp" else None
    profile = _profile(ds, v, dt, used, result.status, result.iterations, result.solve_time)
    report = TimingReport(
        method=used, status=result.status, iterations=result.iterations, points=n + 1,
        solve_time=result.solve_time, closed_form_duration=closed_form_duration,
        nlp_duration=nlp_duration,
        max_relative_dt_deviation=float(np.max(np.abs(dt - dt_cf) / dt_cf)),
    )
    return profile, report, warnings


def _check_reachable(s, v_fb, start_speed, end_speed, a_max) -> None:
    """A fixed end speed the acceleration limit cannot connect to the rest of the path."""
    tol = 1e-9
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
