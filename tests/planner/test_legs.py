"""Legs, turns on the spot, stops and reverse legs, checked independently of the code that
builds them: headings against the request, limits on the samples by finite differences, the
direction of travel from the positions, a fine unicycle integration of (v, omega), and the
bundled simulator."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from trackplan.control import motion as control_motion
from trackplan.control.simulate import simulate
from trackplan.control.tracking import SimRobot
from trackplan.planner import PlanOptions, Point, Pose, Problem, RobotLimits, plan
from trackplan.planner.errors import (
    DirectionConflict,
    HeadingUnreachable,
    InvalidInput,
    KeyPointRemoved,
)
from trackplan.planner.legs import Turn, choose_reverse, turn_time, wrap
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.trajectory import FORWARD, MOTIONS, REVERSE, STOP, TURN

ROBOT = RobotLimits(radius=0.2, v_min=0.1, v_max=1.0, omega_max=1.0, a_max=0.5, alpha_max=1.0)


def corridor() -> OccupancyGrid:
    """A 6 m x 1.4 m hall (0.1 m cells) walled all round."""
    rows = ["#" * 60] + ["#" + "." * 58 + "#"] * 12 + ["#" * 60]
    return OccupancyGrid.from_rows(rows, resolution=0.1)


def dead_end_map() -> OccupancyGrid:
    """A corridor (y 0.1 .. 0.8 m) with a 0.8 m wide spur going up to y = 3 m at x 2.5 .. 3.3."""
    g = np.zeros((40, 60), bool)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = True
    g[8:, :] = True
    g[8:30, 25:33] = False
    return OccupancyGrid.from_rows(["".join("#" if c else "." for c in r) for r in g[::-1]],
                                   resolution=0.1)


def same_heading(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


def unicycle(traj, substeps: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, theta) at the sample times from integrating x' = v cos theta, y' = v sin
    theta, theta' = omega with RK4 on (v, omega) linear between the samples, from the first
    pose: an integration of its own, not the planner's."""
    x, y, th = [traj.x[0]], [traj.y[0]], [traj.theta[0]]
    px, py, pth = traj.x[0], traj.y[0], traj.theta[0]
    for i in range(len(traj) - 1):
        t0, t1 = traj.t[i], traj.t[i + 1]
        h = (t1 - t0) / substeps

        def vw(t, i=i, t0=t0, t1=t1):
            f = (t - t0) / (t1 - t0)
            return ((1 - f) * traj.v[i] + f * traj.v[i + 1],
                    (1 - f) * traj.omega[i] + f * traj.omega[i + 1])

        def rhs(t, th_):
            v, w = vw(t)
            return v * math.cos(th_), v * math.sin(th_), w

        for k in range(substeps):
            t = t0 + k * h
            k1 = rhs(t, pth)
            k2 = rhs(t + h / 2, pth + h / 2 * k1[2])
            k3 = rhs(t + h / 2, pth + h / 2 * k2[2])
            k4 = rhs(t + h, pth + h * k3[2])
            px += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            py += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            pth += h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        x.append(px)
        y.append(py)
        th.append(pth)
    return np.array(x), np.array(y), np.array(th)


def assert_invariants(problem: Problem, traj) -> None:
    """What must hold on every sample whatever the motion."""
    m = traj.motion
    assert m is not None
    rest = (m == TURN) | (m == STOP)
    assert np.all(traj.v[rest] == 0) and np.all(traj.kappa[rest] == 0)
    assert np.all(np.diff(traj.s) >= 0)
    ds = np.hypot(np.diff(traj.x), np.diff(traj.y))
    assert np.all(ds[rest[1:] & rest[:-1]] < 1e-12)  # at rest the robot does not move
    driving = ~rest
    assert np.allclose(traj.omega[driving], traj.kappa[driving] * traj.v[driving], atol=1e-9)
    assert np.all(traj.v[m == FORWARD] >= 0) and np.all(traj.v[m == REVERSE] <= 0)
    robot = problem.robot
    assert np.max(np.abs(traj.v)) <= robot.v_max * (1 + 1e-6)
    assert np.max(np.abs(traj.omega)) <= robot.omega_max * (1 + 1e-6)
    x, y, th = unicycle(traj)
    assert np.max(np.abs(th - traj.theta)) <= 0.01
    assert np.max(np.hypot(x - traj.x, y - traj.y)) <= 1e-3 * max(traj.length, 1.0)
    # theta is the direction of travel (+ pi in reverse) wherever the robot moves
    moving = ds > 1e-4
    travel = np.arctan2(np.diff(traj.y), np.diff(traj.x))[moving]
    mid = 0.5 * (traj.theta[1:] + traj.theta[:-1])[moving]
    flip = np.where((m[1:] == REVERSE)[moving], math.pi, 0.0)
    err = np.abs(np.remainder(travel - mid - flip + math.pi, 2 * math.pi) - math.pi)
    assert np.max(err) < 0.05


# ----------------------------------------------------------------------------- turns


@pytest.mark.parametrize("angle", [0.05, 0.7, -1.0, math.pi, -3.0])
def test_a_turn_reaches_its_angle_within_the_limits(angle):
    turn = Turn(angle, omega_max=0.8, alpha_max=1.5)
    t = np.linspace(0.0, turn.duration, 20001)
    turned, omega = turn.at(t)
    # the integral of omega is the angle turned, and the end is exactly the angle
    assert np.trapezoid(omega, t) == pytest.approx(angle, rel=1e-6, abs=1e-9)
    assert turned[-1] == angle and turned[0] == 0.0
    assert omega[0] == 0.0 and omega[-1] == 0.0
    assert np.max(np.abs(omega)) <= 0.8 + 1e-12
    assert np.max(np.abs(np.diff(omega) / np.diff(t))) <= 1.5 * (1 + 1e-6)
    # time-optimal: reaching |angle| from rest to rest under both limits takes at least
    # max(2 sqrt(|angle| / alpha), |angle| / omega + omega / alpha) (the areas argument)
    lower = max(2 * math.sqrt(abs(angle) / 1.5), abs(angle) / 0.8 + 0.8 / 1.5) \
        if abs(angle) > 0.8**2 / 1.5 else 2 * math.sqrt(abs(angle) / 1.5)
    assert turn.duration == pytest.approx(lower, rel=1e-12)


def test_choose_reverse_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(1, 5))
        tangents = [tuple(rng.uniform(-math.pi, math.pi, 2)) for _ in range(n)]
        allowed = [rng.choice(["forward", "reverse", "any"]) for _ in range(n)]
        headings = [None if rng.random() < 0.4 else float(rng.uniform(-3, 3))
                    for _ in range(n + 1)]

        def cost(a):
            return turn_time(a, 1.0, 1.0)

        def total(seq, tangents=tangents, headings=headings):
            h = headings[0]
            c = 0.0
            for j, rev in enumerate(seq):
                h0 = tangents[j][0] + math.pi * rev
                if h is not None:
                    c += cost(wrap(h0 - h))
                h = tangents[j][1] + math.pi * rev
                want = headings[j + 1]
                if want is not None:
                    c += cost(wrap(want - h))
                    h = want
            return c

        choices = [[False] if a == "forward" else [True] if a == "reverse" else [False, True]
                   for a in allowed]
        best = min(total(list(s)) for s in itertools.product(*choices))
        assert total(choose_reverse(tangents, allowed, headings, cost)) == \
            pytest.approx(best, abs=1e-12)


# ----------------------------------------------------------------------------- headings


def test_a_start_heading_against_the_route_turns_on_the_spot():
    problem = Problem(corridor(), Pose(0.5, 0.6, math.pi), Pose(5.0, 0.6, math.pi / 2),
                      robot=ROBOT)
    traj = plan(problem).trajectory
    assert_invariants(problem, traj)
    assert same_heading(traj.theta[0], math.pi) <= 1e-3
    assert same_heading(traj.theta[-1], math.pi / 2) <= 1e-3
    m = traj.motion
    turning = m == TURN
    assert turning[1] and turning[-2]  # a turn first and a turn last
    # the half turn at the start reaches omega_max and alpha_max, never beyond
    assert np.max(np.abs(traj.omega[turning])) == pytest.approx(ROBOT.omega_max, rel=1e-9)
    first = np.flatnonzero(m != TURN)
    first = first[first > 0][0]  # the first sample after the start turn
    alpha = np.abs(np.diff(traj.omega[:first + 1]) / np.diff(traj.t[:first + 1]))
    assert np.max(alpha) == pytest.approx(ROBOT.alpha_max, rel=1e-6)
    # and it turns by exactly the angle between the heading and the route (+x)
    assert abs(traj.theta[first] - traj.theta[0]) == pytest.approx(math.pi, abs=1e-3)


def test_without_turning_on_the_spot_an_unmeetable_heading_is_named():
    # kappa_max = 2 1/m: a U-turn needs 1 m, the hall leaves the robot's centre 0.8 m
    robot = RobotLimits(radius=0.2, v_min=0.5, v_max=1.0, omega_max=1.0)
    problem = Problem(corridor(), Pose(0.5, 0.6, math.pi), Pose(5.0, 0.6), robot=robot,
                      options=PlanOptions(rotate_in_place=False))
    with pytest.raises(HeadingUnreachable) as err:
        plan(problem)
    assert err.value.field == "start.theta" and abs(err.value.difference) > 1.0


def test_without_turning_on_the_spot_a_meetable_heading_is_met():
    problem = Problem(corridor(), Pose(0.5, 0.6, 0.3), Pose(5.0, 0.6, -0.2), robot=ROBOT,
                      options=PlanOptions(rotate_in_place=False))
    traj = plan(problem).trajectory
    assert_invariants(problem, traj)
    assert not np.any(traj.motion == TURN)
    assert same_heading(traj.theta[0], 0.3) <= 1e-3
    assert same_heading(traj.theta[-1], -0.2) <= 1e-3


def test_a_key_point_heading_is_held_there():
    problem = Problem(corridor(), Pose(0.5, 0.6), Pose(5.0, 0.6),
                      key_points=(Point(2.5, 0.8, theta=math.pi / 2),), robot=ROBOT)
    result = plan(problem)
    traj = result.trajectory
    assert_invariants(problem, traj)
    k = result.key_points[0]
    assert k.status == "passed" and k.deviation < 1e-9
    during = (traj.t >= k.arrival - 1e-9) & (traj.t <= k.departure + 1e-9)
    assert np.all(np.hypot(traj.x[during] - 2.5, traj.y[during] - 0.8) < 1e-9)
    headings = traj.theta[during]
    assert any(same_heading(h, math.pi / 2) <= 1e-3 for h in headings)


# ----------------------------------------------------------------------------- stops


def test_a_stop_with_dwell_waits_at_the_key_point():
    problem = Problem(corridor(), Pose(0.5, 0.6), Pose(5.0, 0.6),
                      key_points=(Point(1.5, 0.7), Point(2.5, 0.8, stop=True, dwell=2.0),
                                  Point(4.0, 0.6)), robot=ROBOT)
    result = plan(problem)
    traj = result.trajectory
    assert_invariants(problem, traj)
    k = result.key_points[1]
    assert k.departure - k.arrival >= 2.0 - 1e-9
    still = (traj.t >= k.arrival - 1e-9) & (traj.t <= k.departure + 1e-9)
    assert np.all(traj.v[still] == 0)
    assert np.all(np.hypot(traj.x[still] - 2.5, traj.y[still] - 0.8) < 1e-9)
    # 2 s of standing still, neither driving nor turning (a turn between the legs'
    # tangents comes on top)
    still = (traj.v == 0) & (traj.omega == 0)
    assert np.sum(np.diff(traj.t)[still[1:] & still[:-1]]) == pytest.approx(2.0, abs=1e-9)
    assert np.any(traj.motion == STOP)
    # the points driven through: arrival = departure, the sample there is at the point
    for i in (0, 2):
        p = result.key_points[i]
        assert p.arrival == p.departure
        x = np.interp(p.arrival, traj.t, traj.x)
        y = np.interp(p.arrival, traj.t, traj.y)
        assert math.hypot(x - p.x, y - p.y) < 0.01
    assert result.key_points[0].arrival < k.arrival < result.key_points[2].arrival


def test_stopping_needs_an_acceleration_limit():
    robot = RobotLimits(radius=0.2, v_min=0.1, v_max=1.0, omega_max=1.0, a_max=None)
    problem = Problem(corridor(), Pose(0.5, 0.6), Pose(5.0, 0.6),
                      key_points=(Point(2.5, 0.8, stop=True),), robot=robot)
    with pytest.raises(InvalidInput) as err:
        plan(problem)
    assert err.value.field == "key_points[0].stop"


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"dwell": -1.0}, "key_points[0].dwell"),
    ({"dwell": math.inf}, "key_points[0].dwell"),
    ({"approach": "sideways"}, "key_points[0].approach"),
    ({"theta": math.nan}, "key_points[0].theta"),
])
def test_bad_key_point_fields_are_named(kwargs, field):
    with pytest.raises(InvalidInput) as err:
        Problem(corridor(), Pose(0.5, 0.6), Pose(5.0, 0.6),
                key_points=(Point(2.5, 0.8, **kwargs),), robot=ROBOT)
    assert err.value.field == field


def test_strict_key_points_refuses_a_removed_point():
    problem = Problem(dead_end_map(), Pose(0.5, 0.4), Pose(5.5, 0.4),
                      key_points=(Point(2.9, 2.7),), robot=ROBOT,
                      options=PlanOptions(rotate_in_place=False, strict_key_points=True))
    with pytest.raises(KeyPointRemoved) as err:
        plan(problem)
    assert err.value.index == 0 and err.value.field == "key_points[0]"


# ----------------------------------------------------------------------------- dead ends


def test_a_dead_end_is_served_by_stopping_and_turning():
    base = dict(grid=dead_end_map(), start=Pose(0.5, 0.4), goal=Pose(5.5, 0.4),
                key_points=(Point(2.9, 2.7),), robot=ROBOT)
    looped = plan(Problem(**base, options=PlanOptions(rotate_in_place=False)))
    assert looped.key_points[0].status == "removed"  # no loop fits in the 0.8 m spur
    problem = Problem(**base)
    result = plan(problem)
    traj = result.trajectory
    assert_invariants(problem, traj)
    k = result.key_points[0]
    assert k.status == "passed" and k.deviation < 1e-9
    assert np.max(np.abs(traj.kappa)) <= ROBOT.kappa_max * (1 + 1e-6)
    at = (traj.t >= k.arrival) & (traj.t <= k.departure)
    turned = traj.theta[at][-1] - traj.theta[at][0]
    assert abs(turned) == pytest.approx(math.pi, abs=0.2)  # about a half turn there
    assert any("dead end" in w for w in result.report.warnings)


# ----------------------------------------------------------------------------- reverse


def test_a_reverse_approach_drives_backwards_into_the_goal():
    problem = Problem(corridor(), Pose(0.5, 0.6, 0.0), Pose(5.0, 0.6, 0.0, "reverse"),
                      key_points=(Point(3.0, 0.8, approach="forward"),), robot=ROBOT)
    result = plan(problem)
    traj = result.trajectory
    assert_invariants(problem, traj)
    k = result.key_points[0]
    after = traj.t > k.departure + 1e-9
    moving = after & (traj.motion != TURN) & (traj.motion != STOP)
    assert np.all(traj.motion[moving] == REVERSE)
    inner = moving & (np.abs(traj.v) > 0)
    assert np.all(traj.v[inner] < 0)
    # below v_min only when ramping from or to rest: within v_min / a_max of a rest
    rest_t = traj.t[traj.v == 0]
    slow = np.abs(traj.v) < ROBOT.v_min - 1e-9
    near = np.min(np.abs(traj.t[slow, None] - rest_t[None, :]), axis=1)
    assert np.all(near <= ROBOT.v_min / ROBOT.a_max + 1e-6)
    # it faces the way it came (heading ~ pi while moving +x) and ends at the goal heading
    assert same_heading(traj.theta[-1], 0.0) <= 1e-3
    assert traj.x[-1] == pytest.approx(5.0, abs=1e-9)


def test_any_picks_the_faster_direction():
    # the robot faces -x and must end facing -x, the goal is east: reversing needs no turns
    base = dict(grid=corridor(), start=Pose(0.5, 0.6, math.pi), robot=ROBOT)
    fast = plan(Problem(**base, goal=Pose(5.0, 0.6, math.pi, "any")))
    slow = plan(Problem(**base, goal=Pose(5.0, 0.6, math.pi, "forward")))
    assert fast.report.duration < slow.report.duration
    assert not np.any(fast.trajectory.motion == FORWARD)
    assert not np.any(fast.trajectory.motion == TURN)
    assert np.any(slow.trajectory.motion == TURN)


def test_a_departure_and_an_approach_that_disagree_are_a_conflict():
    problem = Problem(corridor(), Pose(0.5, 0.6, 0.0, "reverse"), Pose(5.0, 0.6, 0.0, "forward"),
                      robot=ROBOT)
    with pytest.raises(DirectionConflict) as err:
        plan(problem)
    assert err.value.leg == 0 and "key point" in str(err.value)


def test_motion_codes_are_the_simulators():
    assert MOTIONS == control_motion.MOTIONS
    assert (FORWARD, REVERSE, TURN, STOP) == (control_motion.FORWARD, control_motion.REVERSE,
                                              control_motion.TURN, control_motion.STOP)


def test_the_simulator_replays_turns_a_stop_and_a_reverse_approach_within_a_centimetre():
    problem = Problem(corridor(), Pose(0.5, 0.6, math.pi / 2), Pose(5.0, 0.6, 0.0, "reverse"),
                      key_points=(Point(2.0, 0.8, stop=True, dwell=1.0),
                                  Point(3.5, 0.7, approach="forward")), robot=ROBOT)
    traj = plan(problem).trajectory
    codes = set(traj.motion.tolist())
    assert {FORWARD, REVERSE, TURN, STOP} <= codes
    run = simulate(traj, robot=SimRobot(v_min=0.0, v_max=ROBOT.v_max,
                                        omega_max=ROBOT.omega_max), dt=0.005)
    assert run.metrics.max_error <= 0.01
