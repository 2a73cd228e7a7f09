"""The alpha NLP's barrier method (planner/timing/barrier.py) against independent checks: the
rows it leaves out against linear programs over the ones it keeps, its duality gap against
scipy's SLSQP on the whole problem and against random feasible profiles (a bound must hold
below every one of them), and the gap of points that are not the optimum."""

import numpy as np
import pytest

from tests.planner.test_timing_active import (
    assert_left_out_rows_cannot_bind,
    problem,
    slsqp_optimum,
    written_out_rows,
)
from trackplan.planner import timing
from trackplan.planner.timing.barrier import barrier_point, duality_gap, support_rows
from trackplan.planner.timing.reach import marginal_sets, pair_rows


def setup(curve, alpha_max, n=60):
    path, limits, bounds, lb2, ub2 = problem(n=n, alpha_max=alpha_max, curve=curve)
    rows = pair_rows(path.ds, limits.a_max, limits.alpha_max, path.lam, path.kappa_pts,
                     path.dkappa_pts)
    lo, hi, fail = marginal_sets(rows, lb2, ub2)
    assert fail == -1
    greedy, _ = timing.reachable_profile(rows, lb2, ub2)
    return path, limits, rows, lb2, ub2, lo, hi, greedy


def duration(path, b):
    return float(np.sum(2 * path.ds / (np.sqrt(b[:-1]) + np.sqrt(b[1:]))))


@pytest.mark.parametrize("curve", ["fast wave", "steps"])
def test_rows_left_out_cannot_bind_on_the_segment_polygon(curve):
    path, _, rows, _, _, lo, hi, _ = setup(curve, 0.3)
    keep = support_rows(rows, lo, hi)
    assert keep.any() and not keep.all()
    assert_left_out_rows_cannot_bind(rows, keep, lo, hi)


@pytest.mark.parametrize(("curve", "alpha_max"), [
    ("fast wave", 0.1), ("fast wave", 1.0), ("steps", 0.3), ("plateaus", 0.1)])
def test_barrier_point_is_feasible_and_its_gap_bounds_the_slsqp_optimum(curve, alpha_max):
    path, limits, rows, lb2, ub2, lo, hi, greedy = setup(curve, alpha_max)
    point = barrier_point(path.ds, rows, lo, hi, greedy)
    assert point is not None
    b = point.b
    a_ub, b_ub = written_out_rows(path, limits.a_max, limits.alpha_max)
    assert np.all(a_ub @ b <= b_ub) and np.all(b >= lb2) and np.all(b <= ub2)
    gap = duality_gap(path.ds, rows, lo, hi, point)
    ours = duration(path, b)
    oracle = slsqp_optimum(path, limits, lb2, ub2, greedy)
    assert 0.0 <= gap <= 1e-8 * ours
    # the bound holds against SLSQP (to its own accuracy), and the point is no slower
    assert ours - gap <= oracle * (1 + 1e-9)
    assert ours <= oracle * (1 + 1e-7)
    # never slower than the greedy pass beyond the certified tolerance
    assert ours <= duration(path, greedy) * (1 + 1e-8)


def test_gap_is_a_lower_bound_under_random_feasible_profiles():
    path, limits, rows, lb2, ub2, lo, hi, greedy = setup("fast wave", 0.1)
    point = barrier_point(path.ds, rows, lo, hi, greedy)
    assert point is not None
    floor = duration(path, point.b) - duality_gap(path.ds, rows, lo, hi, point)
    a_ub, b_ub = written_out_rows(path, limits.a_max, limits.alpha_max)
    rng = np.random.default_rng(0)
    for _ in range(200):
        # the feasible set is convex and every row has a positive bound: mixes of the two
        # feasible profiles, scaled down, are feasible
        t, c = rng.uniform(0, 1), rng.uniform(0.9, 1.0)
        y = np.clip(c * (t * greedy + (1 - t) * point.b), lb2, ub2)
        if np.all(a_ub @ y <= b_ub):
            assert duration(path, y) >= floor


def test_gap_of_a_point_off_the_optimum_is_not_small():
    # the greedy profile with the barrier point's multipliers is feasible but slower than the
    # optimum: its proven gap must be at least that difference
    path, limits, rows, lb2, ub2, lo, hi, greedy = setup("fast wave", 0.1)
    point = barrier_point(path.ds, rows, lo, hi, greedy)
    assert point is not None
    oracle = slsqp_optimum(path, limits, lb2, ub2, greedy)
    off = type(point)(b=np.clip(greedy, lo, hi), lam_rows=point.lam_rows,
                      lam_up=point.lam_up, lam_down=point.lam_down, fixed=point.fixed,
                      t_ref=point.t_ref, steps=point.steps)
    gap = duality_gap(path.ds, rows, lo, hi, off)
    assert duration(path, greedy) - oracle > 1e-6 * oracle
    assert gap >= duration(path, greedy) - oracle * (1 + 1e-9)


def test_gap_of_an_infeasible_point_is_infinite():
    path, _, rows, _, _, lo, hi, greedy = setup("steps", 0.3)
    point = barrier_point(path.ds, rows, lo, hi, greedy)
    assert point is not None
    over = type(point)(b=np.minimum(point.b * 1.05, hi * 1.05), lam_rows=point.lam_rows,
                       lam_up=point.lam_up, lam_down=point.lam_down, fixed=point.fixed,
                       t_ref=point.t_ref, steps=point.steps)
    assert duality_gap(path.ds, rows, lo, hi, over) == float("inf")


def test_alpha_plan_is_barrier_certified_and_holds_its_limits():
    path, limits, _, lb2, ub2, _, _, greedy = setup("plateaus", 0.1, n=200)
    profile, report, warnings = timing.assign_time(path, limits)
    assert report.status == "barrier_certified" and report.method == "nlp"
    assert warnings == [] and report.iterations > 0
    bounds = timing.speed_bounds(path, limits)
    assert timing.constraint_violations(path, limits, bounds, profile.v) == []
    assert profile.duration <= slsqp_optimum(path, limits, lb2, ub2, greedy) * (1 + 1e-7)


@pytest.mark.parametrize("seed", range(6))
def test_random_alpha_paths_are_certified_and_match_ipopt(seed, monkeypatch):
    # curves of two swings with random limits: the certified profile against IPOPT on the
    # same NLP (the barrier method turned off), and every limit on it
    rng = np.random.default_rng(seed)
    n = int(rng.choice([120, 300]))
    s = np.linspace(0.0, n * rng.uniform(0.03, 0.15), n + 1)
    kappa = (rng.uniform(0.2, 2.5) * np.sin(s / rng.uniform(0.3, 3) + rng.uniform(0, 6))
             + rng.uniform(0, 0.8) * np.sin(s / rng.uniform(0.1, 1)))
    path = timing.TimingPath.from_arcs(s, kappa)
    limits = timing.TimingLimits(v_min=0.1, v_max=float(rng.uniform(0.5, 2.0)),
                                 omega_max=float(rng.uniform(0.5, 2.0)),
                                 a_max=float(rng.uniform(0.2, 1.5)),
                                 alpha_max=float(rng.uniform(0.05, 2.0)), start_speed=0.0,
                                 end_speed=0.0)
    profile, report, warnings = timing.assign_time(path, limits)
    assert report.method == "nlp" and warnings == []
    assert report.status in ("barrier_certified", "reachability_optimal")
    bounds = timing.speed_bounds(path, limits)
    assert timing.constraint_violations(path, limits, bounds, profile.v) == []
    monkeypatch.setattr(timing.nlp, "solve_certified", lambda *args, **kwargs: None)
    other, other_report, _ = timing.assign_time(path, limits)
    assert other_report.method == "nlp"
    assert profile.duration == pytest.approx(other.duration, rel=1e-7)


def test_warm_up_problem_has_its_closed_form_optimum():
    # the warm-up's problem: b in [0.01, 0.5] at three nodes, b_i + b_i+1 <= 1 on both
    # segments; the time falls in every b, and b = 0.5 everywhere meets the rows: the optimum
    from trackplan.planner.timing.barrier import PairRows, warm_up

    warm_up()
    ones = np.ones((2, 1))
    rows = PairRows(c0=ones.copy(), c1=ones.copy(), d=ones.copy())
    lo, hi = np.full(3, 0.01), np.full(3, 0.5)
    point = barrier_point(np.full(2, 0.1), rows, lo, hi, np.full(3, 0.4))
    assert point is not None
    np.testing.assert_allclose(point.b, 0.5, rtol=1e-8)
    assert duality_gap(np.full(2, 0.1), rows, lo, hi, point) <= 1e-9 * 0.4
