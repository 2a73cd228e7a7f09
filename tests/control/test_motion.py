"""The simulator beyond the paper: turns in place, stops, reverse legs, acceleration limits.

The references are built analytically and are exactly consistent (a unicycle's closed form:
on a leg of curvature kappa driven with signed distance p(t), theta = theta0 + kappa p and
x, y follow the arc; on a turn in place x, y stay and theta follows the turn's profile), so a
robot started on them must replay them to the simulator's discretisation error.
"""

import math

import numpy as np
import pytest

from trackplan.control.motion import (
    FORWARD,
    MOTIONS,
    REVERSE,
    STOP,
    TURN,
    interval_motion,
    motion_at,
    sample_motion,
)
from trackplan.control.simulate import (
    Disturbance,
    Gains,
    SimRobot,
    count_bound_violations,
    simulate,
)
from trackplan.control.tracking import (
    command_scalar,
    motion_command,
    motion_floor,
    rate_limit_scalar,
)
from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import Trajectory

DT = 0.05  # s, the references' sample spacing


def trapezoid(distance: float, peak: float, accel: float):
    """Rest-to-rest speed profile over |distance|: returns (duration, p(t), v(t)) with the
    sign of ``distance`` (negative: reverse)."""
    sign = math.copysign(1.0, distance)
    d = abs(distance)
    t_acc = peak / accel
    if accel * t_acc * t_acc > d:  # no cruise: a triangle
        t_acc = math.sqrt(d / accel)
        peak = accel * t_acc
    t_cruise = (d - accel * t_acc * t_acc) / peak
    total = 2 * t_acc + t_cruise

    def p(t):
        t = np.asarray(t, dtype=float)
        up = 0.5 * accel * t * t
        cruise = 0.5 * accel * t_acc ** 2 + peak * (t - t_acc)
        tail = total - t
        down = d - 0.5 * accel * tail * tail
        return sign * np.where(t < t_acc, up, np.where(t < t_acc + t_cruise, cruise, down))

    def v(t):
        t = np.asarray(t, dtype=float)
        return sign * np.where(t < t_acc, accel * t,
                               np.where(t < t_acc + t_cruise, peak, accel * (total - t)))

    return total, p, v


def leg(pose, kappa, distance, peak, accel):
    """A driving leg from ``pose`` along curvature kappa (1/m) over signed ``distance``."""
    total, p, v = trapezoid(distance, peak, accel)
    t = np.append(np.arange(0.0, total, DT), total)
    x0, y0, th0 = pose
    pp, vv = p(t), v(t)
    th = th0 + kappa * pp
    if kappa == 0:
        x, y = x0 + pp * math.cos(th0), y0 + pp * math.sin(th0)
    else:
        x = x0 + (np.sin(th) - math.sin(th0)) / kappa
        y = y0 - (np.cos(th) - math.cos(th0)) / kappa
    return dict(t=t, x=x, y=y, theta=th, v=vv, omega=kappa * vv, kappa=np.full(t.size, kappa),
                ds=np.abs(pp))


def turn(pose, angle, peak, accel):
    """A turn in place by ``angle`` (rad) with a trapezoid turn rate."""
    total, p, w = trapezoid(angle, peak, accel)
    t = np.append(np.arange(0.0, total, DT), total)
    zeros = np.zeros(t.size)
    return dict(t=t, x=zeros + pose[0], y=zeros + pose[1], theta=pose[2] + p(t), v=zeros,
                omega=w(t), kappa=zeros, ds=zeros)


def stop(pose, duration):
    t = np.append(np.arange(0.0, duration, DT), duration)
    zeros = np.zeros(t.size)
    return dict(t=t, x=zeros + pose[0], y=zeros + pose[1], theta=zeros + pose[2], v=zeros,
                omega=zeros, kappa=zeros, ds=zeros)


def chain(*builders) -> Trajectory:
    """Join pieces end to end (each built from the previous one's final pose)."""
    pose = (0.0, 0.0, 0.0)
    parts, t0, s0 = [], 0.0, 0.0
    for build in builders:
        piece = build(pose)
        keep = slice(1, None) if parts else slice(None)
        parts.append({k: (piece[k] + (t0 if k == "t" else 0.0))[keep] for k in piece})
        parts[-1]["s"] = (piece["ds"] + s0)[keep]
        t0 += piece["t"][-1]
        s0 += piece["ds"][-1]
        pose = (piece["x"][-1], piece["y"][-1], piece["theta"][-1])
    fields = ("t", "x", "y", "theta", "v", "omega", "kappa", "s")
    return Trajectory(**{f: np.concatenate([p[f] for p in parts]) for f in fields})


def docking_reference() -> Trajectory:
    """Forward along an arc, stop, turn 90 degrees on the spot, reverse along an arc, stop."""
    return chain(
        lambda p: leg(p, 0.5, 3.0, 1.0, 0.5),
        lambda p: stop(p, 1.0),
        lambda p: turn(p, math.pi / 2, 1.0, 1.0),
        lambda p: leg(p, -0.4, -2.5, 0.8, 0.5),
        lambda p: stop(p, 0.5),
    )


ROBOT = SimRobot(v_min=0.1, v_max=1.2, omega_max=1.5, a_max=0.6, alpha_max=1.2)


def test_reference_is_consistent_and_has_every_motion():
    ref = docking_reference()
    motions = sample_motion(ref)
    assert set(motions.tolist()) == {FORWARD, REVERSE, TURN, STOP}
    # the unicycle's own integral of the reference's (v, omega) reproduces its poses
    mid = 0.5 * (ref.t[1:] + ref.t[:-1])
    assert np.all(np.diff(ref.s) >= 0)
    dth = np.diff(ref.theta)
    w_mid = np.interp(mid, ref.t, ref.omega)
    np.testing.assert_allclose(dth, w_mid * np.diff(ref.t), atol=2e-3)
    assert ref.theta[-1] - ref.theta[0] == pytest.approx(0.5 * 3.0 + math.pi / 2 - 0.4 * -2.5)


def test_docking_reference_replays_within_1_cm():
    ref = docking_reference()
    run = simulate(ref, robot=ROBOT, dt=0.01)
    assert run.metrics.max_error < 0.01
    assert np.max(np.abs(run.theta - run.theta_ref)) < 0.01
    assert run.metrics.bound_violations == 0
    assert not any("lags" in w for w in run.warnings)
    kinds = {MOTIONS[m] for m in run.motion}
    assert kinds == {"forward", "reverse", "turn", "stop"}
    # turning and stopped: the robot commands v = 0 and stays put
    rest = (run.motion == TURN) | (run.motion == STOP)
    assert np.all(run.v[rest] == 0.0)
    # reverse: backwards, at least the floor the motion allows
    rev = run.motion == REVERSE
    assert np.all(run.v[rev] <= 0.0) and run.v[rev].min() < -0.7
    # the acceleration limits hold on the commands
    dt = np.diff(run.t)
    assert np.all(np.abs(np.diff(run.v)) <= ROBOT.a_max * dt * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(np.diff(run.omega)) <= ROBOT.alpha_max * dt * (1 + 1e-9) + 1e-12)
    assert run.x[-1] == pytest.approx(ref.x[-1], abs=0.01)
    assert run.theta[-1] == pytest.approx(ref.theta[-1], abs=0.01)


def test_reverse_leg_converges_from_an_offset():
    """Law (11) in the mirrored frame is the paper's law for a robot facing backwards: from
    0.3 m to the side and 0.3 rad off, the error decays as on a forward leg."""
    ref = chain(lambda p: leg(p, 0.0, -12.0, 0.6, 0.5))
    robot = SimRobot(v_min=0.1, v_max=1.0, omega_max=1.5)
    run = simulate(ref, robot=robot, dt=0.01, initial_pose=(0.0, 0.3, 0.3))
    assert run.error[0] == pytest.approx(0.3)
    assert run.metrics.final_error < 0.02
    assert run.metrics.max_error < 0.35
    assert run.metrics.bound_violations == 0
    assert np.all(run.v[run.motion == REVERSE] < 0)
    # mirrored forward: the same law on the same geometry driven forwards, facing pi away
    fwd = chain(lambda p: leg((0.0, 0.0, math.pi), 0.0, 12.0, 0.6, 0.5))
    fwd = Trajectory(t=fwd.t, x=fwd.x, y=fwd.y, theta=fwd.theta, v=fwd.v, omega=fwd.omega,
                     kappa=fwd.kappa, s=fwd.s)
    run_f = simulate(fwd, robot=robot, dt=0.01, initial_pose=(0.0, 0.3, 0.3 + math.pi))
    np.testing.assert_allclose(run.x, run_f.x, atol=1e-9)
    np.testing.assert_allclose(run.y, run_f.y, atol=1e-9)
    np.testing.assert_allclose(run.v, -run_f.v, atol=1e-9)


def test_turn_in_place_corrects_heading_and_holds_position():
    ref = chain(lambda p: stop(p, 0.5), lambda p: turn(p, -math.pi, 1.0, 1.0),
                lambda p: stop(p, 3.0))
    robot = SimRobot(v_min=0.2, v_max=1.0, omega_max=1.0, alpha_max=2.0)
    run = simulate(ref, robot=robot, dt=0.01, initial_pose=(0.0, 0.0, 0.2))
    assert np.all(run.v == 0.0) and np.all(run.x == 0.0) and np.all(run.y == 0.0)
    assert abs(run.theta[-1] - ref.theta[-1]) < 1e-3
    assert np.abs(run.omega).max() <= 1.0 + 1e-12
    assert run.metrics.bound_violations == 0


def test_acceleration_limit_makes_a_speed_jump_untrackable():
    # 0.5 m/s for 4 s, then 1.0 m/s: positions consistent, the speed jumps between samples
    t = np.arange(0.0, 8.0 + 1e-9, DT)
    v = np.where(t < 4.0, 0.5, 1.0)
    x = np.where(t < 4.0, 0.5 * t, 2.0 + (t - 4.0))
    z = np.zeros(t.size)
    ref = Trajectory(t=t, x=x, y=z, theta=z, v=v, omega=z, kappa=z, s=x)
    free = simulate(ref, robot=SimRobot(0.1, 1.5, 1.0), dt=0.01)
    held = simulate(ref, robot=SimRobot(0.1, 1.5, 1.0, a_max=0.5), dt=0.01)
    # the unlimited robot follows the jump (spread over one sample interval by the
    # reference's interpolation): 20 times what a_max allows per step
    assert np.abs(np.diff(free.v)).max() > 0.1
    assert np.abs(np.diff(held.v)).max() <= 0.5 * 0.01 * (1 + 1e-9)
    assert held.metrics.max_error > 10 * free.metrics.max_error
    assert any("> a_max = 0.5" in w and "lags" in w for w in held.warnings)
    assert held.metrics.bound_violations == 0


def test_paper_robot_is_unchanged_without_limits():
    assert SimRobot(0.5, 1.5, 5.0).accel_limits == (math.inf, math.inf)


@pytest.mark.parametrize("kwargs, field", [
    (dict(a_max=0.0), "robot.a_max"), (dict(a_max=float("nan")), "robot.a_max"),
    (dict(alpha_max=-1.0), "robot.alpha_max"), (dict(alpha_max=True), "robot.alpha_max"),
])
def test_accel_limit_validation_names_the_field(kwargs, field):
    with pytest.raises(InvalidInput) as e:
        SimRobot(0.1, 1.0, 1.0, **kwargs)
    assert e.value.field == field


def test_motion_derivation():
    t = np.arange(8.0)
    v = np.array([0.0, 0.5, 0.0, 0.0, 0.0, -0.3, -0.2, 0.0])
    w = np.array([0.0, 0.1, 0.0, 0.4, 0.0, 0.0, 0.1, 0.0])
    th = np.array([0.0, 0.0, 0.1, 0.3, 0.5, 0.5, 0.5, 0.5])
    z = np.zeros(8)
    ref = Trajectory(t=t, x=z, y=z, theta=th, v=v, omega=w, kappa=z, s=t)
    names = [MOTIONS[m] for m in sample_motion(ref)]
    assert names == ["stop", "forward", "stop", "turn", "stop", "reverse", "reverse", "stop"]
    names = [MOTIONS[m] for m in interval_motion(ref)]
    assert names == ["forward", "forward", "turn", "turn", "reverse", "reverse", "reverse"]
    assert motion_at(ref, np.array([-1.0, 2.5, 6.5, 9.0])).tolist() == [
        FORWARD, TURN, REVERSE, FORWARD]


def test_scalar_command_matches_the_vectorised_one():
    rng = np.random.default_rng(3)
    robot = SimRobot(0.2, 1.0, 1.5, wheel_radius=0.1, track_width=0.5, wheel_speed_max=9.0)
    g = Gains()
    half_b, lin = robot.half_track, robot.wheel_ground_speed_max
    for _ in range(300):
        motion = int(rng.integers(0, 4))
        pose = rng.normal(size=3)
        ref = pose + rng.normal(scale=0.5, size=3)
        v_r = {FORWARD: 0.6, REVERSE: -0.6, TURN: 0.0, STOP: 0.0}[motion] * rng.random()
        w_r = rng.normal()
        lo = motion_floor(robot, v_r, motion)
        vs, ws, sat = motion_command(motion, pose, ref, v_r, w_r, g, robot)
        vc, wc, satc = command_scalar(motion, *pose, *ref, v_r, w_r, lo, g.c1, g.c2, g.c3,
                                      robot.v_max, robot.omega_max, half_b, lin)
        assert (vc, wc) == pytest.approx((vs, ws), abs=1e-12)
        assert sat == satc
        if motion in (TURN, STOP):
            assert vs == 0.0
        elif motion == REVERSE:
            assert -robot.v_max - 1e-12 <= vs <= -lo + 1e-12
        else:
            assert lo - 1e-12 <= vs <= robot.v_max + 1e-12


def test_rate_limit_keeps_the_step_direction():
    v, w, limited = rate_limit_scalar(1.0, 2.0, 0.0, 0.0, 0.1, 1.0, 100.0)
    assert limited and (v, w) == pytest.approx((0.1, 0.2))  # a_max binds, omega scaled along
    v, w, limited = rate_limit_scalar(1.0, 2.0, 0.0, 0.0, 0.1, 100.0, 1.0)
    assert limited and (v, w) == pytest.approx((0.05, 0.1))
    assert rate_limit_scalar(0.5, 0.5, 0.45, 0.45, 0.1, 1.0, 1.0) == (0.5, 0.5, False)


def test_bound_violations_follow_the_motion():
    robot = SimRobot(0.2, 1.0, 1.0, a_max=1.0)
    v = np.array([0.5, -0.5, 0.0, 0.1, -0.1, 0.0])
    w = np.zeros(6)
    floor = np.full(6, 0.2)
    motion = np.array([FORWARD, REVERSE, TURN, FORWARD, REVERSE, STOP])
    # forward 0.1 < 0.2 and reverse -0.1 > -0.2 break the floor; rest at 0 is fine
    assert count_bound_violations(v, w, robot, floor, motion=motion) == 2
    assert count_bound_violations(-v, w, robot, floor, motion=motion) == 4
    # with times: each jump of more than a_max * dt is one more
    t = np.arange(6) * 0.1
    v_ok = np.array([0.5, 0.55, 0.6, 0.65, 0.7, 0.5])
    assert count_bound_violations(v_ok, w, robot, floor, t=t) == 1  # 0.7 -> 0.5 in 0.1 s


def test_disturbances_still_run_with_motions():
    ref = docking_reference()
    robot = SimRobot(0.1, 1.2, 1.5, wheel_radius=0.05, track_width=0.4, wheel_speed_max=30.0,
                     a_max=0.6, alpha_max=1.2)
    d = Disturbance(position_noise=0.001, heading_noise=0.001, wheel_slip=0.05,
                    control_period=0.03, seed=2)
    run = simulate(ref, robot=robot, dt=0.01, disturbance=d)
    assert run.metrics.bound_violations == 0
    assert run.metrics.max_error < 0.2
