"""The alpha NLP's reductions against independent oracles: the node intervals against linear
programs over every row, the rows it leaves out against linear programs over the ones it keeps,
and its optimum against scipy's SLSQP on the whole problem."""

import numpy as np
import pytest
from scipy.optimize import linprog, minimize

from trackplan.planner import timing
from trackplan.planner.timing import TimingLimits, TimingPath, assign_time
from trackplan.planner.timing.reach import marginal_sets, needed_rows, pair_rows

LIMITS = {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}


def arc_path(kappa_of_s, length, n):
    s = np.linspace(0.0, length, n + 1)
    return TimingPath.from_arcs(s, kappa_of_s(s))


def wavy(s):
    return 2.0 * np.sin(s / 2.5) * np.exp(-0.02 * s)


def written_out_rows(path, a_max, alpha_max):
    """A_ub b <= b_ub over b = v^2 at every node: |a_i| <= a_max and |alpha| <= alpha_max at
    every constraint point, alpha = dkappa/ds ((1 - lam) b_i + lam b_{i+1}) + kappa a_i."""
    n = path.n
    rows, rhs = [], []
    for i in range(n):
        ds = path.ds[i]
        a = np.zeros(n + 1)
        a[i], a[i + 1] = -1 / (2 * ds), 1 / (2 * ds)
        rows += [a, -a]
        rhs += [a_max, a_max]
        for lam, k, dk in zip(path.lam[i], path.kappa_pts[i], path.dkappa_pts[i], strict=True):
            r = np.zeros(n + 1)
            r[i] = dk * (1 - lam) - k / (2 * ds)
            r[i + 1] = dk * lam + k / (2 * ds)
            rows += [r, -r]
            rhs += [alpha_max, alpha_max]
    return np.array(rows), np.array(rhs)


CURVES = {
    "wavy": wavy,
    "fast wave": lambda s: 1.2 * np.sin(s / 0.6),
    "steps": lambda s: np.tanh(5 * np.sin(s / 0.8)),
    "plateaus": lambda s: 1.5 * np.tanh(3 * np.sin(s / 1.5)),
}


def problem(n=40, alpha_max=0.15, a_max=0.5, curve="wavy"):
    path = arc_path(CURVES[curve], 0.1 * n, n)
    limits = TimingLimits(**LIMITS, a_max=a_max, alpha_max=alpha_max, start_speed=0.0,
                          end_speed=0.0)
    bounds = timing.speed_bounds(path, limits)
    lb2, ub2 = timing.nlp.squared_bounds(bounds, limits)
    return path, limits, bounds, lb2, ub2


def test_node_intervals_are_the_linear_programs_extremes():
    path, limits, _, lb2, ub2 = problem()
    rows = pair_rows(path.ds, limits.a_max, limits.alpha_max, path.lam, path.kappa_pts,
                     path.dkappa_pts)
    lo, hi, fail = marginal_sets(rows, lb2, ub2)
    assert fail == -1
    a_ub, b_ub = written_out_rows(path, limits.a_max, limits.alpha_max)
    box = list(zip(lb2, ub2, strict=True))
    for i in range(0, path.n + 1, 3):
        c = np.zeros(path.n + 1)
        c[i] = -1.0
        top = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=box, method="highs")
        bottom = linprog(-c, A_ub=a_ub, b_ub=b_ub, bounds=box, method="highs")
        assert top.status == 0 and bottom.status == 0
        assert hi[i] == pytest.approx(-top.fun, rel=1e-7, abs=1e-12)
        assert lo[i] == pytest.approx(bottom.fun, rel=1e-7, abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rows_left_out_are_implied_by_the_box_and_the_rows_kept(seed):
    path, limits, _, lb2, ub2 = problem()
    rows = pair_rows(path.ds, limits.a_max, limits.alpha_max, path.lam, path.kappa_pts,
                     path.dkappa_pts)
    rng = np.random.default_rng(seed)
    lo, hi, _ = marginal_sets(rows, lb2, ub2)
    # boxes around a feasible profile (the greedy pass), so every segment's LP is feasible
    mid, _ = timing.reachable_profile(rows, lb2, ub2)
    width = rng.uniform(0.001, 0.3, lo.size) * np.maximum(hi - lo, 1e-3)
    blo, bhi = np.maximum(lo, mid - width), np.minimum(hi, mid + width)
    keep = needed_rows(rows, blo, bhi)
    assert keep.any() and not keep.all()
    assert_left_out_rows_cannot_bind(rows, keep, blo, bhi)


def assert_left_out_rows_cannot_bind(rows, keep, lo, hi):
    """Every row of segment i not in keep[i] stays within its bound over the box [lo_i, hi_i]
    x [lo_i+1, hi_i+1] cut by the rows kept (a linear program per row, scipy's HiGHS)."""
    for i in range(keep.shape[0]):
        kept = np.flatnonzero(keep[i])
        a_ub = np.column_stack([rows.c0[i, kept], rows.c1[i, kept]]) if kept.size else None
        b_ub = rows.d[i, kept] if kept.size else None
        for j in np.flatnonzero(~keep[i]):
            res = linprog(-np.array([rows.c0[i, j], rows.c1[i, j]]), A_ub=a_ub, b_ub=b_ub,
                          bounds=[(lo[i], hi[i]), (lo[i + 1], hi[i + 1])], method="highs")
            assert res.status == 0
            assert -res.fun <= rows.d[i, j] * (1 + 1e-8) + 1e-12


def slsqp_optimum(path, limits, lb2, ub2, b0):
    """The whole problem (every row) by scipy's SLSQP from b0: its duration."""
    a_ub, b_ub = written_out_rows(path, limits.a_max, limits.alpha_max)
    ds = path.ds

    def duration(b):
        r = np.sqrt(np.maximum(b, 0.0))
        return float(np.sum(2 * ds / np.maximum(r[:-1] + r[1:], 1e-12)))

    res = minimize(duration, b0, method="SLSQP", bounds=list(zip(lb2, ub2, strict=True)),
                   constraints=[{"type": "ineq", "fun": lambda b: b_ub - a_ub @ b,
                                 "jac": lambda b: -a_ub}],
                   options={"ftol": 1e-13, "maxiter": 2000})
    assert np.all(a_ub @ res.x <= b_ub * (1 + 1e-6) + 1e-9)
    return duration(np.clip(res.x, lb2, ub2))


@pytest.mark.parametrize("solver", ["barrier", "ipopt"])
@pytest.mark.parametrize(("curve", "alpha_max"), [
    ("wavy", 0.15), ("fast wave", 0.1), ("fast wave", 1.0), ("steps", 0.3), ("plateaus", 0.1)])
def test_alpha_nlp_reaches_the_slsqp_optimum_and_holds_every_row(curve, alpha_max, solver,
                                                                  monkeypatch):
    # On "wavy" the greedy pass is already the optimum (every node at its interval's upper
    # end, no solve); on the others it is not: the barrier method's point with its proven
    # duality gap, or (with that turned off) IPOPT on the nodes it may have placed wrong.
    if solver == "ipopt":
        monkeypatch.setattr(timing.nlp, "solve_certified", lambda *args, **kwargs: None)
    path, limits, bounds, lb2, ub2 = problem(n=60, alpha_max=alpha_max, curve=curve)
    rows = pair_rows(path.ds, limits.a_max, limits.alpha_max, path.lam, path.kappa_pts,
                     path.dkappa_pts)
    b_greedy, fail = timing.reachable_profile(rows, lb2, ub2)
    assert fail == -1
    profile, report, warnings = assign_time(path, limits)
    assert report.method == "nlp" and warnings == []
    if curve == "wavy":
        assert report.status == "reachability_optimal" and report.iterations == 0
    else:
        status = "barrier_certified" if solver == "barrier" else "Solve_Succeeded"
        assert report.status == status and report.iterations > 0
    b = profile.v**2
    a_ub, b_ub = written_out_rows(path, limits.a_max, limits.alpha_max)
    assert np.all(a_ub @ b <= b_ub * (1 + 1e-6))
    oracle = slsqp_optimum(path, limits, lb2, ub2, b_greedy)
    greedy = float(np.sum(2 * path.ds / (np.sqrt(b_greedy[:-1]) + np.sqrt(b_greedy[1:]))))
    # never slower than the greedy pass, nor than SLSQP, beyond IPOPT's tolerance (1e-8 of the
    # packed segments' time)
    assert profile.duration <= greedy * (1 + 1e-6)
    assert profile.duration <= oracle * (1 + 1e-6)
    assert profile.duration >= oracle * (1 - 1e-6)


@pytest.mark.parametrize("jerk_max", [0.5, 0.2])
def test_jerk_and_alpha_together_hold_on_the_nlp(jerk_max):
    # The reachability warm start breaks the jerk limit, so the NLP must not be boxed around
    # it: the whole problem in the exact node intervals.
    path, limits, _, _, _ = problem(n=300, alpha_max=0.15)
    limits = TimingLimits(**{**LIMITS, "a_max": 0.5, "alpha_max": 0.15, "jerk_max": jerk_max,
                             "start_speed": 0.0, "end_speed": 0.0})
    free, _, _ = assign_time(path, TimingLimits(**{**LIMITS, "a_max": 0.5, "alpha_max": 0.15,
                                                   "start_speed": 0.0, "end_speed": 0.0}))
    profile, report, warnings = assign_time(path, limits)
    assert report.method == "nlp" and warnings == []
    b = profile.v**2
    a_ub, b_ub = written_out_rows(path, 0.5, 0.15)
    assert np.all(a_ub @ b <= b_ub * (1 + 1e-6))
    a = np.diff(b) / (2 * path.ds)
    dt = 2 * path.ds / (profile.v[:-1] + profile.v[1:])
    jerk = np.abs(np.diff(a) / (0.5 * (dt[:-1] + dt[1:])))
    assert np.max(jerk) <= jerk_max * (1 + 1e-6)
    assert profile.duration > free.duration
