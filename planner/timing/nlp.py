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

from trackplan.planner.timing.active import AT_UPPER_RTOL, build_packed, solve_active
from trackplan.planner.timing.barrier import barrier_point, duality_gap
from trackplan.planner.timing.constraints import SpeedBounds
from trackplan.planner.timing.limits import TimingLimits
from trackplan.planner.timing.path import TimingPath
from trackplan.planner.timing.profile import (
    forward_backward,
    forward_backward_multipliers,
    node_segment_times,
)
from trackplan.planner.timing.reach import PairRows, marginal_sets, needed_rows, pair_rows

# IPOPT settings. tol 1e-10 puts the interior solution within ~1e-9 relative of active bounds,
# well inside the 1e-6 segment-time agreement with the closed form. bound_relax_factor 0: by
# default IPOPT relaxes every bound by 1e-8 absolute, and projecting b back into its bounds
# then changes a_i = (b_{i+1} - b_i) / (2 ds_i) by up to 1e-8 / (2 ds), ~1e-6 of a_max on
# fine paths; unrelaxed, the solution meets the limits to rounding. No MUMPS scaling: x, f and
# every row are scaled to order one by construction (see _build_solver), and MUMPS' own
# scaling was about a third of the time of each factorisation (python -m bench plan).
# The warm start (with its multipliers, see solve_nlp) is kept where it is: warm_start_*
# pushes of 1e-12 instead of 1e-2 into the interior, and mu starts at 1e-11, below the
# complementarity the start already has; at the optimum IPOPT then stops at iteration 0.
IPOPT_OPTIONS: dict[str, object] = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-10,
    "acceptable_tol": 1e-8,
    "max_iter": 500,
    "mu_strategy": "monotone",
    "mu_init": 1e-11,
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-12,
    "warm_start_bound_frac": 1e-12,
    "warm_start_slack_bound_push": 1e-12,
    "warm_start_slack_bound_frac": 1e-12,
    "warm_start_mult_bound_push": 1e-12,
    "honor_original_bounds": "yes",
    "bound_relax_factor": 0.0,
    "mumps_scaling": 0,
    "mumps_permuting_scaling": 0,
}

# Per active constraint set, what differs from IPOPT_OPTIONS (measured with python -m bench
# plan). "plain" (speed and a_max only): the forward-backward warm start is the optimum, and
# with its multipliers IPOPT confirms it at iteration 0 (without them, 3-5 iterations). With
# alpha (or jerk) rows the warm start is not the optimum and sits on many constraints at
# once, where an interior-point method crawls: a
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
    """The NLP over N = n segments as a CasADi nlpsol, parametric in the path.

    Scaled so IPOPT's tolerances are relative: x = b / b_ref (b_ref = v_max^2, x in [0, 1]),
    the objective is the total time over t_ref (the warm start's duration), every row is a
    limit's fraction. p = [ds (N), b_ends (2), b_ref, t_ref] plus, with accel, 1 / a_max;
    with alpha, the pair rows [w0 (N q), w1 (N q)] (each row w0 x_i + w1 x_{i+1}, its bounds
    in lbg / ubg: q slots per segment, see :func:`pair_slots`; they carry a_max too); plus
    1 / jerk_max with jerk.
    g rows: [a_i / a_max (N) if accel and not alpha] + [pair rows (N q) if alpha] +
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
    if accel and not alpha:
        inv_a = ca.SX.sym("inv_a")
        params.append(inv_a)
        rows.append(a * inv_a)
    if alpha:
        w0 = ca.SX.sym("w0", n, q)
        w1 = ca.SX.sym("w1", n, q)
        params += [ca.vec(w0), ca.vec(w1)]
        rows.append(ca.vec(w0 * ca.repmat(x[:-1], 1, q) + w1 * ca.repmat(x[1:], 1, q)))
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


# Pair-row slots per segment an alpha solver carries: the fewest of these that hold the rows
# of the segment that needs most (see pair_problem); IPOPT's cost per iteration grows with
# the rows, and after the elimination of implied rows most segments need one or none.
PAIR_SLOT_COUNTS = (1, 2, 3, 4, 6, 9, 12, 17)


@dataclass(frozen=True)
class PairProblem:
    """The alpha NLP's rows, q slots per segment: lo <= w0 b_i + w1 b_{i+1} <= hi, each
    np.ndarray (N, q) (b in m^2/s^2; unused slots, used False, are zero rows)."""

    q: int
    used: np.ndarray
    w0: np.ndarray
    w1: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def pair_problem(rows: PairRows, box_lo: np.ndarray, box_hi: np.ndarray) -> PairProblem:
    """The rows of ``rows`` (as :func:`.reach.pair_rows` gives them: +row, -row per point,
    bound d > 0) that the node box [box_lo, box_hi] (N+1,) m^2/s^2 and the segment's other
    rows do not imply (:func:`.reach.needed_rows`), one slot per point with either side
    needed: with that box, the same feasible set as every row."""
    keep = needed_rows(rows, box_lo, box_hi)
    up, down = keep[:, 0::2], keep[:, 1::2]
    point = up | down
    count = int(np.max(np.count_nonzero(point, axis=1))) if point.size else 0
    q = next((c for c in PAIR_SLOT_COUNTS if c >= max(count, 1)), point.shape[1])
    order = np.argsort(~point, axis=1, kind="stable")[:, :q]
    n = point.shape[0]
    take = np.take_along_axis
    used = take(point, order, axis=1)
    d = take(rows.d[:, 0::2], order, axis=1)
    w0 = np.where(used, take(rows.c0[:, 0::2], order, axis=1) / d, 0.0)
    w1 = np.where(used, take(rows.c1[:, 0::2], order, axis=1) / d, 0.0)
    # an unused slot is the zero row with bounds [-1, 1]: a row without bounds makes the
    # KKT matrix singular, and IPOPT then regularises it in every iteration
    lo = np.where(used & ~take(down, order, axis=1), -np.inf, -1.0)
    hi = np.where(used & ~take(up, order, axis=1), np.inf, 1.0)
    if q > point.shape[1]:  # pragma: no cover - PAIR_SLOT_COUNTS covers every point count
        raise AssertionError(f"{n} segments need {q} slots")
    return PairProblem(q=q, used=used, w0=w0, w1=w1, lo=lo, hi=hi)


def _solver_arguments(path: TimingPath, limits: TimingLimits, lb2: np.ndarray,
                      ub2: np.ndarray, b_warm: np.ndarray,
                      pairs: PairProblem | None = None,
                      multipliers: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> dict[str, np.ndarray]:
    """The numbers of one call of the solver built by :func:`_build_solver`; multipliers:
    the warm start's (mu (N+1,), lam (N,)) as :func:`.profile.forward_backward_multipliers`
    gives them (plain mode only), scaled as the solver's x, f and g are."""
    n = path.n
    b_ref = limits.v_max**2
    x0 = np.clip(b_warm, lb2, ub2)
    t_ref = float(np.sum(node_segment_times(path.ds, np.sqrt(x0)))) if np.all(
        x0[:-1] + x0[1:] > 0) else float(np.sum(path.ds)) / limits.v_max
    t_scale = max(t_ref, 1e-9)
    params: list = [path.ds, [lb2[0], lb2[-1]], [b_ref], [t_scale]]
    lbg, ubg = [], []
    if pairs is not None:
        params += [(pairs.w0 * b_ref).ravel(order="F"), (pairs.w1 * b_ref).ravel(order="F")]
        lbg.append(pairs.lo.ravel(order="F"))
        ubg.append(pairs.hi.ravel(order="F"))
    elif limits.a_max is not None:
        params.append([1.0 / limits.a_max])
        lbg.append(np.full(n, -1.0))
        ubg.append(np.full(n, 1.0))
    if limits.jerk_max is not None:
        params.append([1.0 / (JERK_MODEL_FACTOR * limits.jerk_max)])
        lbg.append(np.full(n - 1, -1.0))
        ubg.append(np.full(n - 1, 1.0))
    args: dict[str, Any] = {"x0": x0 / b_ref, "p": np.concatenate([np.ravel(p) for p in params]),
            "lbx": lb2 / b_ref, "ubx": ub2 / b_ref}
    if lbg:
        args["lbg"] = np.concatenate(lbg)
        args["ubg"] = np.concatenate(ubg)
    if multipliers is not None:
        mu, lam = multipliers
        args["lam_x0"] = mu * (b_ref / t_scale)
        if limits.a_max is not None:
            args["lam_g0"] = lam * (limits.a_max / t_scale)
    return args


def alpha_rows(path: TimingPath, limits: TimingLimits) -> PairRows:
    """The path's pair rows under limits' a_max and alpha_max (:func:`.reach.pair_rows`)."""
    return pair_rows(path.ds, limits.a_max, limits.alpha_max, path.lam, path.kappa_pts,
                     path.dkappa_pts)


def solve_nlp(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds, *,
              v_warm: np.ndarray | None = None, max_wall_time: float = 5.0,
              box: tuple[np.ndarray, np.ndarray] | None = None) -> NlpResult:
    """Minimise the travel time over the path's nodes with IPOPT (the solver is cached, see
    the module doc) under ``limits`` and the node ``bounds``.

    v_warm: warm start (N+1,) m/s (default: the forward-backward profile). max_wall_time: s,
    IPOPT's limit. box: with alpha_max, (lo, hi) (N+1,) m^2/s^2 bounds on b inside the
    node bounds (default: every node's interval over the feasible profiles,
    :func:`.reach.marginal_sets`, which changes nothing); the rows it implies are left out
    (:func:`pair_problem`). Does not raise on solver failure: check ``success``.
    """
    lb2, ub2 = squared_bounds(bounds, limits)
    if v_warm is None:
        v_warm = forward_backward(path.s, bounds.upper, a_max=limits.a_max,
                                  v_start=limits.start_speed, v_end=limits.end_speed)
    pairs = None
    if limits.alpha_max is not None:
        rows = alpha_rows(path, limits)
        if box is None:
            lo, hi, _ = marginal_sets(rows, lb2, ub2)
        else:
            lo, hi = box
        lb2, ub2 = np.maximum(lb2, lo), np.minimum(ub2, hi)
        ub2 = np.maximum(lb2, ub2)
        pairs = pair_problem(rows, lb2, ub2)
        if limits.jerk_max is None:
            # A node whose segments keep no row meets only its box, and the time decreases
            # in every b: its optimum is the box's upper bound (IPOPT drops fixed variables).
            # (Jerk rows tie three nodes: not with jerk_max.)
            free = np.zeros(path.n + 1, dtype=bool)
            busy = np.any(pairs.used, axis=1)
            free[:-1] |= busy
            free[1:] |= busy
            lb2 = np.where(free, lb2, ub2)
    b_warm = np.clip(np.square(v_warm), lb2, ub2)
    multipliers = None
    if pairs is None and limits.jerk_max is None:
        multipliers = forward_backward_multipliers(
            path.ds, b_warm, ub2, a_max=limits.a_max,
            start_fixed=limits.start_speed is not None, end_fixed=limits.end_speed is not None)
    args = _solver_arguments(path, limits, lb2, ub2, b_warm, pairs, multipliers)
    q = pairs.q if pairs is not None else 0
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


# IPOPT's options for the packed NLP of :mod:`.active` (see solve_active_nlp), measured
# with python -m bench plan: a start pushed into the interior (its box is the warm start's
# trust box, so the push stays near it) converges in 15-25 iterations where one kept on the
# bounds crawls (100 and more); the monotone mu strategy takes half the CPU time of the
# adaptive one for about as many iterations. Bounds relaxed by 1e-9 (relative) and fixed
# variables (the packing's placeholders) as relaxed bounds: held exactly, the degenerate
# rows at fixed nodes leave IPOPT's slacks too small to step. 1e-8 (scaled: relative to the
# packed segments' time) is well inside the 1e-6 constraint check.
PACKED_OPTIONS: dict[str, object] = {
    **IPOPT_OPTIONS,
    "tol": 1e-8,
    "acceptable_tol": 1e-7,
    "acceptable_iter": 5,
    "mu_strategy": "monotone",
    "mu_init": 1e-1,
    "warm_start_init_point": "no",
    "bound_relax_factor": 1e-9,
    "fixed_variable_treatment": "relax_bounds",
    "jac_d_constant": "yes",
}


def _packed_solver(m: int, q: int, max_wall_time: float) -> ca.Function:
    """The cached packed solver (the caller holds _SOLVER_LOCK)."""
    global _BUILDS
    key = ("packed", m, q, float(max_wall_time))
    try:
        return _SOLVERS[key]
    except KeyError:
        pass
    solver = build_packed(m, q, {**PACKED_OPTIONS, "max_wall_time": max_wall_time})
    _BUILDS += 1
    _SOLVERS[key] = solver
    return solver


def _alpha_ranges(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds,
                  v_warm: np.ndarray
                  ) -> tuple[PairRows, np.ndarray, np.ndarray, np.ndarray] | None:
    """The alpha NLP's rows, every node's range (lo, hi) of b over the feasible profiles
    (N+1,) m^2/s^2, and the warm start v_warm (N+1,) m/s as b clipped into them; None when
    no profile is feasible."""
    lb2, ub2 = squared_bounds(bounds, limits)
    rows = alpha_rows(path, limits)
    lo, hi, fail = marginal_sets(rows, lb2, ub2)
    if fail >= 0:
        return None
    return rows, lo, hi, np.clip(np.square(v_warm), lo, hi)


def solve_active_nlp(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds,
                     v_warm: np.ndarray, *, max_wall_time: float = 5.0) -> NlpResult | None:
    """With alpha_max (and no jerk_max): the NLP over the nodes the warm start v_warm (N+1,)
    m/s may have placed wrong, certified by the KKT conditions at the others (see
    :mod:`.active`); None when the rounds certify no optimum (solve the whole NLP then)."""
    assert limits.alpha_max is not None and limits.jerk_max is None
    ranged = _alpha_ranges(path, limits, bounds, v_warm)
    if ranged is None:
        return None
    rows, lo, hi, b_warm = ranged
    b_ref = limits.v_max**2
    with _SOLVER_LOCK:
        out = solve_active(path.ds, rows, lo, hi, b_warm, b_ref,
                           lambda m, q: _packed_solver(m, q, max_wall_time))
    if out is None:
        return None
    b, status, success, iterations, solve_time = out
    return NlpResult(v=np.sqrt(b), status=status, success=success and bool(
        np.all(np.isfinite(b))), iterations=iterations, solve_time=solve_time)


# A barrier point whose proven duality gap (:func:`.barrier.duality_gap`) is within this
# fraction of its duration is the NLP's optimum to IPOPT's tolerance (the packed NLP's tol is
# 1e-8 of the packed segments' time); on the bench plan NLP paths the gap is below 1e-9.
CERTIFY_RTOL = 1e-8


def solve_certified(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds,
                    v_warm: np.ndarray, *, max_wall_time: float = 5.0) -> NlpResult | None:
    """With alpha_max (and no jerk_max): the NLP's optimum by the barrier method of
    :mod:`.barrier`, started from the feasible warm start v_warm (N+1,) m/s, with a proven
    bound on its distance to the optimum (status "barrier_certified", iterations its Newton
    steps, solve_time all of it). When the warm start already puts every node at its
    interval's upper end, that profile (status "reachability_optimal", 0 iterations: it is
    the pointwise largest feasible profile, and the time falls in every b). None when the
    barrier method does not converge, its gap is above CERTIFY_RTOL or it took longer than
    max_wall_time s (the limit the caller gives IPOPT)."""
    assert limits.alpha_max is not None and limits.jerk_max is None
    t0 = time.perf_counter()
    ranged = _alpha_ranges(path, limits, bounds, v_warm)
    if ranged is None:
        return None
    rows, lo, hi, b_warm = ranged
    if np.all(b_warm >= hi * (1 - AT_UPPER_RTOL)):
        # every node at the largest b any feasible profile allows: the optimum (as in
        # :func:`.active.solve_active`)
        return NlpResult(v=np.sqrt(b_warm), status="reachability_optimal", success=True,
                         iterations=0, solve_time=time.perf_counter() - t0)
    point = barrier_point(path.ds, rows, lo, hi, b_warm)
    if point is None:
        return None
    duration = float(np.sum(node_segment_times(path.ds, np.sqrt(point.b))))
    if not duality_gap(path.ds, rows, lo, hi, point) <= CERTIFY_RTOL * duration:
        return None
    spent = time.perf_counter() - t0
    if spent > max_wall_time:
        return None
    return NlpResult(v=np.sqrt(point.b), status="barrier_certified", success=True,
                     iterations=point.steps, solve_time=spent)
