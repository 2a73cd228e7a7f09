"""The simulator: replay accuracy, the kernel against the numpy law, disturbances, metrics."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trackplan.control.simulate import (
    SETTLING_THRESHOLD,
    Disturbance,
    Gains,
    SimRobot,
    _settling_time,
    count_bound_violations,
    disturbance_streams,
    reference_at,
    simulate,
    terrain_displacement,
    terrain_modes,
)
from trackplan.control.tracking import control_law, saturate, tracking_error
from trackplan.control.unicycle import rollout, step, wheel_speeds
from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import Trajectory

ROBOT = SimRobot(v_min=0.1, v_max=2.0, omega_max=2.0)


def profile_trajectory(knots, sample_dt, pose=(0.0, 0.0, 0.0), fine=1e-3):
    """A self-consistent Trajectory whose v(t), omega(t) are piecewise linear through
    ``knots`` [(t, v, omega)], integrated with exact arcs every ``fine`` s (mid-step values)
    and sampled every ``sample_dt`` s with the instantaneous v, omega (as the planner does)."""
    kt, kv, kw = (np.array(k, dtype=float) for k in zip(*knots, strict=True))
    tf = np.linspace(0.0, kt[-1], int(round(kt[-1] / fine)) + 1)
    v, w = np.interp(tf, kt, kv), np.interp(tf, kt, kw)
    vm, wm = 0.5 * (v[1:] + v[:-1]), 0.5 * (w[1:] + w[:-1])
    x, y, th = rollout(pose, vm, wm, np.diff(tf))
    s = np.concatenate(([0.0], np.cumsum(vm * np.diff(tf))))
    idx = np.unique(np.append(np.arange(0, tf.size, int(round(sample_dt / fine))), tf.size - 1))
    return Trajectory(t=tf[idx], x=x[idx], y=y[idx], theta=th[idx], v=v[idx], omega=w[idx],
                      kappa=w[idx] / v[idx], s=s[idx])


def constant(duration, v, omega, sample_dt):
    return profile_trajectory([(0.0, v, omega), (duration, v, omega)], sample_dt)


# straight, left circle, straight at a higher speed, right circle, straight: each change of
# speed or turn rate is a 0.3 s ramp (a clothoid-like transition, as a spline path has)
S_CURVE = profile_trajectory(
    [(0, 1, 0), (2, 1, 0), (2.3, 1, 1), (5, 1, 1), (5.3, 1.5, 0), (6.5, 1.5, 0),
     (6.8, 0.8, -1.2), (10.5, 0.8, -1.2), (10.8, 1.2, 0), (13, 1.2, 0)], 0.05)


def step_residuals(r):
    """Pose after each step minus the exact arc of the commanded velocities."""
    res = []
    for i in range(r.t.size - 1):
        p = step((r.x[i], r.y[i], r.theta[i]), r.v[i], r.omega[i], r.t[i + 1] - r.t[i])
        res.append((r.x[i + 1] - p[0], r.y[i + 1] - p[1], r.theta[i + 1] - p[2]))
    return np.array(res)


def test_replay_from_exact_start_tracks_itself():
    ref = S_CURVE
    r = simulate(ref, robot=ROBOT, dt=0.01)
    assert r.metrics.max_error < 0.01  # the acceptance: under 1 cm
    assert r.metrics.max_error < 1e-4  # what the Hermite reference actually gives
    assert r.metrics.settling_time == 0.0
    assert r.metrics.bound_violations == 0
    np.testing.assert_allclose(r.theta, r.theta_ref, atol=1e-3)
    assert r.t[-1] == pytest.approx(ref.t[-1])


# a planner-like trajectory: speed changes sharply between the samples (its knots are off the
# 0.05 s sample grid), so v is piecewise linear with kinks inside the sample intervals
KINKED = profile_trajectory(
    [(0, 1, 0), (0.93, 3, 0), (1.81, 3, 0.7), (1.87, 0.2, 0.7), (3.02, 0.2, -0.7),
     (3.46, 2.5, 0.0), (4.4, 2.5, 0.0), (4.47, 0.4, 0.5), (5.0, 0.4, 0.5)], 0.05)


def test_feedforward_is_consistent_with_the_sampled_positions():
    ref = KINKED
    t = np.linspace(0, ref.duration, 200_001)
    x, y, th, v, w = reference_at(ref, t)
    dt = t[1] - t[0]
    s_ff = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)))
    th_ff = ref.theta[0] + np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)))
    s_at = np.interp(ref.t, t, s_ff)
    # the feedforward travels the samples' own arc length and turn (linear interpolation of
    # v would be off by up to 0.5 * dv * dt / 4 ~ 9 mm on the sharpest interval here)
    np.testing.assert_allclose(s_at, ref.s, atol=1e-3)
    np.testing.assert_allclose(np.interp(ref.t, t, th_ff), ref.theta, atol=1e-4)
    lin = np.interp(t, ref.t, ref.v)
    s_lin = np.concatenate(([0.0], np.cumsum(0.5 * (lin[1:] + lin[:-1]) * dt)))
    assert np.abs(np.interp(ref.t, t, s_lin) - ref.s).max() > 5e-3  # the test has teeth


def test_kinked_trajectory_replays_to_under_1cm():
    r = simulate(KINKED, robot=SimRobot(0.1, 3.0, 1.0), dt=0.01)
    assert r.metrics.max_error < 0.01
    assert r.metrics.max_error < 1e-3  # measured 2e-4 m
    assert r.metrics.bound_violations == 0


def test_reference_interpolation_on_a_circle():
    ref = constant(6.0, 1.0, 1.0, 0.1)
    t = np.linspace(0, 6, 601)
    x, y, th, v, w = reference_at(ref, t)
    np.testing.assert_allclose(x, np.sin(t), atol=1e-6)
    np.testing.assert_allclose(y, 1 - np.cos(t), atol=1e-6)
    np.testing.assert_allclose(th, t, atol=1e-12)
    np.testing.assert_allclose((v, w), 1.0, atol=1e-5)
    # the samples themselves are met exactly
    xs, ys, ths, _, _ = reference_at(ref, ref.t)
    np.testing.assert_allclose((xs, ys, ths), (ref.x, ref.y, ref.theta), atol=1e-14)


def test_commands_are_law_11_saturated():
    ref = S_CURVE
    g = Gains(0.7, 4.0, 3.0)
    r = simulate(ref, robot=ROBOT, gains=g, dt=0.02, initial_pose=(1.0, -1.0, 3.0))
    # the feedforward is the reference's velocity at the middle of each step
    mid = np.append(0.5 * (r.t[1:] + r.t[:-1]), r.t[-1])
    _, _, _, v_r, w_r = reference_at(ref, mid)
    np.testing.assert_allclose((r.v_ref, r.omega_ref), (v_r, w_r), atol=1e-15)
    errs = tracking_error((r.x, r.y, r.theta), (r.x_ref, r.y_ref, r.theta_ref))
    v, w, sat = saturate(*control_law(*errs, v_r, w_r, g), ROBOT, v_r)
    np.testing.assert_allclose(r.v, v, atol=1e-12)
    np.testing.assert_allclose(r.omega, w, atol=1e-12)
    assert np.array_equal(r.saturated, sat)
    assert r.metrics.saturation_fraction == pytest.approx(sat.mean())
    assert r.saturated.any() and not r.saturated.all()
    # no disturbance: each step is the exact arc of the commanded velocities
    np.testing.assert_allclose(step_residuals(r), 0.0, atol=1e-12)
    np.testing.assert_allclose(r.error, np.hypot(r.x_ref - r.x, r.y_ref - r.y))
    assert r.metrics.rms_error == pytest.approx(math.sqrt(np.mean(r.error**2)))
    assert r.metrics.max_error == pytest.approx(r.error.max())
    assert r.metrics.final_error == pytest.approx(r.error[-1])


def test_beyond_the_reference_end_the_reference_holds():
    ref = constant(3.0, 1.0, 0.3, 0.05)
    r = simulate(ref, robot=SimRobot(0.5, 1.5, 5.0), duration=5.0,
                 initial_pose=(0.0, 0.3, 0.0))
    assert any("outlasts the reference" in w for w in r.warnings)
    after = r.t > 3.0
    np.testing.assert_allclose(r.x_ref[after], ref.x[-1])
    np.testing.assert_allclose(r.theta_ref[after], ref.theta[-1])
    # v_r = 0 there, so the speed may drop below v_min to 0 but not below
    assert r.v[after].min() >= 0.0 and r.v[after].min() < 0.5
    assert r.metrics.bound_violations == 0
    assert r.t[-1] == pytest.approx(5.0)


def test_numpy_scalars_are_accepted():
    ref = constant(1.0, 1.0, 0.0, 0.05)
    r = simulate(ref, robot=ROBOT, gains=Gains(np.float32(0.5), np.float64(10.0), 5),
                 dt=np.float32(0.02), initial_pose=np.array([0.0, 0.1, 0.0]))
    assert r.t[-1] == pytest.approx(1.0)


def test_duration_not_a_multiple_of_dt():
    ref = constant(1.0, 1.0, 0.0, 0.05)
    r = simulate(ref, robot=ROBOT, dt=0.03)
    assert r.t[-1] == pytest.approx(1.0) and r.t[-2] == pytest.approx(0.99)
    assert r.metrics.final_error < 1e-9


def test_wheel_limited_robot_stays_within_its_wheel_limit():
    robot = SimRobot(0.1, 2.0, 3.0, wheel_radius=0.05, track_width=0.4, wheel_speed_max=30.0)
    ref = S_CURVE
    r = simulate(ref, robot=robot, initial_pose=(-1.0, 1.0, -1.0))
    wl, wr = wheel_speeds(r.v, r.omega, 0.05, 0.4)
    assert np.maximum(np.abs(wl), np.abs(wr)).max() <= 30.0 * (1 + 1e-9)
    assert r.metrics.saturation_fraction > 0
    assert r.metrics.bound_violations == 0
    assert r.metrics.final_error < 0.05


def test_bound_violation_count_detects_violations():
    robot = SimRobot(0.5, 1.5, 5.0)
    v = np.array([0.5, 1.5, 1.6, 0.4, 1.0, 1.0])
    w = np.array([5.0, -5.0, 0.0, 0.0, 5.1, 0.0])
    assert count_bound_violations(v, w, robot, np.full(6, 0.5)) == 3
    # on a ramp the floor follows v_r
    assert count_bound_violations(v, w, robot, np.full(6, 0.3)) == 2


def test_settling_time_definition():
    t = np.arange(6.0)
    assert _settling_time(t, np.array([1.0, 0.04, 0.06, 0.01, 0.0, 0.0])) == 3.0
    assert _settling_time(t, np.full(6, 0.01)) == 0.0
    assert _settling_time(t, np.array([0.0, 0, 0, 0, 0, SETTLING_THRESHOLD])) is None


# --- disturbances --------------------------------------------------------------------------

NOISY = Disturbance(position_noise=0.002, heading_noise=0.003, wheel_slip=0.1,
                    terrain_amplitude=0.2, seed=7)


def test_disturbances_are_reproducible_per_seed():
    ref = S_CURVE
    a = simulate(ref, robot=ROBOT, disturbance=NOISY)
    b = simulate(ref, robot=ROBOT, disturbance=NOISY)
    c = simulate(ref, robot=ROBOT, disturbance=Disturbance(**{**NOISY.__dict__, "seed": 8}))
    for name in ("x", "y", "theta", "v", "omega", "error"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert np.abs(a.x - c.x).max() > 1e-3
    assert a.metrics.bound_violations == 0


def test_position_and_heading_noise_have_their_std():
    ref = S_CURVE
    r = simulate(ref, robot=ROBOT, disturbance=Disturbance(position_noise=0.01,
                                                           heading_noise=0.02, seed=1))
    res = step_residuals(r)  # about 1250 steps: the std estimate is within ~6 % (3 sigma)
    assert np.std(res[:, 0]) == pytest.approx(0.01, rel=0.07)
    assert np.std(res[:, 1]) == pytest.approx(0.01, rel=0.07)
    assert np.std(res[:, 2]) == pytest.approx(0.02, rel=0.07)
    assert abs(np.corrcoef(res[:, 0], res[:, 1])[0, 1]) < 0.1


def test_wheel_slip_loses_up_to_its_fraction():
    ref = constant(10.0, 1.0, 0.0, 0.05)  # straight: wheels equal
    robot = SimRobot(0.1, 2.0, 2.0, wheel_radius=0.05, track_width=0.4)
    r = simulate(ref, robot=robot, disturbance=Disturbance(wheel_slip=0.2, seed=3))
    travelled = np.hypot(np.diff(r.x), np.diff(r.y)) / (r.v[:-1] * np.diff(r.t))
    assert travelled.min() >= 0.8 - 1e-9 and travelled.max() <= 1.0 + 1e-9
    assert travelled.min() < 0.85  # the whole range is drawn
    assert travelled.mean() == pytest.approx(0.9, abs=0.01)
    # slip makes the robot lag; the controller speeds up to catch up (v above v_r = 1)
    assert r.v.max() > 1.05
    assert r.metrics.bound_violations == 0


def test_terrain_displacement_is_bounded_and_smooth():
    sigma = np.arange(0, 500, 0.01)  # driven distance, m
    for seed in range(3):
        d = terrain_displacement(sigma, 0.5, *terrain_modes(np.random.default_rng(seed)))
        norm = np.hypot(d[:, 0], d[:, 1])
        assert norm.max() < 0.5
        assert norm.max() > 0.35  # it does reach a good part of the amplitude
        np.testing.assert_allclose(d[0], 0.0, atol=1e-15)
        # smooth in distance: |dD/dsigma| <= A * (2 pi / 10 m) * sqrt(8) per axis (all terms
        # in phase at the shortest wavelength; tanh squashing only shrinks it)
        slope = np.abs(np.diff(d, axis=0)).max() / 0.01
        assert slope < 0.5 * 2 * np.pi / 10.0 * math.sqrt(8)


def test_terrain_moves_the_true_pose_by_the_field_over_driven_distance():
    ref = S_CURVE
    r = simulate(ref, robot=ROBOT, disturbance=Disturbance(terrain_amplitude=0.3, seed=2))
    res = step_residuals(r)
    disp = np.cumsum(res[:, :2], axis=0)
    # without slip the driven distance is the commanded speed times dt
    sigma = np.cumsum(np.abs(r.v[:-1]) * np.diff(r.t))
    modes = terrain_modes(disturbance_streams(2)[3])
    np.testing.assert_allclose(disp, terrain_displacement(sigma, 0.3, *modes), atol=1e-9)
    assert np.hypot(disp[:, 0], disp[:, 1]).max() < 0.3
    np.testing.assert_allclose(res[:, 2], 0.0, atol=1e-12)  # heading is not displaced
    assert r.error[0] == 0.0
    assert r.metrics.max_error > 0.01


def test_control_period_holds_the_command():
    ref = S_CURVE
    r = simulate(ref, robot=ROBOT, dt=0.01, initial_pose=(0.0, 0.5, 0.3),
                 disturbance=Disturbance(control_period=0.05))
    v = r.v[: (r.v.size // 5) * 5].reshape(-1, 5)
    assert np.all(v == v[:, :1])
    assert np.any(np.diff(v[:, 0]) != 0)
    assert r.metrics.final_error < 0.05
    r2 = simulate(ref, robot=ROBOT, dt=0.01, disturbance=Disturbance(control_period=0.047))
    assert any("held for 5 steps" in w for w in r2.warnings)


# --- validation ------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, field", [
    (dict(dt=0.0), "dt"), (dict(dt=float("nan")), "dt"), (dict(duration=-1.0), "duration"),
    (dict(duration=1e9), "duration"),
    (dict(initial_pose=(0.0, 0.0, float("inf"))), "initial_pose.theta"),
    (dict(initial_pose=(0.0, "a", 0.0)), "initial_pose.y"),
    (dict(initial_pose=(0.0, 0.0)), "initial_pose"),
    (dict(initial_pose=5.0), "initial_pose"),
    (dict(initial_pose=(0.0, 0.0, True)), "initial_pose.theta"),
    (dict(dt=0.01, disturbance=Disturbance(control_period=0.005)),
     "disturbance.control_period"),
])
def test_simulate_validation_names_the_field(kwargs, field):
    ref = constant(1.0, 1.0, 0.0, 0.05)
    with pytest.raises(InvalidInput) as info:
        simulate(ref, robot=ROBOT, **kwargs)
    assert info.value.field == field
    assert field.split(".")[-1] in str(info.value)


@pytest.mark.parametrize("kwargs, field", [
    (dict(position_noise=-1.0), "disturbance.position_noise"),
    (dict(heading_noise=float("nan")), "disturbance.heading_noise"),
    (dict(wheel_slip=1.0), "disturbance.wheel_slip"),
    (dict(terrain_amplitude=-0.1), "disturbance.terrain_amplitude"),
    (dict(control_period=0.0), "disturbance.control_period"),
    (dict(seed=-1), "disturbance.seed"), (dict(seed=1.5), "disturbance.seed"),
])
def test_disturbance_validation_names_the_field(kwargs, field):
    with pytest.raises(InvalidInput, match=field) as info:
        Disturbance(**kwargs)
    assert info.value.field == field


# --- properties -------------------------------------------------------------------------------

@st.composite
def smooth_profiles(draw):
    """Random piecewise-linear (v, omega) profiles, knots >= 0.3 s apart, v in [0.2, 2]."""
    n = draw(st.integers(2, 6))
    gaps = draw(st.lists(st.floats(0.3, 2.5), min_size=n, max_size=n))
    vs = draw(st.lists(st.floats(0.2, 2.0), min_size=n + 1, max_size=n + 1))
    ws = draw(st.lists(st.floats(-1.5, 1.5), min_size=n + 1, max_size=n + 1))
    t = np.concatenate(([0.0], np.cumsum(gaps)))
    return list(zip(t, vs, ws, strict=True))


@settings(max_examples=15, deadline=None)
@given(smooth_profiles(), st.sampled_from([0.02, 0.05, 0.1]))
def test_any_smooth_trajectory_replays_onto_itself(knots, sample_dt):
    ref = profile_trajectory(knots, sample_dt)
    # the robot's limits are the reference's own extremes: no margin for feedback
    robot = SimRobot(v_min=float(ref.v.min()), v_max=float(ref.v.max()),
                     omega_max=max(float(np.abs(ref.omega).max()), 1e-3))
    r = simulate(ref, robot=robot, dt=0.01)
    assert r.metrics.max_error < 0.01
    assert r.metrics.bound_violations == 0


@settings(max_examples=25, deadline=None)
@given(smooth_profiles(),
       st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-8, 8)),
       st.tuples(st.floats(0.05, 3), st.floats(0.05, 20), st.floats(0.05, 10)),
       st.tuples(st.floats(0, 0.01), st.floats(0, 0.02), st.floats(0, 0.5), st.floats(0, 0.5),
                 st.sampled_from([None, 0.01, 0.05, 0.1]), st.integers(0, 2**32)),
       st.sampled_from([None, 40.0]))
def test_commands_never_leave_the_limits(knots, offset, gains, dist, wheel_max):
    ref = profile_trajectory(knots, 0.05)
    robot = SimRobot(v_min=0.3, v_max=1.6, omega_max=1.2, wheel_radius=0.05, track_width=0.3,
                     wheel_speed_max=wheel_max)
    pose = (ref.x[0] + offset[0], ref.y[0] + offset[1], ref.theta[0] + offset[2])
    d = Disturbance(position_noise=dist[0], heading_noise=dist[1], wheel_slip=dist[2],
                    terrain_amplitude=dist[3], control_period=dist[4], seed=dist[5])
    r = simulate(ref, robot=robot, gains=Gains(*gains), initial_pose=pose, disturbance=d,
                 duration=ref.duration + 1.0)
    assert r.metrics.bound_violations == 0
    floor = np.minimum(0.3, r.v_ref)  # v_r = 0 after the reference's end
    hold = 1 if dist[4] is None else int(round(dist[4] / 0.01))
    floor = floor[(np.arange(r.v.size) // hold) * hold]
    assert np.all(r.v >= floor - 1e-12) and r.v.max() <= 1.6 + 1e-12
    assert np.abs(r.omega).max() <= 1.2 + 1e-12
    if wheel_max is not None:
        wl, wr = wheel_speeds(r.v, r.omega, 0.05, 0.3)
        assert np.maximum(np.abs(wl), np.abs(wr)).max() <= wheel_max * (1 + 1e-9)
    assert np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.error))
