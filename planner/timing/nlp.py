"""The timing NLP in CasADi / IPOPT, and the per-process cache of its compiled solvers.

Minimise sum_i 2 ds_i / (sqrt(b_i) + sqrt(b_{i+1})) over b = v^2 at the nodes subject to
``lb_i^2 <= b_i <= u_i^2``, optional ``|b_{i+1} - b_i| <= 2 a_max ds_i``, optional
``|alpha| <= alpha_max`` (see :mod:`.constraints`) and optional fixed end speeds.

Solvers are built once per (N, active constraints, wall-time limit) and cached per process
(see :func:`solver_builds`); CasADi functions are not thread-safe, so every build and solve
holds one module lock. Worker processes each have their own cache (docs/architecture.md).
"""

from __future__ import annotations

import threading
import time
from collections.abc import MutableMapping
from dataclasses import dataclass
from typing import Any

import cachetools
import casadi as ca
import numpy as np

from trackplan.planner.timing.constraints import SpeedBounds
from trackplan.planner.timing.limits import TimingLimits
from trackplan.planner.timing.path import TimingPath
from trackplan.planner.timing.profile import forward_backward, node_segment_times
from trackplan.planner.timing.reach import pair_rows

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

# Per active constraint set, what differs from IPOPT_OPTIONS (measured with python -m bench
# plan). "plain" (speed and a_max only): the forward-backward warm start is the optimum, and
# IPOPT confirms it in 2-5 iterations. With alpha (or jerk) rows the warm start is not the
# optimum and sits on many constraints at once, where an interior-point method crawls: a
# start pushed into the interior (no warm-start pushes, mu_init 0.01) takes about a third
# fewer iterations than the one kept on the bounds; the monotone mu strategy a few more
# iterations than the adaptive one but no quality-function search in each (half the time
# per iteration there); 1e-7 (scaled: relative to the duration and to each limit) is well
# inside the 1e-6 constraint check and the durations' 1e-4 agreement with the reachability
# oracle.
_INTERIOR_START: dict[str, object] = {
    "warm_start_init_point": "no",
    "mu_strategy": "monotone",
    "mu_init": 1e-2,
    "tol": 1e-7,
    "constr_viol_tol": 1e-8,
    "acceptable_tol": 1e-6,
    "acceptable_iter": 2,
}
MODE_OPTIONS: dict[str, dict[str, object]] = {
    "plain": {},
    "alpha": dict(_INTERIOR_START),
    "jerk": dict(_INTERIOR_START),
}


def ipopt_options(alpha: bool, jerk: bool) -> dict[str, object]:
    """IPOPT's options for a solver with (or without) alpha rows and jerk rows."""
    mode = "jerk" if jerk else "alpha" if alpha else "plain"
    return {**IPOPT_OPTIONS, **MODE_OPTIONS[mode]}


# Alpha rows per segment a solver carries: the fewest of these that hold every row some
# profile in the node box could break (see alpha_row_scores); the others hold anyway, so the
# NLP stays exact at every constraint point. IPOPT's cost per iteration grows with the rows,
# and on straight runs and gentle curves most constraint points cannot bind.
ALPHA_SLOT_COUNTS = (1, 2, 4, 8, 16)

# The jerk rows keep the model's jerk (the change of the constant segment accelerations over
# the time between the segments' midpoints) under this fraction of jerk_max: the same
# accelerations seen through 0.1 s windows, as the samples are checked, read up to about 10 %
# higher where the segments are a few hundredths of a second long (the windows' Riemann sums
# of the steps).
JERK_MODEL_FACTOR = 0.85

# Most solvers kept per process (each holds its CasADi graph and IPOPT state).
SOLVER_CACHE_SIZE = 32


def _solver_cache() -> MutableMapping[tuple, Any]:
    """The solver cache: the SOLVER_CACHE_SIZE least recently used solvers (cachetools, the
    one LRU implementation the project uses)."""
    return cachetools.LRUCache(maxsize=SOLVER_CACHE_SIZE)


_SOLVERS = _solver_cache()
_SOLVER_LOCK = threading.Lock()
_BUILDS = 0


def solver_builds() -> int:
    """How many NLP solvers this process has built (a cache hit does not count)."""
    return _BUILDS


def clear_solver_cache() -> None:
    """Forget every cached solver (the build counter keeps counting)."""
    with _SOLVER_LOCK:
        _SOLVERS.clear()


def _build_solver(n: int, q: int, accel: bool, alpha: bool, jerk: bool, start_fixed: bool,
                  end_fixed: bool, max_wall_time: float) -> ca.Function:
    """The NLP over N = n segments with q alpha rows each, as a CasADi nlpsol,
    parametric in the path.

    Scaled so IPOPT's tolerances are relative: x = b / b_ref (b_ref = v_max^2, x in [0, 1]),
    the objective is the total time over t_ref (the warm start's duration), every row is a
    limit's fraction in [-1, 1]. p = [ds (N), b_ends (2), b_ref, t_ref] plus, with alpha,
    [p0 (N q), p1 (N q)] (alpha = p0 b_i + p1 b_{i+1} at each point, already over alpha_max),
    plus 1 / a_max with accel and 1 / jerk_max with jerk.
    g rows: [a_i / a_max (N) if accel] + [alpha / alpha_max (N q) if alpha] +
    [(a_{i+1} - a_i) / (jerk_max (dt_i + dt_{i+1}) / 2) (N - 1) if jerk].
    A fixed end speed enters the objective (and the segment times of the jerk rows) as the
    parameter b_start (b_end), not as the (fixed) variable: at rest, b = 0, d sqrt(b) / db is
    infinite, and IPOPT evaluates the gradient of fixed variables too.
    """
    x = ca.SX.sym("x", n + 1)
    ds = ca.SX.sym("ds", n)
    b_ends = ca.SX.sym("b_ends", 2)
    b_ref = ca.SX.sym("b_ref")
    t_ref = ca.SX.sym("t_ref")
    params = [ds, b_ends, b_ref, t_ref]
    b = b_ref * x
    b_obj = ca.vertcat(b_ends[0] if start_fixed else b[0], b[1:n], b_ends[1] if end_fixed else b[n])
    root = ca.sqrt(b_obj)
    # Total time, exact for constant acceleration between nodes.
    dt = 2.0 * ds / (root[:-1] + root[1:])
    f = ca.sum1(dt) / t_ref
    a = (b[1:] - b[:-1]) / (2.0 * ds)
    rows = []
    if accel:
        inv_a = ca.SX.sym("inv_a")
        params.append(inv_a)
        rows.append(a * inv_a)
    if alpha:
        p0 = ca.SX.sym("p0", n, q)
        p1 = ca.SX.sym("p1", n, q)
        params += [ca.vec(p0), ca.vec(p1)]
        rows.append(ca.vec(p0 * ca.repmat(b[:-1], 1, q) + p1 * ca.repmat(b[1:], 1, q)))
    if jerk:
        inv_j = ca.SX.sym("inv_j")
        params.append(inv_j)
        rows.append((a[1:] - a[:-1]) * inv_j / (0.5 * (dt[:-1] + dt[1:])))
    g = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    nlp = {"x": x, "p": ca.vertcat(*params), "f": f, "g": g}
    # No parametric sensitivities: d f / d b_start is infinite at rest, and nobody uses them.
    opts: dict[str, Any] = {"print_time": False, "calc_lam_p": False,
                             "ipopt": {**ipopt_options(alpha, jerk),
                                       "max_wall_time": max_wall_time}}
    return ca.nlpsol(f"timing_{n}", "ipopt", nlp, opts)


def _solver(key: tuple) -> ca.Function:
    """The cached solver for key = (n, accel, alpha, start_fixed, end_fixed, max_wall_time),
    built on a miss (the caller holds _SOLVER_LOCK)."""
    global _BUILDS
    try:
        return _SOLVERS[key]
    except KeyError:
        pass
    solver = _build_solver(*key)
    _BUILDS += 1
    _SOLVERS[key] = solver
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


def squared_bounds(bounds: SpeedBounds, limits: TimingLimits) -> tuple[np.ndarray, np.ndarray]:
    """(lbx, ubx), each (N+1,) m^2/s^2: the bounds on b = v^2, fixed end speeds pinned."""
    ub2 = np.square(bounds.upper)
    lb2 = np.minimum(np.square(bounds.lower), ub2)
    if limits.start_speed is not None:
        lb2[0] = ub2[0] = limits.start_speed**2
    if limits.end_speed is not None:
        lb2[-1] = ub2[-1] = limits.end_speed**2
    return lb2, ub2


def alpha_row_scores(p0: np.ndarray, p1: np.ndarray, lb2: np.ndarray,
                     ub2: np.ndarray) -> np.ndarray:
    """(N, Q): the largest |p0 b_i + p1 b_{i+1}| (|alpha| / alpha_max) of each alpha row over
    the node box [lb2, ub2] (N+1,) (a linear function's largest |value| on a box is at a
    corner). Rows at most 1 hold for every feasible profile: dropping them keeps the NLP
    exact."""
    corners = [p0 * x[:-1, None] + p1 * y[1:, None] for x in (lb2, ub2) for y in (lb2, ub2)]
    return np.max(np.abs(corners), axis=0)


def sparse_alpha_rows(path: TimingPath, limits: TimingLimits, v: np.ndarray) -> np.ndarray:
    """(N, Q) bool: the alpha rows a first solve carries, the segment's two ends and the
    interior point where |alpha| is largest at node speeds v (N+1,) m/s (the warm start).
    alpha(lam) is smooth inside a segment, so near the warm start its largest value stays
    near that point, and the solution breaks the other points by far less than the samples'
    tolerance; a solution that does not is solved again with every row."""
    assert limits.alpha_max is not None
    rows = pair_rows(path.ds, None, 1.0, path.lam, path.kappa_pts, path.dkappa_pts)
    b = np.square(v)
    value = np.abs(rows.c0[:, 0::2] * b[:-1, None] + rows.c1[:, 0::2] * b[1:, None])
    value[:, [0, -1]] = -np.inf
    out = np.zeros(value.shape, dtype=bool)
    out[:, [0, -1]] = True
    out[np.arange(value.shape[0]), np.argmax(value, axis=1)] = True
    return out


def alpha_slots(score: np.ndarray) -> tuple[int, np.ndarray]:
    """(R, order): rows per segment (the fewest of ALPHA_SLOT_COUNTS that hold every row
    some profile in the box can break) and order (N, R) the points to carry, by decreasing
    score (N, Q), the largest |alpha| / alpha_max over the box (:func:`alpha_row_scores`)."""
    needed = score > 1.0
    most = int(np.max(np.count_nonzero(needed, axis=1))) if needed.size else 0
    r = next((c for c in ALPHA_SLOT_COUNTS if c >= most), score.shape[1])
    r = min(r, score.shape[1])
    order = np.argsort(-score, axis=1, kind="stable")[:, :r]
    return r, order


def _solver_arguments(path: TimingPath, limits: TimingLimits, lb2: np.ndarray,
                      ub2: np.ndarray, b_warm: np.ndarray,
                      carry: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The numbers of one call of the solver built by :func:`_build_solver`."""
    n = path.n
    b_ref = limits.v_max**2
    x0 = np.clip(b_warm, lb2, ub2)
    t_ref = float(np.sum(node_segment_times(path.ds, np.sqrt(x0)))) if np.all(
        x0[:-1] + x0[1:] > 0) else float(np.sum(path.ds)) / limits.v_max
    params: list = [path.ds, [lb2[0], lb2[-1]], [b_ref], [max(t_ref, 1e-9)]]
    lbg, ubg = [], []
    if limits.a_max is not None:
        params.append([1.0 / limits.a_max])
        lbg.append(np.full(n, -1.0))
        ubg.append(np.full(n, 1.0))
    if limits.alpha_max is not None:
        rows = pair_rows(path.ds, None, 1.0, path.lam, path.kappa_pts, path.dkappa_pts)
        # pair_rows gives +row, -row per point; the NLP takes each point once, over alpha_max,
        # and only the rows some feasible profile could break (unused slots are zero rows)
        p0 = rows.c0[:, 0::2] / limits.alpha_max
        p1 = rows.c1[:, 0::2] / limits.alpha_max
        score = alpha_row_scores(p0, p1, lb2, ub2)
        if carry is not None:
            # only the rows asked for: the caller checks the others on the solution
            score = np.where(carry, score, np.minimum(score, 1.0))
        _, order = alpha_slots(score)
        keep = np.take_along_axis(score, order, axis=1) > 1.0
        p0 = np.where(keep, np.take_along_axis(p0, order, axis=1), 0.0)
        p1 = np.where(keep, np.take_along_axis(p1, order, axis=1), 0.0)
        params += [p0.ravel(order="F"), p1.ravel(order="F")]
        alpha_slot_count = p0.shape[1]
        lbg.append(np.full(p0.size, -1.0))
        ubg.append(np.full(p0.size, 1.0))
    if limits.jerk_max is not None:
        params.append([1.0 / (JERK_MODEL_FACTOR * limits.jerk_max)])
        lbg.append(np.full(n - 1, -1.0))
        ubg.append(np.full(n - 1, 1.0))
    args: dict[str, Any] = {"x0": x0 / b_ref, "p": np.concatenate([np.ravel(p) for p in params]),
            "lbx": lb2 / b_ref, "ubx": ub2 / b_ref}
    if lbg:
        args["lbg"] = np.concatenate(lbg)
        args["ubg"] = np.concatenate(ubg)
    if limits.alpha_max is not None:
        args["alpha_slots"] = alpha_slot_count
    return args


def solve_nlp(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds, *,
              v_warm: np.ndarray | None = None, max_wall_time: float = 5.0,
              carry: np.ndarray | None = None) -> NlpResult:
    """Minimise the travel time over the path's nodes with IPOPT (the solver is cached, see
    the module doc) under ``limits`` and the node ``bounds``.

    v_warm: warm start (N+1,) m/s (default: the forward-backward profile). max_wall_time: s,
    IPOPT's limit. carry: (N, Q) bool, the constraint points whose alpha rows to carry
    (default: every row some profile in the node box can break, exact at every point; with
    fewer the caller checks the others, see :func:`sparse_alpha_rows`). Does not raise on
    solver failure: check ``success``.
    """
    lb2, ub2 = squared_bounds(bounds, limits)
    if v_warm is None:
        v_warm = forward_backward(path.s, bounds.upper, a_max=limits.a_max,
                                  v_start=limits.start_speed, v_end=limits.end_speed)
    args = _solver_arguments(path, limits, lb2, ub2, np.square(v_warm), carry)
    q = args.pop("alpha_slots", 0)
    key = (path.n, int(q), limits.a_max is not None, limits.alpha_max is not None,
           limits.jerk_max is not None and path.n > 1, limits.start_speed is not None,
           limits.end_speed is not None, float(max_wall_time))
    with _SOLVER_LOCK:
        solver = _solver(key)
        t0 = time.perf_counter()
        out = solver(**args)
        solve_time = time.perf_counter() - t0
        stats = solver.stats()
    b = np.clip(np.asarray(out["x"], dtype=float).ravel() * limits.v_max**2, lb2, ub2)
    return NlpResult(
        v=np.sqrt(b),
        status=str(stats.get("return_status", "unknown")),
        success=bool(stats.get("success", False)) and bool(np.all(np.isfinite(b))),
        iterations=int(stats.get("iter_count", 0)),
        solve_time=solve_time,
    )
