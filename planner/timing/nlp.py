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
from collections import OrderedDict
from collections.abc import MutableMapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from trackplan.planner.timing.constraints import SpeedBounds
from trackplan.planner.timing.limits import TimingLimits
from trackplan.planner.timing.path import TimingPath
from trackplan.planner.timing.profile import forward_backward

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

# Most solvers kept per process (each holds its CasADi graph and IPOPT state).
SOLVER_CACHE_SIZE = 32


class _LruCache(OrderedDict[tuple, Any]):
    """A dict that forgets its least recently read or written entry beyond ``maxsize``."""

    def __init__(self, maxsize: int) -> None:
        super().__init__()
        self.maxsize = maxsize

    def __getitem__(self, key: tuple) -> Any:
        value = super().__getitem__(key)
        self.move_to_end(key)
        return value

    def __setitem__(self, key: tuple, value: Any) -> None:
        super().__setitem__(key, value)
        self.move_to_end(key)
        while len(self) > self.maxsize:
            self.popitem(last=False)


def _solver_cache() -> MutableMapping[tuple, Any]:
    """The solver cache: a mapping bounded to SOLVER_CACHE_SIZE least recently used solvers
    (``cachetools.LRUCache(maxsize=SOLVER_CACHE_SIZE)`` is a drop-in replacement)."""
    return _LruCache(SOLVER_CACHE_SIZE)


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
    opts: dict[str, Any] = {"print_time": False, "calc_lam_p": False,
                             "ipopt": {**IPOPT_OPTIONS, "max_wall_time": max_wall_time}}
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


def _squared_bounds(bounds: SpeedBounds, limits: TimingLimits) -> tuple[np.ndarray, np.ndarray]:
    """(lbx, ubx), each (N+1,) m^2/s^2: the bounds on b = v^2, fixed end speeds pinned."""
    ub2 = np.square(bounds.upper)
    lb2 = np.minimum(np.square(bounds.lower), ub2)
    if limits.start_speed is not None:
        lb2[0] = ub2[0] = limits.start_speed**2
    if limits.end_speed is not None:
        lb2[-1] = ub2[-1] = limits.end_speed**2
    return lb2, ub2


def _solver_arguments(path: TimingPath, limits: TimingLimits, lb2: np.ndarray,
                      ub2: np.ndarray, v_warm: np.ndarray) -> dict[str, np.ndarray]:
    """The numbers of one call of the solver built by :func:`_build_solver`."""
    n = path.n
    params: list[np.ndarray] = [path.ds, np.array([lb2[0], lb2[-1]])]
    lbg, ubg = [], []
    if limits.a_max is not None:
        lbg.append(np.full(n, -limits.a_max))
        ubg.append(np.full(n, limits.a_max))
    if limits.alpha_max is not None:
        params += [path.kappa, path.dkappa_ds]
        lbg.append(np.full(2 * n, -limits.alpha_max))
        ubg.append(np.full(2 * n, limits.alpha_max))
    x0 = np.clip(np.square(v_warm), lb2, ub2)
    args = {"x0": x0, "p": np.concatenate(params), "lbx": lb2, "ubx": ub2}
    if lbg:
        args["lbg"] = np.concatenate(lbg)
        args["ubg"] = np.concatenate(ubg)
    return args


def solve_nlp(path: TimingPath, limits: TimingLimits, bounds: SpeedBounds, *,
              v_warm: np.ndarray | None = None, max_wall_time: float = 5.0) -> NlpResult:
    """Minimise the travel time over the path's nodes with IPOPT (the solver is cached, see
    the module doc) under ``limits`` and the node ``bounds``.

    v_warm: warm start (N+1,) m/s (default: the forward-backward profile). max_wall_time: s,
    IPOPT's limit. Does not raise on solver failure: check ``success``.
    """
    lb2, ub2 = _squared_bounds(bounds, limits)
    if v_warm is None:
        v_warm = forward_backward(path.s, bounds.upper, a_max=limits.a_max,
                                  v_start=limits.start_speed, v_end=limits.end_speed)
    args = _solver_arguments(path, limits, lb2, ub2, v_warm)
    key = (path.n, limits.a_max is not None, limits.alpha_max is not None,
           limits.start_speed is not None, limits.end_speed is not None, float(max_wall_time))
    with _SOLVER_LOCK:
        solver = _solver(key)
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
