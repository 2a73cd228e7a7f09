"""The paper's simulation tests, reproduced (docs/paper.md, "The paper's simulation tests").

Test 1: the figure-eight from (-2, -1, 3.56) with c = (0.5, 10, 5), v in [0.5, 1.5] m/s,
omega_max = 5 rad/s, dt = 0.01 s, 60 s. Test 2: the planned N-shaped trajectory with zero
initial error on rough terrain. And the trackability claim: a planner trajectory replayed from
its exact start, without disturbance, tracks itself to under 1 cm.
"""

import math

import numpy as np
import pytest

from trackplan.control.references import builtin, paper_test2
from trackplan.control.simulate import Disturbance, Gains, SimRobot, simulate

TEST1_ROBOT = SimRobot(v_min=0.5, v_max=1.5, omega_max=5.0)
# Section II-D limits; wheel radius 0.05 m as the paper's Test 2 says
TEST2_ROBOT = SimRobot(v_min=0.1, v_max=3.0, omega_max=math.pi / 4, wheel_radius=0.05)
TERRAIN = 0.5  # m, "maximum fluctuation up to 0.5 m"


@pytest.fixture(scope="module")
def run1():
    ref = builtin("paper_test1", duration=60.0)
    return simulate(ref, robot=TEST1_ROBOT, gains=Gains(0.5, 10.0, 5.0), dt=0.01,
                    duration=60.0, initial_pose=(-2.0, -1.0, 3.56))


@pytest.fixture(scope="module")
def n_shape():
    return paper_test2()


def test_test1_settles_around_10_s(run1):
    m = run1.metrics
    assert run1.error[0] == pytest.approx(math.hypot(2.0, 1.0))
    # the paper: below 0.05 m after about 10 s, and stays there (measured: 10.14 s)
    assert m.settling_time is not None and 8.0 < m.settling_time < 12.0
    later = run1.t >= m.settling_time
    assert run1.error[later].max() < 0.05
    assert run1.error[~later][-1] >= 0.05


def test_test1_error_tends_to_zero(run1):
    # the error decays to the discretisation floor of dt = 0.01 s (measured ~2e-6 m)
    for a, b, bound in [(20, 30, 1e-3), (30, 40, 1e-5), (40, 60, 1e-5)]:
        window = (run1.t >= a) & (run1.t <= b)
        assert run1.error[window].max() < bound, (a, b)
    assert run1.metrics.final_error < 1e-5
    np.testing.assert_allclose(run1.theta[-500:], run1.theta_ref[-500:], atol=1e-4)


def test_test1_commands_stay_within_the_limits(run1):
    assert run1.metrics.bound_violations == 0
    assert run1.v.min() >= 0.5 - 1e-12 and run1.v.max() <= 1.5 + 1e-12
    assert np.abs(run1.omega).max() <= 5.0 + 1e-12
    # the limits do bind: the law alone would ask for up to 16.2 rad/s (docs/paper.md, note 8)
    assert np.abs(run1.omega).max() == pytest.approx(5.0)
    assert 0 < run1.metrics.saturation_fraction < 0.05
    assert any("16.22 rad/s > omega_max = 5" in w for w in run1.warnings)


def test_planner_trajectory_tracks_itself(n_shape):
    # the trackability claim: from the exact start, no disturbance, the robot's own limits
    r = simulate(n_shape, robot=TEST2_ROBOT, dt=0.01)
    assert r.metrics.max_error < 0.01
    assert r.metrics.bound_violations == 0
    assert r.t[-1] == pytest.approx(n_shape.t[-1])


def test_test2_rough_terrain_stays_near_the_reference(n_shape):
    """Zero initial error, terrain displacement up to 0.5 m, five seeds.

    The bound: the terrain displaces the robot by less than A = 0.5 m, and the robot cannot
    win that back quickly, because the N-shaped reference already drives at v_max on its
    strokes and at omega_max in its corners (no margin for feedback, docs/paper.md, note 8); so the
    error can exceed A while the robot swings back, and a displacement met just before a
    corner is carried through it (the plan also ends at full speed, leaving no time to win
    back a late push). Measured over ten seeds on the plan of this commit: max error 1.03 m,
    mean rms 0.26 m. Asserted: max error below 3 A, mean rms below A, limits never exceeded.
    """
    rms = []
    for seed in range(5):
        r = simulate(n_shape, robot=TEST2_ROBOT, dt=0.01,
                     disturbance=Disturbance(terrain_amplitude=TERRAIN, seed=seed))
        assert r.error[0] == 0.0
        assert r.metrics.bound_violations == 0
        assert r.v.min() >= 0.1 - 1e-12 and r.v.max() <= 3.0 + 1e-12
        assert np.abs(r.omega).max() <= math.pi / 4 + 1e-12
        assert r.metrics.max_error < 3 * TERRAIN
        assert r.metrics.max_error > 0.1  # the terrain does push the robot
        rms.append(r.metrics.rms_error)
    assert np.mean(rms) < TERRAIN


def test_test2_margin_in_the_limits_keeps_the_error_near_the_terrain(n_shape):
    # With 50 % more speed and twice the turn rate the plan uses, the feedback has room to act
    # (note 8) and the error stays within the displacement bound (measured max 0.45 m).
    robot = SimRobot(v_min=0.05, v_max=4.5, omega_max=math.pi / 2)
    worst = max(
        simulate(n_shape, robot=robot, disturbance=Disturbance(terrain_amplitude=TERRAIN,
                                                               seed=s)).metrics.max_error
        for s in range(5)
    )
    tight = max(
        simulate(n_shape, robot=TEST2_ROBOT, disturbance=Disturbance(terrain_amplitude=TERRAIN,
                                                                     seed=s)).metrics.max_error
        for s in range(5)
    )
    assert worst < 1.5 * TERRAIN
    assert worst < tight


def test_planner_trajectory_from_and_to_rest_tracks_itself():
    # start and stop ramps (v_r < v_min): the speed's lower bound follows v_r
    # (docs/api.md, SimulationRequest)
    import dataclasses

    from trackplan import planner
    from trackplan.planner.examples import paper_n_shape
    from trackplan.planner.problem import PlanOptions, RobotLimits

    problem = dataclasses.replace(
        paper_n_shape(),
        robot=RobotLimits(v_min=0.1, v_max=3.0, omega_max=math.pi / 4, a_max=1.5,
                          alpha_max=None),
        options=PlanOptions(start_speed=0.0, end_speed=0.0),
    )
    ref = planner.plan(problem).trajectory
    assert ref.v[0] == 0.0 and ref.v[-1] == 0.0
    r = simulate(ref, robot=SimRobot(v_min=0.1, v_max=3.0, omega_max=math.pi / 4), dt=0.01)
    assert r.metrics.max_error < 0.01
    assert r.metrics.bound_violations == 0
    assert r.v.min() >= 0.0 and r.v[0] < 0.1 and r.v[-2] < 0.1
