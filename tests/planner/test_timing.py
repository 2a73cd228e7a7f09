"""Time assignment: eq. (8) against arc length over speed, the NLP against the closed form and
against an independent forward-backward loop, limits on the solution, caching, fallback."""

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from trackplan.planner import timing
from trackplan.planner.errors import CurvatureInfeasible, InvalidInput, SolverFailed
from trackplan.planner.problem import RobotLimits
from trackplan.planner.timing import (
    NlpResult,
    TimingLimits,
    TimingPath,
    angular_accelerations,
    arc_segment_times,
    assign_time,
    closed_form_segment_times,
    forward_backward,
)
from trackplan.planner.timing.constraints import SAG_SAFETY
from trackplan.planner.trajectory import arc_chords

LIMITS = {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}


# --- geometry: a path made of exact circular arcs between nodes ------------------------------


def arc_path(kappa_of_s, length, n, theta0=0.0):
    """Timing inputs for a path of n circular-arc segments whose node curvature is
    kappa_of_s(s); segment i has the mean curvature of its two nodes."""
    s = np.linspace(0.0, length, n + 1)
    return TimingPath.from_arcs(s, kappa_of_s(s), theta0)


def run(path, *, method="nlp", max_wall_time=5.0, **limits):
    return assign_time(path, TimingLimits(**{**LIMITS, **limits}), method=method,
                       max_wall_time=max_wall_time)


def wavy(s):
    """Curvature from straight to beyond kappa_min = 0.785 and back, both turn directions."""
    return 2.0 * np.sin(s / 2.5) * np.exp(-0.02 * s)


def fb_loop(s, u, a_max, v_start=None, v_end=None):
    """The textbook forward-backward pass, written as plain loops (oracle)."""
    b = [x * x for x in u]
    if v_start is not None:
        b[0] = v_start**2
    if v_end is not None:
        b[-1] = v_end**2
    for i in range(len(b) - 1):
        b[i + 1] = min(b[i + 1], b[i] + 2 * a_max * (s[i + 1] - s[i]))
    for i in range(len(b) - 2, -1, -1):
        b[i] = min(b[i], b[i + 1] + 2 * a_max * (s[i + 1] - s[i]))
    return np.sqrt(b)


def box_u(path, v_min=None, v_max=None, omega_max=None):
    """The node speed bounds that keep omega <= omega_max between the nodes, written out as
    loops (oracle). At every constraint point U^2 = min(v_max, omega_max / |kappa|)^2 less
    the sag a chord can have on its two stretches, SAG_SAFETY h^2 / 8 times the positive
    second divided difference of U^2 at the stretch's ends (floored at v_min^2); per
    segment, the largest t
    in [0, 1] such that the chord from the corner v_min^2 + t (U^2 - v_min^2) at both ends
    stays under U^2 at every point."""
    v_min = LIMITS["v_min"] if v_min is None else v_min
    v_max = LIMITS["v_max"] if v_max is None else v_max
    omega_max = LIMITS["omega_max"] if omega_max is None else omega_max

    def u2(k):
        return min(v_max, omega_max / abs(k)) ** 2 if k != 0 else v_max**2

    n, q = path.lam.shape
    pts = []  # (s, U^2) of every point once, in order
    for i in range(n):
        for j in range(q if i == n - 1 else q - 1):
            s = path.s[i] + path.lam[i, j] * (path.s[i + 1] - path.s[i])
            if not pts or s > pts[-1][0] + 1e-12:
                pts.append((s, u2(path.kappa_pts[i, j])))
    second = [0.0] * len(pts)
    for m in range(1, len(pts) - 1):
        (sa, fa), (sb, fb), (sc, fc) = pts[m - 1], pts[m], pts[m + 1]
        second[m] = 2 * ((fc - fb) / (sc - sb) - (fb - fa) / (sb - sa)) / (sc - sa)
    corr = [0.0] * len(pts)
    for m in range(len(pts) - 1):
        sag = SAG_SAFETY * max(second[m], second[m + 1], 0.0) * (pts[m + 1][0] - pts[m][0]) ** 2 / 8
        corr[m] = max(corr[m], sag)
        corr[m + 1] = max(corr[m + 1], sag)
    sorted_s = [p[0] for p in pts]

    def limit(i, j):
        s = path.s[i] + path.lam[i, j] * (path.s[i + 1] - path.s[i])
        m = int(np.argmin(np.abs(np.array(sorted_s) - s)))
        return max(u2(path.kappa_pts[i, j]) - corr[m], v_min**2)

    up = [math.inf] * (n + 1)
    f2 = v_min**2
    for i in range(n):
        lam = path.lam[i]
        lim = [limit(i, j) for j in range(q)]
        end0, end1 = lim[0], lim[-1]
        t = 1.0
        for j in range(q):
            chord = (1 - lam[j]) * end0 + lam[j] * end1
            if chord > f2:
                t = min(t, max(0.0, (lim[j] - f2) / (chord - f2)))
        up[i] = min(up[i], f2 + t * (end0 - f2))
        up[i + 1] = min(up[i + 1], f2 + t * (end1 - f2))
    return np.sqrt(up)


def omega_between_nodes(path, v):
    """max |kappa| v at every constraint point, b = v^2 linear between the nodes, rad/s."""
    b = v**2
    b_pts = (1 - path.lam) * b[:-1, None] + path.lam * b[1:, None]
    return float(np.max(np.abs(path.kappa_pts) * np.sqrt(b_pts)))


def alpha_at_points(path, v):
    """alpha = dkappa/ds b + kappa a at every constraint point (oracle, written out)."""
    b = v**2
    a = np.diff(b) / (2 * path.ds)
    b_pts = (1 - path.lam) * b[:-1, None] + path.lam * b[1:, None]
    return path.dkappa_pts * b_pts + path.kappa_pts * a[:, None]


def duration_of(s, v):
    return float(np.sum(2 * np.diff(s) / (v[:-1] + v[1:])))


# --- eq. (8) ---------------------------------------------------------------------------------

HEADINGS = np.concatenate([np.linspace(-math.pi, math.pi, 25), [math.pi / 2, -math.pi / 2]])


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("turn", [1e-9, 1e-6, 1e-4, 2e-4, 0.01, 0.3, 1.0, 2.0, 3.0, 3.1])
def test_eq8_equals_arc_length_over_speed_on_arcs(sign, turn):
    # Every heading, including vertical ones and arcs that turn back through +-pi/2.
    length = 0.7
    kappa = sign * turn / length
    theta0 = np.concatenate([HEADINGS, HEADINGS + 4 * math.pi])  # unwrapped headings too
    dx, dy = arc_chords(theta0, kappa * length, length)
    vbar = np.full(theta0.size, 0.37)
    k = np.full(theta0.size, kappa)
    dt = closed_form_segment_times(theta0, k, dx, dy, vbar)
    assert_allclose(dt, arc_segment_times(np.full(theta0.size, length), vbar), rtol=1e-9)


@pytest.mark.parametrize("turn", [3.5, 4.5, 6.0])
def test_eq8_takes_the_other_branch_beyond_180_degrees(turn):
    length = 2.0
    for sign in (1.0, -1.0):
        dx, dy = arc_chords(HEADINGS, sign * turn, length)
        n = HEADINGS.size
        dt = closed_form_segment_times(HEADINGS, np.full(n, sign * turn / length), dx, dy,
                                       np.full(n, 1.3))
        assert_allclose(dt, length / 1.3, rtol=1e-9)


def test_eq8_straight_segments_omega_zero():
    theta0 = HEADINGS
    length = np.linspace(0.01, 3.0, theta0.size)
    dx, dy = length * np.cos(theta0), length * np.sin(theta0)
    dt = closed_form_segment_times(theta0, np.zeros(theta0.size), dx, dy, np.full(theta0.size, 2))
    assert_allclose(dt, length / 2.0, rtol=1e-12)


def test_eq8_is_the_papers_formula_where_that_is_defined():
    # In world axes, for headings that stay inside (-pi/2, pi/2), eq. (8) literally.
    rng = np.random.default_rng(3)
    theta0 = rng.uniform(-1.0, 1.0, 200)
    kappa = rng.uniform(-1.0, 1.0, 200)
    length = rng.uniform(0.05, 0.5, 200)
    dx, dy = arc_chords(theta0, kappa * length, length)
    v = rng.uniform(0.1, 3.0, 200)
    literal = (np.arcsin(kappa * dx + np.sin(theta0)) - theta0) / (kappa * v)
    assert_allclose(closed_form_segment_times(theta0, kappa, dx, dy, v), literal, rtol=1e-9)


def test_eq8_accepts_node_headings_of_length_n_plus_1():
    path = arc_path(wavy, 20.0, 50)
    vbar = np.full(50, 0.5)
    dt = closed_form_segment_times(path.theta, path.kappa_seg, path.dx, path.dy, vbar)
    assert_allclose(dt, np.diff(path.s) / 0.5, rtol=1e-9)


# --- forward-backward ------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    a_max=st.floats(0.05, 5.0),
    ends=st.sampled_from([(None, None), (0.0, None), (None, 0.0), (0.0, 0.0), (0.3, 0.2)]),
)
def test_forward_backward_matches_the_textbook_loop(seed, a_max, ends):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 80))
    s = np.cumsum(np.concatenate([[rng.uniform(-5, 5)], rng.uniform(0.01, 1.0, n)]))
    u = rng.uniform(0.1, 2.0, n + 1)
    v = forward_backward(s, u, a_max=a_max, v_start=ends[0], v_end=ends[1])
    assert_allclose(v, fb_loop(s, u, a_max, *ends), rtol=1e-9, atol=1e-12)
    b = v**2
    assert np.all(np.abs(np.diff(b)) <= 2 * a_max * np.diff(s) * (1 + 1e-9) + 1e-12)


def test_forward_backward_without_a_max_is_the_limit():
    s = np.linspace(0, 1, 5)
    u = np.array([1.0, 0.5, 0.7, 0.2, 1.0])
    assert_allclose(forward_backward(s, u, a_max=None), u)
    assert_allclose(forward_backward(s, u, a_max=None, v_start=0.3)[0], 0.3)


# --- the NLP against the oracles -------------------------------------------------------------


def test_circle_at_constant_speed():
    radius = 2.0
    path = arc_path(lambda s: 1.0 / radius, 2 * math.pi * radius, 400, theta0=0.3)
    v = min(LIMITS["v_max"], LIMITS["omega_max"] * radius)  # omega-limited: 1.57 > 1 -> v_max
    for method in ("closed_form", "nlp"):
        profile, report, warnings = run(path, method=method)
        assert warnings == []
        assert_allclose(profile.duration, 2 * math.pi * radius / v, rtol=1e-6)
    # A tighter circle where omega_max limits the speed: v = omega_max * R.
    radius = 0.5
    path = arc_path(lambda s: -1.0 / radius, 2 * math.pi * radius, 200)
    for method in ("closed_form", "nlp"):
        profile, report, _ = run(path, method=method)
        assert_allclose(profile.duration, 2 * math.pi / LIMITS["omega_max"], rtol=1e-6)
        assert_allclose(report.closed_form_duration, 2 * math.pi / LIMITS["omega_max"],
                        rtol=1e-9)


def test_straight_corridor():
    path = arc_path(lambda s: 0.0, 12.5, 200, theta0=math.pi / 2)
    profile, report, _ = run(path)
    assert_allclose(profile.duration, 12.5 / LIMITS["v_max"], rtol=1e-6)
    assert_allclose(report.closed_form_duration, 12.5 / LIMITS["v_max"], rtol=1e-12)
    assert report.status == "Solve_Succeeded"
    assert report.method == "nlp" and profile.method == "nlp"


def test_nlp_matches_closed_form_without_a_max():
    path = arc_path(wavy, 40.0, 500)
    profile, report, warnings = run(path)
    assert warnings == []
    assert report.status == "Solve_Succeeded"
    assert report.points == 501
    u = box_u(path)
    dt_cf = closed_form_segment_times(path.theta, path.kappa_seg, path.dx, path.dy,
                                      0.5 * (u[:-1] + u[1:]))
    deviation = np.max(np.abs(profile.dt - dt_cf) / dt_cf)
    assert deviation <= 1e-6
    assert report.max_relative_dt_deviation <= 1e-6
    assert_allclose(report.max_relative_dt_deviation, deviation, rtol=1e-6, atol=1e-12)
    assert_allclose(report.nlp_duration, profile.duration)
    assert_allclose(report.closed_form_duration, float(np.sum(dt_cf)), rtol=1e-12)
    # The curvature limit really binds somewhere, so this is not the trivial all-v_max case.
    assert np.min(profile.v) < 0.5


def check_limits(path, profile, *, a_max=None, ramp_start=None, ramp_end=None):
    s, v = path.s, profile.v
    lb2 = np.full(s.size, LIMITS["v_min"] ** 2)
    if ramp_start is not None:
        lb2 = np.minimum(lb2, ramp_start**2 + 2 * a_max * s)
    if ramp_end is not None:
        lb2 = np.minimum(lb2, ramp_end**2 + 2 * a_max * (s[-1] - s))
    assert np.all(v**2 >= lb2 * (1 - 1e-9))
    assert np.all(v <= LIMITS["v_max"] * (1 + 1e-12))
    assert omega_between_nodes(path, v) <= LIMITS["omega_max"] * (1 + 1e-9)
    assert np.all(np.abs(path.kappa * v) <= LIMITS["omega_max"] + 1e-9)
    a = np.diff(v**2) / (2 * np.diff(s))
    assert_allclose(profile.a, a, rtol=1e-9, atol=1e-12)
    if a_max is not None:
        assert np.all(np.abs(a) <= a_max * (1 + 1e-6))
    assert np.all(np.diff(profile.t) > 0) and profile.t[0] == 0.0
    assert_allclose(profile.dt, np.diff(profile.t), rtol=1e-12)


@pytest.mark.parametrize("a_max", [0.05, 0.2])
def test_nlp_with_a_max_equals_forward_backward(a_max):
    path = arc_path(wavy, 40.0, 400)
    profile, report, warnings = run(path, a_max=a_max)
    assert warnings == [] and report.method == "nlp"
    u = box_u(path)
    oracle = duration_of(path.s, fb_loop(path.s, u, a_max))
    assert_allclose(profile.duration, oracle, rtol=1e-4)
    assert_allclose(report.nlp_duration, profile.duration)
    # a_max is active: the spatial profile (no a_max) is faster.
    assert profile.duration > duration_of(path.s, u) * (1 + 1e-3)
    check_limits(path, profile, a_max=a_max)


def test_start_and_stop_at_rest():
    a_max = 0.3
    path = arc_path(wavy, 30.0, 300)
    profile, report, warnings = run(path, a_max=a_max, start_speed=0.0, end_speed=0.0)
    assert warnings == [] and report.method == "nlp"
    assert profile.v[0] == 0.0 and profile.v[-1] == 0.0
    u = box_u(path)
    oracle = duration_of(path.s, fb_loop(path.s, u, a_max, 0.0, 0.0))
    assert_allclose(profile.duration, oracle, rtol=1e-4)
    check_limits(path, profile, a_max=a_max, ramp_start=0.0, ramp_end=0.0)
    # Below v_min only on the ramps: v^2 <= 2 a_max s there.
    slow = profile.v < LIMITS["v_min"] * (1 - 1e-9)
    s = path.s
    assert np.all(np.minimum(s, s[-1] - s)[slow] <= LIMITS["v_min"] ** 2 / (2 * a_max) + 1e-9)


def cold_kkt_multipliers(ds, ub2, a_max, b_start, b_end):
    """(b, mu, lam): the optimum of min T(b) s.t. b <= ub2, |a| <= a_max and the fixed ends
    from a cold IPOPT start, written here from the formulas of the module doc (oracle), with
    the bound multipliers mu (N+1,) and the row multipliers lam (N,) in CasADi's signs."""
    import casadi as ca

    n = ds.size
    b = ca.SX.sym("b", n + 1)
    ends = ca.vertcat(b_start if b_start is not None else b[0], b[1:n],
                      b_end if b_end is not None else b[n])
    root = ca.sqrt(ends)
    f = ca.sum1(2.0 * ds / (root[:-1] + root[1:]))
    g = (b[1:] - b[:-1]) / (2.0 * ds)
    solver = ca.nlpsol("cold", "ipopt", {"x": b, "f": f, "g": g},
                       {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes",
                                                       "tol": 1e-12}})
    lbx = np.zeros(n + 1)
    ubx = ub2.copy()
    for i, fixed in ((0, b_start), (n, b_end)):
        if fixed is not None:
            lbx[i] = ubx[i] = fixed
    out = solver(x0=0.5 * ubx, lbx=lbx, ubx=ubx, lbg=-a_max, ubg=a_max)
    assert solver.stats()["success"]
    return (np.asarray(out["x"]).ravel(), np.asarray(out["lam_x"]).ravel(),
            np.asarray(out["lam_g"]).ravel())


@pytest.mark.parametrize("ends", [(0.0, 0.0), (None, None), (0.3, None)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_forward_backward_multipliers_are_ipopts(seed, ends):
    rng = np.random.default_rng(seed)
    n = 60
    ds = rng.uniform(0.05, 0.3, n)
    ub2 = np.square(rng.uniform(0.2, 1.0, n + 1))
    a_max = 0.4
    v_start, v_end = ends
    s = np.concatenate([[0.0], np.cumsum(ds)])
    b = np.square(fb_loop(s, np.sqrt(ub2), a_max, v_start, v_end))
    mu, lam = timing.forward_backward_multipliers(
        ds, b, ub2, a_max=a_max, start_fixed=v_start is not None, end_fixed=v_end is not None)
    b_cold, mu_cold, lam_cold = cold_kkt_multipliers(
        ds, ub2, a_max, None if v_start is None else v_start**2,
        None if v_end is None else v_end**2)
    assert_allclose(b, b_cold, rtol=1e-6, atol=1e-9)
    scale = np.max(np.abs(mu_cold))
    inner = slice(1, n)  # a fixed end's multiplier is IPOPT's to choose
    assert_allclose(mu[inner], mu_cold[inner], atol=1e-5 * scale)
    assert_allclose(lam, lam_cold, atol=1e-5 * scale * np.max(ds))
    assert np.any(lam > 0) and np.any(lam < 0)  # both kinds of runs are in the test


def test_forward_backward_multipliers_refuse_a_profile_that_is_not_the_optimum():
    ds = np.full(10, 0.1)
    ub2 = np.ones(11)
    b = np.full(11, 0.5)  # below every bound, held by no segment
    assert timing.forward_backward_multipliers(ds, b, ub2, a_max=0.5, start_fixed=False,
                                               end_fixed=False) is None


@pytest.mark.parametrize("limits", [{"a_max": 0.3, "start_speed": 0.0, "end_speed": 0.0},
                                    {"a_max": 0.3}, {}])
def test_ipopt_confirms_the_forward_backward_optimum_at_iteration_0(limits):
    path = arc_path(wavy, 30.0, 300)
    profile, report, warnings = run(path, **limits)
    assert warnings == [] and report.status == "Solve_Succeeded"
    assert profile.iterations == 0


def test_fixed_end_speeds_without_rest():
    path = arc_path(lambda s: 0.1 * np.ones_like(s), 10.0, 100)
    profile, report, _ = run(path, start_speed=0.4, end_speed=0.6, a_max=0.5)
    assert_allclose(profile.v[[0, -1]], [0.4, 0.6], rtol=1e-12)
    u = np.full(101, LIMITS["v_max"])
    assert_allclose(profile.duration, duration_of(path.s, fb_loop(path.s, u, 0.5, 0.4,
                                                                     0.6)), rtol=1e-4)


def test_alpha_max_holds_on_the_solution():
    path = arc_path(wavy, 30.0, 300)
    base, _, _ = run(path, a_max=0.5)
    alpha_base = np.max(np.abs(angular_accelerations(path.kappa, path.dkappa_ds, base.v,
                                                     base.a)))
    alpha_max = 0.5 * alpha_base  # binding
    profile, report, warnings = run(path, a_max=0.5, alpha_max=alpha_max)
    assert report.method == "nlp" and warnings == []
    # alpha = d(kappa v)/dt = kappa' v^2 + kappa a, at both ends of every segment (oracle
    # written out independently of the module).
    k, dk, v, a = path.kappa, path.dkappa_ds, profile.v, profile.a
    alpha = np.concatenate([dk[:-1] * v[:-1] ** 2 + k[:-1] * a, dk[1:] * v[1:] ** 2 + k[1:] * a])
    assert np.max(np.abs(alpha)) <= alpha_max * (1 + 1e-6)
    assert profile.duration > base.duration
    check_limits(path, profile, a_max=0.5)
    assert report.max_relative_dt_deviation > 1e-6  # alpha legitimately changes the timing


def test_closed_form_method_with_a_max_uses_forward_backward_and_eq8():
    path = arc_path(wavy, 30.0, 300)
    profile, report, _ = run(path, a_max=0.1, method="closed_form", start_speed=0.0)
    u = box_u(path)
    v = fb_loop(path.s, u, 0.1, 0.0)
    assert_allclose(profile.v, v, rtol=1e-9, atol=1e-12)
    assert_allclose(profile.duration, duration_of(path.s, v), rtol=1e-9)
    # Both durations and their comparison are reported whichever method ran.
    assert report.method == "closed_form"
    assert_allclose(report.nlp_duration, profile.duration, rtol=1e-6)
    assert report.max_relative_dt_deviation <= 1e-6
    assert_allclose(report.closed_form_duration, profile.duration, rtol=1e-12)
    check_limits(path, profile, a_max=0.1, ramp_start=0.0)


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.sampled_from([60, 120]),
    a_max=st.one_of(st.none(), st.floats(0.05, 2.0)),
    v_min=st.floats(0.05, 0.3),
    v_max=st.floats(0.5, 2.0),
)
def test_random_paths_nlp_against_oracles(seed, n, a_max, v_min, v_max):
    rng = np.random.default_rng(seed)
    omega_max = 0.785
    kappa_max = omega_max / v_min
    amps = rng.normal(size=4) * kappa_max / 6
    freqs = rng.uniform(0.1, 1.5, 4)

    def kappa(s):
        return np.clip(sum(a * np.sin(f * s) for a, f in zip(amps, freqs, strict=True)),
                       -0.9 * kappa_max, 0.9 * kappa_max)

    path = arc_path(kappa, float(rng.uniform(5, 40)), n)
    limits = {"v_min": v_min, "v_max": v_max, "omega_max": omega_max}
    profile, report, warnings = assign_time(path, TimingLimits(**limits, a_max=a_max))
    assert warnings == []
    u = box_u(path, v_min, v_max, omega_max)
    if a_max is None:
        assert report.max_relative_dt_deviation <= 1e-6
    oracle = fb_loop(path.s, u, a_max if a_max is not None else 1e300)
    assert_allclose(profile.duration, duration_of(path.s, oracle), rtol=1e-4)
    assert np.all(profile.v >= v_min * (1 - 1e-9)) and np.all(profile.v <= v_max * (1 + 1e-12))
    assert omega_between_nodes(path, profile.v) <= omega_max * (1 + 1e-9)
    if a_max is not None:
        assert np.all(np.abs(profile.a) <= a_max * (1 + 1e-6))


# --- solver cache, fallback, failure ---------------------------------------------------------


def test_solver_is_built_once_per_size():
    path = arc_path(wavy, 20.0, 137)
    run(path, a_max=0.4)
    builds = timing.solver_builds()
    other = arc_path(lambda s: 0.3 * np.cos(s), 15.0, 137)
    _, report, _ = run(other, a_max=0.9)
    assert report.status == "Solve_Succeeded"
    assert timing.solver_builds() == builds
    run(arc_path(wavy, 20.0, 138), a_max=0.4)  # another size: one more build
    assert timing.solver_builds() == builds + 1


def test_fallback_on_wall_time_gives_a_warning(monkeypatch):
    # without the warm start's multipliers IPOPT has to iterate (with them it stops at
    # iteration 0, before it reads the clock)
    monkeypatch.setattr(timing.nlp, "forward_backward_multipliers", lambda *a, **k: None)
    path = arc_path(wavy, 40.0, 400)
    profile, report, warnings = run(path, a_max=0.2, max_wall_time=1e-9)
    assert report.status == "Maximum_WallTime_Exceeded"
    assert report.method == profile.method == "forward_backward"
    assert len(warnings) == 1 and "Maximum_WallTime_Exceeded" in warnings[0]
    u = box_u(path)
    assert_allclose(profile.v, fb_loop(path.s, u, 0.2), rtol=1e-9)


def test_fallback_on_failure_gives_a_warning(monkeypatch):
    def failing(path, limits, bounds, **kwargs):
        return NlpResult(v=np.full(path.s.size, np.nan), status="Restoration_Failed",
                         success=False, iterations=7, solve_time=0.0)

    monkeypatch.setattr(timing.nlp, "solve_nlp", failing)
    path = arc_path(wavy, 10.0, 50)
    profile, report, warnings = run(path, a_max=0.3, start_speed=0.0)
    assert report.status == "Restoration_Failed" and report.method == "forward_backward"
    assert "Restoration_Failed" in warnings[0]
    check_limits(path, profile, a_max=0.3, ramp_start=0.0)


def test_wall_time_with_alpha_falls_back_to_the_reachability_profile():
    path = arc_path(wavy, 40.0, 400)
    profile, report, warnings = run(path, a_max=0.2, alpha_max=0.05, max_wall_time=1e-9)
    assert report.status == "Maximum_WallTime_Exceeded"
    assert report.method == profile.method == "reachability"
    assert len(warnings) == 1 and "Maximum_WallTime_Exceeded" in warnings[0]
    alpha = alpha_at_points(path, profile.v)
    assert np.max(np.abs(alpha)) <= 0.05 * (1 + 1e-6)


def test_jerk_fallback_that_cannot_hold_raises_solver_failed():
    # The fallback under a jerk limit is the warm start scaled down; from rest with a jerk
    # limit this small even v_min breaks it.
    path = arc_path(wavy, 40.0, 400)
    with pytest.raises(SolverFailed, match="Maximum_WallTime_Exceeded") as err:
        run(path, a_max=0.2, jerk_max=1e-6, max_wall_time=1e-9)
    assert err.value.status == "Maximum_WallTime_Exceeded"
    assert err.value.field == "robot.jerk_max"


def test_infeasible_alpha_limit_names_the_place():
    # alpha = kappa' v^2 >= kappa' v_min^2 on a clothoid: no speed meets a tiny alpha_max.
    path = arc_path(lambda s: 0.2 * s, 3.0, 60)
    with pytest.raises(InvalidInput, match=r"alpha_max.*s = [0-9.]+ m.*v_min") as err:
        run(path, a_max=1.0, alpha_max=1e-4)
    assert err.value.field == "robot.alpha_max"


def test_concurrent_solves_from_threads_agree():
    # One cached solver, used from several threads: the module lock serialises the calls.
    paths = [arc_path(wavy, 20.0 + i, 150) for i in range(4)]
    expected = [run(p, a_max=0.3)[0].v for p in paths]
    with ThreadPoolExecutor(max_workers=4) as pool:
        got = list(pool.map(lambda p: run(p, a_max=0.3)[0].v, paths * 2))
    for i, v in enumerate(got):
        assert_allclose(v, expected[i % 4], rtol=1e-12)


# --- input errors ----------------------------------------------------------------------------


def test_rest_without_a_max_names_the_option():
    path = arc_path(wavy, 10.0, 50)
    with pytest.raises(InvalidInput, match=r"options\.start_speed") as err:
        run(path, start_speed=0.0)
    assert err.value.field == "options.start_speed"
    with pytest.raises(InvalidInput, match=r"options\.end_speed"):
        run(path, end_speed=0.0, method="closed_form")


def test_start_speed_above_the_limit_names_the_option():
    path = arc_path(lambda s: 0.785 / 0.2 * np.ones_like(s), 1.0, 20)  # u = 0.2 m/s
    with pytest.raises(InvalidInput, match=r"options\.start_speed") as err:
        run(path, start_speed=0.5, a_max=1.0)
    assert err.value.field == "options.start_speed"


def test_unbrakeable_start_speed_names_the_option():
    # Full speed at the start, a tight turn 0.5 m ahead, and weak brakes.
    path = arc_path(lambda s: np.where(s > 0.5, 3.0, 0.0), 2.0, 40)
    with pytest.raises(InvalidInput, match=r"options\.start_speed"):
        run(path, start_speed=1.0, a_max=0.1)


def test_curvature_above_kappa_max_names_s():
    path = arc_path(lambda s: np.where(s > 1.2, 9.0, 0.0), 2.0, 20)
    with pytest.raises(CurvatureInfeasible, match=r"s = 1\.[0-9]+ m"):
        run(path)


def test_bad_arrays_name_the_input():
    path = arc_path(wavy, 10.0, 50)
    with pytest.raises(InvalidInput, match="arc length") as err:
        run(replace(path, s=path.s[::-1].copy()))
    assert err.value.field == "s"
    with pytest.raises(InvalidInput, match="dx") as err:
        run(replace(path, dx=path.dx[:-1]))
    assert err.value.field == "dx"
    with pytest.raises(InvalidInput, match="options.timing"):
        run(path, method="magic")


# --- the stage's inputs ----------------------------------------------------------------------


class Circle:
    """A circle of radius r, counter-clockwise from (r, 0), by arc length (an ArcLengthCurve)."""

    def __init__(self, r):
        self.r = r

    def evaluate(self, s):
        phi = np.asarray(s) / self.r
        return (self.r * np.cos(phi), self.r * np.sin(phi), phi + math.pi / 2,
                np.full(phi.shape, 1 / self.r))

    def dkappa_ds(self, s):
        return np.zeros(np.shape(s))

    def kappa_abs_max_between(self, s_nodes):
        return np.full(np.shape(s_nodes), 1 / self.r)

    def evaluate_with_slope(self, s):
        return (*self.evaluate(s), self.dkappa_ds(s))


def test_timing_path_from_a_curve_times_the_circle():
    r = 0.5
    s = np.linspace(0.0, 2 * math.pi * r, 201)
    path = TimingPath.from_curve(Circle(r), s)
    assert path.n == 200
    assert_allclose(path.kappa_seg, 1 / r, rtol=1e-9)
    assert not path.s.flags.writeable
    for method in ("closed_form", "nlp"):
        profile, _, _ = run(path, method=method)
        assert_allclose(profile.duration, 2 * math.pi / LIMITS["omega_max"], rtol=1e-6)


def test_timing_path_needs_two_nodes():
    with pytest.raises(InvalidInput, match="2 timing nodes") as err:
        TimingPath(s=[0.0], theta=[0.0], kappa=[0.0], dkappa_ds=[0.0], dx=[], dy=[])
    assert err.value.field == "s"


@pytest.mark.parametrize(("limits", "field"), [
    ({"v_min": 0.0}, "robot.v_min"),
    ({"a_max": -1.0}, "robot.a_max"),
    ({"alpha_max": float("nan")}, "robot.alpha_max"),
    ({"start_speed": -0.1}, "options.start_speed"),
    ({"end_speed": float("inf")}, "options.end_speed"),
])
def test_bad_limits_name_the_field(limits, field):
    with pytest.raises(InvalidInput, match=field.replace(".", r"\.")) as err:
        TimingLimits(**{**LIMITS, **limits})
    assert err.value.field == field


def test_timing_limits_from_robot():
    robot = RobotLimits(radius=0.3, v_min=0.2, v_max=1.5, omega_max=1.0, a_max=0.4,
                        alpha_max=None, jerk_max=2.0)
    limits = TimingLimits.from_robot(robot, start_speed=0.0)
    assert limits == TimingLimits(v_min=0.2, v_max=1.5, omega_max=1.0, a_max=0.4,
                                  start_speed=0.0, jerk_max=2.0)
    # omitted acceleration limits take the documented defaults; None is the paper's model
    default = TimingLimits.from_robot(RobotLimits())
    assert (default.a_max, default.alpha_max) == (0.5, 1.0)


# --- exact between the nodes, new limits, the reachability oracle ----------------------------


def test_reachability_profile_meets_every_limit_and_is_near_the_nlp():
    path = arc_path(wavy, 30.0, 300)
    limits = TimingLimits(**LIMITS, a_max=0.5, alpha_max=0.15, start_speed=0.0, end_speed=0.0)
    bounds = timing.speed_bounds(path, limits)
    lb2, ub2 = timing.nlp.squared_bounds(bounds, limits)
    rows = timing.pair_rows(path.ds, limits.a_max, limits.alpha_max, path.lam, path.kappa_pts,
                            path.dkappa_pts)
    b, fail = timing.reachable_profile(rows, lb2, ub2)
    assert fail == -1
    v = np.sqrt(b)
    assert np.max(np.abs(alpha_at_points(path, v))) <= 0.15 * (1 + 1e-6)
    assert np.max(np.abs(np.diff(b) / (2 * path.ds))) <= 0.5 * (1 + 1e-6)
    assert v[0] == 0.0 and v[-1] == 0.0
    profile, report, warnings = assign_time(path, limits)
    assert report.method == "nlp" and warnings == []
    # the NLP optimises what the greedy pass only makes feasible: never slower (beyond its
    # tolerance, 1e-7 of the duration scaled), and close
    greedy = duration_of(path.s, v)
    assert profile.duration <= greedy * (1 + 1e-5)
    assert profile.duration >= greedy * (1 - 2e-3)
    assert np.max(np.abs(alpha_at_points(path, profile.v))) <= 0.15 * (1 + 1e-6)


def test_reachability_without_alpha_is_forward_backward():
    path = arc_path(wavy, 30.0, 300)
    limits = TimingLimits(**LIMITS, a_max=0.3, start_speed=0.0)
    bounds = timing.speed_bounds(path, limits)
    lb2, ub2 = timing.nlp.squared_bounds(bounds, limits)
    b, fail = timing.reachable_profile(timing.pair_rows(path.ds, 0.3, None), lb2, ub2)
    assert fail == -1
    assert_allclose(np.sqrt(b), fb_loop(path.s, box_u(path), 0.3, 0.0), rtol=1e-9, atol=1e-12)


def test_omega_holds_between_the_nodes_where_the_old_bound_was_slow():
    # kappa linear between nodes: at a node's own curvature alone omega would break inside
    # the segment; the exact bound keeps it and is faster than the largest-neighbour bound.
    path = arc_path(wavy, 40.0, 100)
    profile, _, _ = run(path, a_max=0.5)
    assert omega_between_nodes(path, profile.v) <= LIMITS["omega_max"] * (1 + 1e-9)
    old_u = np.minimum(LIMITS["v_max"], LIMITS["omega_max"] / path.kappa_abs_max)
    old = duration_of(path.s, fb_loop(path.s, old_u, 0.5))
    assert profile.duration < old


def test_jerk_limit_holds_and_costs_time():
    path = arc_path(wavy, 30.0, 300)
    base, _, _ = run(path, a_max=0.5, start_speed=0.0, end_speed=0.0)
    jerk = np.abs(np.diff(base.a) / (0.5 * (base.dt[:-1] + base.dt[1:])))
    jerk_max = 0.3 * float(np.max(jerk))
    profile, report, warnings = run(path, a_max=0.5, jerk_max=jerk_max, start_speed=0.0,
                                    end_speed=0.0)
    assert report.method == "nlp" and warnings == []
    got = np.abs(np.diff(profile.a) / (0.5 * (profile.dt[:-1] + profile.dt[1:])))
    assert np.max(got) <= jerk_max * (1 + 1e-6)
    assert profile.duration > base.duration
    check_limits(path, profile, a_max=0.5, ramp_start=0.0, ramp_end=0.0)


def test_wheel_speed_limit_holds_between_the_nodes():
    path = arc_path(wavy, 30.0, 300)
    wheels = {"wheel_radius": 0.05, "track_width": 0.4, "wheel_speed_max": 15.0}
    profile, report, warnings = run(path, a_max=0.5, **wheels)
    assert warnings == [] and report.method == "nlp"
    b = profile.v**2
    b_pts = (1 - path.lam) * b[:-1, None] + path.lam * b[1:, None]
    wheel = np.sqrt(b_pts) * (1 + 0.2 * np.abs(path.kappa_pts)) / 0.05
    assert np.max(wheel) <= 15.0 * (1 + 1e-6)
    free, _, _ = run(path, a_max=0.5)
    assert profile.duration > free.duration * (1 + 1e-3)  # the wheels bind (0.75 m/s < v_max)


@pytest.mark.parametrize("given", [{"wheel_radius": 0.05}, {"track_width": 0.3},
                                   {"wheel_radius": 0.05, "wheel_speed_max": 10.0}])
def test_wheel_fields_come_together(given):
    with pytest.raises(InvalidInput, match="wheel_radius, robot.track_width and") as err:
        TimingLimits(**LIMITS, **given)
    assert err.value.field.startswith("robot.")
    with pytest.raises(InvalidInput):
        RobotLimits(**given)


def test_wheels_too_slow_for_v_min_name_the_place():
    path = arc_path(lambda s: np.where(s > 2.0, 3.0, 0.0), 4.0, 40)
    with pytest.raises(InvalidInput, match=r"wheel_speed_max.*s = [0-9.]+ m") as err:
        run(path, wheel_radius=0.05, track_width=0.5, wheel_speed_max=3.0)
    assert err.value.field == "robot.wheel_speed_max"


def test_closed_form_warns_about_the_limits_it_does_not_enforce():
    path = arc_path(wavy, 30.0, 300)
    profile, report, warnings = run(path, a_max=0.5, alpha_max=0.1, jerk_max=1.0,
                                    method="closed_form")
    assert report.method == "closed_form"
    assert any("robot.alpha_max" in w for w in warnings)
    assert any("robot.jerk_max" in w for w in warnings)
    assert report.nlp_duration is not None and report.nlp_duration > profile.duration
    assert report.max_relative_dt_deviation > 1e-6
    _, _, quiet = run(path, a_max=0.5, method="closed_form")
    assert quiet == []


def test_peaks_of_a_profile():
    path = arc_path(wavy, 30.0, 300)
    limits = TimingLimits(**LIMITS, a_max=0.5, alpha_max=0.2, wheel_radius=0.05,
                          track_width=0.4, wheel_speed_max=30.0)
    profile, _, _ = assign_time(path, limits)
    peaks = timing.profile_peaks(path, limits, profile)
    assert peaks.a == pytest.approx(np.max(np.abs(profile.a)))
    assert peaks.alpha == pytest.approx(np.max(np.abs(alpha_at_points(path, profile.v))))
    assert peaks.alpha <= 0.2 * (1 + 1e-6) and peaks.a <= 0.5 * (1 + 1e-6)
    assert peaks.wheel_speed is not None and peaks.wheel_speed <= 30.0 * (1 + 1e-6)
    assert peaks.jerk == pytest.approx(np.max(np.abs(
        np.diff(profile.a) / (0.5 * (profile.dt[:-1] + profile.dt[1:])))))


def test_default_boundary_speeds_follow_a_max():
    from trackplan.planner.problem import AT_REST_IF_A_MAX, PlanOptions

    opts = PlanOptions()
    assert opts.start_speed is AT_REST_IF_A_MAX
    assert opts.boundary_speeds(RobotLimits()) == (0.0, 0.0)
    assert opts.boundary_speeds(RobotLimits(a_max=None)) == (None, None)
    assert PlanOptions(start_speed=None, end_speed=0.3).boundary_speeds(RobotLimits()) == (
        None, 0.3)
