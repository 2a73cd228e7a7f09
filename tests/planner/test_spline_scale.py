"""The spline stage at scale: the banded KKT solve, the local spur and closest-point searches
against their plain forms, the last round's give-up refitted, and (slow) a plan through
1000 key points within a memory bound."""

from __future__ import annotations

import math
import time
import tracemalloc

import numpy as np
import pytest
from scipy import sparse
from scipy.interpolate import make_interp_spline
from scipy.linalg import LinAlgError, solve
from scipy.spatial import cKDTree

from trackplan.planner import PlanOptions, Point, Pose, Problem, RobotLimits, plan
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.spline import SmoothPath, fit_path, polish, refine
from trackplan.planner.spline.kkt import solve_constrained
from trackplan.planner.spline.sites import spur


def _banded_spd(n: int, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random symmetric positive definite (n, n) matrix of bandwidth k, dense and in upper
    band storage (k + 1, n), its diagonal entries spanning several decades."""
    A = np.zeros((n, n))
    for d in range(1, k + 1):
        v = rng.normal(size=n - d)
        A += np.diag(v, d) + np.diag(v, -d)
    A += np.diag(np.abs(A).sum(axis=1) + 10.0 ** rng.uniform(-3, 3, n))
    ab = np.zeros((k + 1, n))
    for d in range(k + 1):
        ab[k - d, d:] = np.diag(A, d)
    return A, ab


def _constraint_rows(n: int, r: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """(r, n) rows of w consecutive nonzeros each, at distinct random places."""
    C = np.zeros((r, n))
    for q, j in enumerate(rng.choice(n - w, size=r, replace=False)):
        C[q, j : j + w] = rng.uniform(0.1, 1.0, w)
    return C


@pytest.mark.parametrize(("n", "k", "r", "w"), [(40, 3, 5, 4), (200, 3, 60, 4),
                                                (120, 5, 30, 6), (30, 3, 1, 4)])
def test_banded_kkt_solve_matches_the_dense_kkt_system(n, k, r, w):
    rng = np.random.default_rng(n + r)
    A, ab = _banded_spd(n, k, rng)
    C = _constraint_rows(n, r, w, rng)
    rhs = rng.normal(size=(n, 2))
    g = rng.normal(size=(r, 2))
    K = np.block([[A, C.T], [C, np.zeros((r, r))]])
    dense = solve(K, np.vstack((rhs, g)))[:n]
    x = solve_constrained(ab, rhs, sparse.csr_matrix(C), g)
    np.testing.assert_allclose(x, dense, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(C @ x, g, atol=1e-9)


def test_banded_kkt_solve_refuses_a_repeated_constraint_unless_relaxed():
    rng = np.random.default_rng(5)
    A, ab = _banded_spd(30, 3, rng)
    C = _constraint_rows(30, 3, 4, rng)
    C = np.vstack((C, C[1]))  # the same row twice
    g = rng.normal(size=(4, 2))
    g[3] = g[1]
    rhs = rng.normal(size=(30, 2))
    try:
        x = solve_constrained(ab, rhs, sparse.csr_matrix(C), g)
    except LinAlgError:
        x = solve_constrained(ab, rhs, sparse.csr_matrix(C), g, delta=1e-10)
    unique = solve_constrained(ab, rhs, sparse.csr_matrix(C[:3]), g[:3])
    np.testing.assert_allclose(x, unique, rtol=1e-6, atol=1e-6)


def _lattice_walk(m: int, rng: np.random.Generator, out_and_back: bool) -> np.ndarray:
    """(m, 2) cell centres of a random 8-connected walk on a 0.05 m grid (exact lattice
    points, so distances tie with multiples of the cell), optionally retracing itself."""
    steps = rng.integers(-1, 2, size=(m, 2)) * 0.05
    if out_and_back:
        h = m // 2
        steps[h:] = -steps[: m - h][::-1]
    return np.round(np.cumsum(steps, axis=0) / 0.05) * 0.05 + 0.025


@pytest.mark.parametrize("seed", range(6))
def test_spur_with_a_tree_of_all_sites_is_the_spur(seed):
    rng = np.random.default_rng(seed)
    xy = _lattice_walk(int(rng.integers(50, 2500)), rng, out_and_back=seed % 2 == 0)
    tree = cKDTree(xy)
    for k in rng.integers(0, xy.shape[0], 12):
        for gap in (0.1, 0.15, 0.2548):
            for limit in (4000, 40):
                assert spur(xy, int(k), gap, limit, tree=tree) == spur(xy, int(k), gap, limit)


def _brute_closest(path: SmoothPath, q: tuple[float, float]) -> float:
    xy = path.dense(path.spacing / 4)
    return float(np.min(np.hypot(*(xy - np.asarray(q)).T)))


def test_closest_point_looks_only_nearby_and_finds_the_nearest_lane():
    # a spiral of three turns: a point between its lanes has several near passes
    a = np.linspace(0.0, 6 * np.pi, 400)
    xy = np.column_stack(((0.5 + 0.15 * a) * np.cos(a), (0.5 + 0.15 * a) * np.sin(a)))
    u = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    spl = make_interp_spline(u, xy, k=3)
    path = SmoothPath.from_bspline(spl.t, spl.c, spacing=0.01)
    rng = np.random.default_rng(0)
    for q in rng.uniform(-3.5, 3.5, (25, 2)):
        dev, s = path.closest(q)
        assert dev == pytest.approx(_brute_closest(path, tuple(q)), abs=2e-4)
        x, y, _, _ = path.evaluate(np.array([s]))
        assert math.hypot(x[0] - q[0], y[0] - q[1]) == pytest.approx(dev, abs=1e-9)


def test_key_point_given_up_in_the_last_allowed_round_gives_a_consistent_path(monkeypatch):
    # out to K and back: the U-turn at K needs |kappa| far over kappa_max = 2, so K is given
    # up after a few rounds and its spur's sites leave the fit
    start, goal, K, res = (0.0, 0.0), (0.2, 0.3), (1.0, 0.0), 0.05
    cells = [tuple(int(math.floor(v / res)) for v in p) for p in (start, K, goal)]
    out, index = [cells[0]], [0]
    for q in cells[1:]:
        c = np.array(out[-1])
        while np.any(c != np.array(q)):
            c = c + np.sign(np.array(q) - c)
            out.append(tuple(int(v) for v in c))
        index.append(len(out) - 1)
    grid = (np.array(out) + 0.5) * res

    def run():
        return fit_path(grid, np.array(index), np.array([K]), start, goal, resolution=res,
                        kappa_max=2.0, clearance=lambda p: np.full(len(p), 1e9), radius=0.0)

    free = run()
    assert free.key_points[0].status == "removed"
    assert free.rounds >= 2
    # the give-up came in the round before the last one, which then passed: allow no more
    monkeypatch.setattr(refine, "MAX_ROUNDS", free.rounds - 1)
    limited = run()
    assert limited.key_points[0].status == "removed"
    path = limited.path
    assert path.knots.size == path.coefficients.shape[0] + 4 or (
        path.knots.size == path.coefficients.shape[0] + 6)
    np.testing.assert_allclose(path.coefficients, free.path.coefficients, atol=1e-12)
    assert path.length == pytest.approx(free.path.length, abs=1e-12)
    assert limited.max_abs_kappa <= 2.0


def _serpentine(count: int, seed: int = 0) -> np.ndarray:
    """(count, 2) m: points 1.4 m apart along rows 1.4 m apart from (2, 2) m on a 50 m map,
    alternating in direction, jittered across their row by up to 0.25 m."""
    xs = np.arange(2.0, 48.0 + 1e-9, 1.4)
    rows = int(np.ceil(count / xs.size))
    pts = np.vstack([np.column_stack((xs if r % 2 == 0 else xs[::-1],
                                      np.full(xs.size, 2.0 + 1.4 * r))) for r in range(rows)])
    pts = pts[:count]
    pts[:, 1] += np.random.default_rng(seed).uniform(-0.25, 0.25, count)
    return pts


@pytest.mark.slow
def test_a_thousand_key_points_plan_within_bounded_memory():
    # the request maximum on an empty 1000 x 1000 map (the bench's serpentine): a guard
    # against a freeze or a memory blow-up (9.5 GB once), not a benchmark
    grid = OccupancyGrid(occupied=np.zeros((1000, 1000), dtype=bool), resolution=0.05)
    pts = _serpentine(1002)
    problem = Problem(grid=grid, start=Pose(*pts[0]), goal=Pose(*pts[-1]),
                      key_points=tuple(Point(*p) for p in pts[1:-1]),
                      robot=RobotLimits(radius=0.2, v_min=0.1, v_max=1.0, omega_max=0.785),
                      options=PlanOptions())
    t0 = time.perf_counter()
    tracemalloc.start()
    try:
        result = plan(problem)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 2 * 2**30
    assert time.perf_counter() - t0 < 600.0
    assert len(result.key_points) == 1000
    assert sum(k.status == "passed" for k in result.key_points) >= 990
    assert 1300.0 < result.report.length < 1700.0


def test_polish_normal_equations_match_scipys_design_matrices():
    # The compiled assembly (basis values and third derivatives by the triangular recurrence,
    # added into the band) against the same integrals from scipy's B-spline design matrices
    # and sparse products, on uneven knots.
    import scipy.sparse as sparse
    from scipy.interpolate import BSpline

    from trackplan.planner.spline.piecewise import PiecewisePolynomial, derivative_operator

    rng = np.random.default_rng(2)
    u = np.cumsum(np.r_[0.0, rng.uniform(0.03, 0.07, 400)])
    t = np.concatenate((np.full(3, u[0]), u, np.full(3, u[-1])))
    g = np.linspace(u[0], u[-1], u.size + 2)  # one coefficient per basis function
    c = np.column_stack((g, 0.2 * np.sin(g))) + rng.normal(0.0, 0.002, (g.size, 2))
    cubic, k, hp = PiecewisePolynomial(t, c), polish.POLISH_DEGREE, 0.1
    tq = np.concatenate((np.full(k, u[0]), u, np.full(k, u[-1])))
    ab, rhs = polish._normal_equations(cubic, tq, hp, c[0])

    n = tq.size - k - 1
    half = 0.5 * np.diff(u)
    x, w = np.polynomial.legendre.leggauss(6)
    nodes = ((u[:-1] + half)[:, None] + half[:, None] * x[None, :]).ravel()
    wq = (half[:, None] * w[None, :]).ravel()
    B = BSpline.design_matrix(nodes, tq, k).tocsr()
    B3 = BSpline.design_matrix(nodes, tq[3:-3], k - 3).tocsr() @ derivative_operator(
        tq, k, n, order=3)
    W = sparse.diags(wq)
    A = (B.T @ W @ B + hp**6 * (B3.T @ W @ B3)).toarray()
    band = np.zeros_like(ab)
    for d in range(k + 1):
        band[k - d, d:] = np.diagonal(A, d)
    scale = np.max(np.abs(band))
    np.testing.assert_allclose(ab, band, atol=1e-12 * scale)
    np.testing.assert_allclose(rhs, B.T @ (wq[:, None] * (cubic(nodes) - c[0])), atol=1e-12)
